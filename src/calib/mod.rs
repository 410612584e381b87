//! The calibration engine: daily and full calibration of a rig from observations of the fixture.
//!
//! The pieces follow argmin's split: [`options`] (what is asked), [`FreeSet`] (which parameters
//! move, over a start set that is never edited), [`Problem`] (residuals and exact Jacobian), the
//! solvers in [`solve`] and [`lm`], the executor [`calibrate`] in [`pipeline`] (check the data,
//! analyse identifiability, solve, guard, report), [`result`] (what is reported) and
//! [`evaluate`] (distances, held-out statistics, outliers, the model-error level).
//!
//! ```
//! use handeye::calib::{calibrate, CalibOptions, Mode, Observation, Selection, Start};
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
//!         Observation::new(format!("p{i}"), 0, q_arm, q_head, measured)
//!     })
//!     .collect();
//! let opts = CalibOptions { selection: Selection::Mode { mode: Mode::Daily, extras: Default::default() }, ..Default::default() };
//! let cal = calibrate(&robot, Start::new(start, "full_ds1"), &obs, &opts).unwrap();
//! assert!(cal.train.before.mean > 0.01);       // Table 3 vs Table 4: centimetres apart
//! assert!(cal.train.after.mean < 1e-6);        // daily calibration recovers the offsets
//! ```

pub mod evaluate;
pub mod free;
pub mod identify;
pub mod lm;
pub mod options;
pub mod pipeline;
pub mod problem;
pub mod reregister;
pub mod result;
pub mod sessions;
mod so3;
pub mod solve;
pub mod units;

pub use crate::base::{Observation, Skipped};
pub use evaluate::{
    accept_solution, check_observations, distances, evaluate, flag_outliers, model_sigma_estimate,
    MAX_PLAUSIBLE_RANGE,
};
pub use free::{Extras, FreeSet, Mode, SelectionError};
pub use identify::{Identifiability, Uncertainty};
pub use lm::Termination;
pub use options::{
    CalibError, CalibOptions, PriorSpec, Selection, Unidentifiable, DEFAULT_FALLBACK_SIGMA_M,
    DEFAULT_OUTLIER_K,
};
pub use pipeline::{calibrate, calibrate_observed, Start};
pub use problem::{Loss, Prior, Problem, Weighting};
pub use result::{
    load_fit, load_params, Calibration, ErrorStats, FreeValue, NamedParams, Outlier, PoseResidual,
    Residuals, ResultFileError,
};
pub use solve::{NmObjective, SolveReport, SolverKind, SolverOptions};
