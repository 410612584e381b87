//! `handeye simulate`: a scenario's datasets on disk, as a real robot would log them.

use super::progress::Progress;
use super::{emit, CliResult};
use crate::scenario::{export::write_datasets, model_mismatch, Measurement, Scenario};
use std::path::PathBuf;
use std::process::ExitCode;

/// Arguments of `handeye simulate`.
#[derive(clap::Args, Debug)]
#[command(
    after_help = "Writes, per dataset of the scenario, OUT/NAME/dataset.json (joint readings, camera), \
OUT/NAME/depth/ID.png (16-bit, millimetres, 0 = no data) and ID.tiff (32-bit float, metres, NaN = no data), \
and OUT/NAME/truth.json (true parameters, physical joints, true fixture: a real dataset lacks it). Prints the \
paper check: how far the model the robot aims with is from the truth, beside the paper's value.\n\n\
Example:\n  handeye simulate scenarios/robonaut_table1.json --out out/robonaut"
)]
pub struct SimulateArgs {
    /// Scenario file.
    scenario: PathBuf,
    /// Output directory.
    #[arg(long)]
    out: PathBuf,
    /// Skip the depth images (joint logs and truth only; fast).
    #[arg(long)]
    no_depth: bool,
    /// No progress output.
    #[arg(long, short)]
    quiet: bool,
}

/// Runs `handeye simulate`.
pub fn run(args: SimulateArgs) -> CliResult {
    let sc = Scenario::load(&args.scenario)?;
    let render = !args.no_depth && sc.file.measurement == Measurement::Depth;
    let progress = Progress::new(args.quiet);
    let t0 = std::time::Instant::now();
    let data = sc.simulate(render, &|n, i, t| progress.update(n, i, t))?;
    let sim_s = t0.elapsed().as_secs_f64();
    let dirs = write_datasets(&sc, &data, &args.out, &|n, i, t| {
        progress.update(&format!("write {n}"), i, t)
    })?;
    progress.finish();
    let mut text = format!(
        "{}: {} datasets in {} ({:.1} s to simulate{})\n\nThe paper check: mean distance between the fixture where the robot's model predicts it and where it truly is\n",
        sc.file.name,
        dirs.len(),
        args.out.display(),
        sim_s,
        if render { ", depth maps included" } else { ", no depth maps" }
    );
    for d in &sc.file.datasets {
        let ds = &data[&d.name];
        let m = model_mismatch(&sc.robot, &sc.aim_params(d), ds);
        let paper = d.paper_mismatch_mm;
        text.push_str(&format!(
            "  {:<6} {:>4} poses, truth {}, model `{}`: {:.2} cm{}\n",
            d.name,
            ds.frames.len(),
            d.day,
            d.aim_with,
            m * 100.0,
            paper
                .map(|p| format!(" (paper: {:.2} cm)", p / 10.0))
                .unwrap_or_default()
        ));
    }
    emit(&text)?;
    Ok(ExitCode::SUCCESS)
}
