//! Active pose planning: the robot chooses the poses that calibrate it best (`handeye plan`).
//!
//! 1. **Candidates** the robot can use, judged by the start model only (never a truth): arm readings
//!    drawn within the joint limits (or read from a file), the neck aimed at the predicted ball
//!    (active vision), kept when the ball is fully inside both images with a margin and at a depth
//!    the stereo head measures, and, where the robot file gives link geometry, when the arm
//!    collides with nothing and nothing hides the ball ([`crate::sim::scene::Scene`] built from
//!    the model: the same checks a scenario's pose selection makes).
//! 2. **Information.** Each candidate's whitened Jacobian `J_i` (3 rows) of the predicted ball with
//!    respect to the calibration's free variables ([`crate::calib::Problem`], the same free set,
//!    ties and identifiability handling as `calibrate`), under the measurement model of a
//!    known-radius sphere fit to stereo depth: per-pixel depth noise `sigma_z = z^2 sigma_d / (f B)`
//!    (`sigma_d` = 0.1 px), over the `N` pixels of the visible cap, `sigma_z / sqrt(N)` along the
//!    ray and 1.54 times that across it (the bound for normals within 60 deg of the ray), or a
//!    model fitted to data ([`NoiseFit`]: the finder's covariances or a calibration's residuals,
//!    along and across the ray as powers of the range), plus the isotropic model error the last
//!    calibration reported. Directions the whole candidate pool cannot identify are fixed, as the
//!    calibration would fix them.
//! 3. **The choice**, greedy: each step adds the candidate that most improves the criterion of the
//!    information matrix `M = sum J_i^T J_i` (column-equilibrated, with a tiny ridge while `M` is
//!    singular): `d` log det M (D-optimal, the default, by the determinant lemma), `a` -tr M^-1,
//!    `e` the smallest eigenvalue, `o1` Borm and Menq's observability index (the geometric mean of
//!    the singular values of the stacked Jacobian over sqrt(rows)), `o4` Nahvi and Hollerbach's noise
//!    amplification index (sigma_min^2 / sigma_max). Robust: the criterion is scored under a family
//!    of measurement models around the assumed one (each noise term off by a factor of 3, the
//!    range dependence off by a power; [`MeasurementModel::family`]) and the sum of its logs
//!    maximised, so the poses stay good where the assumed model is wrong.
//! 4. **Ordering**: nearest neighbour then 2-opt in joint space, against the same poses' random
//!    order's path length.

use crate::base::{rng, Observation};
use crate::calib::{FreeSet, Identifiability, Loss, Problem, Selection, Weighting};
use crate::robot::{ChainId, Params, Robot};
use crate::sim::poses::{rejection, sample_candidate, Pose, PoseOptions};
use nalgebra::{DMatrix, Matrix3, Vector3};
use serde::Serialize;

mod noise;
pub use noise::{
    check_robust_factor, MeasurementModel, NoiseFit, NoiseSource, SessionFit, Variation,
    DEFAULT_ROBUST_FACTOR,
};

/// The criterion of the information matrix a plan maximises.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Criterion {
    /// log det M (D-optimal).
    D,
    /// -trace M^-1 (A-optimal).
    A,
    /// The smallest eigenvalue of M (E-optimal).
    E,
    /// Borm and Menq's O1: the geometric mean of the singular values over sqrt(rows).
    O1,
    /// Nahvi and Hollerbach's O4: sigma_min^2 / sigma_max.
    O4,
}

impl Criterion {
    /// Parses `d`, `a`, `e`, `o1` or `o4`.
    pub fn parse(s: &str) -> Option<Criterion> {
        Some(match s.to_ascii_lowercase().as_str() {
            "d" => Criterion::D,
            "a" => Criterion::A,
            "e" => Criterion::E,
            "o1" => Criterion::O1,
            "o4" => Criterion::O4,
            _ => return None,
        })
    }
}

/// A pose the robot can be commanded to: every joint's reading, rad (m for prismatic).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Candidate {
    /// Arm readings.
    pub q_arm: Vec<f64>,
    /// Head readings (aimed).
    pub q_head: Vec<f64>,
}

/// What a plan is asked for.
#[derive(Clone, Debug, PartialEq)]
pub struct PlanOptions {
    /// The free parameters (as `calibrate`'s).
    pub selection: Selection,
    /// Poses to choose.
    pub poses: usize,
    /// The criterion.
    pub criterion: Criterion,
    /// The measurement model.
    pub measurement: MeasurementModel,
    /// Seed of the random order the travel is compared with.
    pub seed: u64,
    /// The calibration's Gaussian prior, if it has one: its information is where the choice
    /// starts, so poses go where the prior leaves the parameters loose.
    pub prior: Option<crate::calib::PriorSpec>,
}

/// A plan.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Plan {
    /// Indices into the candidates, in travel order.
    pub chosen: Vec<usize>,
    /// The same indices in the order the greedy choice took them: its first `k` are the plan of
    /// `k` poses from the same candidates and options.
    pub picked: Vec<usize>,
    /// The criterion's value at the chosen set.
    pub criterion_value: f64,
    /// The criterion.
    pub criterion: Criterion,
    /// The measurement model it assumed (scored under its family).
    pub measurement: MeasurementModel,
    /// The predicted RMS error of the calibrated model's ball over the candidate pool, m: from the
    /// parameters' covariance under the measurement model (the noise of the measurements
    /// themselves not included).
    pub predicted_rms_m: f64,
    /// Free variables the plan informs.
    pub free: Vec<String>,
    /// Variables the candidate pool cannot identify, fixed as `calibrate` would fix them.
    pub fixed_unidentifiable: Vec<String>,
    /// The identifiability of the chosen set.
    pub identifiability: Identifiability,
    /// Joint-space path length in travel order, rad.
    pub path_length: f64,
    /// The same poses' path length in a random order, rad.
    pub random_order_path_length: f64,
}

/// A plan that cannot be made.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PlanError {
    /// Bad options.
    #[error("{0}")]
    Option(String),
    /// Too few candidates survived.
    #[error("{0}")]
    Candidates(String),
}

/// `m` candidates (attempts: at most 50 m): readings within the limits, the neck aimed by `model`,
/// kept when `model` says the ball is in range and in view (and, with `geometry`, unoccluded and
/// collision-free). Candidate `i` draws from stream (`seed`, "plan", `i`). Returns the candidates
/// and how many were rejected.
pub fn sample_candidates(
    robot: &Robot,
    model: &Params,
    m: usize,
    seed: u64,
    pose: &PoseOptions,
    geometry: bool,
) -> Result<(Vec<Candidate>, usize), PlanError> {
    let stereo = robot.stereo.as_ref().ok_or_else(|| {
        PlanError::Option(format!(
            "the robot file has no `stereo` section: planning needs the camera to check the ball is in view; {}",
            crate::robot::ADD_STEREO
        ))
    })?;
    let mut scene = if geometry {
        Some(
            crate::sim::scene::Scene::new(robot, model, &Default::default())
                .map_err(PlanError::Option)?,
        )
    } else {
        None
    };
    let mut out = Vec::with_capacity(m);
    let mut rejected = 0;
    let mut i = 0u64;
    while out.len() < m && (i as usize) < 50 * m.max(1) {
        let mut r = rng::stream(seed, "plan", i);
        i += 1;
        let Ok(c) = sample_candidate(robot, model, pose, &mut r) else {
            rejected += 1;
            continue;
        };
        if let Some(why) = reject(
            robot,
            model,
            &c.q_arm,
            &c.q_head,
            pose,
            stereo,
            scene.as_mut(),
        ) {
            let _ = why;
            rejected += 1;
            continue;
        }
        out.push(Candidate {
            q_arm: c.q_arm,
            q_head: c.q_head,
        });
    }
    if out.is_empty() {
        return Err(PlanError::Candidates(format!(
            "none of {i} random poses has the ball in view by the start model (range {:.2}-{:.2} m, margin {} px)",
            pose.min_range, pose.max_range, pose.margin_px
        )));
    }
    Ok((out, rejected))
}

/// Why `model` says the robot cannot use a pose (None: it can).
pub fn reject(
    robot: &Robot,
    model: &Params,
    q_arm: &[f64],
    q_head: &[f64],
    pose: &PoseOptions,
    stereo: &crate::robot::Stereo,
    scene: Option<&mut crate::sim::scene::Scene>,
) -> Option<String> {
    let rig = &robot.rig;
    for (chain, q) in [(ChainId::Arm(0), q_arm), (ChainId::Head, q_head)] {
        if let Err(e) = rig.check(model, chain, q) {
            return Some(e.to_string());
        }
        for (v, j) in q.iter().zip(rig.readings(chain)) {
            if *v < j.lower || *v > j.upper {
                return Some(format!(
                    "joint `{}` at {v:.4} is outside its limits [{:.4}, {:.4}]",
                    j.name, j.lower, j.upper
                ));
            }
        }
    }
    // In range and fully inside both images: sim::poses::rejection, by the model.
    let candidate = Pose {
        q_arm: q_arm.to_vec(),
        q_head: q_head.to_vec(),
    };
    if let Some(why) = rejection(robot, stereo, model, &candidate, pose) {
        return Some(why);
    }
    if let Some(scene) = scene {
        if let Err(e) = scene.update(robot, model, q_arm, q_head, &Vector3::zeros()) {
            return Some(e);
        }
        if let Some((a, b)) = scene.collisions().into_iter().next() {
            return Some(format!("collision: {a} touches {b}"));
        }
        let cam = rig.camera_pose(model, q_head).ok()?;
        let eye = rig.fixture_in_eye(model, q_arm, q_head).ok()?;
        let ball = cam.transform_point(&eye);
        let r = robot.fixture_radius();
        let right = cam.transform_point(&Vector3::new(stereo.baseline, 0.0, 0.0));
        if let Some(why) = scene
            .ball_occluded(&cam.pos, &ball, r)
            .or_else(|| scene.ball_occluded(&right, &ball, r))
        {
            return Some(format!("occluded: {why}"));
        }
    }
    None
}

/// The covariance the plan assumes for a ball measured at `p` (eye frame): the assumed model of
/// `m`'s family.
pub fn measurement_covariance(
    robot: &Robot,
    stereo: &crate::robot::Stereo,
    m: &MeasurementModel,
    p: &Vector3<f64>,
) -> Matrix3<f64> {
    m.covariance_varied(robot, stereo, p, &Variation::NONE, 1.0)
}

/// The criterion of the (equilibrated) information matrix `m` built from `rows` Jacobian rows.
pub fn criterion_of(c: Criterion, m: &DMatrix<f64>, rows: usize) -> f64 {
    let ev = m.clone().symmetric_eigen().eigenvalues;
    let lam: Vec<f64> = ev.iter().map(|v| v.max(0.0)).collect();
    let (lo, hi) = lam
        .iter()
        .fold((f64::INFINITY, 0.0f64), |(a, b), &v| (a.min(v), b.max(v)));
    match c {
        Criterion::D => lam.iter().map(|v| v.max(1e-300).ln()).sum(),
        Criterion::A => -lam.iter().map(|v| 1.0 / v.max(1e-300)).sum::<f64>(),
        Criterion::E => lo,
        Criterion::O1 => {
            let p = lam.len().max(1) as f64;
            (lam.iter().map(|v| 0.5 * v.max(1e-300).ln()).sum::<f64>() / p).exp()
                / (rows.max(1) as f64).sqrt()
        }
        Criterion::O4 => lo / hi.sqrt().max(1e-300),
    }
}

/// Greedy selection of `n` of the candidates' whitened Jacobian blocks `blocks` (3 x p each):
/// each step adds the block that most improves the criterion. Returns the chosen indices in
/// selection order.
pub fn greedy(blocks: &[DMatrix<f64>], n: usize, c: Criterion) -> Vec<usize> {
    let p = blocks.first().map_or(0, |b| b.ncols());
    greedy_from(blocks, n, c, &DMatrix::zeros(p, p))
}

/// [`greedy`] starting from the information `base` already holds (a prior's).
pub fn greedy_from(
    blocks: &[DMatrix<f64>],
    n: usize,
    c: Criterion,
    base: &DMatrix<f64>,
) -> Vec<usize> {
    greedy_robust(&[blocks], n, c, base)
}

/// Greedy selection scored under several measurement models at once: `models[k][i]` is candidate
/// `i`'s whitened block under model `k` (the same candidates, the same columns). Each step adds
/// the candidate that most improves the sum over the models of the log of the criterion (for D,
/// the sum of log det M_k; for A, of -ln tr M_k^-1): the choice good for every model, the
/// geometric mean of their criteria. With one model it is the plain greedy choice.
pub fn greedy_robust(
    models: &[&[DMatrix<f64>]],
    n: usize,
    c: Criterion,
    base: &DMatrix<f64>,
) -> Vec<usize> {
    let Some(first) = models.first() else {
        return Vec::new();
    };
    let count = first.len();
    let p = first.first().map_or(0, |b| b.ncols());
    let mut ms: Vec<DMatrix<f64>> = models
        .iter()
        .map(|blocks| {
            let scale = blocks.iter().map(|b| b.norm_squared()).sum::<f64>()
                / (blocks.len().max(1) * p.max(1)) as f64;
            // A ridge far below any direction the data inform: it only breaks ties while M is
            // singular.
            let ridge = 1e-9 * scale.max(1e-300);
            DMatrix::<f64>::identity(p, p) * ridge + base
        })
        .collect();
    let mut chosen: Vec<usize> = Vec::new();
    let mut taken = vec![false; count];
    for _ in 0..n.min(count) {
        // Per model, the gain of every candidate not taken; None: a model's M is singular.
        let mut total = vec![0.0f64; count];
        let mut stop = false;
        for (blocks, m) in models.iter().zip(&ms) {
            match c {
                Criterion::D | Criterion::A => {
                    let Some(minv) = m.clone().cholesky().map(|ch| ch.inverse()) else {
                        stop = true;
                        break;
                    };
                    let tr = minv.trace();
                    for i in (0..count).filter(|&i| !taken[i]) {
                        let j = &blocks[i];
                        let s = DMatrix::<f64>::identity(3, 3) + j * &minv * j.transpose();
                        total[i] += match c {
                            // det(M + J^T J) = det M det(I + J M^-1 J^T).
                            Criterion::D => s.clone().cholesky().map_or(f64::NEG_INFINITY, |ch| {
                                2.0 * ch.l().diagonal().iter().map(|d| d.ln()).sum::<f64>()
                            }),
                            // tr M^-1 - tr (M + J^T J)^-1 = tr(M^-1 J^T S^-1 J M^-1).
                            _ => s.clone().cholesky().map_or(f64::NEG_INFINITY, |ch| {
                                let a = j * &minv;
                                let drop = (a.transpose() * ch.solve(&a)).trace();
                                tr.ln() - (tr - drop).max(1e-300 * tr).ln()
                            }),
                        };
                    }
                }
                _ => {
                    let rows = 3 * (chosen.len() + 1);
                    for i in (0..count).filter(|&i| !taken[i]) {
                        let mi = m + blocks[i].transpose() * &blocks[i];
                        total[i] += criterion_of(c, &mi, rows).max(1e-300).ln();
                    }
                }
            }
        }
        if stop {
            break;
        }
        let best = (0..count)
            .filter(|&i| !taken[i])
            .map(|i| (i, total[i]))
            .max_by(|a, b| a.1.total_cmp(&b.1));
        let Some((i, _)) = best else { break };
        taken[i] = true;
        chosen.push(i);
        for (blocks, m) in models.iter().zip(ms.iter_mut()) {
            *m += blocks[i].transpose() * &blocks[i];
        }
    }
    chosen
}

fn joint_distance(a: &Candidate, b: &Candidate) -> f64 {
    a.q_arm
        .iter()
        .chain(&a.q_head)
        .zip(b.q_arm.iter().chain(&b.q_head))
        .map(|(x, y)| (x - y).powi(2))
        .sum::<f64>()
        .sqrt()
}

/// The joint-space length of visiting `order` in turn.
pub fn path_length(c: &[Candidate], order: &[usize]) -> f64 {
    order
        .windows(2)
        .map(|w| joint_distance(&c[w[0]], &c[w[1]]))
        .sum()
}

/// `set` ordered to shorten the joint-space travel: nearest neighbour from the first, then 2-opt
/// until no reversal shortens it.
pub fn order_for_travel(c: &[Candidate], set: &[usize]) -> Vec<usize> {
    if set.len() < 3 {
        return set.to_vec();
    }
    let mut left: Vec<usize> = set[1..].to_vec();
    let mut order = vec![set[0]];
    while !left.is_empty() {
        let last = *order.last().expect("non-empty");
        let (k, _) = left
            .iter()
            .enumerate()
            .map(|(k, &i)| (k, joint_distance(&c[last], &c[i])))
            .min_by(|a, b| a.1.total_cmp(&b.1))
            .expect("non-empty");
        order.push(left.swap_remove(k));
    }
    let d = |a: usize, b: usize| joint_distance(&c[a], &c[b]);
    let mut improved = true;
    while improved {
        improved = false;
        for i in 0..order.len() - 2 {
            for j in i + 2..order.len() - 1 {
                let before = d(order[i], order[i + 1]) + d(order[j], order[j + 1]);
                let after = d(order[i], order[j]) + d(order[i + 1], order[j + 1]);
                if after < before - 1e-12 {
                    order[i + 1..=j].reverse();
                    improved = true;
                }
            }
            // The open path's last edge may also be reversed.
            let n = order.len();
            let before = d(order[i], order[i + 1]);
            let after = d(order[i], order[n - 1]);
            if after < before - 1e-12 {
                order[i + 1..].reverse();
                improved = true;
            }
        }
    }
    order
}

/// Plans `opts.poses` of `cands` for `robot` starting at `start`.
pub fn plan(
    robot: &Robot,
    start: &Params,
    cands: &[Candidate],
    opts: &PlanOptions,
) -> Result<Plan, PlanError> {
    let stereo = check_plan(robot, cands, opts)?;
    let rig = &robot.rig;
    // Zero-residual observations at the predictions, with the assumed covariance.
    let balls = predicted_balls(rig, start, cands)?;
    let mut ranges: Vec<f64> = balls.iter().map(|b| b.norm()).collect();
    ranges.sort_by(f64::total_cmp);
    let r_ref = ranges[ranges.len() / 2];
    let observations = |v: &Variation| -> Vec<Observation> {
        cands
            .iter()
            .zip(&balls)
            .enumerate()
            .map(|(i, (c, p))| Observation {
                rotation: None,
                id: format!("{i:04}"),
                arm: 0,
                radius: None,
                q_arm: c.q_arm.clone(),
                q_head: c.q_head.clone(),
                measured: *p,
                covariance: Some(
                    opts.measurement
                        .covariance_varied(robot, stereo, p, v, r_ref),
                ),
            })
            .collect()
    };
    let obs = observations(&Variation::NONE);
    let free = match &opts.selection {
        Selection::Mode { mode, extras } => FreeSet::for_mode(robot, start, *mode, extras),
        Selection::Names { names, extras } => FreeSet::from_names(robot, start, names, extras),
    }
    .map_err(|e| PlanError::Option(e.to_string()))?;
    let weighting = Weighting::Covariance {
        fallback_sigma: crate::calib::DEFAULT_FALLBACK_SIGMA_M,
    };
    let jac_of = |free: &FreeSet, obs: &[Observation]| {
        let problem = Problem::new(
            rig,
            start.clone(),
            free.clone(),
            obs,
            weighting,
            Loss::L2,
            None,
        );
        let mut buf = rig.jacobian_buffer();
        problem.linearize(&free.values(start), &mut buf).jacobian
    };
    let jac = |free: &FreeSet| jac_of(free, &obs);
    // What the whole pool cannot identify is fixed, as calibrate would.
    let all = jac(&free);
    let pool_ident = crate::calib::identify::analyse(robot, &free, &all);
    let fixed: Vec<String> = pool_ident
        .dependent
        .iter()
        .map(|&i| free.describe(robot, i))
        .collect();
    let free = free.without(&pool_ident.dependent);
    if free.is_empty() {
        return Err(PlanError::Option(
            "the candidates identify none of the free parameters".into(),
        ));
    }
    let all = jac(&free);
    // Column equilibration over the pool: A, E and the O-indices then do not depend on units.
    let p = free.len();
    let scale = column_scale(&all);
    let blocks_of = |jac: &DMatrix<f64>| -> Vec<DMatrix<f64>> {
        (0..cands.len())
            .map(|i| {
                let mut b = jac.rows(3 * i, 3).into_owned();
                for (k, s) in scale.iter().enumerate() {
                    b.column_mut(k).scale_mut(*s);
                }
                b
            })
            .collect()
    };
    let blocks = blocks_of(&all);
    // The other members of the model family, in the same equilibrated units.
    let family = opts.measurement.family();
    let varied: Vec<Vec<DMatrix<f64>>> = family
        .iter()
        .skip(1)
        .map(|v| blocks_of(&jac_of(&free, &observations(v))))
        .collect();
    // The prior's information in the same equilibrated units: S P S with P = diag(1 / sigma^2).
    let mut base = DMatrix::<f64>::zeros(p, p);
    if let Some(prior) = &opts.prior {
        for (k, fp) in free.params.iter().enumerate() {
            let sd = prior.sigma(robot, fp);
            if sd > 0.0 && sd.is_finite() {
                base[(k, k)] = (scale[k] / sd).powi(2);
            }
        }
    }
    let mut models: Vec<&[DMatrix<f64>]> = vec![&blocks];
    models.extend(varied.iter().map(|b| b.as_slice()));
    let picked = greedy_robust(&models, opts.poses, opts.criterion, &base);
    let mut info = base.clone();
    for &i in &picked {
        info += blocks[i].transpose() * &blocks[i];
    }
    let criterion_value = criterion_of(opts.criterion, &info, 3 * picked.len());
    // The chosen set's identifiability and the prediction error over the pool.
    let mut jsel = DMatrix::<f64>::zeros(3 * picked.len(), p);
    for (r, &i) in picked.iter().enumerate() {
        jsel.rows_mut(3 * r, 3).copy_from(&all.rows(3 * i, 3));
    }
    let identifiability = crate::calib::identify::analyse(robot, &free, &jsel);
    let predicted_rms_m = predicted_rms(rig, start, &free, &obs, &jsel, &base, &scale);
    let chosen = order_for_travel(cands, &picked);
    let shuffled = random_order(opts.seed, &picked);
    Ok(Plan {
        picked,
        path_length: path_length(cands, &chosen),
        random_order_path_length: path_length(cands, &shuffled),
        chosen,
        criterion_value,
        criterion: opts.criterion,
        measurement: opts.measurement,
        predicted_rms_m,
        free: free.names(),
        fixed_unidentifiable: fixed,
        identifiability,
    })
}

/// A stereo head to check the ball is in view, at least one pose, enough candidates.
fn check_plan<'r>(
    robot: &'r Robot,
    cands: &[Candidate],
    opts: &PlanOptions,
) -> Result<&'r crate::robot::Stereo, PlanError> {
    let stereo = robot.stereo.as_ref().ok_or_else(|| {
        PlanError::Option(format!(
            "the robot file has no `stereo` section; {}",
            crate::robot::ADD_STEREO
        ))
    })?;
    if opts.poses == 0 {
        return Err(PlanError::Option("--poses must be at least 1".into()));
    }
    if cands.len() < opts.poses {
        return Err(PlanError::Candidates(format!(
            "{} candidate(s) for {} poses: give more candidates",
            cands.len(),
            opts.poses
        )));
    }
    Ok(stereo)
}

/// Where the start model puts the ball at each candidate (camera frame).
fn predicted_balls(
    rig: &crate::robot::Rig,
    start: &Params,
    cands: &[Candidate],
) -> Result<Vec<Vector3<f64>>, PlanError> {
    cands
        .iter()
        .enumerate()
        .map(|(i, c)| {
            rig.fixture_in_eye(start, &c.q_arm, &c.q_head)
                .map_err(|e| PlanError::Candidates(format!("candidate {i}: {e}")))
        })
        .collect::<Result<_, PlanError>>()
}

/// Column equilibration over the pool (1 / each column's norm; 1 for a zero column): A, E and the
/// O-indices then do not depend on units.
fn column_scale(all: &DMatrix<f64>) -> Vec<f64> {
    (0..all.ncols())
        .map(|k| {
            let n = all.column(k).norm();
            if n > 0.0 {
                1.0 / n
            } else {
                1.0
            }
        })
        .collect()
}

/// The model's ball error over the candidates, RMS, m: the parameters' covariance from the chosen
/// poses' rows `jsel` and the prior (`base`, in the units `scale` equilibrates; here unscaled),
/// through every candidate's unwhitened (1 m isotropic) Jacobian.
fn predicted_rms(
    rig: &crate::robot::Rig,
    start: &Params,
    free: &FreeSet,
    obs: &[Observation],
    jsel: &DMatrix<f64>,
    base: &DMatrix<f64>,
    scale: &[f64],
) -> f64 {
    let p = free.len();
    let mut prior_info = DMatrix::<f64>::zeros(p, p);
    for k in 0..p {
        prior_info[(k, k)] = base[(k, k)] / (scale[k] * scale[k]);
    }
    let cov = (jsel.transpose() * jsel + prior_info)
        .pseudo_inverse(1e-12)
        .unwrap_or_else(|_| DMatrix::zeros(p, p));
    // Unwhitened Jacobians (1 m isotropic) of every candidate: the model's ball error there.
    let plain = {
        let problem = Problem::new(
            rig,
            start.clone(),
            free.clone(),
            obs,
            Weighting::Isotropic { sigma: 1.0 },
            Loss::L2,
            None,
        );
        let mut buf = rig.jacobian_buffer();
        problem.linearize(&free.values(start), &mut buf).jacobian
    };
    ((plain.clone() * &cov * plain.transpose()).trace() / obs.len() as f64)
        .max(0.0)
        .sqrt()
}

/// The chosen poses in a random order (the plan's seed): what the travel order is compared with.
fn random_order(seed: u64, picked: &[usize]) -> Vec<usize> {
    let mut shuffled = picked.to_vec();
    let mut r = rng::stream(seed, "plan-order", 0);
    for i in (1..shuffled.len()).rev() {
        let j = rand::RngExt::random_range(&mut r, 0..=i);
        shuffled.swap(i, j);
    }
    shuffled
}

/// The columns of a plan CSV after `id`: arm 0's readings, then the head's, each with its chain,
/// name and kind (what `handeye plan --from` reads and [`plan_csv`] writes).
pub fn plan_columns(robot: &Robot) -> Vec<(ChainId, String, crate::robot::JointKind)> {
    [ChainId::Arm(0), ChainId::Head]
        .iter()
        .flat_map(|&c| {
            robot
                .rig
                .readings(c)
                .iter()
                .map(move |j| (c, j.name.clone(), j.kind))
        })
        .collect()
}

/// The chosen poses as the plan CSV: `id` and every joint reading, revolute joints in degrees
/// with `deg`.
pub fn plan_csv(robot: &Robot, cands: &[Candidate], chosen: &[usize], deg: bool) -> String {
    let names = plan_columns(robot);
    let mut csv = format!(
        "id,{}\n",
        names
            .iter()
            .map(|(_, n, _)| n.as_str())
            .collect::<Vec<_>>()
            .join(",")
    );
    for (k, &i) in chosen.iter().enumerate() {
        let c = &cands[i];
        let vals: Vec<String> = c
            .q_arm
            .iter()
            .chain(&c.q_head)
            .zip(&names)
            .map(|(v, (_, _, kind))| {
                if deg && *kind == crate::robot::JointKind::Revolute {
                    format!("{:.6}", v.to_degrees())
                } else {
                    format!("{v:.8}")
                }
            })
            .collect();
        csv.push_str(&format!("{k:04},{}\n", vals.join(",")));
    }
    csv
}
