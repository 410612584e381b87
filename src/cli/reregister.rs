//! `handeye reregister`: the kinematics of a calibration kept, the camera in the head and the
//! target on the hand refitted on a session, each pose predicted by the frames refitted without it.

use super::data::{load_observations, start_params};
use super::{emit, CliResult};
use handeye::calib::reregister::reregister;
use handeye::calib::{CalibOptions, Extras, Weighting};
use handeye::io::write_atomic;
use handeye::robot::Robot;
use std::path::PathBuf;
use std::process::ExitCode;

/// Arguments of `handeye reregister`.
#[derive(clap::Args, Debug)]
#[command(
    after_help = "Scores what a calibration carries over to a session it never saw: its \
kinematics (joint offsets, DH lengths) are kept, and the frames a new session changes (the camera \
in the head, the target re-grasped on the hand) are refitted on that session's poses. Each pose is \
then predicted by the frames refitted on the others (leave-one-out; each fold starts from the fit \
on all poses, and its minimum is over the others). Prints the refit's RMS, every left-out error and \
their RMS (FIGAROH's leave-one-out re-registered position RMSE).\n\nExamples:\n  \
handeye calibrate --robot robots/tiago_head_camera.json --data fixtures/tiago/logs/2023-11-27-center.csv \\\n    \
--mode daily --fixture --camera-mount --out out/tiago/center.json\n  \
handeye reregister --robot robots/tiago_head_camera.json --start out/tiago/center.json \\\n    \
--data fixtures/tiago/logs/2023-11-27-topleft.csv --out out/tiago/topleft.json"
)]
pub struct ReregisterArgs {
    /// Robot file.
    #[arg(long)]
    robot: PathBuf,
    /// The kinematics to keep: a parameter set of the robot file, or a calibration result
    /// (RESULT.json). Default: the robot file's default set.
    #[arg(long)]
    start: Option<String>,
    /// The session: a dataset directory or a CSV log.
    #[arg(long)]
    data: PathBuf,
    /// Refit only the camera frame (the target point on the hand kept).
    #[arg(long, conflicts_with = "fixture_only")]
    camera_only: bool,
    /// Refit only the target point on the hand (the camera frame kept).
    #[arg(long)]
    fixture_only: bool,
    /// CSV joint columns are in degrees.
    #[arg(long)]
    deg: bool,
    /// Ignore measured target rotations (refit the target's position only). With rotations in
    /// the data the target's whole frame on the hand is refitted.
    #[arg(long)]
    positions_only: bool,
    /// Measured rotations weigh this many mrad per mm of a pose's position standard deviation.
    #[arg(long, default_value_t = 2.0, conflicts_with = "positions_only")]
    rotation_mrad_per_mm: f64,
    /// Measurement standard deviation where the data gives no covariance, mm.
    #[arg(long, default_value_t = handeye::calib::DEFAULT_FALLBACK_SIGMA_M * 1e3)]
    sigma_mm: f64,
    /// Write the re-registration (JSON: the refit on all poses and every left-out error).
    #[arg(long)]
    out: Option<PathBuf>,
}

/// Runs `handeye reregister`.
pub fn run(args: ReregisterArgs) -> CliResult {
    let robot = Robot::load(&args.robot)?;
    let (params, name) = start_params(&robot, args.start.as_deref())?;
    let (obs, skipped) = load_observations(&robot, &args.data, args.deg, &params)?;
    // Measured rotations weigh in where the target's frame is refitted with them (not with
    // --camera-only: its rotation on the hand is not known beforehand).
    let rotations =
        !args.positions_only && !args.camera_only && obs.iter().any(|o| o.rotation.is_some());
    let frames = Extras {
        fixture: !args.camera_only,
        fixture_rotation: !args.camera_only && rotations,
        camera_mount: !args.fixture_only,
        ..Extras::default()
    };
    if !(args.sigma_mm > 0.0 && args.sigma_mm.is_finite()) {
        return Err(anyhow::Error::msg(
            "--sigma-mm must be a positive number of millimetres",
        ));
    }
    let opts = CalibOptions {
        weighting: Weighting::CovariancePlusModel {
            fallback_sigma: args.sigma_mm * 1e-3,
            model_sigma: None,
        },
        rotation_rad_per_m: super::calibrate::rotation_weight(
            !rotations,
            args.rotation_mrad_per_mm,
        )?,
        ..CalibOptions::default()
    };
    let r = reregister(&robot, &params, &obs, &frames, &opts)?;
    let mut text = format!(
        "re-registered {} of {} on {} ({} poses{}): kinematics of `{name}` kept, refitted {}\n",
        robot.rig.name(),
        args.robot.display(),
        args.data.display(),
        r.left_out.len(),
        if skipped.is_empty() {
            String::new()
        } else {
            format!(", {} skipped", skipped.len())
        },
        r.fit
            .free
            .iter()
            .map(|f| f.name.as_str())
            .collect::<Vec<_>>()
            .join(", ")
    );
    text.push_str(&format!(
        "refit on every pose: RMS {:.2} mm\nleft out, predicted by the frames refitted on the others (mm):\n",
        r.fit_rms_m * 1e3
    ));
    for l in &r.left_out {
        match l.rotation_error_rad {
            Some(a) => text.push_str(&format!(
                "  {:<12} {:8.2}   {:7.1} mrad\n",
                l.id,
                l.error_m * 1e3,
                a * 1e3
            )),
            None => text.push_str(&format!("  {:<12} {:8.2}\n", l.id, l.error_m * 1e3)),
        }
    }
    text.push_str(&format!(
        "leave-one-out re-registered RMSE: {:.2} mm\n",
        r.loo_rmse_m * 1e3
    ));
    if let Some(a) = r.loo_rotation_rms_rad {
        text.push_str(&format!(
            "leave-one-out rotation RMS: {:.1} mrad\n",
            a * 1e3
        ));
    }
    for w in &r.fit.warnings {
        text.push_str(&format!("note: {w}\n"));
    }
    emit(&text)?;
    if let Some(p) = &args.out {
        let mut json = serde_json::to_string_pretty(&r)?;
        json.push('\n');
        write_atomic(p, json.as_bytes())?;
        eprintln!("wrote {}", p.display());
    }
    Ok(ExitCode::SUCCESS)
}
