//! Running a scenario: simulate its datasets, measure every pose (the BallFinder on the rendered
//! depth map, seeded from the kinematic prediction of the parameters the robot believed), then run
//! its experiments in order and evaluate their rows against the paper's values.
//!
//! Data flows one way: scenario -> world -> depth maps -> detections -> observations -> calibration
//! -> evaluation -> [`ScenarioReport`].

use super::{Evaluate, Expect, Measurement, Scenario, ScenarioError, SimDataset, StartSpec};
use crate::calib::{
    calibrate, evaluate, CalibOptions, Calibration, Loss, Observation, PriorSpec, Selection,
};
use crate::detect::{find_ball, FinderConfig};
use crate::robot::Params;
use crate::sim::rng;
use rayon::prelude::*;
use serde::Serialize;
use std::collections::BTreeMap;

/// One evaluated table row.
#[derive(Clone, Debug, Serialize)]
pub struct RowResult {
    /// The experiment's name, e.g. `Exp. 1`.
    pub name: String,
    /// What was evaluated: the start set's name for a "before" row, or the calibration's mode
    /// (`full`, `daily`) for a calibrated one.
    pub dh_set: String,
    /// The table's label for the set.
    pub label: String,
    /// The training dataset of the calibration evaluated (None for a start set).
    pub train: Option<String>,
    /// The test dataset.
    pub test: String,
    /// Poses evaluated.
    pub poses: usize,
    /// Mean distance between measured and predicted ball, mm.
    pub mean_error_mm: f64,
    /// The paper's value, mm.
    pub paper_mean_error_mm: Option<f64>,
    /// The rule, in words.
    pub expectation: Option<String>,
    /// Whether the rule holds (true when there is none).
    pub pass: bool,
}

/// How the BallFinder did on a dataset's frames.
#[derive(Clone, Debug, Default, Serialize)]
pub struct DetectionSummary {
    /// Frames.
    pub frames: usize,
    /// Balls found.
    pub found: usize,
    /// Not found, by reason.
    pub not_found: BTreeMap<String, usize>,
    /// Mean distance of the found centres from the truth, mm (what the simulation knows).
    pub mean_error_mm: f64,
    /// Largest such distance, mm.
    pub max_error_mm: f64,
}

/// A scenario's results.
#[derive(Clone, Debug, Serialize)]
pub struct ScenarioReport {
    /// The scenario's name.
    pub name: String,
    /// Its file.
    pub path: String,
    /// Every row, in file order.
    pub experiments: Vec<RowResult>,
    /// Detection per dataset (depth measurement only).
    pub detection: BTreeMap<String, DetectionSummary>,
    /// The training-set sweep (Table 6), if the scenario has one.
    pub sweep: Option<SweepReport>,
    /// The calibrations, by experiment name.
    #[serde(skip)]
    pub calibrations: BTreeMap<String, Calibration>,
    /// Each experiment's start parameters, by experiment name.
    #[serde(skip)]
    pub starts: BTreeMap<String, Params>,
    /// Wall time, s.
    pub wall_time_s: f64,
}

impl ScenarioReport {
    /// Whether every expectation holds.
    pub fn pass(&self) -> bool {
        self.experiments.iter().all(|r| r.pass)
    }
}

/// One training-set size of a sweep.
#[derive(Clone, Debug, Serialize)]
pub struct SweepRow {
    /// Training poses per draw.
    pub train_size: usize,
    /// Draws.
    pub trials: usize,
    /// Mean over draws of the mean held-out error, mm.
    pub mean_error_mm: f64,
    /// Standard deviation over draws, mm.
    pub std_mm: f64,
    /// Smallest and largest draw, mm.
    pub min_mm: f64,
    /// See `min_mm`.
    pub max_mm: f64,
    /// The paper's value, mm.
    pub paper_mean_error_mm: Option<f64>,
    /// Whether the expectation holds.
    pub pass: bool,
}

/// A sweep's result: the start parameters' error on the test set and one row per size.
#[derive(Clone, Debug, Serialize)]
pub struct SweepReport {
    /// The start set's mean error on the test set, mm.
    pub baseline_mean_error_mm: f64,
    /// The paper's baseline, mm.
    pub baseline_paper_mm: Option<f64>,
    /// Whether the baseline is within its band.
    pub baseline_pass: bool,
    /// The training pool and the test set.
    pub pool: String,
    /// See `pool`.
    pub test: String,
    /// Per size.
    pub rows: Vec<SweepRow>,
}

/// Measures every pose of a dataset: the BallFinder on each depth map (or, for point
/// measurements, the true centre plus the world's point noise).
pub fn measure(
    sc: &Scenario,
    data: &SimDataset,
    seed_params: &Params,
    finder: &FinderConfig,
) -> (Vec<Observation>, DetectionSummary) {
    let robot = &sc.robot;
    let stereo = robot.stereo.expect("checked when the world was built");
    let k = stereo.intrinsics;
    let r = robot.fixture_radius;
    // (observation, distance from the truth if measured, why not)
    let results: Vec<(Observation, Option<f64>, Option<String>)> = data
        .frames
        .par_iter()
        .enumerate()
        .map(|(i, f)| {
            let p = &f.pose;
            let mut obs = Observation {
                id: p.id.clone(),
                q_arm: p.reading_arm.clone(),
                q_head: p.reading_head.clone(),
                measured: nalgebra::Vector3::repeat(f64::NAN),
                covariance: None,
            };
            match (&sc.file.measurement, &f.depth) {
                (Measurement::Depth, Some(map)) => {
                    let seed = robot
                        .rig
                        .fixture_in_eye(seed_params, &p.reading_arm, &p.reading_head)
                        .ok()
                        .filter(|s| s.z > 0.0);
                    let Some(seed) = seed else {
                        return (obs, None, Some("PredictionBehindCamera".into()));
                    };
                    match find_ball(map, &k, r, &seed, finder) {
                        Ok(d) if d.found => {
                            let c = d.center.expect("found");
                            obs.measured = c;
                            obs.covariance = d.covariance;
                            (obs, Some((c - p.fixture_eye).norm()), None)
                        }
                        Ok(d) => (obs, None, d.reason.map(|r| format!("{r:?}"))),
                        Err(e) => (obs, None, Some(format!("Error: {e}"))),
                    }
                }
                _ => {
                    let noise = sc.point_noise();
                    let mut rr =
                        rng::stream(sc.file.seed, &format!("{}/points", data.name), i as u64);
                    let (m, cov) = noise.sample(&p.fixture_eye, &mut rr);
                    obs.measured = m;
                    obs.covariance = Some(cov);
                    (obs, Some((m - p.fixture_eye).norm()), None)
                }
            }
        })
        .collect();
    let mut summary = DetectionSummary {
        frames: results.len(),
        ..Default::default()
    };
    let mut errs = Vec::new();
    let mut obs = Vec::new();
    for (o, err, reason) in results {
        match (err, reason) {
            (Some(e), _) => {
                errs.push(e);
                obs.push(o);
            }
            (None, r) => {
                let key = r.unwrap_or_else(|| "unknown".into());
                *summary.not_found.entry(key).or_default() += 1;
            }
        }
    }
    summary.found = errs.len();
    summary.mean_error_mm = errs.iter().sum::<f64>() / errs.len().max(1) as f64 * 1e3;
    summary.max_error_mm = errs.iter().copied().fold(0.0, f64::max) * 1e3;
    (obs, summary)
}

/// Calibration options of a scenario's `calibrate` step.
pub fn options(spec: &super::CalibrateSpec) -> CalibOptions {
    let mut opts = CalibOptions {
        selection: Selection::Mode {
            mode: spec.mode,
            extras: spec.extras.clone(),
        },
        ..Default::default()
    };
    opts.solver.solver = spec.solver;
    if let Some(k) = spec.huber_k {
        opts.loss = Loss::Huber { k };
    }
    if spec.prior_mm.is_some() || spec.prior_deg.is_some() {
        opts.prior = Some(PriorSpec {
            length_sigma: spec.prior_mm.unwrap_or(10.0) / 1000.0,
            angle_sigma: spec.prior_deg.unwrap_or(1.0).to_radians(),
            mount_length_sigma: spec.prior_mount_mm.map(|v| v / 1000.0),
            mount_angle_sigma: spec.prior_mount_deg.map(f64::to_radians),
        });
    }
    opts
}

/// What a run simulated and measured, kept for reports and pictures.
pub struct RunData {
    /// The simulated datasets (frames with depth maps).
    pub datasets: BTreeMap<String, SimDataset>,
    /// The measured observations per dataset (poses the BallFinder could not measure left out).
    pub observations: BTreeMap<String, Vec<Observation>>,
}

/// Runs a scenario. `progress(stage, done, total)` reports long stages.
pub fn run(
    sc: &Scenario,
    progress: &(dyn Fn(&str, usize, usize) + Sync),
) -> Result<ScenarioReport, ScenarioError> {
    run_keeping_data(sc, progress).map(|(r, _)| r)
}

/// [`run`], also returning what was simulated and measured.
pub fn run_keeping_data(
    sc: &Scenario,
    progress: &(dyn Fn(&str, usize, usize) + Sync),
) -> Result<(ScenarioReport, RunData), ScenarioError> {
    let t0 = std::time::Instant::now();
    let render = sc.file.measurement == Measurement::Depth;
    let data = sc.simulate(render, progress)?;
    let finder = sc.finder_config();
    let err = |field: String, message: String| ScenarioError::Invalid {
        path: sc.path.display().to_string(),
        field,
        message,
    };
    // Measure every dataset once, seeded by what its robot believed (its `aim_with` set).
    let mut obs: BTreeMap<String, Vec<Observation>> = BTreeMap::new();
    let mut detection = BTreeMap::new();
    for (name, d) in &data {
        let spec_aim = sc
            .file
            .datasets
            .iter()
            .find(|s| s.name == *name || sc.split_parent(name) == Some(s.name.as_str()));
        let seed_params = match spec_aim {
            Some(s) => sc.aim_params(s),
            None => sc.base_truth.clone(),
        };
        let (o, s) = measure(sc, d, &seed_params, &finder);
        obs.insert(name.clone(), o);
        detection.insert(name.clone(), s);
    }
    let mut results: BTreeMap<String, (Params, String, Option<Calibration>)> = BTreeMap::new();
    let mut starts = BTreeMap::new();
    let mut rows = Vec::new();
    for (ei, e) in sc.file.experiments.iter().enumerate() {
        let (start, start_name) = start_of(sc, &e.start, &results)
            .map_err(|m| err(format!("experiments[{ei}].start"), m))?;
        let cal = match &e.calibrate {
            Some(c) => {
                let train = &obs[&c.train];
                let cal = calibrate(&sc.robot, &start, &start_name, train, &options(c), None)
                    .map_err(|e| {
                        err(
                            format!("experiments[{ei}].calibrate"),
                            format!("calibration on {} failed: {e}", c.train),
                        )
                    })?;
                Some(cal)
            }
            None => None,
        };
        for row in &e.rows {
            let test_truth = &sc.days[&data[&row.test].day];
            let (params, dh_set, train) = match row.evaluate {
                Evaluate::Start => (start.clone(), start_name.clone(), None),
                Evaluate::Truth => (test_truth.clone(), "truth".to_string(), None),
                Evaluate::Result => {
                    let (Some(cal), Some(spec)) = (&cal, &e.calibrate) else {
                        return Err(err(
                            format!("experiments[{ei}].rows"),
                            "a `result` row needs a `calibrate` step".into(),
                        ));
                    };
                    (
                        cal.params.values.clone(),
                        spec.mode.as_str().to_string(),
                        Some(spec.train.clone()),
                    )
                }
            };
            let (stats, _) = evaluate(&sc.robot, &params, &obs[&row.test]);
            let mean_mm = stats.mean * 1e3;
            let (expectation, pass) = match (row.expect, row.paper_mm) {
                (None, _) => (None, true),
                (Some(Expect::Within(f)), Some(p)) => (
                    Some(format!("within +-{:.0} % of {p:.1} mm", f * 100.0)),
                    (mean_mm - p).abs() <= f * p,
                ),
                (Some(Expect::AtMost), Some(p)) => {
                    (Some(format!("at most {p:.1} mm")), mean_mm <= p)
                }
                (Some(Expect::AtMostMm(m)), _) => {
                    (Some(format!("at most {m:.1} mm")), mean_mm <= m)
                }
                (Some(Expect::AtMostFloorTimes(f)), _) => {
                    let (floor, _) = evaluate(&sc.robot, test_truth, &obs[&row.test]);
                    let floor_mm = floor.mean * 1e3;
                    (
                        Some(format!("at most {f:.2} x the floor ({floor_mm:.2} mm)")),
                        mean_mm <= f * floor_mm,
                    )
                }
                (Some(_), None) => {
                    return Err(err(
                        format!("experiments[{ei}].rows"),
                        "`within` and `at_most` need `paper_mm`".into(),
                    ))
                }
            };
            rows.push(RowResult {
                name: e.name.clone(),
                dh_set: dh_set.clone(),
                label: row.label.clone().unwrap_or_else(|| dh_set.clone()),
                train,
                test: row.test.clone(),
                poses: stats.n,
                mean_error_mm: mean_mm,
                paper_mean_error_mm: row.paper_mm,
                expectation,
                pass: pass && stats.n > 0,
            });
        }
        let (params, name) = match &cal {
            Some(c) => (
                c.params.values.clone(),
                e.calibrate
                    .as_ref()
                    .map(|s| s.mode.as_str().to_string())
                    .unwrap_or_default(),
            ),
            None => (start.clone(), start_name.clone()),
        };
        starts.insert(e.name.clone(), start.clone());
        results.insert(e.name.clone(), (params, name, cal));
    }
    let sweep = match &sc.file.sweep {
        Some(spec) => {
            let (start, start_name) =
                start_of(sc, &spec.start, &results).map_err(|m| err("sweep.start".into(), m))?;
            let rep = run_sweep(sc, spec, &start, &start_name, &obs, None, progress)
                .map_err(|m| err("sweep".into(), m))?;
            rows.push(RowResult {
                name: "Table 6".into(),
                dh_set: start_name.clone(),
                label: format!("{start_name} (baseline)"),
                train: None,
                test: rep.test.clone(),
                poses: obs[&rep.test].len(),
                mean_error_mm: rep.baseline_mean_error_mm,
                paper_mean_error_mm: rep.baseline_paper_mm,
                expectation: spec
                    .baseline_within
                    .zip(spec.baseline_paper_mm)
                    .map(|(f, p)| format!("within +-{:.0} % of {p:.2} mm", f * 100.0)),
                pass: rep.baseline_pass,
            });
            for r in &rep.rows {
                rows.push(RowResult {
                    name: "Table 6".into(),
                    dh_set: spec.calibrate.mode.as_str().to_string(),
                    label: format!(
                        "{} from {} poses ({} draws, std {:.2} mm)",
                        spec.calibrate.mode.as_str(),
                        r.train_size,
                        r.trials,
                        r.std_mm
                    ),
                    train: Some(format!("{} of {}", r.train_size, rep.pool)),
                    test: rep.test.clone(),
                    poses: obs[&rep.test].len(),
                    mean_error_mm: r.mean_error_mm,
                    paper_mean_error_mm: r.paper_mean_error_mm,
                    expectation: (spec.expect_at_most_paper && r.paper_mean_error_mm.is_some())
                        .then(|| format!("at most {:.2} mm", r.paper_mean_error_mm.unwrap_or(0.0))),
                    pass: r.pass,
                });
            }
            Some(rep)
        }
        None => None,
    };
    let calibrations = results
        .into_iter()
        .filter_map(|(k, (_, _, c))| c.map(|c| (k, c)))
        .collect();
    let report = ScenarioReport {
        name: sc.file.name.clone(),
        path: sc.path.display().to_string(),
        experiments: rows,
        detection,
        sweep,
        calibrations,
        starts,
        wall_time_s: t0.elapsed().as_secs_f64(),
    };
    Ok((
        report,
        RunData {
            datasets: data,
            observations: obs,
        },
    ))
}

fn start_of(
    sc: &Scenario,
    s: &StartSpec,
    done: &BTreeMap<String, (Params, String, Option<Calibration>)>,
) -> Result<(Params, String), String> {
    match (&s.set, &s.result_of) {
        (Some(set), None) => sc
            .robot
            .params(Some(set))
            .map(|p| (p.clone(), set.clone()))
            .map_err(|e| e.to_string()),
        (None, Some(exp)) => done
            .get(exp)
            .map(|(p, n, _)| (p.clone(), n.clone()))
            .ok_or_else(|| format!("`result_of: {exp}`: no earlier experiment of that name")),
        _ => Err("give exactly one of `set` and `result_of`".into()),
    }
}

/// Runs a sweep: for every size, `trials` random training sets drawn from the pool (without
/// replacement within a draw; each draw its own seeded stream), each calibrated from `start` and
/// evaluated on the test set. `sizes`/`trials` override the file's.
pub fn run_sweep(
    sc: &Scenario,
    spec: &super::SweepSpec,
    start: &Params,
    start_name: &str,
    obs: &BTreeMap<String, Vec<Observation>>,
    overrides: Option<(&[usize], usize)>,
    progress: &(dyn Fn(&str, usize, usize) + Sync),
) -> Result<SweepReport, String> {
    let pool = &obs[&spec.calibrate.train];
    let test = &obs[&spec.test];
    let (sizes, trials) = match overrides {
        Some((s, t)) => (s.to_vec(), t),
        None => (spec.sizes.clone(), spec.trials),
    };
    if let Some(&n) = sizes.iter().find(|&&n| n == 0 || n > pool.len()) {
        return Err(format!(
            "training size {n}: must be between 1 and the pool's {} measured poses",
            pool.len()
        ));
    }
    let (base, _) = evaluate(&sc.robot, start, test);
    let baseline = base.mean * 1e3;
    let baseline_pass = match (spec.baseline_within, spec.baseline_paper_mm) {
        (Some(f), Some(p)) => (baseline - p).abs() <= f * p,
        _ => true,
    };
    let opts = options(&spec.calibrate);
    let total = sizes.len() * trials;
    let done = std::sync::atomic::AtomicUsize::new(0);
    let mut rows = Vec::new();
    for &n in &sizes {
        let errs: Vec<Result<f64, String>> = (0..trials)
            .into_par_iter()
            .map(|t| {
                let mut r = rng::stream(sc.file.seed, &format!("sweep:{n}"), t as u64);
                let mut idx: Vec<usize> = (0..pool.len()).collect();
                // A partial Fisher-Yates shuffle: the first n are the draw.
                for i in 0..n {
                    let j = rand::RngExt::random_range(&mut r, i..idx.len());
                    idx.swap(i, j);
                }
                let train: Vec<Observation> = idx[..n].iter().map(|&i| pool[i].clone()).collect();
                let cal = calibrate(&sc.robot, start, start_name, &train, &opts, None)
                    .map_err(|e| format!("size {n}, draw {t}: {e}"))?;
                let (st, _) = evaluate(&sc.robot, &cal.params.values, test);
                let k = done.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1;
                progress("sweep", k, total);
                Ok(st.mean * 1e3)
            })
            .collect();
        let errs: Vec<f64> = errs.into_iter().collect::<Result<_, _>>()?;
        let m = errs.iter().sum::<f64>() / errs.len() as f64;
        let sd = if errs.len() > 1 {
            (errs.iter().map(|e| (e - m).powi(2)).sum::<f64>() / (errs.len() - 1) as f64).sqrt()
        } else {
            0.0
        };
        // The paper's value for this size, when the size is one of the file's.
        let paper = spec
            .sizes
            .iter()
            .position(|&s| s == n)
            .and_then(|i| spec.paper_mm.get(i).copied());
        rows.push(SweepRow {
            train_size: n,
            trials,
            mean_error_mm: m,
            std_mm: sd,
            min_mm: errs.iter().copied().fold(f64::INFINITY, f64::min),
            max_mm: errs.iter().copied().fold(0.0, f64::max),
            paper_mean_error_mm: paper,
            pass: !spec.expect_at_most_paper || paper.is_none_or(|p| m <= p),
        });
    }
    Ok(SweepReport {
        baseline_mean_error_mm: baseline,
        baseline_paper_mm: spec.baseline_paper_mm,
        baseline_pass,
        pool: spec.calibrate.train.clone(),
        test: spec.test.clone(),
        rows,
    })
}
