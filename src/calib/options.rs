//! What a calibration is asked to do: which parameters move, the prior, what to do with the
//! directions the data cannot identify, the solver, and the errors when it cannot be run.

use super::free::FreeParam;
use super::{Extras, Loss, Mode, SelectionError, SolverOptions, Weighting};
use crate::robot::{ParamKind, Robot};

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
    /// Exactly these parameters, plus the extras (the fixture, the camera mount, additions).
    Names {
        /// Parameter names (`arm.theta1`, `fixture.x`, ...).
        names: Vec<String>,
        /// The same extras a mode takes.
        #[serde(default)]
        extras: Extras,
    },
}

impl Selection {
    /// A short name for reports: `daily`, `full` or `custom`.
    pub fn label(&self) -> &'static str {
        match self {
            Selection::Mode { mode, .. } => mode.as_str(),
            Selection::Names { .. } => "custom",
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

/// The measurement standard deviation where the data gives no covariance, m (a stereo head's
/// depth noise at a metre, about): the default of every weighting that needs one.
pub const DEFAULT_FALLBACK_SIGMA_M: f64 = 0.002;

/// The default outlier threshold, in robust standard deviations above the median (see
/// [`CalibOptions::outlier_k`]).
pub const DEFAULT_OUTLIER_K: f64 = 5.0;

impl Weighting {
    /// `estimated` (each measurement's covariance plus a model error estimated with the
    /// parameters), `finder` (the covariances alone) or `isotropic:MM`; `fallback_sigma` (m) where
    /// a measurement has no covariance. The error says what is accepted.
    ///
    /// ```
    /// use handeye::calib::{Weighting, DEFAULT_FALLBACK_SIGMA_M};
    /// assert_eq!(
    ///     Weighting::parse("isotropic:3", DEFAULT_FALLBACK_SIGMA_M),
    ///     Ok(Weighting::Isotropic { sigma: 0.003 })
    /// );
    /// assert!(Weighting::parse("isotropic:-1", DEFAULT_FALLBACK_SIGMA_M).is_err());
    /// ```
    pub fn parse(s: &str, fallback_sigma: f64) -> Result<Weighting, String> {
        match s.split_once(':') {
            None if s == "estimated" => Ok(Weighting::CovariancePlusModel {
                fallback_sigma,
                model_sigma: None,
            }),
            None if s == "finder" => Ok(Weighting::Covariance { fallback_sigma }),
            Some(("isotropic", mm)) => match mm.parse::<f64>() {
                Ok(v) if v.is_finite() && v > 0.0 => Ok(Weighting::Isotropic { sigma: v / 1000.0 }),
                _ => Err(format!("`{s}`: give isotropic:MM with MM > 0")),
            },
            _ => Err(format!("`{s}`: use estimated, finder or isotropic:MM")),
        }
    }
}

impl std::str::FromStr for Loss {
    type Err = String;

    /// `l2`, `huber:K` or `cauchy:K` (K > 0, in standard deviations).
    fn from_str(s: &str) -> Result<Loss, String> {
        let bad = || format!("`{s}`: use l2, huber:K or cauchy:K with K > 0");
        let (name, k) = match s.split_once(':') {
            Some((n, k)) => (n, Some(k.parse::<f64>().map_err(|_| bad())?)),
            None => (s, None),
        };
        match (name, k) {
            ("l2", None) => Ok(Loss::L2),
            ("huber", Some(k)) if k > 0.0 => Ok(Loss::Huber { k }),
            ("cauchy", Some(k)) if k > 0.0 => Ok(Loss::Cauchy { k }),
            _ => Err(bad()),
        }
    }
}

impl PriorSpec {
    /// `LENGTH_MM,ANGLE_DEG` (both positive, e.g. `5,0.5`): the same widths for every parameter.
    ///
    /// ```
    /// use handeye::calib::PriorSpec;
    /// let p = PriorSpec::parse("5,0.5").unwrap();
    /// assert_eq!(p.length_sigma, 0.005);
    /// assert!((p.angle_sigma - 0.5f64.to_radians()).abs() < 1e-15);
    /// assert!(PriorSpec::parse("5").is_err() && PriorSpec::parse("5,-1").is_err());
    /// ```
    pub fn parse(s: &str) -> Result<PriorSpec, String> {
        let v: Vec<f64> = s
            .split(',')
            .map(|x| x.trim().parse::<f64>())
            .collect::<Result<_, _>>()
            .map_err(|_| format!("`{s}`: give LENGTH_MM,ANGLE_DEG, e.g. 5,0.5"))?;
        match v[..] {
            [l, a] if l > 0.0 && a > 0.0 && l.is_finite() && a.is_finite() => {
                Ok(PriorSpec::uniform(l / 1000.0, a.to_radians()))
            }
            _ => Err(format!(
                "`{s}`: give two positive numbers LENGTH_MM,ANGLE_DEG, e.g. 5,0.5"
            )),
        }
    }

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
    pub fn sigma(&self, robot: &Robot, fp: &FreeParam) -> f64 {
        let dh = matches!(
            robot.rig.layout()[fp.root].role,
            crate::robot::ParamRole::Dh { .. }
        );
        match (fp.kind, dh) {
            (ParamKind::Length, true) => self.length_sigma,
            (ParamKind::Angle, true) => self.angle_sigma,
            (ParamKind::Length, false) => self.mount_length_sigma.unwrap_or(self.length_sigma),
            (ParamKind::Angle, false) => self.mount_angle_sigma.unwrap_or(self.angle_sigma),
            // No prior on the stereo head's slots: the known ball radius informs them.
            (ParamKind::Ratio | ParamKind::Pixels, _) => f64::INFINITY,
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
    /// Use the known fixture radius: each observation with a measured radius adds a row (see
    /// [`super::Problem::with_radius`]). What informs the stereo head's baseline error.
    pub use_radius: bool,
    /// Measured target rotations (a board's or a tag's pose): weighted at this many rad per m of
    /// the pose's position standard deviation ([`super::Problem::with_rotation_weight`]); None:
    /// positions only, the rotations ignored.
    pub rotation_rad_per_m: Option<f64>,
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
                fallback_sigma: DEFAULT_FALLBACK_SIGMA_M,
                model_sigma: None,
            },
            loss: Loss::L2,
            prior: None,
            unidentifiable: Unidentifiable::Fix,
            outlier_k: Some(DEFAULT_OUTLIER_K),
            use_radius: false,
            rotation_rad_per_m: Some(super::problem::DEFAULT_ROTATION_RAD_PER_M),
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
