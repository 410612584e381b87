//! The executor: [`calibrate`] runs the weighted solve (with the model-error level estimated
//! when asked), then once more without the outliers it flags. Each solve is a pipeline of small
//! named steps, each tested on its own below.

use super::evaluate::{
    check_observations, effective_parameters, flag_outliers, model_sigma_estimate,
};
use super::{
    accept_solution, free, identify, solve, CalibError, CalibOptions, Calibration, ErrorStats,
    FreeSet, FreeValue, Identifiability, Loss, NamedParams, NmObjective, Observation, PoseResidual,
    Prior, PriorSpec, Problem, Residuals, Selection, SelectionError, Skipped, SolveReport,
    SolverKind, Termination, Unidentifiable, Weighting,
};
use crate::robot::{ParamKind, Params, Robot};

fn prior_sigma(kind: ParamKind, length: f64, angle: f64) -> f64 {
    match kind {
        ParamKind::Length => length,
        ParamKind::Angle => angle,
        // The stereo head's slots: 1 % of the baseline, half a pixel of disparity.
        ParamKind::Ratio => 0.01,
        ParamKind::Pixels => 0.5,
    }
}

/// Where a calibration starts: the parameter set its free variables move from (never edited),
/// and the name its report gives that set (`start_set`).
#[derive(Clone, Copy, Debug)]
pub struct Start<'a> {
    /// The start parameters.
    pub params: &'a Params,
    /// Their name in the report.
    pub name: &'a str,
}

impl<'a> Start<'a> {
    /// Start from `params`, named `name` in the report.
    pub fn new(params: &'a Params, name: &'a str) -> Start<'a> {
        Start { params, name }
    }

    /// Start from the robot file's parameter set `name`.
    ///
    /// ```
    /// # use handeye::calib::Start;
    /// let robot = handeye::robot::Robot::load(concat!(env!("CARGO_MANIFEST_DIR"), "/robots/robonaut_unit_a.json"))?;
    /// let start = Start::set(&robot, "full_ds1")?;
    /// assert_eq!((start.name, start.params), ("full_ds1", robot.params(Some("full_ds1"))?));
    /// assert!(Start::set(&robot, "no_such_set").is_err());
    /// # Ok::<(), Box<dyn std::error::Error>>(())
    /// ```
    pub fn set(robot: &'a Robot, name: &'a str) -> Result<Start<'a>, crate::robot::RobotFileError> {
        Ok(Start {
            params: robot.params(Some(name))?,
            name,
        })
    }
}

/// Calibrates `robot` from `start` on the observations `obs` with `opts` (what is free, the
/// weighting, the loss, the solver, the prior, outliers): the named steps of the module's
/// documentation, then, where `opts.outlier_k` flags poses, once more without them.
pub fn calibrate(
    robot: &Robot,
    start: Start,
    obs: &[Observation],
    opts: &CalibOptions,
) -> Result<Calibration, CalibError> {
    calibrate_observed(robot, start, obs, opts, None)
}

/// [`calibrate`], calling `observer` (if any) after every accepted step of the solver with the
/// iteration and the objective: a progress bar's hook (argmin's observer).
///
/// ```
/// # use handeye::calib::{calibrate, calibrate_observed, CalibOptions, Observation, Start};
/// let robot = handeye::robot::Robot::load(concat!(env!("CARGO_MANIFEST_DIR"), "/robots/robonaut_unit_a.json"))?;
/// let truth = robot.params(Some("daily_ds2"))?;
/// let obs: Vec<Observation> = (0..12)
///     .map(|i| {
///         let t = i as f64 / 12.0;
///         let q_arm = vec![-0.6 + 0.5 * t, 1.2 + 0.6 * t, 0.3 - t, -1.2 + t, 0.5 - t, 0.3 - 0.5 * t, -0.3 + 0.6 * t];
///         let q_head = vec![-0.3 + 0.6 * t, -0.2 + 0.3 * t, 0.0];
///         let seen = robot.rig.fixture_in_eye(truth, &q_arm, &q_head).unwrap();
///         Observation::new(format!("p{i}"), 0, q_arm, q_head, seen)
///     })
///     .collect();
/// let start = Start::set(&robot, "full_ds1")?;
/// let steps = std::cell::Cell::new(0);
/// let count = |_: usize, _: f64| steps.set(steps.get() + 1);
/// let watched = calibrate_observed(&robot, start, &obs, &CalibOptions::default(), Some(&count))?;
/// assert!(steps.get() > 0 && steps.get() == watched.iterations);
/// let plain = calibrate(&robot, start, &obs, &CalibOptions::default())?;
/// assert_eq!(plain.params.values, watched.params.values); // watching changes nothing
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
pub fn calibrate_observed(
    robot: &Robot,
    start: Start,
    obs: &[Observation],
    opts: &CalibOptions,
    observer: Option<solve::Observer>,
) -> Result<Calibration, CalibError> {
    let (start, start_name) = (start.params, start.name);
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

/// One weighted solve, as a pipeline of named steps: [`check_inputs`], [`usable`], the free set,
/// [`count_equations`], the identifiability analysis and [`handle_unidentifiable`],
/// [`assemble_prior`], the solver, [`guard`], and the report.
fn solve_once(
    robot: &Robot,
    start: &Params,
    start_name: &str,
    obs: &[Observation],
    opts: &CalibOptions,
    observer: Option<solve::Observer>,
) -> Result<Calibration, CalibError> {
    let rig = &robot.rig;
    check_inputs(robot, start, opts)?;
    let (good, skipped) = usable(robot, obs)?;
    let free = free_of(robot, start, opts)?;
    let mut warnings = Vec::new();
    let rotations = if opts.rotation_rad_per_m.is_some() {
        good.iter().filter(|o| o.rotation.is_some()).count()
    } else {
        0
    };
    warnings.extend(count_equations(
        good.len(),
        3 * (good.len() + rotations),
        free.len(),
        opts,
    )?);
    let radii: &[f64] = if opts.use_radius {
        &robot.fixture_radii
    } else {
        &[]
    };

    // Identifiability at the start, on the plain measurement rows.
    let mut buf = rig.jacobian_buffer();
    let weighted = Weighted {
        rig,
        start,
        good: &good,
        opts,
        radii,
    };
    // Its errors are the start's (fixing a direction below does not move the start).
    let lin0 = weighted
        .plain(&free)
        .linearize(&free.values(start), &mut buf);
    let identifiability = identify::analyse(robot, &free, &lin0.jacobian);
    let mut handled = handle_unidentifiable(robot, free, &identifiability, opts);
    warnings.extend(handled.warning.clone());
    let Solved {
        problem,
        x0,
        report,
        wall_time_s,
        at_solution,
    } = weighted.solve(robot, &mut handled, &mut buf, &mut warnings, observer)?;
    let free = handled.free.clone();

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
    let lin_end = problem.linearize(&report.x, &mut buf);
    let c1 = objective(&report.x, &lin_end.errors);
    let verdict = guard(c0, c1, &x0, &report);
    if let Some(w) = &verdict.warning {
        warnings.push(w.clone());
    }
    let lin = if verdict.diverged {
        problem.linearize(&x0, &mut buf)
    } else {
        lin_end
    };
    let x = verdict.x;
    let params = problem.params(&x);

    let uncertainty = identify::uncertainty(
        robot,
        &free,
        &lin.jacobian,
        problem.n_measurement_rows(),
        lin.residuals.norm_squared(),
    );
    // Counted on the position (and radius) rows, which come first: the model-error estimate sums
    // those rows' whitened residuals, and what the measured rotations determine is theirs.
    let effective_parameters = effective_parameters(
        &lin.jacobian,
        problem.n_measurement_rows() - 3 * problem.n_rotation_blocks(),
    );
    let before: Vec<f64> = lin0.errors.iter().map(|e| e.norm()).collect();
    let after: Vec<f64> = lin.errors.iter().map(|e| e.norm()).collect();
    let per_pose = per_pose(&good, &before, &after, &problem.whitened_norms(&lin.errors));
    let free_values = free_values(rig, &free, &x0, &x, &uncertainty.std);
    let params = wrap_angles(robot, params);
    let converged = converged_with_every_uncertainty(
        verdict.termination.converged(),
        &free_values,
        &mut warnings,
    );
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
        fixed_unidentifiable: handled.fixed,
        regularized: handled.regularized,
        identifiability,
        identifiability_at_solution: at_solution,
        uncertainty,
        train: Residuals {
            before: ErrorStats::of(&before),
            after: ErrorStats::of(&after),
            per_pose,
        },
        skipped,
        units: "SI: metres and radians",
        termination: verdict.termination,
        termination_detail: report.detail,
        converged,
        diverged: verdict.diverged,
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

/// The free set of `opts`' selection.
pub(super) fn free_of(
    robot: &Robot,
    start: &Params,
    opts: &CalibOptions,
) -> Result<FreeSet, CalibError> {
    Ok(match &opts.selection {
        Selection::Mode { mode, extras } => FreeSet::for_mode(robot, start, *mode, extras)?,
        Selection::Names { names, extras } => FreeSet::from_names(robot, start, names, extras)?,
    })
}

/// What every problem of one weighted solve shares: the rig, the start, the usable poses, the
/// options, the fixture radii the finder's radius rows use.
pub(super) struct Weighted<'a> {
    pub(super) rig: &'a crate::robot::Rig,
    pub(super) start: &'a Params,
    pub(super) good: &'a [Observation],
    pub(super) opts: &'a CalibOptions,
    pub(super) radii: &'a [f64],
}

/// A solve that no further fixing changes: its problem, start, report and time, and the
/// identifiability at the answer where it found more null directions.
struct Solved<'a> {
    problem: Problem<'a>,
    x0: Vec<f64>,
    report: solve::SolveReport,
    wall_time_s: f64,
    at_solution: Option<Identifiability>,
}

impl<'a> Weighted<'a> {
    /// The problem over `free` with `loss` and `prior`.
    pub(super) fn problem(&self, free: &FreeSet, loss: Loss, prior: Option<Prior>) -> Problem<'a> {
        Problem::new(
            self.rig,
            self.start.clone(),
            free.clone(),
            self.good,
            self.opts.weighting,
            loss,
            prior,
        )
        .with_radius(self.radii)
        .with_rotation_weight(self.opts.rotation_rad_per_m)
    }

    /// The plain measurement rows (no robust loss, no prior): what identifiability is read on.
    pub(super) fn plain(&self, free: &FreeSet) -> Problem<'a> {
        self.problem(free, Loss::L2, None)
    }

    /// Solves over `handled`'s free set; where the answer shows a direction the data cannot
    /// identify (one the start showed can close on the way: a target point that reaches a joint's
    /// axis, a camera frame that turns into a lock), fixes it as at the start, once, and solves
    /// again (`handled` says what was fixed).
    fn solve(
        &self,
        robot: &Robot,
        handled: &mut Handled,
        buf: &mut crate::robot::FixtureJacobian,
        warnings: &mut Vec<String>,
        observer: Option<solve::Observer>,
    ) -> Result<Solved<'a>, CalibError> {
        let (start, opts) = (self.start, self.opts);
        let mut at_solution = None;
        let mut refits = 0;
        loop {
            let free = handled.free.clone();
            if free.is_empty() {
                return Err(CalibError::Selection(SelectionError::Empty));
            }
            let x0 = free.values(start);
            let prior = assemble_prior(
                robot,
                &free,
                &x0,
                handled.reg_sigma.clone(),
                opts.prior.as_ref(),
            );
            let problem = self.problem(&free, opts.loss, prior);
            let t0 = std::time::Instant::now();
            let report = match opts.solver.solver {
                SolverKind::Lm => {
                    solve::solve_lm(&problem, &x0, buf.clone(), &opts.solver, observer)
                }
                SolverKind::NelderMead => solve::solve_nm(&problem, &x0, &opts.solver, observer),
            };
            let wall_time_s = t0.elapsed().as_secs_f64();
            // Identifiability at the answer.
            let at_x = self.plain(&free).linearize(&report.x, buf);
            let there = identify::analyse(robot, &free, &at_x.jacobian);
            let fixing = matches!(opts.unidentifiable, Unidentifiable::Fix) && opts.prior.is_none();
            if !there.null_directions.is_empty() && report.x.iter().all(|v| v.is_finite()) {
                let found = there
                    .null_directions
                    .iter()
                    .map(|d| d.description.clone())
                    .collect::<Vec<_>>()
                    .join("; ");
                at_solution = Some(there.clone());
                if fixing && refits == 0 {
                    let newly: Vec<String> = there
                        .dependent
                        .iter()
                        .map(|&i| free.describe(robot, i))
                        .collect();
                    warnings.push(format!(
                        "at the answer the data cannot identify {} more direction(s) ({found}); fixed \
                         at their start values and solved again: {}",
                        there.null_directions.len(),
                        newly.join(", ")
                    ));
                    handled.fixed.extend(newly);
                    handled.free = free.without(&there.dependent);
                    handled.reg_sigma = vec![f64::INFINITY; handled.free.len()];
                    refits += 1;
                    continue;
                }
                warnings.push(format!(
                    "at the answer the data cannot identify {} more direction(s) ({found}): their \
                     parameters have no finite uncertainty",
                    there.null_directions.len()
                ));
            }
            break Ok(Solved {
                problem,
                x0,
                report,
                wall_time_s,
                at_solution,
            });
        }
    }
}

/// Each usable pose's distance between measured and predicted ball before and after, and after
/// whitened.
fn per_pose(
    good: &[Observation],
    before: &[f64],
    after: &[f64],
    white: &[f64],
) -> Vec<PoseResidual> {
    good.iter()
        .enumerate()
        .map(|(i, o)| PoseResidual {
            id: o.id.clone(),
            before_m: before[i],
            after_m: after[i],
            whitened_after: white[i],
        })
        .collect()
}

/// Converged as the solver says, and only with every free variable's uncertainty finite (else a
/// warning says which are not).
fn converged_with_every_uncertainty(
    solver_converged: bool,
    free_values: &[FreeValue],
    warnings: &mut Vec<String>,
) -> bool {
    let unknown: Vec<&str> = free_values
        .iter()
        .filter(|f| !f.std.is_finite())
        .map(|f| f.name.as_str())
        .collect();
    let mut converged = solver_converged;
    if converged && !unknown.is_empty() {
        converged = false;
        warnings.push(format!(
            "not reported as converged: {} free parameter(s) without a finite uncertainty ({}), \
             a direction the data cannot see; fix them (--unidentifiable fix) or give a prior",
            unknown.len(),
            unknown.join(", ")
        ));
    }
    converged
}

/// The free variables as reported: each with its followers, start, value and uncertainty.
fn free_values(
    rig: &crate::robot::Rig,
    free: &FreeSet,
    x0: &[f64],
    x: &[f64],
    std: &[f64],
) -> Vec<FreeValue> {
    let names = |fp: &free::FreeParam| -> Vec<String> {
        fp.followers
            .iter()
            .map(|&(f, s)| format!("{}{}", if s < 0.0 { "-" } else { "" }, rig.layout()[f].name))
            .collect()
    };
    free.params
        .iter()
        .enumerate()
        .map(|(k, fp)| FreeValue {
            name: fp.name.clone(),
            followers: names(fp),
            start: x0[k],
            value: reported_angle(fp, x[k]),
            std: std[k],
        })
        .collect()
}

/// An angle variable's value as reported: wrapped into (-pi, pi] when a turn or more away (a
/// joint offset is the same every full turn); a rotation vector's component is never that large.
fn reported_angle(fp: &free::FreeParam, v: f64) -> f64 {
    if fp.kind == ParamKind::Angle && fp.local.is_none() && v.abs() > std::f64::consts::PI {
        crate::robot::wrap_angle(v)
    } else {
        v
    }
}

/// The calibrated parameters with every angle slot beyond half a turn wrapped into (-pi, pi].
pub(super) fn wrap_angles(robot: &Robot, mut params: Params) -> Params {
    for (k, info) in robot.rig.layout().iter().enumerate() {
        if info.kind == ParamKind::Angle && params[k].abs() > std::f64::consts::PI {
            params[k] = crate::robot::wrap_angle(params[k]);
        }
    }
    params
}

/// Step 1: the start vector fits the rig, and every prior width is positive.
pub(super) fn check_inputs(
    robot: &Robot,
    start: &Params,
    opts: &CalibOptions,
) -> Result<(), CalibError> {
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
    Ok(())
}

/// Step 2: the usable observations and the skipped ones; none usable is an error that says why
/// the first was skipped.
pub(super) fn usable(
    robot: &Robot,
    obs: &[Observation],
) -> Result<(Vec<Observation>, Vec<Skipped>), CalibError> {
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
    Ok((good, skipped))
}

/// Step 3: enough equations (`rows`: three per pose, three more per measured rotation) for the
/// free parameters. Fewer is an error unless a prior, a regularisation or `Keep` says what to do,
/// and then a warning.
fn count_equations(
    poses: usize,
    rows: usize,
    free: usize,
    opts: &CalibOptions,
) -> Result<Option<String>, CalibError> {
    if rows >= free {
        return Ok(None);
    }
    let regularizing = matches!(opts.unidentifiable, Unidentifiable::Regularize { .. });
    let keep = matches!(opts.unidentifiable, Unidentifiable::Keep);
    if opts.prior.is_none() && !regularizing && !keep {
        return Err(CalibError::TooFewPoses {
            poses,
            rows,
            free,
            mode: opts.selection.label().to_string(),
            need: free.div_ceil(3),
        });
    }
    Ok(Some(if opts.prior.is_none() && !regularizing {
        format!(
            "{poses} poses give {rows} equations for {free} free parameters, all kept free: the \
             result is one of the many parameter sets that fit"
        )
    } else {
        format!(
            "{poses} poses give {rows} equations for {free} free parameters: the result is \
             dominated by the prior"
        )
    }))
}

/// What step 4 decided about the directions the data cannot identify.
#[derive(Debug)]
pub(super) struct Handled {
    /// The free set after fixing (unchanged unless fixing).
    pub(super) free: FreeSet,
    /// A regularising width per free variable (infinite: none).
    pub(super) reg_sigma: Vec<f64>,
    /// Parameters fixed at their start values.
    pub(super) fixed: Vec<String>,
    /// Parameters regularised toward their start values.
    pub(super) regularized: Vec<String>,
    /// What the report says about it.
    pub(super) warning: Option<String>,
}

/// Step 4: the unidentifiable directions fixed (one variable each), regularised, or kept, as the
/// options say. With a prior, fixing becomes regularising at the prior's widths: the prior
/// already constrains every direction.
pub(super) fn handle_unidentifiable(
    robot: &Robot,
    free: FreeSet,
    identifiability: &Identifiability,
    opts: &CalibOptions,
) -> Handled {
    let mut out = Handled {
        reg_sigma: vec![f64::INFINITY; free.len()],
        free,
        fixed: Vec::new(),
        regularized: Vec::new(),
        warning: None,
    };
    if identifiability.null_directions.is_empty() {
        return out;
    }
    let directions = || {
        identifiability
            .null_directions
            .iter()
            .map(|d| d.description.clone())
            .collect::<Vec<_>>()
            .join("; ")
    };
    let n = identifiability.null_directions.len();
    let to_fix = &identifiability.dependent;
    let handling = match (opts.prior, opts.unidentifiable) {
        (Some(_), Unidentifiable::Fix) => Unidentifiable::Regularize {
            length_sigma: f64::INFINITY,
            angle_sigma: f64::INFINITY,
        },
        (_, h) => h,
    };
    match handling {
        Unidentifiable::Fix => {
            out.fixed = to_fix.iter().map(|&i| out.free.describe(robot, i)).collect();
            out.warning = Some(format!(
                "the data cannot identify {n} direction(s) ({}); fixed at their start values: {}",
                directions(),
                out.fixed.join(", ")
            ));
            out.free = out.free.without(to_fix);
            out.reg_sigma = vec![f64::INFINITY; out.free.len()];
        }
        Unidentifiable::Regularize {
            length_sigma,
            angle_sigma,
        } => {
            for &i in to_fix {
                out.reg_sigma[i] = prior_sigma(out.free.params[i].kind, length_sigma, angle_sigma);
                out.regularized.push(out.free.describe(robot, i));
            }
            out.warning = Some(format!(
                "the data cannot identify {n} direction(s); regularised toward the start values: {}",
                out.regularized.join(", ")
            ));
        }
        Unidentifiable::Keep => {
            out.warning = Some(format!(
                "the data cannot identify {n} direction(s) ({}); kept free (infinite standard deviation)",
                directions()
            ))
        }
    }
    out
}

/// Step 5: the Gaussian prior on the free variables, centred on the start: per variable the
/// narrower of its regularising width and the prior's; None when every width is infinite.
fn assemble_prior(
    robot: &Robot,
    free: &FreeSet,
    x0: &[f64],
    reg_sigma: Vec<f64>,
    spec: Option<&PriorSpec>,
) -> Option<Prior> {
    let mut sigma = reg_sigma;
    if let Some(p) = spec {
        for (s, fp) in sigma.iter_mut().zip(&free.params) {
            *s = s.min(p.sigma(robot, fp));
        }
    }
    sigma.iter().any(|s| s.is_finite()).then(|| Prior {
        center: x0.to_vec(),
        sigma,
    })
}

/// What step 7 decided about the solver's end point.
#[derive(Debug, PartialEq)]
struct Verdict {
    /// The variables to report: the end point, or the start when it diverged.
    x: Vec<f64>,
    /// The solver's own reason, or `Diverged` when the end point was rejected.
    termination: Termination,
    /// Whether the start values are returned.
    diverged: bool,
    /// What the report says about it.
    warning: Option<String>,
}

/// Step 7, the divergence guard: an end point that is not finite, or whose objective `c1` is worse
/// than the start's `c0`, is rejected and the start values are returned, never garbage.
fn guard(c0: f64, c1: f64, x0: &[f64], report: &SolveReport) -> Verdict {
    if accept_solution(c0, c1, &report.x) && report.termination != Termination::Diverged {
        return Verdict {
            x: report.x.clone(),
            termination: report.termination,
            diverged: false,
            warning: None,
        };
    }
    Verdict {
        x: x0.to_vec(),
        termination: Termination::Diverged,
        diverged: true,
        warning: Some(format!(
            "the solver diverged ({}; objective {c0:e} -> {c1:e}): the start values are returned",
            report.detail
        )),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::calib::identify::NullDirection;

    fn robot() -> Robot {
        Robot::load(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/robots/robonaut_unit_a.json"
        ))
        .unwrap()
    }

    fn daily(robot: &Robot) -> FreeSet {
        let start = robot.params(None).unwrap();
        FreeSet::for_mode(robot, start, crate::calib::Mode::Daily, &Default::default()).unwrap()
    }

    /// An analysis that found one null direction: free variable `dep` depends on the others.
    fn one_null(free: &FreeSet, dep: usize) -> Identifiability {
        Identifiability {
            n_params: free.len(),
            n_rows: 30,
            rank: free.len() - 1,
            condition_number: f64::INFINITY,
            singular_values: vec![1.0; free.len()],
            null_directions: vec![NullDirection {
                parameter: free.params[dep].name.clone(),
                acts_as: Vec::new(),
                chains: vec!["arm".into()],
                description: format!("{} acts as nothing", free.params[dep].name),
            }],
            dependent: vec![dep],
        }
    }

    fn prior(length_sigma: f64, angle_sigma: f64) -> PriorSpec {
        PriorSpec {
            length_sigma,
            angle_sigma,
            mount_length_sigma: None,
            mount_angle_sigma: None,
        }
    }

    #[test]
    fn check_inputs_refuses_a_wrong_length_start_and_a_non_positive_prior() {
        let r = robot();
        let start = r.params(None).unwrap();
        let opts = CalibOptions::default();
        assert!(check_inputs(&r, start, &opts).is_ok());
        let short = Params::from_vec(start.as_slice()[..start.len() - 1].to_vec());
        let e = check_inputs(&r, &short, &opts).unwrap_err().to_string();
        assert!(e.contains("needs"), "{e}");
        let bad = CalibOptions {
            prior: Some(prior(0.0, 0.01)),
            ..CalibOptions::default()
        };
        let e = check_inputs(&r, start, &bad).unwrap_err().to_string();
        assert!(e.contains("positive"), "{e}");
    }

    #[test]
    fn usable_says_why_the_first_pose_was_skipped_when_none_is_left() {
        let r = robot();
        let o = Observation {
            rotation: None,
            id: "p7".into(),
            arm: 0,
            radius: None,
            q_arm: vec![0.0; 7],
            q_head: vec![0.0; 3],
            measured: nalgebra::Vector3::repeat(f64::NAN),
            covariance: None,
        };
        let e = usable(&r, &[o]).unwrap_err().to_string();
        assert!(e.contains("p7") && e.contains("not finite"), "{e}");
        assert!(usable(&r, &[])
            .unwrap_err()
            .to_string()
            .contains("no poses given"));
    }

    #[test]
    fn count_equations_errs_without_a_prior_and_warns_with_one() {
        let opts = CalibOptions::default();
        assert_eq!(count_equations(4, 12, 12, &opts).unwrap(), None);
        let e = count_equations(3, 9, 10, &opts).unwrap_err().to_string();
        assert!(e.contains('4'), "needs 4 poses: {e}");
        let with_prior = CalibOptions {
            prior: Some(prior(0.01, 0.01)),
            ..CalibOptions::default()
        };
        let w = count_equations(3, 9, 10, &with_prior).unwrap().unwrap();
        assert!(w.contains("dominated by the prior"), "{w}");
        let keep = CalibOptions {
            unidentifiable: Unidentifiable::Keep,
            ..CalibOptions::default()
        };
        let w = count_equations(3, 9, 10, &keep).unwrap().unwrap();
        assert!(w.contains("all kept free"), "{w}");
    }

    #[test]
    fn handle_unidentifiable_fixes_regularises_or_keeps() {
        let r = robot();
        let free = daily(&r);
        let n = free.len();
        let ident = one_null(&free, 2);
        let name = free.params[2].name.clone();

        let fixed = handle_unidentifiable(&r, free.clone(), &ident, &CalibOptions::default());
        assert_eq!(fixed.free.len(), n - 1);
        assert!(!fixed.free.names().contains(&name));
        assert_eq!(fixed.fixed, vec![name.clone()]);
        assert!(fixed.reg_sigma.iter().all(|s| s.is_infinite()));

        let reg = CalibOptions {
            unidentifiable: Unidentifiable::Regularize {
                length_sigma: 0.01,
                angle_sigma: 0.02,
            },
            ..CalibOptions::default()
        };
        let h = handle_unidentifiable(&r, free.clone(), &ident, &reg);
        assert_eq!(h.free.len(), n);
        assert_eq!(h.regularized, vec![name.clone()]);
        // Daily frees joint offsets: angles.
        assert_eq!(h.reg_sigma[2], 0.02);
        assert_eq!(h.reg_sigma.iter().filter(|s| s.is_finite()).count(), 1);

        // With a prior, Fix becomes regularising at the prior's own widths (infinite here).
        let with_prior = CalibOptions {
            prior: Some(prior(0.01, 0.01)),
            ..CalibOptions::default()
        };
        let h = handle_unidentifiable(&r, free.clone(), &ident, &with_prior);
        assert_eq!(h.free.len(), n);
        assert!(h.fixed.is_empty() && h.regularized == vec![name.clone()]);

        let keep = CalibOptions {
            unidentifiable: Unidentifiable::Keep,
            ..CalibOptions::default()
        };
        let h = handle_unidentifiable(&r, free.clone(), &ident, &keep);
        assert_eq!(h.free.len(), n);
        assert!(h.warning.unwrap().contains("kept free"));

        let none = Identifiability {
            null_directions: Vec::new(),
            dependent: Vec::new(),
            ..ident
        };
        let h = handle_unidentifiable(&r, free, &none, &CalibOptions::default());
        assert!(h.warning.is_none() && h.free.len() == n);
    }

    #[test]
    fn assemble_prior_takes_the_narrower_width_and_nothing_when_all_are_infinite() {
        let r = robot();
        let free = daily(&r);
        let n = free.len();
        let x0 = vec![0.1; n];
        assert!(assemble_prior(&r, &free, &x0, vec![f64::INFINITY; n], None).is_none());
        let mut reg = vec![f64::INFINITY; n];
        reg[0] = 0.001;
        let p = assemble_prior(&r, &free, &x0, reg, Some(&prior(0.05, 0.03))).unwrap();
        assert_eq!(p.center, x0);
        assert_eq!(p.sigma[0], 0.001);
        assert!(p.sigma[1..].iter().all(|s| *s == 0.03), "{:?}", p.sigma);
    }

    #[test]
    fn the_guard_returns_the_start_when_the_end_is_worse_or_not_finite() {
        let rep = |x: Vec<f64>, t: Termination| SolveReport {
            x,
            termination: t,
            detail: "test".into(),
            iterations: 3,
            evaluations: 4,
        };
        let x0 = [1.0, 2.0];
        let ok = guard(10.0, 1.0, &x0, &rep(vec![1.5, 2.5], Termination::Converged));
        assert_eq!(ok.x, vec![1.5, 2.5]);
        assert_eq!(ok.termination, Termination::Converged);
        assert!(!ok.diverged && ok.warning.is_none());
        // A stall is reported as a stall, not as convergence.
        let st = guard(10.0, 1.0, &x0, &rep(vec![1.5, 2.5], Termination::Stalled));
        assert_eq!(st.termination, Termination::Stalled);
        for (c1, x) in [(11.0, vec![1.5, 2.5]), (1.0, vec![f64::NAN, 2.0])] {
            let v = guard(10.0, c1, &x0, &rep(x, Termination::Converged));
            assert_eq!(v.x, x0.to_vec());
            assert_eq!(v.termination, Termination::Diverged);
            assert!(v.diverged && v.warning.unwrap().contains("start values"));
        }
    }
}
