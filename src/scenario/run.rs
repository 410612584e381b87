//! Running a scenario on one world seed, in the order a robot lives it: datasets are captured
//! (poses chosen and the neck aimed with what the robot believes, depth maps rendered, the
//! BallFinder run on each, seeded the same way) as soon as what they are aimed with exists, and
//! experiments calibrate and evaluate in file order. A dataset aimed with an experiment's result is
//! captured right after that experiment, as the paper's DS2 was captured days after Exp. 1.
//!
//! Nothing the robot does here reads the truth: the truth only moves the simulated robot and
//! renders what its eyes see. The evaluation beside each row (the floor, the workspace error) and
//! [`super::metrics`] read it, labelled as such.
//!
//! Data flows one way: scenario -> world -> depth maps -> detections -> observations -> calibration
//! -> evaluation -> [`SeedReport`].

#[cfg(feature = "fault-injection")]
use super::faults::Faults;
use super::metrics;
pub use super::record::{
    DetectionSummary, Evaluated, ExperimentOutcome, FloorRatio, RowResult, SeedReport, SweepReport,
    SweepRow, SweepVariantReport,
};
use super::{
    AimWith, CalibrateSpec, Evaluate, Measurement, Scenario, ScenarioError, SimDataset, StartSpec,
};
use crate::base::rng;
use crate::calib::{
    calibrate, evaluate, CalibOptions, Calibration, Loss, Observation, PriorSpec, Selection, Start,
};
use crate::detect::{measure_frame, FinderConfig, Unmeasured};
use crate::robot::{Params, Robot};
use crate::sim::{SimPose, World};
use rayon::prelude::*;
use std::collections::BTreeMap;

/// What a run captured and measured, kept for reports and pictures.
#[derive(Default)]
pub struct RunData {
    /// The captured datasets (frames with depth maps).
    pub datasets: BTreeMap<String, SimDataset>,
    /// The measured observations per dataset (poses the BallFinder could not measure left out).
    pub observations: BTreeMap<String, Vec<Observation>>,
    /// What each dataset was aimed and seeded with.
    pub aimed_with: BTreeMap<String, Params>,
    /// Each dataset's held-out workspace poses (a split shares its parent's).
    pub workspace: BTreeMap<String, std::sync::Arc<Vec<SimPose>>>,
}

/// How to run.
pub struct RunOptions<'a> {
    /// Defects seeded on purpose (none in normal runs; only with the `fault-injection` feature).
    #[cfg(feature = "fault-injection")]
    pub faults: &'a Faults,
    /// `progress(stage, done, total)` for long stages.
    pub progress: &'a (dyn Fn(&str, usize, usize) + Sync),
    /// The sweep's training-set sizes and draws per size instead of the file's.
    pub sweep: Option<(&'a [usize], usize)>,
    /// Every calibration's measurement weighting instead of the default (to compare weightings).
    pub weighting: Option<crate::calib::Weighting>,
}

impl RunOptions<'_> {
    /// No progress, the defaults (and no faults).
    pub fn quiet() -> RunOptions<'static> {
        #[cfg(feature = "fault-injection")]
        static NONE: std::sync::OnceLock<Faults> = std::sync::OnceLock::new();
        RunOptions {
            #[cfg(feature = "fault-injection")]
            faults: NONE.get_or_init(Faults::default),
            progress: &|_, _, _| {},
            sweep: None,
            weighting: None,
        }
    }
}

/// Measures every frame of a dataset: the BallFinder on each depth map, seeded where
/// `seed_params` (what the robot believed) predicts the ball; for `measurement: points`, the true
/// centre plus the world's point noise. A frame without its depth map is an error. On a robot with
/// several arms, each frame measures the ball the robot looked at and every other arm's ball that
/// `seed_params` puts in view (the same range and margins the poses were chosen with), each an
/// observation `POSE:ARM`.
pub fn measure(
    sc: &Scenario,
    data: &SimDataset,
    seed_params: &Params,
    finder: &FinderConfig,
) -> Result<(Vec<Observation>, DetectionSummary), ScenarioError> {
    let robot = &sc.robot;
    let invalid = |m: String| ScenarioError::Invalid {
        path: sc.path.display().to_string(),
        field: format!("datasets.{}", data.name),
        message: m,
    };
    let stereo = robot.stereo.ok_or_else(|| {
        invalid(format!(
            "the robot file has no `stereo` section; {}",
            crate::robot::ADD_STEREO
        ))
    })?;
    let n_arms = robot.rig.n_arms();
    let pose_opts = sc.file.world.poses.options();
    type Measured = Result<Vec<Result<Observation, Unmeasured>>, String>;
    let results: Vec<Measured> =
        data.frames
            .par_iter()
            .enumerate()
            .map(|(i, f)| {
                let p = &f.pose;
                // The balls to measure: the one looked at, then the others the model puts in view.
                let arms: Vec<usize> = std::iter::once(p.target)
                    .chain((0..n_arms).filter(|&a| {
                        a != p.target
                            && crate::sim::poses::rejection_of(
                                robot,
                                &stereo,
                                seed_params,
                                a,
                                &p.arms[a].reading,
                                &p.reading_head,
                                &pose_opts,
                            )
                            .is_none()
                    }))
                    .collect();
                let mut out = Vec::new();
                for arm in arms {
                    let a = &p.arms[arm];
                    let mut obs = Observation {
                        rotation: None,
                        id: robot.rig.observation_id(&p.id, arm),
                        arm,
                        radius: None,
                        q_arm: a.reading.clone(),
                        q_head: p.reading_head.clone(),
                        measured: nalgebra::Vector3::repeat(f64::NAN),
                        covariance: None,
                    };
                    match sc.file.measurement {
                        Measurement::Depth => {
                            let map = f.depth.as_ref().ok_or_else(|| {
                                format!("frame {} has no depth map to measure", p.id)
                            })?;
                            let (k, r) = (&stereo.intrinsics, robot.fixture_radii[arm]);
                            let prediction = robot
                                .rig
                                .fixture_in_eye_of(seed_params, arm, &a.reading, &p.reading_head)
                                .map_err(|e| e.to_string());
                            out.push(measure_frame(map, k, r, prediction, finder).map(|found| {
                                obs.measured = found.center;
                                obs.covariance = found.covariance;
                                obs.radius = found.radius;
                                obs
                            }));
                        }
                        Measurement::Points => {
                            let noise = sc.point_noise();
                            // Arm 0's stream is the one-arm robot's; further arms have their own.
                            let stream = if arm == 0 {
                                format!("{}/points", data.name)
                            } else {
                                format!("{}/points/{arm}", data.name)
                            };
                            let mut rr = rng::stream(sc.seed, &stream, i as u64);
                            // The point alone, as a tracker's log holds it: the covariance the
                            // noise was drawn from is the world's own law at the true point, which
                            // nothing that calibrates or plans may read (evidence rule 1).
                            let (m, _) = noise.sample(&a.fixture_eye, &mut rr);
                            obs.measured = m;
                            out.push(Ok(obs));
                        }
                    }
                }
                Ok(out)
            })
            .collect();
    let mut summary = DetectionSummary::default();
    let mut obs = Vec::new();
    for r in results {
        for one in r.map_err(invalid)? {
            summary.frames += 1;
            match one {
                Ok(o) => obs.push(o),
                Err(reason) => *summary.not_found.entry(reason.cause()).or_default() += 1,
            }
        }
    }
    summary.found = obs.len();
    Ok((obs, summary))
}

/// Calibration options of a scenario's `calibrate` step.
pub fn options(spec: &CalibrateSpec) -> CalibOptions {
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
    if !spec.reject_outliers {
        opts.outlier_k = None;
    }
    opts.use_radius = spec.use_radius;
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

/// The robot and options a `calibrate` step runs with: the scenario's robot and [`options`] (with
/// the run's weighting instead of the default, if given).
fn calibration_setup(
    sc: &Scenario,
    spec: &CalibrateSpec,
    run: &RunOptions,
) -> (Robot, CalibOptions) {
    #[cfg_attr(not(feature = "fault-injection"), allow(unused_mut))]
    let mut robot = sc.robot.clone();
    let mut opts = options(spec);
    if let Some(w) = run.weighting {
        opts.weighting = w;
    }
    #[cfg(feature = "fault-injection")]
    run.faults.calibration(&mut robot, &mut opts);
    (robot, opts)
}

/// The start of an experiment or sweep: a set of the robot file, or an earlier experiment's
/// parameters. Returns them and their name.
pub fn start_of(
    sc: &Scenario,
    s: &StartSpec,
    done: &BTreeMap<String, ExperimentOutcome>,
) -> Result<(Params, String), String> {
    match (&s.set, &s.result_of) {
        (Some(set), None) => sc
            .robot
            .params(Some(set))
            .map(|p| (p.clone(), set.clone()))
            .map_err(|e| e.to_string()),
        (None, Some(exp)) => done
            .get(exp)
            .map(|o| (o.params().clone(), format!("result of {exp}")))
            .ok_or_else(|| format!("`result_of: {exp}`: no earlier experiment of that name")),
        _ => Err("give exactly one of `set` and `result_of`".into()),
    }
}

/// The run in progress: what has been captured, and what the experiments gave.
struct Timeline<'a> {
    sc: &'a Scenario,
    world: World<'a>,
    finder: FinderConfig,
    opts: &'a RunOptions<'a>,
    data: RunData,
    detection: BTreeMap<String, DetectionSummary>,
    experiments: BTreeMap<String, ExperimentOutcome>,
}

impl Timeline<'_> {
    fn invalid(&self, field: String, message: String) -> ScenarioError {
        ScenarioError::Invalid {
            path: self.sc.path.display().to_string(),
            field,
            message,
        }
    }

    /// Captures and measures every dataset (and its split parts) whose aim exists now.
    fn capture_ready(&mut self) -> Result<(), ScenarioError> {
        let sc = self.sc;
        let render = sc.file.measurement == Measurement::Depth;
        for spec in &sc.file.datasets {
            if self.data.datasets.contains_key(&spec.name) {
                continue;
            }
            let aim = match &spec.aim_with {
                AimWith::Set(s) => sc
                    .robot
                    .params(Some(s))
                    .map_err(|e| self.invalid(format!("datasets.{}", spec.name), e.to_string()))?
                    .clone(),
                AimWith::Result { result_of } => match self.experiments.get(result_of) {
                    Some(o) => o.params().clone(),
                    None => continue,
                },
            };
            let progress = self.opts.progress;
            let name = spec.name.clone();
            let ds = sc.capture(&self.world, spec, &aim, render, &move |i, t| {
                progress(&name, i, t)
            })?;
            let workspace = std::sync::Arc::new(sc.workspace_poses(&self.world, spec, &aim)?);
            let mut parts = vec![ds];
            for split in sc.file.splits.iter().filter(|s| s.of == spec.name) {
                let more = sc.split(split, &parts[0]);
                parts.extend(more);
            }
            // Each part measured with the scenario's finder, and again with any other the
            // scenario asks for.
            let mut measured = Vec::new();
            for part in parts {
                for m in sc.file.remeasure.iter().filter(|m| m.of == part.name) {
                    let mut again = part.clone();
                    again.name = m.name.clone();
                    measured.push((again, m.finder.clone()));
                }
                measured.push((part, self.finder.clone()));
            }
            for (part, finder) in measured {
                #[cfg(feature = "fault-injection")]
                let (obs, mut summary) = {
                    let told = self.opts.faults.measured_with(sc);
                    let (mut obs, s) = measure(told.as_ref().unwrap_or(sc), &part, &aim, &finder)?;
                    self.opts.faults.report(&mut obs);
                    (obs, s)
                };
                #[cfg(not(feature = "fault-injection"))]
                let (obs, mut summary) = measure(sc, &part, &aim, &finder)?;
                if sc.file.measurement == Measurement::Depth {
                    summary.errors = metrics::finder_errors(sc, &part, &obs);
                }
                let n = part.name.clone();
                self.data.observations.insert(n.clone(), obs);
                // Points are not found by a finder: there is nothing to report of one.
                if sc.file.measurement == Measurement::Depth {
                    self.detection.insert(n.clone(), summary);
                }
                self.data.aimed_with.insert(n.clone(), aim.clone());
                self.data.workspace.insert(n.clone(), workspace.clone());
                self.data.datasets.insert(n, part);
            }
        }
        Ok(())
    }

    fn dataset(&self, field: String, name: &str) -> Result<&[Observation], ScenarioError> {
        self.data
            .observations
            .get(name)
            .map(Vec::as_slice)
            .ok_or_else(|| {
                self.invalid(
                    field,
                    format!("dataset `{name}` is not captured yet at this point of the timeline"),
                )
            })
    }

    fn run_experiment(&mut self, ei: usize) -> Result<Vec<RowResult>, ScenarioError> {
        let sc = self.sc;
        let e = &sc.file.experiments[ei];
        let (start, start_name) = start_of(sc, &e.start, &self.experiments)
            .map_err(|m| self.invalid(format!("experiments[{ei}].start"), m))?;
        let cal = self.calibrate_experiment(ei, &start, &start_name)?;
        let nees = match (&cal, &e.calibrate) {
            (Some(cal), Some(c)) => {
                let day = &self.data.datasets[&c.train].day;
                metrics::nees(sc, &sc.days[day], cal, &self.data.observations[&c.train])
            }
            _ => None,
        };
        let mut rows = Vec::new();
        for (j, row) in e.rows.iter().enumerate() {
            let field = format!("experiments[{ei}].rows[{j}].test");
            let test = self.dataset(field, &row.test)?;
            // A row of one arm: that arm's balls and the held-out poses that looked at it.
            let arm = row.arm.as_deref().and_then(|a| sc.robot.rig.arm_index(a));
            let kept_test: Vec<Observation>;
            let test = match arm {
                Some(a) => {
                    kept_test = test.iter().filter(|o| o.arm == a).cloned().collect();
                    &kept_test[..]
                }
                None => test,
            };
            let kept_ws: Vec<SimPose>;
            let ws = &self.data.workspace[&row.test];
            let ws = match arm {
                Some(a) => {
                    kept_ws = ws.iter().filter(|p| p.target == a).cloned().collect();
                    &kept_ws[..]
                }
                None => &ws[..],
            };
            let ds = &self.data.datasets[&row.test];
            let truth = &sc.days[&ds.day];
            let (params, evaluated) = match row.evaluate {
                Evaluate::Start => (
                    &start,
                    Evaluated::Start {
                        start: start_name.clone(),
                    },
                ),
                Evaluate::Truth => (truth, Evaluated::Truth),
                Evaluate::Result => {
                    let (Some(cal), Some(spec)) = (&cal, &e.calibrate) else {
                        return Err(self.invalid(
                            format!("experiments[{ei}].rows[{j}]"),
                            "a `result` row needs a `calibrate` step".into(),
                        ));
                    };
                    (
                        &cal.params.values,
                        Evaluated::Result {
                            mode: spec.mode.as_str().to_string(),
                            train: spec.train.clone(),
                        },
                    )
                }
            };
            let (stats, _) = evaluate(&sc.robot, params, test);
            let (floor, _) = evaluate(&sc.robot, truth, test);
            let floor_ratio = match (&cal, row.evaluate) {
                (Some(cal), Evaluate::Result)
                    if row.expect.contains(&super::Expect::FloorBound) =>
                {
                    metrics::floor_ratio(sc, cal, params, truth, test)
                }
                _ => None,
            };
            rows.push(RowResult {
                experiment: e.name.clone(),
                label: row.label.clone().unwrap_or_else(|| match &evaluated {
                    Evaluated::Start { start } => start.clone(),
                    Evaluated::Result { mode, .. } => mode.clone(),
                    Evaluated::Truth => "truth".into(),
                }),
                evaluated,
                test: row.test.clone(),
                poses: stats.n,
                mean_error_mm: stats.mean * 1e3,
                floor_mm: floor.mean * 1e3,
                workspace_mm: metrics::workspace_error(&sc.robot, params, ws) * 1e3,
                workspace_floor_mm: metrics::workspace_error(&sc.robot, truth, ws) * 1e3,
                workspace_body_mm: metrics::workspace_body_error(&sc.robot, params, truth, ws)
                    * 1e3,
                length_error_mm: metrics::length_error(&sc.robot, params, truth) * 1e3,
                stereo_baseline_error: result_of(&cal, row.evaluate)
                    .and_then(stereo_baseline_error),
                arm: row.arm.clone(),
                head_sd_deg: result_of(&cal, row.evaluate).and_then(head_sd_deg),
                floor_ratio,
                model_error_mm: match row.evaluate {
                    Evaluate::Result => cal
                        .as_ref()
                        .and_then(|c| c.model_error_sigma_m)
                        .map(|m| m * 1e3),
                    _ => None,
                },
                paper_mm: row.paper_mm,
            });
        }
        self.experiments.insert(
            e.name.clone(),
            ExperimentOutcome {
                start_name,
                start,
                calibration: cal,
                nees,
            },
        );
        Ok(rows)
    }

    /// Experiment `ei`'s calibration from `start` (None: it calibrates nothing), on its training
    /// set's poses of the arms it names.
    fn calibrate_experiment(
        &self,
        ei: usize,
        start: &Params,
        start_name: &str,
    ) -> Result<Option<Calibration>, ScenarioError> {
        let sc = self.sc;
        let e = &sc.file.experiments[ei];
        Ok(match &e.calibrate {
            Some(c) => {
                let train = self.dataset(format!("experiments[{ei}].calibrate.train"), &c.train)?;
                let arms: Vec<usize> = c
                    .arms
                    .iter()
                    .filter_map(|a| sc.robot.rig.arm_index(a))
                    .collect();
                let kept: Vec<Observation>;
                let train = if arms.is_empty() {
                    train
                } else {
                    kept = train
                        .iter()
                        .filter(|o| arms.contains(&o.arm))
                        .cloned()
                        .collect();
                    &kept
                };
                let (robot, o) = calibration_setup(sc, c, self.opts);
                let cal =
                    calibrate(&robot, Start::new(start, start_name), train, &o).map_err(|err| {
                        self.invalid(
                            format!("experiments[{ei}].calibrate"),
                            format!("calibration on {} failed: {err}", c.train),
                        )
                    })?;
                Some(cal)
            }
            None => None,
        })
    }
}

/// A row's calibration where it evaluates the result.
fn result_of(cal: &Option<Calibration>, evaluate: Evaluate) -> Option<&Calibration> {
    match evaluate {
        Evaluate::Result => cal.as_ref(),
        _ => None,
    }
}

/// The stereo baseline's error as the calibration estimated it, where it was free.
fn stereo_baseline_error(c: &Calibration) -> Option<f64> {
    c.free
        .iter()
        .find(|f| f.name == "stereo.baseline_error")
        .map(|f| f.value)
}

/// The mean standard deviation the calibration gives the head's free angles, deg (None: none
/// free).
fn head_sd_deg(c: &Calibration) -> Option<f64> {
    let sd: Vec<f64> = c
        .free
        .iter()
        .filter(|f| f.name.starts_with("head.theta") || f.name.starts_with("head.alpha"))
        .map(|f| f.std.to_degrees())
        .collect();
    (!sd.is_empty()).then(|| sd.iter().sum::<f64>() / sd.len() as f64)
}

/// Runs a scenario on its seed (`sc.seed`).
pub fn run(sc: &Scenario, opts: &RunOptions) -> Result<SeedReport, ScenarioError> {
    run_keeping_data(sc, opts).map(|(r, _)| r)
}

/// [`run`], also returning what was captured and measured.
pub fn run_keeping_data(
    sc: &Scenario,
    opts: &RunOptions,
) -> Result<(SeedReport, RunData), ScenarioError> {
    let t0 = std::time::Instant::now();
    let mut tl = Timeline {
        sc,
        world: sc.world()?,
        finder: sc.finder(),
        opts,
        data: RunData::default(),
        detection: BTreeMap::new(),
        experiments: BTreeMap::new(),
    };
    let mut rows = Vec::new();
    for ei in 0..sc.file.experiments.len() {
        tl.capture_ready()?;
        rows.extend(tl.run_experiment(ei)?);
    }
    #[cfg(feature = "fault-injection")]
    opts.faults.rows(&mut rows);
    tl.capture_ready()?;
    let sweep = match &sc.file.sweep {
        Some(spec) => {
            let (start, start_name) = start_of(sc, &spec.start, &tl.experiments)
                .map_err(|m| tl.invalid("sweep.start".into(), m))?;
            Some(
                run_sweep(sc, spec, &start, &start_name, &tl.data, opts.sweep, opts)
                    .map_err(|m| tl.invalid("sweep".into(), m))?,
            )
        }
        None => None,
    };
    let report = SeedReport {
        seed: sc.seed,
        rows,
        detection: tl.detection,
        experiments: tl.experiments,
        sweep,
        wall_time_s: t0.elapsed().as_secs_f64(),
    };
    Ok((report, tl.data))
}

/// Runs a sweep: for every size, `trials` random training sets drawn from the pool (without
/// replacement within a draw; each draw its own seeded stream), each calibrated from `start` and
/// evaluated on the test set and its held-out workspace poses; then the same draws for each of
/// the sweep's variants (other calibration settings). `overrides` replaces the file's sizes and
/// trials.
pub fn run_sweep(
    sc: &Scenario,
    spec: &super::SweepSpec,
    start: &Params,
    start_name: &str,
    data: &RunData,
    overrides: Option<(&[usize], usize)>,
    opts: &RunOptions,
) -> Result<SweepReport, String> {
    let missing = |n: &str| format!("dataset `{n}` is not captured");
    let pool = data
        .observations
        .get(&spec.calibrate.train)
        .ok_or_else(|| missing(&spec.calibrate.train))?;
    let test = data
        .observations
        .get(&spec.test)
        .ok_or_else(|| missing(&spec.test))?;
    let ws = &data.workspace[&spec.test];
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
    let (robot, copts) = calibration_setup(sc, &spec.calibrate, opts);
    let draws = SweepDraws {
        sc,
        spec,
        robot: &robot,
        start,
        start_name,
        pool,
        test,
        workspace: ws,
        sizes: &sizes,
        opts,
    };
    let total = sizes.len()
        * (trials
            + spec
                .variants
                .iter()
                .map(|v| {
                    if v.planned.is_some() {
                        0
                    } else {
                        v.trials.unwrap_or(trials)
                    }
                })
                .sum::<usize>());
    let done = std::sync::atomic::AtomicUsize::new(0);
    let rows = draws.rows(&copts, trials, &done, total)?;
    let mut variants = Vec::new();
    for v in &spec.variants {
        let mut o = copts.clone();
        if let Some(k) = v.prior_scale {
            if let Some(p) = &mut o.prior {
                p.length_sigma *= k;
                p.angle_sigma *= k;
                p.mount_length_sigma = p.mount_length_sigma.map(|s| s * k);
                p.mount_angle_sigma = p.mount_angle_sigma.map(|s| s * k);
            }
        }
        if v.no_prior {
            o.prior = None;
            o.unidentifiable = crate::calib::Unidentifiable::Keep;
        }
        if let Some(solver) = v.solver {
            o.solver.solver = solver;
        }
        if let (Some(mode), Selection::Mode { mode: m, .. }) = (v.mode, &mut o.selection) {
            *m = mode;
        }
        let rows = match &v.planned {
            Some(c) => {
                let criterion = crate::plan::Criterion::parse(c).ok_or_else(|| {
                    format!(
                        "sweep variant `{}`: planned `{c}`: use d, a, e, o1 or o4",
                        v.name
                    )
                })?;
                let frames = &data
                    .datasets
                    .get(&spec.calibrate.train)
                    .ok_or_else(|| missing(&spec.calibrate.train))?
                    .frames;
                let m = planner_model(&draws, v, &o, data)?;
                draws.planned_rows(&o, criterion, m, frames)?
            }
            None => draws.rows(&o, v.trials.unwrap_or(trials), &done, total)?,
        };
        variants.push(SweepVariantReport {
            name: v.name.clone(),
            rows,
        });
    }
    Ok(SweepReport {
        baseline_mean_error_mm: base.mean * 1e3,
        baseline_workspace_mm: metrics::workspace_error(&sc.robot, start, ws) * 1e3,
        baseline_paper_mm: spec.baseline_paper_mm,
        pool: spec.calibrate.train.clone(),
        test: spec.test.clone(),
        rows,
        variants,
        title: spec.title.clone(),
        curve: format!("{} calibration", spec.calibrate.mode.as_str()),
        asymptote_within: spec.asymptote_within,
    })
}

/// The measurement model a planned variant's planner assumes: the stereo sphere-fit model, or,
/// with `planned_noise_from`, the model fitted to that dataset (its measurements' covariances, or
/// without any its calibration's residuals) with the model error of its calibration by `copts`
/// from the sweep's start; `planned_model_sigma_mm` sets the model error over either.
fn planner_model(
    draws: &SweepDraws,
    v: &super::SweepVariant,
    copts: &CalibOptions,
    data: &RunData,
) -> Result<crate::plan::MeasurementModel, String> {
    let robust = v
        .planned_robust
        .unwrap_or(crate::plan::DEFAULT_ROBUST_FACTOR);
    let mut m = match &v.planned_noise_from {
        None => crate::plan::MeasurementModel {
            robust_factor: robust,
            ..Default::default()
        },
        Some(name) => {
            let why = |e: String| {
                format!(
                    "sweep variant `{}`: planned_noise_from `{name}`: {e}",
                    v.name
                )
            };
            let earlier = data
                .observations
                .get(name)
                .ok_or_else(|| why("the dataset is not captured".into()))?;
            let cal = calibrate(
                draws.robot,
                Start::new(draws.start, draws.start_name),
                earlier,
                copts,
            )
            .map_err(|e| why(e.to_string()))?;
            let session = crate::plan::SessionFit {
                params: &cal.params.values,
                model_error_m: cal.model_error_sigma_m,
                effective_parameters: cal.effective_parameters,
            };
            crate::plan::MeasurementModel::from_session(draws.robot, earlier, Some(session), robust)
                .map_err(why)?
        }
    };
    if let Some(mm) = v.planned_model_sigma_mm {
        m.model_sigma_m = mm / 1000.0;
    }
    Ok(m)
}

/// What the draws of a sweep share.
struct SweepDraws<'a> {
    sc: &'a Scenario,
    spec: &'a super::SweepSpec,
    robot: &'a Robot,
    start: &'a Params,
    start_name: &'a str,
    pool: &'a [Observation],
    test: &'a [Observation],
    workspace: &'a [SimPose],
    sizes: &'a [usize],
    opts: &'a RunOptions<'a>,
}

impl SweepDraws<'_> {
    /// Calibrates from `train` with `copts`; the held-out mean error and the workspace error, mm.
    fn judge(&self, train: &[Observation], copts: &CalibOptions) -> Result<(f64, f64), String> {
        let cal = calibrate(
            self.robot,
            Start::new(self.start, self.start_name),
            train,
            copts,
        )
        .map_err(|e| e.to_string())?;
        let (st, _) = evaluate(&self.sc.robot, &cal.params.values, self.test);
        let w = metrics::workspace_error(&self.sc.robot, &cal.params.values, self.workspace);
        Ok((st.mean * 1e3, w * 1e3))
    }

    /// The paper's value for size `n`, when the size is one of the file's.
    fn paper_at(&self, n: usize) -> Option<f64> {
        self.spec
            .sizes
            .iter()
            .position(|&s| s == n)
            .and_then(|i| self.spec.paper_mm.get(i).copied())
    }

    /// Per size, the training set the planner chooses from the pool's commanded poses (`frames`:
    /// every pose the robot was commanded to, measured or not) by the start model, calibrated with
    /// `copts`: one draw per size, as the plan is deterministic.
    fn planned_rows(
        &self,
        copts: &CalibOptions,
        criterion: crate::plan::Criterion,
        measurement: crate::plan::MeasurementModel,
        frames: &[std::sync::Arc<crate::sim::SimFrame>],
    ) -> Result<Vec<SweepRow>, String> {
        let sc = self.sc;
        let cands: Vec<crate::plan::Candidate> = frames
            .iter()
            .map(|f| crate::plan::Candidate {
                q_arm: f.pose.reading_arm().to_vec(),
                q_head: f.pose.reading_head.clone(),
            })
            .collect();
        // One plan of the largest size: the greedy choice of n poses is its first n.
        let largest = self
            .sizes
            .iter()
            .copied()
            .max()
            .unwrap_or(0)
            .min(cands.len());
        let opts = crate::plan::PlanOptions {
            selection: copts.selection.clone(),
            poses: largest,
            criterion,
            measurement,
            seed: sc.seed,
            prior: copts.prior,
        };
        let p = crate::plan::plan(self.robot, self.start, &cands, &opts)
            .map_err(|e| format!("planned size {largest}: {e}"))?;
        let rows: Vec<Result<SweepRow, String>> = self
            .sizes
            .par_iter()
            .map(|&n| {
                let ids: Vec<&str> = p.picked[..n.min(p.picked.len())]
                    .iter()
                    .map(|&i| frames[i].pose.id.as_str())
                    .collect();
                let train: Vec<Observation> = self
                    .pool
                    .iter()
                    .filter(|o| ids.contains(&o.id.as_str()))
                    .cloned()
                    .collect();
                let (mean_mm, w_mm) = self
                    .judge(&train, copts)
                    .map_err(|e| format!("planned size {n}: {e}"))?;
                Ok(SweepRow {
                    train_size: n,
                    trials: 1,
                    mean_error_mm: mean_mm,
                    std_mm: 0.0,
                    min_mm: mean_mm,
                    max_mm: mean_mm,
                    workspace_mm: w_mm,
                    paper_mm: self.paper_at(n),
                })
            })
            .collect();
        rows.into_iter().collect()
    }

    /// Per size, `trials` draws calibrated with `copts` (draw `t` of size `n` is the same training
    /// set for every setting).
    fn rows(
        &self,
        copts: &CalibOptions,
        trials: usize,
        done: &std::sync::atomic::AtomicUsize,
        total: usize,
    ) -> Result<Vec<SweepRow>, String> {
        let sc = self.sc;
        let pool = self.pool;
        let mut rows = Vec::new();
        for &n in self.sizes {
            let draws: Vec<Result<(f64, f64), String>> = (0..trials)
                .into_par_iter()
                .map(|t| {
                    let mut r = rng::stream(sc.seed, &format!("sweep:{n}"), t as u64);
                    let mut idx: Vec<usize> = (0..pool.len()).collect();
                    // A partial Fisher-Yates shuffle: the first n are the draw.
                    for i in 0..n {
                        let j = rand::RngExt::random_range(&mut r, i..idx.len());
                        idx.swap(i, j);
                    }
                    let train: Vec<Observation> =
                        idx[..n].iter().map(|&i| pool[i].clone()).collect();
                    let judged = self
                        .judge(&train, copts)
                        .map_err(|e| format!("size {n}, draw {t}: {e}"))?;
                    let k = done.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1;
                    (self.opts.progress)("sweep", k, total);
                    Ok(judged)
                })
                .collect();
            let draws: Vec<(f64, f64)> = draws.into_iter().collect::<Result<_, _>>()?;
            let errs: Vec<f64> = draws.iter().map(|d| d.0).collect();
            let m = errs.iter().sum::<f64>() / errs.len() as f64;
            let sd = if errs.len() > 1 {
                (errs.iter().map(|e| (e - m).powi(2)).sum::<f64>() / (errs.len() - 1) as f64).sqrt()
            } else {
                0.0
            };
            let paper = self.paper_at(n);
            rows.push(SweepRow {
                train_size: n,
                trials,
                mean_error_mm: m,
                std_mm: sd,
                min_mm: errs.iter().copied().fold(f64::INFINITY, f64::min),
                max_mm: errs.iter().copied().fold(0.0, f64::max),
                workspace_mm: draws.iter().map(|d| d.1).sum::<f64>() / draws.len() as f64,
                paper_mm: paper,
            });
        }
        Ok(rows)
    }
}
