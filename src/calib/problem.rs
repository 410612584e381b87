//! The calibration problem: observations, the residuals of the kinematic prediction against them,
//! and their exact Jacobian with respect to the free variables.
//!
//! Residual of pose `i`: `e_i = W_i (P_pred,i(x) - P_meas,i)`, whitened by `W_i = L_i^-1` where
//! `L_i L_i^T` is the measurement's covariance (or `sigma I`). A robust loss `rho` enters in its
//! square-root form: the residual block becomes `g(s) e_i` with `s = |e_i|^2` and
//! `g(s) = sqrt(rho(s) / s)`, so that the sum of squares is exactly `sum rho(s_i)` and its Jacobian
//! `(g I + 2 g'(s) e e^T) W J` is exact (no reweighting loop). A Gaussian prior adds rows
//! `(x_k - c_k) / sigma_k`.
//!
//! The prediction is what the stereo head reports: the kinematic prediction through the rig's
//! stereo slots ([`Rig::stereo_apparent`]; the point itself while they are zero). With the known
//! radius in use ([`Problem::with_radius`]), each observation whose detector measured the ball's
//! radius adds a row `(r_apparent(x) - r_meas) / sd_r`, plain least squares: the ball's radius is
//! known, so a stereo head that sees it too large or too small tells its own depth scale.
//!
//! An observation with a measured target rotation `R_meas` (a board's or a tag's pose) adds three
//! rows `log(R_meas^T R_pred) / sigma_rot`, the rotation vector from the measured to the
//! predicted target frame (in the target frame), plain least squares, with the exact Jacobian
//! `J_r^-1(e) R_pred^T Omega / sigma_rot` (`Omega` the target's angular velocity in the eye per
//! variable). `sigma_rot` is the pose's position standard deviation (from its weighting) times a
//! ratio, [`DEFAULT_ROTATION_RAD_PER_M`] unless [`Problem::with_rotation_weight`] says otherwise:
//! the unmodeled errors that dominate a real robot's residuals move both together.

use super::free::FreeSet;
use super::so3::{log as log_so3, right_jacobian_inverse};
use crate::base::Observation;
use crate::robot::{FixtureJacobian, Params, PreparedPose, Rig, StepMask};
use nalgebra::{DMatrix, DVector, Matrix3, Vector3};

/// The default weight of a measured rotation against a position: 2 mrad per mm (the middle of
/// the 1.6-2.4 mrad per mm FIGAROH's TIAGo study whitens a chessboard's pose with).
pub const DEFAULT_ROTATION_RAD_PER_M: f64 = 2.0;

/// A measured-rotation block: observation `obs` saw its target at rotation `measured` (eye
/// frame), weighted by `sigma` (rad).
#[derive(Clone, Copy, Debug, PartialEq)]
struct RotationRow {
    obs: usize,
    measured: Matrix3<f64>,
    sigma: f64,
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
    /// Each measurement's covariance plus an isotropic model-error variance `model_sigma^2 I`:
    /// the errors the kinematic model does not describe (joint slop, compliance, the grasp), of
    /// which the finder's covariance knows nothing. `model_sigma: None` estimates it with the
    /// parameters ([`super::calibrate`]: variance-component estimation), which is the default.
    CovariancePlusModel {
        /// Standard deviation for measurements without covariance, m.
        fallback_sigma: f64,
        /// The model error's standard deviation per axis, m (None: estimate it).
        model_sigma: Option<f64>,
    },
}

impl Weighting {
    /// The covariance this weighting gives an observation, m^2.
    pub fn covariance(&self, o: &Observation) -> Matrix3<f64> {
        let iso = |s: f64| Matrix3::identity() * (s * s);
        let own = |fallback: f64| {
            o.covariance
                .filter(|c| c.iter().all(|v| v.is_finite()) && c.cholesky().is_some())
                .unwrap_or_else(|| iso(fallback))
        };
        match *self {
            Weighting::Isotropic { sigma } => iso(sigma),
            Weighting::Covariance { fallback_sigma } => own(fallback_sigma),
            Weighting::CovariancePlusModel {
                fallback_sigma,
                model_sigma,
            } => own(fallback_sigma) + iso(model_sigma.unwrap_or(0.0)),
        }
    }

    /// The whitening of an observation: the inverse Cholesky factor of its covariance.
    pub fn whitening(&self, o: &Observation) -> Matrix3<f64> {
        let c = self.covariance(o);
        c.cholesky()
            .and_then(|ch| ch.l().try_inverse())
            .unwrap_or_else(|| Matrix3::identity() / c.trace().max(1e-300).sqrt())
    }
}

/// A Gaussian prior on the free variables: `x_k ~ N(center_k, sigma_k^2)`.
#[derive(Clone, Debug, PartialEq)]
pub struct Prior {
    /// Centre per free variable (SI).
    pub center: Vec<f64>,
    /// Standard deviation per free variable (SI; infinite = no prior on that one).
    pub sigma: Vec<f64>,
}

/// A known-radius row: observation `obs` measured the ball's radius `measured` (m) with standard
/// deviation `sd`; the ball's radius is `known`.
#[derive(Clone, Copy, Debug, PartialEq)]
struct RadiusRow {
    obs: usize,
    known: f64,
    measured: f64,
    sd: f64,
}

impl RadiusRow {
    /// The whitened residual at kinematic prediction `kin` (eye frame) and its derivatives with
    /// respect to `kin.z`, the baseline error and the disparity offset.
    fn at(&self, rig: &Rig, p: &Params, kin: &Vector3<f64>) -> (f64, f64, f64, f64) {
        let (r, d_z, d_e, d_delta) = rig.stereo_apparent_radius(p, kin, self.known);
        let w = 1.0 / self.sd;
        ((r - self.measured) * w, d_z * w, d_e * w, d_delta * w)
    }
}

/// The least-squares problem: a rig, a start parameter set that is never edited, the free variables,
/// and the observations.
pub struct Problem<'a> {
    rig: &'a Rig,
    base: Params,
    free: FreeSet,
    obs: &'a [Observation],
    /// Each observation's readings, checked and with their trigonometry done (None: invalid).
    poses: Vec<Option<PreparedPose>>,
    /// The Jacobian columns the free variables need.
    mask: StepMask,
    whiten: Vec<Matrix3<f64>>,
    loss: Loss,
    prior: Option<Prior>,
    /// With the known radius in use: one per observation with a measured radius, in order.
    radius_rows: Vec<RadiusRow>,
    /// One per observation with a measured rotation, in order (after the radius rows).
    rotation_rows: Vec<RotationRow>,
    /// The free variables that are the stereo slots (baseline error, disparity offset).
    stereo_vars: [Option<usize>; 2],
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
        let whiten = obs.iter().map(|o| weighting.whitening(o)).collect();
        let poses = obs
            .iter()
            .map(|o| rig.prepare_pose_of(o.arm, &o.q_arm, &o.q_head).ok())
            .collect();
        let s0 = rig.stereo_offset();
        let stereo_vars = [0, 1].map(|k| free.params.iter().position(|p| p.root == s0 + k));
        let mut wanted = vec![false; rig.n_params()];
        for p in &free.params {
            wanted[p.root] = true;
            for &(f, _) in &p.followers {
                wanted[f] = true;
            }
        }
        let mask = rig.step_mask(&wanted);
        Problem {
            rig,
            base,
            free,
            obs,
            poses,
            mask,
            whiten,
            loss,
            prior,
            radius_rows: Vec::new(),
            rotation_rows: Vec::new(),
            stereo_vars,
        }
        .with_rotation_weight(Some(DEFAULT_ROTATION_RAD_PER_M))
    }

    /// The same problem with measured rotations weighted at `rad_per_m` (each pose's rotation
    /// standard deviation its position one times this, rad per m), or left out (None: positions
    /// only).
    pub fn with_rotation_weight(mut self, rad_per_m: Option<f64>) -> Problem<'a> {
        self.rotation_rows = match rad_per_m {
            Some(k) if k > 0.0 && k.is_finite() => self
                .obs
                .iter()
                .enumerate()
                .filter_map(|(i, o)| {
                    let measured = o.rotation?;
                    // The position sigma of the pose's whitening: sqrt(3 / |W|_F^2).
                    let w2 = self.whiten[i].norm_squared();
                    let sigma = k * (3.0 / w2).sqrt();
                    (measured.iter().all(|v| v.is_finite()) && sigma > 0.0).then_some(RotationRow {
                        obs: i,
                        measured,
                        sigma,
                    })
                })
                .collect(),
            _ => Vec::new(),
        };
        self
    }

    /// Number of rotation rows' blocks (observations with a measured rotation in use).
    pub fn n_rotation_blocks(&self) -> usize {
        self.rotation_rows.len()
    }

    /// The same problem with the known fixture radii (`radii[arm]`, m) in use: a row per
    /// observation with a measured radius (see the module's documentation).
    pub fn with_radius(mut self, radii: &[f64]) -> Problem<'a> {
        self.radius_rows = self
            .obs
            .iter()
            .enumerate()
            .filter_map(|(i, o)| {
                let (measured, sd) = o.radius?;
                let known = *radii.get(o.arm)?;
                (measured.is_finite() && sd.is_finite() && sd > 0.0 && known > 0.0).then_some(
                    RadiusRow {
                        obs: i,
                        known,
                        measured,
                        sd,
                    },
                )
            })
            .collect();
        self
    }

    /// Number of radius rows (0 unless [`Problem::with_radius`] found measured radii).
    pub fn n_radius_rows(&self) -> usize {
        self.radius_rows.len()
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

    /// Number of prior rows.
    fn n_prior(&self) -> usize {
        self.prior
            .as_ref()
            .map(|p| p.sigma.iter().filter(|s| s.is_finite()).count())
            .unwrap_or(0)
    }

    /// Number of residual rows: 3 per observation, the radius rows, then the prior rows.
    pub fn n_residuals(&self) -> usize {
        self.n_measurement_rows() + self.n_prior()
    }

    /// Number of measurement rows: 3 per observation, the radius rows, 3 per measured rotation.
    pub fn n_measurement_rows(&self) -> usize {
        3 * self.obs.len() + self.radius_rows.len() + 3 * self.rotation_rows.len()
    }

    /// The first rotation row.
    fn rotation_base(&self) -> usize {
        3 * self.obs.len() + self.radius_rows.len()
    }

    /// The full parameter vector for free values `x`.
    pub fn params(&self, x: &[f64]) -> Params {
        self.free.apply(&self.base, x)
    }

    /// Per observation, the prediction error `P_pred - P_meas` (eye frame, m, not whitened).
    pub fn errors(&self, x: &[f64]) -> Vec<Vector3<f64>> {
        self.predict(x).0
    }

    /// One pass of the kinematics at `x`: per observation the prediction error (through the stereo
    /// slots), and the whitened radius rows from the same predictions.
    fn predict(&self, x: &[f64]) -> (Vec<Vector3<f64>>, Vec<f64>) {
        let (e, r, _) = self.predict_all(x);
        (e, r)
    }

    /// [`Self::predict`] and the whitened rotation rows.
    #[allow(clippy::type_complexity)]
    fn predict_all(&self, x: &[f64]) -> (Vec<Vector3<f64>>, Vec<f64>, Vec<Vector3<f64>>) {
        let p = self.params(x);
        let nan = Vector3::repeat(f64::NAN);
        let Ok(prep) = self.rig.prepare(&p) else {
            return (
                vec![nan; self.obs.len()],
                vec![f64::NAN; self.radius_rows.len()],
                vec![nan; self.rotation_rows.len()],
            );
        };
        let rotation = self
            .rotation_rows
            .iter()
            .map(|row| match &self.poses[row.obs] {
                Some(pose) => {
                    let pred = prep.target_in_eye_at(pose).rot;
                    log_so3(&(row.measured.transpose() * pred)) / row.sigma
                }
                None => nan,
            })
            .collect();
        let kin: Vec<Option<Vector3<f64>>> = self
            .poses
            .iter()
            .map(|pose| pose.as_ref().map(|pose| prep.fixture_in_eye_at(pose)))
            .collect();
        let errors = self
            .obs
            .iter()
            .zip(&kin)
            .map(|(o, k)| match k {
                Some(k) => self.rig.stereo_apparent(&p, k).0 - o.measured,
                None => nan,
            })
            .collect();
        let radius = self
            .radius_rows
            .iter()
            .map(|row| match &kin[row.obs] {
                Some(k) => row.at(self.rig, &p, k).0,
                None => f64::NAN,
            })
            .collect();
        (errors, radius, rotation)
    }

    /// The paper's objective: the sum of the distances between predicted and measured positions, m.
    pub fn paper_cost(&self, x: &[f64]) -> f64 {
        self.errors(x).iter().map(|e| e.norm()).sum()
    }

    /// The residual vector at `x`.
    pub fn residuals(&self, x: &[f64]) -> DVector<f64> {
        let (errors, radius, rotation) = self.predict_all(x);
        self.assemble(x, &errors, &radius, &rotation)
    }

    /// The residual vector at `x` from the prediction errors there.
    pub fn residuals_from_errors(&self, x: &[f64], errors: &[Vector3<f64>]) -> DVector<f64> {
        let (radius, rotation) = if self.radius_rows.is_empty() && self.rotation_rows.is_empty() {
            (Vec::new(), Vec::new())
        } else {
            let (_, r, w) = self.predict_all(x);
            (r, w)
        };
        self.assemble(x, errors, &radius, &rotation)
    }

    /// The residual vector from the prediction errors and the whitened radius and rotation rows
    /// at `x`.
    fn assemble(
        &self,
        x: &[f64],
        errors: &[Vector3<f64>],
        radius: &[f64],
        rotation: &[Vector3<f64>],
    ) -> DVector<f64> {
        let mut r = DVector::zeros(self.n_residuals());
        for (i, e) in errors.iter().enumerate() {
            let w = self.whiten[i] * e;
            let (g, _) = self.loss.g(w.norm_squared());
            r.fixed_rows_mut::<3>(3 * i).copy_from(&(w * g));
        }
        let base = 3 * self.obs.len();
        for (k, v) in radius.iter().enumerate() {
            r[base + k] = *v;
        }
        let rb = self.rotation_base();
        for (k, v) in rotation.iter().enumerate() {
            r.fixed_rows_mut::<3>(rb + 3 * k).copy_from(v);
        }
        self.prior_rows(x, &mut r, None);
        r
    }

    /// Half the sum of squared residuals: what least squares minimises.
    pub fn cost(&self, x: &[f64]) -> f64 {
        0.5 * self.residuals(x).norm_squared()
    }

    /// Per pose, the norm of the whitened error (standard deviations), before any robust loss.
    pub fn whitened_norms(&self, errors: &[Vector3<f64>]) -> Vec<f64> {
        errors
            .iter()
            .zip(&self.whiten)
            .map(|(e, w)| (w * e).norm())
            .collect()
    }

    fn prior_rows(&self, x: &[f64], r: &mut DVector<f64>, mut jac: Option<&mut DMatrix<f64>>) {
        let Some(prior) = &self.prior else { return };
        let mut row = self.n_measurement_rows();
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

    /// The prediction errors, the residual vector and its Jacobian (rows x free variables) at `x`.
    pub fn linearize(&self, x: &[f64], buf: &mut FixtureJacobian) -> Linearization {
        let n = self.free.len();
        let mut r = DVector::zeros(self.n_residuals());
        let mut j = DMatrix::zeros(self.n_residuals(), n);
        let mut errors = vec![Vector3::repeat(f64::NAN); self.obs.len()];
        let mut block = DMatrix::zeros(3, n);
        let mut ang = DMatrix::zeros(3, n);
        let mut rotation_row = 0;
        let rotation_base = self.rotation_base();
        let p = self.params(x);
        let Ok(prep) = self.rig.prepare(&p) else {
            r.fill(f64::NAN);
            return Linearization {
                errors,
                residuals: r,
                jacobian: j,
            };
        };
        let s0 = self.rig.stereo_offset();
        let stereo_on =
            p[s0] != 0.0 || p[s0 + 1] != 0.0 || self.stereo_vars.iter().any(|v| v.is_some());
        let mut radius_row = 0;
        let radius_base = 3 * self.obs.len();
        for (i, (o, pose)) in self.obs.iter().zip(&self.poses).enumerate() {
            let Some(pose) = pose else {
                r.fixed_rows_mut::<3>(3 * i).fill(f64::NAN);
                if self
                    .radius_rows
                    .get(radius_row)
                    .is_some_and(|rr| rr.obs == i)
                {
                    r[radius_base + radius_row] = f64::NAN;
                    radius_row += 1;
                }
                if self
                    .rotation_rows
                    .get(rotation_row)
                    .is_some_and(|rr| rr.obs == i)
                {
                    r.fixed_rows_mut::<3>(rotation_base + 3 * rotation_row)
                        .fill(f64::NAN);
                    rotation_row += 1;
                }
                continue;
            };
            let kin = prep.fixture_in_eye_jacobian_masked(pose, &self.mask, buf);
            let rot_row = self
                .rotation_rows
                .get(rotation_row)
                .filter(|rr| rr.obs == i)
                .copied();
            self.free.gather(
                buf,
                &kin,
                o.arm,
                &p,
                x,
                &mut block,
                rot_row.is_some().then_some(&mut ang),
            );
            if let Some(rr) = rot_row {
                let pred = buf.target_rotation;
                let e = log_so3(&(rr.measured.transpose() * pred));
                let row = rotation_base + 3 * rotation_row;
                r.fixed_rows_mut::<3>(row).copy_from(&(e / rr.sigma));
                let m = right_jacobian_inverse(&e) * pred.transpose() / rr.sigma;
                // The stereo head's slots turn nothing.
                for v in self.stereo_vars.iter().flatten() {
                    ang.column_mut(*v).fill(0.0);
                }
                j.view_mut((row, 0), (3, n)).gemm(1.0, &m, &ang, 0.0);
                rotation_row += 1;
            }
            // The stereo head's slots have no kinematic column.
            for v in self.stereo_vars.iter().flatten() {
                block.column_mut(*v).fill(0.0);
            }
            if let Some(rr) = self.radius_rows.get(radius_row).filter(|rr| rr.obs == i) {
                let (res, d_z, d_e, d_delta) = rr.at(self.rig, &p, &kin);
                let row = radius_base + radius_row;
                r[row] = res;
                for c in 0..n {
                    j[(row, c)] = d_z * block[(2, c)];
                }
                for (k, d) in [d_e, d_delta].into_iter().enumerate() {
                    if let Some(v) = self.stereo_vars[k] {
                        j[(row, v)] = d;
                    }
                }
                radius_row += 1;
            }
            let pred = if stereo_on {
                let (seen, d_p, d_e, d_delta) = self.rig.stereo_apparent(&p, &kin);
                for c in 0..n {
                    let v = d_p * block.fixed_view::<3, 1>(0, c);
                    block.fixed_view_mut::<3, 1>(0, c).copy_from(&v);
                }
                for (k, d) in [d_e, d_delta].into_iter().enumerate() {
                    if let Some(v) = self.stereo_vars[k] {
                        block.set_column(v, &d);
                    }
                }
                seen
            } else {
                kin
            };
            errors[i] = pred - o.measured;
            let w = self.whiten[i];
            let e = w * errors[i];
            let (g, dg) = self.loss.g(e.norm_squared());
            r.fixed_rows_mut::<3>(3 * i).copy_from(&(e * g));
            let m = if dg == 0.0 {
                w * g
            } else {
                (Matrix3::identity() * g + e * e.transpose() * (2.0 * dg)) * w
            };
            j.view_mut((3 * i, 0), (3, n)).gemm(1.0, &m, &block, 0.0);
        }
        self.prior_rows(x, &mut r, Some(&mut j));
        Linearization {
            errors,
            residuals: r,
            jacobian: j,
        }
    }
}

/// The problem linearised at a point.
#[derive(Clone, Debug)]
pub struct Linearization {
    /// Per pose, `P_pred - P_meas` (m).
    pub errors: Vec<Vector3<f64>>,
    /// The residual vector.
    pub residuals: DVector<f64>,
    /// Its Jacobian with respect to the free variables.
    pub jacobian: DMatrix<f64>,
}
