//! `handeye detect`: the BallFinder over a dataset, writing `detections.json`.

use super::data::start_params;
use super::{emit, CliResult};
use handeye::detect::dataset::detect_dataset;
use handeye::detect::{FinderConfig, Preset};
use handeye::io::{write_json, Dataset};
use handeye::robot::Robot;
use std::path::PathBuf;
use std::process::ExitCode;

/// Arguments of `handeye detect`.
#[derive(clap::Args, Debug)]
#[command(
    after_help = "Seeds the BallFinder at each pose's kinematic prediction with --start (a set of \
the robot file or a calibration result), runs it on the pose's depth image and writes detections.json \
(into the dataset directory, or --out DIR). Poses it could not measure are listed with the reason; \
`handeye calibrate` skips them. Exits 1 when no pose is measured (the file is still written).\n\nExamples:\n  handeye detect out/robonaut_table1/DS1 --robot robots/robonaut_unit_a.json --start as_designed\n  \
handeye detect my_log --robot my_arm.json --preset paper --out my_log/paper"
)]
pub struct DetectArgs {
    /// The dataset directory (holding dataset.json).
    dataset: PathBuf,
    /// The robot file.
    #[arg(long)]
    robot: PathBuf,
    /// Parameters to predict the ball with: a set name or a calibration result (.json).
    #[arg(long)]
    start: Option<String>,
    /// The paper's finder or the default.
    #[arg(long, value_enum, default_value = "default")]
    preset: Preset,
    /// The stereo matcher's window, px (its noise is correlated over it: the reported covariance
    /// assumes a box of this size; default: the dataset's camera record, else the robot file's,
    /// else 1; at most 64).
    #[arg(long)]
    matcher_window_px: Option<f64>,
    /// Where to write detections.json (default: the dataset directory).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Also write a PLY point cloud per pose into this directory: the depth map's points, the
    /// detected centre (red) and the predicted one (blue), for MeshLab or CloudCompare.
    #[arg(long)]
    ply: Option<PathBuf>,
}

/// Runs `handeye detect`.
pub fn run(args: DetectArgs) -> CliResult {
    let robot = Robot::load(&args.robot)?;
    let (params, name) = start_params(&robot, args.start.as_deref())?;
    let ds = Dataset::load(&args.dataset)?;
    // The camera as the dataset describes it (else the robot file): its matcher's window and
    // software, which the finder models; a window given here overrides it.
    let camera = ds
        .index
        .camera
        .map(|c| c.stereo())
        .or(robot.stereo)
        .map(|s| FinderConfig::for_camera(&s))
        .unwrap_or_default();
    let cfg = FinderConfig {
        preset: args.preset,
        noise_correlation_px: args
            .matcher_window_px
            .unwrap_or(camera.noise_correlation_px),
        ..camera
    };
    cfg.validate()
        .map_err(|m| anyhow::Error::msg(format!("finder: {m}")))?;
    let det = detect_dataset(&ds, &robot, &params, &cfg)?;
    let dir = args.out.clone().unwrap_or_else(|| ds.dir.clone());
    std::fs::create_dir_all(&dir)
        .map_err(|e| anyhow::Error::msg(format!("cannot create {}: {e}", dir.display())))?;
    let file = dir.join("detections.json");
    write_json(&file, &det)?;
    let missed: Vec<String> = det
        .poses
        .iter()
        .filter(|p| !p.found)
        .map(|p| format!("  {}: {}", p.id, p.reason.as_deref().unwrap_or("?")))
        .collect();
    let mut text = format!(
        "{} of {} poses measured (seeded from `{name}`); wrote {}\n",
        det.poses.len() - missed.len(),
        det.poses.len(),
        file.display()
    );
    if !missed.is_empty() {
        text.push_str(&format!("not measured:\n{}\n", missed.join("\n")));
    }
    emit(&text)?;
    if let Some(dir) = &args.ply {
        let n = handeye::io::ply::write_clouds(&ds, &det, &robot, &params, dir)?;
        emit(&format!(
            "wrote {n} PLY point clouds to {}\n",
            dir.display()
        ))?;
    }
    if !det.poses.is_empty() && missed.len() == det.poses.len() {
        // Nothing to calibrate with: a run that measured nothing is not a success.
        eprintln!(
            "error: no pose measured: the finder found no ball near where `{name}` predicts it in any \
             depth map. Check the camera's pose in the robot file (head.mount, head.camera: a URDF import \
             without a head puts the camera at the body origin), the depth images' units and intrinsics \
             (dataset.json), and the ball's radius; `--ply DIR` writes each depth map with the prediction \
             marked (blue) to look at."
        );
        return Ok(ExitCode::from(1));
    }
    Ok(ExitCode::SUCCESS)
}
