//! `handeye stereo`: the semi-global block matcher on one rectified image pair.

use super::{emit, CliResult};
use handeye::io::stereo_image::{read_gray, write_disparity};
use handeye::io::write_depth;
use handeye::stereo::{disparity_to_depth, sgbm, SgbmParams};
use std::path::PathBuf;
use std::process::ExitCode;

/// Arguments of `handeye stereo`.
#[derive(clap::Args, Debug)]
#[command(
    allow_negative_numbers = true,
    after_help = "The pair must be rectified (rows aligned, the right camera along the left's +x) and \
8-bit grey PNG. The matcher is OpenCV's StereoSGBM (MODE_SGBM) step for step: the same settings give \
the same disparities (tests/stereo_opencv.rs holds it to OpenCV 5.0's output).\n\n\
Examples:\n  handeye stereo --left left.png --right right.png --num-disparities 64 --disparity disp.png\n  \
handeye stereo --left l.png --right r.png --min-disparity 16 --num-disparities 48 \\\n    \
--fx 525 --baseline-m 0.067 --depth depth.png"
)]
pub struct StereoArgs {
    /// The left image (8-bit grey PNG).
    #[arg(long)]
    left: PathBuf,
    /// The right image (8-bit grey PNG, the same size).
    #[arg(long)]
    right: PathBuf,
    /// The smallest disparity searched, px.
    #[arg(long, default_value_t = 0)]
    min_disparity: i32,
    /// How many disparities are searched (a multiple of 16).
    #[arg(long, default_value_t = 64)]
    num_disparities: i32,
    /// The block size, px (odd).
    #[arg(long, default_value_t = 9)]
    block_size: i32,
    /// P1 (default 8 x block^2).
    #[arg(long)]
    p1: Option<i32>,
    /// P2 (default 32 x block^2).
    #[arg(long)]
    p2: Option<i32>,
    /// Left-right check tolerance, px.
    #[arg(long, default_value_t = 1)]
    disp12_max_diff: i32,
    /// Derivative clip.
    #[arg(long, default_value_t = 63)]
    pre_filter_cap: i32,
    /// Uniqueness margin, percent.
    #[arg(long, default_value_t = 10)]
    uniqueness_ratio: i32,
    /// Largest speckle removed, px (0: none).
    #[arg(long, default_value_t = 100)]
    speckle_window_size: i32,
    /// Disparity range inside a region, px.
    #[arg(long, default_value_t = 2)]
    speckle_range: i32,
    /// Write the disparity map: 16-bit PNG of OpenCV's 1/16 px values plus 32768.
    #[arg(long)]
    disparity: Option<PathBuf>,
    /// Write the depth map (.png in mm or .tiff in m); needs --fx and --baseline-m.
    #[arg(long)]
    depth: Option<PathBuf>,
    /// Focal length, px (for --depth).
    #[arg(long)]
    fx: Option<f64>,
    /// Baseline, m (for --depth).
    #[arg(long)]
    baseline_m: Option<f64>,
}

/// Runs `handeye stereo`.
pub fn run(args: StereoArgs) -> CliResult {
    let left = read_gray(&args.left)?;
    let right = read_gray(&args.right)?;
    let block = args.block_size;
    let params = SgbmParams {
        min_disparity: args.min_disparity,
        num_disparities: args.num_disparities,
        block_size: block,
        p1: args.p1.unwrap_or(8 * block * block),
        p2: args.p2.unwrap_or(32 * block * block),
        disp12_max_diff: args.disp12_max_diff,
        pre_filter_cap: args.pre_filter_cap,
        uniqueness_ratio: args.uniqueness_ratio,
        speckle_window_size: args.speckle_window_size,
        speckle_range: args.speckle_range,
    };
    let disp = sgbm(&left, &right, &params)?;
    if let Some(p) = &args.disparity {
        write_disparity(p, &disp)?;
    }
    if let Some(p) = &args.depth {
        let (Some(fx), Some(b)) = (args.fx, args.baseline_m) else {
            return Err(anyhow::Error::msg(
                "--depth needs the focal length and the baseline: add --fx PX --baseline-m M",
            ));
        };
        write_depth(p, &disparity_to_depth(&disp, fx, b))?;
    }
    let n = disp.width * disp.height;
    emit(&format!(
        "{}x{}: {} of {} pixels matched ({:.1} %)\n",
        disp.width,
        disp.height,
        disp.valid_count(),
        n,
        100.0 * disp.valid_count() as f64 / n.max(1) as f64
    ))?;
    Ok(ExitCode::SUCCESS)
}
