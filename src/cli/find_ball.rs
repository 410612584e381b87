//! `handeye find-ball`: the BallFinder on one depth image.

use super::{emit, emit_json, CliResult};
use handeye::detect::{find_ball, Detection, FinderConfig, Preset};
use handeye::io::read_depth;
use handeye::report::figures::ball_debug;
use handeye::robot::Intrinsics;
use nalgebra::Vector3;
use std::path::PathBuf;
use std::process::ExitCode;

/// Arguments of `handeye find-ball`.
#[derive(clap::Args, Debug)]
#[command(
    allow_negative_numbers = true,
    after_help = "Depth images: 16-bit PNG in millimetres (0 = no data) or 32-bit float TIFF in metres \
(NaN = no data). Camera convention: OpenCV (x right, y down, z forward; pixel (u, v) = (column, row)); the \
seed is where the kinematics predicts the ball, in metres in the camera frame.\n\n\
Examples:\n  handeye find-ball --depth out/robonaut/DS1/depth/0000.png --intrinsics 525,525,319.5,239.5 \\\n    \
--radius-m 0.0381 --seed 0.05,0.08,0.75 --matcher-window-px 9 --json\n  \
handeye find-ball --depth frame.tiff --intrinsics 400,400,319.5,239.5 --radius-m 0.025 --seed 0,0,0.8 \\\n    \
--matcher-window-px 1 --preset paper --debug-image vote.png"
)]
pub struct FindBallArgs {
    /// Depth image (.png in mm or .tiff in m).
    #[arg(long)]
    depth: PathBuf,
    /// fx,fy,cx,cy in pixels.
    #[arg(long, value_delimiter = ',', allow_hyphen_values = true)]
    intrinsics: Vec<f64>,
    /// Ball radius, m.
    #[arg(long)]
    radius_m: f64,
    /// Seed x,y,z in the camera frame, m.
    #[arg(long, value_delimiter = ',', allow_hyphen_values = true)]
    seed: Vec<f64>,
    /// The paper's finder or the default.
    #[arg(long, value_enum, default_value = "default")]
    preset: Preset,
    /// The stereo matcher's window, px: its noise is correlated over it, and the reported
    /// covariance assumes a box of this size (at most 64). Required, because it sets the
    /// covariance: SGBM's blockSize for a stereo head (the robot file's
    /// `stereo.matcher_window_px`, which `detect` reads), 1 for a sensor whose pixels' errors are
    /// independent.
    #[arg(long)]
    matcher_window_px: f64,
    /// Print JSON.
    #[arg(long)]
    json: bool,
    /// Write the paper's Figure 4: the depth image with the ball drawn on it and the vote slice.
    #[arg(long)]
    debug_image: Option<PathBuf>,
}

/// Runs `handeye find-ball`.
pub fn run(args: FindBallArgs) -> CliResult {
    let [fx, fy, cx, cy] = args.intrinsics[..] else {
        return Err(anyhow::Error::msg(format!(
            "--intrinsics: give fx,fy,cx,cy (4 numbers), got {}",
            args.intrinsics.len()
        )));
    };
    let [sx, sy, sz] = args.seed[..] else {
        return Err(anyhow::Error::msg(format!(
            "--seed: give x,y,z (3 numbers), got {}",
            args.seed.len()
        )));
    };
    let map = read_depth(&args.depth)?;
    let k = Intrinsics {
        width: map.width,
        height: map.height,
        fx,
        fy,
        cx,
        cy,
    };
    // The image carries its size, so a contradiction shows as a principal point outside it (the
    // intrinsics of another resolution).
    if !(0.0..=k.width as f64).contains(&cx) || !(0.0..=k.height as f64).contains(&cy) {
        return Err(anyhow::Error::msg(format!(
            "--intrinsics: the principal point ({cx}, {cy}) lies outside the {}x{} image {}: are \
             these the intrinsics of another resolution?",
            k.width,
            k.height,
            args.depth.display()
        )));
    }
    let cfg = FinderConfig {
        preset: args.preset,
        noise_correlation_px: args.matcher_window_px,
        ..FinderConfig::default()
    };
    let seed = Vector3::new(sx, sy, sz);
    let d = find_ball(&map, &k, args.radius_m, &seed, &cfg)
        .map_err(|e| anyhow::Error::msg(format!("{}: {e}", args.depth.display())))?;
    if let Some(p) = &args.debug_image {
        ball_debug(
            &map,
            &k,
            args.radius_m,
            &seed,
            d.center().as_ref(),
            d.evidence().slice.as_ref(),
        )
        .write_png(p)?;
    }
    let votes = d.evidence().votes;
    let rms_json = |rms: f64| rms.is_finite().then_some(rms);
    let v = d.to_json(args.preset);
    if args.json {
        emit_json(&v)?;
    } else {
        match &d {
            Detection::Found { ball, .. } => emit(&format!(
                "ball found at ({:.4}, {:.4}, {:.4}) m, {} inliers, {:.1} votes{}\n",
                ball.center.x,
                ball.center.y,
                ball.center.z,
                ball.inliers,
                votes,
                rms_json(ball.rms)
                    .map(|r| format!(", fit RMS {:.2} mm", r * 1000.0))
                    .unwrap_or_default()
            ))?,
            Detection::NotFound { reason, .. } => {
                emit(&format!("no ball: {}\n", reason.describe()))?
            }
        }
    }
    Ok(ExitCode::SUCCESS)
}
