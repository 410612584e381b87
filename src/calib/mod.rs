//! The calibration engine: daily and full calibration of a rig from observations of the fixture.
//!
//! The pieces follow argmin's split: [`FreeSet`] (which parameters move, over a start set that is
//! never edited), [`Problem`] (residuals and exact Jacobian), the solvers in [`solve`], and the
//! executor [`calibrate`] that checks the data, analyses identifiability, solves, and reports.
//!
//! ```
//! use handeye::calib::{calibrate, CalibOptions, Mode, Observation, Selection};
//! use handeye::robot::Robot;
//! let robot = Robot::load(concat!(env!("CARGO_MANIFEST_DIR"), "/robots/robonaut_unit_a.json")).unwrap();
//! let truth = robot.params(Some("daily_ds2")).unwrap();
//! let start = robot.params(Some("full_ds1")).unwrap();
//! // Noise-free observations of the day-2 robot at a few poses.
//! let obs: Vec<Observation> = (0..12)
//!     .map(|i| {
//!         let t = i as f64 / 12.0;
//!         let q_arm = vec![-0.6 + 0.5 * t, 1.2 + 0.6 * t, 0.3 - t, -1.2 + t, 0.5 - t, 0.3 - 0.5 * t, -0.3 + 0.6 * t];
//!         let q_head = vec![-0.3 + 0.6 * t, -0.2 + 0.3 * t, 0.0];
//!         let measured = robot.rig.fixture_in_eye(truth, &q_arm, &q_head).unwrap();
//!         Observation { id: format!("p{i}"), q_arm, q_head, measured, covariance: None }
//!     })
//!     .collect();
//! let opts = CalibOptions { selection: Selection::Mode { mode: Mode::Daily, extras: Default::default() }, ..Default::default() };
//! let cal = calibrate(&robot, start, "full_ds1", &obs, &opts, None).unwrap();
//! assert!(cal.train.before.mean > 0.01);       // Table 3 vs Table 4: centimetres apart
//! assert!(cal.train.after.mean < 1e-6);        // daily calibration recovers the offsets
//! ```

pub mod free;
pub mod identify;
pub mod lm;
pub mod problem;
pub mod solve;

pub use free::{Extras, FreeSet, Mode, SelectionError};
pub use identify::{Identifiability, Uncertainty};
pub use problem::{Loss, Observation, Prior, Problem, Weighting};
pub use solve::{NmObjective, SolveReport, SolverKind, SolverOptions};

use crate::robot::{ParamKind, Params, Robot};

/// Which parameters a calibration frees.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Selection {
    /// A mode (daily / full) with optional extras.
    Mode {
        /// Daily or full.
        mode: Mode,
        /// Fixture, camera mount, names to add or remove.
        #[serde(default)]
        extras: Extras,
    },
    /// Exactly these parameters.
    Names(Vec<String>),
}

impl Selection {
    /// A short name for reports: `daily`, `full` or `custom`.
    pub fn label(&self) -> &'static str {
        match self {
            Selection::Mode { mode, .. } => mode.as_str(),
            Selection::Names(_) => "custom",
        }
    }
}

/// Gaussian prior widths, SI, centred on the start values.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PriorSpec {
    /// Standard deviation of lengths, m.
    pub length_sigma: f64,
    /// Standard deviation of angles, rad.
    pub angle_sigma: f64,
    /// Lengths of the mounts, camera frame and fixture point (not DH), m; default `length_sigma`.
    #[serde(default)]
    pub mount_length_sigma: Option<f64>,
    /// Angles of the mounts and camera frame, rad; default `angle_sigma`.
    #[serde(default)]
    pub mount_angle_sigma: Option<f64>,
}

impl PriorSpec {
    /// The same widths for every parameter.
    pub fn uniform(length_sigma: f64, angle_sigma: f64) -> PriorSpec {
        PriorSpec {
            length_sigma,
            angle_sigma,
            mount_length_sigma: None,
            mount_angle_sigma: None,
        }
    }

    /// The width for a free parameter.
    fn sigma(&self, robot: &Robot, fp: &free::FreeParam) -> f64 {
        let dh = matches!(
            robot.rig.layout()[fp.root].role,
            crate::robot::ParamRole::Dh { .. }
        );
        match (fp.kind, dh) {
            (ParamKind::Length, true) => self.length_sigma,
            (ParamKind::Angle, true) => self.angle_sigma,
            (ParamKind::Length, false) => self.mount_length_sigma.unwrap_or(self.length_sigma),
            (ParamKind::Angle, false) => self.mount_angle_sigma.unwrap_or(self.angle_sigma),
        }
    }
}

/// What to do with directions the data cannot identify.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(tag = "type", rename_all = "snake_case")]
pub enum Unidentifiable {
    /// Fix one variable per null direction at its start value (the default).
    Fix,
    /// Keep them free with a prior of these widths toward the start values.
    Regularize {
        /// m.
        length_sigma: f64,
        /// rad.
        angle_sigma: f64,
    },
    /// Leave them (LM's damping keeps them near the start; their standard deviations are infinite).
    Keep,
}

/// Everything a calibration needs besides the data.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CalibOptions {
    /// Which parameters move.
    pub selection: Selection,
    /// Solver settings.
    pub solver: SolverOptions,
    /// Measurement weighting.
    pub weighting: Weighting,
    /// Robust loss (LM, and NM with the least-squares objective).
    pub loss: Loss,
    /// Optional prior toward the start values.
    pub prior: Option<PriorSpec>,
    /// Handling of unidentifiable directions.
    pub unidentifiable: Unidentifiable,
    /// Outlier poses (a wrong ball found): after the fit, a pose whose distance exceeds the median
    /// by more than this many robust standard deviations (1.4826 MAD) is flagged, and the fit is
    /// repeated without the flagged poses. None: keep every pose.
    pub outlier_k: Option<f64>,
}

impl Default for CalibOptions {
    fn default() -> Self {
        CalibOptions {
            selection: Selection::Mode {
                mode: Mode::Daily,
                extras: Extras::default(),
            },
            solver: SolverOptions::default(),
            weighting: Weighting::CovariancePlusModel {
                fallback_sigma: 0.002,
                model_sigma: None,
            },
            loss: Loss::L2,
            prior: None,
            unidentifiable: Unidentifiable::Fix,
            outlier_k: Some(5.0),
        }
    }
}

/// A calibration that could not be run.
#[derive(Debug, thiserror::Error)]
pub enum CalibError {
    /// The parameter selection is invalid.
    #[error("parameter selection: {0}")]
    Selection(#[from] SelectionError),
    /// No usable observation.
    #[error("no usable pose: {skipped} of {total} were skipped ({first_reason})")]
    NoObservations {
        /// Poses given.
        total: usize,
        /// Poses skipped.
        skipped: usize,
        /// Why the first was skipped.
        first_reason: String,
    },
    /// Too few poses for the number of free parameters.
    #[error(
        "{poses} usable poses give {rows} equations for {free} free parameters ({mode}); use at \
         least {need} poses, fewer parameters, or a prior (--prior) to calibrate from so few"
    )]
    TooFewPoses {
        /// Usable poses.
        poses: usize,
        /// Equations (3 per pose).
        rows: usize,
        /// Free variables.
        free: usize,
        /// Mode label.
        mode: String,
        /// Poses needed.
        need: usize,
    },
    /// An option is out of range.
    #[error("{0}")]
    Option(String),
}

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

/// A pose left out, and why.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Skipped {
    /// Pose id.
    pub id: String,
    /// Why.
    pub reason: String,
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
    /// Uncertainty at the solution.
    pub uncertainty: Uncertainty,
    /// Residuals on the training poses.
    pub train: Residuals,
    /// Poses left out, and why.
    pub skipped: Vec<Skipped>,
    /// Units of every value in this file.
    pub units: &'static str,
    /// Solver's stop reason.
    pub termination: String,
    /// Whether the solver converged.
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
    /// The parameters the measurements determine: `tr((J^T J + P)^-1 J^T J)` at the solution
    /// (the free variables' count without a prior; fewer where a prior holds some).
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

/// Reads the `params` map of a calibration result (JSON) as a full parameter vector for `robot`.
pub fn load_params(robot: &Robot, path: &std::path::Path) -> Result<Params, ResultFileError> {
    let err = |m: String| ResultFileError {
        path: path.display().to_string(),
        message: m,
    };
    let text = std::fs::read_to_string(path).map_err(|e| err(format!("cannot read: {e}")))?;
    let v: serde_json::Value =
        serde_json::from_str(&text).map_err(|e| err(format!("not valid JSON: {e}")))?;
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
    for (k, info) in robot.rig.layout().iter().enumerate() {
        let x = map
            .get(&info.name)
            .ok_or_else(|| err(format!("field `params.{}`: missing", info.name)))?
            .as_f64()
            .filter(|x| x.is_finite())
            .ok_or_else(|| err(format!("field `params.{}`: not a finite number", info.name)))?;
        p.0[k] = x;
    }
    if let Some(extra) = map.keys().find(|k| robot.rig.param_index(k).is_none()) {
        return Err(err(format!(
            "field `params.{extra}`: not a parameter of robot `{}`",
            robot.rig.name()
        )));
    }
    Ok(p)
}

/// Measurements farther than this from the camera (m) are rejected as implausible.
pub const MAX_PLAUSIBLE_RANGE: f64 = 100.0;

/// Whether a solver's end point may replace the start: finite, and not worse than the start by more
/// than rounding. Anything else is a divergence and the start values are kept.
pub fn accept_solution(start_cost: f64, end_cost: f64, x: &[f64]) -> bool {
    x.iter().all(|v| v.is_finite())
        && end_cost.is_finite()
        && (end_cost <= start_cost * (1.0 + 1e-12) || !start_cost.is_finite())
}

/// Splits observations into usable ones and skipped ones with a reason each (never silently).
pub fn check_observations(robot: &Robot, obs: &[Observation]) -> (Vec<Observation>, Vec<Skipped>) {
    use crate::robot::ChainId;
    let mut good = Vec::new();
    let mut skipped = Vec::new();
    let p = robot.rig.zero_params();
    for o in obs {
        let reason = if let Err(e) = robot.rig.check(&p, ChainId::Arm, &o.q_arm) {
            Some(e.to_string())
        } else if let Err(e) = robot.rig.check(&p, ChainId::Head, &o.q_head) {
            Some(e.to_string())
        } else if !o.measured.iter().all(|v| v.is_finite()) {
            Some("the measured position is not finite (no detection)".to_string())
        } else if o.measured.norm() > MAX_PLAUSIBLE_RANGE {
            Some(format!(
                "the measured position is {:.3e} m from the camera: not a plausible detection",
                o.measured.norm()
            ))
        } else if let Some(c) = o.covariance {
            if !c.iter().all(|v| v.is_finite()) || c.cholesky().is_none() {
                Some("the measurement covariance is not positive definite".to_string())
            } else {
                None
            }
        } else {
            None
        };
        match reason {
            Some(r) => skipped.push(Skipped {
                id: o.id.clone(),
                reason: r,
            }),
            None => good.push(o.clone()),
        }
    }
    (good, skipped)
}

/// Per-pose distances between prediction and measurement with `params`, m.
pub fn distances(robot: &Robot, params: &Params, obs: &[Observation]) -> Vec<f64> {
    obs.iter()
        .map(|o| {
            robot
                .rig
                .fixture_in_eye(params, &o.q_arm, &o.q_head)
                .map(|p| (p - o.measured).norm())
                .unwrap_or(f64::NAN)
        })
        .collect()
}

/// Held-out evaluation: statistics of the distances of `params` on `obs` (unusable poses skipped
/// and returned).
pub fn evaluate(robot: &Robot, params: &Params, obs: &[Observation]) -> (ErrorStats, Vec<Skipped>) {
    let (good, skipped) = check_observations(robot, obs);
    (ErrorStats::of(&distances(robot, params, &good)), skipped)
}

fn prior_sigma(kind: ParamKind, length: f64, angle: f64) -> f64 {
    match kind {
        ParamKind::Length => length,
        ParamKind::Angle => angle,
    }
}

/// Calibrates `robot` from `obs`, starting at `start` (named `start_name` in the report).
///
/// `observer`, if given, is called after each solver iteration (for progress display).
pub fn calibrate(
    robot: &Robot,
    start: &Params,
    start_name: &str,
    obs: &[Observation],
    opts: &CalibOptions,
    observer: Option<solve::Observer>,
) -> Result<Calibration, CalibError> {
    let first = solve_weighted(robot, start, start_name, obs, opts, observer)?;
    let Some(k) = opts.outlier_k else {
        return Ok(first);
    };
    let flagged = flag_outliers(&first.train.per_pose, k);
    // Too few poses to tell, or so many flagged that they are the data, not outliers.
    if flagged.is_empty() || flagged.len() * 5 > first.train.per_pose.len() {
        return Ok(first);
    }
    let kept: Vec<Observation> = obs
        .iter()
        .filter(|o| !flagged.iter().any(|f| f.id == o.id))
        .cloned()
        .collect();
    let mut second =
        match solve_weighted(robot, start, start_name, &kept, opts, None) {
            Ok(c) => c,
            // Without them the problem may be too small: keep the first fit, still listing them.
            Err(_) => {
                let mut c = first;
                c.warnings.push(format!(
                "{} outlier pose(s) flagged ({}) but the fit without them is not possible: kept",
                flagged.len(),
                flagged.iter().map(|f| f.id.clone()).collect::<Vec<_>>().join(", ")
            ));
                c.outliers = flagged;
                return Ok(c);
            }
        };
    second.warnings.push(format!(
        "{} outlier pose(s) left out and the fit repeated without them: {} (mean {:.2} mm with them, {:.2} mm without)",
        flagged.len(),
        flagged
            .iter()
            .map(|f| format!("{} at {:.1} mm, {:.1} robust sd", f.id, f.distance_m * 1e3, f.robust_z))
            .collect::<Vec<_>>()
            .join("; "),
        first.train.after.mean * 1e3,
        second.train.after.mean * 1e3
    ));
    for f in &flagged {
        second.skipped.push(Skipped {
            id: f.id.clone(),
            reason: format!(
                "outlier: {:.1} mm from the prediction after the first fit ({:.1} robust sd above the median)",
                f.distance_m * 1e3,
                f.robust_z
            ),
        });
    }
    second.outliers = flagged;
    second.with_outliers = Some(first.train.after);
    Ok(second)
}

/// Iterations of the model-error estimate at most (it settles in three to five).
const MAX_VARIANCE_ITERATIONS: usize = 12;

/// [`solve_once`], with the model-error level estimated with the parameters when the weighting
/// asks for it (`CovariancePlusModel` without a `model_sigma`): variance-component estimation by
/// fixed-point iteration. Fit with the finder's covariances alone; then set the model error
/// `s` so that the whitened residuals have their expected sum, `sum_i e_i^T (C_i + s^2 I)^-1 e_i =
/// 3 n - p_eff` (`p_eff` the parameters the data determine); refit with `C_i + s^2 I`; repeat until
/// `s` moves by less than 1 %. Where the finder's noise explains the residuals (an ideal world),
/// `s` is 0 and the weighting is the finder's own; where the model's errors dominate (a real
/// robot), every pose is weighted by its total error.
fn solve_weighted(
    robot: &Robot,
    start: &Params,
    start_name: &str,
    obs: &[Observation],
    opts: &CalibOptions,
    observer: Option<solve::Observer>,
) -> Result<Calibration, CalibError> {
    let Weighting::CovariancePlusModel {
        fallback_sigma,
        model_sigma: None,
    } = opts.weighting
    else {
        return solve_once(robot, start, start_name, obs, opts, observer);
    };
    // The paper's objective (a sum of distances) takes no weights: one search, and the model
    // error it leaves is reported.
    if matches!(
        (opts.solver.solver, opts.solver.nm_objective),
        (SolverKind::NelderMead, NmObjective::PaperDistance)
    ) {
        let mut o = opts.clone();
        o.weighting = Weighting::CovariancePlusModel {
            fallback_sigma,
            model_sigma: Some(0.0),
        };
        let mut cal = solve_once(robot, start, start_name, obs, &o, observer)?;
        cal.model_error_sigma_m = Some(model_sigma_estimate(robot, &cal, obs, fallback_sigma));
        return Ok(cal);
    }
    let mut o = opts.clone();
    let mut sigma = 0.0;
    let mut cal = None;
    let mut settled = false;
    for iter in 0..MAX_VARIANCE_ITERATIONS {
        o.weighting = Weighting::CovariancePlusModel {
            fallback_sigma,
            model_sigma: Some(sigma),
        };
        let c = solve_once(
            robot,
            start,
            start_name,
            obs,
            &o,
            if iter == 0 { observer } else { None },
        )?;
        let next = model_sigma_estimate(robot, &c, obs, fallback_sigma);
        settled = (next - sigma).abs() <= 0.01 * next.max(sigma) + 1e-7;
        cal = Some(c);
        if settled {
            break;
        }
        sigma = next;
    }
    let mut cal = cal.expect("at least one iteration");
    if !settled {
        cal.warnings.push(format!(
            "the model-error estimate did not settle in {MAX_VARIANCE_ITERATIONS} refits; the last fit used {:.2} mm",
            cal.model_error_sigma_m.unwrap_or(0.0) * 1e3
        ));
    }
    Ok(cal)
}

/// The model error's standard deviation that makes the whitened residuals of `cal` on the poses it
/// used add up to their expectation `3 n - p_eff`; 0 when the measurement covariances already
/// explain them (or the data leave no degrees of freedom).
pub fn model_sigma_estimate(
    robot: &Robot,
    cal: &Calibration,
    obs: &[Observation],
    fallback_sigma: f64,
) -> f64 {
    let used: Vec<&Observation> = obs
        .iter()
        .filter(|o| cal.train.per_pose.iter().any(|p| p.id == o.id))
        .collect();
    let Ok(prep) = robot.rig.prepare(&cal.params.values) else {
        return 0.0;
    };
    let w = Weighting::Covariance { fallback_sigma };
    let terms: Vec<(nalgebra::Vector3<f64>, nalgebra::Matrix3<f64>)> = used
        .iter()
        .filter_map(|o| {
            let e = prep.fixture_in_eye(&o.q_arm, &o.q_head).ok()? - o.measured;
            Some((e, w.covariance(o)))
        })
        .collect();
    let dof = 3.0 * terms.len() as f64 - cal.effective_parameters;
    if dof <= 0.5 {
        return 0.0;
    }
    let whitened = |s2: f64| -> f64 {
        terms
            .iter()
            .map(|(e, c)| {
                let m = c + nalgebra::Matrix3::identity() * s2;
                m.cholesky().map(|ch| e.dot(&ch.solve(e))).unwrap_or(0.0)
            })
            .sum()
    };
    if whitened(0.0) <= dof {
        return 0.0;
    }
    // The sum falls as s^2 grows: bisect on log s between a micrometre and the largest residual.
    let hi0 = terms.iter().map(|(e, _)| e.norm()).fold(1e-6, f64::max) * 10.0;
    let (mut lo, mut hi) = (1e-6f64.ln(), hi0.ln());
    for _ in 0..60 {
        let mid = 0.5 * (lo + hi);
        if whitened((2.0 * mid).exp()) > dof {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    (0.5 * (lo + hi)).exp()
}

/// The poses that stand out after the fit both in their whitened residual (the distance in the
/// measurement's own standard deviations, so a far pose's larger stereo error is not held against
/// it) and in their plain distance (so a very precise near pose with an ordinary unmodeled error
/// is not either): more than `k` robust standard deviations (1.4826 MAD) above the median in both.
/// None with fewer than 8 poses (too few to tell).
pub fn flag_outliers(per_pose: &[PoseResidual], k: f64) -> Vec<Outlier> {
    if per_pose.len() < 8 {
        return Vec::new();
    }
    let robust_z = |values: Vec<f64>| -> Vec<f64> {
        let mut d = values.clone();
        d.sort_by(f64::total_cmp);
        let med = d[d.len() / 2];
        let mut dev: Vec<f64> = d.iter().map(|x| (x - med).abs()).collect();
        dev.sort_by(f64::total_cmp);
        let scale = (1.4826 * dev[dev.len() / 2]).max(1e-12);
        values.iter().map(|v| (v - med) / scale).collect()
    };
    let zw = robust_z(per_pose.iter().map(|p| p.whitened_after).collect());
    let zd = robust_z(per_pose.iter().map(|p| p.after_m).collect());
    per_pose
        .iter()
        .zip(zw.iter().zip(&zd))
        .filter(|(_, (a, b))| **a > k && **b > k)
        .map(|(p, (a, b))| Outlier {
            id: p.id.clone(),
            distance_m: p.after_m,
            robust_z: a.min(*b),
        })
        .collect()
}

fn solve_once(
    robot: &Robot,
    start: &Params,
    start_name: &str,
    obs: &[Observation],
    opts: &CalibOptions,
    observer: Option<solve::Observer>,
) -> Result<Calibration, CalibError> {
    let rig = &robot.rig;
    if start.len() != rig.n_params() {
        return Err(CalibError::Option(format!(
            "the start parameters have {} values; robot {} needs {}",
            start.len(),
            rig.name(),
            rig.n_params()
        )));
    }
    if let Some(p) = &opts.prior {
        let all = [
            p.length_sigma,
            p.angle_sigma,
            p.mount_length_sigma.unwrap_or(1.0),
            p.mount_angle_sigma.unwrap_or(1.0),
        ];
        if !all.iter().all(|s| *s > 0.0) {
            return Err(CalibError::Option(
                "prior widths must be positive (length_sigma in m, angle_sigma in rad)".into(),
            ));
        }
    }
    let (good, skipped) = check_observations(robot, obs);
    if good.is_empty() {
        return Err(CalibError::NoObservations {
            total: obs.len(),
            skipped: skipped.len(),
            first_reason: skipped
                .first()
                .map(|s| format!("{}: {}", s.id, s.reason))
                .unwrap_or_else(|| "no poses given".into()),
        });
    }
    let mut free = match &opts.selection {
        Selection::Mode { mode, extras } => FreeSet::for_mode(robot, start, *mode, extras)?,
        Selection::Names(names) => FreeSet::from_names(robot, names)?,
    };
    let mut warnings = Vec::new();
    let regularizing = matches!(opts.unidentifiable, Unidentifiable::Regularize { .. });
    let rows = 3 * good.len();
    let keep = matches!(opts.unidentifiable, Unidentifiable::Keep);
    if rows < free.len() {
        if opts.prior.is_none() && !regularizing && !keep {
            return Err(CalibError::TooFewPoses {
                poses: good.len(),
                rows,
                free: free.len(),
                mode: opts.selection.label().to_string(),
                need: free.len().div_ceil(3),
            });
        }
        warnings.push(if opts.prior.is_none() && !regularizing {
            format!(
                "{} poses give {rows} equations for {} free parameters, all kept free: the result \
                 is one of the many parameter sets that fit",
                good.len(),
                free.len()
            )
        } else {
            format!(
                "{} poses give {rows} equations for {} free parameters: the result is dominated by \
                 the prior",
                good.len(),
                free.len()
            )
        });
    }

    // Identifiability at the start, on the plain measurement rows.
    let mut buf = rig.jacobian_buffer();
    let x_start_all = free.values(start);
    let analysis_problem = Problem::new(
        rig,
        start.clone(),
        free.clone(),
        &good,
        opts.weighting,
        Loss::L2,
        None,
    );
    let lin0 = analysis_problem.linearize(&x_start_all, &mut buf);
    let j0 = &lin0.jacobian;
    let identifiability = identify::analyse(robot, &free, j0);
    let mut fixed_unidentifiable = Vec::new();
    let mut regularized = Vec::new();
    let mut reg_sigma: Vec<f64> = vec![f64::INFINITY; free.len()];
    if !identifiability.null_directions.is_empty() {
        let to_fix = identifiability.dependent.clone();
        // A prior already constrains every direction: it regularises instead of fixing, each
        // parameter with its own prior width (set below).
        let handling = match (opts.prior, opts.unidentifiable) {
            (Some(_), Unidentifiable::Fix) => Unidentifiable::Regularize {
                length_sigma: f64::INFINITY,
                angle_sigma: f64::INFINITY,
            },
            (_, h) => h,
        };
        match handling {
            Unidentifiable::Fix => {
                fixed_unidentifiable = to_fix.iter().map(|&i| free.describe(robot, i)).collect();
                warnings.push(format!(
                    "the data cannot identify {} direction(s) ({}); fixed at their start values: {}",
                    identifiability.null_directions.len(),
                    identifiability
                        .null_directions
                        .iter()
                        .map(|d| d.description.clone())
                        .collect::<Vec<_>>()
                        .join("; "),
                    fixed_unidentifiable.join(", ")
                ));
                free = free.without(&to_fix);
                reg_sigma = vec![f64::INFINITY; free.len()];
            }
            Unidentifiable::Regularize {
                length_sigma,
                angle_sigma,
            } => {
                for &i in &to_fix {
                    reg_sigma[i] = prior_sigma(free.params[i].kind, length_sigma, angle_sigma);
                    regularized.push(free.describe(robot, i));
                }
                warnings.push(format!(
                    "the data cannot identify {} direction(s); regularised toward the start values: {}",
                    identifiability.null_directions.len(),
                    regularized.join(", ")
                ));
            }
            Unidentifiable::Keep => warnings.push(format!(
                "the data cannot identify {} direction(s) ({}); kept free (infinite standard deviation)",
                identifiability.null_directions.len(),
                identifiability
                    .null_directions
                    .iter()
                    .map(|d| d.description.clone())
                    .collect::<Vec<_>>()
                    .join("; ")
            )),
        }
    }
    if free.is_empty() {
        return Err(CalibError::Selection(SelectionError::Empty));
    }
    let x0 = free.values(start);
    let prior = {
        let mut sigma = reg_sigma;
        if let Some(p) = &opts.prior {
            for (s, fp) in sigma.iter_mut().zip(&free.params) {
                let ps = p.sigma(robot, fp);
                *s = s.min(ps);
            }
        }
        sigma.iter().any(|s| s.is_finite()).then(|| Prior {
            center: x0.clone(),
            sigma,
        })
    };
    let problem = Problem::new(
        rig,
        start.clone(),
        free.clone(),
        &good,
        opts.weighting,
        opts.loss,
        prior,
    );

    let t0 = std::time::Instant::now();
    let report = match opts.solver.solver {
        SolverKind::Lm => solve::solve_lm(&problem, &x0, buf.clone(), &opts.solver, observer),
        SolverKind::NelderMead => solve::solve_nm(&problem, &x0, &opts.solver, observer),
    };
    let wall_time_s = t0.elapsed().as_secs_f64();

    // A diverged solve returns the start values, never garbage. The start's errors are known from
    // the analysis; the end point is linearised once for everything below.
    let paper = matches!(
        (opts.solver.solver, opts.solver.nm_objective),
        (SolverKind::NelderMead, NmObjective::PaperDistance)
    );
    let objective = |x: &[f64], errors: &[nalgebra::Vector3<f64>]| {
        if paper {
            errors.iter().map(|e| e.norm()).sum::<f64>()
        } else {
            0.5 * problem.residuals_from_errors(x, errors).norm_squared()
        }
    };
    let c0 = objective(&x0, &lin0.errors);
    let mut lin = problem.linearize(&report.x, &mut buf);
    let c1 = objective(&report.x, &lin.errors);
    let diverged = !accept_solution(c0, c1, &report.x);
    let x = if diverged {
        warnings.push(format!(
            "the solver diverged ({}; objective {c0:e} -> {c1:e}): the start values are returned",
            report.termination
        ));
        lin = problem.linearize(&x0, &mut buf);
        x0.clone()
    } else {
        report.x.clone()
    };
    let params = problem.params(&x);

    let uncertainty = identify::uncertainty(
        robot,
        &free,
        &lin.jacobian,
        problem.n_measurement_rows(),
        lin.residuals.norm_squared(),
    );
    let effective_parameters = effective_parameters(&lin.jacobian, problem.n_measurement_rows());
    let before: Vec<f64> = lin0.errors.iter().map(|e| e.norm()).collect();
    let after: Vec<f64> = lin.errors.iter().map(|e| e.norm()).collect();
    let white = problem.whitened_norms(&lin.errors);
    let per_pose = good
        .iter()
        .enumerate()
        .map(|(i, o)| PoseResidual {
            id: o.id.clone(),
            before_m: before[i],
            after_m: after[i],
            whitened_after: white[i],
        })
        .collect();
    let names = |fp: &free::FreeParam| -> Vec<String> {
        fp.followers
            .iter()
            .map(|&(f, s)| format!("{}{}", if s < 0.0 { "-" } else { "" }, rig.layout()[f].name))
            .collect()
    };
    let free_values = free
        .params
        .iter()
        .enumerate()
        .map(|(k, fp)| FreeValue {
            name: fp.name.clone(),
            followers: names(fp),
            start: x0[k],
            value: x[k],
            std: uncertainty.std[k],
        })
        .collect();
    Ok(Calibration {
        format: "handeye-calibration/1",
        robot: rig.name().to_string(),
        mode: opts.selection.label().to_string(),
        solver: opts.solver.solver.as_str().to_string(),
        start_set: start_name.to_string(),
        params: NamedParams {
            names: rig.layout().iter().map(|i| i.name.clone()).collect(),
            values: params,
        },
        free: free_values,
        fixed_unidentifiable,
        regularized,
        identifiability,
        uncertainty,
        train: Residuals {
            before: ErrorStats::of(&before),
            after: ErrorStats::of(&after),
            per_pose,
        },
        skipped,
        units: "SI: metres and radians",
        termination: report.termination,
        converged: report.converged,
        diverged,
        iterations: report.iterations,
        evaluations: report.evaluations,
        wall_time_s,
        warnings,
        outliers: Vec::new(),
        with_outliers: None,
        model_error_sigma_m: match opts.weighting {
            Weighting::CovariancePlusModel { model_sigma, .. } => model_sigma,
            _ => None,
        },
        weighting: opts.weighting,
        effective_parameters,
    })
}

/// `tr((J^T J + P)^-1 J^T J)` of a Jacobian whose first `rows` rows are the measurements and the
/// rest the prior: how many parameters the measurements determine (the columns without a prior).
fn effective_parameters(j: &nalgebra::DMatrix<f64>, rows: usize) -> f64 {
    let n = j.ncols();
    let jm = j.rows(0, rows.min(j.nrows()));
    let data = jm.transpose() * jm;
    let all = j.transpose() * j;
    match all.clone().cholesky() {
        Some(ch) => ch.solve(&data).trace(),
        None => n as f64,
    }
}
