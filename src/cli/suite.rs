//! `handeye suite`, `run`, `sweep` and `schema`: scenarios over their world seeds, their tables
//! beside the paper's values and the truth, and the exit code CI reads.

use super::progress::Progress;
use super::{emit, CliResult};
use handeye::io::write_atomic;
use handeye::report::suite::{
    failures, junit, recorded_table, sweep_table, table, unjudged, Judged,
};
use handeye::scenario::baseline::{path_for, Baseline};
#[cfg(feature = "fault-injection")]
use handeye::scenario::faults::Faults;
use handeye::scenario::recorded::{
    is_recorded, judge_recorded, recorded_baseline, run_recorded, RecordedSuite, RecordedSummary,
};
use handeye::scenario::run::RunOptions;
use handeye::scenario::shard::{merge, Plan, PlanEntry, SeedUnit, Shard, ShardFile, SHARD_FORMAT};
use handeye::scenario::suite::{run_seed, run_seeds};
use handeye::scenario::summary::ScenarioSummary;
use handeye::scenario::Scenario;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

const SEEDS_HELP: &str = "World seeds: N (the scenario's first N, counting on from its first \
seed), a list 3,5,8, or a range 101-116 (default: the scenario's own `seeds`)";

/// Arguments of `handeye suite`.
#[derive(clap::Args, Debug)]
#[command(
    after_help = "Runs the whole pipeline of every scenario on each of its world seeds: the simulated \
robot's depth maps, the BallFinder on each, the calibrations, the evaluations against the paper and \
against the truth. Prints each scenario's table (the median over seeds and the spread) and its checks: \
paper plausibility, theory, and regression against scenarios/baselines/NAME.json. Each check is pass, \
improved (better than the baseline beyond its tolerance: the baseline is stale, review and rewrite it), \
fail, or not judged (one seed, no baseline, no bound: the reason is printed). Exits 1 if a check fails \
or is improved, or if one is not judged (unless --allow-unjudged), 2 on bad input.\n\n\
Examples:\n  handeye suite\n  handeye suite scenarios/robonaut_table1.json --seeds 3 --json out/suite.json --junit out/suite.xml\n  \
handeye suite --seeds 101-116                 # other seeds than the bundled ones: no false alarms\n  \
handeye suite --seeds 1 --allow-unjudged      # a smoke run: one seed judges no interval\n  \
handeye suite --update-baseline --seeds 1-32  # rewrite the baselines (review their diff)\n  \
handeye suite --seeds 1-32 --shard 2/4 --json shard2.json  # a quarter of the work, on one CI runner\n\n\
With --shard I/N the suite runs every N-th (scenario, seed) unit and writes its per-seed reports to \
--json; `handeye merge shard*.json` then prints, writes and exits exactly as one run would."
)]
pub struct SuiteArgs {
    /// Scenario files or directories (default: scenarios/).
    paths: Vec<PathBuf>,
    #[arg(long, help = SEEDS_HELP)]
    seeds: Option<String>,
    /// Write the results as JSON.
    #[arg(long)]
    json: Option<PathBuf>,
    /// Write JUnit XML (one test case per check) for CI dashboards.
    #[arg(long)]
    junit: Option<PathBuf>,
    /// Rewrite each scenario's regression baseline from this run (review the diff like a
    /// snapshot's); the other checks are still judged.
    #[arg(long)]
    update_baseline: bool,
    /// Seed a defect (the sensitivity test's; only in a build with the `fault-injection` feature):
    /// NAME=VALUE, e.g. finder-bias-mm=1.
    #[cfg(feature = "fault-injection")]
    #[arg(long)]
    inject_fault: Vec<String>,
    /// Exit 0 even when checks could not be judged (one seed, no baseline): they are still
    /// printed and counted as not judged, never as passes.
    #[arg(long)]
    allow_unjudged: bool,
    /// Every calibration's weighting instead of the default (to compare them; the baselines hold
    /// the default's): `estimated` (the finder's covariance plus a model error estimated with the
    /// parameters, the default), `finder` (the finder's covariance alone), `isotropic:MM`.
    #[arg(long)]
    weighting: Option<String>,
    /// Run only every N-th unit of work (one scenario on one seed, or one recorded suite),
    /// from the I-th: I/N, e.g. 2/4. Writes its reports to --json FILE and judges nothing;
    /// `handeye merge` joins the N files into the suite's verdict.
    #[arg(long, value_name = "I/N")]
    shard: Option<handeye::scenario::shard::Shard>,
    /// No progress output.
    #[arg(long, short)]
    quiet: bool,
}

/// The seeds of `--seeds SPEC` for a scenario ([`Scenario::seeds_of`]).
pub fn parse_seeds(spec: Option<&str>, sc: &Scenario) -> anyhow::Result<Vec<u64>> {
    sc.seeds_of(spec)
        .map_err(|e| anyhow::Error::msg(format!("--seeds {e}")))
}

/// `--weighting estimated|finder|isotropic:MM` ([`handeye::calib::Weighting::parse`]), with the
/// default fallback sigma.
pub fn parse_weighting(s: &str) -> anyhow::Result<handeye::calib::Weighting> {
    handeye::calib::Weighting::parse(s, handeye::calib::DEFAULT_FALLBACK_SIGMA_M)
        .map_err(|e| anyhow::Error::msg(format!("--weighting {e}")))
}

#[cfg(feature = "fault-injection")]
fn faults_of(specs: &[String]) -> anyhow::Result<Faults> {
    let mut f = Faults::default();
    for s in specs {
        f.add(s).map_err(anyhow::Error::msg)?;
    }
    Ok(f)
}

/// Runs `handeye suite`.
pub fn run_suite(args: SuiteArgs) -> CliResult {
    let paths = if args.paths.is_empty() {
        vec![PathBuf::from("scenarios")]
    } else {
        args.paths.clone()
    };
    let files = handeye::scenario::suite::scenario_files(&paths)?;
    let (recorded_files, files): (Vec<PathBuf>, Vec<PathBuf>) =
        files.into_iter().partition(|f| is_recorded(f));
    // Load them all first: a typo in the last file should not cost the first one's run.
    let scenarios: Vec<Scenario> = files
        .iter()
        .map(|f| Scenario::load(f).map_err(|e| anyhow::Error::msg(e.to_string())))
        .collect::<Result<_, _>>()?;
    let recorded: Vec<RecordedSuite> = recorded_files
        .iter()
        .map(|f| RecordedSuite::load(f).map_err(|e| anyhow::Error::msg(e.to_string())))
        .collect::<Result<_, _>>()?;
    #[cfg(feature = "fault-injection")]
    let faulted = !args.inject_fault.is_empty();
    #[cfg(not(feature = "fault-injection"))]
    let faulted = false;
    if (args.seeds.is_some() || args.weighting.is_some() || faulted) && !recorded.is_empty() {
        eprintln!(
            "note: --seeds, --weighting and --inject-fault apply to simulated worlds only, not to recorded sessions ({}): they run as recorded, with the defaults",
            recorded_files
                .iter()
                .map(|f| f.display().to_string())
                .collect::<Vec<_>>()
                .join(", ")
        );
    }
    let seeds: Vec<Vec<u64>> = scenarios
        .iter()
        .map(|sc| parse_seeds(args.seeds.as_deref(), sc))
        .collect::<Result<_, _>>()?;
    let weighting = args.weighting.as_deref().map(parse_weighting).transpose()?;
    #[cfg(feature = "fault-injection")]
    let faults = faults_of(&args.inject_fault)?;
    #[cfg(feature = "fault-injection")]
    let seeded = faults.any();
    #[cfg(not(feature = "fault-injection"))]
    let seeded = false;
    if args.update_baseline && (seeded || weighting.is_some()) {
        return Err(anyhow::Error::msg(format!(
            "--update-baseline with {}: a baseline holds the product's own numbers under its \
             defaults; run it without that option",
            if seeded {
                "--inject-fault"
            } else {
                "--weighting"
            }
        )));
    }
    #[cfg(feature = "fault-injection")]
    if seeded {
        eprintln!("warning: defects seeded on purpose: {faults:?}");
    }
    let progress = Progress::new(args.quiet);
    if let Some(shard) = args.shard {
        if seeded {
            return Err(anyhow::Error::msg(
                "--shard with --inject-fault: seeded defects are for the sensitivity test's single runs",
            ));
        }
        let plan = Plan {
            entries: scenarios
                .iter()
                .zip(&seeds)
                .map(|(sc, s)| PlanEntry::Simulated {
                    path: sc.path.display().to_string(),
                    seeds: s.clone(),
                })
                .chain(recorded.iter().map(|r| PlanEntry::Recorded {
                    path: r.path.display().to_string(),
                }))
                .collect(),
            weighting: args.weighting.clone(),
        };
        let p = |n: &str, i: usize, t: usize| progress.update(&format!("shard {shard}: {n}"), i, t);
        let opts = RunOptions {
            #[cfg(feature = "fault-injection")]
            faults: &faults,
            progress: &p,
            sweep: None,
            weighting,
        };
        return run_shard(&args, shard, plan, &scenarios, &recorded, &opts, &progress);
    }
    let mut reports: Vec<ScenarioSummary> = Vec::new();
    for (sc, seeds) in scenarios.iter().zip(&seeds) {
        let name = sc.file.name.clone();
        let p = |n: &str, i: usize, t: usize| progress.update(&format!("{name}: {n}"), i, t);
        let opts = RunOptions {
            #[cfg(feature = "fault-injection")]
            faults: &faults,
            progress: &p,
            sweep: None,
            weighting,
        };
        let (mut r, _) =
            run_seeds(sc, seeds, &opts, false).map_err(|e| anyhow::Error::msg(e.to_string()))?;
        progress.finish();
        if args.update_baseline {
            let path = path_for(&sc.path, &sc.file.name);
            let cmd = format!(
                "{} --seeds {}",
                handeye::scenario::baseline::rewrite_command(&sc.path),
                handeye::report::suite::seeds_spec(&r.seeds)
            );
            let b = Baseline::from_summary(&r, &cmd)
                .with_commit_of(sc.path.parent().unwrap_or(std::path::Path::new(".")));
            b.save(&path)?;
            r.checks = handeye::scenario::expect::judge(sc, &r, Some(&b));
            eprintln!("wrote {} ({} metrics)", path.display(), b.metrics.len());
        }
        emit(&format!("{}\n", table(&r)))?;
        reports.push(r);
    }
    let mut recorded_reports: Vec<RecordedSummary> = Vec::new();
    for suite in &recorded {
        let name = suite.file.name.clone();
        let p = |n: &str, i: usize, t: usize| progress.update(&format!("{name}: {n}"), i, t);
        let path = suite.baseline_path();
        let base = suite.baseline()?;
        let mut r = run_recorded(suite, base.as_ref(), &p)
            .map_err(|e| anyhow::Error::msg(e.to_string()))?;
        progress.finish();
        if args.update_baseline {
            let b = recorded_baseline(
                &r,
                &handeye::scenario::baseline::rewrite_command(&suite.path),
            )
            .with_commit_of(suite.path.parent().unwrap_or(std::path::Path::new(".")));
            b.save(&path)?;
            r.checks = judge_recorded(suite, &r, Some(&b));
            eprintln!("wrote {} ({} metrics)", path.display(), b.metrics.len());
        }
        emit(&format!("{}\n", recorded_table(&r)))?;
        recorded_reports.push(r);
    }
    conclude_suite(
        &reports,
        &recorded_reports,
        args.json.as_deref(),
        args.junit.as_deref(),
        args.allow_unjudged,
    )
}

/// What a suite run ends with, a single run's or a merge's: the JSON and JUnit written, the
/// verdict printed and returned.
fn conclude_suite(
    reports: &[ScenarioSummary],
    recorded_reports: &[RecordedSummary],
    json: Option<&Path>,
    junit_path: Option<&Path>,
    allow_unjudged: bool,
) -> CliResult {
    let judged: Vec<Judged> = reports
        .iter()
        .map(Judged::from)
        .chain(recorded_reports.iter().map(|r| Judged {
            name: &r.name,
            checks: &r.checks,
            wall_time_s: r.wall_time_s,
        }))
        .collect();
    if let Some(p) = json {
        let v = serde_json::json!({ "scenarios": reports, "recorded": recorded_reports });
        let mut text = serde_json::to_string_pretty(&v)?;
        text.push('\n');
        write_atomic(p, text.as_bytes())?;
    }
    if let Some(p) = junit_path {
        write_atomic(p, junit(&judged).as_bytes())?;
    }
    verdict(&judged, allow_unjudged)
}

/// `handeye suite --shard I/N`: the shard's units run, their reports written to `--json`.
fn run_shard(
    args: &SuiteArgs,
    shard: Shard,
    plan: Plan,
    scenarios: &[Scenario],
    recorded: &[RecordedSuite],
    opts: &RunOptions,
    progress: &Progress,
) -> CliResult {
    let Some(json) = &args.json else {
        return Err(anyhow::Error::msg(
            "--shard writes the shard's reports for `handeye merge`: give --json FILE",
        ));
    };
    if args.junit.is_some() || args.update_baseline {
        return Err(anyhow::Error::msg(
            "a shard judges nothing: give --junit and --allow-unjudged to `handeye merge`, and \
             rewrite baselines with a single run (--update-baseline without --shard)",
        ));
    }
    let units: Vec<_> = plan.units_of(shard).collect();
    let mut file = ShardFile {
        format: SHARD_FORMAT.into(),
        shard,
        plan: plan.clone(),
        seeds: Vec::new(),
        recorded: Vec::new(),
    };
    let n_sim = scenarios.len();
    for (done, u) in units.iter().enumerate() {
        let tag = format!("unit {}/{}", done + 1, units.len());
        match u.seed {
            Some(seed) => {
                let sc = &scenarios[u.entry];
                let (report, _) = run_seed(
                    sc,
                    seed,
                    &format!("{tag}: {} seed {seed}", sc.file.name),
                    opts,
                )
                .map_err(|e| anyhow::Error::msg(e.to_string()))?;
                file.seeds.push(SeedUnit {
                    path: plan.entries[u.entry].path().to_string(),
                    report,
                });
            }
            None => {
                let suite = &recorded[u.entry - n_sim];
                let base = suite.baseline()?;
                let name = suite.file.name.clone();
                let p = |n: &str, i: usize, t: usize| {
                    (opts.progress)(&format!("{tag}: {name}: {n}"), i, t)
                };
                let r = run_recorded(suite, base.as_ref(), &p)
                    .map_err(|e| anyhow::Error::msg(e.to_string()))?;
                file.recorded.push(r);
            }
        }
    }
    progress.finish();
    let mut text = serde_json::to_string(&file)?;
    text.push('\n');
    write_atomic(json, text.as_bytes())?;
    emit(&format!(
        "shard {shard}: {} of the suite's {} units run; wrote {} (join the shards with `handeye merge`)\n",
        units.len(),
        plan.units().count(),
        json.display()
    ))?;
    Ok(ExitCode::SUCCESS)
}

/// Arguments of `handeye merge`.
#[derive(clap::Args, Debug)]
#[command(
    after_help = "Joins the files of `handeye suite --shard I/N --json FILE` (every shard, 1 to N, \
of one suite) into what a single `handeye suite` run gives: the same tables, the same --json and \
--junit (to the digit; only the wall times differ: a merged scenario's is the sum of its seeds'), the \
same exit code. The summaries and every check are computed here, from the shards' per-seed reports; \
the scenario files and their baselines are read from the paths the shards ran (run it from the same \
checkout).\n\nExample:\n  handeye merge shard1.json shard2.json shard3.json --junit suite.xml"
)]
pub struct MergeArgs {
    /// The shards' files.
    #[arg(required = true)]
    shards: Vec<PathBuf>,
    /// Write the results as JSON (as `handeye suite --json`).
    #[arg(long)]
    json: Option<PathBuf>,
    /// Write JUnit XML (as `handeye suite --junit`).
    #[arg(long)]
    junit: Option<PathBuf>,
    /// Exit 0 even when checks could not be judged (as `handeye suite --allow-unjudged`).
    #[arg(long)]
    allow_unjudged: bool,
}

/// Runs `handeye merge`.
pub fn run_merge(args: MergeArgs) -> CliResult {
    let shards = args
        .shards
        .iter()
        .map(|p| ShardFile::load(p).map(|f| (p.clone(), f)))
        .collect::<Result<Vec<_>, _>>()
        .map_err(|e| anyhow::Error::msg(e.to_string()))?;
    let merged = merge(shards).map_err(|e| anyhow::Error::msg(e.to_string()))?;
    for r in &merged.scenarios {
        emit(&format!("{}\n", table(r)))?;
    }
    for r in &merged.recorded {
        emit(&format!("{}\n", recorded_table(r)))?;
    }
    conclude_suite(
        &merged.scenarios,
        &merged.recorded,
        args.json.as_deref(),
        args.junit.as_deref(),
        args.allow_unjudged,
    )
}

/// The exit code of judged reports: 1 if a check failed (or is improved: a stale baseline), else
/// 1 if one was not judged and `allow_unjudged` is not given, else 0. Prints which and why.
fn verdict(reports: &[Judged], allow_unjudged: bool) -> CliResult {
    let failed = failures(reports);
    let open = unjudged(reports);
    if !open.is_empty() {
        eprintln!(
            "{} check(s) not judged (not passes){}:\n  {}",
            open.len(),
            if allow_unjudged {
                ", let through by --allow-unjudged"
            } else {
                "; give more seeds or a baseline, or --allow-unjudged to let them through"
            },
            open.join("\n  ")
        );
    }
    if !failed.is_empty() {
        eprintln!(
            "{} expectation(s) failed:\n  {}",
            failed.len(),
            failed.join("\n  ")
        );
        return Ok(ExitCode::from(1));
    }
    if !open.is_empty() && !allow_unjudged {
        return Ok(ExitCode::from(1));
    }
    if open.is_empty() {
        emit(&format!("all {} scenario(s) pass\n", reports.len()))?;
    } else {
        emit(&format!(
            "no check of {} scenario(s) failed; {} not judged\n",
            reports.len(),
            open.len()
        ))?;
    }
    Ok(ExitCode::SUCCESS)
}

/// Arguments of `handeye run`.
#[derive(clap::Args, Debug)]
#[command(
    after_help = "Runs one scenario on its seeds and writes DIR/report.json (the rows over seeds, the \
BallFinder against the truth, the checks, the first seed's calibrations), DIR/report.md (the tables; for \
the first seed each calibration's parameters in the paper's layout with standard deviations beside the \
truth), DIR/residuals_*.svg (the paper's Figure 3), DIR/overlay_*.png (Figure 2: a training pose's depth \
image with the ball predicted before (blue) and after (green) calibration and detected (red)), \
DIR/votes_*.png (Figure 4), DIR/table6.svg for a sweep.\n\nExample:\n  handeye run scenarios/robonaut_table1.json --out out/robonaut"
)]
pub struct RunArgs {
    /// The scenario file.
    scenario: PathBuf,
    /// Output directory (default: out/<scenario name>).
    #[arg(long)]
    out: Option<PathBuf>,
    #[arg(long, help = SEEDS_HELP)]
    seeds: Option<String>,
    /// Every calibration's weighting instead of the default: `estimated`, `finder` or
    /// `isotropic:MM` (as `handeye suite --weighting`).
    #[arg(long)]
    weighting: Option<String>,
    /// Exit 0 even when checks could not be judged (as `handeye suite --allow-unjudged`).
    #[arg(long)]
    allow_unjudged: bool,
    /// No progress output.
    #[arg(long, short)]
    quiet: bool,
}

/// Runs `handeye run`.
pub fn run_one(args: RunArgs) -> CliResult {
    let sc = Scenario::load(&args.scenario).map_err(|e| anyhow::Error::msg(e.to_string()))?;
    let seeds = parse_seeds(args.seeds.as_deref(), &sc)?;
    let out = args
        .out
        .clone()
        .unwrap_or_else(|| PathBuf::from("out").join(&sc.file.name));
    std::fs::create_dir_all(&out)
        .map_err(|e| anyhow::Error::msg(format!("cannot create {}: {e}", out.display())))?;
    let weighting = args.weighting.as_deref().map(parse_weighting).transpose()?;
    let progress = Progress::new(args.quiet);
    let p = |n: &str, i: usize, t: usize| progress.update(n, i, t);
    let opts = RunOptions {
        progress: &p,
        weighting,
        ..RunOptions::quiet()
    };
    let (r, data) =
        run_seeds(&sc, &seeds, &opts, true).map_err(|e| anyhow::Error::msg(e.to_string()))?;
    progress.finish();
    let first = &r.per_seed[0];
    let sc0 = sc.for_seed(first.seed)?;
    let data = data.expect("kept for the first seed");
    let md = handeye::report::scenario::write_report(&sc0, &r, first, &data, &out)?;
    let cals: serde_json::Map<String, serde_json::Value> = first
        .experiments
        .iter()
        .filter_map(|(k, o)| {
            o.calibration
                .as_ref()
                .map(|c| (k.clone(), serde_json::to_value(c).expect("serialises")))
        })
        .collect();
    let json = serde_json::json!({"scenario": r, "first_seed": first.seed, "calibrations": cals});
    let mut text = serde_json::to_string_pretty(&json)?;
    text.push('\n');
    write_atomic(&out.join("report.json"), text.as_bytes())?;
    write_atomic(&out.join("report.md"), md.as_bytes())?;
    emit(&format!(
        "{}\nwrote {}/report.md, report.json and plots\n",
        table(&r),
        out.display()
    ))?;
    verdict(&[Judged::from(&r)], args.allow_unjudged)
}

/// Arguments of `handeye sweep`.
#[derive(clap::Args, Debug)]
#[command(
    after_help = "Runs the scenario's training-set sweep (the paper's Table 6) on its seeds: for each \
size, TRIALS random training sets from the pool per seed, each calibrated and tested on the held-out \
set.\n\nExamples:\n  handeye sweep scenarios/jpl_table6.json\n  \
handeye sweep scenarios/jpl_table6.json --sizes 1,2,3,5,8 --trials 50 --seeds 4 --json sweep.json"
)]
pub struct SweepArgs {
    /// The scenario file (it must have a `sweep`).
    scenario: PathBuf,
    /// Training-set sizes (default: the file's).
    #[arg(long, value_delimiter = ',')]
    sizes: Option<Vec<usize>>,
    /// Draws per size (default: the file's).
    #[arg(long)]
    trials: Option<usize>,
    #[arg(long, help = SEEDS_HELP)]
    seeds: Option<String>,
    /// Write the sweep over seeds as JSON.
    #[arg(long)]
    json: Option<PathBuf>,
    /// Also write the curve as SVG.
    #[arg(long)]
    svg: Option<PathBuf>,
    /// No progress output.
    #[arg(long, short)]
    quiet: bool,
}

/// Runs `handeye sweep`.
pub fn run_sweep_cmd(args: SweepArgs) -> CliResult {
    let sc = Scenario::load(&args.scenario).map_err(|e| anyhow::Error::msg(e.to_string()))?;
    let Some(spec) = sc.file.sweep.clone() else {
        return Err(anyhow::Error::msg(format!(
            "{}: the scenario has no `sweep` section",
            args.scenario.display()
        )));
    };
    if args.trials == Some(0) {
        return Err(anyhow::Error::msg("--trials must be at least 1"));
    }
    let seeds = parse_seeds(args.seeds.as_deref(), &sc)?;
    let sizes = args.sizes.clone().unwrap_or_else(|| spec.sizes.clone());
    let trials = args.trials.unwrap_or(spec.trials);
    let progress = Progress::new(args.quiet);
    let p = |n: &str, i: usize, t: usize| progress.update(n, i, t);
    let opts = RunOptions {
        progress: &p,
        sweep: Some((&sizes, trials)),
        ..RunOptions::quiet()
    };
    let (r, _) = run_seeds(&sc, &seeds, &opts, false)
        .map_err(|e| anyhow::Error::msg(format!("{}: sweep: {e}", args.scenario.display())))?;
    progress.finish();
    let sw = r.sweep.as_ref().expect("the scenario has a sweep");
    emit(&sweep_table(&sc.file.name, sw))?;
    if let Some(p) = &args.json {
        let mut t =
            serde_json::to_string_pretty(&serde_json::json!({"seeds": r.seeds, "sweep": sw}))?;
        t.push('\n');
        write_atomic(p, t.as_bytes())?;
    }
    if let Some(p) = &args.svg {
        handeye::report::plots::sweep_svg(p, &format!("{}: training-set sweep", sc.file.name), sw)?;
    }
    Ok(ExitCode::SUCCESS)
}

/// Prints the JSON Schema of scenario files (for editors: `"$schema"` or a settings mapping).
pub fn schema() -> CliResult {
    let s = schemars::schema_for!(handeye::scenario::ScenarioFile);
    let mut text = serde_json::to_string_pretty(&s)?;
    text.push('\n');
    emit(&text)?;
    Ok(ExitCode::SUCCESS)
}

/// Arguments of `handeye fit-budget`.
#[derive(clap::Args, Debug)]
#[command(
    after_help = "Fits one scale of the world to one number of the paper: the unmodeled-error budget \
(world.unmodeled.scale) or the truth generator (truth.scale), so that one row's median over seeds is the \
paper's value. Every other row is then a prediction. Prints each step and the scale to write into the \
scenario file.\n\nExamples:\n  handeye fit-budget scenarios/robonaut_table1.json --row 'Exp. 1 / Full (Tbl. 3) / DS1' --target-mm 18.5\n  \
handeye fit-budget scenarios/jpl_table6.json --knob truth --row 'sweep baseline on novel' --target-mm 15.26"
)]
pub struct FitBudgetArgs {
    /// The scenario file.
    scenario: PathBuf,
    /// The row: `experiment / label / test`, `sweep: N training poses` or `sweep baseline on TEST`.
    #[arg(long)]
    row: String,
    /// The paper's value of that row, mm.
    #[arg(long)]
    target_mm: f64,
    /// Which scale.
    #[arg(long, value_enum, default_value = "unmodeled")]
    knob: handeye::scenario::fit::Knob,
    #[arg(long, help = SEEDS_HELP)]
    seeds: Option<String>,
    /// The bracket's low end.
    #[arg(long, default_value_t = 0.25)]
    lo: f64,
    /// The bracket's high end.
    #[arg(long, default_value_t = 4.0)]
    hi: f64,
    /// Bisection steps after the bracket's two ends.
    #[arg(long, default_value_t = 10)]
    iterations: usize,
    /// No progress output.
    #[arg(long, short)]
    quiet: bool,
}

/// Runs `handeye fit-budget`.
pub fn run_fit_budget(args: FitBudgetArgs) -> CliResult {
    let sc = Scenario::load(&args.scenario).map_err(|e| anyhow::Error::msg(e.to_string()))?;
    let seeds = parse_seeds(args.seeds.as_deref(), &sc)?;
    if !args.target_mm.is_finite() || args.target_mm <= 0.0 {
        return Err(anyhow::Error::msg("--target-mm must be a positive number"));
    }
    let row = handeye::scenario::fit::fit_subject(&args.row)
        .map_err(|e| anyhow::Error::msg(format!("--row: {e}")))?;
    let progress = Progress::new(args.quiet);
    let p = |n: &str, i: usize, t: usize| progress.update(n, i, t);
    let opts = RunOptions {
        progress: &p,
        ..RunOptions::quiet()
    };
    let fit = handeye::scenario::fit::fit_scale(
        &sc,
        args.knob,
        &row,
        args.target_mm,
        &seeds,
        (args.lo, args.hi),
        args.iterations,
        &opts,
        &|s| {
            progress.finish();
            eprintln!("scale {:.4}: {:.3} mm", s.scale, s.value_mm);
        },
    )
    .map_err(|e| anyhow::Error::msg(format!("{}: {e}", args.scenario.display())))?;
    progress.finish();
    emit(&format!(
        "{}: `{}` is {:.3} mm (target {:.3}) over {} seeds at {} scale {:.4}\n",
        sc.file.name,
        args.row,
        fit.value_mm,
        args.target_mm,
        seeds.len(),
        match args.knob {
            handeye::scenario::fit::Knob::Unmodeled => "world.unmodeled",
            handeye::scenario::fit::Knob::Truth => "truth",
        },
        fit.scale
    ))?;
    Ok(ExitCode::SUCCESS)
}
