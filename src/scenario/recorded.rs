//! A real robot's recorded sessions as a suite (`"kind": "recorded"`): no world, no seeds; the
//! sessions on disk are the data, and a published peer's figures on them are what to beat.
//!
//! The file names the robot, the sessions (CSV logs or dataset directories) with their roles
//! (`train`, `held_out`, `diagnostic`), the frames a new session refits (the target on the hand,
//! the camera mount), and the parameter sets to score: a set of the robot file, the same with a
//! vendor's joint offsets added, a calibration on the training session. Every set is scored on
//! every session by the leave-one-out re-registered error ([`crate::calib::reregister`]: the
//! kinematics kept, the frames refitted on the other poses, the left-out pose predicted) and, for
//! a calibrated set, by the error with its own frames kept. The checks: a set marked `beat_peer`
//! is at most the peer's figure on every held-out session, and every figure is within the
//! committed baseline's tolerance (none: not judged).

use super::baseline::{path_for, rewrite_command, Baseline, Worse};
use super::key::{Key, Metric, Subject};
use super::summary::Stat;
use super::verdict::{not_judged, Check, Kind, Verdict};
use super::ScenarioError;
use crate::calib::reregister::reregister;
use crate::calib::{calibrate, CalibOptions, Extras, Mode, Observation, Selection, Start};
use crate::robot::{DhField, JointKind, Params, Robot};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// A recorded-sessions suite file.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RecordedFile {
    /// Always `recorded` (a scenario file without `kind` is a simulated world).
    pub kind: String,
    /// Short name (reports, JUnit, the baseline's file name).
    pub name: String,
    /// What it scores and against whom.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub description: Option<String>,
    /// The robot file, relative to this file.
    pub robot: PathBuf,
    /// Where the sessions come from, under which licence.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub provenance: Option<String>,
    /// The sessions.
    pub sessions: Vec<SessionSpec>,
    /// The frames a session refits when it is re-registered.
    pub frames: FramesSpec,
    /// The parameter sets scored.
    pub sets: Vec<SetSpec>,
    /// The peer whose figures the sets quote.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub peer: Option<PeerSpec>,
}

/// One recorded session.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SessionSpec {
    /// Its id (the protocol's).
    pub id: String,
    /// A CSV log (joints in rad, the target in m in the eye frame) or a dataset directory,
    /// relative to this file.
    pub log: PathBuf,
    /// What it is for.
    pub role: Role,
    /// Anything a reader should know (the protocol's own role, how it differs).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub note: Option<String>,
}

/// What a session is for.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Role {
    /// Calibrations train on it.
    Train,
    /// Scored, and judged against the peer.
    HeldOut,
    /// Scored and reported only.
    Diagnostic,
}

impl Role {
    /// As the table prints it.
    pub fn as_str(self) -> &'static str {
        match self {
            Role::Train => "train",
            Role::HeldOut => "held out",
            Role::Diagnostic => "diagnostic",
        }
    }
}

/// The frames a re-registration refits.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FramesSpec {
    /// The target point on the hand.
    #[serde(default)]
    pub fixture: bool,
    /// The 6-DOF camera mount (the camera frame of a head with joints).
    #[serde(default)]
    pub camera_mount: bool,
}

/// A parameter set to score.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SetSpec {
    /// Short name (the baseline's keys).
    pub name: String,
    /// As the table prints it.
    pub label: String,
    /// The robot file's parameter set it starts from (default: the file's default set).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub start: Option<String>,
    /// Offsets added to joint readings, by joint name (rad; m for a prismatic joint), as a
    /// vendor's calibration gives them: the reading `q` counts as `q + offset`.
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub offsets: BTreeMap<String, f64>,
    /// Where the offsets come from.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub source: Option<String>,
    /// Calibrated on a session, from the start (and offsets).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub calibrate: Option<SetCalibration>,
    /// Calibrate with the measured target rotations too (6-D board poses; the target's rotation
    /// on the hand free). Default: positions only.
    #[serde(default)]
    pub rotations: bool,
    /// The peer's figure for its own counterpart of this set, per session id: the position error
    /// of its metric (the leave-one-out re-registration on 6-D poses), mm.
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub peer_mm: BTreeMap<String, f64>,
    /// The same metric's rotation error, mrad, where the peer gives it.
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub peer_mrad: BTreeMap<String, f64>,
    /// On every held-out session, the position error of the peer's metric is at most the peer's
    /// figure.
    #[serde(default)]
    pub beat_peer: bool,
}

/// A calibration on a training session.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SetCalibration {
    /// The session it trains on.
    pub train: String,
    /// Daily (joint offsets) or full.
    pub mode: Mode,
    /// The fixture, the camera mount, names to add or remove.
    #[serde(default)]
    pub extras: Extras,
}

/// The peer the figures are quoted from.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PeerSpec {
    /// Its name.
    pub name: String,
    /// Where it publishes the figures.
    pub source: String,
    /// Its metric, and how it differs from the one run here.
    pub metric: String,
}

/// A loaded suite: the file, the robot and each session's observations.
#[derive(Clone, Debug)]
pub struct RecordedSuite {
    /// The file as parsed.
    pub file: RecordedFile,
    /// Its path.
    pub path: PathBuf,
    /// The robot.
    pub robot: Robot,
    /// Each session's usable observations, in the file's order.
    pub observations: Vec<Vec<Observation>>,
}

pub use super::file::is_recorded;

impl RecordedSuite {
    /// Where the suite's regression baseline lives: `baselines/NAME.json` beside its file.
    pub fn baseline_path(&self) -> PathBuf {
        path_for(&self.path, &self.file.name)
    }

    /// The suite's committed baseline (None where there is none yet).
    pub fn baseline(&self) -> Result<Option<Baseline>, crate::io::IoError> {
        Baseline::load(&self.baseline_path())
    }

    /// Reads and checks a suite file and every session it names.
    pub fn load(path: &Path) -> Result<RecordedSuite, ScenarioError> {
        let file: RecordedFile = crate::io::read_json(path)?;
        let invalid = |field: &str, message: String| ScenarioError::Invalid {
            path: path.display().to_string(),
            field: field.into(),
            message,
        };
        if file.kind != "recorded" {
            return Err(invalid(
                "kind",
                format!("`{}`: expected `recorded`", file.kind),
            ));
        }
        let dir = path.parent().unwrap_or(Path::new("."));
        let robot = Robot::load(dir.join(&file.robot)).map_err(|source| ScenarioError::Robot {
            path: path.display().to_string(),
            source,
        })?;
        let ids: Vec<&str> = file.sessions.iter().map(|s| s.id.as_str()).collect();
        for (i, id) in ids.iter().enumerate() {
            if ids[..i].contains(id) {
                return Err(invalid("sessions", format!("session `{id}` named twice")));
            }
        }
        if !(file.frames.fixture || file.frames.camera_mount) {
            return Err(invalid(
                "frames",
                "re-registration refits nothing: set `fixture`, `camera_mount` or both".into(),
            ));
        }
        let names: Vec<&str> = file.sets.iter().map(|s| s.name.as_str()).collect();
        for (i, s) in file.sets.iter().enumerate() {
            let field = format!("sets[{i}]");
            if names[..i].contains(&s.name.as_str()) {
                return Err(invalid(&field, format!("set `{}` named twice", s.name)));
            }
            if let Some(st) = &s.start {
                robot
                    .params(Some(st))
                    .map_err(|e| invalid(&format!("{field}.start"), e.to_string()))?;
            }
            for j in s.offsets.keys() {
                if joint_slot(&robot, j).is_none() {
                    return Err(invalid(
                        &format!("{field}.offsets"),
                        format!("`{j}` is not a joint of the robot"),
                    ));
                }
            }
            if let Some(c) = &s.calibrate {
                let role = file
                    .sessions
                    .iter()
                    .find(|x| x.id == c.train)
                    .map(|x| x.role);
                if role != Some(Role::Train) {
                    return Err(invalid(
                        &format!("{field}.calibrate.train"),
                        format!("`{}` is not a session with role `train`", c.train),
                    ));
                }
            }
            for k in s.peer_mm.keys().chain(s.peer_mrad.keys()) {
                if !ids.contains(&k.as_str()) {
                    return Err(invalid(
                        &format!("{field}.peer_mm"),
                        format!("`{k}` is not a session of the file"),
                    ));
                }
            }
            if s.beat_peer && !file.sessions.iter().any(|x| x.role == Role::HeldOut) {
                return Err(invalid(
                    &format!("{field}.beat_peer"),
                    "no session has role `held_out`: nothing to beat the peer on".into(),
                ));
            }
            if s.beat_peer {
                if let Some(x) = file
                    .sessions
                    .iter()
                    .find(|x| x.role == Role::HeldOut && !s.peer_mm.contains_key(&x.id))
                {
                    return Err(invalid(
                        &format!("{field}.peer_mm"),
                        format!(
                            "beat_peer needs the peer's figure on every held-out session: none for `{}`",
                            x.id
                        ),
                    ));
                }
            }
        }
        let start = robot.params(None).map_err(|source| ScenarioError::Robot {
            path: path.display().to_string(),
            source,
        })?;
        let mut observations = Vec::new();
        for (i, s) in file.sessions.iter().enumerate() {
            let log = dir.join(&s.log);
            let l = crate::detect::dataset::load_observations(&robot, &log, false, start)?;
            let source = if log.extension().is_some_and(|e| e == "csv") {
                crate::calib::units::Source::Csv { deg: false }
            } else {
                crate::calib::units::Source::Dataset
            };
            crate::calib::units::check_units(&robot, &l.observations, source).map_err(|e| {
                invalid(
                    &format!("sessions[{i}].log"),
                    format!("{}: {e}", log.display()),
                )
            })?;
            if l.observations.is_empty() {
                return Err(invalid(
                    &format!("sessions[{i}].log"),
                    format!("{}: no usable pose", log.display()),
                ));
            }
            observations.push(l.observations);
        }
        Ok(RecordedSuite {
            file,
            path: path.to_path_buf(),
            robot,
            observations,
        })
    }

    fn session(&self, id: &str) -> Option<usize> {
        self.file.sessions.iter().position(|s| s.id == id)
    }
}

/// The slot a joint's offset lives in: theta of a revolute joint, d of a prismatic one.
fn joint_slot(robot: &Robot, name: &str) -> Option<usize> {
    let rig = &robot.rig;
    rig.dh_chains().into_iter().find_map(|c| {
        let k = rig.joints(c).iter().position(|j| j.name == name)?;
        let field = match rig.joints(c)[k].kind {
            JointKind::Revolute => DhField::Theta,
            JointKind::Prismatic => DhField::D,
        };
        Some(rig.dh_index(c, k, field))
    })
}

/// A set scored on a session.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RecordedRow {
    /// The set's name.
    pub set: String,
    /// Its label.
    pub label: String,
    /// The session.
    pub session: String,
    /// The session's role.
    pub role: Role,
    /// Usable poses.
    pub poses: usize,
    /// Leave-one-out re-registered RMSE, the frames refitted on positions, mm.
    #[serde(deserialize_with = "crate::base::serde_f64::number_or_nan")]
    pub loo_mm: f64,
    /// The peer's metric: the leave-one-out re-registration on the measured poses (the target's
    /// whole frame refitted, rotations weighed in): its position RMSE, mm (None: the session
    /// measures no rotation).
    pub loo_pose_mm: Option<f64>,
    /// Its rotation RMS, mrad.
    pub loo_pose_mrad: Option<f64>,
    /// RMS of the frames refitted on every pose, mm.
    #[serde(deserialize_with = "crate::base::serde_f64::number_or_nan")]
    pub refit_rms_mm: f64,
    /// For a calibrated set: RMS with its own frames kept (nothing refitted), mm.
    pub kept_frames_mm: Option<f64>,
    /// The peer's figure, mm.
    pub peer_mm: Option<f64>,
    /// The peer's rotation figure, mrad.
    pub peer_mrad: Option<f64>,
}

/// A calibration a set trained.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TrainingSummary {
    /// The set.
    pub set: String,
    /// The session.
    pub session: String,
    /// Poses used.
    pub poses: usize,
    /// RMS after, mm.
    #[serde(deserialize_with = "crate::base::serde_f64::number_or_nan")]
    pub rms_mm: f64,
    /// Free parameters.
    pub free: Vec<String>,
    /// Fixed as unidentifiable.
    pub fixed: Vec<String>,
    /// Converged, with every free parameter's uncertainty finite.
    pub converged: bool,
}

/// What a recorded suite's run gives.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct RecordedSummary {
    /// The suite's name.
    pub name: String,
    /// Its file.
    pub path: String,
    /// The peer.
    pub peer: Option<PeerSpec>,
    /// Every set on every session.
    pub rows: Vec<RecordedRow>,
    /// The calibrations the sets trained.
    pub training: Vec<TrainingSummary>,
    /// The checks (not read back: a summary read from a report is judged again).
    #[serde(skip_deserializing)]
    pub checks: Vec<Check>,
    /// Wall time, s.
    #[serde(deserialize_with = "crate::base::serde_f64::number_or_nan")]
    pub wall_time_s: f64,
}

/// What went wrong running a suite.
fn failed(suite: &RecordedSuite, what: String) -> ScenarioError {
    ScenarioError::Invalid {
        path: suite.path.display().to_string(),
        field: "sets".into(),
        message: what,
    }
}

/// Runs a suite: every set, calibrated where it says, scored on every session; judged against
/// the peer and against `baseline`.
pub fn run_recorded(
    suite: &RecordedSuite,
    baseline: Option<&Baseline>,
    progress: &(dyn Fn(&str, usize, usize) + Sync),
) -> Result<RecordedSummary, ScenarioError> {
    let t0 = std::time::Instant::now();
    let robot = &suite.robot;
    let frames = Extras {
        fixture: suite.file.frames.fixture,
        camera_mount: suite.file.frames.camera_mount,
        ..Extras::default()
    };
    let opts = CalibOptions::default();
    let mut rows = Vec::new();
    let mut training = Vec::new();
    let total = suite.file.sets.len() * suite.file.sessions.len();
    for set in &suite.file.sets {
        let mut params: Params = robot
            .params(set.start.as_deref())
            .map_err(|e| failed(suite, e.to_string()))?
            .clone();
        for (j, v) in &set.offsets {
            let slot = joint_slot(robot, j).expect("checked at load");
            params[slot] += v;
        }
        let calibrated = set.calibrate.is_some();
        if let Some(c) = &set.calibrate {
            let i = suite.session(&c.train).expect("checked at load");
            let o = CalibOptions {
                selection: Selection::Mode {
                    mode: c.mode,
                    extras: Extras {
                        fixture_rotation: c.extras.fixture_rotation || set.rotations,
                        ..c.extras.clone()
                    },
                },
                rotation_rad_per_m: if set.rotations {
                    opts.rotation_rad_per_m
                } else {
                    None
                },
                ..opts.clone()
            };
            let cal = calibrate(
                robot,
                Start::new(&params, &set.name),
                &suite.observations[i],
                &o,
            )
            .map_err(|e| failed(suite, format!("set `{}`: {e}", set.name)))?;
            training.push(TrainingSummary {
                set: set.name.clone(),
                session: c.train.clone(),
                poses: cal.train.per_pose.len(),
                rms_mm: cal.train.after.rms * 1e3,
                free: cal.free.iter().map(|f| f.name.clone()).collect(),
                fixed: cal.fixed_unidentifiable.clone(),
                converged: cal.converged,
            });
            params = cal.params.values.clone();
        }
        for (s, obs) in suite.file.sessions.iter().zip(&suite.observations) {
            progress(&format!("{} on {}", set.name, s.id), rows.len(), total);
            let fail = |e: crate::calib::CalibError| {
                failed(
                    suite,
                    format!("set `{}` on session `{}`: {e}", set.name, s.id),
                )
            };
            let positions = CalibOptions {
                rotation_rad_per_m: None,
                ..opts.clone()
            };
            let r = reregister(robot, &params, obs, &frames, &positions).map_err(fail)?;
            let posed = if obs.iter().any(|o| o.rotation.is_some()) && frames.fixture {
                let f = Extras {
                    fixture_rotation: true,
                    ..frames.clone()
                };
                Some(reregister(robot, &params, obs, &f, &opts).map_err(fail)?)
            } else {
                None
            };
            let kept = calibrated.then(|| crate::calib::evaluate(robot, &params, obs).0.rms * 1e3);
            rows.push(RecordedRow {
                set: set.name.clone(),
                label: set.label.clone(),
                session: s.id.clone(),
                role: s.role,
                poses: r.left_out.len(),
                loo_mm: r.loo_rmse_m * 1e3,
                loo_pose_mm: posed.as_ref().map(|p| p.loo_rmse_m * 1e3),
                loo_pose_mrad: posed
                    .as_ref()
                    .and_then(|p| p.loo_rotation_rms_rad)
                    .map(|a| a * 1e3),
                refit_rms_mm: r.fit_rms_m * 1e3,
                kept_frames_mm: kept,
                peer_mm: set.peer_mm.get(&s.id).copied(),
                peer_mrad: set.peer_mrad.get(&s.id).copied(),
            });
        }
    }
    let mut summary = RecordedSummary {
        name: suite.file.name.clone(),
        path: suite.path.display().to_string(),
        peer: suite.file.peer.clone(),
        rows,
        training,
        checks: Vec::new(),
        wall_time_s: t0.elapsed().as_secs_f64(),
    };
    summary.checks = judge_recorded(suite, &summary, baseline);
    Ok(summary)
}

/// The metrics the baseline holds: every row's scores and every training fit's RMS, `(key, value,
/// which way worse)`; one "seed" each (a recording is one draw).
pub fn recorded_metrics(s: &RecordedSummary) -> Vec<(Key, Stat, Worse)> {
    let mut out = Vec::new();
    for r in &s.rows {
        let subject = Subject::Recorded {
            set: r.set.clone(),
            session: r.session.clone(),
        };
        let mut add = |metric: Metric, value: f64, worse: Worse| {
            out.push((Key::new(subject.clone(), metric), Stat::of([value]), worse));
        };
        add(Metric::Poses, r.poses as f64, Worse::Either);
        add(Metric::LooMm, r.loo_mm, Worse::Higher);
        if let (Some(p), Some(a)) = (r.loo_pose_mm, r.loo_pose_mrad) {
            add(Metric::LooPoseMm, p, Worse::Higher);
            add(Metric::LooPoseMrad, a, Worse::Higher);
        }
        add(Metric::RefitRmsMm, r.refit_rms_mm, Worse::Higher);
        if let Some(k) = r.kept_frames_mm {
            add(Metric::KeptFramesMm, k, Worse::Higher);
        }
    }
    for t in &s.training {
        let subject = Subject::Trained {
            set: t.set.clone(),
            session: t.session.clone(),
        };
        out.push((
            Key::new(subject, Metric::RmsMm),
            Stat::of([t.rms_mm]),
            Worse::Higher,
        ));
    }
    out
}

/// The checks: the peer's figures where a set must beat them, each training fit converged with
/// every free parameter's uncertainty, and the regression against the baseline (None: not
/// judged).
pub fn judge_recorded(
    suite: &RecordedSuite,
    s: &RecordedSummary,
    baseline: Option<&Baseline>,
) -> Vec<Check> {
    let mut out = Vec::new();
    let peer = suite
        .file
        .peer
        .as_ref()
        .map(|p| p.name.as_str())
        .unwrap_or("the peer");
    for set in suite.file.sets.iter().filter(|x| x.beat_peer) {
        for r in s
            .rows
            .iter()
            .filter(|r| r.set == set.name && r.role == Role::HeldOut)
        {
            let Some(p) = r.peer_mm else { continue };
            let subject = Subject::Recorded {
                set: r.label.clone(),
                session: r.session.clone(),
            };
            let Some(v) = r.loo_pose_mm else {
                out.push(not_judged(
                    Kind::Peer,
                    subject,
                    Metric::LooPoseMm,
                    "the session measures no target rotation: the peer's metric re-registers poses",
                ));
                continue;
            };
            let by = p - v;
            out.push(Check {
                kind: Kind::Peer,
                subject,
                metric: Metric::LooPoseMm,
                value: v,
                lo: 0.0,
                hi: p,
                rule: format!(
                    "leave-one-out re-registered position RMSE (the peer's metric: 6-D poses) {v:.2} mm at most {peer}'s {p:.2} mm: {} by {:.2} mm ({:+.1} %){}",
                    if by >= 0.0 { "better" } else { "worse" },
                    by.abs(),
                    -100.0 * by / p,
                    match (r.loo_pose_mrad, r.peer_mrad) {
                        (Some(a), Some(b)) => format!("; rotation {a:.1} mrad against its {b:.1}"),
                        _ => String::new(),
                    }
                ),
                verdict: Verdict::of(v <= p),
                note: None,
            });
        }
    }
    for t in &s.training {
        out.push(Check {
            kind: Kind::Theory,
            subject: Subject::Trained {
                set: t.set.clone(),
                session: t.session.clone(),
            },
            metric: Metric::Converged,
            value: f64::from(u8::from(t.converged)),
            lo: 1.0,
            hi: 1.0,
            rule: format!(
                "the fit converged with every free parameter's uncertainty finite ({} free; fixed as gauges: {})",
                t.free.len(),
                if t.fixed.is_empty() { "none".to_string() } else { t.fixed.join(", ") }
            ),
            verdict: Verdict::of(t.converged),
            note: None,
        });
    }
    let metrics = recorded_metrics(s);
    match baseline {
        Some(b) => {
            out.extend(b.compare_metrics(&borrowed(&metrics), &rewrite_command(&suite.path)))
        }
        None => out.push(not_judged(
            Kind::Regression,
            Subject::Scenario(s.name.clone()),
            Metric::Baseline,
            &format!(
                "no baseline at {}: write it with `{}` and review it",
                suite.baseline_path().display(),
                rewrite_command(&suite.path)
            ),
        )),
    }
    out
}

/// The metrics in the form the baseline takes (the statistics borrowed).
fn borrowed(metrics: &[(Key, Stat, Worse)]) -> Vec<(Key, &Stat, Worse)> {
    metrics.iter().map(|(k, s, w)| (k.clone(), s, *w)).collect()
}

/// The baseline of a summary.
pub fn recorded_baseline(s: &RecordedSummary, written_by: &str) -> Baseline {
    let metrics = recorded_metrics(s);
    Baseline::from_metrics(&s.name, &[], &borrowed(&metrics), written_by)
}
