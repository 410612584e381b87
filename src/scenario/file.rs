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
    /// One world seed (a scenario run on a single draw of the world). Give `seeds` instead to
    /// run several; not both.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub seed: Option<u64>,
    /// The world seeds the scenario runs on by default: `count` consecutive seeds from `first`,
    /// each one draw of the world (truth perturbations, poses, noise), and why these.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub seeds: Option<SeedSpec>,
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
    /// whole pipeline) or `points` (the true position plus stereo-like point noise; fast). A
    /// point carries no covariance, as a tracker's log of points has none: calibration weights
    /// it by the fallback sigma and the model error, and a planner fits its noise to residuals.
    #[serde(default)]
    pub measurement: Measurement,
    /// The BallFinder's settings (default: the default finder, told the world's stereo noise and
    /// matcher window as a robot's finder is told its stereo head's specification).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub finder: Option<crate::detect::FinderConfig>,
    /// For `measurement: points`: the measurement's standard deviations across and along the view
    /// ray, mm (at 1 m range where `point_noise_range_power` is not 0).
    #[serde(default = "point_noise")]
    pub point_noise_mm: [f64; 2],
    /// For `measurement: points`: both standard deviations grow as the range to this power (0:
    /// the same at every range; 2: as a stereo head's depth noise).
    #[serde(default, skip_serializing_if = "is_zero")]
    pub point_noise_range_power: f64,
    /// Datasets the robot logs.
    pub datasets: Vec<DatasetSpec>,
    /// Datasets split at random into parts (the paper's DS2 -> DS2A + DS2B).
    #[serde(default)]
    pub splits: Vec<SplitSpec>,
    /// Datasets measured again with another BallFinder: the same frames and depth maps.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub remeasure: Vec<RemeasureSpec>,
    /// Experiments: calibrations and evaluations, each row with the paper's value.
    #[serde(default)]
    pub experiments: Vec<ExperimentSpec>,
    /// A training-set-size sweep (the paper's Table 6).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sweep: Option<SweepSpec>,
    /// Held-out poses per dataset for the workspace error: poses drawn like the dataset's (same
    /// day, aimed the same way) but never rendered or measured; the calibrated model's predicted
    /// ball is compared with where the ball truly is (what only the simulation knows).
    #[serde(default = "workspace_poses")]
    pub workspace_poses: usize,
    /// Theory checks on the whole scenario (see [`TheoryCheck`]).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub theory: Vec<TheoryCheck>,
}

fn workspace_poses() -> usize {
    200
}

/// A check that follows from statistics, on the scenario's datasets or calibrations.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum TheoryCheck {
    /// Every dataset's BallFinder is unbiased along the view ray (against the ball as the depth
    /// map shows it) and its error is at the Cramer-Rao bound: the mean of `e^T CRB^-1 e / 3`
    /// is at least 1 (no estimator beats the bound).
    Finder,
    /// Every calibration's estimate is consistent with the truth in its own covariance:
    /// `(x - x_true)^T F (x - x_true)` follows a chi-square law with rank(F) degrees of freedom.
    /// Only meaningful where the truth is in the model class (no unmodeled errors).
    Nees,
    /// Where the world has a distractor ball: no dataset measured with the default BallFinder
    /// has a centre nearer the distractor than the fixture (it reports ambiguity instead). The
    /// paper's finder takes the best cell by design and is only reported.
    NoWrongBall,
}

/// The world seeds of a scenario: `first, first + 1, ..., first + count - 1`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct SeedSpec {
    /// The first seed.
    pub first: u64,
    /// How many.
    pub count: usize,
    /// Why these seeds and this many (a seed is a sample, never chosen for its result).
    pub why: String,
}

impl SeedSpec {
    /// The seeds.
    pub fn list(&self) -> Vec<u64> {
        (0..self.count as u64).map(|i| self.first + i).collect()
    }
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
    /// One overall scale of every perturbation's standard deviations: the truth generator's size,
    /// fitted to one number of the paper (`handeye fit-budget --knob truth`).
    #[serde(default = "unit", skip_serializing_if = "is_unit")]
    pub scale: f64,
}

fn unit() -> f64 {
    1.0
}

fn is_unit(v: &f64) -> bool {
    *v == 1.0
}

fn is_zero(v: &f64) -> bool {
    *v == 0.0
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
    /// What the robot believes when it chooses the poses, aims its neck at the fixture (active
    /// vision) and seeds the BallFinder: a parameter set of the robot file (`"as_designed"`), or
    /// the result of an earlier experiment (`{"result_of": "Exp. 1"}`: the dataset is then
    /// captured after that experiment, as the paper's DS2 was captured with Table 3 in use).
    #[schemars(with = "serde_json::Value")]
    pub aim_with: AimWith,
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

/// What a robot aims with.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum AimWith {
    /// A parameter set of the robot file.
    Set(String),
    /// The calibrated parameters of an earlier experiment.
    Result {
        /// The experiment's name.
        result_of: String,
    },
}

impl AimWith {
    /// For reports: the set's name, or `result of Exp. 1`.
    pub fn describe(&self) -> String {
        match self {
            AimWith::Set(s) => s.clone(),
            AimWith::Result { result_of } => format!("result of {result_of}"),
        }
    }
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

/// A dataset's frames measured with another BallFinder.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct RemeasureSpec {
    /// The new dataset's name.
    pub name: String,
    /// The dataset (or split part) whose frames it measures.
    pub of: String,
    /// The BallFinder's settings.
    pub finder: crate::detect::FinderConfig,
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
    /// Flag outlier poses (a wrong ball found) after the fit and refit without them (default);
    /// `false` keeps every pose, as the paper did.
    #[serde(default = "yes")]
    pub reject_outliers: bool,
    /// Use the known ball radius (each detection's free-radius fit adds a row): what tells the
    /// stereo head's depth scale when `extras.stereo` frees it.
    #[serde(default)]
    pub use_radius: bool,
    /// Train on these arms' balls only (their names; none: every ball). With `extras.chains`
    /// this is one step of a sequential calibration: `right` with the head, then `left` alone.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub arms: Vec<String>,
}

fn yes() -> bool {
    true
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
    /// unmodeled errors only). For reports: never seeds, aims or calibrates anything.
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
    /// What the simulation must show, each a check with its derivation (see [`Expect`]).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub expect: Vec<Expect>,
    /// The DH set label for the table, e.g. `As-Designed (Tbl. 2)`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub label: Option<String>,
    /// On a robot with several arms: evaluate this arm's balls only (its observations in the
    /// test set, and the held-out poses that looked at it).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub arm: Option<String>,
    /// For `no_worse_than`: the experiment whose row of the same test set and arm this row is
    /// compared with.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub compare_with: Option<String>,
}

/// A check on a row, over the scenario's seeds.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum Expect {
    /// Paper plausibility: the paper's value (`paper_mm`) is one draw of the real world, so it
    /// lies inside the seeds' prediction interval for one more draw.
    Paper,
    /// Theory: on held-out data, the calibrated model's whitened RMS error over the truth's on
    /// the same measurements is at most `sqrt(1 + p / (N - p - 1))` (p free parameters, N = 3 x
    /// training poses) plus its sampling tolerance. Only where the truth is in the model class.
    FloorBound,
    /// Theory of optimal design, for a sweep with a `planned` variant: at every size the planned
    /// training set calibrates no worse than the random draws' mean (paired over seeds, to a
    /// one-sided 99 % t bound plus 1 %), and 20 planned poses come within 10 % of 60 random ones
    /// (where both sizes are swept; the seeds' paired geometric mean ratio at most 1.1 times a
    /// one-sided 99 % t bound of its log's standard error).
    PlannedVsRandom,
    /// Theory: on the held-out workspace poses, this row's calibration is no worse than the row
    /// of experiment `compare_with` with the same test set and arm, relative to it: the seeds'
    /// paired mean log ratio of the two workspace errors is at most a one-sided 99 % t bound of
    /// its standard error plus ln(1.01). For a calibration that is at least as good by design,
    /// such as several chains at once against one after the other.
    NoWorseThan,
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
    /// Checks on the baseline and every size (`paper`: each paper value lies inside the seeds'
    /// prediction interval).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub expect: Vec<Expect>,
    /// The same draws calibrated with other settings (a wider or narrower prior, none), for
    /// comparison; reported beside the sweep's own rows and held to the baseline.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub variants: Vec<SweepVariant>,
    /// The tables' and figure's title (default `Table 6`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub title: Option<String>,
    /// Report, per curve, the smallest training size whose median error is within this fraction
    /// of the largest size's (its asymptote), e.g. 0.1.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub asymptote_within: Option<f64>,
}

/// Other calibration settings for a sweep's draws.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct SweepVariant {
    /// Its name in the tables.
    pub name: String,
    /// Every prior width of the sweep's calibration times this.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub prior_scale: Option<f64>,
    /// No prior, and every parameter kept free however few the poses (the paper's search: one
    /// of the many parameter sets that fit).
    #[serde(default)]
    pub no_prior: bool,
    /// Another solver (`lm`, `nelder-mead`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schemars(with = "Option<String>")]
    pub solver: Option<SolverKind>,
    /// Draws per size (default: the sweep's).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub trials: Option<usize>,
    /// Instead of random draws, the training set `handeye plan` chooses from the pool's
    /// commanded poses by the start model, with this criterion (`d`, `a`, `e`, `o1`, `o4`): one
    /// deterministic draw per size. Chosen poses the BallFinder could not measure are lost, as on
    /// a robot.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub planned: Option<String>,
    /// The isotropic model error the planner's measurement model adds, mm (as `handeye plan
    /// --model-sigma-mm`; default 0: the finder's noise alone, or with `planned_noise_from` the
    /// model error of that dataset's calibration).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub planned_model_sigma_mm: Option<f64>,
    /// The planner's measurement model from the data of an earlier session, as `handeye plan
    /// --noise-from`: this dataset's measurements (their reported covariances, or without any
    /// the residuals of their calibration), calibrated with the sweep's calibration from its
    /// start for the model error. Default: the stereo sphere-fit model.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub planned_noise_from: Option<String>,
    /// The factor the planner's measurement model may be off by (as `handeye plan --robust`;
    /// default 3; 1: the assumed model alone).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub planned_robust: Option<f64>,
    /// Calibrate with this mode instead of the sweep's (`daily`, `full`): the reduced and the
    /// full case over the same draws.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schemars(with = "Option<String>")]
    pub mode: Option<Mode>,
}

/// Whether the JSON file at `path` is a recorded-sessions suite (its `kind` is `recorded`).
pub fn is_recorded(path: &std::path::Path) -> bool {
    #[derive(Deserialize)]
    struct Peek {
        kind: Option<String>,
    }
    std::fs::read_to_string(path)
        .ok()
        .and_then(|t| serde_json::from_str::<Peek>(&t).ok())
        .is_some_and(|p| p.kind.as_deref() == Some("recorded"))
}
