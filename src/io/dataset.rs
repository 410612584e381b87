//! Datasets on disk: what a robot logs for calibration.
//!
//! ```text
//! DIR/dataset.json      the index: robot, camera, units, and per pose the joint readings and depth files
//! DIR/depth/ID.png      depth, 16-bit PNG in millimetres, 0 = no data (as RealSense / Kinect tools write)
//! DIR/depth/ID.tiff     depth, 32-bit float TIFF in metres, NaN = no data (lossless)
//! DIR/detections.json   the ball found in each depth image (written by `handeye detect` or `simulate`)
//! DIR/truth.json        simulation only: the true parameters, joints and fixture positions
//! ```
//!
//! Joint readings are in the index's `units` (radians unless it says degrees); every position is in
//! metres in the left camera's optical frame (OpenCV: x right, y down, z forward).

use super::{read_json, IoError};
use crate::base::{Observation, Skipped};
use crate::robot::{AngleUnit, Intrinsics, Stereo, Units};
use nalgebra::{Matrix3, Vector3};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// Format tag of `dataset.json`.
pub const DATASET_FORMAT: &str = "handeye-dataset/1";
/// Format tag of `detections.json`.
pub const DETECTIONS_FORMAT: &str = "handeye-detections/1";

/// The stereo camera as a dataset records it (lengths in metres).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraRecord {
    /// Image width, px.
    pub width: u32,
    /// Image height, px.
    pub height: u32,
    /// Focal length x, px.
    pub fx: f64,
    /// Focal length y, px.
    pub fy: f64,
    /// Principal point column, px.
    pub cx: f64,
    /// Principal point row, px.
    pub cy: f64,
    /// Stereo baseline, m.
    pub baseline_m: f64,
    /// The stereo matcher's window, px, if known (its depth noise is correlated over it).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub matcher_window_px: Option<f64>,
    /// The stereo software, if known.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub matcher: Option<crate::robot::StereoMatcher>,
}

impl CameraRecord {
    /// From the robot's stereo model.
    pub fn from_stereo(s: &Stereo) -> CameraRecord {
        let k = s.intrinsics;
        CameraRecord {
            width: k.width,
            height: k.height,
            fx: k.fx,
            fy: k.fy,
            cx: k.cx,
            cy: k.cy,
            baseline_m: s.baseline,
            matcher_window_px: s.matcher_window_px,
            matcher: s.matcher,
        }
    }

    /// As the stereo model.
    pub fn stereo(&self) -> Stereo {
        Stereo {
            intrinsics: Intrinsics {
                width: self.width,
                height: self.height,
                fx: self.fx,
                fy: self.fy,
                cx: self.cx,
                cy: self.cy,
            },
            baseline: self.baseline_m,
            matcher_window_px: self.matcher_window_px,
            matcher: self.matcher,
        }
    }
}

/// One pose of a dataset.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PoseRecord {
    /// Pose id, unique in the dataset.
    pub id: String,
    /// Arm joint readings (the index's angle unit; metres for prismatic joints). A robot with
    /// several arms gives `q_arms` instead.
    #[serde(default)]
    pub q_arm: Vec<f64>,
    /// Every arm's readings by arm name (`{"right": [...], "left": [...]}`), for a robot with
    /// several arms.
    #[serde(default, skip_serializing_if = "indexmap::IndexMap::is_empty")]
    pub q_arms: indexmap::IndexMap<String, Vec<f64>>,
    /// Head joint readings.
    pub q_head: Vec<f64>,
    /// Depth image, 16-bit PNG in mm, relative to the dataset directory.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub depth_png: Option<String>,
    /// Depth image, 32-bit float TIFF in m, relative to the dataset directory.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub depth_tiff: Option<String>,
}

/// `dataset.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DatasetIndex {
    /// Always [`DATASET_FORMAT`].
    pub format: String,
    /// The robot's name (as in its robot file).
    pub robot: String,
    /// Free text.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub description: Option<String>,
    /// Units of the joint readings (length unit: prismatic joints).
    pub units: Units,
    /// The stereo camera the depth images come from.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub camera: Option<CameraRecord>,
    /// The fixture's radius, m.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fixture_radius_m: Option<f64>,
    /// The poses.
    pub poses: Vec<PoseRecord>,
}

/// A loaded dataset: the index and where it lives.
#[derive(Clone, Debug, PartialEq)]
pub struct Dataset {
    /// The directory holding `dataset.json`.
    pub dir: PathBuf,
    /// The index.
    pub index: DatasetIndex,
}

/// One detection result.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DetectionRecord {
    /// Pose id.
    pub id: String,
    /// Whether the ball was found.
    pub found: bool,
    /// Its centre in the eye frame, m.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub center_m: Option<[f64; 3]>,
    /// The centre's covariance, m^2.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub covariance_m2: Option<[[f64; 3]; 3]>,
    /// Inlier pixels of the fit.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub inliers: Option<usize>,
    /// RMS of the fit's residuals, m.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rms_m: Option<f64>,
    /// The free-radius fit's radius and its standard deviation, m (absent in older files).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub radius_m: Option<[f64; 2]>,
    /// Why not found.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub reason: Option<String>,
    /// Whose ball: the arm's name, for a robot with several arms (a pose may have a record per
    /// arm whose ball was in view); absent: the only arm's.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fixture: Option<String>,
}

/// `detections.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DetectionsFile {
    /// Always [`DETECTIONS_FORMAT`].
    pub format: String,
    /// Which detector and preset produced them.
    pub detector: String,
    /// Per pose.
    pub poses: Vec<DetectionRecord>,
}

impl Dataset {
    /// Reads `DIR/dataset.json` (or the file itself if `path` is a file) and checks it.
    pub fn load(path: &Path) -> Result<Dataset, IoError> {
        let (dir, file) = if path.is_dir() {
            (path.to_path_buf(), path.join("dataset.json"))
        } else {
            (
                path.parent().map(Path::to_path_buf).unwrap_or_default(),
                path.to_path_buf(),
            )
        };
        let index: DatasetIndex = read_json(&file)?;
        let bad = |field: String, m: String| IoError::field(&file, field, m);
        if index.format != DATASET_FORMAT {
            return Err(bad(
                "format".into(),
                format!("is `{}`, expected `{DATASET_FORMAT}`", index.format),
            ));
        }
        if let Some(c) = &index.camera {
            c.stereo().validate().map_err(|m| bad("camera".into(), m))?;
        }
        if let Some(r) = index.fixture_radius_m {
            if !(r.is_finite() && r > 0.0) {
                return Err(bad(
                    "fixture_radius_m".into(),
                    format!("{r}: must be a positive length"),
                ));
            }
        }
        let mut seen = BTreeMap::new();
        for (i, p) in index.poses.iter().enumerate() {
            if let Some(j) = seen.insert(p.id.clone(), i) {
                return Err(bad(
                    format!("poses[{i}].id"),
                    format!(
                        "`{}` is also the id of poses[{j}]; ids must be unique",
                        p.id
                    ),
                ));
            }
        }
        Ok(Dataset { dir, index })
    }

    /// Writes `dataset.json` into `self.dir` (atomically).
    pub fn save(&self) -> Result<(), IoError> {
        super::write_json(&self.dir.join("dataset.json"), &self.index)
    }

    /// Joint readings of a pose in SI for arm 0 and the head of `robot`: a revolute joint's in
    /// the index's angle unit, a prismatic one's (a lift's) in its length unit.
    pub fn joints_si(&self, p: &PoseRecord, robot: &crate::robot::Robot) -> (Vec<f64>, Vec<f64>) {
        use crate::robot::ChainId;
        (
            self.readings_si(&p.q_arm, robot.rig.readings(ChainId::Arm(0))),
            self.readings_si(&p.q_head, robot.rig.readings(ChainId::Head)),
        )
    }

    /// Readings in the index's units to SI, joint by joint (`joints` the chain's readings).
    fn readings_si(&self, q: &[f64], joints: &[crate::robot::Joint]) -> Vec<f64> {
        let angle = match self.index.units.angle {
            AngleUnit::Rad => 1.0,
            AngleUnit::Deg => std::f64::consts::PI / 180.0,
        };
        let length = self.index.units.length.to_si();
        q.iter()
            .enumerate()
            .map(|(j, v)| match joints.get(j).map(|j| j.kind) {
                Some(crate::robot::JointKind::Prismatic) => v * length,
                _ => v * angle,
            })
            .collect()
    }

    /// A pose's readings in SI for `robot`: every arm's (in the robot's arm order) and the head's.
    /// A one-arm robot reads `q_arm`; a robot with several arms reads `q_arms` by name, which must
    /// name every arm.
    pub fn joints_of(
        &self,
        p: &PoseRecord,
        robot: &crate::robot::Robot,
    ) -> Result<(Vec<Vec<f64>>, Vec<f64>), String> {
        let (qa, qh) = self.joints_si(p, robot);
        let rig = &robot.rig;
        if p.q_arms.is_empty() {
            if rig.n_arms() > 1 {
                return Err(format!(
                    "pose {}: the robot has {} arms: give `q_arms` with the readings of each by name",
                    p.id,
                    rig.n_arms()
                ));
            }
            return Ok((vec![qa], qh));
        }
        if !p.q_arm.is_empty() {
            return Err(format!("pose {}: give `q_arm` or `q_arms`, not both", p.id));
        }
        if let Some(k) = p.q_arms.keys().find(|k| rig.arm_index(k).is_none()) {
            return Err(format!(
                "pose {}: q_arms.{k}: the robot has no arm `{k}`",
                p.id
            ));
        }
        let mut out = Vec::new();
        for arm in 0..rig.n_arms() {
            let name = rig.chain_name(crate::robot::ChainId::Arm(arm));
            let q = p
                .q_arms
                .get(name)
                .ok_or_else(|| format!("pose {}: q_arms has no readings for arm `{name}`", p.id))?;
            out.push(self.readings_si(q, rig.readings(crate::robot::ChainId::Arm(arm))));
        }
        Ok((out, qh))
    }

    /// The path of a file the index names, relative to the dataset directory.
    pub fn path_of(&self, rel: &str) -> PathBuf {
        self.dir.join(rel)
    }

    /// Reads `detections.json` next to the index, if there is one.
    pub fn load_detections(&self) -> Result<Option<DetectionsFile>, IoError> {
        let f = self.dir.join("detections.json");
        if !f.exists() {
            return Ok(None);
        }
        let d: DetectionsFile = read_json(&f)?;
        if d.format != DETECTIONS_FORMAT {
            return Err(IoError::field(
                &f,
                "format".into(),
                format!("is `{}`, expected `{DETECTIONS_FORMAT}`", d.format),
            ));
        }
        Ok(Some(d))
    }

    /// Observations from the poses and their detections (joined by id and fixture) for `robot`. A
    /// pose without a detection, or whose ball was not found, is skipped with the reason. With
    /// several arms, an observation's id is `POSE:ARM`.
    pub fn observations(
        &self,
        det: &DetectionsFile,
        robot: &crate::robot::Robot,
    ) -> (Vec<Observation>, Vec<Skipped>) {
        let rig = &robot.rig;
        let mut by_id: BTreeMap<&str, Vec<&DetectionRecord>> = BTreeMap::new();
        for d in &det.poses {
            by_id.entry(d.id.as_str()).or_default().push(d);
        }
        let mut obs = Vec::new();
        let mut skipped = Vec::new();
        for p in &self.index.poses {
            let (q_arms, q_head) = match self.joints_of(p, robot) {
                Ok(j) => j,
                Err(reason) => {
                    skipped.push(Skipped {
                        id: p.id.clone(),
                        reason,
                    });
                    continue;
                }
            };
            let Some(records) = by_id.get(p.id.as_str()) else {
                skipped.push(Skipped {
                    id: p.id.clone(),
                    reason: "no detection for this pose in detections.json".into(),
                });
                continue;
            };
            for d in records {
                let arm = match &d.fixture {
                    None => Some(0),
                    Some(name) => rig.arm_index(name),
                };
                let id = match &d.fixture {
                    Some(f) if rig.n_arms() > 1 => format!("{}:{f}", p.id),
                    _ => p.id.clone(),
                };
                let Some(arm) = arm else {
                    skipped.push(Skipped {
                        id,
                        reason: format!(
                            "the detection's fixture `{}` is not an arm of the robot",
                            d.fixture.as_deref().unwrap_or("")
                        ),
                    });
                    continue;
                };
                match (d.found, d.center_m) {
                    (false, _) => skipped.push(Skipped {
                        id,
                        reason: format!(
                            "ball not found: {}",
                            d.reason.as_deref().unwrap_or("no reason given")
                        ),
                    }),
                    (true, None) => skipped.push(Skipped {
                        id,
                        reason: "detection marked found but has no center_m".into(),
                    }),
                    (true, Some(c)) => obs.push(Observation {
                        rotation: None,
                        id,
                        arm,
                        radius: d.radius_m.map(|[r, s]| (r, s)),
                        q_arm: q_arms.get(arm).cloned().unwrap_or_default(),
                        q_head: q_head.clone(),
                        measured: Vector3::from(c),
                        covariance: d.covariance_m2.map(|m| Matrix3::from_fn(|r, c| m[r][c])),
                    }),
                }
            }
        }
        (obs, skipped)
    }
}
