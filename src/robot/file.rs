//! Robot files: the rig, its named parameter sets, and the calibration hints (ties, exclusions), as JSON.
//!
//! Units are explicit: the file's `units` says which length (`m`, `cm`, `mm`) and angle (`rad`, `deg`)
//! unit every number in it uses; inside the program everything is metres and radians.
//! See `robots/robonaut_unit_a.json` for a complete, commented example.

use super::camera::{Intrinsics, Stereo};
use super::model::{
    ChainId, DhField, Joint, JointKind, MountId, ParamKind, ParamRole, Params, Rig,
};
use nalgebra::Vector3;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// A length unit a file may use.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum LengthUnit {
    /// Metres.
    #[serde(rename = "m")]
    M,
    /// Centimetres (the paper's tables).
    #[serde(rename = "cm")]
    Cm,
    /// Millimetres.
    #[serde(rename = "mm")]
    Mm,
}

impl LengthUnit {
    /// Metres per unit.
    pub fn to_si(self) -> f64 {
        match self {
            LengthUnit::M => 1.0,
            LengthUnit::Cm => 0.01,
            LengthUnit::Mm => 0.001,
        }
    }
}

/// An angle unit a file may use.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum AngleUnit {
    /// Radians.
    #[serde(rename = "rad")]
    Rad,
    /// Degrees (the paper's tables).
    #[serde(rename = "deg")]
    Deg,
}

impl AngleUnit {
    /// Radians per unit.
    pub fn to_si(self) -> f64 {
        match self {
            AngleUnit::Rad => 1.0,
            AngleUnit::Deg => std::f64::consts::PI / 180.0,
        }
    }
}

/// The units every number of a file is written in.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Units {
    /// Unit of lengths (DH `d` and `a`, mount and fixture positions, prismatic limits).
    pub length: LengthUnit,
    /// Unit of angles (DH `theta` and `alpha`, mount rpy, revolute limits).
    pub angle: AngleUnit,
}

impl Units {
    /// SI per file unit for a parameter kind.
    pub fn scale(&self, kind: ParamKind) -> f64 {
        match kind {
            ParamKind::Length => self.length.to_si(),
            ParamKind::Angle => self.angle.to_si(),
            ParamKind::Ratio | ParamKind::Pixels => 1.0,
        }
    }
}

/// How a tied parameter follows its root.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum TieRelation {
    /// `param = to`.
    Equal,
    /// `param = -to`.
    Opposite,
}

impl TieRelation {
    /// +1 or -1.
    pub fn sign(self) -> f64 {
        match self {
            TieRelation::Equal => 1.0,
            TieRelation::Opposite => -1.0,
        }
    }
}

/// A symmetric pair the full calibration keeps tied: `param = sign * to`, one search dimension.
#[derive(Clone, Debug, PartialEq)]
pub struct Tie {
    /// The dependent slot.
    pub param: usize,
    /// The root slot it follows.
    pub to: usize,
    /// Equal or opposite.
    pub relation: TieRelation,
}

/// A named parameter set of a robot.
#[derive(Clone, Debug, PartialEq)]
pub struct ParamSet {
    /// The values, SI.
    pub params: Params,
    /// Where the numbers come from (e.g. "Table 3").
    pub source: Option<String>,
}

/// A loaded, validated robot file.
#[derive(Clone, Debug)]
pub struct Robot {
    /// The rig structure.
    pub rig: Rig,
    /// Free text about the robot.
    pub description: Option<String>,
    /// The units the file was written in (used again when writing it back).
    pub units: Units,
    /// Each arm's fixture (ball) radius, m, in arm order.
    pub fixture_radii: Vec<f64>,
    /// Each arm's hand and the fixture's handle and guard, as geometry for a simulated scene, in
    /// arm order (see [`Robot::end_effector`]).
    pub end_effectors: Vec<super::end_effector::EndEffector>,
    /// The stereo head, if the file describes one (robots whose vision already gives 3-D points
    /// need none).
    pub stereo: Option<Stereo>,
    /// The named parameter sets.
    pub sets: BTreeMap<String, ParamSet>,
    /// The set used when none is named.
    pub default_set: String,
    /// Symmetric ties for full calibration.
    pub ties: Vec<Tie>,
    /// Slots full calibration leaves alone although the usual rule would free them.
    pub full_exclude: Vec<usize>,
    /// Notes kept from the file (rationales), written back unchanged.
    raw_notes: RawNotes,
    /// The file's top-level mounts, camera and fixture (DH slots zero).
    nominal: Params,
    /// Where it was loaded from, for messages.
    pub origin: String,
    /// The URDF it was imported from (`import-urdf` records it), which `export --urdf` rewrites.
    pub urdf: Option<super::urdf_import::UrdfSource>,
}

/// A robot file that could not be read or is invalid.
#[derive(Debug, thiserror::Error)]
pub enum RobotFileError {
    /// The file could not be read.
    #[error("cannot read robot file {path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// The file is not valid JSON for a robot, or a field has the wrong type or an unknown name.
    #[error("{origin}: field `{field}`: {message}")]
    Parse {
        /// The file.
        origin: String,
        /// The field path, e.g. `arm.joints[2].limits`.
        field: String,
        /// What is wrong.
        message: String,
    },
    /// The file parses but its content is inconsistent.
    #[error("{origin}: field `{field}`: {message}")]
    Invalid {
        /// The file.
        origin: String,
        /// The field path.
        field: String,
        /// What is wrong and how to fix it.
        message: String,
    },
    /// A parameter set was asked for that the file does not define.
    #[error("{origin}: no parameter set `{name}`; the file defines: {available}")]
    UnknownSet {
        /// The file.
        origin: String,
        /// The name asked for.
        name: String,
        /// The names it has.
        available: String,
    },
}

// ---------------------------------------------------------------------------------------------
// The on-disk form.

#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawRobot {
    name: String,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    description: Option<String>,
    units: Units,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    arm: Option<RawArm>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    arms: Option<indexmap::IndexMap<String, RawArm>>,
    head: RawHead,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    torso: Option<RawTorso>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    fixture: Option<RawFixture>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    end_effector: Option<super::end_effector::RawEndEffector>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    stereo: Option<RawStereo>,
    default_set: String,
    parameter_sets: BTreeMap<String, RawSet>,
    #[serde(default)]
    calibration: RawCalibration,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    urdf: Option<super::urdf_import::UrdfSource>,
}

/// A torso: joints between the body frame and the chains it carries (`carries`: arm names and
/// `head`), each of which is then mounted in the torso's last frame.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawTorso {
    joints: Vec<RawJoint>,
    mount: RawMount,
    carries: Vec<String>,
}

#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawArm {
    joints: Vec<RawJoint>,
    mount: RawMount,
    /// Only in `arms`: each arm's fixture (a one-arm file has it at the top level).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    fixture: Option<RawFixture>,
    /// Only in `arms`: this arm's hand, where it differs from the top-level `end_effector` (a
    /// mirrored arm holds its fixture in a mirrored hand).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    end_effector: Option<super::end_effector::RawEndEffector>,
}

#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawHead {
    joints: Vec<RawJoint>,
    mount: RawMount,
    camera: RawMount,
}

#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawJoint {
    name: String,
    #[serde(rename = "type")]
    kind: JointKind,
    limits: [f64; 2],
    #[serde(default, skip_serializing_if = "Option::is_none")]
    note: Option<String>,
}

#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawMount {
    xyz: [f64; 3],
    rpy: [f64; 3],
    #[serde(default, skip_serializing_if = "Option::is_none")]
    rationale: Option<String>,
}

#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawFixture {
    point: [f64; 3],
    /// The target frame's rotation in the hand frame, roll-pitch-yaw in the file's angle unit
    /// (a board or tag whose orientation is measured; a ball has none). Default zero.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    rpy: Option<[f64; 3]>,
    radius: f64,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    rationale: Option<String>,
}

#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawStereo {
    width: u32,
    height: u32,
    fx: f64,
    fy: f64,
    cx: f64,
    cy: f64,
    baseline: f64,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    matcher_window_px: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    matcher: Option<super::camera::StereoMatcher>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    rationale: Option<String>,
}

#[derive(Clone, Debug, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawRows {
    #[serde(default, skip_serializing_if = "Option::is_none")]
    theta: Option<Vec<f64>>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    d: Option<Vec<f64>>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    alpha: Option<Vec<f64>>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    a: Option<Vec<f64>>,
}

impl RawRows {
    fn row(&self, f: DhField) -> Option<&Vec<f64>> {
        match f {
            DhField::Theta => self.theta.as_ref(),
            DhField::D => self.d.as_ref(),
            DhField::Alpha => self.alpha.as_ref(),
            DhField::A => self.a.as_ref(),
        }
    }
}

/// A parameter set: `base`, `source`, `values`, and the DH rows of each chain under the chain's
/// name (`arm` and `head` in a one-arm file; `right`, `left`, `head` in a file with `arms`).
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
struct RawSet {
    #[serde(default, skip_serializing_if = "Option::is_none")]
    base: Option<String>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    source: Option<String>,
    #[serde(flatten)]
    rows: indexmap::IndexMap<String, RawRows>,
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    values: BTreeMap<String, f64>,
}

#[derive(Clone, Debug, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawCalibration {
    #[serde(default)]
    ties: Vec<RawTie>,
    #[serde(default)]
    full_exclude: Vec<String>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    rationale: Option<String>,
}

#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawTie {
    param: String,
    to: String,
    relation: TieRelation,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    note: Option<String>,
}

/// The free text of a file that has no meaning to the program but must survive a rewrite.
#[derive(Clone, Debug, Default)]
struct RawNotes {
    end_effector: Option<super::end_effector::RawEndEffector>,
    arm_end_effectors: Vec<Option<super::end_effector::RawEndEffector>>,
    joint_notes: BTreeMap<String, String>,
    mount_rationale: BTreeMap<String, String>,
    fixture_rationale: Vec<Option<String>>,
    /// Whether the file named its arms (`arms`) rather than giving one `arm`.
    named_arms: bool,
    stereo_rationale: Option<String>,
    calibration_rationale: Option<String>,
    tie_notes: Vec<Option<String>>,
}

// ---------------------------------------------------------------------------------------------

struct Ctx<'a> {
    origin: &'a str,
}

impl Ctx<'_> {
    fn invalid(&self, field: impl Into<String>, message: impl Into<String>) -> RobotFileError {
        RobotFileError::Invalid {
            origin: self.origin.to_string(),
            field: field.into(),
            message: message.into(),
        }
    }

    fn finite(&self, field: impl Fn() -> String, v: f64) -> Result<f64, RobotFileError> {
        if v.is_finite() {
            Ok(v)
        } else {
            Err(self.invalid(field(), format!("{v} is not a finite number")))
        }
    }
}

impl Robot {
    /// Loads and validates a robot file.
    pub fn load(path: impl AsRef<Path>) -> Result<Robot, RobotFileError> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path).map_err(|source| RobotFileError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        Robot::from_json(&text, &path.display().to_string())
    }

    /// Parses and validates a robot file's text; `origin` names it in messages.
    pub fn from_json(text: &str, origin: &str) -> Result<Robot, RobotFileError> {
        let de = &mut serde_json::Deserializer::from_str(text);
        let raw: RawRobot = serde_path_to_error::deserialize(de).map_err(|e| {
            let field = e.path().to_string();
            RobotFileError::Parse {
                origin: origin.to_string(),
                field: if field == "." {
                    "(top level)".into()
                } else {
                    field
                },
                message: e.into_inner().to_string(),
            }
        })?;
        Robot::from_raw(raw, origin)
    }

    fn from_raw(raw: RawRobot, origin: &str) -> Result<Robot, RobotFileError> {
        let cx = Ctx { origin };
        let units = raw.units;
        let (ls, as_) = (units.length.to_si(), units.angle.to_si());
        let arms = file_arms(&cx, &raw)?;
        let rig = build_rig(&cx, &raw, &arms, ls, as_)?;
        let (nominal, radii) = nominal_of(&cx, &raw, &arms, &rig, ls, as_)?;
        let stereo = stereo_of(&cx, &raw, ls)?;
        let rig = match &stereo {
            Some(st) => rig.with_stereo(st.intrinsics.fx, st.baseline),
            None => rig,
        };
        let sets = resolve_sets(&cx, &rig, &units, &nominal, &raw.parameter_sets)?;
        if !sets.contains_key(&raw.default_set) {
            return Err(cx.invalid(
                "default_set",
                format!(
                    "`{}` is not one of the parameter sets ({})",
                    raw.default_set,
                    sets.keys().cloned().collect::<Vec<_>>().join(", ")
                ),
            ));
        }
        let (ties, full_exclude) = ties_of(&cx, &raw, &rig)?;
        let end_effectors = end_effectors_of(&cx, &raw, &arms, &rig, &nominal, ls)?;
        let notes = notes_of(&raw, &arms, &rig);
        check_urdf(&cx, &raw, &rig, &sets)?;
        Ok(Robot {
            rig,
            description: raw.description,
            units,
            fixture_radii: radii,
            end_effectors,
            stereo,
            sets,
            default_set: raw.default_set,
            ties,
            full_exclude,
            raw_notes: notes,
            nominal,
            origin: origin.to_string(),
            urdf: raw.urdf,
        })
    }

    /// Arm 0's fixture (ball) radius, m (the only one of a one-arm robot).
    pub fn fixture_radius(&self) -> f64 {
        self.fixture_radii[0]
    }

    /// Arm `arm`'s hand and fixture geometry (arm 0's for an index past the last arm).
    pub fn end_effector(&self, arm: usize) -> &super::end_effector::EndEffector {
        self.end_effectors
            .get(arm)
            .unwrap_or(&self.end_effectors[0])
    }

    /// A parameter set by name (`None`: the file's default set).
    pub fn set(&self, name: Option<&str>) -> Result<&ParamSet, RobotFileError> {
        let name = name.unwrap_or(&self.default_set);
        self.sets
            .get(name)
            .ok_or_else(|| RobotFileError::UnknownSet {
                origin: self.origin.clone(),
                name: name.to_string(),
                available: self.sets.keys().cloned().collect::<Vec<_>>().join(", "),
            })
    }

    /// The parameters of a set by name (`None`: the default set).
    pub fn params(&self, name: Option<&str>) -> Result<&Params, RobotFileError> {
        self.set(name).map(|s| &s.params)
    }

    /// The file's top-level mounts, camera and fixture (DH slots zero): what a set without `values`
    /// overrides has.
    pub fn nominal(&self) -> &Params {
        &self.nominal
    }

    /// Writes the robot back as a robot file in its own units: every set fully resolved
    /// (all DH rows, plus `values` for mount, camera and fixture slots that differ from the top level).
    pub fn to_json(&self) -> String {
        let rig = &self.rig;
        let units = self.units;
        let names = |i: usize| rig.layout()[i].name.clone();
        let one_arm = !self.raw_notes.named_arms && rig.n_arms() == 1;
        let raw_arm = |k: usize, with_fixture: bool| RawArm {
            joints: self.raw_joints(ChainId::Arm(k)),
            mount: self.raw_mount(MountId::Arm(k)),
            fixture: with_fixture.then(|| self.raw_fixture(k)),
            end_effector: self.raw_notes.arm_end_effectors.get(k).cloned().flatten(),
        };
        let raw = RawRobot {
            name: rig.name().to_string(),
            description: self.description.clone(),
            units,
            arm: one_arm.then(|| raw_arm(0, false)),
            arms: (!one_arm).then(|| {
                (0..rig.n_arms())
                    .map(|k| {
                        (
                            rig.chain_name(ChainId::Arm(k)).to_string(),
                            raw_arm(k, true),
                        )
                    })
                    .collect()
            }),
            head: RawHead {
                joints: self.raw_joints(ChainId::Head),
                mount: self.raw_mount(MountId::HeadMount),
                camera: self.raw_mount(MountId::Camera),
            },
            torso: (!rig.joints(ChainId::Torso).is_empty()).then(|| RawTorso {
                joints: self.raw_joints(ChainId::Torso),
                mount: self.raw_mount(MountId::Torso),
                carries: rig
                    .chains()
                    .into_iter()
                    .filter(|&c| rig.on_torso(c))
                    .map(|c| rig.chain_name(c).to_string())
                    .collect(),
            }),
            fixture: one_arm.then(|| self.raw_fixture(0)),
            end_effector: self.raw_notes.end_effector.clone(),
            stereo: self.stereo.map(|st| RawStereo {
                width: st.intrinsics.width,
                height: st.intrinsics.height,
                fx: st.intrinsics.fx,
                fy: st.intrinsics.fy,
                cx: st.intrinsics.cx,
                cy: st.intrinsics.cy,
                baseline: st.baseline / units.length.to_si(),
                matcher_window_px: st.matcher_window_px,
                matcher: st.matcher,
                rationale: self.raw_notes.stereo_rationale.clone(),
            }),
            default_set: self.default_set.clone(),
            parameter_sets: self.raw_sets(),
            calibration: RawCalibration {
                ties: self
                    .ties
                    .iter()
                    .enumerate()
                    .map(|(k, t)| RawTie {
                        param: names(t.param),
                        to: names(t.to),
                        relation: t.relation,
                        note: self.raw_notes.tie_notes.get(k).cloned().flatten(),
                    })
                    .collect(),
                full_exclude: self.full_exclude.iter().map(|&i| names(i)).collect(),
                rationale: self.raw_notes.calibration_rationale.clone(),
            },
            urdf: self.urdf.clone(),
        };
        let mut s = serde_json::to_string_pretty(&raw).expect("a robot always serialises");
        s.push('\n');
        s
    }

    /// A chain's joints as the file writes them.
    fn raw_joints(&self, chain: ChainId) -> Vec<RawJoint> {
        self.rig
            .joints(chain)
            .iter()
            .map(|j| self.raw_joint(j))
            .collect()
    }

    /// A joint as the file writes it, in the file's units.
    fn raw_joint(&self, j: &Joint) -> RawJoint {
        let units = self.units;
        let s = match j.kind {
            JointKind::Revolute => units.angle.to_si(),
            JointKind::Prismatic => units.length.to_si(),
        };
        RawJoint {
            name: j.name.clone(),
            kind: j.kind,
            limits: [j.lower / s, j.upper / s],
            note: self.raw_notes.joint_notes.get(&j.name).cloned(),
        }
    }

    /// A mount as the file writes it (the nominal values), in the file's units.
    fn raw_mount(&self, m: MountId) -> RawMount {
        let (rig, units, nominal) = (&self.rig, self.units, self.nominal());
        let (xyz, rpy) = nominal.mount(rig, m);
        RawMount {
            xyz: xyz.map(|v| v / units.length.to_si()),
            rpy: rpy.map(|v| v / units.angle.to_si()),
            rationale: self
                .raw_notes
                .mount_rationale
                .get(&rig.mount_name(m))
                .cloned(),
        }
    }

    /// Arm `k`'s fixture as the file writes it (the nominal values), in the file's units.
    fn raw_fixture(&self, k: usize) -> RawFixture {
        let (rig, units, nominal) = (&self.rig, self.units, self.nominal());
        let fixture = nominal.fixture_of(rig, k);
        let fo = rig.fixture_offset_of(k);
        let rpy = [nominal[fo + 3], nominal[fo + 4], nominal[fo + 5]];
        RawFixture {
            point: [fixture.x, fixture.y, fixture.z].map(|v| v / units.length.to_si()),
            rpy: rpy
                .iter()
                .any(|v| *v != 0.0)
                .then(|| rpy.map(|v| v / units.angle.to_si())),
            radius: self.fixture_radii[k] / units.length.to_si(),
            rationale: self.raw_notes.fixture_rationale.get(k).cloned().flatten(),
        }
    }

    /// Every parameter set fully resolved: all DH rows, and `values` for the slots that differ
    /// from the nominal ones, in the file's units.
    fn raw_sets(&self) -> BTreeMap<String, RawSet> {
        let (rig, units, nominal) = (&self.rig, self.units, self.nominal());
        let scale = |i: usize| units.scale(rig.layout()[i].kind);
        let mut sets = BTreeMap::new();
        for (name, set) in &self.sets {
            let rows = |chain: ChainId| {
                let n = rig.joints(chain).len();
                let row = |f: DhField| {
                    Some(
                        (0..n)
                            .map(|l| {
                                let i = rig.dh_index(chain, l, f);
                                set.params[i] / scale(i)
                            })
                            .collect(),
                    )
                };
                RawRows {
                    theta: row(DhField::Theta),
                    d: row(DhField::D),
                    alpha: row(DhField::Alpha),
                    a: row(DhField::A),
                }
            };
            let mut values = BTreeMap::new();
            for (i, info) in rig.layout().iter().enumerate() {
                if !matches!(info.role, ParamRole::Dh { .. }) && set.params[i] != nominal[i] {
                    values.insert(info.name.clone(), set.params[i] / scale(i));
                }
            }
            sets.insert(
                name.clone(),
                RawSet {
                    base: None,
                    source: set.source.clone(),
                    rows: rig
                        .dh_chains()
                        .into_iter()
                        .map(|c| (rig.chain_name(c).to_string(), rows(c)))
                        .collect(),
                    values,
                },
            );
        }
        sets
    }

    /// A value of a slot converted to the file's units (cm / deg for the paper's robots).
    pub fn to_file_units(&self, slot: usize, si: f64) -> f64 {
        si / self.units.scale(self.rig.layout()[slot].kind)
    }
}

/// Resolves every set (with `base` inheritance) into full SI parameter vectors.
/// An arm as the file gives it: its name, its path in the file (`arm` or `arms.NAME`), the arm,
/// its fixture and the fixture's path.
type FileArm<'r> = (String, String, &'r RawArm, &'r RawFixture, String);

/// The arms, in file order, each with its file path (`arm` or `arms.NAME`) and fixture.
fn file_arms<'r>(cx: &Ctx, raw: &'r RawRobot) -> Result<Vec<FileArm<'r>>, RobotFileError> {
    Ok(match (&raw.arm, &raw.arms, &raw.fixture) {
        (Some(arm), None, Some(fixture)) => {
            if arm.fixture.is_some() {
                return Err(cx.invalid(
                    "arm.fixture",
                    "a one-arm file gives its fixture at the top level (`fixture`)",
                ));
            }
            vec![("arm".into(), "arm".into(), arm, fixture, "fixture".into())]
        }
        (Some(_), None, None) => {
            return Err(cx.invalid("fixture", "missing: the ball the arm holds"))
        }
        (None, Some(arms), None) if !arms.is_empty() => {
            let mut out = Vec::new();
            for (name, arm) in arms {
                let path = format!("arms.{name}");
                let Some(fixture) = &arm.fixture else {
                    return Err(cx.invalid(
                        format!("{path}.fixture"),
                        "missing: each arm of `arms` gives the ball it holds",
                    ));
                };
                out.push((
                    name.clone(),
                    path.clone(),
                    arm,
                    fixture,
                    format!("{path}.fixture"),
                ));
            }
            out
        }
        (None, Some(_), Some(_)) => {
            return Err(cx.invalid(
                "fixture",
                "a file with `arms` gives each arm's fixture inside it (`arms.NAME.fixture`)",
            ))
        }
        (Some(_), Some(_), _) => {
            return Err(cx.invalid("arms", "give either `arm` (one arm) or `arms`, not both"))
        }
        _ => {
            return Err(cx.invalid(
                "arm",
                "missing: give `arm` (one arm) or `arms` (`{\"right\": {...}, \"left\": {...}}`)",
            ))
        }
    })
}

/// A chain's joints (`path` its field), limits in SI units.
fn joints_of(
    cx: &Ctx,
    path: &str,
    list: &[RawJoint],
    ls: f64,
    as_: f64,
) -> Result<Vec<Joint>, RobotFileError> {
    let mut out = Vec::new();
    for (i, j) in list.iter().enumerate() {
        let field = |what: &str| format!("{path}.joints[{i}].{what}");
        let scale = match j.kind {
            JointKind::Revolute => as_,
            JointKind::Prismatic => ls,
        };
        let lo = cx.finite(|| field("limits"), j.limits[0])?;
        let hi = cx.finite(|| field("limits"), j.limits[1])?;
        if lo > hi {
            return Err(cx.invalid(
                field("limits"),
                format!("lower limit {lo} is above upper limit {hi}; write [lower, upper]"),
            ));
        }
        out.push(Joint {
            name: j.name.clone(),
            kind: j.kind,
            lower: lo * scale,
            upper: hi * scale,
        });
    }
    Ok(out)
}

/// The rig: the torso and what it carries, the arms' and the head's joints.
fn build_rig(
    cx: &Ctx,
    raw: &RawRobot,
    arms: &[FileArm],
    ls: f64,
    as_: f64,
) -> Result<Rig, RobotFileError> {
    let named_arms = raw.arms.is_some();
    let (torso, carries) = match &raw.torso {
        None => (Vec::new(), Vec::new()),
        Some(t) => {
            let js = joints_of(cx, "torso", &t.joints, ls, as_)?;
            if js.is_empty() {
                return Err(cx.invalid("torso.joints", "a torso needs at least one joint"));
            }
            for (i, c) in t.carries.iter().enumerate() {
                if c != "head" && !arms.iter().any(|a| &a.0 == c) {
                    return Err(cx.invalid(
                        format!("torso.carries[{i}]"),
                        format!("`{c}` is not a chain of this robot: name arms and `head`"),
                    ));
                }
            }
            (js, t.carries.clone())
        }
    };
    let mut chains = Vec::new();
    for (name, path, arm, _, _) in arms {
        let js = joints_of(cx, path, &arm.joints, ls, as_)?;
        if js.is_empty() {
            return Err(cx.invalid(format!("{path}.joints"), "an arm needs at least one joint"));
        }
        chains.push((name.clone(), js, carries.contains(name)));
    }
    let head = joints_of(cx, "head", &raw.head.joints, ls, as_)?;
    let head_on_torso = carries.iter().any(|c| c == "head");
    Rig::with_torso(raw.name.clone(), torso, chains, head, head_on_torso).map_err(|m| {
        cx.invalid(
            if raw.torso.is_some() {
                "torso"
            } else if named_arms {
                "arms"
            } else {
                "joints"
            },
            m,
        )
    })
}

/// The nominal values every set starts from (mounts, camera, fixtures; DH rows come from the
/// sets) and each arm's ball radius, SI units.
fn nominal_of(
    cx: &Ctx,
    raw: &RawRobot,
    arms: &[FileArm],
    rig: &Rig,
    ls: f64,
    as_: f64,
) -> Result<(Params, Vec<f64>), RobotFileError> {
    let mut nominal = rig.zero_params();
    let mut mounts: Vec<(MountId, &RawMount, String)> = arms
        .iter()
        .enumerate()
        .map(|(k, (_, path, arm, _, _))| (MountId::Arm(k), &arm.mount, format!("{path}.mount")))
        .collect();
    mounts.push((MountId::HeadMount, &raw.head.mount, "head.mount".into()));
    if let Some(t) = &raw.torso {
        mounts.push((MountId::Torso, &t.mount, "torso.mount".into()));
    }
    mounts.push((MountId::Camera, &raw.head.camera, "head.camera".into()));
    for (mount, m, field) in &mounts {
        let o = rig.mount_offset(*mount);
        for k in 0..3 {
            nominal[o + k] = cx.finite(|| format!("{field}.xyz"), m.xyz[k])? * ls;
            nominal[o + 3 + k] = cx.finite(|| format!("{field}.rpy"), m.rpy[k])? * as_;
        }
    }
    let mut radii = Vec::new();
    for (k, (_, _, _, fixture, path)) in arms.iter().enumerate() {
        let fo = rig.fixture_offset_of(k);
        for i in 0..3 {
            nominal[fo + i] = cx.finite(|| format!("{path}.point"), fixture.point[i])? * ls;
            if let Some(rpy) = &fixture.rpy {
                nominal[fo + 3 + i] = cx.finite(|| format!("{path}.rpy"), rpy[i])? * as_;
            }
        }
        let radius = cx.finite(|| format!("{path}.radius"), fixture.radius)? * ls;
        if radius <= 0.0 {
            return Err(cx.invalid(
                format!("{path}.radius"),
                format!("the ball radius must be positive, got {}", fixture.radius),
            ));
        }
        radii.push(radius);
    }
    Ok((nominal, radii))
}

/// The stereo head, when the file has one.
fn stereo_of(cx: &Ctx, raw: &RawRobot, ls: f64) -> Result<Option<Stereo>, RobotFileError> {
    Ok(match &raw.stereo {
        None => None,
        Some(st) => {
            let stereo = Stereo {
                intrinsics: Intrinsics {
                    width: st.width,
                    height: st.height,
                    fx: st.fx,
                    fy: st.fy,
                    cx: st.cx,
                    cy: st.cy,
                },
                baseline: st.baseline * ls,
                matcher_window_px: st.matcher_window_px,
                matcher: st.matcher,
            };
            stereo.validate().map_err(|m| cx.invalid("stereo", m))?;
            Some(stereo)
        }
    })
}

/// The calibration's ties (each to a root, once) and what the full calibration leaves out, as
/// parameter indices.
fn ties_of(cx: &Ctx, raw: &RawRobot, rig: &Rig) -> Result<(Vec<Tie>, Vec<usize>), RobotFileError> {
    let index = |field: String, name: &str| -> Result<usize, RobotFileError> {
        rig.param_index(name).ok_or_else(|| {
            cx.invalid(
                field,
                format!(
                    "`{name}` is not a parameter of this robot (names look like arm.theta1, \
                     head.d2, arm_mount.yaw, camera.x, fixture.z)"
                ),
            )
        })
    };
    let mut ties = Vec::new();
    for (i, t) in raw.calibration.ties.iter().enumerate() {
        let param = index(format!("calibration.ties[{i}].param"), &t.param)?;
        let to = index(format!("calibration.ties[{i}].to"), &t.to)?;
        if param == to {
            return Err(cx.invalid(
                format!("calibration.ties[{i}]"),
                format!("`{}` is tied to itself", t.param),
            ));
        }
        if rig.layout()[param].kind != rig.layout()[to].kind {
            return Err(cx.invalid(
                format!("calibration.ties[{i}]"),
                format!(
                    "`{}` and `{}` are not both lengths or both angles",
                    t.param, t.to
                ),
            ));
        }
        ties.push(Tie {
            param,
            to,
            relation: t.relation,
        });
    }
    for (i, t) in ties.iter().enumerate() {
        if ties.iter().any(|o| o.param == t.to) {
            return Err(cx.invalid(
                format!("calibration.ties[{i}].to"),
                format!(
                    "`{}` is itself tied to another parameter; tie `{}` to the root instead",
                    rig.layout()[t.to].name,
                    rig.layout()[t.param].name
                ),
            ));
        }
        if ties[..i].iter().any(|o| o.param == t.param) {
            return Err(cx.invalid(
                format!("calibration.ties[{i}].param"),
                format!("`{}` is tied twice", rig.layout()[t.param].name),
            ));
        }
    }
    let mut full_exclude = Vec::new();
    for (i, name) in raw.calibration.full_exclude.iter().enumerate() {
        full_exclude.push(index(format!("calibration.full_exclude[{i}]"), name)?);
    }
    Ok((ties, full_exclude))
}

/// What the file says beside its numbers (notes, rationales, the hands as written), kept to
/// write it back.
fn notes_of(raw: &RawRobot, arms: &[FileArm], rig: &Rig) -> RawNotes {
    let named_arms = raw.arms.is_some();
    let mut notes = RawNotes::default();
    for (_, _, arm, _, _) in arms {
        for j in &arm.joints {
            if let Some(n) = &j.note {
                notes.joint_notes.insert(j.name.clone(), n.clone());
            }
        }
    }
    let torso_joints = raw.torso.iter().flat_map(|t| &t.joints);
    for j in raw.head.joints.iter().chain(torso_joints) {
        if let Some(n) = &j.note {
            notes.joint_notes.insert(j.name.clone(), n.clone());
        }
    }
    if let Some(r) = raw.torso.as_ref().and_then(|t| t.mount.rationale.as_ref()) {
        notes
            .mount_rationale
            .insert("torso_mount".to_string(), r.clone());
    }
    for (k, (_, _, arm, _, _)) in arms.iter().enumerate() {
        if let Some(r) = &arm.mount.rationale {
            notes
                .mount_rationale
                .insert(rig.mount_name(MountId::Arm(k)), r.clone());
        }
    }
    for (key, m) in [
        ("head_mount", &raw.head.mount),
        ("camera", &raw.head.camera),
    ] {
        if let Some(r) = &m.rationale {
            notes.mount_rationale.insert(key.to_string(), r.clone());
        }
    }
    notes.fixture_rationale = arms.iter().map(|a| a.3.rationale.clone()).collect();
    notes.named_arms = named_arms;
    notes.end_effector = raw.end_effector.clone();
    notes.arm_end_effectors = arms.iter().map(|a| a.2.end_effector.clone()).collect();
    notes.calibration_rationale = raw.calibration.rationale.clone();
    notes.stereo_rationale = raw.stereo.as_ref().and_then(|s| s.rationale.clone());
    notes.tie_notes = raw
        .calibration
        .ties
        .iter()
        .map(|t| t.note.clone())
        .collect();
    notes
}

/// Each arm's hand: its own, else the file's, else the default about its fixture.
fn end_effectors_of(
    cx: &Ctx,
    raw: &RawRobot,
    arms: &[FileArm],
    rig: &Rig,
    nominal: &Params,
    ls: f64,
) -> Result<Vec<super::end_effector::EndEffector>, RobotFileError> {
    let named_arms = raw.arms.is_some();
    // Each arm's hand: its own, else the file's, else the default about its fixture.
    let mut end_effectors = Vec::new();
    for (k, (_, path, arm, _, _)) in arms.iter().enumerate() {
        if arm.end_effector.is_some() && !named_arms {
            return Err(cx.invalid(
                "arm.end_effector",
                "a one-arm file gives its hand at the top level (`end_effector`)",
            ));
        }
        let fo = rig.fixture_offset_of(k);
        end_effectors.push(match (&arm.end_effector, &raw.end_effector) {
            (Some(e), _) => e
                .resolve(ls)
                .map_err(|(f, m)| cx.invalid(format!("{path}.{f}"), m))?,
            (None, Some(e)) => e.resolve(ls).map_err(|(f, m)| cx.invalid(&f, m))?,
            (None, None) => super::end_effector::EndEffector::default_for(&Vector3::new(
                nominal[fo],
                nominal[fo + 1],
                nominal[fo + 2],
            )),
        });
    }
    Ok(end_effectors)
}

/// The URDF the file came from, if it says: a known set, its arms named once each, a head where
/// the file has one.
fn check_urdf(
    cx: &Ctx,
    raw: &RawRobot,
    rig: &Rig,
    sets: &BTreeMap<String, ParamSet>,
) -> Result<(), RobotFileError> {
    if let Some(u) = &raw.urdf {
        if !sets.contains_key(&u.set) {
            return Err(cx.invalid(
                "urdf.set",
                format!("`{}`: no parameter set of that name (the set whose kinematics equal the URDF's)", u.set),
            ));
        }
        for a in &u.arms {
            if rig.arm_index(&a.name).is_none() {
                return Err(cx.invalid(
                    "urdf.arms",
                    format!("no arm named `{}` in this file", a.name),
                ));
            }
        }
        if let Some((_, a)) = u
            .arms
            .iter()
            .enumerate()
            .find(|(i, a)| u.arms[..*i].iter().any(|b| b.name == a.name))
        {
            return Err(cx.invalid("urdf.arms", format!("arm `{}` named twice", a.name)));
        }
        if u.head.is_none() && !rig.joints(ChainId::Head).is_empty() {
            return Err(cx.invalid(
                "urdf.head",
                "missing: the file's head has joints, so the URDF it came from has a head chain (give its base, tip and camera links)",
            ));
        }
        if u.arms.len() != rig.n_arms() {
            return Err(cx.invalid(
                "urdf.arms",
                format!(
                    "{} arm(s) named, the file has {}",
                    u.arms.len(),
                    rig.n_arms()
                ),
            ));
        }
    }
    Ok(())
}

fn resolve_sets(
    cx: &Ctx,
    rig: &Rig,
    units: &Units,
    nominal: &Params,
    raw: &BTreeMap<String, RawSet>,
) -> Result<BTreeMap<String, ParamSet>, RobotFileError> {
    if raw.is_empty() {
        return Err(cx.invalid(
            "parameter_sets",
            "the file defines no parameter set; add at least one with full arm and head rows",
        ));
    }
    let mut done: BTreeMap<String, ParamSet> = BTreeMap::new();
    // Resolve in dependency order; a set whose base is unresolved waits. Each pass resolves at least
    // one set or stops with a cycle / unknown base error.
    while done.len() < raw.len() {
        let mut progressed = false;
        for (name, set) in raw {
            if done.contains_key(name) {
                continue;
            }
            let field = format!("parameter_sets.{name}");
            let (mut params, complete) = match &set.base {
                None => (nominal.clone(), false),
                Some(b) if b == name => {
                    return Err(cx.invalid(format!("{field}.base"), "a set cannot be its own base"))
                }
                Some(b) => match done.get(b) {
                    Some(base) => (base.params.clone(), true),
                    None if raw.contains_key(b) => continue,
                    None => {
                        return Err(cx.invalid(
                            format!("{field}.base"),
                            format!(
                                "no parameter set `{b}` to start from (the file defines: {})",
                                raw.keys().cloned().collect::<Vec<_>>().join(", ")
                            ),
                        ))
                    }
                },
            };
            if let Some(key) = set.rows.keys().find(|k| rig.chain_by_name(k).is_none()) {
                return Err(cx.invalid(
                    format!("{field}.{key}"),
                    format!(
                        "`{key}` is not a chain of this robot; rows are given per chain: {}",
                        rig.dh_chains()
                            .into_iter()
                            .map(|c| rig.chain_name(c).to_string())
                            .collect::<Vec<_>>()
                            .join(", ")
                    ),
                ));
            }
            for chain in rig.dh_chains() {
                let cname = rig.chain_name(chain);
                let rows = set.rows.get(cname);
                let n = rig.joints(chain).len();
                for f in DhField::ALL {
                    let row = rows.and_then(|r| r.row(f));
                    let rf = format!("{field}.{cname}.{}", f.as_str());
                    match row {
                        Some(row) => {
                            if row.len() != n {
                                return Err(cx.invalid(
                                    rf,
                                    format!(
                                        "has {} values but the {cname} chain has {n} joints",
                                        row.len(),
                                    ),
                                ));
                            }
                            for (l, v) in row.iter().enumerate() {
                                let v = cx.finite(|| format!("{rf}[{l}]"), *v)?;
                                params[rig.dh_index(chain, l, f)] = v * units.scale(f.kind());
                            }
                        }
                        None if !complete && n > 0 => {
                            return Err(cx.invalid(
                                rf,
                                "missing: a set without `base` must give every DH row \
                                 (theta, d, alpha, a) of every chain",
                            ))
                        }
                        None => {}
                    }
                }
            }
            for (pname, v) in &set.values {
                let i = rig.param_index(pname).ok_or_else(|| {
                    cx.invalid(
                        format!("{field}.values.{pname}"),
                        format!("`{pname}` is not a parameter of this robot"),
                    )
                })?;
                let v = cx.finite(|| format!("{field}.values.{pname}"), *v)?;
                params[i] = v * units.scale(rig.layout()[i].kind);
            }
            done.insert(
                name.clone(),
                ParamSet {
                    params,
                    source: set.source.clone(),
                },
            );
            progressed = true;
        }
        if !progressed {
            let stuck: Vec<_> = raw
                .keys()
                .filter(|k| !done.contains_key(*k))
                .cloned()
                .collect();
            return Err(cx.invalid(
                format!("parameter_sets.{}.base", stuck[0]),
                format!("the `base` links form a cycle: {}", stuck.join(" -> ")),
            ));
        }
    }
    Ok(done)
}
