//! `handeye import-bag`: a ROS 2 bag (MCAP) as a dataset directory.

use super::{emit, CliResult};
use handeye::io::bag::{read_bag, read_pose_bag, write_bag_dataset, write_pose_log, BagSpec};
use handeye::robot::Robot;
use std::path::PathBuf;
use std::process::ExitCode;

/// Arguments of `handeye import-bag`.
#[derive(clap::Args, Debug)]
#[command(after_help = "Example:\n  \
ros2 bag record -s mcap /joint_states /camera/depth/image_raw /camera/depth/camera_info\n  \
handeye import-bag rosbag2_2026_12_15 --joints /joint_states --depth /camera/depth/image_raw \\\n    \
--camera-info /camera/depth/camera_info --robot robots/my_arm.json --out data/day1\n  \
handeye detect data/day1 --robot robots/my_arm.json\n  \
handeye import-bag rosbag2_board --joints /joint_states --pose /board_pose --robot robots/my_arm.json \\\n    \
--out data/board.csv\n\n\
Reads MCAP bags (a bag directory or one .mcap file; sqlite3 .db3 bags: convert them first, the error says how). \
Each depth frame is paired with the joint state nearest in time, within --max-dt, and kept only while the arm \
is still; the still frames of one hold become one pose (the frame nearest the hold's middle; --every-frame keeps \
them all); every frame left out is listed with the reason. Depth: 16UC1 (mm) or 32FC1 (m). A bad bag (corrupt, \
a topic missing or of the wrong type, another encoding, a clock jump) is an error and nothing is written. With \
--pose (a detector's geometry_msgs/msg/PoseStamped of a board or tag in the camera frame) the poses are paired \
instead of depth frames, and written as a CSV log with the rotation as qx,qy,qz,qw (calibrate it with --fixture: \
the target's whole frame on the hand).")]
pub struct ImportBagArgs {
    /// The bag: a directory with metadata.yaml and .mcap files, or an .mcap file.
    bag: PathBuf,
    /// A sensor_msgs/msg/JointState topic (repeat for arm and head on different topics).
    #[arg(long, required = true)]
    joints: Vec<String>,
    /// The depth sensor_msgs/msg/Image topic.
    #[arg(long, required_unless_present = "pose")]
    depth: Option<String>,
    /// The depth camera's sensor_msgs/msg/CameraInfo topic.
    #[arg(long, required_unless_present = "pose")]
    camera_info: Option<String>,
    /// Instead of depth: a geometry_msgs/msg/PoseStamped topic of the target's pose in the camera
    /// (a chessboard's, a ChArUco board's, an AprilTag's), written as a CSV log.
    #[arg(long, conflicts_with_all = ["depth", "camera_info", "right_camera_info"])]
    pose: Option<String>,
    /// The stereo pair's right camera's CameraInfo topic: its P gives the baseline (default: the
    /// depth camera's P if it holds one, else the robot file's stereo baseline).
    #[arg(long)]
    right_camera_info: Option<String>,
    /// The robot file (its joint names are looked up in the joint states).
    #[arg(long)]
    robot: PathBuf,
    /// The largest time between a depth frame and its joint state, s.
    #[arg(long, default_value_t = 0.02)]
    max_dt: f64,
    /// The largest joint speed at which the arm counts as still, rad/s.
    #[arg(long, default_value_t = 0.01)]
    still_threshold: f64,
    /// Keep every still frame as a pose (default: one per hold of the arm, the frame nearest the
    /// hold's middle: a hold's frames share its unmodeled error, and counting it once per frame
    /// would skew the statistics).
    #[arg(long)]
    every_frame: bool,
    /// The dataset directory to write (must not exist, or be empty); with --pose, the CSV log.
    #[arg(long)]
    out: PathBuf,
}

/// Runs `handeye import-bag`.
pub fn run(args: ImportBagArgs) -> CliResult {
    let robot = Robot::load(&args.robot)?;
    let spec = BagSpec {
        joints: args.joints.clone(),
        depth: args.depth.clone().unwrap_or_default(),
        camera_info: args.camera_info.clone().unwrap_or_default(),
        right_camera_info: args.right_camera_info.clone(),
        max_dt_s: args.max_dt,
        still_rad_s: args.still_threshold,
        every_frame: args.every_frame,
    };
    let t0 = std::time::Instant::now();
    if let Some(topic) = &args.pose {
        let imp = read_pose_bag(&args.bag, &robot, &spec, topic)?;
        if imp.rows.is_empty() {
            return Err(nothing_paired(&args.bag, "poses", &imp.skipped));
        }
        write_pose_log(&args.out, &robot, &imp)?;
        let head = format!(
            "wrote {}: {} target poses in `{}` from {} messages in {:.2} s",
            args.out.display(),
            imp.rows.len(),
            imp.frame_id,
            imp.messages,
            t0.elapsed().as_secs_f64()
        );
        return report(head, &imp.stations, &imp.skipped, "pose message(s)");
    }
    let imp = read_bag(&args.bag, &robot, &spec)?;
    if imp.index.poses.is_empty() {
        return Err(nothing_paired(&args.bag, "depth frames", &imp.skipped));
    }
    write_bag_dataset(&args.out, &imp)?;
    let head = format!(
        "wrote {}: {} poses from {} messages in {:.2} s",
        args.out.display(),
        imp.index.poses.len(),
        imp.messages,
        t0.elapsed().as_secs_f64()
    );
    report(head, &imp.stations, &imp.skipped, "depth frame(s)")
}

/// The error of a bag of which no `what` pairs with a still arm.
fn nothing_paired(
    bag: &std::path::Path,
    what: &str,
    skipped: &[handeye::base::Skipped],
) -> anyhow::Error {
    anyhow::Error::msg(format!(
        "{}: none of the {} {what} pairs with a still arm (first: {}): nothing written; check --max-dt and --still-threshold",
        bag.display(),
        skipped.len(),
        skipped
            .first()
            .map(|s| format!("{}: {}", s.id, s.reason))
            .unwrap_or_default()
    ))
}

/// Prints what an import wrote: the stations and every frame left out.
fn report(
    mut text: String,
    stations: &[handeye::io::bag::Station],
    skipped: &[handeye::base::Skipped],
    what: &str,
) -> CliResult {
    if !stations.is_empty() {
        let frames: Vec<usize> = stations.iter().map(|s| s.frames).collect();
        let secs: Vec<f64> = stations.iter().map(|s| s.seconds).collect();
        let (fmin, fmax) = (frames.iter().min().unwrap(), frames.iter().max().unwrap());
        let (smin, smax) = (
            secs.iter().copied().fold(f64::INFINITY, f64::min),
            secs.iter().copied().fold(0.0, f64::max),
        );
        text.push_str(&format!(
            " ({} stations from {} still frames: holds of {fmin}-{fmax} frames over {smin:.2}-{smax:.2} s, the frame nearest each hold's middle kept; --every-frame keeps them all)",
            stations.len(),
            frames.iter().sum::<usize>()
        ));
    }
    if skipped.is_empty() {
        text.push('\n');
    } else {
        text.push_str(&format!("; {} {what} left out:\n", skipped.len()));
        for s in skipped {
            text.push_str(&format!("  {}: {}\n", s.id, s.reason));
        }
    }
    emit(&text)?;
    Ok(ExitCode::SUCCESS)
}
