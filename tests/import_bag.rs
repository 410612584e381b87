//! `handeye import-bag` on ROS 2 bags written by an independent writer (`rosbags`, by
//! fixtures/bags/make_bags.py): a Panda seen by a fixed depth camera. The good bag imports, detects
//! and calibrates end to end; the frames taken while the arm moves are left out and listed; the
//! millimetre and metre encodings give the same dataset; and every bad bag is a clear error with
//! nothing written.

mod common;

use common::{assert_fails, assert_ok, handeye, ok_json, tempdir};
use serde_json::Value;
use std::path::{Path, PathBuf};

fn bag(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("fixtures/bags")
        .join(name)
}

fn robot() -> String {
    format!("{}/fixtures/panda_mdh.json", env!("CARGO_MANIFEST_DIR"))
}

fn import(bag: &Path, out: &Path) -> std::process::Output {
    import_with(bag, out, &robot(), "/joint_states", &[])
}

/// `import-bag` of `bag` into `out` for `robot`, joints from `joints`, with `extra` arguments.
fn import_with(
    bag: &Path,
    out: &Path,
    robot: &str,
    joints: &str,
    extra: &[&str],
) -> std::process::Output {
    let mut args = vec![
        "import-bag",
        bag.to_str().unwrap(),
        "--joints",
        joints,
        "--depth",
        "/camera/depth/image_raw",
        "--camera-info",
        "/camera/depth/camera_info",
        "--robot",
        robot,
        "--out",
        out.to_str().unwrap(),
    ];
    args.extend_from_slice(extra);
    handeye(&args)
}

/// The log rows the bag was rendered from: the ball's centre in the camera frame.
fn log_centres() -> Vec<[f64; 3]> {
    let text = std::fs::read_to_string(format!(
        "{}/fixtures/panda_log.csv",
        env!("CARGO_MANIFEST_DIR")
    ))
    .unwrap();
    text.lines()
        .skip(1)
        .take(10)
        .map(|l| {
            let v: Vec<f64> = l.split(',').map(|x| x.parse().unwrap()).collect();
            let n = v.len();
            [v[n - 3], v[n - 2], v[n - 1]]
        })
        .collect()
}

#[test]
fn a_rosbags_bag_imports_detects_and_calibrates_end_to_end() {
    let dir = tempdir("bag_good");
    let ds = dir.join("day1");
    let out = import(&bag("panda_mm.bag"), &ds);
    assert_ok(&out);
    let text = String::from_utf8_lossy(&out.stdout);
    // Ten still poses; the two frames taken while moving are listed with the reason.
    assert!(text.contains("10 poses"), "{text}");
    assert!(
        text.contains("0003: the arm is moving") && text.contains("0008: the arm is moving"),
        "{text}"
    );
    let index: Value =
        serde_json::from_str(&std::fs::read_to_string(ds.join("dataset.json")).unwrap()).unwrap();
    assert_eq!(index["camera"]["width"], 320);
    assert_eq!(index["camera"]["fx"], 250.0);
    // The baseline is not in a left camera's P: the robot file's.
    assert_eq!(index["camera"]["baseline_m"], 0.12);
    let poses = index["poses"].as_array().unwrap();
    assert_eq!(poses.len(), 10);
    // Joints in radians, the log's degrees converted.
    let first_deg = -25.771f64;
    assert!((poses[0]["q_arm"][0].as_f64().unwrap() - first_deg.to_radians()).abs() < 1e-9);
    // detect finds every ball where it was rendered.
    assert_ok(&handeye(&[
        "detect",
        ds.to_str().unwrap(),
        "--robot",
        &robot(),
    ]));
    let det: Value =
        serde_json::from_str(&std::fs::read_to_string(ds.join("detections.json")).unwrap())
            .unwrap();
    for (d, c) in det["poses"].as_array().unwrap().iter().zip(log_centres()) {
        assert_eq!(d["found"], true, "{d}");
        let got: Vec<f64> = d["center_m"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_f64().unwrap())
            .collect();
        let err =
            ((got[0] - c[0]).powi(2) + (got[1] - c[1]).powi(2) + (got[2] - c[2]).powi(2)).sqrt();
        assert!(err < 1e-3, "{} off by {err} m", d["id"]);
    }
    // calibrate reads it: daily calibration lowers the error.
    let result = dir.join("daily.json");
    let cal = ok_json(&handeye(&[
        "calibrate",
        "--robot",
        &robot(),
        "--data",
        ds.to_str().unwrap(),
        "--mode",
        "daily",
        "--json",
        "--out",
        result.to_str().unwrap(),
    ]));
    let before = cal["train"]["before"]["mean"].as_f64().unwrap();
    let after = cal["train"]["after"]["mean"].as_f64().unwrap();
    assert_eq!(cal["train"]["per_pose"].as_array().unwrap().len(), 10);
    assert!(after < 0.8 * before, "{before} -> {after}");
    // And the result goes to ROS as URDF: the README's walkthrough, command by command.
    let urdf = dir.join("panda_calibrated.urdf");
    assert_ok(&handeye(&[
        "export",
        "--robot",
        &robot(),
        "--params",
        result.to_str().unwrap(),
        "--urdf",
        urdf.to_str().unwrap(),
    ]));
    assert!(std::fs::read_to_string(&urdf).unwrap().contains("<robot"));
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn metres_and_millimetres_give_the_same_dataset() {
    let dir = tempdir("bag_units");
    let (a, b) = (dir.join("mm"), dir.join("m"));
    assert_ok(&import(&bag("panda_mm.bag"), &a));
    // One .mcap file instead of the bag directory works too.
    assert_ok(&import(&bag("panda_m.bag/panda_m.bag.mcap"), &b));
    let read = |d: &Path| -> Value {
        serde_json::from_str(&std::fs::read_to_string(d.join("dataset.json")).unwrap()).unwrap()
    };
    assert_eq!(read(&a)["poses"], read(&b)["poses"]);
    for p in read(&a)["poses"].as_array().unwrap() {
        let f = p["depth_tiff"].as_str().unwrap();
        let (x, y) = (
            handeye::io::read_depth(&a.join(f)).unwrap(),
            handeye::io::read_depth(&b.join(f)).unwrap(),
        );
        let worst = x
            .data
            .iter()
            .zip(&y.data)
            .filter(|(p, q)| p.is_finite() && q.is_finite())
            .map(|(p, q)| (p - q).abs())
            .fold(0.0f32, f32::max);
        // Whole millimetres against float metres: at most half a millimetre apart.
        assert!(worst <= 0.0005 + 1e-6, "{f}: {worst}");
        assert_eq!(
            x.data.iter().filter(|v| v.is_nan()).count(),
            y.data.iter().filter(|v| v.is_nan()).count()
        );
    }
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn the_baseline_comes_from_the_right_cameras_p_when_given() {
    let dir = tempdir("bag_right");
    let run = |right: &str, out: &Path| {
        import_with(
            &bag("panda_mm.bag"),
            out,
            &robot(),
            "/joint_states",
            &["--right-camera-info", right],
        )
    };
    let ds = dir.join("ds");
    assert_ok(&run("/camera/right/camera_info", &ds));
    let index: Value =
        serde_json::from_str(&std::fs::read_to_string(ds.join("dataset.json")).unwrap()).unwrap();
    // make_bags.py writes -fx B with B = 9.5 cm; the robot file says 12 cm.
    assert!((index["camera"]["baseline_m"].as_f64().unwrap() - 0.095).abs() < 1e-12);
    // The left camera's info given as the right: no baseline term, an error, nothing written.
    let out = dir.join("left_as_right");
    assert_fails(
        &run("/camera/depth/camera_info", &out),
        &["not a right camera's CameraInfo"],
    );
    assert!(!out.exists());
    let out = dir.join("no_topic");
    assert_fails(&run("/camera/nope", &out), &["/camera/nope", "no messages"]);
    std::fs::remove_dir_all(&dir).ok();
}

/// The first chunk's compressed records: where a corrupt chunk is made.
fn first_chunk_data(b: &[u8]) -> usize {
    let u64_at = |i: usize| u64::from_le_bytes(b[i..i + 8].try_into().unwrap()) as usize;
    let mut i = 8; // the magic
    loop {
        let (op, len) = (b[i], u64_at(i + 1));
        if op == 0x06 {
            // start, end, uncompressed size (u64 each), crc (u32), compression (string), length.
            let mut j = i + 9 + 8 * 3 + 4;
            let slen = u32::from_le_bytes(b[j..j + 4].try_into().unwrap()) as usize;
            j += 4 + slen + 8;
            return j;
        }
        i += 9 + len;
    }
}

#[test]
fn bad_bags_are_clear_errors_and_nothing_is_written() {
    let dir = tempdir("bag_bad");
    // A corrupt chunk: its zstd frame no longer starts with the magic number.
    let corrupt = dir.join("corrupt.mcap");
    let mut bytes = std::fs::read(bag("panda_mm.bag/panda_mm.bag.mcap")).unwrap();
    let at = first_chunk_data(&bytes);
    assert_eq!(
        &bytes[at..at + 4],
        &[0x28, 0xB5, 0x2F, 0xFD],
        "a zstd chunk"
    );
    bytes[at..at + 4].copy_from_slice(&[0, 0, 0, 0]);
    std::fs::write(&corrupt, bytes).unwrap();
    // sqlite3 storage: not read, and the error says how to convert.
    let db3 = dir.join("old.db3");
    std::fs::write(&db3, b"SQLite format 3\0").unwrap();
    let cases: Vec<(PathBuf, &[&str])> = vec![
        (corrupt.clone(), &["corrupt MCAP", "nothing was written"]),
        (
            bag("no_info.bag"),
            &["/camera/depth/camera_info", "no messages on this topic"],
        ),
        (bag("rgb.bag"), &["image encoding `rgb8`", "16UC1", "32FC1"]),
        (
            bag("clock_jump.bag"),
            &["/joint_states", "clock jump", "goes back"],
        ),
        (db3.clone(), &["sqlite3", "ros2 bag convert"]),
        (dir.join("missing.bag"), &["no such bag"]),
    ];
    for (k, (b, want)) in cases.iter().enumerate() {
        let out = dir.join(format!("out{k}"));
        assert_fails(&import(b, &out), want);
        assert!(!out.exists(), "{}: something was written", b.display());
    }
    // A robot whose joints the bag does not carry.
    let out = dir.join("wrong_robot");
    let o = import_with(
        &bag("panda_mm.bag"),
        &out,
        &format!("{}/robots/robonaut_unit_a.json", env!("CARGO_MANIFEST_DIR")),
        "/joint_states",
        &[],
    );
    assert_fails(&o, &["joint `shoulder_roll`", "none of the joint topics"]);
    assert!(!out.exists());
    // A topic of the wrong type.
    let o = import_with(
        &bag("panda_mm.bag"),
        &out,
        &robot(),
        "/camera/depth/camera_info",
        &[],
    );
    assert_fails(&o, &["has type `sensor_msgs/msg/CameraInfo`", "JointState"]);
    // An existing dataset is never overwritten.
    let ds = dir.join("ds");
    assert_ok(&import(&bag("panda_mm.bag"), &ds));
    assert_fails(
        &import(&bag("panda_mm.bag"), &ds),
        &["already holds a dataset"],
    );
    std::fs::remove_dir_all(&dir).ok();
}

/// Stations: a recording that holds each of 4 poses for 6 depth frames (10 Hz, the encoders
/// jittering) imports as 4 poses, one per hold (the frame nearest its middle), with every other
/// frame listed; `--every-frame` keeps all 24 still frames, as before.
#[test]
fn the_frames_of_one_hold_become_one_pose() {
    let dir = tempdir("bag_holds");
    let ds = dir.join("stations");
    let out = import(&bag("panda_holds.bag"), &ds);
    assert_ok(&out);
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.contains(": 4 poses from"), "{text}");
    assert!(
        text.contains("4 stations from 24 still frames: holds of 6-6 frames over 0.50-0.50 s"),
        "{text}"
    );
    assert_eq!(text.matches("the same station as").count(), 20, "{text}");
    assert_eq!(text.matches("the arm is moving").count(), 3, "{text}");
    let index: Value =
        serde_json::from_str(&std::fs::read_to_string(ds.join("dataset.json")).unwrap()).unwrap();
    let poses = index["poses"].as_array().unwrap();
    assert_eq!(poses.len(), 4);
    // Each kept frame is one of its hold's two middle frames (the third or fourth of six).
    let ids: Vec<usize> = poses
        .iter()
        .map(|p| p["id"].as_str().unwrap().parse().unwrap())
        .collect();
    for (k, id) in ids.iter().enumerate() {
        // Hold k's frames: 6 per hold, one moving frame before every hold but the first.
        let first = 7 * k;
        assert!(
            [first + 2, first + 3].contains(id),
            "hold {k}: kept frame {id}"
        );
    }
    let every = dir.join("every");
    let out = import_with(
        &bag("panda_holds.bag"),
        &every,
        &robot(),
        "/joint_states",
        &["--every-frame"],
    );
    assert_ok(&out);
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        text.contains(": 24 poses from") && !text.contains("stations"),
        "{text}"
    );
}

/// A board detector's poses instead of depth (fixtures/bags/panda_board.bag: PoseStamped at
/// 10 Hz, each of 4 poses held for 5 messages, one message while moving before each, one failed
/// detection of zero quaternion): one row per hold with the board's position and rotation as
/// written, the moving and failed messages listed, and the log calibrates with the board's frame.
#[test]
fn a_bag_of_board_poses_imports_as_a_csv_log_of_poses() {
    let dir = tempdir("bag_board");
    let log = dir.join("board.csv");
    let out = handeye(&[
        "import-bag",
        bag("panda_board.bag").to_str().unwrap(),
        "--joints",
        "/joint_states",
        "--pose",
        "/board_pose",
        "--robot",
        &robot(),
        "--out",
        log.to_str().unwrap(),
    ]);
    assert_ok(&out);
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        text.contains("4 target poses in `camera_optical_frame`"),
        "{text}"
    );
    assert!(text.contains("4 stations from 19 still frames"), "{text}");
    assert_eq!(text.matches("the arm is moving").count(), 3, "{text}");
    assert_eq!(text.matches("not a pose").count(), 1, "{text}");
    let panda = handeye::robot::Robot::load(robot()).unwrap();
    let read = handeye::io::read_csv_log(&panda, &log, false).unwrap();
    assert_eq!(read.observations.len(), 4);
    let centres = log_centres();
    for (i, o) in read.observations.iter().enumerate() {
        let c = centres[i];
        assert!((o.measured - nalgebra::Vector3::new(c[0], c[1], c[2])).norm() < 1e-12);
        let want =
            handeye::robot::Frame::from_xyz_rpy([0.0; 3], [2.5 + 0.1 * i as f64, 0.2, -0.1]).rot;
        let got = o.rotation.expect("the board's rotation");
        assert!((got - want).amax() < 1e-9, "pose {i}: {got} against {want}");
    }
    // Pose-stamped messages on a depth topic, or the wrong type: errors naming the topic.
    let out = handeye(&[
        "import-bag",
        bag("panda_board.bag").to_str().unwrap(),
        "--joints",
        "/joint_states",
        "--pose",
        "/joint_states",
        "--robot",
        &robot(),
        "--out",
        dir.join("bad.csv").to_str().unwrap(),
    ]);
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("geometry_msgs/msg/PoseStamped") || err.contains("/joint_states"),
        "{err}"
    );
    assert!(!dir.join("bad.csv").exists());
    // One target on one arm: a two-arm robot is refused before anything is read.
    let out = handeye(&[
        "import-bag",
        bag("panda_board.bag").to_str().unwrap(),
        "--joints",
        "/joint_states",
        "--pose",
        "/board_pose",
        "--robot",
        &format!("{}/robots/baxter.json", env!("CARGO_MANIFEST_DIR")),
        "--out",
        dir.join("two.csv").to_str().unwrap(),
    ]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("arms"));
    // Without --pose, depth and camera info are required.
    let out = handeye(&[
        "import-bag",
        bag("panda_board.bag").to_str().unwrap(),
        "--joints",
        "/joint_states",
        "--robot",
        &robot(),
        "--out",
        dir.join("x").to_str().unwrap(),
    ]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("--depth"));
}
