//! `handeye suite`: every scenario, its tables beside the paper's, and the exit code CI reads.

use super::progress::Progress;
use super::{emit, CliError, CliResult};
use crate::io::write_atomic;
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
        s.push_str(&format!(
            "\nTable 6 (mm): baseline {:.2} (paper {})\n\n| training poses | draws | mean +- std, mm | min - max | paper, mm | |\n|---|---|---|---|---|---|\n",
            sw.baseline_mean_error_mm,
            sw.baseline_paper_mm.map(|p| format!("{p:.2}")).unwrap_or_else(|| "-".into())
        ));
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

fn xml_escape(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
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
