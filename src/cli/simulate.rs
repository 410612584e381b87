//! `handeye simulate`: a scenario's datasets on disk, as a real robot would log them.

use super::progress::Progress;
use super::{emit, CliResult};
use handeye::scenario::run::{run_keeping_data, RunOptions};
use handeye::scenario::{export::write_datasets, model_mismatch, Measurement, Scenario};
use std::path::PathBuf;
use std::process::ExitCode;

/// Arguments of `handeye simulate`.
#[derive(clap::Args, Debug)]
#[command(
    after_help = "Runs the scenario's timeline on one world seed (a dataset aimed with an earlier \
experiment's result needs that experiment's calibration) and writes, per dataset, OUT/NAME/dataset.json \
(joint readings, camera), OUT/NAME/depth/ID.png (16-bit, millimetres, 0 = no data) and ID.tiff (32-bit \
float, metres, NaN = no data), and OUT/NAME/truth.json (true parameters, physical joints, true fixture: \
a real dataset lacks it). Prints the paper check: how far the model the robot aimed with is from the \
truth, beside the paper's value.\n\n\
Example:\n  handeye simulate scenarios/robonaut_table1.json --out out/robonaut"
)]
pub struct SimulateArgs {
    /// Scenario file.
    scenario: PathBuf,
    /// Output directory.
    #[arg(long)]
    out: PathBuf,
    /// The world seed (default: the scenario's first).
    #[arg(long)]
    seed: Option<u64>,
    /// No progress output.
    #[arg(long, short)]
    quiet: bool,
}

/// Runs `handeye simulate`.
pub fn run(args: SimulateArgs) -> CliResult {
    let sc = Scenario::load(&args.scenario)?;
    let sc = match args.seed {
        Some(s) => sc.for_seed(s)?,
        None => sc,
    };
    if sc.file.measurement != Measurement::Depth {
        return Err(anyhow::Error::msg(format!(
            "{}: `measurement: points` has no depth images to write",
            args.scenario.display()
        )));
    }
    let progress = Progress::new(args.quiet);
    let t0 = std::time::Instant::now();
    let p = |n: &str, i: usize, t: usize| progress.update(n, i, t);
    let opts = RunOptions {
        progress: &p,
        ..RunOptions::quiet()
    };
    let (_, data) = run_keeping_data(&sc, &opts)?;
    let sim_s = t0.elapsed().as_secs_f64();
    let dirs = write_datasets(&sc, &data.datasets, &args.out, &|n, i, t| {
        progress.update(&format!("write {n}"), i, t)
    })?;
    progress.finish();
    let mut text = format!(
        "{}: seed {}, {} datasets in {} ({:.1} s to run, {:.1} s in all)\n\nThe paper check: mean distance between the fixture where the robot's model predicts it and where it truly is \
         (the truth, which only a simulation knows: no measurement in it; `calibrate`'s \"before\" row is measured minus \
         predicted on a dataset's poses, the finder's error included; the suite's \"workspace error (truth)\" is this \
         distance on held-out poses)\n",
        sc.file.name,
        sc.seed,
        dirs.len(),
        args.out.display(),
        sim_s,
        t0.elapsed().as_secs_f64()
    );
    for d in &sc.file.datasets {
        let ds = &data.datasets[&d.name];
        let m = model_mismatch(&sc.robot, &data.aimed_with[&d.name], ds);
        text.push_str(&format!(
            "  {:<6} {:>4} poses, truth {}, model `{}`: {:.2} cm{}\n",
            d.name,
            ds.frames.len(),
            d.day,
            d.aim_with.describe(),
            m * 100.0,
            d.paper_mismatch_mm
                .map(|p| format!(" (paper: {:.2} cm)", p / 10.0))
                .unwrap_or_default()
        ));
    }
    emit(&text)?;
    Ok(ExitCode::SUCCESS)
}
