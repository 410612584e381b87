//! `handeye suite`: every scenario, its tables beside the paper's, and the exit code CI reads.

use super::progress::Progress;
use super::{emit, CliError, CliResult};
use crate::io::{write_atomic, xml_escape};
use crate::scenario::run::{run, ScenarioReport};
use crate::scenario::Scenario;
use std::path::PathBuf;
use std::process::ExitCode;

/// Arguments of `handeye suite`.
#[derive(clap::Args, Debug)]
#[command(
    after_help = "Runs the whole pipeline of every scenario: the simulated robot's depth maps, \
the BallFinder on each, the calibrations, the evaluations. Prints each scenario's table beside the \
paper's values; exits 1 if an expectation fails, 2 on bad input.\n\n\
Examples:\n  handeye suite\n  handeye suite scenarios/robonaut_table1.json --json out/suite.json --junit out/suite.xml"
)]
pub struct SuiteArgs {
    /// Scenario files or directories (default: scenarios/).
    paths: Vec<PathBuf>,
    /// Write the results as JSON.
    #[arg(long)]
    json: Option<PathBuf>,
    /// Write JUnit XML (one test case per row) for CI dashboards.
    #[arg(long)]
    junit: Option<PathBuf>,
    /// No progress output.
    #[arg(long, short)]
    quiet: bool,
}

/// The scenario files under `paths` (directories: their `*.json`, sorted).
pub fn scenario_files(paths: &[PathBuf]) -> Result<Vec<PathBuf>, CliError> {
    let mut found = Vec::new();
    for p in paths {
        if p.is_dir() {
            let entries = std::fs::read_dir(p)
                .map_err(|e| CliError(format!("cannot list {}: {e}", p.display())))?;
            let mut here: Vec<PathBuf> = entries
                .flatten()
                .map(|e| e.path())
                .filter(|p| p.extension().is_some_and(|x| x == "json"))
                .collect();
            here.sort();
            found.extend(here);
        } else if p.is_file() {
            found.push(p.clone());
        } else {
            return Err(CliError(format!(
                "{} does not exist: give scenario files or directories",
                p.display()
            )));
        }
    }
    if found.is_empty() {
        return Err(CliError("no scenario files (*.json) found".into()));
    }
    Ok(found)
}

/// Table 1's layout: one line per row, simulated beside the paper, in cm as the paper prints.
pub fn table(r: &ScenarioReport) -> String {
    let mut s = format!("## {} ({:.1} s)\n\n", r.name, r.wall_time_s);
    s.push_str(
        "| Exp. | DH set | Train | Test | poses | mean error, cm | paper, cm | expectation | |\n",
    );
    s.push_str("|---|---|---|---|---|---|---|---|---|\n");
    for row in &r.experiments {
        s.push_str(&format!(
            "| {} | {} | {} | {} | {} | {:.2} | {} | {} | {} |\n",
            row.name,
            row.label,
            row.train.as_deref().unwrap_or("-"),
            row.test,
            row.poses,
            row.mean_error_mm / 10.0,
            row.paper_mean_error_mm
                .map(|p| format!("{:.2}", p / 10.0))
                .unwrap_or_else(|| "-".into()),
            row.expectation.as_deref().unwrap_or("-"),
            if row.pass { "pass" } else { "**FAIL**" }
        ));
    }
    if let Some(sw) = &r.sweep {
        s.push('\n');
        s.push_str(&sweep_table("Table 6", sw));
    }
    if !r.detection.is_empty() {
        s.push_str("\nBallFinder: ");
        let parts: Vec<String> = r
            .detection
            .iter()
            .map(|(n, d)| {
                let missed = if d.not_found.is_empty() {
                    String::new()
                } else {
                    format!(
                        "; not found: {}",
                        d.not_found
                            .iter()
                            .map(|(k, v)| format!("{k} {v}"))
                            .collect::<Vec<_>>()
                            .join(", ")
                    )
                };
                format!(
                    "{n} {}/{} found, distance from the true centre mean {:.2} mm, max {:.2} mm{missed}",
                    d.found, d.frames, d.mean_error_mm, d.max_error_mm
                )
            })
            .collect();
        s.push_str(&parts.join("; "));
        s.push_str(
            " (the stereo head's own calibration error, which calibration absorbs, included)\n",
        );
    }
    s
}

/// JUnit XML: a test suite per scenario, a test case per row.
pub fn junit(reports: &[ScenarioReport]) -> String {
    let mut s = String::from(
        "<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n<testsuites name=\"handeye suite\">\n",
    );
    for r in reports {
        let failures = r.experiments.iter().filter(|e| !e.pass).count();
        s.push_str(&format!(
            "  <testsuite name=\"{}\" tests=\"{}\" failures=\"{failures}\" time=\"{:.3}\">\n",
            xml_escape(&r.name),
            r.experiments.len(),
            r.wall_time_s
        ));
        for e in &r.experiments {
            let name = format!("{} {} on {}", e.name, e.label, e.test);
            s.push_str(&format!(
                "    <testcase classname=\"{}\" name=\"{}\"",
                xml_escape(&r.name),
                xml_escape(&name)
            ));
            if e.pass {
                s.push_str("/>\n");
            } else {
                s.push_str(&format!(
                    ">\n      <failure message=\"{}\"/>\n    </testcase>\n",
                    xml_escape(&format!(
                        "mean error {:.2} mm; expected {}",
                        e.mean_error_mm,
                        e.expectation.as_deref().unwrap_or("-")
                    ))
                ));
            }
        }
        s.push_str("  </testsuite>\n");
    }
    s.push_str("</testsuites>\n");
    s
}

/// Runs `handeye suite`.
pub fn run_suite(args: SuiteArgs) -> CliResult {
    let paths = if args.paths.is_empty() {
        vec![PathBuf::from("scenarios")]
    } else {
        args.paths.clone()
    };
    let files = scenario_files(&paths)?;
    // Load them all first: a typo in the last file should not cost the first one's run.
    let scenarios: Vec<Scenario> = files
        .iter()
        .map(|f| Scenario::load(f).map_err(|e| CliError(e.to_string())))
        .collect::<Result<_, _>>()?;
    let progress = Progress::new(args.quiet);
    let mut reports = Vec::new();
    for sc in &scenarios {
        let r = run(sc, &|n, i, t| {
            progress.update(&format!("{}: {n}", sc.file.name), i, t)
        })
        .map_err(|e| CliError(e.to_string()))?;
        progress.finish();
        emit(&format!("{}\n", table(&r)))?;
        reports.push(r);
    }
    if let Some(p) = &args.json {
        let v = serde_json::json!({ "scenarios": reports });
        let mut text = serde_json::to_string_pretty(&v).expect("reports serialise");
        text.push('\n');
        write_atomic(p, text.as_bytes())?;
    }
    if let Some(p) = &args.junit {
        write_atomic(p, junit(&reports).as_bytes())?;
    }
    let failed: Vec<String> = reports
        .iter()
        .flat_map(|r| {
            r.experiments
                .iter()
                .filter(|e| !e.pass)
                .map(move |e| format!("{}: {} {} on {}", r.name, e.name, e.label, e.test))
        })
        .collect();
    if failed.is_empty() {
        emit(&format!("all {} scenario(s) pass\n", reports.len()))?;
        Ok(ExitCode::SUCCESS)
    } else {
        eprintln!(
            "{} expectation(s) failed:\n  {}",
            failed.len(),
            failed.join("\n  ")
        );
        Ok(ExitCode::from(1))
    }
}

/// Arguments of `handeye run`.
#[derive(clap::Args, Debug)]
#[command(
    after_help = "Writes DIR/report.json (the rows, the BallFinder's summary, every calibration), \
DIR/report.md (the tables, each calibration's parameters in the paper's layout with standard deviations \
beside the truth), DIR/residuals_*.svg (the paper's Figure 3), DIR/overlay_*.png (Figure 2: a training \
pose's depth image with the ball predicted before (blue) and after (green) calibration and detected (red)), \
DIR/table6.svg for a sweep.\n\nExample:\n  handeye run scenarios/robonaut_table1.json --out out/robonaut"
)]
pub struct RunArgs {
    /// The scenario file.
    scenario: PathBuf,
    /// Output directory (default: out/<scenario name>).
    #[arg(long)]
    out: Option<PathBuf>,
    /// No progress output.
    #[arg(long, short)]
    quiet: bool,
}

/// The sweep as the paper's Table 6: mean +- std per training-set size, in mm.
pub fn sweep_table(title: &str, sw: &crate::scenario::run::SweepReport) -> String {
    let mut s = format!(
        "{title} (mm): baseline {:.2} (paper {})\n\n| training poses | draws | mean +- std, mm | min - max | paper, mm | |\n|---|---|---|---|---|---|\n",
        sw.baseline_mean_error_mm,
        sw.baseline_paper_mm.map(|p| format!("{p:.2}")).unwrap_or_else(|| "-".into())
    );
    for row in &sw.rows {
        s.push_str(&format!(
            "| {} | {} | {:.2} +- {:.2} | {:.2} - {:.2} | {} | {} |\n",
            row.train_size,
            row.trials,
            row.mean_error_mm,
            row.std_mm,
            row.min_mm,
            row.max_mm,
            row.paper_mean_error_mm
                .map(|p| format!("{p:.2}"))
                .unwrap_or_else(|| "-".into()),
            if row.pass { "pass" } else { "**FAIL**" }
        ));
    }
    s
}

fn slug(s: &str) -> String {
    s.chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() {
                c.to_ascii_lowercase()
            } else {
                '_'
            }
        })
        .collect::<String>()
        .split('_')
        .filter(|p| !p.is_empty())
        .collect::<Vec<_>>()
        .join("_")
}

/// Runs `handeye run`.
pub fn run_one(args: RunArgs) -> CliResult {
    use crate::report::{calibration_markdown, figures, paper_table, plots};
    let sc = Scenario::load(&args.scenario).map_err(|e| CliError(e.to_string()))?;
    let out = args
        .out
        .clone()
        .unwrap_or_else(|| PathBuf::from("out").join(&sc.file.name));
    std::fs::create_dir_all(&out)
        .map_err(|e| CliError(format!("cannot create {}: {e}", out.display())))?;
    let progress = Progress::new(args.quiet);
    let (r, data) =
        crate::scenario::run::run_keeping_data(&sc, &|n, i, t| progress.update(n, i, t))
            .map_err(|e| CliError(e.to_string()))?;
    progress.finish();
    let mut md = table(&r);
    for e in &sc.file.experiments {
        let (Some(cal), Some(spec)) = (r.calibrations.get(&e.name), &e.calibrate) else {
            continue;
        };
        let tag = slug(&e.name);
        let day = &data.datasets[&spec.train].day;
        let truth = &sc.days[day];
        md.push_str(&format!(
            "\n## {}: {} calibration on {}\n\n",
            e.name,
            spec.mode.as_str(),
            spec.train
        ));
        md.push_str(
            &calibration_markdown(&sc.robot, cal)
                .replace("\n# ", "\n### ")
                .replacen("# ", "### ", 1),
        );
        md.push_str(&format!(
            "\n#### The truth ({day}; what the simulation knows)\n\n{}\n",
            paper_table(&sc.robot, truth, None)
        ));
        if let Some(set) = &e.paper_set {
            let p = sc
                .robot
                .params(Some(set))
                .map_err(|e| CliError(e.to_string()))?;
            md.push_str(&format!(
                "\n#### What the paper's calibration found (`{set}`)\n\n{}\n",
                paper_table(&sc.robot, p, None)
            ));
        }
        // The estimator against the truth: each free variable's error in its own standard deviations.
        let mut z: Vec<(String, f64, f64)> = cal
            .free
            .iter()
            .filter_map(|f| {
                let k = sc.robot.rig.param_index(&f.name)?;
                let err = f.value - truth.0[k];
                Some((f.name.clone(), err, err / f.std))
            })
            .filter(|x| x.2.is_finite())
            .collect();
        z.sort_by(|a, b| b.2.abs().total_cmp(&a.2.abs()));
        let within = z.iter().filter(|x| x.2.abs() <= 3.0).count();
        md.push_str(&format!(
            "\nRecovered minus truth: {within} of {} free variables within 3 standard deviations; largest: {}\n",
            z.len(),
            z.iter()
                .take(4)
                .map(|(n, e, zz)| format!("{n} {e:+.2e} ({zz:+.1} sd)"))
                .collect::<Vec<_>>()
                .join(", ")
        ));
        let svg = out.join(format!("residuals_{tag}.svg"));
        plots::residuals_svg(
            &svg,
            &format!(
                "{}: {} calibration on {} (Figure 3)",
                e.name,
                spec.mode.as_str(),
                spec.train
            ),
            &cal.train.per_pose,
        )?;
        md.push_str(&format!(
            "\n![residuals]({})\n",
            svg.file_name().unwrap_or_default().to_string_lossy()
        ));
        // Figure 2: the first measured training pose.
        if let (Some(o), Some(stereo)) = (data.observations[&spec.train].first(), sc.robot.stereo) {
            let frame = data.datasets[&spec.train]
                .frames
                .iter()
                .find(|f| f.pose.id == o.id);
            if let Some(map) = frame.and_then(|f| f.depth.as_ref()) {
                let k = stereo.intrinsics;
                let r_ball = sc.robot.fixture_radius;
                let mut img = figures::Rgb::from_depth(map);
                let before = sc
                    .robot
                    .rig
                    .fixture_in_eye(&r.starts[&e.name], &o.q_arm, &o.q_head);
                let after = sc
                    .robot
                    .rig
                    .fixture_in_eye(&cal.params.values, &o.q_arm, &o.q_head);
                if let Ok(b) = before {
                    img.ball(&k, &b, r_ball, [60, 120, 255]);
                }
                if let Ok(a) = after {
                    img.ball(&k, &a, r_ball, [40, 200, 60]);
                }
                img.ball(&k, &o.measured, r_ball, [255, 40, 40]);
                let png = out.join(format!("overlay_{tag}.png"));
                img.write_png(&png)?;
                // Figure 4: the BallFinder's view of the same frame, seeded as the run seeded it.
                if let Ok(b) = before {
                    if let Ok(d) =
                        crate::detect::find_ball(map, &k, r_ball, &b, &sc.finder_config())
                    {
                        let votes = out.join(format!("votes_{tag}.png"));
                        figures::ball_debug(
                            map,
                            &k,
                            r_ball,
                            &b,
                            d.center.as_ref(),
                            d.slice.as_ref(),
                        )
                        .write_png(&votes)?;
                        md.push_str(&format!(
                            "\n![votes]({}) the paper's Figure 4: the seed (blue), the ball found (red), and the Hough vote slice through the winner.\n",
                            votes.file_name().unwrap_or_default().to_string_lossy()
                        ));
                    }
                }
                md.push_str(&format!(
                    "\n![overlay]({}) pose {}: blue = predicted by the start parameters, green = by the calibrated ones, red = detected.\n",
                    png.file_name().unwrap_or_default().to_string_lossy(),
                    o.id
                ));
            }
        }
    }
    if let Some(sw) = &r.sweep {
        let svg = out.join("table6.svg");
        plots::sweep_svg(
            &svg,
            &format!("{}: held-out error against training-set size", r.name),
            sw,
        )?;
        md.push_str("\n![sweep](table6.svg)\n");
    }
    let cals: serde_json::Map<String, serde_json::Value> = r
        .calibrations
        .iter()
        .map(|(k, c)| {
            (
                k.clone(),
                serde_json::to_value(c).expect("a calibration serialises"),
            )
        })
        .collect();
    let json = serde_json::json!({"scenario": r, "calibrations": cals});
    let mut text = serde_json::to_string_pretty(&json).expect("serialises");
    text.push('\n');
    write_atomic(&out.join("report.json"), text.as_bytes())?;
    write_atomic(&out.join("report.md"), md.as_bytes())?;
    emit(&format!(
        "{}\nwrote {}/report.md, report.json and plots\n",
        table(&r),
        out.display()
    ))?;
    Ok(if r.pass() {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(1)
    })
}

/// Arguments of `handeye sweep`.
#[derive(clap::Args, Debug)]
#[command(
    after_help = "Runs the scenario's training-set sweep (the paper's Table 6): for each size, TRIALS \
random training sets from the pool, each calibrated and tested on the held-out set.\n\nExamples:\n  \
handeye sweep scenarios/jpl_table6.json\n  handeye sweep scenarios/jpl_table6.json --sizes 1,2,3,5,8 --trials 50 --json sweep.json"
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
    /// Write `{"baseline_mean_error_mm": b, "rows": [...]}` here.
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
    let mut sc = Scenario::load(&args.scenario).map_err(|e| CliError(e.to_string()))?;
    let Some(spec) = sc.file.sweep.clone() else {
        return Err(CliError(format!(
            "{}: the scenario has no `sweep` section",
            args.scenario.display()
        )));
    };
    if args.trials == Some(0) {
        return Err(CliError("--trials must be at least 1".into()));
    }
    // Measure once (the experiments too, so a sweep may start from their results), without
    // running the file's own sweep.
    sc.file.sweep = None;
    let progress = Progress::new(args.quiet);
    let (r, data) =
        crate::scenario::run::run_keeping_data(&sc, &|n, i, t| progress.update(n, i, t))
            .map_err(|e| CliError(e.to_string()))?;
    let (start, start_name) = match (&spec.start.set, &spec.start.result_of) {
        (Some(s), _) => (
            sc.robot
                .params(Some(s))
                .cloned()
                .map_err(|e| CliError(e.to_string()))?,
            s.clone(),
        ),
        (None, Some(x)) => (
            r.calibrations
                .get(x)
                .map(|c| c.params.values.clone())
                .ok_or_else(|| CliError(format!("sweep.start: no result of `{x}`")))?,
            x.clone(),
        ),
        _ => return Err(CliError("sweep.start: give `set` or `result_of`".into())),
    };
    let sizes = args.sizes.clone().unwrap_or_else(|| spec.sizes.clone());
    let trials = args.trials.unwrap_or(spec.trials);
    let rep = crate::scenario::run::run_sweep(
        &sc,
        &spec,
        &start,
        &start_name,
        &data.observations,
        Some((&sizes, trials)),
        &|n, i, t| progress.update(n, i, t),
    )
    .map_err(|e| CliError(format!("{}: sweep: {e}", args.scenario.display())))?;
    progress.finish();
    let text = sweep_table(&sc.file.name, &rep);
    emit(&text)?;
    if let Some(p) = &args.json {
        let v = serde_json::json!({
            "baseline_mean_error_mm": rep.baseline_mean_error_mm,
            "rows": rep.rows,
        });
        let mut t = serde_json::to_string_pretty(&v).expect("serialises");
        t.push('\n');
        write_atomic(p, t.as_bytes())?;
    }
    if let Some(p) = &args.svg {
        crate::report::plots::sweep_svg(p, &format!("{}: training-set sweep", sc.file.name), &rep)?;
    }
    let pass = rep.baseline_pass && rep.rows.iter().all(|r| r.pass);
    Ok(if pass {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(1)
    })
}

/// Prints the JSON Schema of scenario files (for editors: `"$schema"` or a settings mapping).
pub fn schema() -> CliResult {
    let s = schemars::schema_for!(crate::scenario::ScenarioFile);
    let mut text = serde_json::to_string_pretty(&s).expect("a schema serialises");
    text.push('\n');
    emit(&text)?;
    Ok(ExitCode::SUCCESS)
}
