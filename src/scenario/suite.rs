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
        let more = match paths {
            [_, rest @ ..] if !rest.is_empty() => format!(
                " (nor in {})",
                rest.iter()
                    .map(|p| p.display().to_string())
                    .collect::<Vec<_>>()
                    .join(", ")
            ),
            _ => String::new(),
        };
        return Err(IoError::new(
            at,
            format!("no scenario files (*.json) found{more}"),
        ));
    }
    Ok(found)
}

/// Runs a scenario on each of `seeds` (one world each) and summarises them; the checks are judged
/// against the scenario's baseline. With `keep_first`, also returns what the first seed captured
/// (for pictures).
///
/// As many seeds run at once as the thread pool has threads (each seed's own work is parallel
/// too; side by side, one seed's serial steps, a Nelder-Mead search or a solve, overlap the
/// other's): a seed's numbers do not depend on what runs beside it, so the summary is the same as
/// one seed after another. The first seed's error, in seed order, is the one returned.
pub fn run_seeds(
    sc: &Scenario,
    seeds: &[u64],
    opts: &RunOptions,
    keep_first: bool,
) -> Result<(ScenarioSummary, Option<RunData>), ScenarioError> {
    use rayon::prelude::*;
    let t0 = std::time::Instant::now();
    let mut reports = Vec::new();
    let mut kept = None;
    // At most one seed per thread in flight: each holds its frames' depth maps.
    let width = rayon::current_num_threads().max(1);
    for (c, chunk) in seeds.chunks(width).enumerate() {
        let done: Vec<_> = chunk
            .par_iter()
            .enumerate()
            .map(|(j, &seed)| {
                let i = c * width + j;
                let tag = if seeds.len() > 1 {
                    format!("seed {seed} ({}/{})", i + 1, seeds.len())
                } else {
                    format!("seed {seed}")
                };
                let (r, data) = run_seed(sc, seed, &tag, opts)?;
                Ok::<_, ScenarioError>((r, (keep_first && i == 0).then_some(data)))
            })
            .collect();
        for one in done {
            let (r, data) = one?;
            kept = kept.or(data);
            reports.push(r);
        }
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
