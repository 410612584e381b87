//! What a calibration reports: the parameters with their names, the free values with their
//! standard deviations, the residuals before and after, and the poses left out; and reading a
//! result file back as parameters.

use super::{Identifiability, Skipped, Termination, Uncertainty, Weighting};
use crate::robot::{Params, Robot};

/// Summary statistics of per-pose distances, m.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ErrorStats {
    /// Poses.
    pub n: usize,
    /// Mean distance.
    pub mean: f64,
    /// Root mean square distance.
    pub rms: f64,
    /// Median distance.
    pub median: f64,
    /// Largest distance.
    pub max: f64,
}

impl ErrorStats {
    /// Statistics of a list of distances (NaN entries are an error of the caller and propagate).
    pub fn of(d: &[f64]) -> ErrorStats {
        if d.is_empty() {
            return ErrorStats::default();
        }
        let n = d.len();
        let mut s = d.to_vec();
        s.sort_by(f64::total_cmp);
        let median = if n % 2 == 1 {
            s[n / 2]
        } else {
            0.5 * (s[n / 2 - 1] + s[n / 2])
        };
        ErrorStats {
            n,
            mean: d.iter().sum::<f64>() / n as f64,
            rms: (d.iter().map(|v| v * v).sum::<f64>() / n as f64).sqrt(),
            median,
            max: s[n - 1],
        }
    }
}

/// One pose's distance before and after calibration.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct PoseResidual {
    /// Pose id.
    pub id: String,
    /// Distance with the start parameters, m.
    pub before_m: f64,
    /// Distance with the calibrated parameters, m.
    pub after_m: f64,
    /// Whitened residual norm after calibration (standard deviations).
    pub whitened_after: f64,
}

/// Residuals on a set of poses.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Residuals {
    /// With the start parameters.
    pub before: ErrorStats,
    /// With the calibrated parameters.
    pub after: ErrorStats,
    /// Per pose.
    pub per_pose: Vec<PoseResidual>,
}

/// A free variable's outcome.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct FreeValue {
    /// Root parameter name.
    pub name: String,
    /// Tied parameters that follow it (`-arm.a2` for an opposite tie).
    pub followers: Vec<String>,
    /// Start value, SI.
    pub start: f64,
    /// Calibrated value, SI.
    pub value: f64,
    /// Standard deviation, SI (infinite if unidentifiable).
    pub std: f64,
}

/// The outcome of [`calibrate`].
#[derive(Clone, Debug, serde::Serialize)]
pub struct Calibration {
    /// File format tag.
    pub format: &'static str,
    /// The robot's name.
    pub robot: String,
    /// `daily`, `full` or `custom`.
    pub mode: String,
    /// `lm` or `nelder-mead`.
    pub solver: String,
    /// Name of the start set (or result file).
    pub start_set: String,
    /// The calibrated full parameter vector, SI, by name (what `--start` / `--params` read back).
    pub params: NamedParams,
    /// Free variables: start, value, standard deviation.
    pub free: Vec<FreeValue>,
    /// Variables fixed because the data cannot identify them.
    pub fixed_unidentifiable: Vec<String>,
    /// Variables kept free under a regularising prior because the data cannot identify them.
    pub regularized: Vec<String>,
    /// Identifiability at the start point.
    pub identifiability: Identifiability,
    /// The identifiability at the answer, when it found directions the start did not (see the
    /// warnings for what was done about them).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub identifiability_at_solution: Option<Identifiability>,
    /// Uncertainty at the solution.
    pub uncertainty: Uncertainty,
    /// Residuals on the training poses.
    pub train: Residuals,
    /// Poses left out, and why.
    pub skipped: Vec<Skipped>,
    /// Units of every value in this file.
    pub units: &'static str,
    /// Why the solver stopped: converged, stalled, iteration limit, or diverged (a diverged
    /// solve returns the start values).
    pub termination: Termination,
    /// The test that stopped it, in words.
    pub termination_detail: String,
    /// Whether the solver converged (`termination` is `converged`).
    pub converged: bool,
    /// Whether the solve diverged (the start values were returned).
    pub diverged: bool,
    /// Solver iterations.
    pub iterations: usize,
    /// Objective evaluations.
    pub evaluations: usize,
    /// Wall time of the solve (not of the analysis), s.
    pub wall_time_s: f64,
    /// Things the user should know (prior-dominated result, fixed directions, ...).
    pub warnings: Vec<String>,
    /// Poses flagged as outliers and left out of this (repeated) fit.
    pub outliers: Vec<Outlier>,
    /// The training residuals of the first fit, with the outliers in.
    pub with_outliers: Option<ErrorStats>,
    /// The model error's standard deviation per axis the weighting used, m: estimated with the
    /// parameters (the default weighting), or given; None for a weighting without one.
    pub model_error_sigma_m: Option<f64>,
    /// The weighting of the final fit (with the model error it settled on).
    pub weighting: Weighting,
    /// The parameters the position measurements determine: `tr((J^T J + P)^-1 J_p^T J_p)` at the
    /// solution, `J_p` the position (and radius) rows (the free variables' count without a prior or
    /// measured rotations; fewer where a prior or the rotations hold some).
    pub effective_parameters: f64,
}

/// A pose the fit left out.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Outlier {
    /// Pose id.
    pub id: String,
    /// Its distance between measured and predicted ball in the first fit, m.
    pub distance_m: f64,
    /// How many robust standard deviations above the median that is.
    pub robust_z: f64,
}

/// A full parameter vector with the rig's slot names; serialises as a name -> value map in layout
/// order.
#[derive(Clone, Debug, PartialEq)]
pub struct NamedParams {
    /// Slot names, layout order.
    pub names: Vec<String>,
    /// Values, SI.
    pub values: Params,
}

impl serde::Serialize for NamedParams {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        use serde::ser::SerializeMap;
        let mut m = s.serialize_map(Some(self.names.len()))?;
        for (n, v) in self.names.iter().zip(self.values.as_slice()) {
            m.serialize_entry(n, v)?;
        }
        m.end()
    }
}

impl Calibration {
    /// The result as pretty JSON (layout order kept), the file `--out` writes.
    pub fn to_json_string(&self) -> String {
        let mut s = serde_json::to_string_pretty(self).expect("a calibration serialises");
        s.push('\n');
        s
    }
}

/// A result file that cannot be read as parameters.
#[derive(Debug, thiserror::Error)]
#[error("{path}: {message}")]
pub struct ResultFileError {
    /// The file.
    pub path: String,
    /// What is wrong.
    pub message: String,
}

/// A result file's JSON.
fn read_result(path: &std::path::Path) -> Result<serde_json::Value, ResultFileError> {
    let err = |m: String| ResultFileError {
        path: path.display().to_string(),
        message: m,
    };
    let text = std::fs::read_to_string(path).map_err(|e| err(format!("cannot read: {e}")))?;
    serde_json::from_str(&text).map_err(|e| err(format!("not valid JSON: {e}")))
}

/// What a calibration result (JSON) says of its fit: its model error, m (None where it has
/// none, or a negative or non-finite one), and the parameters it fitted (0 where the file is
/// older than the field).
pub fn load_fit(path: &std::path::Path) -> Result<(Option<f64>, f64), ResultFileError> {
    let v = read_result(path)?;
    let model = v["model_error_sigma_m"]
        .as_f64()
        .filter(|m| m.is_finite() && *m >= 0.0);
    Ok((model, v["effective_parameters"].as_f64().unwrap_or(0.0)))
}

/// Reads the `params` map of a calibration result (JSON) as a full parameter vector for `robot`.
pub fn load_params(robot: &Robot, path: &std::path::Path) -> Result<Params, ResultFileError> {
    let err = |m: String| ResultFileError {
        path: path.display().to_string(),
        message: m,
    };
    let v = read_result(path)?;
    if let Some(name) = v.get("robot").and_then(|n| n.as_str()) {
        if name != robot.rig.name() {
            return Err(err(format!(
                "this result is for robot `{name}`, not `{}`",
                robot.rig.name()
            )));
        }
    }
    let map = v
        .get("params")
        .and_then(|p| p.as_object())
        .ok_or_else(|| err("field `params`: missing or not an object of name -> value".into()))?;
    let mut p = robot.rig.zero_params();
    let defaults = robot.params(None).ok();
    for (k, info) in robot.rig.layout().iter().enumerate() {
        // A result written before targets had a rotation has no fixture roll, pitch or yaw: the
        // robot file's are taken.
        let rotation_slot = matches!(info.role, crate::robot::ParamRole::Fixture { k: 3..=5, .. });
        if rotation_slot && !map.contains_key(&info.name) {
            if let Some(d) = defaults {
                p[k] = d[k];
                continue;
            }
        }
        let x = map
            .get(&info.name)
            .ok_or_else(|| err(format!("field `params.{}`: missing", info.name)))?
            .as_f64()
            .filter(|x| x.is_finite())
            .ok_or_else(|| err(format!("field `params.{}`: not a finite number", info.name)))?;
        p[k] = x;
    }
    if let Some(extra) = map.keys().find(|k| robot.rig.param_index(k).is_none()) {
        return Err(err(format!(
            "field `params.{extra}`: not a parameter of robot `{}`",
            robot.rig.name()
        )));
    }
    Ok(p)
}
