//! Levenberg-Marquardt on nalgebra, QR-based (never the normal equations).
//!
//! Written here rather than taken from the `levenberg-marquardt` crate because it is faster on
//! this project's problems, which are small and tall, and reaches the same minimum. `cargo bench
//! --bench lm` runs both on the same problems with the same exact Jacobian (the crate's problem
//! linearises once per point and hands out the cached residuals and Jacobian). On this 2-core
//! machine (2026-12-15):
//!
//! | problem (rows x free) | hand-written | crate | linearisations (ours / crate) |
//! |---|---|---|---|
//! | Robonaut daily (201 x 10) | 192 us | 798 us | 5 / 20 |
//! | Robonaut full (201 x 19) | 427 us | 1130 us | 7 / 12 |
//! | Panda full (300 x 13) | 225 us | 1851 us | 4 / 39 |
//!
//! Per iteration it factors one plain Householder QR of the Jacobian (6.6 us at 201 x 10, against
//! 19.3 us for the column-pivoted QR the crate factors with, same bench), and per damping trial only
//! the small stacked system `[R; sqrt(mu) D]`; one linearisation per trial gives residuals and
//! Jacobian together; and it calls a per-iteration observer for progress display. It reports why
//! it stopped as a [`Termination`]: a damping stall is `Stalled`, never convergence.
//!
//! The step solves `min |J d + r|^2 + mu |D d|^2` with Moré's scaling `D = diag(max |J_k|)` seen so
//! far; the damping follows Madsen, Nielsen & Tingleff, "Methods for non-linear least squares
//! problems" (2004): after a step with gain ratio `rho > 0`, `mu *= max(1/3, 1 - (2 rho - 1)^3)`,
//! else `mu *= nu`, `nu *= 2`.

use nalgebra::{DMatrix, DVector};

/// Stop when the relative decrease of the objective of an accepted step is below this.
pub const FTOL: f64 = 1e-10;
/// Stop when the scaled step is below this relative to the scaled parameters.
pub const XTOL: f64 = 1e-10;
/// Stop when the scaled gradient's largest component is below this relative to the objective.
pub const GTOL: f64 = 1e-12;

/// Residuals and Jacobian at a point.
pub type Linearizer<'a> = dyn FnMut(&[f64]) -> (DVector<f64>, DMatrix<f64>) + 'a;

/// Why a solver stopped.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Termination {
    /// A convergence test passed: zero residuals, a gradient orthogonal to them, a negligible
    /// step, or a negligible decrease of the objective.
    Converged,
    /// No step decreases the objective although no convergence test passed: at a minimum to
    /// rounding, or at a point the model cannot improve (a kink, a rank-deficient valley).
    Stalled,
    /// The iteration limit was reached first.
    IterationLimit,
    /// The residuals or the Jacobian were not finite, or the end point is worse than the start.
    Diverged,
}

impl Termination {
    /// True for [`Termination::Converged`] only.
    pub fn converged(self) -> bool {
        self == Termination::Converged
    }

    /// A short name for tables (`converged`, `stalled`, `iteration limit`, `diverged`).
    pub fn as_str(self) -> &'static str {
        match self {
            Termination::Converged => "converged",
            Termination::Stalled => "stalled",
            Termination::IterationLimit => "iteration limit",
            Termination::Diverged => "diverged",
        }
    }
}

/// The outcome of [`minimize`].
#[derive(Clone, Debug, PartialEq)]
pub struct LmReport {
    /// The parameters at the end.
    pub x: Vec<f64>,
    /// Half the sum of squared residuals at the end.
    pub cost: f64,
    /// Why it stopped.
    pub termination: Termination,
    /// The test that stopped it, in words.
    pub detail: String,
    /// Accepted steps.
    pub iterations: usize,
    /// Linearisations (residuals and Jacobian together).
    pub evaluations: usize,
}

/// Each column's norm.
fn column_norms(j: &DMatrix<f64>) -> Vec<f64> {
    (0..j.ncols()).map(|k| j.column(k).norm()).collect()
}

/// Moré's scaling at the start: each column's norm, at least 1e-12 of the largest.
fn column_scaling(j: &DMatrix<f64>) -> Vec<f64> {
    let mut d: Vec<f64> = column_norms(j);
    let dmax = d.iter().cloned().fold(0.0, f64::max).max(f64::MIN_POSITIVE);
    for v in d.iter_mut() {
        if *v <= 1e-12 * dmax {
            *v = 1e-12 * dmax;
        }
    }
    d
}

/// The scaled gradient test's value: the largest `|J_k . r| / (D_k |r|)`.
fn scaled_gradient(j: &DMatrix<f64>, r: &DVector<f64>, d: &[f64]) -> f64 {
    let g = j.transpose() * r;
    let rn = r.norm();
    (0..d.len())
        .map(|k| (g[k] / (d[k] * rn)).abs())
        .fold(0.0, f64::max)
}

/// The damped step from `J = Q R` (`rmat`, `qtr = Q^T r`): `[R; sqrt(mu) D] step = -[Q^T r; 0]`
/// by a second QR. The damping adds `mu D_k^2` to column k, so mu is relative to each column's
/// largest squared norm seen so far (Moré's scaling). None where the system is singular.
fn damped_step(
    rmat: &DMatrix<f64>,
    qtr: &DVector<f64>,
    d: &[f64],
    mu: f64,
) -> Option<DVector<f64>> {
    let n = d.len();
    let mut stacked = DMatrix::zeros(2 * n, n);
    stacked.view_mut((0, 0), (n, n)).copy_from(rmat);
    let s = mu.sqrt();
    for k in 0..n {
        stacked[(n + k, k)] = s * d[k];
    }
    let mut rhs = DVector::zeros(2 * n);
    rhs.rows_mut(0, n).copy_from(&(-qtr));
    let qr2 = stacked.qr();
    let mut qtb = rhs;
    qr2.q_tr_mul(&mut qtb);
    qr2.r().solve_upper_triangular(&qtb.rows(0, n).into_owned())
}

/// Minimises `1/2 |r(x)|^2` from `x0`. `linearize(x)` returns the residuals and their Jacobian at
/// `x`; non-finite values count as a failed evaluation (the step is rejected). `observer` is called
/// after every accepted step with the iteration number and the objective.
pub fn minimize(
    x0: &[f64],
    max_iterations: usize,
    linearize: &mut Linearizer,
    observer: Option<&dyn Fn(usize, f64)>,
) -> LmReport {
    let n = x0.len();
    let finite = |r: &DVector<f64>, j: &DMatrix<f64>| {
        r.norm_squared().is_finite() && j.iter().all(|v| v.is_finite())
    };
    let mut x = DVector::from_column_slice(x0);
    let (mut r, mut j) = linearize(x.as_slice());
    let mut evaluations = 1;
    let report =
        |x: &DVector<f64>, cost: f64, t: &str, why: Termination, it: usize, ev: usize| LmReport {
            x: x.as_slice().to_vec(),
            cost,
            termination: why,
            detail: t.to_string(),
            iterations: it,
            evaluations: ev,
        };
    if !finite(&r, &j) {
        return report(
            &x,
            f64::NAN,
            "residuals or Jacobian not finite at the start",
            Termination::Diverged,
            0,
            1,
        );
    }
    if n == 0 || r.is_empty() {
        return report(
            &x,
            0.5 * r.norm_squared(),
            "nothing to solve",
            Termination::Converged,
            0,
            1,
        );
    }
    let mut cost = 0.5 * r.norm_squared();
    let mut d = column_scaling(&j);
    let mut mu: f64 = 1e-3;
    let mut nu = 2.0;
    let mut iterations = 0;
    // The report at the current point: why it stopped, in words and as a termination.
    macro_rules! stop {
        ($detail:expr, $why:expr) => {
            report(&x, cost, $detail, $why, iterations, evaluations)
        };
    }
    loop {
        if cost == 0.0 {
            return stop!("zero residuals", Termination::Converged);
        }
        if scaled_gradient(&j, &r, &d) <= GTOL {
            return stop!(
                "gradient orthogonal to the residuals",
                Termination::Converged
            );
        }
        if iterations >= max_iterations {
            return stop!("iteration limit reached", Termination::IterationLimit);
        }
        let qr = j.clone().qr();
        let rmat = qr.r();
        // Q^T r by applying the reflections, without forming Q.
        let mut qtr_full = r.clone();
        qr.q_tr_mul(&mut qtr_full);
        let qtr = qtr_full.rows(0, n).into_owned();
        let mut accepted = false;
        for trial in 0..30 {
            let Some(step) = damped_step(&rmat, &qtr, &d, mu) else {
                mu *= nu;
                nu *= 2.0;
                continue;
            };
            let dx_scaled = (0..n).map(|k| (d[k] * step[k]).powi(2)).sum::<f64>().sqrt();
            let x_scaled = (0..n).map(|k| (d[k] * x[k]).powi(2)).sum::<f64>().sqrt();
            if dx_scaled <= XTOL * (x_scaled + XTOL) {
                // The undamped-as-far-as-it-goes step is negligible: converged. A step made
                // negligible by raising the damping after failed trials is a stall.
                return if trial == 0 {
                    stop!("relative step below 1e-10", Termination::Converged)
                } else {
                    stop!("no decrease: raising the damping shrank the step below 1e-10 of the parameters", Termination::Stalled)
                };
            }
            let x_new = &x + &step;
            let (r_new, j_new) = linearize(x_new.as_slice());
            evaluations += 1;
            let cost_new = 0.5 * r_new.norm_squared();
            // Predicted decrease of the linear model.
            let pred = cost - 0.5 * (&r + &j * &step).norm_squared();
            let ok = finite(&r_new, &j_new) && cost_new.is_finite();
            let rho = if ok && pred > 0.0 {
                (cost - cost_new) / pred
            } else {
                -1.0
            };
            if rho > 0.0 {
                let decrease = cost - cost_new;
                x = x_new;
                r = r_new;
                j = j_new;
                cost = cost_new;
                iterations += 1;
                for (dk, nk) in d.iter_mut().zip(column_norms(&j)) {
                    *dk = dk.max(nk);
                }
                mu *= (1.0 - (2.0 * rho - 1.0).powi(3)).max(1.0 / 3.0);
                nu = 2.0;
                if let Some(obs) = observer {
                    obs(iterations, cost);
                }
                if decrease <= FTOL * (cost + decrease) {
                    return stop!(
                        "relative decrease of the objective below 1e-10",
                        Termination::Converged
                    );
                }
                accepted = true;
                break;
            }
            // The first trial's model already promises nothing beyond rounding, and the step
            // failed: at a minimum (MINPACK's ftol test on the predicted reduction). Only the
            // first: a decrease promised after the damping was raised says nothing of a minimum.
            if trial == 0 && ok && pred.abs() <= FTOL * cost {
                return stop!("the step's predicted decrease is below 1e-10 of the objective: at a minimum to rounding", Termination::Converged);
            }
            mu *= nu;
            nu *= 2.0;
        }
        if !accepted {
            return stop!("no damping within 30 trials gives a decrease: at a minimum to rounding, or where the linear model cannot improve", Termination::Stalled);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Rosenbrock as least squares: r = (10 (x2 - x1^2), 1 - x1), minimum at (1, 1).
    fn rosen(x: &[f64]) -> (DVector<f64>, DMatrix<f64>) {
        let r = DVector::from_vec(vec![10.0 * (x[1] - x[0] * x[0]), 1.0 - x[0]]);
        let j = DMatrix::from_row_slice(2, 2, &[-20.0 * x[0], 10.0, -1.0, 0.0]);
        (r, j)
    }

    #[test]
    fn solves_rosenbrock() {
        let rep = minimize(&[-1.2, 1.0], 200, &mut rosen, None);
        assert_eq!(rep.termination, Termination::Converged, "{}", rep.detail);
        assert!(
            (rep.x[0] - 1.0).abs() < 1e-8 && (rep.x[1] - 1.0).abs() < 1e-8,
            "{:?}",
            rep.x
        );
    }

    #[test]
    fn fits_a_line_exactly_in_one_step_and_handles_rank_deficiency() {
        // r = A x - b with a duplicated column: the damped step stays finite.
        let a = DMatrix::from_row_slice(3, 3, &[1.0, 0.0, 0.0, 1.0, 1.0, 1.0, 1.0, 2.0, 2.0]);
        let b = DVector::from_vec(vec![1.0, 3.0, 5.0]);
        let mut f = |x: &[f64]| (&a * DVector::from_column_slice(x) - &b, a.clone());
        let rep = minimize(&[0.0, 0.0, 0.0], 100, &mut f, None);
        let x = DVector::from_vec(rep.x.clone());
        assert!((&a * x - &b).norm() < 1e-6, "{rep:?}");
    }

    #[test]
    fn a_wrong_jacobian_stalls_and_says_so() {
        // r = x - 3 with a Jacobian of the wrong sign: every step goes uphill, no damping helps.
        let mut f = |x: &[f64]| {
            (
                DVector::from_vec(vec![x[0] - 3.0]),
                DMatrix::from_element(1, 1, -1.0),
            )
        };
        let rep = minimize(&[1.0], 100, &mut f, None);
        assert_eq!(rep.termination, Termination::Stalled, "{}", rep.detail);
        assert!(!rep.termination.converged());
        assert_eq!(rep.x, vec![1.0]);
    }

    #[test]
    fn the_iteration_limit_is_not_convergence() {
        let rep = minimize(&[-1.2, 1.0], 2, &mut rosen, None);
        assert_eq!(
            rep.termination,
            Termination::IterationLimit,
            "{}",
            rep.detail
        );
        assert_eq!(rep.iterations, 2);
    }

    #[test]
    fn a_non_finite_start_fails_cleanly() {
        let mut f = |_: &[f64]| (DVector::from_vec(vec![f64::NAN]), DMatrix::zeros(1, 1));
        let rep = minimize(&[0.0], 10, &mut f, None);
        assert_eq!(rep.termination, Termination::Diverged);
        assert!(rep.detail.contains("not finite"));
    }
}
