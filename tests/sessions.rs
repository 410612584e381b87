//! A calibration over several sessions (`calib::sessions`, `handeye sessions`): the kinematics
//! shared, each session's target grasp and joint zeros its own. On synthetic sessions of the Panda
//! (fixed camera) whose truth is known, and on TIAGo's recorded ones.

mod common;

use common::{assert_fails, assert_ok, handeye, root, tempdir};
use handeye::calib::sessions::{calibrate_sessions, PerSession, Session};
use handeye::calib::*;
use handeye::robot::{Params, Robot};
use rand::{RngExt, SeedableRng};

fn panda() -> Robot {
    Robot::load(root("fixtures/panda_mdh.json")).unwrap()
}

fn full_with_target() -> Selection {
    Selection::Mode {
        mode: Mode::Full,
        extras: Extras {
            fixture: true,
            ..Default::default()
        },
    }
}

fn options(sigma: f64) -> CalibOptions {
    CalibOptions {
        selection: full_with_target(),
        weighting: Weighting::Isotropic { sigma },
        rotation_rad_per_m: None,
        outlier_k: None,
        ..CalibOptions::default()
    }
}

/// Two days of one robot: the same kinematics (every full-mode length and twist off its nominal
/// by a millimetre or a milliradian), the ball re-grasped 2 cm away on day 2, and day 2's joint
/// zeros moved by a few milliradians (a power cycle). 30 poses a day, measured with `noise` m of
/// isotropic noise.
struct Days {
    robot: Robot,
    nominal: Params,
    truth: [Params; 2],
    obs: [Vec<Observation>; 2],
}

fn days(noise: f64, seed: u64) -> Days {
    let robot = panda();
    let nominal = robot.params(None).unwrap().clone();
    let rig = &robot.rig;
    let free = FreeSet::for_mode(&robot, &nominal, Mode::Full, &Extras::default()).unwrap();
    let mut shared = nominal.clone();
    for (k, p) in free.params.iter().enumerate() {
        // arm.a7 is the shared end of the ball's gauge (`fixture.z acts as -11.364 arm.theta6
        // +2.273 arm.a7`), which the calibration holds at its start: its truth is the start.
        let is_offset = p.name.contains(".theta");
        if !is_offset && p.name != "arm.a7" {
            let v = if k % 2 == 0 { 1e-3 } else { -1e-3 };
            shared[p.root] += v;
            for &(f, s) in &p.followers {
                shared[f] += s * v;
            }
        }
    }
    let mut day2 = shared.clone();
    let fx = rig.param_index("fixture.x").unwrap();
    let fy = rig.param_index("fixture.y").unwrap();
    let fz = rig.param_index("fixture.z").unwrap();
    day2[fx] += 0.02;
    day2[fy] -= 0.01;
    day2[fz] += 0.01;
    for (j, d) in [(2, 3e-3), (4, -2e-3), (5, 4e-3)] {
        day2[rig.param_index(&format!("arm.theta{j}")).unwrap()] += d;
    }
    let truth = [shared, day2];
    let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
    let obs = [0, 1].map(|d| {
        let poses = handeye::sim::poses::generate_poses(
            &robot,
            &nominal,
            &truth[d],
            &Default::default(),
            seed,
            if d == 0 { "day1" } else { "day2" },
            30,
        )
        .unwrap();
        let prep = rig.prepare(&truth[d]).unwrap();
        poses
            .iter()
            .enumerate()
            .map(|(i, p)| {
                let n = nalgebra::Vector3::from_fn(|_, _| {
                    let u: f64 = rng.random_range(-1.0..1.0);
                    u * noise * 3f64.sqrt()
                });
                Observation {
                    id: format!("d{d}p{i}"),
                    arm: 0,
                    q_arm: p.q_arm.clone(),
                    q_head: p.q_head.clone(),
                    measured: prep.fixture_in_eye(&p.q_arm, &p.q_head).unwrap() + n,
                    covariance: None,
                    radius: None,
                    rotation: None,
                }
            })
            .collect::<Vec<_>>()
    });
    Days {
        robot,
        nominal,
        truth,
        obs,
    }
}

fn sessions(d: &Days) -> [Session<'_>; 2] {
    [
        Session {
            name: "day1",
            observations: &d.obs[0],
        },
        Session {
            name: "day2",
            observations: &d.obs[1],
        },
    ]
}

fn per_day() -> PerSession {
    PerSession {
        target: true,
        offsets: true,
        ..Default::default()
    }
}

/// Exact measurements: the shared kinematics and each day's grasp and joint zeros come back to
/// rounding. One calibration of the pooled poses (one grasp, one set of zeros) cannot fit them:
/// its residuals stay at millimetres. The ball's gauge along joint 7's axis is held by the shared
/// arm.a7, not by each day's fixture.z (one direction over both days; fixing fixture.z would
/// remove one per day, and day 2's grasp is 1 cm further out along the axis).
#[test]
fn two_days_recover_the_shared_kinematics_and_each_days_grasp_and_zeros() {
    let d = days(0.0, 7);
    let cal = calibrate_sessions(
        &d.robot,
        &d.nominal,
        &sessions(&d),
        &per_day(),
        &options(1e-3),
    )
    .unwrap();
    assert!(cal.converged, "{:?}", cal.warnings);
    assert_eq!(
        cal.fixed,
        ["arm.a7", "arm.theta7"],
        "the gauges: {:?}",
        cal.warnings
    );
    for (s, fit) in cal.sessions.iter().enumerate() {
        assert!(fit.after_rms_m < 1e-9, "{}: {}", fit.name, fit.after_rms_m);
        assert!(
            fit.before_rms_m > 1e-3,
            "{}: {} before",
            fit.name,
            fit.before_rms_m
        );
        for (k, info) in d.robot.rig.layout().iter().enumerate() {
            let got = fit.params.values[k];
            let want = d.truth[s][k];
            let diff = handeye::robot::wrap_angle(got - want);
            assert!(
                diff.abs() < 1e-7,
                "{} {}: {got} against the truth {want}",
                fit.name,
                info.name
            );
        }
    }
    // Each day's own: its grasp and its joint zeros; the lengths and twists are shared.
    assert!(cal
        .shared
        .iter()
        .all(|e| !e.name.contains(".theta") && !e.name.starts_with("fixture")));
    assert!(cal.sessions[1].own.iter().any(|e| e.name == "arm.theta2"));
    assert!(cal.sessions[1].own.iter().any(|e| e.name == "fixture.x"));

    let pooled: Vec<Observation> = d.obs.iter().flatten().cloned().collect();
    let one = calibrate(
        &d.robot,
        Start::new(&d.nominal, "nominal"),
        &pooled,
        &options(1e-3),
    )
    .unwrap();
    assert!(
        one.train.after.rms > 3e-3,
        "one grasp for both days fits to {} m",
        one.train.after.rms
    );
}

/// With noise, the uncertainties say how far the estimates are from the truth: every variable's
/// error within 4 of its standard deviations, and the variance factor near 1 (the noise's sigma
/// is the weighting's).
#[test]
fn the_uncertainties_over_sessions_cover_the_truth() {
    let sigma = 1e-3;
    let d = days(sigma, 11);
    let cal = calibrate_sessions(
        &d.robot,
        &d.nominal,
        &sessions(&d),
        &per_day(),
        &options(sigma),
    )
    .unwrap();
    assert!(cal.converged);
    assert!(
        (0.6..1.5).contains(&cal.variance_factor),
        "variance factor {}",
        cal.variance_factor
    );
    let rig = &d.robot.rig;
    let check = |s: usize, e: &handeye::calib::sessions::Estimate| {
        let k = rig.param_index(&e.name).unwrap();
        let err = handeye::robot::wrap_angle(cal.sessions[s].params.values[k] - d.truth[s][k]);
        assert!(
            err.abs() < 4.0 * e.std && e.std.is_finite(),
            "{}: {} off the truth, sd {}",
            e.name,
            err,
            e.std
        );
    };
    for e in &cal.shared {
        check(0, e);
    }
    for s in 0..2 {
        for e in &cal.sessions[s].own {
            check(s, e);
        }
    }
}

/// A session too small to tell its own variables: the stacked Jacobian at the answer cannot see
/// them, the report names them, and the calibration is not "converged".
#[test]
fn a_session_too_small_for_its_own_variables_is_named_and_not_converged() {
    let mut d = days(0.0, 3);
    d.obs[1].truncate(2);
    let cal = calibrate_sessions(
        &d.robot,
        &d.nominal,
        &sessions(&d),
        &per_day(),
        &options(1e-3),
    )
    .unwrap();
    assert!(!cal.converged);
    let w = cal.warnings.join("\n");
    assert!(w.contains("cannot identify day2/"), "{w}");
    // Day 2 owns 9 variables (6 joint offsets, the ball's point) and has 6 rows: at least 3
    // directions, and every variable they move, have no finite uncertainty.
    let unseen = cal.sessions[1]
        .own
        .iter()
        .filter(|e| e.std.is_infinite())
        .count();
    assert!(
        unseen >= 3,
        "{unseen} of day 2's variables without an uncertainty"
    );
}

#[test]
fn bad_sessions_are_errors() {
    let d = days(0.0, 5);
    let one = [Session {
        name: "day1",
        observations: &d.obs[0],
    }];
    let e = calibrate_sessions(&d.robot, &d.nominal, &one, &per_day(), &options(1e-3)).unwrap_err();
    assert!(e.to_string().contains("at least two sessions"), "{e}");
    let twice = [
        Session {
            name: "day1",
            observations: &d.obs[0],
        },
        Session {
            name: "day1",
            observations: &d.obs[1],
        },
    ];
    let e =
        calibrate_sessions(&d.robot, &d.nominal, &twice, &per_day(), &options(1e-3)).unwrap_err();
    assert!(e.to_string().contains("given twice"), "{e}");
    let unknown = PerSession {
        names: vec!["camera.x".into()],
        ..Default::default()
    };
    let e = calibrate_sessions(
        &d.robot,
        &d.nominal,
        &sessions(&d),
        &unknown,
        &options(1e-3),
    )
    .unwrap_err();
    assert!(e.to_string().contains("camera.x"), "{e}");
}

/// `handeye sessions` on two of TIAGo's recorded sessions: one board point each, the joint
/// offsets and the camera frame shared; each session's file loads as a calibration result.
#[test]
fn the_command_calibrates_recorded_sessions_and_writes_loadable_results() {
    let dir = tempdir("tiago");
    let robot = root("robots/tiago_head_camera.json");
    let logs = root("fixtures/tiago/logs");
    let run = handeye(&[
        "sessions",
        "--robot",
        &robot,
        "--mode",
        "daily",
        "--fixture",
        "--camera-mount",
        "--per-session",
        "target",
        "--positions-only",
        "--data",
        &format!("{logs}/2023-11-27-center.csv"),
        "--data",
        &format!("{logs}/2023-10-27-test1.csv"),
        "--out-dir",
        dir.to_str().unwrap(),
    ]);
    assert_ok(&run);
    let text = String::from_utf8_lossy(&run.stdout);
    assert!(
        text.contains("19 variables (13 shared, 3 per session)"),
        "{text}"
    );
    assert!(text.contains("| 2023-11-27-center | 17 |"), "{text}");
    for s in ["2023-11-27-center", "2023-10-27-test1"] {
        let file = dir.join(format!("{s}.json"));
        let p = load_params(&Robot::load(&robot).unwrap(), &file).unwrap();
        assert!(p.as_slice().iter().all(|v| v.is_finite()));
        // It is a start for the other commands.
        assert_ok(&handeye(&[
            "evaluate",
            "--robot",
            &robot,
            "--params",
            file.to_str().unwrap(),
            "--data",
            &format!("{logs}/{s}.csv"),
        ]));
    }
    // One session is `calibrate`'s job.
    assert_fails(
        &handeye(&[
            "sessions",
            "--robot",
            &robot,
            "--mode",
            "daily",
            "--data",
            &format!("{logs}/2023-11-27-center.csv"),
        ]),
        &["two or more sessions"],
    );
}
