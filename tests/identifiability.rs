//! Identifiability that holds: a head camera's frame at the roll-pitch-yaw lock searched about its
//! own axes (its Jacobian against finite differences), each gauge named once with the joint
//! offset fixed, directions that close on the way found at the answer, angles reported wrapped,
//! and no "converged" with a free parameter that has no uncertainty. On TIAGo's recorded session
//! (fixtures/tiago) and on synthetic data where the truth is known.

use handeye::calib::*;
use handeye::robot::{ChainId, Params, Robot};

fn root() -> std::path::PathBuf {
    std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn tiago() -> Robot {
    Robot::load(root().join("robots/tiago_head_camera.json")).unwrap()
}

fn center(robot: &Robot) -> Vec<Observation> {
    let log = handeye::io::read_csv_log(
        robot,
        &root().join("fixtures/tiago/logs/2023-11-27-center.csv"),
        false,
    )
    .unwrap();
    assert_eq!(log.observations.len(), 17);
    log.observations
}

fn daily_with_frames() -> Selection {
    Selection::Mode {
        mode: Mode::Daily,
        extras: Extras {
            fixture: true,
            camera_mount: true,
            ..Default::default()
        },
    }
}

/// Positions only: the board's origin as the measured point (its rotation is another test's).
fn options(selection: Selection) -> CalibOptions {
    CalibOptions {
        selection,
        rotation_rad_per_m: None,
        ..CalibOptions::default()
    }
}

/// TIAGo's optical frame sits at pitch -90 deg in head_2's DH frame (its x axis along the tilt
/// axis), where roll and yaw turn about one axis. Searched as roll-pitch-yaw, the camera could
/// turn about two of its axes only, and the analysis named camera.roll and camera.yaw as the same
/// direction twice. Searched about its own axes, there are exactly two gauges, each named once:
/// arm_7's offset with the free board point, and head_2's with the free camera frame; the
/// offsets are what is fixed.
#[test]
fn a_head_camera_at_the_tilt_lock_is_searched_about_its_own_axes_and_each_gauge_named_once() {
    let robot = tiago();
    let start = robot.params(None).unwrap();
    let camera = start[robot.rig.param_index("camera.pitch").unwrap()];
    assert!(
        (camera.abs() - std::f64::consts::FRAC_PI_2).abs() < 1e-6,
        "the test needs the camera at the lock: pitch {camera}"
    );
    let obs = center(&robot);
    let cal = calibrate(
        &robot,
        Start::new(start, "nominal"),
        &obs,
        &options(daily_with_frames()),
    )
    .unwrap();
    let names: Vec<&str> = cal.free.iter().map(|f| f.name.as_str()).collect();
    for n in [
        "camera.rx",
        "camera.ry",
        "camera.rz",
        "fixture.x",
        "arm.theta1",
    ] {
        assert!(names.contains(&n), "{n} free: {names:?}");
    }
    let id = &cal.identifiability;
    assert_eq!(id.n_params, 18);
    assert_eq!(id.rank, 16, "{:?}", id.null_directions);
    let dependent: Vec<&str> = id
        .null_directions
        .iter()
        .map(|d| d.parameter.as_str())
        .collect();
    assert_eq!(dependent, ["arm.theta7", "head.theta2"]);
    assert_eq!(cal.fixed_unidentifiable, ["arm.theta7", "head.theta2"]);
    let head2 = &id.null_directions[1];
    assert!(
        head2
            .acts_as
            .first()
            .is_some_and(|(n, c)| n == "camera.rx" && (c.abs() - 1.0).abs() < 1e-6),
        "head_2 turns the camera about its own x axis: {}",
        head2.description
    );
    assert!(cal.converged, "{}", cal.termination_detail);
    for f in &cal.free {
        assert!(
            f.std.is_finite() && f.std > 0.0,
            "{} has std {}",
            f.name,
            f.std
        );
    }
    // Searched about three axes, the camera fits better than about one: the peer's position-only
    // fit of arm_1..6 with both frames is 14.60 mm RMS (FIGAROH, tiago-head-camera study).
    let rms_mm = cal.train.after.rms * 1e3;
    assert!(rms_mm < 14.60, "training RMS {rms_mm:.2} mm");
}

/// The Jacobian of the camera frame's rotation vector against central differences of the
/// residuals, away from its start (where the right Jacobian of SO(3) matters), for a head camera
/// (the camera frame) and a fixed one (the head mount of a head without joints).
#[test]
fn the_local_rotation_jacobian_matches_finite_differences() {
    let ur5e = Robot::load(root().join("robots/ur5e_fixed_camera.json")).unwrap();
    let ur5e_obs: Vec<Observation> = {
        let truth = ur5e.params(None).unwrap();
        let poses = handeye::sim::poses::generate_poses(
            &ur5e,
            truth,
            truth,
            &Default::default(),
            3,
            "jac",
            12,
        )
        .unwrap();
        handeye::sim::point_observations(
            &ur5e,
            truth,
            &poses,
            &handeye::sim::noise::PointNoise {
                lateral: 0.0005,
                along_ray: 0.002,
                range_power: 0.0,
            },
            3,
            "jac-noise",
        )
    };
    let t = tiago();
    let t_obs = center(&t);
    for (robot, obs, mount) in [(&t, &t_obs, "camera"), (&ur5e, &ur5e_obs, "head_mount")] {
        let start = robot.params(None).unwrap().clone();
        let Selection::Mode { mode, extras } = daily_with_frames() else {
            unreachable!()
        };
        let free = FreeSet::for_mode(robot, &start, mode, &extras).unwrap();
        assert_eq!(free.rotations.len(), 1, "{mount}");
        let rot: Vec<usize> = (0..free.len())
            .filter(|&k| free.params[k].name.starts_with(&format!("{mount}.r")))
            .collect();
        assert_eq!(rot.len(), 3, "{mount}: {:?}", free.names());
        let problem = Problem::new(
            &robot.rig,
            start.clone(),
            free.clone(),
            obs,
            Weighting::Isotropic { sigma: 0.002 },
            Loss::L2,
            None,
        );
        let mut x = free.values(&start);
        // Away from the start: a rotation of 0.3 rad about a skew axis, and moved lengths.
        for (k, &i) in rot.iter().enumerate() {
            x[i] = [0.2, -0.15, 0.17][k];
        }
        let mut buf = robot.rig.jacobian_buffer();
        let j = problem.linearize(&x, &mut buf).jacobian;
        let h = 1e-6;
        for &c in &rot {
            let mut xp = x.clone();
            let mut xm = x.clone();
            xp[c] += h;
            xm[c] -= h;
            let rp = problem.linearize(&xp, &mut buf).residuals;
            let rm = problem.linearize(&xm, &mut buf).residuals;
            let fd = (rp - rm) / (2.0 * h);
            let col = j.column(c);
            let err = (&fd - col).amax();
            assert!(
                err <= 1e-6 * fd.amax().max(1.0),
                "{mount} {}: analytic and central difference differ by {err:e} (column max {:e})",
                free.params[c].name,
                fd.amax()
            );
        }
        // The values of a parameter vector are the rotation vector from the start's rotation.
        let back = free.values(&free.apply(&start, &x));
        for (a, b) in back.iter().zip(&x) {
            assert!(
                (a - b).abs() < 1e-12,
                "{mount}: values(apply(x)) = {a} for {b}"
            );
        }
    }
}

/// A target point started off the last joint's axis whose answer is on it: at the start the
/// joint's offset moves the point, at the answer it moves nothing. Checked only at the start, the
/// offset stayed free with no uncertainty (and the solver free to walk it); checked at the answer,
/// it is fixed and the fit repeated, and every free parameter has an uncertainty.
#[test]
fn a_direction_that_closes_on_the_way_is_found_at_the_answer_and_fixed() {
    let robot = Robot::load(root().join("fixtures/panda_mdh.json")).unwrap();
    let truth = robot.params(None).unwrap().clone();
    let fx = robot.rig.param_index("fixture.x").unwrap();
    assert_eq!(truth[fx], 0.0, "the Panda's ball is on joint 7's axis");
    let poses = handeye::sim::poses::generate_poses(
        &robot,
        &truth,
        &truth,
        &Default::default(),
        5,
        "closing",
        20,
    )
    .unwrap();
    // Exact measurements: the answer has the point on the axis to rounding.
    let prep = robot.rig.prepare(&truth).unwrap();
    let obs: Vec<Observation> = poses
        .iter()
        .enumerate()
        .map(|(i, p)| Observation {
            rotation: None,
            id: format!("p{i}"),
            arm: 0,
            radius: None,
            q_arm: p.q_arm.clone(),
            q_head: p.q_head.clone(),
            measured: prep.fixture_in_eye(&p.q_arm, &p.q_head).unwrap(),
            covariance: None,
        })
        .collect();
    let mut start: Params = truth.clone();
    start[fx] = 0.03;
    let theta7 = robot
        .rig
        .param_index(&format!("{}.theta7", robot.rig.chain_name(ChainId::Arm(0))))
        .unwrap();
    let names = vec![robot.rig.layout()[theta7].name.clone(), "fixture.x".into()];
    let mut opts = options(Selection::Names {
        names,
        extras: Extras::default(),
    });
    opts.weighting = Weighting::Isotropic { sigma: 0.001 };
    opts.outlier_k = None;
    let cal = calibrate(&robot, Start::new(&start, "off axis"), &obs, &opts).unwrap();
    assert_eq!(
        cal.identifiability.rank, 2,
        "both move the point at the start"
    );
    let at = cal
        .identifiability_at_solution
        .as_ref()
        .expect("the answer's analysis is reported");
    assert_eq!(at.null_directions.len(), 1, "{:?}", at.null_directions);
    assert!(
        cal.warnings.iter().any(|w| w.contains("at the answer")),
        "{:?}",
        cal.warnings
    );
    assert_eq!(
        cal.fixed_unidentifiable,
        [robot.rig.layout()[theta7].name.clone()]
    );
    assert_eq!(cal.free.len(), 1);
    assert!(
        cal.free[0].value.abs() < 1e-6,
        "fixture.x {}",
        cal.free[0].value
    );
    assert!(cal.free[0].std.is_finite());
    assert!(cal.converged, "{:?}", cal.warnings);
    assert!(cal.params.values[theta7] == start[theta7]);
}

/// Kept free on purpose, a direction the data cannot see leaves a parameter without an
/// uncertainty: the calibration is then not reported as converged, and says which.
#[test]
fn a_free_parameter_without_an_uncertainty_is_never_converged() {
    let robot = tiago();
    let start = robot.params(None).unwrap();
    let obs = center(&robot);
    let mut opts = options(daily_with_frames());
    opts.unidentifiable = Unidentifiable::Keep;
    let cal = calibrate(&robot, Start::new(start, "nominal"), &obs, &opts).unwrap();
    assert!(cal.free.iter().any(|f| !f.std.is_finite()));
    assert!(!cal.converged);
    assert!(
        cal.warnings
            .iter()
            .any(|w| w.contains("not reported as converged") && w.contains("arm.theta7")),
        "{:?}",
        cal.warnings
    );
}

/// A start a full turn away on a joint offset gives the same fit, reported within half a turn.
#[test]
fn angles_are_reported_wrapped() {
    let robot = tiago();
    let mut start = robot.params(None).unwrap().clone();
    let t1 = robot.rig.param_index("arm.theta1").unwrap();
    let plain = start[t1];
    start[t1] += 4.0 * std::f64::consts::PI;
    let obs = center(&robot);
    let opts = options(daily_with_frames());
    let turned = calibrate(&robot, Start::new(&start, "turned"), &obs, &opts).unwrap();
    start[t1] = plain;
    let cal = calibrate(&robot, Start::new(&start, "nominal"), &obs, &opts).unwrap();
    for (k, info) in robot.rig.layout().iter().enumerate() {
        if info.kind == handeye::robot::ParamKind::Angle {
            let v = turned.params.values[k];
            assert!(v.abs() <= std::f64::consts::PI, "{} = {v}", info.name);
        }
    }
    let f = turned.free.iter().find(|f| f.name == "arm.theta1").unwrap();
    assert!(
        f.value.abs() <= std::f64::consts::PI,
        "free arm.theta1 = {}",
        f.value
    );
    let a = turned.params.values[t1];
    let b = cal.params.values[t1];
    assert!((a - b).abs() < 1e-6, "the same answer: {a} and {b}");
    assert!((turned.train.after.rms - cal.train.after.rms).abs() < 1e-9);
}
