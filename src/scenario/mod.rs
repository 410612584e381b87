//! Scenarios: a robot, its truth and days, the world, the datasets it logs, and the experiments
//! that reproduce the paper's tables. [`Scenario::load`] reads and checks a file (every reference
//! resolved, every value in range, errors naming the field); the runner and reports build on it.

pub mod baseline;
pub mod expect;
pub mod export;
#[cfg(feature = "fault-injection")]
pub mod faults;
pub mod file;
pub mod fit;
pub mod key;
pub mod metrics;
pub mod record;
pub mod recorded;
pub mod run;
pub mod shard;
pub mod stats;
pub mod suite;
pub mod summary;
pub mod verdict;

pub use file::*;

use crate::base::rng;
use crate::robot::{DhField, ParamRole, Params, Robot};
use crate::sim::truth::{perturb, PerturbScope, Perturbation};
use crate::sim::{SimFrame, World};
use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// A scenario that cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum ScenarioError {
    /// The file cannot be read or parsed.
    #[error("{0}")]
    Io(#[from] crate::io::IoError),
    /// The robot file is unusable.
    #[error("{path}: robot: {source}")]
    Robot {
        /// The scenario file.
        path: String,
        /// The robot file's error.
        source: crate::robot::RobotFileError,
    },
    /// A value or reference is invalid.
    #[error("{path}: field `{field}`: {message}")]
    Invalid {
        /// The scenario file.
        path: String,
        /// The field.
        field: String,
        /// What is wrong and how to fix it.
        message: String,
    },
    /// The simulation failed.
    #[error("{path}: {source}")]
    Sim {
        /// The scenario file.
        path: String,
        /// The world's error.
        source: crate::sim::SimError,
    },
}

/// A loaded, checked scenario.
#[derive(Clone, Debug)]
pub struct Scenario {
    /// The file as written.
    pub file: ScenarioFile,
    /// Where it was read from.
    pub path: PathBuf,
    /// The robot.
    pub robot: Robot,
    /// The base truth (before the days' offsets).
    pub base_truth: Params,
    /// Each day's truth.
    pub days: BTreeMap<String, Params>,
    /// The world seed this scenario is resolved for (one draw of the world).
    pub seed: u64,
    /// The seeds the file runs on by default (`seeds`, or the one `seed`).
    pub seeds: Vec<u64>,
}

/// Simulated data of a dataset: its frames (shared with the datasets split from it).
#[derive(Clone, Debug)]
pub struct SimDataset {
    /// The dataset's name.
    pub name: String,
    /// The day's truth it was logged with.
    pub day: String,
    /// What the robot believed when it chose the poses and aimed its neck.
    pub aim_with: AimWith,
    /// The frames.
    pub frames: Vec<Arc<SimFrame>>,
}

impl Scenario {
    /// Reads and checks a scenario file.
    pub fn load(path: &Path) -> Result<Scenario, ScenarioError> {
        if file::is_recorded(path) {
            return Err(Scenario::invalid(
                path,
                "kind",
                "a suite of recorded sessions, not a simulated world: run it with `handeye suite FILE`",
            ));
        }
        let file: ScenarioFile = crate::io::read_json(path)?;
        Scenario::resolve(file, path)
    }

    fn invalid(path: &Path, field: impl Into<String>, message: impl Into<String>) -> ScenarioError {
        ScenarioError::Invalid {
            path: path.display().to_string(),
            field: field.into(),
            message: message.into(),
        }
    }

    /// Checks a parsed file (`path` locates the robot file and names errors), resolved for the
    /// first of its seeds.
    pub fn resolve(file: ScenarioFile, path: &Path) -> Result<Scenario, ScenarioError> {
        let dir = path.parent().unwrap_or(Path::new("."));
        let robot_path = dir.join(&file.robot);
        let robot = Robot::load(&robot_path).map_err(|source| ScenarioError::Robot {
            path: path.display().to_string(),
            source,
        })?;
        let seeds = match (&file.seed, &file.seeds) {
            (Some(_), Some(_)) => {
                return Err(Scenario::invalid(
                    path,
                    "seeds",
                    "give `seed` (one world) or `seeds` (several), not both",
                ))
            }
            (Some(s), None) => vec![*s],
            (None, Some(spec)) if spec.count == 0 => {
                return Err(Scenario::invalid(path, "seeds.count", "must be at least 1"))
            }
            (None, Some(spec)) => spec.list(),
            (None, None) => vec![1],
        };
        Scenario::resolve_for(file, path, robot, seeds[0], seeds)
    }

    /// The same scenario on another world seed (another draw of the truth perturbations, poses
    /// and noise). The file was checked once, at load; only the seed's draws are made here (the
    /// truth and each day's; the poses and noise are drawn when the world runs).
    pub fn for_seed(&self, seed: u64) -> Result<Scenario, ScenarioError> {
        let (base_truth, days) = Scenario::draw_truth(&self.file, &self.path, &self.robot, seed)?;
        Ok(Scenario {
            base_truth,
            days,
            seed,
            ..self.clone()
        })
    }

    /// The seed's draw of the truth: the base truth (the file's set, perturbed as `truth` says)
    /// and each day's (its joint offsets from a set, or drawn). Checks the values it reads.
    fn draw_truth(
        file: &ScenarioFile,
        path: &Path,
        robot: &Robot,
        seed: u64,
    ) -> Result<(Params, BTreeMap<String, Params>), ScenarioError> {
        let bad = |f: &str, m: String| Scenario::invalid(path, f, m);
        let set = |f: &str, name: &str| -> Result<Params, ScenarioError> {
            robot
                .params(Some(name))
                .cloned()
                .map_err(|e| bad(f, e.to_string()))
        };
        let mut base_truth = set("truth.set", &file.truth.set)?;
        let perturbs = file
            .truth
            .perturb
            .as_ref()
            .map(|p| p.list())
            .unwrap_or_default();
        let scale = file.truth.scale;
        if !(scale.is_finite() && scale > 0.0) {
            return Err(bad("truth.scale", format!("{scale}: must be positive")));
        }
        for (i, p) in perturbs.into_iter().enumerate() {
            for (n, v) in [("length_mm", p.length_mm), ("angle_deg", p.angle_deg)] {
                if !(v.is_finite() && v >= 0.0) {
                    return Err(bad(
                        &format!("truth.perturb.{n}"),
                        format!("{v}: must be >= 0"),
                    ));
                }
            }
            let pert = Perturbation {
                length_sigma: p.length_mm / 1000.0 * scale,
                angle_sigma: p.angle_deg.to_radians() * scale,
                scope: p.scope,
            };
            // The first keeps the stream it always had.
            let stream = if i == 0 {
                "truth".to_string()
            } else {
                format!("truth:{i}")
            };
            base_truth = perturb(robot, &base_truth, &pert, seed, &stream);
        }
        let mut days = BTreeMap::new();
        let day_specs = if file.days.is_empty() {
            vec![DaySpec {
                name: "day1".into(),
                offsets_from_set: None,
                offset_sigma_deg: None,
            }]
        } else {
            file.days.clone()
        };
        for (i, d) in day_specs.iter().enumerate() {
            let f = format!("days[{i}]");
            if days.contains_key(&d.name) {
                return Err(bad(
                    &format!("{f}.name"),
                    format!("`{}` is used twice", d.name),
                ));
            }
            let mut truth = base_truth.clone();
            match (&d.offsets_from_set, d.offset_sigma_deg) {
                (Some(_), Some(_)) => {
                    return Err(bad(
                        &f,
                        "give offsets_from_set or offset_sigma_deg, not both".into(),
                    ))
                }
                (Some(s), None) => {
                    let from = set(&format!("{f}.offsets_from_set"), s)?;
                    for (k, info) in robot.rig.layout().iter().enumerate() {
                        if matches!(
                            info.role,
                            ParamRole::Dh {
                                field: DhField::Theta,
                                ..
                            }
                        ) {
                            truth[k] = from[k];
                        }
                    }
                }
                (None, Some(sigma)) => {
                    if !(sigma.is_finite() && sigma >= 0.0) {
                        return Err(bad(
                            &format!("{f}.offset_sigma_deg"),
                            format!("{sigma}: must be >= 0"),
                        ));
                    }
                    let pert = Perturbation {
                        length_sigma: 0.0,
                        angle_sigma: sigma.to_radians(),
                        scope: PerturbScope::JointOffsets,
                    };
                    truth = perturb(robot, &truth, &pert, seed, &format!("day:{}", d.name));
                }
                (None, None) => {}
            }
            days.insert(d.name.clone(), truth);
        }
        Ok((base_truth, days))
    }

    fn resolve_for(
        file: ScenarioFile,
        path: &Path,
        robot: Robot,
        seed: u64,
        seeds: Vec<u64>,
    ) -> Result<Scenario, ScenarioError> {
        file.world.validate().map_err(|m| {
            let (f, rest) = m.split_once(": ").unwrap_or(("world", &m));
            Scenario::invalid(path, f, rest.to_string())
        })?;
        let (base_truth, days) = Scenario::draw_truth(&file, path, &robot, seed)?;
        let mut check = SpecCheck {
            file: &file,
            path,
            dir: path.parent().unwrap_or(Path::new(".")),
            robot: &robot,
            days: &days,
            names: BTreeMap::new(),
            captured_after: BTreeMap::new(),
            calibrated: BTreeSet::new(),
        };
        check.datasets()?;
        check.splits()?;
        check.remeasure()?;
        check.experiments()?;
        check.point_noise()?;
        if let Some(s) = &file.sweep {
            check.sweep(s)?;
        }
        if file.workspace_poses == 0 {
            return Err(Scenario::invalid(
                path,
                "workspace_poses",
                "must be at least 1",
            ));
        }
        Ok(Scenario {
            file,
            path: path.to_path_buf(),
            robot,
            base_truth,
            days,
            seed,
            seeds,
        })
    }

    /// The BallFinder the scenario measures with: the file's `finder`, or the default for the
    /// robot's camera as its user describes it (never the world's noise settings).
    pub fn finder(&self) -> crate::detect::FinderConfig {
        use crate::detect::FinderConfig;
        match (&self.file.finder, &self.robot.stereo) {
            (Some(f), _) => f.clone(),
            (None, Some(stereo)) => FinderConfig::for_camera(&crate::robot::Stereo {
                // The simulated head's software: the world's stereo model.
                matcher: self.file.world.stereo.software(),
                ..*stereo
            }),
            (None, None) => FinderConfig::default(),
        }
    }

    /// The BallFinder a dataset is measured with: its `remeasure` entry's, or the scenario's.
    pub fn finder_of(&self, dataset: &str) -> crate::detect::FinderConfig {
        self.file
            .remeasure
            .iter()
            .find(|m| m.name == dataset)
            .map(|m| m.finder.clone())
            .unwrap_or_else(|| self.finder())
    }

    /// The point noise of `measurement: points`.
    pub fn point_noise(&self) -> crate::sim::noise::PointNoise {
        crate::sim::noise::PointNoise {
            lateral: self.file.point_noise_mm[0] / 1000.0,
            along_ray: self.file.point_noise_mm[1] / 1000.0,
            range_power: self.file.point_noise_range_power,
        }
    }

    /// The directory the scenario file is in.
    pub fn dir(&self) -> &Path {
        self.path.parent().unwrap_or(Path::new("."))
    }

    /// The world of this scenario and seed.
    pub fn world(&self) -> Result<World<'_>, ScenarioError> {
        World::new(&self.robot, self.file.world.clone()).map_err(|source| ScenarioError::Sim {
            path: self.path.display().to_string(),
            source,
        })
    }

    /// Captures a dataset: its poses chosen and the neck aimed with `aim` (what the robot believes),
    /// the true robot moved there, and, with `render`, each frame's depth map. A prerecorded dataset
    /// replays its readings. `progress(done, total)` is called after each pose.
    pub fn capture(
        &self,
        world: &World,
        spec: &DatasetSpec,
        aim: &Params,
        render: bool,
        progress: &(dyn Fn(usize, usize) + Sync),
    ) -> Result<SimDataset, ScenarioError> {
        let sim_err = |source| ScenarioError::Sim {
            path: self.path.display().to_string(),
            source,
        };
        let truth = &self.days[&spec.day];
        let frames = match &spec.prerecorded {
            Some(p) => {
                let log = crate::io::read_csv_log(
                    &self.robot,
                    &self.dir().join(p),
                    spec.prerecorded_deg,
                )?;
                world
                    .replay(truth, aim, &log.poses, self.seed, &spec.name, render)
                    .map_err(sim_err)?
            }
            None => {
                let total = spec.poses;
                let cb = move |i: usize| progress(i, total);
                world
                    .generate(
                        truth,
                        aim,
                        spec.poses,
                        self.seed,
                        &spec.name,
                        render,
                        Some(&cb),
                    )
                    .map_err(sim_err)?
                    .0
            }
        };
        Ok(SimDataset {
            name: spec.name.clone(),
            day: spec.day.clone(),
            aim_with: spec.aim_with.clone(),
            frames: frames.into_iter().map(Arc::new).collect(),
        })
    }

    /// The held-out workspace poses of a dataset: drawn like its poses (same day and aim), never
    /// rendered or measured; only the truth knows where their ball is.
    pub fn workspace_poses(
        &self,
        world: &World,
        spec: &DatasetSpec,
        aim: &Params,
    ) -> Result<Vec<crate::sim::SimPose>, ScenarioError> {
        let truth = &self.days[&spec.day];
        let (frames, _) = world
            .generate(
                truth,
                aim,
                self.file.workspace_poses,
                self.seed,
                &format!("{}/workspace", spec.name),
                false,
                None,
            )
            .map_err(|source| ScenarioError::Sim {
                path: self.path.display().to_string(),
                source,
            })?;
        Ok(frames.into_iter().map(|f| f.pose).collect())
    }

    /// The parts of a split of `parent`: a seeded shuffle (Fisher-Yates) of its poses, dealt out.
    pub fn split(&self, spec: &SplitSpec, parent: &SimDataset) -> Vec<SimDataset> {
        let mut idx: Vec<usize> = (0..parent.frames.len()).collect();
        let mut r = rng::stream(self.seed, &format!("split:{}", spec.of), 0);
        for i in (1..idx.len()).rev() {
            let j = rand::RngExt::random_range(&mut r, 0..=i);
            idx.swap(i, j);
        }
        let mut at = 0;
        let mut out = Vec::new();
        for part in &spec.into {
            let take = part.poses.min(idx.len().saturating_sub(at));
            let mut chosen: Vec<usize> = idx[at..at + take].to_vec();
            chosen.sort_unstable();
            at += take;
            out.push(SimDataset {
                name: part.name.clone(),
                day: parent.day.clone(),
                aim_with: parent.aim_with.clone(),
                frames: chosen.iter().map(|&i| parent.frames[i].clone()).collect(),
            });
        }
        out
    }
}

/// The checks of a scenario file that need more than one field: names unique and known, the
/// timeline (a dataset used only after it is captured), every number in range. Each error names
/// the field. The steps run in the file's order; each adds the names it defines.
struct SpecCheck<'a> {
    file: &'a ScenarioFile,
    path: &'a Path,
    /// The file's directory (prerecorded datasets are named relative to it).
    dir: &'a Path,
    robot: &'a Robot,
    /// The days' true parameters (only their names are checked against).
    days: &'a BTreeMap<String, Params>,
    /// Datasets, split parts and re-measured sets by name, with their pose counts.
    names: BTreeMap<String, usize>,
    /// Datasets captured only after an experiment (aimed with its result), by its index.
    captured_after: BTreeMap<String, usize>,
    /// The experiments so far that calibrate.
    calibrated: BTreeSet<String>,
}

impl SpecCheck<'_> {
    fn bad(&self, f: &str, m: String) -> ScenarioError {
        Scenario::invalid(self.path, f, m)
    }

    /// A parameter set of the robot file.
    fn set(&self, f: &str, name: &str) -> Result<(), ScenarioError> {
        self.robot
            .params(Some(name))
            .map(|_| ())
            .map_err(|e| self.bad(f, e.to_string()))
    }

    /// Datasets: unique names, known days and sets, sizes; which are captured after an experiment.
    fn datasets(&mut self) -> Result<(), ScenarioError> {
        for (i, d) in self.file.datasets.iter().enumerate() {
            let f = format!("datasets[{i}]");
            if self.names.insert(d.name.clone(), d.poses).is_some() {
                return Err(self.bad(&format!("{f}.name"), format!("`{}` is used twice", d.name)));
            }
            if !self.days.contains_key(&d.day) {
                return Err(self.bad(
                    &format!("{f}.day"),
                    format!(
                        "no day `{}` (the scenario has: {})",
                        d.day,
                        self.days.keys().cloned().collect::<Vec<_>>().join(", ")
                    ),
                ));
            }
            match &d.aim_with {
                AimWith::Set(name) => {
                    self.set(&format!("{f}.aim_with"), name)?;
                }
                AimWith::Result { result_of } => {
                    let Some(at) = self
                        .file
                        .experiments
                        .iter()
                        .position(|e| e.name == *result_of)
                    else {
                        return Err(self.bad(
                            &format!("{f}.aim_with.result_of"),
                            format!("no experiment `{result_of}`"),
                        ));
                    };
                    if self.file.experiments[at].calibrate.is_none() {
                        return Err(self.bad(
                            &format!("{f}.aim_with.result_of"),
                            format!(
                                "experiment `{result_of}` calibrates nothing: it has no result"
                            ),
                        ));
                    }
                    self.captured_after.insert(d.name.clone(), at);
                }
            }
            if d.prerecorded.is_none() && d.poses == 0 {
                return Err(self.bad(
                    &format!("{f}.poses"),
                    "must be at least 1 (or give `prerecorded`)".into(),
                ));
            }
            if let Some(p) = &d.prerecorded {
                if !self.dir.join(p).exists() {
                    return Err(self.bad(
                        &format!("{f}.prerecorded"),
                        format!("{} does not exist", self.dir.join(p).display()),
                    ));
                }
            }
        }
        Ok(())
    }

    /// Splits: of a known dataset, parts that fit in it, unique names.
    fn splits(&mut self) -> Result<(), ScenarioError> {
        for (i, s) in self.file.splits.iter().enumerate() {
            let f = format!("splits[{i}]");
            let Some(&n) = self.names.get(&s.of) else {
                return Err(self.bad(
                    &format!("{f}.of"),
                    format!("no dataset `{}` to split", s.of),
                ));
            };
            let total: usize = s.into.iter().map(|p| p.poses).sum();
            if n > 0 && total > n {
                return Err(self.bad(
                    &format!("{f}.into"),
                    format!("the parts hold {total} poses but `{}` has {n}", s.of),
                ));
            }
            for (j, part) in s.into.iter().enumerate() {
                if part.poses == 0 {
                    return Err(
                        self.bad(&format!("{f}.into[{j}].poses"), "must be at least 1".into())
                    );
                }
                if self.names.insert(part.name.clone(), part.poses).is_some() {
                    return Err(self.bad(
                        &format!("{f}.into[{j}].name"),
                        format!("`{}` is used twice", part.name),
                    ));
                }
                if let Some(&at) = self.captured_after.get(&s.of) {
                    self.captured_after.insert(part.name.clone(), at);
                }
            }
        }
        Ok(())
    }

    /// Sets measured again with another finder: of a known dataset or part, unique names.
    fn remeasure(&mut self) -> Result<(), ScenarioError> {
        for (i, m) in self.file.remeasure.iter().enumerate() {
            let f = format!("remeasure[{i}]");
            let Some(&n) = self
                .names
                .get(&m.of)
                .filter(|_| !self.file.remeasure.iter().any(|r| r.name == m.of))
            else {
                return Err(self.bad(
                    &format!("{f}.of"),
                    format!("no dataset or split part `{}` to measure again", m.of),
                ));
            };
            m.finder
                .validate()
                .map_err(|e| self.bad(&format!("{f}.finder"), e))?;
            if self.names.insert(m.name.clone(), n).is_some() {
                return Err(self.bad(&format!("{f}.name"), format!("`{}` is used twice", m.name)));
            }
            if let Some(&at) = self.captured_after.get(&m.of) {
                self.captured_after.insert(m.name.clone(), at);
            }
        }
        Ok(())
    }

    /// The timeline: an experiment (index `i`) can only use a dataset captured by then.
    fn in_time(&self, f: &str, n: &str, i: usize) -> Result<(), ScenarioError> {
        match self.captured_after.get(n) {
                Some(&at) if at >= i => Err(self.bad(
                    f,
                    format!(
                        "`{n}` is aimed with the result of `{}`, so it is captured after that experiment: \
                         use it in a later experiment",
                        self.file.experiments[at].name
                    ),
                )),
                _ => Ok(()),
            }
    }

    /// A dataset (or split part, or re-measured set) the file defines.
    fn dataset(&self, f: &str, n: &str) -> Result<(), ScenarioError> {
        if self.names.contains_key(n) {
            Ok(())
        } else {
            Err(self.bad(
                f,
                format!(
                    "no dataset `{n}` (the scenario has: {})",
                    self.names.keys().cloned().collect::<Vec<_>>().join(", ")
                ),
            ))
        }
    }

    /// Where an experiment starts: a set of the robot file, or an earlier calibration's result.
    fn check_start(&self, f: &str, s: &StartSpec) -> Result<(), ScenarioError> {
        match (&s.set, &s.result_of) {
            (Some(name), None) => self.set(&format!("{f}.set"), name),
            (None, Some(e)) if self.calibrated.contains(e) => Ok(()),
            (None, Some(e)) => Err(self.bad(
                &format!("{f}.result_of"),
                format!("no earlier experiment `{e}` with a calibration"),
            )),
            _ => Err(self.bad(f, "give exactly one of `set` and `result_of`".into())),
        }
    }

    /// An arm of the robot, by name.
    fn arm_name(&self, f: &str, a: &str) -> Result<usize, ScenarioError> {
        self.robot.rig.arm_index(a).ok_or_else(|| {
            self.bad(
                f,
                format!(
                    "`{a}` is not an arm of {} (its arms: {})",
                    self.robot.rig.name(),
                    (0..self.robot.rig.n_arms())
                        .map(|k| self.robot.rig.chain_name(crate::robot::ChainId::Arm(k)))
                        .collect::<Vec<_>>()
                        .join(", ")
                ),
            )
        })
    }

    /// A calibration step: a known training set, priors and loss in range, known arms.
    fn check_cal(&self, f: &str, c: &CalibrateSpec) -> Result<(), ScenarioError> {
        self.dataset(&format!("{f}.train"), &c.train)?;
        for (n, v) in [
            ("prior_mm", c.prior_mm),
            ("prior_deg", c.prior_deg),
            ("huber_k", c.huber_k),
        ] {
            if let Some(v) = v {
                if !(v.is_finite() && v > 0.0) {
                    return Err(self.bad(&format!("{f}.{n}"), format!("{v}: must be positive")));
                }
            }
        }
        if c.prior_mm.is_some() != c.prior_deg.is_some() {
            return Err(self.bad(f, "give both prior_mm and prior_deg, or neither".into()));
        }
        for a in &c.arms {
            self.arm_name(&format!("{f}.arms"), a)?;
        }
        Ok(())
    }

    /// The experiments in order: unique names, their starts and calibrations, their rows.
    fn experiments(&mut self) -> Result<(), ScenarioError> {
        let mut seen = BTreeSet::new();
        for (i, e) in self.file.experiments.iter().enumerate() {
            let f = format!("experiments[{i}]");
            if let Some(ps) = &e.paper_set {
                self.set(&format!("{f}.paper_set"), ps)?;
            }
            if !seen.insert(e.name.clone()) {
                return Err(self.bad(&format!("{f}.name"), format!("`{}` is used twice", e.name)));
            }
            self.check_start(&format!("{f}.start"), &e.start)?;
            if let Some(c) = &e.calibrate {
                self.check_cal(&format!("{f}.calibrate"), c)?;
                self.in_time(&format!("{f}.calibrate.train"), &c.train, i)?;
                self.calibrated.insert(e.name.clone());
            }
            if e.rows.is_empty() {
                return Err(self.bad(
                    &format!("{f}.rows"),
                    "an experiment needs at least one row".into(),
                ));
            }
            for (j, r) in e.rows.iter().enumerate() {
                self.row(&format!("{f}.rows[{j}]"), i, e, r)?;
            }
        }
        Ok(())
    }

    /// One row (`rf` its field) of experiment `i` (`e`): a test set captured by then, what it
    /// compares with, what it expects.
    fn row(
        &self,
        rf: &str,
        i: usize,
        e: &ExperimentSpec,
        r: &RowSpec,
    ) -> Result<(), ScenarioError> {
        self.dataset(&format!("{rf}.test"), &r.test)?;
        if let Some(a) = &r.arm {
            self.arm_name(&format!("{rf}.arm"), a)?;
        }
        match (&r.compare_with, r.expect.contains(&Expect::NoWorseThan)) {
            (Some(other), true) => {
                let row = self
                    .file
                    .experiments
                    .iter()
                    .find(|x| &x.name == other)
                    .and_then(|x| x.rows.iter().find(|o| o.test == r.test && o.arm == r.arm));
                if row.is_none() {
                    return Err(self.bad(
                        &format!("{rf}.compare_with"),
                        format!(
                            "no experiment `{other}` with a row on {} of the same arm",
                            r.test
                        ),
                    ));
                }
            }
            (None, true) => {
                return Err(self.bad(
                    &format!("{rf}.compare_with"),
                    "missing: `no_worse_than` names the experiment to compare with".into(),
                ))
            }
            (Some(_), false) => {
                return Err(self.bad(
                    &format!("{rf}.compare_with"),
                    "only `no_worse_than` compares rows: add it to `expect`".into(),
                ))
            }
            (None, false) => {}
        }
        self.in_time(&format!("{rf}.test"), &r.test, i)?;
        if r.evaluate == Evaluate::Result && e.calibrate.is_none() {
            return Err(self.bad(
                &format!("{rf}.evaluate"),
                "`result` needs a `calibrate` step".into(),
            ));
        }
        if let Some(p) = r.paper_mm {
            if !(p.is_finite() && p > 0.0) {
                return Err(self.bad(&format!("{rf}.paper_mm"), format!("{p}: must be positive")));
            }
        }
        for x in &r.expect {
            match x {
                Expect::Paper if r.paper_mm.is_none() => {
                    return Err(self.bad(
                        &format!("{rf}.expect"),
                        "`paper` needs `paper_mm` to compare with".into(),
                    ))
                }
                Expect::FloorBound if r.evaluate != Evaluate::Result => {
                    return Err(self.bad(
                        &format!("{rf}.expect"),
                        "`floor_bound` applies to a `result` row".into(),
                    ))
                }
                Expect::FloorBound
                    if e.calibrate.as_ref().is_some_and(|c| {
                        c.train == r.test
                            || split_family(self.file, &c.train) == split_family(self.file, &r.test)
                                && !(is_split_part(self.file, &c.train)
                                    && is_split_part(self.file, &r.test))
                    }) =>
                {
                    return Err(self.bad(
                        &format!("{rf}.expect"),
                        "`floor_bound` needs held-out test data (not the training set)".into(),
                    ))
                }
                _ => {}
            }
        }
        Ok(())
    }

    /// The point-noise model of the points-only datasets.
    fn point_noise(&self) -> Result<(), ScenarioError> {
        if self
            .file
            .point_noise_mm
            .iter()
            .any(|v| !(v.is_finite() && *v >= 0.0))
        {
            return Err(self.bad(
                "point_noise_mm",
                format!(
                    "{:?}: give two non-negative standard deviations, mm",
                    self.file.point_noise_mm
                ),
            ));
        }
        if !self.file.point_noise_range_power.is_finite() {
            return Err(self.bad("point_noise_range_power", "must be a finite number".into()));
        }
        Ok(())
    }

    /// The training-set sweep: its start and calibration, sizes that fit the pool, its variants.
    fn sweep(&self, s: &SweepSpec) -> Result<(), ScenarioError> {
        self.check_start("sweep.start", &s.start)?;
        self.check_cal("sweep.calibrate", &s.calibrate)?;
        self.dataset("sweep.test", &s.test)?;
        if s.sizes.is_empty() || s.sizes.contains(&0) {
            return Err(self.bad(
                "sweep.sizes",
                "give training-set sizes of at least 1".into(),
            ));
        }
        if s.trials == 0 {
            return Err(self.bad("sweep.trials", "must be at least 1".into()));
        }
        for (i, v) in s.variants.iter().enumerate() {
            self.variant(&format!("sweep.variants[{i}]"), v)?;
        }
        if s.expect.contains(&Expect::FloorBound) {
            return Err(self.bad(
                "sweep.expect",
                "`floor_bound` applies to experiment rows, not sweeps".into(),
            ));
        }
        if !s.paper_mm.is_empty() && s.paper_mm.len() != s.sizes.len() {
            return Err(self.bad(
                "sweep.paper_mm",
                format!(
                    "has {} values for {} sizes",
                    s.paper_mm.len(),
                    s.sizes.len()
                ),
            ));
        }
        let pool = self.names.get(&s.calibrate.train).copied().unwrap_or(0);
        if let Some(&big) = s.sizes.iter().max() {
            if pool > 0 && big > pool {
                return Err(self.bad(
                    "sweep.sizes",
                    format!(
                        "size {big} exceeds the {pool} poses of `{}`",
                        s.calibrate.train
                    ),
                ));
            }
        }
        Ok(())
    }

    /// One variant of the sweep (`f` its field).
    fn variant(&self, f: &str, v: &SweepVariant) -> Result<(), ScenarioError> {
        if let Some(k) = v.prior_scale {
            if !(k.is_finite() && k > 0.0) {
                return Err(self.bad(
                    &format!("{f}.prior_scale"),
                    format!("{k}: must be positive"),
                ));
            }
            if v.no_prior {
                return Err(self.bad(f, "give prior_scale or no_prior, not both".into()));
            }
        }
        if v.trials == Some(0) {
            return Err(self.bad(&format!("{f}.trials"), "must be at least 1".into()));
        }
        let planned_only = [
            ("planned_noise_from", v.planned_noise_from.is_some()),
            ("planned_robust", v.planned_robust.is_some()),
            ("planned_model_sigma_mm", v.planned_model_sigma_mm.is_some()),
        ];
        for (field, given) in planned_only {
            if given && v.planned.is_none() {
                return Err(self.bad(
                    &format!("{f}.{field}"),
                    "applies to a planned variant: give `planned` too".into(),
                ));
            }
        }
        if let Some(d) = &v.planned_noise_from {
            self.dataset(&format!("{f}.planned_noise_from"), d)?;
        }
        if let Some(k) = v.planned_robust {
            crate::plan::check_robust_factor(k)
                .map_err(|e| self.bad(&format!("{f}.planned_robust"), e))?;
        }
        if let Some(m) = v.planned_model_sigma_mm {
            if !(m.is_finite() && m >= 0.0) {
                return Err(self.bad(
                    &format!("{f}.planned_model_sigma_mm"),
                    format!("{m}: must be a non-negative number of mm"),
                ));
            }
        }
        Ok(())
    }
}

/// The dataset a name belongs to: itself, or the dataset it was split from.
fn split_family<'a>(file: &'a ScenarioFile, name: &'a str) -> &'a str {
    file.splits
        .iter()
        .find(|s| s.into.iter().any(|p| p.name == name))
        .map(|s| s.of.as_str())
        .unwrap_or(name)
}

fn is_split_part(file: &ScenarioFile, name: &str) -> bool {
    split_family(file, name) != name
}

impl Scenario {
    /// The seeds a seed spec names (None: the file's own `seeds`): a count `N` (the file's first
    /// N, counting on from its first seed), a list `3,5,8`, or a range `101-116`; at most 10 000.
    /// The error says what is accepted.
    pub fn seeds_of(&self, spec: Option<&str>) -> Result<Vec<u64>, String> {
        let Some(spec) = spec else {
            return Ok(self.seeds.clone());
        };
        let bad = || format!("`{spec}`: give a count N, a list 3,5,8 or a range 101-116");
        let spec = spec.trim();
        let seeds: Vec<u64> = if spec.contains(',') {
            spec.split(',')
                .map(|s| s.trim())
                .filter(|s| !s.is_empty())
                .map(|s| s.parse::<u64>().map_err(|_| bad()))
                .collect::<Result<_, _>>()?
        } else if let Some((a, b)) = spec.split_once('-') {
            let (a, b): (u64, u64) = (
                a.trim().parse().map_err(|_| bad())?,
                b.trim().parse().map_err(|_| bad())?,
            );
            if b < a || b - a >= 10_000 {
                return Err(bad());
            }
            (a..=b).collect()
        } else {
            let n: u64 = spec.parse().map_err(|_| bad())?;
            if n == 0 || n > 10_000 {
                return Err(bad());
            }
            let first = self.seeds.first().copied().unwrap_or(1);
            (first..first + n).collect()
        };
        if seeds.is_empty() {
            return Err(bad());
        }
        Ok(seeds)
    }
}

/// Mean distance between where `model` predicts the fixture and where it truly is, over a
/// dataset's poses (m): the "before" mismatch a robot with that model would show, without sensor
/// noise. The paper check compares it with Table 1.
pub fn model_mismatch(robot: &Robot, model: &Params, data: &SimDataset) -> f64 {
    let d: Vec<f64> = data
        .frames
        .iter()
        .map(|f| {
            robot
                .rig
                .fixture_in_eye_of(
                    model,
                    f.pose.target,
                    f.pose.reading_arm(),
                    &f.pose.reading_head,
                )
                .map(|p| (p - f.pose.fixture_eye()).norm())
                .unwrap_or(f64::NAN)
        })
        .collect();
    d.iter().sum::<f64>() / d.len().max(1) as f64
}
