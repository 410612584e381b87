//! The immutable rig model (structure, names, limits) and the flat parameter vector it is evaluated with.

use super::frame::{Axis, Elementary, MOUNT_STEPS};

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

/// A chain of the rig: one of its arms (by index, in file order) or the head.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum ChainId {
    /// Arm `k` (0-based, in the robot file's order): body -> hand. A one-arm rig has `Arm(0)`.
    Arm(usize),
    /// The head (neck): body -> last neck frame; the camera's optical frame hangs off it.
    Head,
    /// The torso: the joints between the body frame and the chains it carries (a lift, a waist).
    /// Its readings lead the reading vector of every chain that rides on it (see
    /// [`Rig::readings`]); its DH slots are `torso.theta1`, ... and its base `torso_mount`.
    Torso,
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
    /// Arm `k`'s base frame in the body frame (`arm_mount` for a one-arm rig, `right_mount`, ...).
    Arm(usize),
    /// The head's base frame in the body frame.
    HeadMount,
    /// The (left) camera's optical frame in the head's last DH frame (OpenCV: x right, y down, z forward).
    Camera,
    /// The torso's base frame in the body frame; a chain it carries is mounted in its last frame.
    Torso,
}

/// The six mount components, in layout order.
pub const MOUNT_FIELDS: [&str; 6] = ["x", "y", "z", "roll", "pitch", "yaw"];

/// The six components of a fixture's frame in its hand, in layout order: its centre, then the
/// rotation of a target whose orientation is seen (a board, a tag; roll-pitch-yaw as a mount's).
pub const FIXTURE_FIELDS: [&str; 6] = ["x", "y", "z", "roll", "pitch", "yaw"];

/// The two stereo-head parameters, in layout order (see [`Rig::stereo_offset`]).
pub const STEREO_FIELDS: [&str; 2] = ["baseline_error", "disparity_px"];

/// What kind of quantity a parameter is, for units and priors.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum ParamKind {
    /// Metres.
    Length,
    /// Radians.
    Angle,
    /// A pure number (the stereo baseline's relative error); files write it as is.
    Ratio,
    /// Pixels (the stereo disparity offset); files write it as is.
    Pixels,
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
    /// Component `k` (x, y, z, roll, pitch, yaw in [`FIXTURE_FIELDS`] order) of arm `arm`'s
    /// fixture frame in its hand frame.
    Fixture {
        /// Which arm.
        arm: usize,
        /// 0..6.
        k: usize,
    },
    /// Stereo-head parameter `k` in [`STEREO_FIELDS`] order: 0 the baseline's relative error
    /// (true over calibrated, minus 1), 1 a disparity offset (px). Both zero: the head is as
    /// calibrated. See [`Rig::stereo_apparent`].
    Stereo {
        /// 0 or 1.
        k: usize,
    },
}

/// Name, unit kind and role of one parameter slot.
#[derive(Clone, Debug, PartialEq)]
pub struct ParamInfo {
    /// The name used in files and reports: `arm.theta1`, `head.d3`, `arm_mount.yaw`, `camera.x`,
    /// `fixture.z` (one-arm rigs); `right.theta1`, `left_mount.y`, `left_fixture.x` (several arms);
    /// `stereo.baseline_error`, `stereo.disparity_px`.
    pub name: String,
    /// Length, angle, ratio or pixels.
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

/// One arm of a rig: its name, joints and chain program (mount steps, then its DH steps).
#[derive(Clone, Debug)]
pub(crate) struct ArmChain {
    pub name: String,
    pub joints: Vec<Joint>,
    /// The torso's joints then its own: what its reading vector holds.
    pub readings: Vec<Joint>,
    /// Whether it rides on the torso.
    pub on_torso: bool,
    pub steps: Vec<Step>,
    pub fixture_offset: usize,
    pub mount_offset: usize,
    pub dh_offset: usize,
}

/// The immutable structure of a hand-eye rig: one or more arm chains and a head chain, each mounted
/// in a common body frame, a stereo camera on the head and a fixture (ball) in each hand.
///
/// A `Rig` never changes after it is built; every evaluation takes a [`Params`] value, so a
/// calibration can try thousands of parameter vectors against one model.
///
/// The flat layout: every arm's DH slots (arm by arm, link by link, theta d alpha a), the head's;
/// every arm's mount, the head mount, the camera (6 each); every arm's fixture point (3 each); the
/// two stereo slots. A one-arm rig's names and order are those of the earlier one-arm layout, with
/// the stereo slots at the end.
#[derive(Clone, Debug)]
pub struct Rig {
    name: String,
    pub(crate) arms: Vec<ArmChain>,
    head: Vec<Joint>,
    /// The torso's joints then the head's, when the head rides on the torso.
    head_readings: Vec<Joint>,
    head_on_torso: bool,
    torso: Vec<Joint>,
    torso_dh_offset: usize,
    torso_mount_offset: usize,
    /// The torso's mount steps, then its DH steps.
    pub(crate) torso_steps: Vec<Step>,
    layout: Vec<ParamInfo>,
    /// Head mount steps, the head's DH steps, then the camera steps.
    pub(crate) head_steps: Vec<Step>,
    head_dh_offset: usize,
    head_mount_offset: usize,
    camera_offset: usize,
    stereo_offset: usize,
    /// The stereo head's `f B` (px m), for the disparity offset; infinite when there is none.
    stereo_fb: f64,
}

/// Number of slots a mount occupies.
const MOUNT_LEN: usize = 6;

impl Rig {
    /// Builds a one-arm rig (the arm is named `arm`). Errors if a name is empty or repeated.
    pub fn new(name: impl Into<String>, arm: Vec<Joint>, head: Vec<Joint>) -> Result<Rig, String> {
        Rig::with_arms(name, vec![("arm".to_string(), arm)], head)
    }

    /// Builds a rig with several arms sharing one head, in the given order (`ChainId::Arm(k)` is
    /// the `k`-th). Arm names must be distinct identifiers other than `head`, `camera` and `stereo`.
    pub fn with_arms(
        name: impl Into<String>,
        arms: Vec<(String, Vec<Joint>)>,
        head: Vec<Joint>,
    ) -> Result<Rig, String> {
        let arms = arms.into_iter().map(|(n, j)| (n, j, false)).collect();
        Rig::with_torso(name, Vec::new(), arms, head, false)
    }

    /// Builds a rig whose arms (those flagged) and head (if `head_on_torso`) ride on a torso of
    /// `torso` joints: each such chain's program is the torso's mount and links, then its own
    /// mount (in the torso's last frame) and links, and its reading vector holds the torso's
    /// readings first. A torso that carries both the seen arm and the head cancels from what the
    /// eye sees: every torso parameter is then a gauge (the calibration names and fixes them).
    /// An empty torso is [`Rig::with_arms`].
    ///
    /// ```
    /// # use handeye::robot::*;
    /// let j = |n: &str| Joint { name: n.into(), kind: JointKind::Revolute, lower: -3.0, upper: 3.0 };
    /// let lift = Joint { name: "lift".into(), kind: JointKind::Prismatic, lower: 0.0, upper: 0.35 };
    /// let rig = Rig::with_torso("t", vec![lift], vec![("arm".into(), vec![j("a1")], true)],
    ///                           vec![j("h1")], false).unwrap();
    /// assert_eq!(rig.readings(ChainId::Arm(0)).len(), 2); // the lift, then a1
    /// assert_eq!(rig.readings(ChainId::Head).len(), 1);   // the head stands on the body
    /// assert!(rig.param_index("torso.d1").is_some() && rig.param_index("torso_mount.z").is_some());
    /// ```
    pub fn with_torso(
        name: impl Into<String>,
        torso: Vec<Joint>,
        arms: Vec<(String, Vec<Joint>, bool)>,
        head: Vec<Joint>,
        head_on_torso: bool,
    ) -> Result<Rig, String> {
        check_names(&torso, &arms, &head, head_on_torso)?;
        let one = arms.len() == 1;
        let mut layout = Vec::new();
        let torso_dh_offset = dh_layout(&mut layout, "torso", ChainId::Torso, torso.len());
        let mut arm_dh = Vec::new();
        for (k, (an, joints, _)) in arms.iter().enumerate() {
            arm_dh.push(dh_layout(&mut layout, an, ChainId::Arm(k), joints.len()));
        }
        let head_dh_offset = dh_layout(&mut layout, "head", ChainId::Head, head.len());
        let torso_mount_offset = if torso.is_empty() {
            usize::MAX / 2
        } else {
            mount_layout(&mut layout, "torso_mount", MountId::Torso)
        };
        let mut arm_mount = Vec::new();
        for (k, (an, _, _)) in arms.iter().enumerate() {
            arm_mount.push(mount_layout(
                &mut layout,
                &format!("{an}_mount"),
                MountId::Arm(k),
            ));
        }
        let head_mount_offset = mount_layout(&mut layout, "head_mount", MountId::HeadMount);
        let camera_offset = mount_layout(&mut layout, "camera", MountId::Camera);
        let arm_fixture: Vec<usize> = arms
            .iter()
            .enumerate()
            .map(|(arm, (an, _, _))| {
                let prefix = if one {
                    "fixture".to_string()
                } else {
                    format!("{an}_fixture")
                };
                fixture_layout(&mut layout, &prefix, arm)
            })
            .collect();
        let stereo_offset = stereo_layout(&mut layout);
        let with_torso = |own: &[Joint], on: bool| -> Vec<Joint> {
            let lead = if on { &torso[..] } else { &[] };
            lead.iter().chain(own).cloned().collect()
        };
        let head_readings = with_torso(&head, head_on_torso);
        let mut rig = Rig {
            name: name.into(),
            arms: arms
                .into_iter()
                .enumerate()
                .map(|(k, (name, joints, on_torso))| ArmChain {
                    name,
                    readings: with_torso(&joints, on_torso),
                    joints,
                    on_torso,
                    steps: Vec::new(),
                    fixture_offset: arm_fixture[k],
                    mount_offset: arm_mount[k],
                    dh_offset: arm_dh[k],
                })
                .collect(),
            head,
            head_readings,
            head_on_torso,
            torso,
            torso_dh_offset,
            torso_mount_offset,
            torso_steps: Vec::new(),
            layout,
            head_steps: Vec::new(),
            head_dh_offset,
            head_mount_offset,
            camera_offset,
            stereo_offset,
            stereo_fb: f64::INFINITY,
        };
        rig.compile_steps();
        Ok(rig)
    }

    /// Each chain's program: the torso's mount and links first where it rides on the torso, then
    /// its own mount and links (and the head's camera).
    fn compile_steps(&mut self) {
        if !self.torso.is_empty() {
            self.torso_steps = self.mount_steps(MountId::Torso);
            self.torso_steps.extend(self.dh_steps(ChainId::Torso, 0));
        }
        let nt = self.torso.len();
        for k in 0..self.arms.len() {
            let on = self.arms[k].on_torso;
            let mut steps = if on {
                self.torso_steps.clone()
            } else {
                Vec::new()
            };
            steps.extend(self.mount_steps(MountId::Arm(k)));
            steps.extend(self.dh_steps(ChainId::Arm(k), if on { nt } else { 0 }));
            self.arms[k].steps = steps;
        }
        let on = self.head_on_torso;
        self.head_steps = if on {
            self.torso_steps.clone()
        } else {
            Vec::new()
        };
        self.head_steps.extend(self.mount_steps(MountId::HeadMount));
        self.head_steps
            .extend(self.dh_steps(ChainId::Head, if on { nt } else { 0 }));
        self.head_steps.extend(self.mount_steps(MountId::Camera));
    }

    /// The same rig with a stereo head of focal length `fx` (px) and baseline `baseline` (m): what
    /// the disparity-offset slot needs (without it, that slot has no effect).
    pub fn with_stereo(mut self, fx: f64, baseline: f64) -> Rig {
        let fb = fx * baseline;
        self.stereo_fb = if fb.is_finite() && fb > 0.0 {
            fb
        } else {
            f64::INFINITY
        };
        self
    }

    /// The stereo head's `f B` (px m); infinite when the rig has no stereo head.
    pub fn stereo_fb(&self) -> f64 {
        self.stereo_fb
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

    /// A chain's own DH steps; its joint readings start at `first_reading` of its reading vector
    /// (after the torso's, for a chain that rides on it).
    fn dh_steps(&self, chain: ChainId, first_reading: usize) -> Vec<Step> {
        let mut steps = Vec::new();
        for (link, joint) in self.joints(chain).iter().enumerate() {
            let p = |f| self.dh_index(chain, link, f);
            let r = first_reading + link;
            let (on_theta, on_d) = match joint.kind {
                JointKind::Revolute => (Some(r), None),
                JointKind::Prismatic => (None, Some(r)),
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

    /// Number of arms.
    pub fn n_arms(&self) -> usize {
        self.arms.len()
    }

    /// Every chain: the arms in order, then the head.
    pub fn chains(&self) -> Vec<ChainId> {
        let mut c: Vec<ChainId> = (0..self.arms.len()).map(ChainId::Arm).collect();
        c.push(ChainId::Head);
        c
    }

    /// Every chain with DH links of its own, for files and tables: the torso (if the rig has
    /// one), then [`Rig::chains`].
    pub fn dh_chains(&self) -> Vec<ChainId> {
        let mut c = Vec::new();
        if !self.torso.is_empty() {
            c.push(ChainId::Torso);
        }
        c.extend(self.chains());
        c
    }

    /// A chain's name: the arm's (`arm` in a one-arm rig, `right`, `left`, ...), `head` or
    /// `torso`.
    pub fn chain_name(&self, chain: ChainId) -> &str {
        match chain {
            ChainId::Arm(k) => self.arms.get(k).map(|a| a.name.as_str()).unwrap_or("?"),
            ChainId::Head => "head",
            ChainId::Torso => "torso",
        }
    }

    /// Whether a chain rides on the torso (its readings start with the torso's).
    pub fn on_torso(&self, chain: ChainId) -> bool {
        match chain {
            ChainId::Arm(k) => self.arms.get(k).is_some_and(|a| a.on_torso),
            ChainId::Head => self.head_on_torso,
            ChainId::Torso => false,
        }
    }

    /// The torso readings that lead a chain's reading vector (0 for a chain not on the torso).
    pub fn n_torso(&self, chain: ChainId) -> usize {
        if self.on_torso(chain) {
            self.torso.len()
        } else {
            0
        }
    }

    /// The joints whose readings a chain's reading vector holds, in order: the torso's (if the
    /// chain rides on it), then the chain's own ([`Rig::joints`]). Without a torso, the chain's
    /// own. Every evaluation of a chain takes readings in this order; a joint shared by chains
    /// (the torso's) has its reading in each, and the readings must agree.
    pub fn readings(&self, chain: ChainId) -> &[Joint] {
        match chain {
            ChainId::Arm(k) => self.arms.get(k).map(|a| &a.readings[..]).unwrap_or(&[]),
            ChainId::Head => &self.head_readings,
            ChainId::Torso => &self.torso,
        }
    }

    /// The id of the observation of arm `arm`'s ball at pose `pose`: the pose's own id on a
    /// one-arm rig, `POSE:ARM` (the arm's name) on a rig with several.
    ///
    /// ```
    /// # use handeye::robot::{Joint, JointKind, Rig};
    /// let j = |n: &str| Joint { name: n.into(), kind: JointKind::Revolute, lower: -1.0, upper: 1.0 };
    /// let one = Rig::new("one", vec![j("q1")], vec![]).unwrap();
    /// assert_eq!(one.observation_id("t:07", 0), "t:07");
    /// let two = Rig::with_arms("two", vec![("right".into(), vec![j("r1")]), ("left".into(), vec![j("l1")])], vec![]).unwrap();
    /// assert_eq!(two.observation_id("0003", 1), "0003:left");
    /// ```
    pub fn observation_id(&self, pose: &str, arm: usize) -> String {
        if self.n_arms() == 1 {
            pose.to_string()
        } else {
            format!("{pose}:{}", self.chain_name(ChainId::Arm(arm)))
        }
    }

    /// The arm of a name, if the rig has it.
    pub fn arm_index(&self, name: &str) -> Option<usize> {
        self.arms.iter().position(|a| a.name == name)
    }

    /// The chain of a name (`head` or an arm's name).
    pub fn chain_by_name(&self, name: &str) -> Option<ChainId> {
        if name == "head" {
            Some(ChainId::Head)
        } else if name == "torso" && !self.torso.is_empty() {
            Some(ChainId::Torso)
        } else {
            self.arm_index(name).map(ChainId::Arm)
        }
    }

    /// The joints of a chain's own links, base to tip (empty for an arm the rig does not have):
    /// a chain on the torso does not list the torso's (see [`Rig::readings`]).
    pub fn joints(&self, chain: ChainId) -> &[Joint] {
        match chain {
            ChainId::Arm(k) => self.arms.get(k).map(|a| &a.joints[..]).unwrap_or(&[]),
            ChainId::Head => &self.head,
            ChainId::Torso => &self.torso,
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

    /// The chain a slot belongs to, for reports of cross-chain dependencies: its arm for an arm's
    /// DH, mount or fixture slot; the head for the head's DH, mount and camera slots; None for the
    /// stereo slots.
    pub fn chain_of(&self, slot: usize) -> Option<ChainId> {
        match self.layout.get(slot)?.role {
            ParamRole::Dh { chain, .. } => Some(chain),
            ParamRole::Mount {
                mount: MountId::Arm(k),
                ..
            }
            | ParamRole::Fixture { arm: k, .. } => Some(ChainId::Arm(k)),
            ParamRole::Mount {
                mount: MountId::Torso,
                ..
            } => Some(ChainId::Torso),
            ParamRole::Mount { .. } => Some(ChainId::Head),
            ParamRole::Stereo { .. } => None,
        }
    }

    /// The slot of a DH parameter (`link` 0-based).
    pub fn dh_index(&self, chain: ChainId, link: usize, field: DhField) -> usize {
        let field_k = DhField::ALL.iter().position(|f| *f == field).unwrap_or(0);
        let base = match chain {
            ChainId::Arm(k) => self
                .arms
                .get(k)
                .map(|a| a.dh_offset)
                .unwrap_or(usize::MAX / 2),
            ChainId::Head => self.head_dh_offset,
            ChainId::Torso => self.torso_dh_offset,
        };
        base + 4 * link + field_k
    }

    /// The first slot of a mount (x, y, z, roll, pitch, yaw follow).
    pub fn mount_offset(&self, mount: MountId) -> usize {
        match mount {
            MountId::Arm(k) => self
                .arms
                .get(k)
                .map(|a| a.mount_offset)
                .unwrap_or(usize::MAX / 2),
            MountId::HeadMount => self.head_mount_offset,
            MountId::Camera => self.camera_offset,
            MountId::Torso => self.torso_mount_offset,
        }
    }

    /// Every mount: the torso's (if the rig has one), the arms' in order, the head's, the camera.
    pub fn mounts(&self) -> Vec<MountId> {
        let mut m: Vec<MountId> = if self.torso.is_empty() {
            Vec::new()
        } else {
            vec![MountId::Torso]
        };
        m.extend((0..self.arms.len()).map(MountId::Arm));
        m.push(MountId::HeadMount);
        m.push(MountId::Camera);
        m
    }

    /// A mount's name prefix in the layout (`arm_mount`, `left_mount`, `head_mount`, `camera`).
    pub fn mount_name(&self, mount: MountId) -> String {
        match mount {
            MountId::Arm(k) => format!("{}_mount", self.chain_name(ChainId::Arm(k))),
            MountId::HeadMount => "head_mount".into(),
            MountId::Camera => "camera".into(),
            MountId::Torso => "torso_mount".into(),
        }
    }

    /// The first slot of arm 0's fixture point (x, y, z follow); see [`Rig::fixture_offset_of`].
    pub fn fixture_offset(&self) -> usize {
        self.arms[0].fixture_offset
    }

    /// The first slot of arm `arm`'s fixture point (x, y, z follow).
    pub fn fixture_offset_of(&self, arm: usize) -> usize {
        self.arms
            .get(arm)
            .map(|a| a.fixture_offset)
            .unwrap_or(usize::MAX / 2)
    }

    /// The first stereo slot (see [`STEREO_FIELDS`]).
    pub fn stereo_offset(&self) -> usize {
        self.stereo_offset
    }

    /// A parameter vector of zeros in this rig's layout.
    pub fn zero_params(&self) -> Params {
        Params(vec![0.0; self.n_params()])
    }

    /// Where the stereo head, computing depth with its calibration while the true head differs by
    /// `params`' stereo slots, reports a point `p` of the left optical frame: on the same pixel ray,
    /// at depth `z / (1 + e + delta z / (f B))` with `e` the baseline's relative error and `delta`
    /// the disparity offset. Returns the apparent point and its derivatives with respect to `p`
    /// (3x3), `e` and `delta`. Both slots zero: `p` itself, exactly.
    ///
    /// ```
    /// # use handeye::robot::*;
    /// let j = |n: &str| Joint { name: n.into(), kind: JointKind::Revolute, lower: -3.0, upper: 3.0 };
    /// let rig = Rig::new("one", vec![j("q1")], vec![]).unwrap().with_stereo(500.0, 0.1);
    /// let mut p = rig.zero_params();
    /// // A true baseline 2 % longer than calibrated: disparities 2 % larger, depths 2 % shorter.
    /// p[rig.stereo_offset()] = 0.02;
    /// let (seen, ..) = rig.stereo_apparent(&p, &nalgebra::Vector3::new(0.1, 0.0, 1.02));
    /// assert!((seen - nalgebra::Vector3::new(0.1 / 1.02, 0.0, 1.0)).norm() < 1e-12);
    /// ```
    pub fn stereo_apparent(
        &self,
        params: &Params,
        p: &nalgebra::Vector3<f64>,
    ) -> (
        nalgebra::Vector3<f64>,
        nalgebra::Matrix3<f64>,
        nalgebra::Vector3<f64>,
        nalgebra::Vector3<f64>,
    ) {
        let (h, delta, inv_fb) = self.stereo_depth_factor(params, p.z);
        if params[self.stereo_offset] == 0.0 && delta == 0.0 {
            return (*p, nalgebra::Matrix3::identity(), -p, -p * (p.z * inv_fb));
        }
        let seen = p / h;
        let mut d_p = nalgebra::Matrix3::identity() / h;
        let dz = -p * (delta * inv_fb / (h * h));
        for r in 0..3 {
            d_p[(r, 2)] += dz[r];
        }
        (seen, d_p, -p / (h * h), -p * (p.z * inv_fb / (h * h)))
    }

    /// The stereo slots' depth factor `h = 1 + e + delta z / (f B)` at depth `z` (a point is seen at
    /// `z / h`), with `delta` and `1 / (f B)`.
    fn stereo_depth_factor(&self, params: &Params, z: f64) -> (f64, f64, f64) {
        let e = params[self.stereo_offset];
        let delta = params[self.stereo_offset + 1];
        let inv_fb = 1.0 / self.stereo_fb;
        (1.0 + e + delta * z * inv_fb, delta, inv_fb)
    }

    /// The radius a ball of radius `r` at `p` (left optical frame) appears to have to a head whose
    /// calibration differs by `params`' stereo slots, to first order (every length near the ball
    /// scales by the depth ratio), and its derivatives with respect to `p.z`, `e` and `delta`.
    pub fn stereo_apparent_radius(
        &self,
        params: &Params,
        p: &nalgebra::Vector3<f64>,
        r: f64,
    ) -> (f64, f64, f64, f64) {
        let (h, delta, inv_fb) = self.stereo_depth_factor(params, p.z);
        let seen = r / h;
        let dh = -r / (h * h);
        (seen, dh * delta * inv_fb, dh, dh * p.z * inv_fb)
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

    /// Arm 0's fixture centre in its hand frame (the only one of a one-arm rig).
    pub fn fixture(&self, rig: &Rig) -> nalgebra::Vector3<f64> {
        self.fixture_of(rig, 0)
    }

    /// Arm `arm`'s fixture centre in its hand frame.
    pub fn fixture_of(&self, rig: &Rig, arm: usize) -> nalgebra::Vector3<f64> {
        let o = rig.fixture_offset_of(arm);
        nalgebra::Vector3::new(self.0[o], self.0[o + 1], self.0[o + 2])
    }

    /// Arm `arm`'s target frame in its hand frame: the fixture centre, turned by the fixture's
    /// roll, pitch and yaw (`Rz(yaw) Ry(pitch) Rx(roll)`; a ball's rotation is never seen, a
    /// board's or a tag's is).
    pub fn fixture_frame_of(&self, rig: &Rig, arm: usize) -> super::Frame {
        let o = rig.fixture_offset_of(arm);
        let v = &self.0;
        super::Frame::from_xyz_rpy([v[o], v[o + 1], v[o + 2]], [v[o + 3], v[o + 4], v[o + 5]])
    }
}

/// Arm and joint names a rig can hold: at least one arm, arm names that are identifiers and not
/// the other chains' or slots' names, each name once, a torso exactly where a chain rides on one.
fn check_names(
    torso: &[Joint],
    arms: &[(String, Vec<Joint>, bool)],
    head: &[Joint],
    head_on_torso: bool,
) -> Result<(), String> {
    if arms.is_empty() {
        return Err("a rig needs at least one arm".into());
    }
    let mut seen = std::collections::BTreeSet::new();
    let mut arm_names = std::collections::BTreeSet::new();
    for (an, _, _) in arms {
        let ok = !an.is_empty()
            && an.chars().all(|c| c.is_ascii_alphanumeric() || c == '_')
            && !["head", "camera", "stereo", "fixture", "torso"].contains(&an.as_str());
        if !ok {
            return Err(format!(
                "`{an}` cannot name an arm: use letters, digits and _, not head, camera, \
                 stereo, fixture or torso"
            ));
        }
        if !arm_names.insert(an.clone()) {
            return Err(format!("arm name `{an}` is used twice"));
        }
    }
    if torso.is_empty() && (head_on_torso || arms.iter().any(|a| a.2)) {
        return Err("a chain rides on the torso, but the torso has no joints".into());
    }
    if !torso.is_empty() && !head_on_torso && !arms.iter().any(|a| a.2) {
        return Err("the torso carries no chain: say which chains ride on it".into());
    }
    for j in torso
        .iter()
        .chain(arms.iter().flat_map(|(_, js, _)| js))
        .chain(head)
    {
        if j.name.trim().is_empty() {
            return Err("a joint has an empty name".into());
        }
        if !seen.insert(j.name.clone()) {
            return Err(format!("joint name `{}` is used twice", j.name));
        }
    }
    Ok(())
}

/// Appends the DH slots of chain `chain` (`n` links, named `prefix.FIELDk`) to `layout`; returns
/// where they start.
fn dh_layout(layout: &mut Vec<ParamInfo>, prefix: &str, chain: ChainId, n: usize) -> usize {
    let start = layout.len();
    for link in 0..n {
        for field in DhField::ALL {
            layout.push(ParamInfo {
                name: format!("{prefix}.{}{}", field.as_str(), link + 1),
                kind: field.kind(),
                role: ParamRole::Dh { chain, link, field },
            });
        }
    }
    start
}

/// Appends the six slots of a frame (`prefix.x` ... `prefix.yaw` from `fields`: three lengths,
/// then three angles), slot `k`'s role `role(k)`, to `layout`; returns where they start. A mount's
/// and a fixture's slots are laid out alike.
fn frame_layout(
    layout: &mut Vec<ParamInfo>,
    prefix: &str,
    fields: &[&str; 6],
    role: impl Fn(usize) -> ParamRole,
) -> usize {
    let start = layout.len();
    for (k, f) in fields.iter().enumerate() {
        layout.push(ParamInfo {
            name: format!("{prefix}.{f}"),
            kind: if k < 3 {
                ParamKind::Length
            } else {
                ParamKind::Angle
            },
            role: role(k),
        });
    }
    start
}

/// Appends the six slots of mount `mount` to `layout`; returns where they start.
fn mount_layout(layout: &mut Vec<ParamInfo>, prefix: &str, mount: MountId) -> usize {
    frame_layout(layout, prefix, &MOUNT_FIELDS, |k| ParamRole::Mount {
        mount,
        k,
    })
}

/// Appends the six slots of arm `arm`'s fixture to `layout`; returns where they start.
fn fixture_layout(layout: &mut Vec<ParamInfo>, prefix: &str, arm: usize) -> usize {
    frame_layout(layout, prefix, &FIXTURE_FIELDS, |k| ParamRole::Fixture {
        arm,
        k,
    })
}

/// Appends the stereo head's slots to `layout`; returns where they start.
fn stereo_layout(layout: &mut Vec<ParamInfo>) -> usize {
    let start = layout.len();
    for (k, f) in STEREO_FIELDS.iter().enumerate() {
        layout.push(ParamInfo {
            name: format!("stereo.{f}"),
            kind: if k == 0 {
                ParamKind::Ratio
            } else {
                ParamKind::Pixels
            },
            role: ParamRole::Stereo { k },
        });
    }
    start
}
