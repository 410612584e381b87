//! Board poses as measurements (issue 23 item 2): a target whose rotation is measured (a
//! chessboard, a ChArUco board, an AprilTag) adds rotation rows; their Jacobian against central
//! differences for every kind of variable; the target's 6-DOF frame on the hand recovered from
//! exact poses; the three CSV rotation forms read alike, and malformed ones are errors.

mod common;

use common::tempdir;
use handeye::calib::*;
use handeye::robot::{Frame, Params, Robot};
use nalgebra::{Matrix3, Rotation3, Vector3};

fn root() -> std::path::PathBuf {
    std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// Exact observations of the target frame at `truth`, for `n` poses drawn for `robot`.
fn exact_poses(robot: &Robot, truth: &Params, n: usize, seed: u64) -> Vec<Observation> {
    let poses = handeye::sim::poses::generate_poses(
        robot,
        truth,
        truth,
        &Default::default(),
        seed,
        "board",
        n,
    )
    .unwrap();
    let prep = robot.rig.prepare(truth).unwrap();
    poses
        .iter()
        .enumerate()
        .map(|(i, p)| {
            let pose = robot.rig.prepare_pose(&p.q_arm, &p.q_head).unwrap();
            let t = prep.target_in_eye_at(&pose);
            Observation {
                rotation: Some(t.rot),
                id: format!("b{i:02}"),
                arm: 0,
                radius: None,
                q_arm: p.q_arm.clone(),
                q_head: p.q_head.clone(),
                measured: t.pos,
                covariance: None,
            }
        })
        .collect()
}

/// The whole residual Jacobian (positions and rotations) against central differences at a point
/// away from the start.
fn check_jacobian(robot: &Robot, obs: &[Observation], free: FreeSet, what: &str) {
    let start = robot.params(None).unwrap().clone();
    let problem = Problem::new(
        &robot.rig,
        start.clone(),
        free.clone(),
        obs,
        Weighting::Isotropic { sigma: 0.002 },
        Loss::L2,
        None,
    );
    assert!(
        problem.n_rotation_blocks() > 0,
        "{what}: rotation rows in use"
    );
    let mut x = free.values(&start);
    for (k, v) in x.iter_mut().enumerate() {
        *v += [0.05, -0.03, 0.04][k % 3];
    }
    let mut buf = robot.rig.jacobian_buffer();
    let j = problem.linearize(&x, &mut buf).jacobian;
    let h = 1e-6;
    for c in 0..free.len() {
        let (mut xp, mut xm) = (x.clone(), x.clone());
        xp[c] += h;
        xm[c] -= h;
        let fd = (problem.residuals(&xp) - problem.residuals(&xm)) / (2.0 * h);
        let err = (&fd - j.column(c)).amax();
        assert!(
            err <= 1e-5 * fd.amax().max(1.0),
            "{what}: {} differs from central differences by {err:e} (column max {:e})",
            free.params[c].name,
            fd.amax()
        );
    }
}

#[test]
fn the_rotation_rows_jacobian_matches_finite_differences() {
    // TIAGo's recorded board poses: a head camera (the camera frame's local rotation), the board's
    // local rotation, every joint offset.
    let tiago = Robot::load(root().join("robots/tiago_head_camera.json")).unwrap();
    let log = handeye::io::read_csv_log(
        &tiago,
        &root().join("fixtures/tiago/logs/2023-11-27-center.csv"),
        false,
    )
    .unwrap();
    assert!(log.observations.iter().all(|o| o.rotation.is_some()));
    let start = tiago.params(None).unwrap();
    let extras = Extras {
        fixture: true,
        fixture_rotation: true,
        camera_mount: true,
        ..Default::default()
    };
    let free = FreeSet::for_mode(&tiago, start, Mode::Full, &extras).unwrap();
    assert_eq!(free.rotations.len(), 2);
    check_jacobian(
        &tiago,
        &log.observations,
        free,
        "tiago, full with both frames",
    );
    // The fixture's and a mount's rotation slots by name (roll-pitch-yaw, no local block).
    let names: Vec<String> = [
        "fixture.roll",
        "fixture.pitch",
        "fixture.yaw",
        "camera.yaw",
        "head.theta1",
        "arm.d3",
    ]
    .map(String::from)
    .to_vec();
    let free = FreeSet::from_names(&tiago, start, &names, &Extras::default()).unwrap();
    assert!(free.rotations.is_empty());
    check_jacobian(&tiago, &log.observations, free, "tiago, slots by name");
    // A fixed camera: the head mount's local rotation.
    let ur5e = Robot::load(root().join("robots/ur5e_fixed_camera.json")).unwrap();
    let truth = ur5e.params(None).unwrap().clone();
    let obs = exact_poses(&ur5e, &truth, 10, 4);
    let free = FreeSet::for_mode(&ur5e, &truth, Mode::Daily, &extras).unwrap();
    check_jacobian(&ur5e, &obs, free, "ur5e, head mount and board");
}

/// Exact board poses of a UR5e whose joint offsets, camera mount and board frame on the flange
/// are all off: daily calibration with both frames free recovers every one, the board's rotation
/// included (which positions alone cannot see). Two gauges are named and fixed: the camera's
/// turn about the base axis with the first joint's offset (a fixed camera's), and the last joint's
/// offset with the free board frame.
#[test]
fn board_poses_recover_the_target_frame_and_the_kinematics() {
    let robot = Robot::load(root().join("robots/ur5e_fixed_camera.json")).unwrap();
    let nominal = robot.params(None).unwrap().clone();
    let mut truth = nominal.clone();
    let idx = |n: &str| robot.rig.param_index(n).unwrap();
    let f0 = idx("fixture.x");
    for (k, d) in [0.01, -0.008, 0.012, 0.4, -0.3, 0.6].iter().enumerate() {
        truth[f0 + k] += d;
    }
    for (k, d) in [0.004, -0.003, 0.005, 0.002, -0.004].iter().enumerate() {
        truth[idx(&format!("arm.theta{}", k + 1))] += d;
    }
    for (n, d) in [
        ("head_mount.x", 0.01),
        ("head_mount.yaw", 0.01),
        ("head_mount.roll", -0.008),
    ] {
        truth[idx(n)] += d;
    }
    let obs = exact_poses(&robot, &truth, 25, 9);
    let opts = CalibOptions {
        selection: Selection::Mode {
            mode: Mode::Daily,
            extras: Extras {
                fixture: true,
                fixture_rotation: true,
                camera_mount: true,
                ..Default::default()
            },
        },
        weighting: Weighting::Isotropic { sigma: 0.001 },
        outlier_k: None,
        ..Default::default()
    };
    let cal = calibrate(&robot, Start::new(&nominal, "nominal"), &obs, &opts).unwrap();
    // Exact data: the fit reaches rounding, where LM stops for want of a decrease.
    assert!(
        cal.train.after.max < 1e-7,
        "max {:e} m",
        cal.train.after.max
    );
    assert_eq!(cal.fixed_unidentifiable, ["head_mount.rz", "arm.theta6"]);
    // Every prediction is the truth's, the board's rotation included, on poses never fitted.
    let prep = robot.rig.prepare(&cal.params.values).unwrap();
    for o in exact_poses(&robot, &truth, 10, 77) {
        let pose = robot.rig.prepare_pose(&o.q_arm, &o.q_head).unwrap();
        let t = prep.target_in_eye_at(&pose);
        assert!((t.pos - o.measured).norm() < 1e-7);
        let angle =
            Rotation3::from_matrix_unchecked(o.rotation.unwrap().transpose() * t.rot).angle();
        assert!(angle < 1e-7, "rotation off by {angle:e} rad");
    }
    // Positions alone leave the board's rotation where it started: its poses show the difference.
    let points = CalibOptions {
        rotation_rad_per_m: None,
        ..opts.clone()
    };
    let p = calibrate(&robot, Start::new(&nominal, "nominal"), &obs, &points).unwrap();
    let prep = robot.rig.prepare(&p.params.values).unwrap();
    let pose = robot
        .rig
        .prepare_pose(&obs[0].q_arm, &obs[0].q_head)
        .unwrap();
    let r = prep.target_in_eye_at(&pose).rot;
    let angle = Rotation3::from_matrix_unchecked(obs[0].rotation.unwrap().transpose() * r).angle();
    assert!(
        angle > 0.3,
        "positions alone cannot see the board's rotation: {angle}"
    );
}

#[test]
fn the_three_csv_rotation_forms_read_alike_and_bad_ones_are_errors() {
    let robot = Robot::load(root().join("fixtures/panda_mdh.json")).unwrap();
    let dir = tempdir("board-csv");
    let q = "0.1,-0.2,0.3,-1.9,0.2,1.8,0.4";
    let joints = "id,panda_joint1,panda_joint2,panda_joint3,panda_joint4,panda_joint5,panda_joint6,panda_joint7";
    let r = Frame::from_xyz_rpy([0.0; 3], [2.7, 0.4, -0.15]).rot;
    let rv = Rotation3::from_matrix_unchecked(r).scaled_axis();
    let uq = nalgebra::UnitQuaternion::from_matrix(&r);
    let forms = [
        ("roll,pitch,yaw", "2.7,0.4,-0.15".to_string()),
        (
            "qx,qy,qz,qw",
            format!("{},{},{},{}", uq.i, uq.j, uq.k, uq.w),
        ),
        ("rx,ry,rz", format!("{},{},{}", rv.x, rv.y, rv.z)),
    ];
    let mut read: Vec<Matrix3<f64>> = Vec::new();
    for (cols, vals) in &forms {
        let f = dir.join("log.csv");
        std::fs::write(
            &f,
            format!("{joints},x,y,z,{cols}\np0,{q},0.1,0.0,0.8,{vals}\n"),
        )
        .unwrap();
        let log = handeye::io::read_csv_log(&robot, &f, false).unwrap();
        assert_eq!(log.observations[0].measured, Vector3::new(0.1, 0.0, 0.8));
        read.push(log.observations[0].rotation.expect(cols));
    }
    for m in &read {
        assert!((m - r).amax() < 1e-12, "{m} against {r}");
    }
    // In degrees with --deg, like the joints.
    let f = dir.join("deg.csv");
    let (a, b, c) = (
        2.7f64.to_degrees(),
        0.4f64.to_degrees(),
        (-0.15f64).to_degrees(),
    );
    let qd = "5.7,-11.5,17.2,-108.9,11.5,103.1,22.9";
    std::fs::write(
        &f,
        format!("{joints},x,y,z,roll,pitch,yaw\np0,{qd},0.1,0,0.8,{a},{b},{c}\n"),
    )
    .unwrap();
    let log = handeye::io::read_csv_log(&robot, &f, true).unwrap();
    assert!((log.observations[0].rotation.unwrap() - r).amax() < 1e-12);
    // Empty rotation cells: a position-only row.
    let f = dir.join("empty.csv");
    std::fs::write(
        &f,
        format!("{joints},x,y,z,rx,ry,rz\np0,{q},0.1,0,0.8,,,\n"),
    )
    .unwrap();
    let log = handeye::io::read_csv_log(&robot, &f, false).unwrap();
    assert!(log.observations[0].rotation.is_none());
    // A joint named like a rotation column is a joint.
    let mut panda: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(root().join("fixtures/panda_mdh.json")).unwrap(),
    )
    .unwrap();
    panda["arm"]["joints"][6]["name"] = serde_json::Value::from("yaw");
    let file = dir.join("panda_yaw.json");
    std::fs::write(&file, serde_json::to_string(&panda).unwrap()).unwrap();
    let yaw_robot = Robot::load(&file).unwrap();
    let f = dir.join("yaw.csv");
    let header = joints.replace("panda_joint7", "yaw");
    std::fs::write(&f, format!("{header},x,y,z\np0,{q},0.1,0,0.8\n")).unwrap();
    let log = handeye::io::read_csv_log(&yaw_robot, &f, false).unwrap();
    assert!(log.observations[0].rotation.is_none());
    assert_eq!(log.observations[0].q_arm[6], 0.4);
    for (what, cols, vals, needle) in [
        (
            "a partial group",
            "x,y,z,roll,pitch",
            "0.1,0,0.8,1,2",
            "roll, pitch, yaw",
        ),
        (
            "two groups",
            "x,y,z,rx,ry,rz,roll,pitch,yaw",
            "0.1,0,0.8,1,2,3,1,2,3",
            "two rotations",
        ),
        (
            "a quaternion not of norm 1",
            "x,y,z,qx,qy,qz,qw",
            "0.1,0,0.8,0.5,0.5,0.5,0.9",
            "norm",
        ),
        (
            "a rotation without its position",
            "rx,ry,rz",
            "0.1,0.2,0.3",
            "x, y, z",
        ),
        ("a non-number", "x,y,z,rx,ry,rz", "0.1,0,0.8,a,0,0", "`a`"),
    ] {
        let f = dir.join("bad.csv");
        std::fs::write(&f, format!("{joints},{cols}\np0,{q},{vals}\n")).unwrap();
        let e = handeye::io::read_csv_log(&robot, &f, false)
            .err()
            .unwrap_or_else(|| panic!("{what}: read"))
            .to_string();
        assert!(e.contains(needle) && e.contains("bad.csv"), "{what}: {e}");
    }
}

/// The CLI weighs measured rotations in only where the target's frame is fitted with them, and
/// refuses flags that contradict each other.
#[test]
fn the_cli_uses_rotations_only_with_the_targets_frame_free() {
    let dir = tempdir("board-cli");
    let run = |extra: &[&str]| {
        let out = dir.join("cal.json");
        let mut a = vec![
            "calibrate",
            "--robot",
            "robots/tiago_head_camera.json",
            "--data",
            "fixtures/tiago/logs/2023-11-27-center.csv",
            "--mode",
            "daily",
            "--camera-mount",
            "--out",
            out.to_str().unwrap(),
        ];
        a.extend_from_slice(extra);
        let o = common::handeye(&a);
        let v: serde_json::Value = if o.status.success() {
            serde_json::from_slice(&std::fs::read(&out).unwrap()).unwrap()
        } else {
            serde_json::Value::Null
        };
        (o, v)
    };
    // No --fixture: the board's rotation on the hand is unknown, so positions only, said.
    let (o, v) = run(&[]);
    assert!(o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("positions only this time"), "{err}");
    let (_, points) = run(&["--positions-only"]);
    assert_eq!(v["train"]["after"], points["train"]["after"]);
    // --fixture: the whole frame, rotations in (16 free parameters become 19 with the board's).
    let (o, v) = run(&["--fixture"]);
    assert!(o.status.success());
    let free: Vec<&str> = v["free"]
        .as_array()
        .unwrap()
        .iter()
        .map(|f| f["name"].as_str().unwrap())
        .collect();
    assert!(free.contains(&"fixture.rz"), "{free:?}");
    for bad in [
        ["--fixture-rotation", "--positions-only"],
        ["--rotation-mrad-per-mm=3", "--positions-only"],
    ] {
        let (o, _) = run(&bad);
        assert_eq!(o.status.code(), Some(2), "{bad:?}");
    }
}

/// A frame's rotation searched about its own axes moves its roll, pitch and yaw slots (what the
/// NEES's model-class check and reports map it to); the world never perturbs a fixture's rotation,
/// which no simulated measurement sees.
#[test]
fn local_rotations_name_their_slots_and_the_world_leaves_the_fixture_rotation_alone() {
    let robot = Robot::load(root().join("robots/tiago_head_camera.json")).unwrap();
    let idx = |n: &str| robot.rig.param_index(n).unwrap();
    assert_eq!(
        handeye::calib::free::name_slots(&robot, "camera.rx"),
        [idx("camera.roll"), idx("camera.pitch"), idx("camera.yaw")]
    );
    assert_eq!(
        handeye::calib::free::name_slots(&robot, "arm.theta2"),
        [idx("arm.theta2")]
    );
    assert!(handeye::calib::free::name_slots(&robot, "camera.rw").is_empty());
    let base = robot.params(None).unwrap().clone();
    for scope in [
        handeye::sim::truth::PerturbScope::Everything,
        handeye::sim::truth::PerturbScope::Mounts,
    ] {
        let p = handeye::sim::truth::perturb(
            &robot,
            &base,
            &handeye::sim::truth::Perturbation {
                length_sigma: 0.01,
                angle_sigma: 0.01,
                scope,
            },
            3,
            "truth",
        );
        for n in ["fixture.roll", "fixture.pitch", "fixture.yaw"] {
            assert_eq!(p[idx(n)], base[idx(n)], "{scope:?} moved {n}");
        }
        assert_ne!(p[idx("fixture.x")], base[idx("fixture.x")], "{scope:?}");
    }
}
