//! The calibration problem: observations, the residuals of the kinematic prediction against them,
//! and their exact Jacobian with respect to the free variables.
//!
//! Residual of pose `i`: `e_i = W_i (P_pred,i(x) - P_meas,i)`, whitened by `W_i = L_i^-1` where
//! `L_i L_i^T` is the measurement's covariance (or `sigma I`). A robust loss `rho` enters in its
//! square-root form: the residual block becomes `g(s) e_i` with `s = |e_i|^2` and
//! `g(s) = sqrt(rho(s) / s)`, so that the sum of squares is exactly `sum rho(s_i)` and its Jacobian
//! `(g I + 2 g'(s) e e^T) W J` is exact (no reweighting loop). A Gaussian prior adds rows
//! `(x_k - c_k) / sigma_k`.

use super::free::FreeSet;
use crate::robot::{FixtureJacobian, Params, Rig};
use nalgebra::{DMatrix, DVector, Matrix3, Vector3};

/// One calibration measurement: the joint readings and where vision saw the fixture.
#[derive(Clone, Debug, PartialEq)]
pub struct Observation {
    /// Pose id (as in the dataset).
    pub id: String,
    /// Arm readings, rad.
    pub q_arm: Vec<f64>,
    /// Head readings, rad.
    pub q_head: Vec<f64>,
    /// The fixture centre measured in the eye frame, m.
    pub measured: Vector3<f64>,
    /// The measurement's covariance, m^2, if the detector gave one.
    pub covariance: Option<Matrix3<f64>>,
}

/// A robust loss on the squared whitened residual norm `s` of a pose.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(tag = "type", rename_all = "snake_case")]
pub enum Loss {
    /// Plain least squares, `rho(s) = s`.
    L2,
    /// Huber: quadratic up to `k` (whitened units, i.e. standard deviations), linear beyond.
    Huber {
        /// Threshold.
        k: f64,
    },
    /// Cauchy: `k^2 ln(1 + s / k^2)`; a wrongly found ball barely pulls.
    Cauchy {
        /// Scale.
        k: f64,
    },
    /// The paper's objective, a sum of distances: `rho(s) = 2 sqrt(s)`.
    Distance,
}

impl Loss {
    /// `rho(s)` and `rho'(s)`.
    pub fn rho(&self, s: f64) -> (f64, f64) {
        match *self {
            Loss::L2 => (s, 1.0),
            Loss::Huber { k } => {
                if s <= k * k {
                    (s, 1.0)
                } else {
                    let r = s.sqrt();
                    (2.0 * k * r - k * k, k / r)
                }
            }
            Loss::Cauchy { k } => {
                let c = k * k;
                (c * (1.0 + s / c).ln(), 1.0 / (1.0 + s / c))
            }
            Loss::Distance => {
                let r = s.max(1e-30).sqrt();
                (2.0 * r, 1.0 / r)
            }
        }
    }

    /// `g(s) = sqrt(rho / s)` and `g'(s)`.
    fn g(&self, s: f64) -> (f64, f64) {
        if matches!(self, Loss::L2) {
            return (1.0, 0.0);
        }
        let s = s.max(1e-30);
        let (rho, d) = self.rho(s);
        let g = (rho / s).sqrt();
        let dg = (d * s - rho) / (2.0 * s * s * g);
        (g, dg)
    }
}

/// How measurements are weighted.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(tag = "type", rename_all = "snake_case")]
pub enum Weighting {
    /// Every axis of every measurement with the same standard deviation (m).
    Isotropic {
        /// Standard deviation, m.
        sigma: f64,
    },
    /// Each measurement by its own covariance (from the BallFinder); measurements without one use
    /// `fallback_sigma` (m) on every axis.
    Covariance {
        /// Standard deviation for measurements without covariance, m.
        fallback_sigma: f64,
    },
}

/// A Gaussian prior on the free variables: `x_k ~ N(center_k, sigma_k^2)`.
#[derive(Clone, Debug, PartialEq)]
pub struct Prior {
    /// Centre per free variable (SI).
    pub center: Vec<f64>,
    /// Standard deviation per free variable (SI; infinite = no prior on that one).
    pub sigma: Vec<f64>,
}

/// The least-squares problem: a rig, a start parameter set that is never edited, the free variables,
/// and the observations.
pub struct Problem<'a> {
    rig: &'a Rig,
    base: Params,
    free: FreeSet,
    obs: &'a [Observation],
    whiten: Vec<Matrix3<f64>>,
    loss: Loss,
    prior: Option<Prior>,
}

impl<'a> Problem<'a> {
    /// Builds the problem. Covariances that are not positive definite fall back to the isotropic
    /// sigma of the weighting (callers validate observations first and report such cases).
    pub fn new(
        rig: &'a Rig,
        base: Params,
        free: FreeSet,
        obs: &'a [Observation],
        weighting: Weighting,
        loss: Loss,
        prior: Option<Prior>,
    ) -> Problem<'a> {
        let iso = |s: f64| Matrix3::identity() / s;
        let whiten = obs
            .iter()
            .map(|o| match weighting {
                Weighting::Isotropic { sigma } => iso(sigma),
                Weighting::Covariance { fallback_sigma } => o
                    .covariance
                    .and_then(|c| c.cholesky())
                    .and_then(|ch| ch.l().try_inverse())
                    .unwrap_or_else(|| iso(fallback_sigma)),
            })
            .collect();
        Problem {
            rig,
            base,
            free,
            obs,
            whiten,
            loss,
            prior,
        }
    }

    /// The free variables.
    pub fn free(&self) -> &FreeSet {
        &self.free
    }

    /// The start parameters the free variables are applied to.
    pub fn base(&self) -> &Params {
        &self.base
    }

    /// The observations.
    pub fn observations(&self) -> &[Observation] {
        self.obs
    }

    /// The loss.
    pub fn loss(&self) -> Loss {
        self.loss
    }

    /// The prior, if any.
    pub fn prior(&self) -> Option<&Prior> {
        self.prior.as_ref()
    }

    /// A copy of the problem with another loss (used to analyse and to report the plain fit).
    pub fn with_loss(&self, loss: Loss) -> Problem<'a> {
        Problem {
            rig: self.rig,
            base: self.base.clone(),
            free: self.free.clone(),
            obs: self.obs,
            whiten: self.whiten.clone(),
            loss,
            prior: self.prior.clone(),
        }
    }

    /// Number of prior rows.
    fn n_prior(&self) -> usize {
        self.prior
            .as_ref()
            .map(|p| p.sigma.iter().filter(|s| s.is_finite()).count())
            .unwrap_or(0)
    }

    /// Number of residual rows: 3 per observation plus the prior rows.
    pub fn n_residuals(&self) -> usize {
        3 * self.obs.len() + self.n_prior()
    }

    /// Number of measurement rows (3 per observation).
    pub fn n_measurement_rows(&self) -> usize {
        3 * self.obs.len()
    }

    /// The full parameter vector for free values `x`.
    pub fn params(&self, x: &[f64]) -> Params {
        self.free.apply(&self.base, x)
    }

    /// Per observation, the prediction error `P_pred - P_meas` (eye frame, m, not whitened).
    pub fn errors(&self, x: &[f64]) -> Vec<Vector3<f64>> {
        let p = self.params(x);
        self.obs
            .iter()
            .map(|o| {
                self.rig
                    .fixture_in_eye(&p, &o.q_arm, &o.q_head)
                    .map(|pred| pred - o.measured)
                    .unwrap_or_else(|_| Vector3::repeat(f64::NAN))
            })
            .collect()
    }

    /// The paper's objective: the sum of the distances between predicted and measured positions, m.
    pub fn paper_cost(&self, x: &[f64]) -> f64 {
        self.errors(x).iter().map(|e| e.norm()).sum()
    }

    /// The residual vector at `x`.
    pub fn residuals(&self, x: &[f64]) -> DVector<f64> {
        let mut r = DVector::zeros(self.n_residuals());
        for (i, e) in self.errors(x).iter().enumerate() {
            let w = self.whiten[i] * e;
            let (g, _) = self.loss.g(w.norm_squared());
            r.fixed_rows_mut::<3>(3 * i).copy_from(&(w * g));
        }
        self.prior_rows(x, &mut r, None);
        r
    }

    /// Half the sum of squared residuals: what least squares minimises.
    pub fn cost(&self, x: &[f64]) -> f64 {
        0.5 * self.residuals(x).norm_squared()
    }

    fn prior_rows(&self, x: &[f64], r: &mut DVector<f64>, mut jac: Option<&mut DMatrix<f64>>) {
        let Some(prior) = &self.prior else { return };
        let mut row = 3 * self.obs.len();
        for k in 0..x.len() {
            let s = prior.sigma[k];
            if !s.is_finite() {
                continue;
            }
            r[row] = (x[k] - prior.center[k]) / s;
            if let Some(j) = jac.as_deref_mut() {
                j[(row, k)] = 1.0 / s;
            }
            row += 1;
        }
    }

    /// The residual vector and its Jacobian (rows x free variables) at `x`.
    pub fn residuals_and_jacobian(
        &self,
        x: &[f64],
        buf: &mut FixtureJacobian,
    ) -> (DVector<f64>, DMatrix<f64>) {
        let n = self.free.len();
        let mut r = DVector::zeros(self.n_residuals());
        let mut j = DMatrix::zeros(self.n_residuals(), n);
        let mut block = DMatrix::zeros(3, n);
        let p = self.params(x);
        for (i, o) in self.obs.iter().enumerate() {
            let pred = match self
                .rig
                .fixture_in_eye_jacobian(&p, &o.q_arm, &o.q_head, buf)
            {
                Ok(v) => v,
                Err(_) => {
                    r.fixed_rows_mut::<3>(3 * i).fill(f64::NAN);
                    continue;
                }
            };
            self.free.gather(&buf.params, &mut block, 0);
            let w = self.whiten[i];
            let e = w * (pred - o.measured);
            let (g, dg) = self.loss.g(e.norm_squared());
            r.fixed_rows_mut::<3>(3 * i).copy_from(&(e * g));
            let wj = w * &block;
            if dg == 0.0 {
                j.view_mut((3 * i, 0), (3, n)).copy_from(&(wj * g));
            } else {
                let m = Matrix3::identity() * g + e * e.transpose() * (2.0 * dg);
                j.view_mut((3 * i, 0), (3, n)).copy_from(&(m * wj));
            }
        }
        self.prior_rows(x, &mut r, Some(&mut j));
        (r, j)
    }
}
