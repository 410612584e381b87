//! The measurement model a plan assumes, and how it is taken from data.
//!
//! A plan weighs each candidate pose by how well the ball would be measured there. Without data
//! that is the stereo sphere-fit model ([`MeasurementModel::default`]); with data it is fitted
//! ([`NoiseFit`]): the standard deviations along and across the view ray as powers of the range,
//! `sd(r) = sd(1 m) r^k`, from the finder's reported covariances or, where the measurements carry
//! none, from a calibration's residuals. The calibration's model error (the errors the kinematics
//! do not describe, the same at every range) is added isotropically.
//!
//! A model is never exactly right, so a plan scores every candidate under a family of models
//! around the assumed one ([`MeasurementModel::family`]): the along-ray and the across-ray noise
//! each off by a factor `f`, the noise as a whole `f` times larger or smaller against the model
//! error and the prior, and the range dependence off by one power. The poses chosen are good for
//! every member, not only for the assumed one.

use crate::base::Observation;
use crate::robot::{Params, Robot, Stereo};
use nalgebra::{Matrix3, Vector3};
use serde::Serialize;

/// Where a fitted noise model came from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum NoiseSource {
    /// The covariances the finder reported with each measurement.
    Covariances,
    /// The residuals of a calibration on the measurements (model error included).
    Residuals,
}

/// Standard deviations along and across the view ray, powers of the range: `sd(r) = sd_1m r^k`
/// (r in m).
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct NoiseFit {
    /// Along the ray at 1 m, m.
    pub along_at_1m_m: f64,
    /// The range power of the along-ray standard deviation.
    pub along_power: f64,
    /// Across the ray (per axis) at 1 m, m.
    pub across_at_1m_m: f64,
    /// The range power of the across-ray standard deviation.
    pub across_power: f64,
    /// Measurements the fit used.
    pub measurements: usize,
    /// Nearest and farthest range among them, m.
    pub range_m: [f64; 2],
    /// Where it came from.
    pub source: NoiseSource,
}

/// E[ln chi^2_1] = psi(1/2) + ln 2: the mean of the log of one squared standard normal.
const LN_CHI2_1: f64 = -1.270_362_845_461_478;
/// E[ln (chi^2_2 / 2)] = psi(1) = -Euler's gamma.
const LN_CHI2_2_OVER_2: f64 = -0.577_215_664_901_532_9;

/// Least squares `y = c + s x`; the slope is 0 where the x do not spread (one range).
fn line(x: &[f64], y: &[f64]) -> (f64, f64) {
    let n = x.len() as f64;
    let mx = x.iter().sum::<f64>() / n;
    let my = y.iter().sum::<f64>() / n;
    let sxx: f64 = x.iter().map(|v| (v - mx).powi(2)).sum();
    let sxy: f64 = x.iter().zip(y).map(|(a, b)| (a - mx) * (b - my)).sum();
    let s = if sxx > 1e-6 * n { sxy / sxx } else { 0.0 };
    (my - s * mx, s)
}

impl NoiseFit {
    /// The standard deviations (along, across) at range `r`, m.
    pub fn at(&self, r: f64) -> (f64, f64) {
        (
            self.along_at_1m_m * r.powf(self.along_power),
            self.across_at_1m_m * r.powf(self.across_power),
        )
    }

    /// Fits the covariances the measurements carry (eye frame): each one's variance along its
    /// ray and its mean variance across, against the range, as lines in log-log. Needs three
    /// measurements with a covariance.
    pub fn from_covariances(obs: &[Observation]) -> Result<NoiseFit, String> {
        let mut lr = Vec::new();
        let mut la = Vec::new();
        let mut lc = Vec::new();
        for o in obs {
            let (Some(c), r) = (o.covariance, o.measured.norm()) else {
                continue;
            };
            if !(r.is_finite() && r > 0.0) || c.iter().any(|v| !v.is_finite()) {
                continue;
            }
            let u = o.measured / r;
            let along = (u.transpose() * c * u)[0];
            let across = 0.5 * (c.trace() - along);
            if along <= 0.0 || across <= 0.0 {
                continue;
            }
            lr.push(r.ln());
            la.push(0.5 * along.ln());
            lc.push(0.5 * across.ln());
        }
        Self::from_logs(&lr, &la, &lc, NoiseSource::Covariances, "a covariance")
    }

    /// Fits the residuals of the calibrated model `params` on the measurements (eye frame):
    /// each residual's squared component along its ray and its squared distance across, against
    /// the range, as lines in log-log, each corrected for the mean log of a chi-square (one and
    /// two degrees of freedom) and for the `effective_parameters` the calibration fitted. What it
    /// describes is the total error, model error included.
    pub fn from_residuals(
        robot: &Robot,
        params: &Params,
        obs: &[Observation],
        effective_parameters: f64,
    ) -> Result<NoiseFit, String> {
        let mut lr = Vec::new();
        let mut la = Vec::new();
        let mut lc = Vec::new();
        for o in obs {
            let r = o.measured.norm();
            if !(r.is_finite() && r > 0.0) {
                continue;
            }
            let Ok(p) = robot
                .rig
                .fixture_in_eye_of(params, o.arm, &o.q_arm, &o.q_head)
            else {
                continue;
            };
            let e = o.measured - p;
            let u = o.measured / r;
            let along2 = e.dot(&u).powi(2);
            let across2 = (e - u * e.dot(&u)).norm_squared();
            if along2 <= 0.0 || across2 <= 0.0 || !e.iter().all(|v| v.is_finite()) {
                continue;
            }
            lr.push(r.ln());
            la.push(0.5 * (along2.ln() - LN_CHI2_1));
            lc.push(0.5 * ((0.5 * across2).ln() - LN_CHI2_2_OVER_2));
        }
        let mut fit = Self::from_logs(&lr, &la, &lc, NoiseSource::Residuals, "a residual")?;
        // Residuals are smaller than the errors by the parameters they absorbed.
        let rows = 3.0 * fit.measurements as f64;
        let k = (rows / (rows - effective_parameters).max(1.0)).sqrt();
        fit.along_at_1m_m *= k;
        fit.across_at_1m_m *= k;
        Ok(fit)
    }

    fn from_logs(
        lr: &[f64],
        la: &[f64],
        lc: &[f64],
        source: NoiseSource,
        what: &str,
    ) -> Result<NoiseFit, String> {
        if lr.len() < 3 {
            return Err(format!(
                "{} measurement(s) with {what} at a finite range: a noise model needs at least 3",
                lr.len()
            ));
        }
        let (ca, ka) = line(lr, la);
        let (cc, kc) = line(lr, lc);
        let lo = lr.iter().copied().fold(f64::INFINITY, f64::min).exp();
        let hi = lr.iter().copied().fold(f64::NEG_INFINITY, f64::max).exp();
        Ok(NoiseFit {
            along_at_1m_m: ca.exp(),
            along_power: ka,
            across_at_1m_m: cc.exp(),
            across_power: kc,
            measurements: lr.len(),
            range_m: [lo, hi],
            source,
        })
    }
}

/// The measurement model a plan assumes.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct MeasurementModel {
    /// Disparity noise per pixel of the stereo sphere-fit model, px (used without a fit).
    pub sigma_disparity_px: f64,
    /// An isotropic model error added to every measurement, m (0: the measurement noise alone).
    pub model_sigma_m: f64,
    /// The noise fitted to data, in place of the stereo model.
    pub fitted: Option<NoiseFit>,
    /// How far off the model may be: the plan is scored under the family of models this factor
    /// spans ([`MeasurementModel::family`]); 1 scores the assumed model alone.
    pub robust_factor: f64,
}

impl Default for MeasurementModel {
    fn default() -> Self {
        MeasurementModel {
            sigma_disparity_px: 0.1,
            model_sigma_m: 0.0,
            fitted: None,
            robust_factor: DEFAULT_ROBUST_FACTOR,
        }
    }
}

/// The factor a plan's measurement model may be off by, by default.
pub const DEFAULT_ROBUST_FACTOR: f64 = 3.0;

/// One member of a model family: the assumed model with its along-ray and across-ray standard
/// deviations scaled, and its range dependence raised by a power (about a reference range).
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Variation {
    /// Along-ray standard deviation times this.
    pub along: f64,
    /// Across-ray standard deviation times this.
    pub across: f64,
    /// Both times `(r / r_ref)^power`.
    pub power: f64,
}

impl Variation {
    /// The assumed model itself.
    pub const NONE: Variation = Variation {
        along: 1.0,
        across: 1.0,
        power: 0.0,
    };
}

/// The calibration a session's measurements went into.
#[derive(Clone, Copy, Debug)]
pub struct SessionFit<'a> {
    /// Its parameters.
    pub params: &'a Params,
    /// Its model error, m (None: it estimated none).
    pub model_error_m: Option<f64>,
    /// The parameters it fitted (`effective_parameters` of its result).
    pub effective_parameters: f64,
}

/// `f` as a factor a measurement model may be off by: at least 1 (1: the assumed model alone).
pub fn check_robust_factor(f: f64) -> Result<(), String> {
    if f.is_finite() && f >= 1.0 {
        Ok(())
    } else {
        Err(format!(
            "{f}: must be at least 1 (1: the assumed model alone)"
        ))
    }
}

impl MeasurementModel {
    /// The model of an earlier session, scored under the family `robust_factor` spans: the noise
    /// fitted to the covariances its measurements `obs` report, plus the model error of the
    /// calibration they went into; or, for measurements without covariances, fitted to that
    /// calibration's residuals, which hold the model error (none is added). Without covariances
    /// and without the calibration there is nothing to fit: an error.
    pub fn from_session(
        robot: &Robot,
        obs: &[Observation],
        calibration: Option<SessionFit>,
        robust_factor: f64,
    ) -> Result<MeasurementModel, String> {
        check_robust_factor(robust_factor)?;
        let (fitted, model_sigma_m) = if obs.iter().any(|o| o.covariance.is_some()) {
            (
                NoiseFit::from_covariances(obs)?,
                calibration.and_then(|c| c.model_error_m).unwrap_or(0.0),
            )
        } else {
            let c = calibration.ok_or(
                "its measurements carry no covariances, so the noise is fitted to the residuals of the calibration they went into: give that result as --start RESULT.json",
            )?;
            (
                NoiseFit::from_residuals(robot, c.params, obs, c.effective_parameters)?,
                0.0,
            )
        };
        Ok(MeasurementModel {
            model_sigma_m,
            fitted: Some(fitted),
            robust_factor,
            ..MeasurementModel::default()
        })
    }

    /// The family a plan is scored under: the assumed model; along-ray noise `f` times larger;
    /// across-ray noise `f` times larger; both `f` times larger and `f` times smaller (against
    /// the model error and the prior); the range dependence one power steeper and one shallower.
    /// With `robust_factor` 1, the assumed model alone.
    pub fn family(&self) -> Vec<Variation> {
        let f = self.robust_factor;
        if f.is_nan() || f <= 1.0 {
            return vec![Variation::NONE];
        }
        let v = |along, across, power| Variation {
            along,
            across,
            power,
        };
        vec![
            Variation::NONE,
            v(f, 1.0, 0.0),
            v(1.0, f, 0.0),
            v(f, f, 0.0),
            v(1.0 / f, 1.0 / f, 0.0),
            v(1.0, 1.0, 1.0),
            v(1.0, 1.0, -1.0),
        ]
    }

    /// The standard deviations (along, across the ray) of the measurement noise at `p` (eye
    /// frame), m, model error not included.
    pub fn noise_at(&self, robot: &Robot, stereo: &Stereo, p: &Vector3<f64>) -> (f64, f64) {
        let z = p.norm().max(1e-6);
        if let Some(fit) = &self.fitted {
            return fit.at(z);
        }
        let k = &stereo.intrinsics;
        let f = 0.5 * (k.fx + k.fy);
        let sigma_z = z * z * self.sigma_disparity_px / (f * stereo.baseline);
        // Pixels of the cap whose normals are within 60 deg of the ray (sin^2 60 = 3/4 of the disc).
        let disc = std::f64::consts::PI * (f * robot.fixture_radius() / z).powi(2);
        let n = (0.75 * disc).max(1.0);
        let along = sigma_z / n.sqrt();
        (along, 1.54 * along)
    }

    /// The covariance of a ball measured at `p` (eye frame) under variation `v` about the
    /// reference range `r_ref` (m): the noise plus the isotropic model error.
    pub fn covariance_varied(
        &self,
        robot: &Robot,
        stereo: &Stereo,
        p: &Vector3<f64>,
        v: &Variation,
        r_ref: f64,
    ) -> Matrix3<f64> {
        let z = p.norm().max(1e-6);
        let (along, across) = self.noise_at(robot, stereo, p);
        let g = (z / r_ref.max(1e-6)).powf(v.power);
        let u = p / z;
        let uu = u * u.transpose();
        uu * (v.along * g * along).powi(2)
            + (Matrix3::identity() - uu) * (v.across * g * across).powi(2)
            + Matrix3::identity() * self.model_sigma_m.powi(2)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::rngs::StdRng;
    use rand::SeedableRng;
    use rand_distr::{Distribution, StandardNormal};

    fn obs_at(p: Vector3<f64>, cov: Option<Matrix3<f64>>) -> Observation {
        Observation {
            rotation: None,
            id: String::new(),
            arm: 0,
            radius: None,
            q_arm: vec![],
            q_head: vec![],
            measured: p,
            covariance: cov,
        }
    }

    /// Covariances of a known law come back exactly: along 2 mm r^2, across 0.4 mm r^1.5.
    #[test]
    fn a_fit_to_covariances_recovers_the_law_that_made_them() {
        let truth = NoiseFit {
            along_at_1m_m: 0.002,
            along_power: 2.0,
            across_at_1m_m: 0.0004,
            across_power: 1.5,
            measurements: 0,
            range_m: [0.0, 0.0],
            source: NoiseSource::Covariances,
        };
        let obs: Vec<Observation> = (0..12)
            .map(|i| {
                let p = Vector3::new(
                    0.1 * (i as f64 - 6.0),
                    0.05 * i as f64,
                    0.5 + 0.08 * i as f64,
                );
                let (a, c) = truth.at(p.norm());
                let u = p.normalize();
                let uu = u * u.transpose();
                let cov = uu * a * a + (Matrix3::identity() - uu) * c * c;
                obs_at(p, Some(cov))
            })
            .collect();
        let fit = NoiseFit::from_covariances(&obs).unwrap();
        assert!((fit.along_at_1m_m / 0.002 - 1.0).abs() < 1e-9, "{fit:?}");
        assert!((fit.along_power - 2.0).abs() < 1e-9, "{fit:?}");
        assert!((fit.across_at_1m_m / 0.0004 - 1.0).abs() < 1e-9, "{fit:?}");
        assert!((fit.across_power - 1.5).abs() < 1e-9, "{fit:?}");
        assert_eq!(fit.measurements, 12);
        // Two measurements are not a fit.
        assert!(NoiseFit::from_covariances(&obs[..2]).is_err());
        assert!(NoiseFit::from_covariances(&[obs_at(Vector3::z(), None)]).is_err());
    }

    /// The along/across split of squared residuals drawn from a known law, with the chi-square
    /// log corrections, recovers it within sampling error (2000 draws: the fitted log standard
    /// deviation at 1 m has a standard error of about 3 % and the power one of about 0.08, so the
    /// bounds are three to four of them; without the corrections the along-ray fit is 47 % low).
    #[test]
    fn the_log_chi_square_corrections_make_a_residual_fit_unbiased() {
        let mut r = StdRng::seed_from_u64(5);
        let (a1, c1) = (0.003, 0.0006);
        let mut lr = Vec::new();
        let mut la = Vec::new();
        let mut lc = Vec::new();
        for i in 0..2000 {
            let range = 0.5 + (i % 20) as f64 * 0.05;
            let (sa, sc) = (a1 * range * range, c1 * range * range);
            let n = |r: &mut StdRng| -> f64 { StandardNormal.sample(r) };
            let along2 = (sa * n(&mut r)).powi(2);
            let across2 = (sc * n(&mut r)).powi(2) + (sc * n(&mut r)).powi(2);
            lr.push(f64::ln(range));
            la.push(0.5 * (along2.ln() - LN_CHI2_1));
            lc.push(0.5 * ((0.5 * across2).ln() - LN_CHI2_2_OVER_2));
        }
        let fit = NoiseFit::from_logs(&lr, &la, &lc, NoiseSource::Residuals, "x").unwrap();
        assert!((fit.along_at_1m_m / a1 - 1.0).abs() < 0.1, "{fit:?}");
        assert!((fit.across_at_1m_m / c1 - 1.0).abs() < 0.1, "{fit:?}");
        assert!((fit.along_power - 2.0).abs() < 0.3, "{fit:?}");
        assert!((fit.across_power - 2.0).abs() < 0.3, "{fit:?}");
    }

    #[test]
    fn the_family_spans_the_factor_and_collapses_at_one() {
        let mut m = MeasurementModel::default();
        assert_eq!(m.family().len(), 7);
        assert!(m.family().iter().any(|v| v.along == 3.0 && v.across == 1.0));
        m.robust_factor = 1.0;
        assert_eq!(m.family(), vec![Variation::NONE]);
    }
}
