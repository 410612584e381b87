//! The immutable rig model (structure, names, limits) and the flat parameter vector it is evaluated with.

use super::frame::{Axis, Elementary, MOUNT_STEPS};
use std::fmt;

/// How a joint moves: its reading is added to the link's `theta` (revolute) or `d` (prismatic).
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum JointKind {
    /// The reading (radians) adds to `theta`.
    Revolute,
    /// The reading (metres) adds to `d`.
    Prismatic,
}

/// One joint of a chain.
#[derive(Clone, Debug, PartialEq)]
pub struct Joint {
    /// Name, e.g. `shoulder_roll`.
    pub name: String,
    /// Revolute or prismatic.
    pub kind: JointKind,
    /// Lower limit of the reading (rad or m).
    pub lower: f64,
    /// Upper limit of the reading (rad or m).
    pub upper: f64,
}

/// Which of the two chains.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ChainId {
    /// The arm: body -> hand.
    Arm,
    /// The head (neck): body -> last neck frame; the camera's optical frame hangs off it.
    Head,
}

impl ChainId {
    /// `"arm"` or `"head"`.
    pub fn as_str(self) -> &'static str {
        match self {
            ChainId::Arm => "arm",
            ChainId::Head => "head",
        }
    }
}

impl fmt::Display for ChainId {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

/// The four modified-DH parameters of a link, in the order of the paper's tables.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum DhField {
    /// Joint offset (rad); the revolute reading adds to it.
    Theta,
    /// Link offset along z (m); the prismatic reading adds to it.
    D,
    /// Link twist about x (rad).
    Alpha,
    /// Link length along x (m).
    A,
}

impl DhField {
    /// All four, in table order.
    pub const ALL: [DhField; 4] = [DhField::Theta, DhField::D, DhField::Alpha, DhField::A];

    /// `theta`, `d`, `alpha` or `a`.
    pub fn as_str(self) -> &'static str {
        match self {
            DhField::Theta => "theta",
            DhField::D => "d",
            DhField::Alpha => "alpha",
            DhField::A => "a",
        }
    }

    /// Whether the field is an angle or a length.
    pub fn kind(self) -> ParamKind {
        match self {
            DhField::Theta | DhField::Alpha => ParamKind::Angle,
            DhField::D | DhField::A => ParamKind::Length,
        }
    }
}

/// A fixed 6-DOF transform of the rig: a chain's mount in the body frame, or the camera in the
/// head's last frame. Parameterised as URDF xyz + roll-pitch-yaw.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum MountId {
    /// The arm's base frame in the body frame.
    ArmMount,
    /// The head's base frame in the body frame.
    HeadMount,
    /// The (left) camera's optical frame in the head's last DH frame (OpenCV: x right, y down, z forward).
    Camera,
}

impl MountId {
    /// All three.
    pub const ALL: [MountId; 3] = [MountId::ArmMount, MountId::HeadMount, MountId::Camera];

    /// `arm_mount`, `head_mount` or `camera`.
    pub fn as_str(self) -> &'static str {
        match self {
            MountId::ArmMount => "arm_mount",
            MountId::HeadMount => "head_mount",
            MountId::Camera => "camera",
        }
    }
}

/// The six mount components, in layout order.
pub const MOUNT_FIELDS: [&str; 6] = ["x", "y", "z", "roll", "pitch", "yaw"];

/// Whether a parameter is a length (m) or an angle (rad).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum ParamKind {
    /// Metres.
    Length,
    /// Radians.
    Angle,
}

/// What a slot of the parameter vector means.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum ParamRole {
    /// A DH parameter of link `link` (0-based) of `chain`.
    Dh {
        /// Arm or head.
        chain: ChainId,
        /// 0-based link index.
        link: usize,
        /// Which of the four.
        field: DhField,
    },
    /// Component `k` (x, y, z, roll, pitch, yaw) of a mount.
    Mount {
        /// Which mount.
        mount: MountId,
        /// 0..6 in [`MOUNT_FIELDS`] order.
        k: usize,
    },
    /// Component `k` (x, y, z) of the fixture centre in the hand frame.
    Fixture {
        /// 0..3.
        k: usize,
    },
}

/// Name, unit kind and role of one parameter slot.
#[derive(Clone, Debug, PartialEq)]
pub struct ParamInfo {
    /// The name used in files and reports: `arm.theta1`, `head.d3`, `arm_mount.yaw`, `camera.x`, `fixture.z`.
    pub name: String,
    /// Length or angle.
    pub kind: ParamKind,
    /// What it means.
    pub role: ParamRole,
}

/// A step of a chain program: an elementary screw reading one parameter slot, plus (for the
/// DH step a joint drives) the joint whose reading is added.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct Step {
    pub elem: Elementary,
    pub param: usize,
    pub joint: Option<usize>,
}

/// The immutable structure of a hand-eye rig: an arm chain and a head chain, each mounted in a common
/// body frame, a camera on the head and a fixture (ball) in the hand.
///
/// A `Rig` never changes after it is built; every evaluation takes a [`Params`] value, so a
/// calibration can try thousands of parameter vectors against one model.
#[derive(Clone, Debug)]
pub struct Rig {
    name: String,
    arm: Vec<Joint>,
    head: Vec<Joint>,
    layout: Vec<ParamInfo>,
    /// Arm mount steps, then the arm's DH steps.
    pub(crate) arm_steps: Vec<Step>,
    /// Head mount steps, the head's DH steps, then the camera steps.
    pub(crate) head_steps: Vec<Step>,
    fixture_offset: usize,
}

/// Number of slots a mount occupies.
const MOUNT_LEN: usize = 6;

impl Rig {
    /// Builds the rig structure for the given joints. Errors if a name is empty or repeated.
    pub fn new(name: impl Into<String>, arm: Vec<Joint>, head: Vec<Joint>) -> Result<Rig, String> {
        let mut seen = std::collections::BTreeSet::new();
        for j in arm.iter().chain(head.iter()) {
            if j.name.trim().is_empty() {
                return Err("a joint has an empty name".into());
            }
            if !seen.insert(j.name.clone()) {
                return Err(format!("joint name `{}` is used twice", j.name));
            }
        }
        let mut layout = Vec::new();
        for (chain, joints) in [(ChainId::Arm, &arm), (ChainId::Head, &head)] {
            for link in 0..joints.len() {
                for field in DhField::ALL {
                    layout.push(ParamInfo {
                        name: format!("{}.{}{}", chain.as_str(), field.as_str(), link + 1),
                        kind: field.kind(),
                        role: ParamRole::Dh { chain, link, field },
                    });
                }
            }
        }
        for mount in MountId::ALL {
            for (k, f) in MOUNT_FIELDS.iter().enumerate() {
                layout.push(ParamInfo {
                    name: format!("{}.{}", mount.as_str(), f),
                    kind: if k < 3 {
                        ParamKind::Length
                    } else {
                        ParamKind::Angle
                    },
                    role: ParamRole::Mount { mount, k },
                });
            }
        }
        let fixture_offset = layout.len();
        for (k, f) in ["x", "y", "z"].iter().enumerate() {
            layout.push(ParamInfo {
                name: format!("fixture.{f}"),
                kind: ParamKind::Length,
                role: ParamRole::Fixture { k },
            });
        }
        let mut rig = Rig {
            name: name.into(),
            arm,
            head,
            layout,
            arm_steps: Vec::new(),
            head_steps: Vec::new(),
            fixture_offset,
        };
        rig.arm_steps = rig.mount_steps(MountId::ArmMount);
        rig.arm_steps.extend(rig.dh_steps(ChainId::Arm));
        rig.head_steps = rig.mount_steps(MountId::HeadMount);
        rig.head_steps.extend(rig.dh_steps(ChainId::Head));
        rig.head_steps.extend(rig.mount_steps(MountId::Camera));
        Ok(rig)
    }

    fn mount_steps(&self, mount: MountId) -> Vec<Step> {
        let base = self.mount_offset(mount);
        // MOUNT_STEPS applies x, y, z, yaw, pitch, roll; the layout stores x, y, z, roll, pitch, yaw.
        let slot = [0, 1, 2, 5, 4, 3];
        MOUNT_STEPS
            .iter()
            .zip(slot)
            .map(|(&elem, k)| Step {
                elem,
                param: base + k,
                joint: None,
            })
            .collect()
    }

    fn dh_steps(&self, chain: ChainId) -> Vec<Step> {
        let mut steps = Vec::new();
        for (link, joint) in self.joints(chain).iter().enumerate() {
            let p = |f| self.dh_index(chain, link, f);
            let (on_theta, on_d) = match joint.kind {
                JointKind::Revolute => (Some(link), None),
                JointKind::Prismatic => (None, Some(link)),
            };
            steps.push(Step {
                elem: Elementary::Trans(Axis::X),
                param: p(DhField::A),
                joint: None,
            });
            steps.push(Step {
                elem: Elementary::Rot(Axis::X),
                param: p(DhField::Alpha),
                joint: None,
            });
            steps.push(Step {
                elem: Elementary::Trans(Axis::Z),
                param: p(DhField::D),
                joint: on_d,
            });
            steps.push(Step {
                elem: Elementary::Rot(Axis::Z),
                param: p(DhField::Theta),
                joint: on_theta,
            });
        }
        steps
    }

    /// The rig's name.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// The joints of a chain, base to tip.
    pub fn joints(&self, chain: ChainId) -> &[Joint] {
        match chain {
            ChainId::Arm => &self.arm,
            ChainId::Head => &self.head,
        }
    }

    /// Number of parameter slots.
    pub fn n_params(&self) -> usize {
        self.layout.len()
    }

    /// Name, kind and role of every slot, in layout order.
    pub fn layout(&self) -> &[ParamInfo] {
        &self.layout
    }

    /// The slot of a parameter by name (`arm.theta1`, `camera.yaw`, ...).
    pub fn param_index(&self, name: &str) -> Option<usize> {
        self.layout.iter().position(|p| p.name == name)
    }

    /// The slot of a DH parameter (`link` 0-based).
    pub fn dh_index(&self, chain: ChainId, link: usize, field: DhField) -> usize {
        let field_k = DhField::ALL.iter().position(|f| *f == field).unwrap_or(0);
        let base = match chain {
            ChainId::Arm => 0,
            ChainId::Head => 4 * self.arm.len(),
        };
        base + 4 * link + field_k
    }

    /// The first slot of a mount (x, y, z, roll, pitch, yaw follow).
    pub fn mount_offset(&self, mount: MountId) -> usize {
        let base = 4 * (self.arm.len() + self.head.len());
        let k = match mount {
            MountId::ArmMount => 0,
            MountId::HeadMount => 1,
            MountId::Camera => 2,
        };
        base + MOUNT_LEN * k
    }

    /// The first slot of the fixture point (x, y, z follow).
    pub fn fixture_offset(&self) -> usize {
        self.fixture_offset
    }

    /// A parameter vector of zeros in this rig's layout.
    pub fn zero_params(&self) -> Params {
        Params(vec![0.0; self.n_params()])
    }
}

/// A full parameter vector in a [`Rig`]'s layout, SI units (m, rad). It is a plain value: copy it,
/// change it, evaluate it; the rig it belongs to never changes.
#[derive(Clone, Debug, PartialEq)]
pub struct Params(Vec<f64>);

impl std::ops::Index<usize> for Params {
    type Output = f64;
    fn index(&self, k: usize) -> &f64 {
        &self.0[k]
    }
}

impl std::ops::IndexMut<usize> for Params {
    fn index_mut(&mut self, k: usize) -> &mut f64 {
        &mut self.0[k]
    }
}

impl Params {
    /// Values in a rig's layout order (see [`Rig::layout`]); [`Rig::zero_params`] gives one of the
    /// right length.
    pub fn from_vec(values: Vec<f64>) -> Params {
        Params(values)
    }

    /// The values, in layout order.
    pub fn into_vec(self) -> Vec<f64> {
        self.0
    }

    /// The values, in layout order.
    pub fn as_slice(&self) -> &[f64] {
        &self.0
    }

    /// The values, mutable.
    pub fn as_mut_slice(&mut self) -> &mut [f64] {
        &mut self.0
    }

    /// Number of slots.
    pub fn len(&self) -> usize {
        self.0.len()
    }

    /// True when there are no slots.
    pub fn is_empty(&self) -> bool {
        self.0.is_empty()
    }

    /// The value of a parameter by name, if the rig has it.
    pub fn get(&self, rig: &Rig, name: &str) -> Option<f64> {
        rig.param_index(name).map(|i| self.0[i])
    }

    /// The value of a DH parameter.
    pub fn dh(&self, rig: &Rig, chain: ChainId, link: usize, field: DhField) -> f64 {
        self.0[rig.dh_index(chain, link, field)]
    }

    /// The xyz and rpy of a mount.
    pub fn mount(&self, rig: &Rig, mount: MountId) -> ([f64; 3], [f64; 3]) {
        let o = rig.mount_offset(mount);
        let v = &self.0[o..o + MOUNT_LEN];
        ([v[0], v[1], v[2]], [v[3], v[4], v[5]])
    }

    /// The fixture centre in the hand frame.
    pub fn fixture(&self, rig: &Rig) -> nalgebra::Vector3<f64> {
        let o = rig.fixture_offset();
        nalgebra::Vector3::new(self.0[o], self.0[o + 1], self.0[o + 2])
    }
}
