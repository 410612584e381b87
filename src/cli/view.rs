//! `handeye view`: a calibration's poses as an MCAP file for Foxglove.

use super::data::{load_observations, start_params};
use super::{emit, CliResult};
use handeye::io::dataset::Dataset;
use handeye::report::foxglove::{write_view, ViewPose, ViewSet};
use handeye::robot::Robot;
use nalgebra::Vector3;
use std::collections::BTreeMap;
use std::path::PathBuf;
use std::process::ExitCode;

/// Arguments of `handeye view`.
#[derive(clap::Args, Debug)]
#[command(
    after_help = "Writes one step per pose (1 s apart) with, for the start parameters ('before') \
and each --after calibration: the rig's frames on /tf, the measured target (blue) and the predicted \
one (red before, green after) with the line between them and its length on /targets, and for a \
dataset with depth images the head's points on /before/cloud, /after/cloud. Open the file in \
Foxglove (File > Open local file), add a 3D panel with 'body' as its display frame, and step \
through the poses: where a calibration is off shows as long lines, and where the lines point says \
which way.\n\nExamples:\n  \
handeye calibrate --robot robots/tiago_head_camera.json --data fixtures/tiago/logs/2023-11-27-center.csv \\\n    \
--mode daily --fixture --camera-mount --out out/tiago/center.json\n  \
handeye view --robot robots/tiago_head_camera.json --data fixtures/tiago/logs/2023-11-27-center.csv \\\n    \
--after out/tiago/center.json --out out/tiago/center.mcap"
)]
pub struct ViewArgs {
    /// Robot file.
    #[arg(long)]
    robot: PathBuf,
    /// The poses: a dataset directory (with depth images: also the clouds) or a CSV log.
    #[arg(long)]
    data: PathBuf,
    /// The parameters before: a parameter set of the robot file or a calibration result
    /// (RESULT.json). Default: the robot file's default set.
    #[arg(long)]
    before: Option<String>,
    /// A calibration result (RESULT.json) or parameter set to draw beside 'before', as 'after'
    /// (repeat for more: after, after2, ...).
    #[arg(long)]
    after: Vec<String>,
    /// CSV joint columns are in degrees.
    #[arg(long)]
    deg: bool,
    /// Keep every N-th pixel of each depth image in the clouds, along rows and columns.
    #[arg(long, default_value_t = 4)]
    cloud_stride: u32,
    /// Leave the clouds out.
    #[arg(long)]
    no_clouds: bool,
    /// The MCAP file to write.
    #[arg(long)]
    out: PathBuf,
}

/// Runs `handeye view`.
pub fn run(args: ViewArgs) -> CliResult {
    let robot = Robot::load(&args.robot)?;
    if args.cloud_stride == 0 {
        return Err(anyhow::Error::msg("--cloud-stride must be at least 1"));
    }
    let (before, before_name) = start_params(&robot, args.before.as_deref())?;
    let mut sets = vec![("before".to_string(), before.clone(), before_name)];
    for (k, a) in args.after.iter().enumerate() {
        let (p, name) = start_params(&robot, Some(a))?;
        let set = if k == 0 {
            "after".to_string()
        } else {
            format!("after{}", k + 1)
        };
        sets.push((set, p, name));
    }
    let (obs, skipped) = load_observations(&robot, &args.data, args.deg, &before)?;
    if obs.is_empty() {
        return Err(anyhow::Error::msg(format!(
            "{}: no usable pose to draw ({} skipped)",
            args.data.display(),
            skipped.len()
        )));
    }
    let clouds = if args.no_clouds || !args.data.is_dir() {
        BTreeMap::new()
    } else {
        read_clouds(&args.data, args.cloud_stride)?
    };
    let poses: Vec<ViewPose> = obs
        .iter()
        .map(|o| {
            // A several-arm rig's observation ids are POSE:ARM.
            let pose = match o.id.rsplit_once(':') {
                Some((pose, _)) if robot.rig.n_arms() > 1 => pose,
                _ => &o.id,
            };
            ViewPose {
                obs: o,
                cloud: clouds.get(pose).cloned(),
            }
        })
        .collect();
    let view_sets: Vec<ViewSet> = sets
        .iter()
        .map(|(n, p, _)| ViewSet { name: n, params: p })
        .collect();
    if let Some(dir) = args.out.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir)
            .map_err(|e| anyhow::Error::msg(format!("cannot create {}: {e}", dir.display())))?;
    }
    // Written beside the target and renamed when complete: a failed run leaves no half file.
    let tmp = args.out.with_extension("mcap.partial");
    let file = std::fs::File::create(&tmp)
        .map_err(|e| anyhow::Error::msg(format!("cannot write {}: {e}", tmp.display())))?;
    let summary = match write_view(&robot, &view_sets, &poses, std::io::BufWriter::new(file)) {
        Ok(s) => s,
        Err(e) => {
            let _ = std::fs::remove_file(&tmp);
            return Err(anyhow::Error::msg(format!("{}: {e}", args.out.display())));
        }
    };
    std::fs::rename(&tmp, &args.out)
        .map_err(|e| anyhow::Error::msg(format!("cannot write {}: {e}", args.out.display())))?;
    let mut text = format!(
        "wrote {}: {} poses, {} messages on {}\n",
        args.out.display(),
        summary.poses,
        summary.messages,
        summary.topics.join(", ")
    );
    for ((set, rms), (_, _, from)) in summary.rms.iter().zip(&sets) {
        text += &format!(
            "  {set} ({from}): RMS {:.2} mm over the poses drawn\n",
            rms * 1e3
        );
    }
    if !skipped.is_empty() {
        text += &format!("  {} pose(s) skipped (not drawn)\n", skipped.len());
    }
    emit(&text)?;
    Ok(ExitCode::SUCCESS)
}

/// Every pose's depth map as points in the eye frame, every `stride`-th pixel, by pose id.
fn read_clouds(
    dir: &std::path::Path,
    stride: u32,
) -> anyhow::Result<BTreeMap<String, Vec<Vector3<f32>>>> {
    let ds = Dataset::load(dir)?;
    let Some(camera) = &ds.index.camera else {
        return Ok(BTreeMap::new());
    };
    let k = camera.stereo().intrinsics;
    let mut out = BTreeMap::new();
    for p in &ds.index.poses {
        let Some(rel) = p.depth_png.as_ref().or(p.depth_tiff.as_ref()) else {
            continue;
        };
        let map = handeye::io::depth_image::read_depth(&ds.path_of(rel))?;
        map.check_size(&k)
            .map_err(|e| anyhow::Error::msg(format!("pose `{}`: {e}", p.id)))?;
        let mut pts = Vec::new();
        for v in (0..k.height).step_by(stride as usize) {
            for u in (0..k.width).step_by(stride as usize) {
                if let Some(x) = map.point(&k, u, v) {
                    pts.push(x.cast::<f32>());
                }
            }
        }
        out.insert(p.id.clone(), pts);
    }
    Ok(out)
}
