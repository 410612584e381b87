//! One calibration over several sessions: the kinematics shared, and per session what a session
//! changes (the target re-grasped on the hand, the camera moved, a joint's zero after a power
//! cycle: the paper's daily offsets).
//!
//! The free variables of the selection (a mode or names, with its extras) are split in two: those
//! of the classes [`PerSession`] names are copied once per session, the others are shared. The
//! search vector is the shared variables, then each session's own; each session's poses are
//! predicted with the shared values and its own, through that session's [`Problem`] (the same
//! residuals, weighting and rotation rows a one-session calibration has), and Levenberg-Marquardt
//! minimises the stacked residuals. The Jacobian is the sessions' exact Jacobians with their
//! columns placed: a shared variable's column gathers every session's rows, a session's own
//! variable has rows in its session only.
//!
//! Gauges are found as a one-session calibration finds them, on the pooled poses at the start
//! (`arm.theta7` with a free target frame, `head.theta2` with a free camera frame, ...), and fixed
//! in every session. At the answer the stacked Jacobian is checked again: a direction it cannot
//! see (a session too small to fix its own variables, a per-session offset that only a shared one
//! can tell apart) is named, and the calibration is not "converged".
//!
//! The uncertainties are the stacked Jacobian's, scaled by the a-posteriori variance factor
//! (residual sum of squares over the degrees of freedom): the weighting's sigma is taken as given
//! (no model-error estimate here), and no pose is left out as an outlier.

use super::free::FreeSet;
use super::identify::NULL_TOLERANCE;
use super::lm;
use super::options::{CalibError, CalibOptions};
use super::pipeline::Weighted;
use super::problem::Problem;
use super::Observation;
use crate::robot::{DhField, JointKind, MountId, ParamRole, Params, Robot};
use nalgebra::{DMatrix, DVector};

/// One session's poses.
#[derive(Clone, Copy, Debug)]
pub struct Session<'a> {
    /// Its name (a file stem, a date).
    pub name: &'a str,
    /// Its observations.
    pub observations: &'a [Observation],
}

/// What each session has its own value of; everything else free is shared.
#[derive(Clone, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PerSession {
    /// The target's frame on the hand (`fixture.*`): the board or ball re-grasped.
    pub target: bool,
    /// Every joint offset (theta of a revolute joint, d of a prismatic one) of every chain: the
    /// paper's daily offsets, which a power cycle of relative encoders moves.
    pub offsets: bool,
    /// The camera frame (or the head mount of a head without joints): a camera moved.
    pub camera: bool,
    /// More parameters by name (`arm.theta2`, `camera.rx`, ...).
    pub names: Vec<String>,
}

impl PerSession {
    /// Parses `target,offsets,camera,NAME,...` (the CLI's `--per-session`).
    pub fn parse(text: &str) -> PerSession {
        let mut out = PerSession::default();
        for w in text.split(',').map(str::trim).filter(|w| !w.is_empty()) {
            match w {
                "target" | "fixture" => out.target = true,
                "offsets" => out.offsets = true,
                "camera" => out.camera = true,
                name => out.names.push(name.to_string()),
            }
        }
        out
    }

    /// Whether free variable `i` of `free` is a session's own.
    fn owns(&self, robot: &Robot, free: &FreeSet, i: usize) -> bool {
        let p = &free.params[i];
        if self.names.contains(&p.name) {
            return true;
        }
        let rig = &robot.rig;
        match rig.layout()[p.root].role {
            ParamRole::Fixture { .. } => self.target,
            ParamRole::Mount {
                mount: MountId::Camera,
                ..
            } => self.camera,
            ParamRole::Mount {
                mount: MountId::HeadMount,
                ..
            } => self.camera && rig.joints(crate::robot::ChainId::Head).is_empty(),
            ParamRole::Dh { chain, link, field } => {
                let kind = rig.joints(chain).get(link).map(|j| j.kind);
                self.offsets
                    && matches!(
                        (kind, field),
                        (Some(JointKind::Revolute), DhField::Theta)
                            | (Some(JointKind::Prismatic), DhField::D)
                    )
            }
            _ => false,
        }
    }
}

/// A fitted variable.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct Estimate {
    /// Its name (`arm.theta2`, `fixture.x`, `camera.rx`, ...).
    pub name: String,
    /// Its value (SI; a frame's rotation as the rotation vector from the start, rad).
    pub value: f64,
    /// Its standard deviation (SI), infinite where the data do not determine it.
    pub std: f64,
}

/// One session's part of a [`SessionsCalibration`].
#[derive(Clone, Debug, serde::Serialize)]
pub struct SessionFit {
    /// The session's name.
    pub name: String,
    /// Its full parameter vector: the shared values and its own (SI, by name).
    pub params: super::NamedParams,
    /// Its own variables.
    pub own: Vec<Estimate>,
    /// Poses used.
    pub n: usize,
    /// RMS distance between predicted and measured targets at the start, m.
    pub before_rms_m: f64,
    /// The same after, m.
    pub after_rms_m: f64,
}

/// A calibration over several sessions.
#[derive(Clone, Debug, serde::Serialize)]
pub struct SessionsCalibration {
    /// The shared variables.
    pub shared: Vec<Estimate>,
    /// Each session's fit.
    pub sessions: Vec<SessionFit>,
    /// Variables fixed at their start as gauges (found on the pooled poses).
    pub fixed: Vec<String>,
    /// Search variables in all (shared plus every session's own).
    pub n_variables: usize,
    /// Residual rows.
    pub n_rows: usize,
    /// Why the solver stopped.
    pub termination: lm::Termination,
    /// Solver iterations.
    pub iterations: usize,
    /// Converged, with every variable's uncertainty finite.
    pub converged: bool,
    /// The a-posteriori variance factor the uncertainties are scaled by.
    pub variance_factor: f64,
    /// What the report says besides.
    pub warnings: Vec<String>,
}

/// Calibrates over `sessions` from `start`: the selection of `opts` free, the classes of `per`
/// per session (see the module's documentation).
///
/// ```
/// # use handeye::calib::sessions::{calibrate_sessions, PerSession, Session};
/// # use handeye::calib::{CalibOptions, Extras, Mode, Selection};
/// # use handeye::robot::Robot;
/// let robot = Robot::load(concat!(env!("CARGO_MANIFEST_DIR"), "/robots/tiago_head_camera.json")).unwrap();
/// let log = |s: &str| handeye::io::read_csv_log(&robot,
///     format!("{}/fixtures/tiago/logs/{s}.csv", env!("CARGO_MANIFEST_DIR")).as_ref(), false)
///     .unwrap().observations;
/// let (a, b) = (log("2023-11-27-center"), log("2023-11-27-topleft"));
/// let opts = CalibOptions {
///     selection: Selection::Mode { mode: Mode::Daily,
///         extras: Extras { fixture: true, camera_mount: true, ..Default::default() } },
///     rotation_rad_per_m: None, // the board's origin only
///     ..Default::default()
/// };
/// let per = PerSession { target: true, ..Default::default() }; // the board re-grasped
/// let sessions = [Session { name: "center", observations: &a }, Session { name: "topleft", observations: &b }];
/// let cal = calibrate_sessions(&robot, robot.params(None).unwrap(), &sessions, &per, &opts).unwrap();
/// assert!(cal.converged);
/// // One board point per session, the joint offsets and camera frame shared.
/// assert!(cal.sessions.iter().all(|s| s.own.iter().any(|e| e.name == "fixture.x")));
/// assert!(cal.shared.iter().any(|e| e.name == "arm.theta2"));
/// assert!(cal.sessions.iter().all(|s| s.after_rms_m < 0.02));
/// ```
pub fn calibrate_sessions(
    robot: &Robot,
    start: &Params,
    sessions: &[Session],
    per: &PerSession,
    opts: &CalibOptions,
) -> Result<SessionsCalibration, CalibError> {
    let rig = &robot.rig;
    let good = usable_sessions(robot, start, sessions, opts)?;
    let free = free_over_sessions(robot, start, per, opts)?;
    let radii: &[f64] = if opts.use_radius {
        &robot.fixture_radii
    } else {
        &[]
    };
    // Gauges, on the pooled poses at the start, as a one-session calibration finds them.
    let pooled: Vec<Observation> = good.iter().flatten().cloned().collect();
    let mut buf = rig.jacobian_buffer();
    let weighted = |good| Weighted {
        rig,
        start,
        good,
        opts,
        radii,
    };
    let lin0 = weighted(&pooled)
        .plain(&free)
        .linearize(&free.values(start), &mut buf);
    let mut ident = super::identify::analyse(robot, &free, &lin0.jacobian);
    let dependent = gauges_over_sessions(robot, per, &free, &ident);
    ident.dependent = dependent;
    let handled = super::pipeline::handle_unidentifiable(robot, free, &ident, opts);
    let free = handled.free;
    let mut warnings: Vec<String> = handled.warning.into_iter().collect();
    warnings.extend(session_warnings(opts));
    // The search vector: the shared variables, then each session's own.
    let Stacking {
        shared,
        owned,
        columns,
        var_of,
        n_global,
    } = Stacking::new(robot, per, &free, sessions.len());
    if owned.is_empty() {
        warnings.push(
            "no free variable is a session's own: every session shares every variable".into(),
        );
    }
    let problems: Vec<Problem> = good
        .iter()
        .map(|obs| weighted(obs).problem(&free, opts.loss, None))
        .collect();
    let x_start = free.values(start);
    let local = |g: &[f64], s: usize| -> Vec<f64> { columns[s].iter().map(|&c| g[c]).collect() };
    let mut g0 = vec![0.0; n_global];
    for col in &columns {
        for (i, &c) in col.iter().enumerate() {
            g0[c] = x_start[i];
        }
    }
    let rows: Vec<usize> = problems.iter().map(|p| p.n_residuals()).collect();
    let n_rows: usize = rows.iter().sum();
    if n_rows < n_global {
        return Err(CalibError::Option(format!(
            "{n_rows} equations for {n_global} variables over {} sessions: too few poses",
            sessions.len()
        )));
    }
    let linearize = |g: &[f64], buf: &mut crate::robot::FixtureJacobian| {
        let mut r = DVector::zeros(n_rows);
        let mut j = DMatrix::zeros(n_rows, n_global);
        let mut row = 0;
        for (s, p) in problems.iter().enumerate() {
            let l = p.linearize(&local(g, s), buf);
            r.rows_mut(row, rows[s]).copy_from(&l.residuals);
            for (i, &c) in columns[s].iter().enumerate() {
                j.view_mut((row, c), (rows[s], 1))
                    .copy_from(&l.jacobian.column(i));
            }
            row += rows[s];
        }
        (r, j)
    };
    let mut lin = |g: &[f64]| linearize(g, &mut buf);
    let rep = lm::minimize(&g0, opts.solver.patience.max(1), &mut lin, None);
    let mut buf = rig.jacobian_buffer();
    let (r, j) = linearize(&rep.x, &mut buf);

    // Identifiability at the answer, and the uncertainties, from the stacked Jacobian.
    let dof = (n_rows - n_global).max(1) as f64;
    let variance_factor = r.norm_squared() / dof;
    let (std, unseen) = stds(&j, variance_factor);
    warnings.extend(unseen_warning(&unseen, &var_of, &free, sessions));
    let estimate = |c: usize| Estimate {
        name: free.params[var_of[c].1].name.clone(),
        value: rep.x[c],
        std: std[c],
    };
    let mut fits = Vec::with_capacity(sessions.len());
    for (s, p) in problems.iter().enumerate() {
        let x = local(&rep.x, s);
        let rms = |x: &[f64]| {
            let e = p.errors(x);
            (e.iter().map(|e| e.norm_squared()).sum::<f64>() / e.len().max(1) as f64).sqrt()
        };
        fits.push(SessionFit {
            name: sessions[s].name.to_string(),
            params: super::NamedParams {
                names: rig.layout().iter().map(|p| p.name.clone()).collect(),
                values: super::pipeline::wrap_angles(robot, free.apply(start, &x)),
            },
            own: (0..owned.len())
                .map(|k| estimate(shared.len() + s * owned.len() + k))
                .collect(),
            n: good[s].len(),
            before_rms_m: rms(&x_start),
            after_rms_m: rms(&x),
        });
    }
    let converged = rep.termination.converged() && std.iter().all(|s| s.is_finite());
    if rep.termination.converged() && !converged {
        warnings.push(
            "the solver converged but not every variable is determined: not \"converged\"".into(),
        );
    }
    Ok(SessionsCalibration {
        shared: (0..shared.len()).map(estimate).collect(),
        sessions: fits,
        fixed: handled.fixed,
        n_variables: n_global,
        n_rows,
        termination: rep.termination,
        iterations: rep.iterations,
        converged,
        variance_factor,
        warnings,
    })
}

/// The warning for the stacked columns `unseen` (no finite uncertainty at the answer), each named
/// as its variable (`name`, or `session/name` for a session's own), or None when every column is
/// determined.
fn unseen_warning(
    unseen: &[usize],
    var_of: &[(Option<usize>, usize)],
    free: &FreeSet,
    sessions: &[Session],
) -> Option<String> {
    if unseen.is_empty() {
        return None;
    }
    let name = |c: usize| match var_of[c] {
        (None, i) => free.params[i].name.clone(),
        (Some(s), i) => format!("{}/{}", sessions[s].name, free.params[i].name),
    };
    Some(format!(
        "at the answer the sessions cannot identify {}: they have no finite uncertainty",
        unseen
            .iter()
            .map(|&c| name(c))
            .collect::<Vec<_>>()
            .join(", ")
    ))
}

/// The sessions' usable poses, after the checks a calibration over sessions needs: two sessions
/// at least, each named once, no prior, unidentifiable directions fixed or kept.
fn usable_sessions(
    robot: &Robot,
    start: &Params,
    sessions: &[Session],
    opts: &CalibOptions,
) -> Result<Vec<Vec<Observation>>, CalibError> {
    if sessions.len() < 2 {
        return Err(CalibError::Option(
            "a calibration over sessions needs at least two sessions".into(),
        ));
    }
    super::pipeline::check_inputs(robot, start, opts)?;
    if opts.prior.is_some() {
        return Err(CalibError::Option(
            "a prior is not supported over sessions (each session's copy would count it again)"
                .into(),
        ));
    }
    if matches!(
        opts.unidentifiable,
        super::Unidentifiable::Regularize { .. }
    ) {
        return Err(CalibError::Option(
            "regularising unidentifiable directions is not supported over sessions: fix them \
             (the default) or keep them"
                .into(),
        ));
    }
    let mut seen = std::collections::BTreeSet::new();
    let mut good = Vec::with_capacity(sessions.len());
    for s in sessions {
        if !seen.insert(s.name) {
            return Err(CalibError::Option(format!(
                "session `{}` is given twice",
                s.name
            )));
        }
        let (ok, _) = super::pipeline::usable(robot, s.observations)
            .map_err(|e| CalibError::Option(format!("session `{}`: {e}", s.name)))?;
        good.push(ok);
    }
    Ok(good)
}

/// The free variables of `opts`' selection, with every per-session name among them.
fn free_over_sessions(
    robot: &Robot,
    start: &Params,
    per: &PerSession,
    opts: &CalibOptions,
) -> Result<FreeSet, CalibError> {
    let free = super::pipeline::free_of(robot, start, opts)?;
    if let Some(n) = per
        .names
        .iter()
        .find(|n| !free.params.iter().any(|p| &p.name == *n))
    {
        return Err(CalibError::Option(format!(
            "--per-session `{n}` is not a free variable of this selection (free: {})",
            free.names().join(", ")
        )));
    }
    Ok(free)
}

/// The variables to fix as gauges, from the pooled poses' null directions. A pooled direction
/// that moves a session's own variable with a shared one is one direction over all sessions (the
/// shared variable moves it in each): fixing the shared variable removes exactly it, where fixing
/// the own one would remove one per session (and with it what the sessions tell apart: two grasps
/// along a last joint's axis whose d is shared, say). The directions name variables as the free
/// set describes them (a tied one with its followers).
fn gauges_over_sessions(
    robot: &Robot,
    per: &PerSession,
    free: &FreeSet,
    ident: &super::identify::Identifiability,
) -> Vec<usize> {
    let index = |name: &str| (0..free.len()).find(|&k| free.describe(robot, k) == name);
    let mut dependent = Vec::new();
    for (d, dir) in ident.dependent.iter().zip(&ident.null_directions) {
        let mut pick = *d;
        if per.owns(robot, free, *d) {
            if let Some(k) = dir
                .acts_as
                .iter()
                .filter_map(|(n, c)| index(n).map(|k| (k, c.abs())))
                .filter(|(k, _)| !per.owns(robot, free, *k) && !dependent.contains(k))
                .max_by(|a, b| a.1.total_cmp(&b.1))
                .map(|(k, _)| k)
            {
                pick = k;
            }
        }
        if !dependent.contains(&pick) {
            dependent.push(pick);
        }
    }
    dependent
}

/// What a calibration over sessions does not do that a single one would.
fn session_warnings(opts: &CalibOptions) -> Vec<String> {
    let mut warnings = Vec::new();
    if opts.outlier_k.is_some() {
        warnings.push("over sessions no pose is left out as an outlier".into());
    }
    if matches!(
        opts.weighting,
        super::Weighting::CovariancePlusModel {
            model_sigma: None,
            ..
        }
    ) {
        warnings.push(
            "over sessions the model error is not estimated: the poses are weighed by their own \
             covariances (or the fallback sigma), and the uncertainties scaled by the variance \
             factor"
                .into(),
        );
    }
    warnings
}

/// Where each variable sits in the stacked search vector: the shared variables, then each
/// session's own.
struct Stacking {
    /// The free variables every session shares.
    shared: Vec<usize>,
    /// Those each session has its own copy of.
    owned: Vec<usize>,
    /// Per session, the global column of each of its local variables.
    columns: Vec<Vec<usize>>,
    /// Each global column's session (None: shared) and free variable: what `columns` inverts.
    var_of: Vec<(Option<usize>, usize)>,
    /// The stacked vector's length.
    n_global: usize,
}

impl Stacking {
    fn new(robot: &Robot, per: &PerSession, free: &FreeSet, n_sessions: usize) -> Stacking {
        let own: Vec<bool> = (0..free.len()).map(|i| per.owns(robot, free, i)).collect();
        let shared: Vec<usize> = (0..free.len()).filter(|&i| !own[i]).collect();
        let owned: Vec<usize> = (0..free.len()).filter(|&i| own[i]).collect();
        let n_global = shared.len() + n_sessions * owned.len();
        // Per session, the global column of each of its local variables.
        let columns: Vec<Vec<usize>> = (0..n_sessions)
            .map(|s| {
                let mut col = vec![0; free.len()];
                for (k, &i) in shared.iter().enumerate() {
                    col[i] = k;
                }
                for (k, &i) in owned.iter().enumerate() {
                    col[i] = shared.len() + s * owned.len() + k;
                }
                col
            })
            .collect();
        // Each global column's session (None: shared) and free variable: what `columns` inverts.
        let mut var_of = vec![(None, 0); n_global];
        for (s, col) in columns.iter().enumerate() {
            for (i, &c) in col.iter().enumerate() {
                var_of[c] = (own[i].then_some(s), i);
            }
        }
        Stacking {
            shared,
            owned,
            columns,
            var_of,
            n_global,
        }
    }
}

/// The standard deviations of the least-squares estimate with Jacobian `j` and variance factor
/// `s2`, and the columns the data cannot see (their deviation infinite): `J`'s columns
/// equilibrated, a singular value below [`NULL_TOLERANCE`] of the largest is a null direction,
/// and each such direction's largest component is unseen.
fn stds(j: &DMatrix<f64>, s2: f64) -> (Vec<f64>, Vec<usize>) {
    let n = j.ncols();
    let norms: Vec<f64> = (0..n).map(|c| j.column(c).norm()).collect();
    let mut jn = j.clone();
    for (c, &w) in norms.iter().enumerate() {
        if w > 0.0 {
            jn.column_mut(c).scale_mut(1.0 / w);
        }
    }
    if !jn.iter().all(|v| v.is_finite()) {
        return (vec![f64::INFINITY; n], (0..n).collect());
    }
    let svd = jn.svd(false, true);
    let Some(vt) = svd.v_t else {
        return (vec![f64::INFINITY; n], (0..n).collect());
    };
    let top = svd.singular_values.max();
    let mut unseen = Vec::new();
    let mut var = vec![0.0; n];
    for (k, &sv) in svd.singular_values.iter().enumerate() {
        if sv <= NULL_TOLERANCE * top || sv == 0.0 {
            // Every variable the direction moves noticeably is undetermined, not only its largest.
            let row = vt.row(k);
            let most = row.iter().fold(0.0f64, |a, v| a.max(v.abs()));
            unseen.extend(
                row.iter()
                    .enumerate()
                    .filter(|(_, v)| v.abs() > 0.05 * most)
                    .map(|(c, _)| c),
            );
            continue;
        }
        for c in 0..n {
            var[c] += (vt[(k, c)] / sv).powi(2);
        }
    }
    unseen.extend(
        norms
            .iter()
            .enumerate()
            .filter(|(_, w)| **w == 0.0)
            .map(|(c, _)| c),
    );
    unseen.sort_unstable();
    unseen.dedup();
    let std = (0..n)
        .map(|c| {
            if unseen.contains(&c) || norms[c] == 0.0 {
                f64::INFINITY
            } else {
                (var[c] * s2).sqrt() / norms[c]
            }
        })
        .collect();
    (std, unseen)
}
