//! A joint shared by chains: a torso (a lift) whose readings lead every chain it carries. Its
//! kinematics against hand-composed frames and finite differences; TIAGo imported with its torso
//! lift (the URDF's `torso_lift_joint`) against the file that starts above it; the gauge it is
//! when it carries both the arm and the head, named on TIAGo's recorded session; and simulated
//! days on which the lift moves, with a fixed camera beside the robot (the lift identified) and
//! with the camera riding on it (a gauge, and nothing else changes).

mod common;

use common::{assert_ok, handeye, root, tempdir};
use handeye::calib::*;
use handeye::robot::{ChainId, Elementary, Frame, Params, Robot};
use rand::{RngExt, SeedableRng};
use serde_json::Value;

/// The Panda of `fixtures/panda_mdh.json` on a 0.3 m lift (`lift`, a prismatic torso joint at the
/// body frame), its camera fixed beside it (`carries: [arm]`) or riding on the lift too.
fn panda_on_a_lift(camera_rides: bool) -> Robot {
    let text = std::fs::read_to_string(root("fixtures/panda_mdh.json")).unwrap();
    let mut v: Value = serde_json::from_str(&text).unwrap();
    let carries = if camera_rides {
        serde_json::json!(["arm", "head"])
    } else {
        serde_json::json!(["arm"])
    };
    v["torso"] = serde_json::json!({
        "joints": [{"name": "lift", "type": "prismatic", "limits": [0.0, 0.3]}],
        "mount": {"xyz": [0.0, 0.0, 0.05], "rpy": [0.0, 0.0, 0.0]},
        "carries": carries,
    });
    v["parameter_sets"]["nominal"]["torso"] =
        serde_json::json!({"theta": [0], "d": [0.02], "alpha": [0], "a": [0]});
    Robot::from_json(&v.to_string(), "panda on a lift").unwrap()
}

/// `import-urdf` of PAL's TIAGo from base_footprint with its torso lift (torso_lift_link)
/// carrying the arm and the head, into `out`.
fn import_tiago_with_torso(out: &std::path::Path) -> std::process::Output {
    handeye(&[
        "import-urdf",
        &root("fixtures/urdf/tiago/tiago_48_hey5.urdf"),
        "--base",
        "base_footprint",
        "--torso-tip",
        "torso_lift_link",
        "--tip",
        "arm_7_link",
        "--head-base",
        "torso_lift_link",
        "--head-tip",
        "head_2_link",
        "--camera-link",
        "xtion_optical_frame",
        "--fixture",
        "0,0,0.1",
        "--radius",
        "0.02",
        "--out",
        out.to_str().unwrap(),
    ])
}

#[test]
fn a_chain_on_the_torso_is_the_torso_then_its_mount_then_its_links() {
    let robot = panda_on_a_lift(false);
    let rig = &robot.rig;
    let p = robot.params(None).unwrap();
    assert_eq!(rig.readings(ChainId::Arm(0)).len(), 8);
    assert_eq!(rig.readings(ChainId::Arm(0))[0].name, "lift");
    assert_eq!(rig.joints(ChainId::Arm(0)).len(), 7);
    assert!(rig.readings(ChainId::Head).is_empty());
    let lift = 0.17;
    let q = [0.3, -0.4, 0.2, -1.9, 0.1, 1.4, 0.6];
    let qa: Vec<f64> = std::iter::once(lift).chain(q).collect();
    // By hand: torso mount, Tz(d + lift), the arm's mount, then the arm's own links.
    let (xyz, rpy) = p.mount(rig, handeye::robot::MountId::Torso);
    let mut f = Frame::from_xyz_rpy(xyz, rpy);
    let d = p[rig.param_index("torso.d1").unwrap()];
    f = f.compose(&Frame::elementary(
        Elementary::Trans(handeye::robot::Axis::Z),
        d + lift,
    ));
    let (xyz, rpy) = p.mount(rig, handeye::robot::MountId::Arm(0));
    f = f.compose(&Frame::from_xyz_rpy(xyz, rpy));
    f = f.compose(&rig.chain_pose(p, ChainId::Arm(0), &qa).unwrap());
    let hand = rig.hand_pose(p, &qa).unwrap();
    assert!((hand.pos - f.pos).norm() < 1e-12 && (hand.rot - f.rot).norm() < 1e-12);
    // The lift raises the hand by exactly its reading (the torso's axis is the body's z).
    let mut up = qa.clone();
    up[0] += 0.1;
    let raised = rig.hand_pose(p, &up).unwrap();
    assert!((raised.pos - hand.pos - nalgebra::Vector3::new(0.0, 0.0, 0.1)).norm() < 1e-12);
    // One frame per reading, and the hand's last.
    let frames = rig
        .prepare(p)
        .unwrap()
        .link_frames(ChainId::Arm(0), &qa)
        .unwrap();
    assert_eq!(frames.len(), 9);
    assert!((frames[8].pos - hand.pos).norm() < 1e-12);
}

/// Every Jacobian column against central differences, for every slot and every reading, with the
/// torso under the arm only and under both chains (where its columns cancel to zero).
#[test]
fn the_jacobian_through_a_shared_torso_matches_finite_differences() {
    for rides in [false, true] {
        let robot = panda_on_a_lift(rides);
        let rig = &robot.rig;
        let mut p = robot.params(None).unwrap().clone();
        // Off the nominal in every slot the torso touches, so that no column is zero by accident.
        for name in [
            "torso.theta1",
            "torso.alpha1",
            "torso.a1",
            "torso_mount.roll",
        ] {
            p[rig.param_index(name).unwrap()] += 0.05;
        }
        let lift = 0.12;
        let qa: Vec<f64> = std::iter::once(lift)
            .chain([0.3, -0.4, 0.2, -1.9, 0.1, 1.4, 0.6])
            .collect();
        let qh: Vec<f64> = if rides { vec![lift] } else { vec![] };
        let mut jac = rig.jacobian_buffer();
        rig.fixture_in_eye_jacobian(&p, &qa, &qh, &mut jac).unwrap();
        let h = 1e-6;
        for k in 0..rig.n_params() {
            if rig.layout()[k].name.starts_with("stereo") {
                continue;
            }
            let at = |dv: f64| {
                let mut q = p.clone();
                q[k] += dv;
                rig.fixture_in_eye(&q, &qa, &qh).unwrap()
            };
            let num = (at(h) - at(-h)) / (2.0 * h);
            let ana = jac.params.column(k).into_owned();
            assert!(
                (num - ana).norm() < 1e-7 * (1.0 + num.norm()),
                "rides {rides}: d/d{} analytic {ana} numeric {num}",
                rig.layout()[k].name
            );
            if rides && rig.layout()[k].name.starts_with("torso") {
                assert!(
                    ana.norm() < 1e-12,
                    "{}: the torso cancels",
                    rig.layout()[k].name
                );
            }
        }
        // The masked path a calibration uses gives the same columns, none left from an earlier
        // pose (the buffer is filled at another pose first).
        let wanted: Vec<bool> = rig
            .layout()
            .iter()
            .map(|i| i.name.starts_with("torso") || i.name == "arm.theta2" || i.name == "arm.d3")
            .collect();
        let mask = rig.step_mask(&wanted);
        let prep = rig.prepare(&p).unwrap();
        let mut other = rig.jacobian_buffer();
        let qa2: Vec<f64> = qa.iter().map(|v| v * 0.5).collect();
        let qh2: Vec<f64> = qh.iter().map(|v| v * 0.5).collect();
        rig.fixture_in_eye_jacobian(&p, &qa2, &qh2, &mut other)
            .unwrap();
        let pose = rig.prepare_pose(&qa, &qh).unwrap();
        prep.fixture_in_eye_jacobian_masked(&pose, &mask, &mut other);
        for (k, w) in wanted.iter().enumerate() {
            if *w {
                assert!(
                    (other.params.column(k) - jac.params.column(k)).norm() < 1e-12,
                    "rides {rides}: masked column {}",
                    rig.layout()[k].name
                );
            }
        }
        // The lift's reading: in the arm's readings (and the head's): moving both together is
        // the sum of the two columns, zero when it carries both.
        let at = |dv: f64| {
            let mut a = qa.clone();
            a[0] += dv;
            let mut b = qh.clone();
            if rides {
                b[0] += dv;
            }
            rig.fixture_in_eye(&p, &a, &b).unwrap()
        };
        let num = (at(h) - at(-h)) / (2.0 * h);
        let mut ana = jac.arm.column(0).into_owned();
        if rides {
            ana += jac.head.column(0);
        }
        assert!(
            (num - ana).norm() < 1e-7,
            "rides {rides}: d/d lift {ana} against {num}"
        );
    }
}

/// TIAGo imported from base_footprint with its torso lift carrying both chains equals the file
/// that starts at torso_lift_link, at every lift: the torso cancels from what the camera sees.
/// The file round-trips through its JSON.
#[test]
fn tiago_with_its_torso_equals_tiago_from_above_it() {
    let dir = tempdir("tiago");
    let out = dir.join("tiago_torso.json");
    let run = import_tiago_with_torso(&out);
    assert_ok(&run);
    let text = String::from_utf8_lossy(&run.stdout);
    assert!(
        text.contains("torso 1 joint(s) (torso_lift_joint) carrying arm, head"),
        "{text}"
    );
    let torso = Robot::load(&out).unwrap();
    let above = Robot::load(root("robots/tiago_head_camera.json")).unwrap();
    let again = Robot::from_json(&torso.to_json(), "round trip").unwrap();
    assert_eq!(again.params(None).unwrap(), torso.params(None).unwrap());
    assert_eq!(
        again.rig.readings(ChainId::Head),
        torso.rig.readings(ChainId::Head)
    );
    let (pt, pa) = (torso.params(None).unwrap(), above.params(None).unwrap());
    let mut r = rand::rngs::StdRng::seed_from_u64(3);
    for _ in 0..20 {
        let lift: f64 = r.random_range(0.02..0.35);
        let qa: Vec<f64> = (0..7).map(|_| r.random_range(-1.0..1.0)).collect();
        let qh: Vec<f64> = (0..2).map(|_| r.random_range(-0.5..0.5)).collect();
        let with = |q: &[f64]| {
            std::iter::once(lift)
                .chain(q.iter().copied())
                .collect::<Vec<_>>()
        };
        let a = torso
            .rig
            .fixture_in_eye(pt, &with(&qa), &with(&qh))
            .unwrap();
        let b = above.rig.fixture_in_eye(pa, &qa, &qh).unwrap();
        assert!((a - b).norm() < 1e-9, "lift {lift}: {a} against {b}");
    }
}

/// Daily calibration of TIAGo's `center` session through the torso: the lift's offset is named
/// as the gauge it is (the torso carries the camera with the board), fixed, and the fit is the
/// one without the torso, to the digit.
#[test]
fn the_torso_under_both_chains_is_a_named_gauge_on_tiagos_session() {
    let dir = tempdir("gauge");
    let out = dir.join("tiago_torso.json");
    assert_ok(&import_tiago_with_torso(&out));
    let torso = Robot::load(&out).unwrap();
    let above = Robot::load(root("robots/tiago_head_camera.json")).unwrap();
    let log = handeye::io::read_csv_log(
        &above,
        std::path::Path::new(&root("fixtures/tiago/logs/2023-11-27-center.csv")),
        false,
    )
    .unwrap();
    // The protocol's torso reading for this session: 0.30 m (assumed), in both chains.
    let lift = |q: &[f64]| {
        std::iter::once(0.30)
            .chain(q.iter().copied())
            .collect::<Vec<_>>()
    };
    let obs: Vec<Observation> = log
        .observations
        .iter()
        .map(|o| Observation {
            q_arm: lift(&o.q_arm),
            q_head: lift(&o.q_head),
            ..o.clone()
        })
        .collect();
    let opts = CalibOptions {
        selection: Selection::Mode {
            mode: Mode::Daily,
            extras: Extras {
                fixture: true,
                camera_mount: true,
                ..Default::default()
            },
        },
        rotation_rad_per_m: None,
        ..CalibOptions::default()
    };
    let with = calibrate(
        &torso,
        Start::new(torso.params(None).unwrap(), "nominal"),
        &obs,
        &opts,
    )
    .unwrap();
    let without = calibrate(
        &above,
        Start::new(above.params(None).unwrap(), "nominal"),
        &log.observations,
        &opts,
    )
    .unwrap();
    assert!(with.converged, "{:?}", with.warnings);
    assert!(with.fixed_unidentifiable.contains(&"torso.d1".to_string()));
    let said = with.warnings.join("\n");
    assert!(
        said.contains(
            "torso.d1 does not move the predictions at all (the torso carries the head and the arm"
        ),
        "{said}"
    );
    assert!(
        (with.train.after.rms - without.train.after.rms).abs() < 1e-9,
        "{} against {}",
        with.train.after.rms,
        without.train.after.rms
    );
    // A torso reading that differs between the chains is one joint read twice: the pose is
    // skipped and says so.
    let mut bad = obs.clone();
    bad[0].q_head[0] = 0.25;
    let (_, skipped) = check_observations(&torso, &bad);
    assert_eq!(skipped.len(), 1);
    assert!(
        skipped[0]
            .reason
            .contains("torso joint torso_lift_joint reads 0.3"),
        "{}",
        skipped[0].reason
    );
}

/// Days on which the lift moves (each pose at a reading drawn over its whole 0.3 m range), the
/// true lift's zero 6 mm off the file's and the arm's offsets a few mrad off. With the camera
/// fixed beside the robot, daily calibration identifies the lift's zero with the arm's; with the
/// camera riding on the lift, the lift's zero is the named gauge and the arm's offsets come back
/// all the same.
#[test]
fn a_moving_lift_is_identified_beside_a_fixed_camera_and_a_gauge_under_a_riding_one() {
    for rides in [false, true] {
        let robot = panda_on_a_lift(rides);
        let rig = &robot.rig;
        let nominal = robot.params(None).unwrap().clone();
        let mut truth: Params = nominal.clone();
        let lift_zero = rig.param_index("torso.d1").unwrap();
        truth[lift_zero] += 0.006;
        for (j, d) in [(1, 4e-3), (2, -3e-3), (4, 5e-3), (6, -2e-3)] {
            truth[rig.param_index(&format!("arm.theta{j}")).unwrap()] += d;
        }
        let poses = handeye::sim::poses::generate_poses(
            &robot,
            &nominal,
            &truth,
            &Default::default(),
            17,
            "lift",
            40,
        )
        .unwrap();
        let lifts: Vec<f64> = poses.iter().map(|p| p.q_arm[0]).collect();
        let spread = lifts.iter().cloned().fold(f64::MIN, f64::max)
            - lifts.iter().cloned().fold(f64::MAX, f64::min);
        assert!(spread > 0.2, "the lift moves over the day: {spread} m");
        let prep = rig.prepare(&truth).unwrap();
        let obs: Vec<Observation> = poses
            .iter()
            .enumerate()
            .map(|(i, p)| {
                if rides {
                    assert_eq!(p.q_head, vec![p.q_arm[0]], "one lift, one reading");
                }
                Observation {
                    id: format!("p{i}"),
                    arm: 0,
                    q_arm: p.q_arm.clone(),
                    q_head: p.q_head.clone(),
                    measured: prep.fixture_in_eye(&p.q_arm, &p.q_head).unwrap(),
                    covariance: None,
                    radius: None,
                    rotation: None,
                }
            })
            .collect();
        let opts = CalibOptions {
            selection: Selection::Mode {
                mode: Mode::Daily,
                extras: Extras::default(),
            },
            rotation_rad_per_m: None,
            weighting: Weighting::Isotropic { sigma: 1e-3 },
            ..CalibOptions::default()
        };
        let cal = calibrate(&robot, Start::new(&nominal, "nominal"), &obs, &opts).unwrap();
        assert!(cal.converged, "rides {rides}: {:?}", cal.warnings);
        assert!(
            cal.train.after.rms < 1e-8,
            "rides {rides}: {}",
            cal.train.after.rms
        );
        let got = &cal.params.values;
        for j in [1, 2, 4, 6] {
            let k = rig.param_index(&format!("arm.theta{j}")).unwrap();
            assert!(
                (got[k] - truth[k]).abs() < 1e-8,
                "rides {rides}: arm.theta{j}"
            );
        }
        if rides {
            assert!(cal.fixed_unidentifiable.contains(&"torso.d1".to_string()));
            assert_eq!(
                got[lift_zero], nominal[lift_zero],
                "a gauge stays at its start"
            );
        } else {
            assert!(!cal.fixed_unidentifiable.contains(&"torso.d1".to_string()));
            assert!(
                (got[lift_zero] - truth[lift_zero]).abs() < 1e-8,
                "the lift's zero: {} against {}",
                got[lift_zero],
                truth[lift_zero]
            );
        }
    }
}

/// The study `scenarios/studies/panda_on_a_lift.json`: the lift moving through the day, its zero
/// 6 mm off, daily calibration at the noise floor on held-out poses, against its baseline.
#[test]
fn the_lift_study_passes_at_the_noise_floor() {
    let out = handeye(&[
        "suite",
        "-q",
        &root("scenarios/studies/panda_on_a_lift.json"),
    ]);
    assert_ok(&out);
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        text.contains("| theory | Daily / Daily, the lift with the arm / held_out | held-out whitened error / floor |"),
        "{text}"
    );
    assert!(text.contains("all 1 scenario(s) pass"), "{text}");
}

/// The world's joint errors on a torso that carries the arm and the camera: one lift, one
/// reading (the arm's and the head's copies agree, so the calibration keeps the pose), read
/// exactly (the budget's degrees are the revolute joints'), and not bent by the arm's compliance.
#[test]
fn the_world_reads_a_shared_lift_once() {
    let robot = panda_on_a_lift(true);
    let truth = robot.params(None).unwrap();
    let u = handeye::sim::unmodeled::Unmodeled {
        joint_noise_deg: 0.6,
        encoder_step_deg: 0.05,
        compliance_deg_per_nm: 0.1,
        link_mass_kg_per_m: 3.0,
        payload_kg: 0.5,
        ..Default::default()
    };
    let enc_arm = [0.173, 0.3, -0.4, 0.2, -1.9, 0.1, 1.4, 0.6];
    let enc_head = [0.173];
    let mut r = rand::rngs::StdRng::seed_from_u64(5);
    for _ in 0..10 {
        let t = handeye::sim::unmodeled::apply(&u, &robot, truth, &[&enc_arm], &enc_head, &mut r)
            .unwrap();
        assert_eq!(t.reading_arms[0][0], 0.173, "the lift reads its encoder");
        assert_eq!(t.reading_head[0], t.reading_arms[0][0]);
        assert_eq!(t.physical_head[0], t.physical_arms[0][0]);
        assert_eq!(t.physical_arms[0][0], 0.173, "no compliance along the lift");
        assert!(
            t.reading_arms[0][1] != 0.3,
            "the arm's joints are read with noise"
        );
        let obs = Observation {
            id: "p".into(),
            arm: 0,
            q_arm: t.reading_arms[0].clone(),
            q_head: t.reading_head.clone(),
            measured: nalgebra::Vector3::new(0.0, 0.0, 1.0),
            covariance: None,
            radius: None,
            rotation: None,
        };
        assert!(check_observations(&robot, &[obs]).1.is_empty());
    }
}
