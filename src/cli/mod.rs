//! The command-line interface: the binary's own module (not the library's), called by
//! `src/main.rs`. Every subcommand is a function here over the library; what a library user
//! would need (parsers, defaults, the runner) lives in the library.
//!
//! Exit codes: 0 success, 1 a check failed (a suite expectation; an improvement beyond a baseline's
//! tolerance, which makes it stale; or a check not judged, unless `--allow-unjudged`), 2 bad input or
//! a run that could not be carried out (the message on stderr says which file or field and how to fix
//! it).

mod calibrate;
mod data;
mod detect;
mod export;
mod find_ball;
mod fk;
mod import_bag;
mod import_urdf;
mod plan;
mod progress;
mod reregister;
mod sessions;
mod simulate;
mod stereo;
mod suite;
mod view;

use clap::{Parser, Subcommand};
use std::process::ExitCode;

/// Result of a subcommand: the exit code on success, or the error reported on stderr before
/// exiting with code 2 (the library's errors already name the file, field or pose in their own
/// message, so only the outermost is printed).
pub type CliResult = anyhow::Result<ExitCode>;

/// Writes a command's result to stdout. A reader that went away (`handeye ... | head`) ends the
/// output quietly instead of panicking as `println!` would.
pub fn emit(text: &str) -> anyhow::Result<()> {
    use std::io::Write;
    let mut out = std::io::stdout().lock();
    match out.write_all(text.as_bytes()).and_then(|_| out.flush()) {
        Ok(()) => Ok(()),
        Err(e) if e.kind() == std::io::ErrorKind::BrokenPipe => Ok(()),
        Err(e) => Err(anyhow::Error::msg(format!("cannot write to stdout: {e}"))),
    }
}

/// [`emit`] for JSON, pretty-printed with a final newline.
pub fn emit_json(v: &serde_json::Value) -> anyhow::Result<()> {
    emit(&(serde_json::to_string_pretty(v)? + "\n"))
}

#[derive(Parser, Debug)]
#[command(
    name = "handeye",
    version,
    about = "Hand-eye calibration of robot arms against their own stereo eyes",
    long_about = "Hand-eye calibration of robot arms against their own stereo eyes, after Nickels, \
Huber & DiCicco, \"Hand-Eye Calibration Using Active Vision\" (NASA Robonaut, JPL modular \
manipulator), with a simulation-backed test harness.\n\nUnits: metres and radians unless a flag \
or a file says otherwise (robot files declare their own units).",
    after_help = "Examples:\n  handeye suite\n  handeye fk --robot robots/robonaut_unit_a.json --chain arm --joints 0,0,0,0,0,0,0\n  \
handeye fk --robot robots/robonaut_unit_a.json --set full_ds1 --arm 10,-80,0,-60,0,0,0 --head 0,0,0 --deg"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Run the bundled scenario suites (the main job) and check their expectations.
    Suite(suite::SuiteArgs),
    /// Run the BallFinder over a dataset's depth images and write detections.json.
    Detect(detect::DetectArgs),
    /// Export parameters: a new set of the robot file, URDF, the paper's table.
    Export(export::ExportArgs),
    /// Join the files of `handeye suite --shard I/N` into the suite's tables, JSON, JUnit and verdict.
    Merge(suite::MergeArgs),
    /// Run one scenario and write its report, tables and plots.
    Run(suite::RunArgs),
    /// Run a scenario's training-set sweep (Table 6).
    Sweep(suite::SweepArgs),
    /// Print the JSON Schema of scenario files.
    Schema,
    /// Forward kinematics of a robot file: a chain's pose, or the fixture as the eye sees it.
    Fk(fk::FkArgs),
    /// Calibrate a robot from a dataset or CSV log (daily: joint offsets; full: every DH parameter).
    Calibrate(calibrate::CalibrateArgs),
    /// Mean, RMS and max distance between predicted and measured fixture on a dataset.
    Evaluate(calibrate::EvaluateArgs),
    /// Keep a calibration's kinematics, refit the camera and target frames on a session, and score
    /// each pose left out (leave-one-out re-registration).
    Reregister(reregister::ReregisterArgs),
    /// Calibrate over several sessions: the kinematics shared, per session what it changes (the
    /// target re-grasped, a joint's zero after a power cycle, the camera moved).
    Sessions(sessions::SessionsArgs),
    /// Write a scenario's simulated datasets (joint logs, depth images, truth) to disk.
    Simulate(simulate::SimulateArgs),
    /// Find the calibration ball in a depth image (the paper's BallFinder, or the default).
    FindBall(find_ball::FindBallArgs),
    /// Choose the poses that calibrate the robot best (active pose planning), as a CSV to run.
    Plan(plan::PlanArgs),
    /// Read a ROS 2 bag (MCAP): joint states, depth images and camera info, paired into a dataset.
    ImportBag(import_bag::ImportBagArgs),
    /// Convert a URDF's chain (and optionally its head and camera) into a modified-DH robot file.
    ImportUrdf(import_urdf::ImportUrdfArgs),
    /// Match a rectified stereo pair (semi-global block matching, as OpenCV's StereoSGBM).
    Stereo(stereo::StereoArgs),
    /// Fit one scale of a scenario's world (its error budget, or its truth) to one paper value.
    FitBudget(suite::FitBudgetArgs),
    /// Write an MCAP file for Foxglove: per pose the rig's frames, the measured and predicted
    /// targets before and after a calibration, and the depth clouds.
    View(view::ViewArgs),
}

/// Parses `std::env::args`, runs the subcommand, prints errors, returns the exit code.
pub fn main() -> ExitCode {
    let cli = match Cli::try_parse() {
        Ok(c) => c,
        Err(e) => {
            let _ = e.print();
            return if e.use_stderr() {
                ExitCode::from(2)
            } else {
                ExitCode::SUCCESS
            };
        }
    };
    let result = match cli.command {
        Command::Suite(a) => suite::run_suite(a),
        Command::Merge(a) => suite::run_merge(a),
        Command::Run(a) => suite::run_one(a),
        Command::Detect(a) => detect::run(a),
        Command::Export(a) => export::run(a),
        Command::Sweep(a) => suite::run_sweep_cmd(a),
        Command::Schema => suite::schema(),
        Command::Fk(a) => fk::run(a),
        Command::Calibrate(a) => calibrate::run(a),
        Command::Evaluate(a) => calibrate::run_evaluate(a),
        Command::Reregister(a) => reregister::run(a),
        Command::Sessions(a) => sessions::run(a),
        Command::Simulate(a) => simulate::run(a),
        Command::FindBall(a) => find_ball::run(a),
        Command::FitBudget(a) => suite::run_fit_budget(a),
        Command::ImportUrdf(a) => import_urdf::run(a),
        Command::ImportBag(a) => import_bag::run(a),
        Command::Plan(a) => plan::run(a),
        Command::Stereo(a) => stereo::run(a),
        Command::View(a) => view::run(a),
    };
    match result {
        Ok(code) => code,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::from(2)
        }
    }
}
