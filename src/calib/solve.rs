//! Solvers over a [`Problem`]: Levenberg-Marquardt with the exact Jacobian (the default) and the
//! paper's Nelder-Mead simplex search with seeded random restarts.

use super::lm::Termination;
use super::problem::Problem;
use crate::base::rng;
use crate::robot::{FixtureJacobian, ParamKind};
use argmin::core::{CostFunction, Executor, State};
use argmin::solver::neldermead::NelderMead;
use rand::RngExt;
use std::cell::Cell;

/// Which solver.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum SolverKind {
    /// Levenberg-Marquardt (QR-based, exact Jacobian).
    Lm,
    /// Nelder-Mead simplex (the paper's solver).
    NelderMead,
}

impl SolverKind {
    /// `lm` or `nelder-mead`.
    pub fn as_str(self) -> &'static str {
        match self {
            SolverKind::Lm => "lm",
            SolverKind::NelderMead => "nelder-mead",
        }
    }
}

/// What Nelder-Mead minimises.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum NmObjective {
    /// The paper's: the sum of the Euclidean distances between predicted and measured positions.
    PaperDistance,
    /// The same least-squares objective LM minimises (weights, loss and prior included).
    LeastSquares,
}

/// Solver settings.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SolverOptions {
    /// Which solver.
    pub solver: SolverKind,
    /// LM: maximum iterations; NM: maximum iterations per run as a multiple of five times the free
    /// variables.
    pub patience: usize,
    /// Nelder-Mead: what it minimises.
    pub nm_objective: NmObjective,
    /// Nelder-Mead: runs after the first, each from the best point so far plus a random offset.
    pub nm_restarts: usize,
    /// Nelder-Mead: initial simplex edge and restart offset size for lengths, m.
    pub nm_step_length: f64,
    /// Nelder-Mead: initial simplex edge and restart offset size for angles, rad.
    pub nm_step_angle: f64,
    /// Nelder-Mead: stop a run when the standard deviation of the simplex's costs falls below this
    /// (relative to the best cost).
    pub nm_tolerance: f64,
    /// Seed of the restarts' random offsets.
    pub seed: u64,
}

impl Default for SolverOptions {
    fn default() -> Self {
        SolverOptions {
            solver: SolverKind::Lm,
            patience: 100,
            nm_objective: NmObjective::PaperDistance,
            nm_restarts: 3,
            nm_step_length: 0.01,
            nm_step_angle: 1f64.to_radians(),
            nm_tolerance: 1e-10,
            seed: 1,
        }
    }
}

/// What a solver did.
#[derive(Clone, Debug, PartialEq)]
pub struct SolveReport {
    /// The free variables at the end.
    pub x: Vec<f64>,
    /// Why it stopped.
    pub termination: Termination,
    /// The test that stopped it, in words.
    pub detail: String,
    /// Iterations (LM: Jacobian evaluations; NM: simplex steps over all runs).
    pub iterations: usize,
    /// Objective evaluations.
    pub evaluations: usize,
}

/// Called after every iteration with the iteration count and the current objective value.
pub type Observer<'o> = &'o dyn Fn(usize, f64);

/// Levenberg-Marquardt from `x0` (see [`super::lm`]).
pub fn solve_lm(
    problem: &Problem,
    x0: &[f64],
    mut buf: FixtureJacobian,
    opts: &SolverOptions,
    observer: Option<Observer>,
) -> SolveReport {
    let mut lin = |x: &[f64]| {
        let l = problem.linearize(x, &mut buf);
        (l.residuals, l.jacobian)
    };
    let rep = super::lm::minimize(x0, opts.patience.max(1), &mut lin, observer);
    SolveReport {
        x: rep.x,
        termination: rep.termination,
        detail: rep.detail,
        iterations: rep.iterations,
        evaluations: rep.evaluations,
    }
}

/// The Nelder-Mead cost over scaled variables `y = x / unit`.
struct NmCost<'p, 'a> {
    problem: &'p Problem<'a>,
    unit: Vec<f64>,
    objective: NmObjective,
    evals: Cell<usize>,
}

impl NmCost<'_, '_> {
    fn value(&self, y: &[f64]) -> f64 {
        self.evals.set(self.evals.get() + 1);
        let x: Vec<f64> = y.iter().zip(&self.unit).map(|(a, u)| a * u).collect();
        let c = match self.objective {
            NmObjective::PaperDistance => self.problem.paper_cost(&x),
            NmObjective::LeastSquares => self.problem.cost(&x),
        };
        // The simplex must never see NaN: a failed evaluation is simply a very bad point.
        if c.is_finite() {
            c
        } else {
            f64::MAX
        }
    }
}

impl CostFunction for NmCost<'_, '_> {
    type Param = Vec<f64>;
    type Output = f64;

    fn cost(&self, y: &Self::Param) -> Result<f64, argmin::core::Error> {
        Ok(self.value(y))
    }
}

/// Nelder-Mead from `x0`, restarted `opts.nm_restarts` times from the best point plus a seeded
/// random offset (the paper: "repeated optimizations on the same data may improve the results").
pub fn solve_nm(
    problem: &Problem,
    x0: &[f64],
    opts: &SolverOptions,
    observer: Option<Observer>,
) -> SolveReport {
    let n = x0.len();
    let unit: Vec<f64> = problem
        .free()
        .params
        .iter()
        .map(|p| match p.kind {
            ParamKind::Length => opts.nm_step_length,
            ParamKind::Angle => opts.nm_step_angle,
            ParamKind::Ratio => 0.01,
            ParamKind::Pixels => 0.1,
        })
        .collect();
    let cost = NmCost {
        problem,
        unit: unit.clone(),
        objective: opts.nm_objective,
        evals: Cell::new(0),
    };
    let y0: Vec<f64> = x0.iter().zip(&unit).map(|(a, u)| a / u).collect();
    let mut best_y = y0.clone();
    let mut best_c = cost.value(&y0);
    let mut iterations = 0;
    let mut termination = Termination::Diverged;
    let mut detail = String::from("not run");
    let mut rng = rng::stream(opts.seed, "nelder-mead", 0);
    for run in 0..=opts.nm_restarts {
        let start: Vec<f64> = if run == 0 {
            best_y.clone()
        } else {
            best_y
                .iter()
                .map(|v| v + rng.random_range(-1.0..1.0))
                .collect()
        };
        let mut simplex = vec![start.clone()];
        for k in 0..n {
            let mut v = start.clone();
            v[k] += 1.0;
            simplex.push(v);
        }
        let tol = opts.nm_tolerance * best_c.abs().max(1e-12);
        let solver = match NelderMead::new(simplex).with_sd_tolerance(tol) {
            Ok(s) => s,
            Err(e) => {
                detail = format!("nelder-mead setup failed: {e}");
                break;
            }
        };
        let max_iters = (opts.patience.max(1) * n.max(1) * 5) as u64;
        let problem_cost = NmCost {
            problem,
            unit: unit.clone(),
            objective: opts.nm_objective,
            evals: Cell::new(0),
        };
        let res = Executor::new(problem_cost, solver)
            .configure(|s| s.max_iters(max_iters))
            .run();
        match res {
            Ok(res) => {
                let state = res.state();
                iterations += state.get_iter() as usize;
                cost.evals.set(
                    cost.evals.get() + res.problem().problem.as_ref().map_or(0, |p| p.evals.get()),
                );
                let c = state.get_best_cost();
                let reason = state.get_termination_reason();
                use argmin::core::TerminationReason as R;
                detail = match reason {
                    Some(r) => format!("{r:?}"),
                    None => "unknown".into(),
                };
                termination = match reason {
                    Some(R::SolverConverged) => Termination::Converged,
                    Some(R::MaxItersReached) => Termination::IterationLimit,
                    _ => Termination::Stalled,
                };
                if let Some(p) = state.get_best_param() {
                    if c < best_c {
                        best_c = c;
                        best_y = p.clone();
                    }
                }
                if let Some(obs) = observer {
                    obs(iterations, best_c);
                }
            }
            Err(e) => {
                termination = Termination::Diverged;
                detail = format!("nelder-mead failed: {e}");
                break;
            }
        }
    }
    SolveReport {
        x: best_y.iter().zip(&unit).map(|(a, u)| a * u).collect(),
        termination,
        detail,
        iterations,
        evaluations: cost.evals.get(),
    }
}
