//! A scenario over its world seeds, as `handeye suite` runs it: each seed's run ([`run_seed`]),
//! then the summary over seeds and its checks judged against the baseline ([`conclude`]).

use super::run::{self, RunData, RunOptions, SeedReport};
use super::summary::{self, ScenarioSummary};
use super::{baseline, expect, Scenario, ScenarioError};
use crate::io::IoError;
use std::path::{Path, PathBuf};

/// The scenario files a suite runs: each of `paths` that is a file, and every `*.json` directly in
/// each that is a directory (sorted by name), in the order given. An error names a path that does
/// not exist or a directory that cannot be listed, or says that none was found.
///
/// ```
/// # let dir = std::env::temp_dir().join(format!("handeye-doc-files-{}", std::process::id()));
/// # std::fs::create_dir_all(&dir).unwrap();
/// # for f in ["b.json", "a.json", "notes.md"] { std::fs::write(dir.join(f), "{}").unwrap(); }
/// use handeye::scenario::suite::scenario_files;
/// let files = scenario_files(&[dir.clone()]).unwrap();
/// assert_eq!(files, [dir.join("a.json"), dir.join("b.json")]);
/// let e = scenario_files(&[dir.join("missing.json")]).unwrap_err();
/// assert!(e.to_string().contains("does not exist"));
/// # std::fs::remove_dir_all(&dir).unwrap();
/// ```
pub fn scenario_files(paths: &[PathBuf]) -> Result<Vec<PathBuf>, IoError> {
    let mut found = Vec::new();
    for p in paths {
        if p.is_dir() {
            let entries = std::fs::read_dir(p)
                .map_err(|e| IoError::new(p, format!("cannot list the directory: {e}")))?;
            let mut here: Vec<PathBuf> = entries
                .flatten()
                .map(|e| e.path())
                .filter(|p| p.is_file() && p.extension().is_some_and(|x| x == "json"))
                .collect();
            here.sort();
            found.extend(here);
        } else if p.is_file() {
            found.push(p.clone());
        } else {
            return Err(IoError::new(
                p,
                "does not exist: give scenario files or directories".into(),
            ));
        }
    }
    if found.is_empty() {
        let at = paths
            .first()
            .map(PathBuf::as_path)
            .unwrap_or(Path::new("."));
        return Err(IoError::new(at, "no scenario files (*.json) found".into()));
    }
    Ok(found)
}

/// Runs a scenario on each of `seeds` (one world each, in turn) and summarises them; the checks
/// are judged against the scenario's baseline. With `keep_first`, also returns what the first
/// seed captured (for pictures).
pub fn run_seeds(
    sc: &Scenario,
    seeds: &[u64],
    opts: &RunOptions,
    keep_first: bool,
) -> Result<(ScenarioSummary, Option<RunData>), ScenarioError> {
    let t0 = std::time::Instant::now();
    let mut reports = Vec::new();
    let mut kept = None;
    for (i, &seed) in seeds.iter().enumerate() {
        let tag = if seeds.len() > 1 {
            format!("seed {seed} ({}/{})", i + 1, seeds.len())
        } else {
            format!("seed {seed}")
        };
        let (r, data) = run_seed(sc, seed, &tag, opts)?;
        if keep_first && i == 0 {
            kept = Some(data);
        }
        reports.push(r);
    }
    let summary = conclude(sc, reports, t0.elapsed().as_secs_f64())?;
    Ok((summary, kept))
}

/// Runs a scenario on one world seed; progress is reported under `tag` (e.g. `seed 3 (1/4)`).
pub fn run_seed(
    sc: &Scenario,
    seed: u64,
    tag: &str,
    opts: &RunOptions,
) -> Result<(SeedReport, RunData), ScenarioError> {
    let s = sc.for_seed(seed)?;
    let progress =
        |stage: &str, d: usize, t: usize| (opts.progress)(&format!("{tag}: {stage}"), d, t);
    let o = RunOptions {
        #[cfg(feature = "fault-injection")]
        faults: opts.faults,
        progress: &progress,
        sweep: opts.sweep,
        weighting: opts.weighting,
    };
    run::run_keeping_data(&s, &o)
}

/// The summary of a scenario's per-seed reports (in seed order) and its checks, judged against
/// its baseline: what [`run_seeds`] ends with, and what `handeye merge` computes from shards.
pub fn conclude(
    sc: &Scenario,
    reports: Vec<SeedReport>,
    wall_time_s: f64,
) -> Result<ScenarioSummary, ScenarioError> {
    if reports.is_empty() {
        return Err(Scenario::invalid(&sc.path, "seeds", "no seed to run"));
    }
    let mut summary = summary::summarize(
        &sc.file.name,
        &sc.path.display().to_string(),
        sc.file.seeds.as_ref().map(|s| s.why.clone()),
        reports,
        wall_time_s,
    );
    let base = baseline::Baseline::load(&baseline::path_for(&sc.path, &sc.file.name))?;
    summary.checks = expect::judge(sc, &summary, base.as_ref());
    Ok(summary)
}
