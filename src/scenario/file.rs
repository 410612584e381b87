//! The scenario file format (JSON, unknown fields rejected). Units are in the field names
//! (`_mm`, `_deg`, `_m`, `_px`); a scenario's robot file declares its own units.

use crate::calib::{Extras, Mode, SolverKind};
use crate::sim::truth::PerturbScope;
use crate::sim::WorldConfig;
use serde::{Deserialize, Serialize};
use std::path::PathBuf;

/// A scenario: a robot, its truth, its days, the world it lives in, the datasets it logs, and the
/// experiments run on them with the values the paper reports.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct ScenarioFile {
    /// Short name (reports, JUnit).
    pub name: String,
    /// What it reproduces and how.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub description: Option<String>,
    /// The robot file, relative to the scenario file.
    pub robot: PathBuf,
    /// Seed of every random stream.
    #[serde(default = "one")]
    pub seed: u64,
    /// The true robot (day 1 before any encoder offsets).
    pub truth: TruthSpec,
    /// Power cycles: each day's truth is the base truth with that day's joint offsets. Default: one
    /// day, `day1`, with the base truth.
    #[serde(default)]
    pub days: Vec<DaySpec>,
    /// Scene, stereo matcher, unmodeled errors, pose rules: the error budget.
    #[serde(default)]
    pub world: WorldConfig,
    /// How the fixture is measured: `depth` (render depth maps and run the BallFinder on them, the
    /// whole pipeline) or `points` (the true position plus stereo-like point noise; fast).
    #[serde(default)]
    pub measurement: Measurement,
    /// The BallFinder's settings (default: the default finder, told the world's stereo noise and
    /// matcher window as a robot's finder is told its stereo head's specification).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub finder: Option<crate::detect::FinderConfig>,
    /// For `measurement: points`: the measurement's standard deviations across and along the view
    /// ray, mm.
    #[serde(default = "point_noise")]
    pub point_noise_mm: [f64; 2],
    /// Datasets the robot logs.
    pub datasets: Vec<DatasetSpec>,
    /// Datasets split at random into parts (the paper's DS2 -> DS2A + DS2B).
    #[serde(default)]
    pub splits: Vec<SplitSpec>,
    /// Experiments: calibrations and evaluations, each row with the paper's value.
    #[serde(default)]
    pub experiments: Vec<ExperimentSpec>,
    /// A training-set-size sweep (the paper's Table 6).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sweep: Option<SweepSpec>,
}

fn one() -> u64 {
    1
}

fn point_noise() -> [f64; 2] {
    [0.5, 2.0]
}

/// How the fixture is measured.
#[derive(
    Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema,
)]
#[serde(rename_all = "snake_case")]
pub enum Measurement {
    /// Depth maps rendered and the BallFinder run on each: the whole pipeline.
    #[default]
    Depth,
    /// The true fixture plus point noise shaped like a stereo measurement (no images).
    Points,
}

/// The true robot.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct TruthSpec {
    /// A parameter set of the robot file.
    pub set: String,
    /// Seeded perturbations added to it: one, or a list applied in turn (e.g. small DH errors
    /// and larger mount errors).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub perturb: Option<Perturbs>,
}

/// One perturbation or several.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(untagged)]
pub enum Perturbs {
    /// One.
    One(PerturbSpec),
    /// Several, applied in order (each its own random stream).
    Many(Vec<PerturbSpec>),
}

impl Perturbs {
    /// As a list.
    pub fn list(&self) -> Vec<&PerturbSpec> {
        match self {
            Perturbs::One(p) => vec![p],
            Perturbs::Many(v) => v.iter().collect(),
        }
    }
}

/// Gaussian perturbation of a parameter set.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct PerturbSpec {
    /// Standard deviation of lengths, mm.
    pub length_mm: f64,
    /// Standard deviation of angles, deg.
    pub angle_deg: f64,
    /// Which slots (`joint_offsets`, `all_dh`, `everything`, `mounts`, `head_mount`).
    #[serde(default = "all_dh")]
    #[schemars(with = "String")]
    pub scope: PerturbScope,
}

fn all_dh() -> PerturbScope {
    PerturbScope::AllDh
}

/// One power cycle.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct DaySpec {
    /// Its name (datasets refer to it).
    pub name: String,
    /// Take every joint offset (theta) from this parameter set (the paper: Table 4's offsets).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub offsets_from_set: Option<String>,
    /// Or draw new joint offsets: each theta moves by a Gaussian of this standard deviation, deg.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub offset_sigma_deg: Option<f64>,
}

/// A dataset the robot logs.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct DatasetSpec {
    /// Name (experiments refer to it).
    pub name: String,
    /// The day it is logged on.
    pub day: String,
    /// Number of poses (ignored with `prerecorded`).
    #[serde(default)]
    pub poses: usize,
    /// The parameter set the robot believes in when it aims its neck at the fixture (active vision).
    pub aim_with: String,
    /// A CSV of joint readings (the robot file's joint names or arm1.., head1..; radians, or
    /// degrees with `prerecorded_deg`), relative to the scenario: the paper's "prerecorded set of
    /// configurations", replayed instead of random poses.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub prerecorded: Option<PathBuf>,
    /// The prerecorded CSV is in degrees.
    #[serde(default)]
    pub prerecorded_deg: bool,
    /// The paper's mean mismatch of this dataset before calibration, with the model the robot aims
    /// with, mm (the paper check: `handeye simulate` prints the simulated value beside it).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub paper_mismatch_mm: Option<f64>,
}

/// A random split of a dataset.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct SplitSpec {
    /// The dataset to split.
    pub of: String,
    /// The parts: names and sizes (summing to at most the dataset's size).
    pub into: Vec<SplitPart>,
}

/// One part of a split.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct SplitPart {
    /// Its name.
    pub name: String,
    /// How many poses.
    pub poses: usize,
}

/// An experiment: a start parameter set, optionally a calibration, and rows that evaluate the
/// start or the result on test datasets.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct ExperimentSpec {
    /// Name, e.g. `Exp. 1`.
    pub name: String,
    /// Where the parameters start.
    pub start: StartSpec,
    /// The calibration, if any.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub calibrate: Option<CalibrateSpec>,
    /// Table rows.
    pub rows: Vec<RowSpec>,
    /// The robot file's parameter set holding what the paper's calibration found (e.g. `full_ds1`
    /// for Table 3): the report prints it beside the recovered values.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub paper_set: Option<String>,
}

/// The start of an experiment.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct StartSpec {
    /// A parameter set of the robot file.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub set: Option<String>,
    /// The calibrated parameters of an earlier experiment (by name).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub result_of: Option<String>,
}

/// A calibration step.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct CalibrateSpec {
    /// `daily` or `full`.
    #[schemars(with = "String")]
    pub mode: Mode,
    /// The training dataset.
    pub train: String,
    /// `lm` (default) or `nelder-mead`.
    #[serde(default = "lm")]
    #[schemars(with = "String")]
    pub solver: SolverKind,
    /// Extra parameters (fixture, camera mount, names).
    #[serde(default)]
    #[schemars(with = "serde_json::Value")]
    pub extras: Extras,
    /// Gaussian prior toward the start: length standard deviation, mm.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub prior_mm: Option<f64>,
    /// Gaussian prior toward the start: angle standard deviation, deg.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub prior_deg: Option<f64>,
    /// The prior's length width for the mounts, camera frame and fixture point (default
    /// `prior_mm`), mm.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub prior_mount_mm: Option<f64>,
    /// The prior's angle width for the mounts and camera frame (default `prior_deg`), deg.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub prior_mount_deg: Option<f64>,
    /// Robust loss: Huber threshold in standard deviations (none: least squares).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub huber_k: Option<f64>,
}

fn lm() -> SolverKind {
    SolverKind::Lm
}

/// What a row evaluates.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum Evaluate {
    /// The start parameters (a "before" row).
    Start,
    /// The calibrated parameters.
    Result,
    /// The test dataset's own truth: the floor no calibration can beat (sensor noise and
    /// unmodeled errors only).
    Truth,
}

/// One table row: a parameter set evaluated on a dataset, with the paper's value and the rule.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct RowSpec {
    /// Start or result.
    pub evaluate: Evaluate,
    /// The test dataset.
    pub test: String,
    /// The paper's mean error, mm (Table 1 prints cm under a "mm" heading: 13.75 cm = 137.5 mm).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub paper_mm: Option<f64>,
    /// What the simulation must show.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub expect: Option<Expect>,
    /// The DH set label for the table, e.g. `As-Designed (Tbl. 2)`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub label: Option<String>,
}

/// An expectation on a row's mean error.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "snake_case", deny_unknown_fields)]
pub enum Expect {
    /// Within a relative band of the paper's value (0.35 = +-35 %).
    Within(f64),
    /// At most the paper's value.
    AtMost,
    /// At most this many mm.
    AtMostMm(f64),
    /// At most this multiple of the floor: the test dataset's truth evaluated on the same
    /// measurements (1.1 = within 10 % of the floor).
    AtMostFloorTimes(f64),
}

/// A training-set-size sweep (Table 6).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct SweepSpec {
    /// Where the parameters start (e.g. the nominal set).
    pub start: StartSpec,
    /// The calibration (its `train` names the pool training sets are drawn from).
    pub calibrate: CalibrateSpec,
    /// The held-out test dataset.
    pub test: String,
    /// Training-set sizes.
    pub sizes: Vec<usize>,
    /// Random draws per size.
    pub trials: usize,
    /// The paper's mean errors per size, mm (same order as `sizes`).
    #[serde(default)]
    pub paper_mm: Vec<f64>,
    /// The paper's baseline (start parameters on the test set), mm.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub baseline_paper_mm: Option<f64>,
    /// The baseline's band around the paper's value (0.35 = +-35 %).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub baseline_within: Option<f64>,
    /// Each size's mean must be at most the paper's.
    #[serde(default)]
    pub expect_at_most_paper: bool,
}
