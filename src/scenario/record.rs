//! What one seed's run records: every table row evaluated, the BallFinder against the truth per
//! dataset, each experiment's outcome and the sweep ([`SeedReport`]). Data only: the runner
//! ([`super::run`]) and the metrics ([`super::metrics`]) fill it, the summary over seeds
//! ([`super::summary`]) reads it, and it goes through JSON unchanged (a shard's reports, merged by
//! [`super::shard`]).

use crate::calib::Calibration;
use crate::robot::Params;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// What a row evaluates.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Evaluated {
    /// The experiment's start parameters: a set of the robot file, or an earlier result.
    Start {
        /// The set's name, or `result of Exp. 1`.
        start: String,
    },
    /// A calibration's result.
    Result {
        /// `daily`, `full`.
        mode: String,
        /// The training dataset.
        train: String,
    },
    /// The test day's truth: the floor (what only the simulation knows).
    Truth,
}

impl Evaluated {
    /// The training set of a result (None otherwise).
    pub fn train(&self) -> Option<&str> {
        match self {
            Evaluated::Result { train, .. } => Some(train),
            _ => None,
        }
    }
}

/// Held-out error over the floor, whitened, with the theory's expectation.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct FloorRatio {
    /// sqrt(sum of squared whitened errors of the result / that of the truth), same poses.
    #[serde(deserialize_with = "crate::base::serde_f64::number_or_nan")]
    pub ratio: f64,
    /// sqrt(1 + p / (N - p - 1)): what a least-squares fit of p parameters from N rows gives on
    /// new data drawn like its training data, when the model is right.
    #[serde(deserialize_with = "crate::base::serde_f64::number_or_nan")]
    pub expected: f64,
    /// p: free parameters.
    pub free: usize,
    /// N: measurement rows of the training set (3 per pose).
    pub rows: usize,
}

/// One evaluated table row on one seed.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct RowResult {
    /// The experiment's name, e.g. `Exp. 1`.
    pub experiment: String,
    /// The table's label for the parameters.
    pub label: String,
    /// What was evaluated.
    pub evaluated: Evaluated,
    /// The test dataset.
    pub test: String,
    /// Poses evaluated (measured ones).
    pub poses: usize,
    /// The paper's metric: mean distance between measured and predicted ball, mm.
    #[serde(deserialize_with = "crate::base::serde_f64::number_or_nan")]
    pub mean_error_mm: f64,
    /// The truth: the same metric for the test day's true parameters on the same measurements,
    /// mm (sensor noise and unmodeled errors only).
    #[serde(deserialize_with = "crate::base::serde_f64::number_or_nan")]
    pub floor_mm: f64,
    /// The truth: mean distance between the predicted ball and the true ball on the test
    /// dataset's held-out workspace poses (never measured), mm. A finder bias cannot hide here.
    #[serde(deserialize_with = "crate::base::serde_f64::number_or_nan")]
    pub workspace_mm: f64,
    /// The truth: the same for the true parameters (joint noise, compliance and grasp only), mm.
    #[serde(deserialize_with = "crate::base::serde_f64::number_or_nan")]
    pub workspace_floor_mm: f64,
    /// The truth: the predicted ball against the true one in the body frame (the arm chain
    /// alone), on the same held-out poses, mm.
    #[serde(deserialize_with = "crate::base::serde_f64::number_or_nan")]
    pub workspace_body_mm: f64,
    /// The truth: RMS of the DH lengths' error against the true ones, mm.
    #[serde(deserialize_with = "crate::base::serde_f64::number_or_nan")]
    pub length_error_mm: f64,
    /// The stereo head's estimated baseline error (true over calibrated, minus 1), when the
    /// calibration freed it.
    pub stereo_baseline_error: Option<f64>,
    /// The arm the row evaluates, when it names one.
    pub arm: Option<String>,
    /// For a result row whose calibration freed head parameters: their mean standard deviation
    /// (angles, deg), the shared neck's certainty.
    pub head_sd_deg: Option<f64>,
    /// For a result row on held-out data: its whitened error over the floor's.
    pub floor_ratio: Option<FloorRatio>,
    /// For a result row: the model error (per axis) the calibration estimated, mm.
    pub model_error_mm: Option<f64>,
    /// The paper's value, mm.
    pub paper_mm: Option<f64>,
}

/// How the BallFinder did on a dataset's frames.
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
pub struct DetectionSummary {
    /// Balls looked for: one per frame on a one-arm robot; on one with several arms, each
    /// frame's ball looked at and every other the model put in view.
    pub frames: usize,
    /// Balls found.
    pub found: usize,
    /// Not found, by reason.
    pub not_found: BTreeMap<crate::detect::Missed, usize>,
    /// The found centres against the truth (what only the simulation knows).
    pub errors: Option<FinderErrors>,
}

/// One training-set size of a sweep, on one seed.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct SweepRow {
    /// Training poses per draw.
    pub train_size: usize,
    /// Draws.
    pub trials: usize,
    /// Mean over draws of the mean held-out error (measured - predicted), mm.
    #[serde(deserialize_with = "crate::base::serde_f64::number_or_nan")]
    pub mean_error_mm: f64,
    /// Standard deviation over draws, mm.
    #[serde(deserialize_with = "crate::base::serde_f64::number_or_nan")]
    pub std_mm: f64,
    /// Smallest and largest draw, mm.
    #[serde(deserialize_with = "crate::base::serde_f64::number_or_nan")]
    pub min_mm: f64,
    /// See `min_mm`.
    #[serde(deserialize_with = "crate::base::serde_f64::number_or_nan")]
    pub max_mm: f64,
    /// The truth: mean over draws of the workspace error on the test set's held-out poses, mm.
    #[serde(deserialize_with = "crate::base::serde_f64::number_or_nan")]
    pub workspace_mm: f64,
    /// The paper's value, mm.
    pub paper_mm: Option<f64>,
}

/// A sweep's result on one seed: the start parameters on the test set and one row per size.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct SweepReport {
    /// The start set's mean error on the test set, mm.
    #[serde(deserialize_with = "crate::base::serde_f64::number_or_nan")]
    pub baseline_mean_error_mm: f64,
    /// The truth: the start set's workspace error on the test set's held-out poses, mm.
    #[serde(deserialize_with = "crate::base::serde_f64::number_or_nan")]
    pub baseline_workspace_mm: f64,
    /// The paper's baseline, mm.
    pub baseline_paper_mm: Option<f64>,
    /// The training pool and the test set.
    pub pool: String,
    /// See `pool`.
    pub test: String,
    /// Per size.
    pub rows: Vec<SweepRow>,
    /// The same draws with other calibration settings.
    pub variants: Vec<SweepVariantReport>,
    /// The spec's title, if any.
    pub title: Option<String>,
    /// The sweep's own curve: `daily calibration` or `full calibration`.
    pub curve: String,
    /// The spec's `asymptote_within`.
    pub asymptote_within: Option<f64>,
}

/// An experiment's outcome on one seed.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct ExperimentOutcome {
    /// Where it started: a set's name, or `result of ...`.
    pub start_name: String,
    /// The start parameters (not written to reports: a report read back has none).
    #[serde(skip, default = "no_params")]
    pub start: Params,
    /// The calibration, if it has one (not written to reports: a report read back has none).
    #[serde(skip)]
    pub calibration: Option<Calibration>,
    /// The truth: the estimate's consistency, where the truth is in the model class.
    pub nees: Option<Nees>,
}

/// The start parameters of an outcome read back from a report (which does not hold them).
fn no_params() -> Params {
    Params::from_vec(Vec::new())
}

impl ExperimentOutcome {
    /// The parameters the experiment ends with: the result, or the start.
    pub fn params(&self) -> &Params {
        self.calibration
            .as_ref()
            .map(|c| &c.params.values)
            .unwrap_or(&self.start)
    }
}

/// A scenario's results on one world seed.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct SeedReport {
    /// The world seed.
    pub seed: u64,
    /// Every row, in file order.
    pub rows: Vec<RowResult>,
    /// Detection per dataset (depth measurement only).
    pub detection: BTreeMap<String, DetectionSummary>,
    /// Per experiment, by name.
    pub experiments: BTreeMap<String, ExperimentOutcome>,
    /// The training-set sweep (Table 6), if the scenario has one.
    pub sweep: Option<SweepReport>,
    /// Wall time, s.
    #[serde(deserialize_with = "crate::base::serde_f64::number_or_nan")]
    pub wall_time_s: f64,
}

/// One calibration setting of a sweep over its sizes.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct SweepVariantReport {
    /// Its name.
    pub name: String,
    /// Per size, on the same draws as the sweep's own rows.
    pub rows: Vec<SweepRow>,
}

/// The BallFinder's centres against the truth on one dataset. Robust statistics (medians), so a
/// few frames where a partly hidden ball was fitted do not stand for the whole; those are counted
/// apart as gross errors.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct FinderErrors {
    /// Found centres compared.
    pub found: usize,
    /// Median distance from the ball as the depth map shows it (the true centre seen through the
    /// stereo head's own calibration error), mm: the finder's own error.
    #[serde(deserialize_with = "crate::base::serde_f64::number_or_nan")]
    pub median_mm: f64,
    /// 95th percentile of that distance, mm.
    #[serde(deserialize_with = "crate::base::serde_f64::number_or_nan")]
    pub p95_mm: f64,
    /// Median of its component along the view ray (positive: away from the camera), mm.
    #[serde(deserialize_with = "crate::base::serde_f64::number_or_nan")]
    pub bias_along_mm: f64,
    /// Robust standard deviation of that component over the frames (1.4826 MAD), mm.
    #[serde(deserialize_with = "crate::base::serde_f64::number_or_nan")]
    pub sd_along_mm: f64,
    /// The bias across the ray: the norm of the per-axis medians of the error's component across
    /// each frame's ray (in the ray's image-aligned basis: right, down), mm.
    #[serde(deserialize_with = "crate::base::serde_f64::number_or_nan")]
    pub bias_across_mm: f64,
    /// The error over its bound: `sqrt(median(e^T C^-1 e) / 2.366)`, with C the covariance a
    /// known-radius ray fit attains under the world's true noise (window-correlated disparity
    /// noise and quantisation, [`crate::detect::crb::ls_covariance`]) and 2.366 the median of a
    /// chi-square of 3 degrees of freedom: 1 for a finder at the bound.
    #[serde(deserialize_with = "crate::base::serde_f64::number_or_nan")]
    pub bound_ratio: f64,
    /// The error over the covariance the finder itself reported, `sqrt(median(e^T C^-1 e) /
    /// 2.366)`: 1 for an honest one, below 1 for one that claims too much uncertainty (its
    /// calibration then weighs the data too little and its NEES runs low), above for too little.
    #[serde(deserialize_with = "crate::base::serde_f64::number_or_nan")]
    pub reported_ratio: f64,
    /// Fraction of the found centres more than 10 of their bound's standard deviations off
    /// (`e^T C^-1 e > 100`, the dataset's median bias along the rays taken out first): a partly
    /// hidden ball, a wrong object.
    #[serde(deserialize_with = "crate::base::serde_f64::number_or_nan")]
    pub gross_fraction: f64,
    /// Median distance from the true centre, mm: what the calibration gets, the stereo head's
    /// calibration error included.
    #[serde(deserialize_with = "crate::base::serde_f64::number_or_nan")]
    pub median_total_mm: f64,
    /// Where the world has a distractor ball: the fraction of found centres nearer to it than to
    /// the fixture (the wrong ball reported).
    pub wrong_ball_fraction: Option<f64>,
    /// The scale of a known-radius fit's second-order bias, `sigma_z^2 / r` (sigma_z one pixel's
    /// depth noise at the frames' median depth): a least-squares fit of a curved model is
    /// unbiased only to first order in the noise (Box 1971), mm.
    #[serde(deserialize_with = "crate::base::serde_f64::number_or_nan")]
    pub second_order_mm: f64,
}

/// A calibration's consistency with the truth.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Nees {
    /// `sum_i |W_i (P_i(estimate) - P_i(truth))|^2` over the training poses the fit used: to
    /// first order `(x - x_true)^T F (x - x_true)` with F the information matrix, whatever the
    /// parameterisation (ties, directions fixed as unidentifiable).
    #[serde(deserialize_with = "crate::base::serde_f64::number_or_nan")]
    pub value: f64,
    /// Its degrees of freedom under consistency: the rank of F.
    pub dof: usize,
}
