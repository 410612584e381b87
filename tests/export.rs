//! Exports checked by reading them back: the URDF with an independent URDF parser (urdf-rs) and an
//! independent chaining of its origins and axes must give our forward kinematics to 1e-9 m; a
//! calibration exported as a set of the robot file loads back as the same numbers.

use handeye::robot::{Params, Robot};
use handeye::sim::truth::{perturb, PerturbScope, Perturbation};
use nalgebra::{Isometry3, Rotation3, Translation3, UnitQuaternion, Vector3};
use rand::{RngExt, SeedableRng};
use std::collections::HashMap;

mod common;

use common::{assert_ok, handeye, root, tempdir};

/// Pose of `link` in `body` by walking the URDF's joints from the root, with joint values by name.
fn link_pose(robot: &urdf_rs::Robot, link: &str, q: &HashMap<String, f64>) -> Isometry3<f64> {
    let by_child: HashMap<&str, &urdf_rs::Joint> = robot
        .joints
        .iter()
        .map(|j| (j.child.link.as_str(), j))
        .collect();
    let mut chain = Vec::new();
    let mut at = link;
    while let Some(j) = by_child.get(at) {
        chain.push(*j);
        at = j.parent.link.as_str();
    }
    assert_eq!(at, "body", "every link hangs from body");
    let mut t = Isometry3::identity();
    for j in chain.iter().rev() {
        let o = &j.origin;
        // URDF rpy: fixed-axis roll, pitch, yaw: R = Rz(yaw) Ry(pitch) Rx(roll).
        let r = Rotation3::from_euler_angles(o.rpy[0], o.rpy[1], o.rpy[2]);
        let origin = Isometry3::from_parts(
            Translation3::new(o.xyz[0], o.xyz[1], o.xyz[2]),
            UnitQuaternion::from_rotation_matrix(&r),
        );
        let axis = Vector3::new(j.axis.xyz[0], j.axis.xyz[1], j.axis.xyz[2]);
        let v = q.get(&j.name).copied().unwrap_or(0.0);
        let motion = match j.joint_type {
            urdf_rs::JointType::Revolute | urdf_rs::JointType::Continuous => Isometry3::from_parts(
                Translation3::identity(),
                UnitQuaternion::from_axis_angle(&nalgebra::Unit::new_normalize(axis), v),
            ),
            urdf_rs::JointType::Prismatic => {
                Isometry3::from_parts(Translation3::from(axis * v), UnitQuaternion::identity())
            }
            _ => Isometry3::identity(),
        };
        t = t * origin * motion;
    }
    t
}

fn check(robot_file: &str, seed: u64) {
    let robot = Robot::load(root(robot_file)).unwrap();
    let nominal = robot.params(None).unwrap().clone();
    // Not the file's round numbers: every parameter perturbed.
    let pert = Perturbation {
        length_sigma: 0.01,
        angle_sigma: 2f64.to_radians(),
        scope: PerturbScope::Everything,
    };
    let params: Params = perturb(&robot, &nominal, &pert, seed, "urdf");
    let text = handeye::io::urdf::to_urdf(&robot, &params, "test");
    let urdf = urdf_rs::read_from_string(&text).expect("urdf-rs parses what we write");
    let rig = &robot.rig;
    let arm = rig.joints(handeye::robot::ChainId::Arm(0));
    let head = rig.joints(handeye::robot::ChainId::Head);
    let mut r = rand::rngs::StdRng::seed_from_u64(seed);
    let mut worst = 0.0f64;
    for _ in 0..200 {
        let qa: Vec<f64> = arm
            .iter()
            .map(|j| r.random_range(j.lower..=j.upper.max(j.lower + 1e-9)))
            .collect();
        let qh: Vec<f64> = head
            .iter()
            .map(|j| r.random_range(j.lower..=j.upper.max(j.lower + 1e-9)))
            .collect();
        // The robot file's joint names, prefixed by the chain only where arm and head share one.
        let unique = arm.iter().all(|a| head.iter().all(|h| h.name != a.name));
        let name = |chain: &str, j: &handeye::robot::Joint| {
            if unique {
                j.name.clone()
            } else {
                format!("{chain}_{}", j.name)
            }
        };
        let mut q = HashMap::new();
        for (j, v) in arm.iter().zip(&qa) {
            q.insert(name("arm", j), *v);
        }
        for (j, v) in head.iter().zip(&qh) {
            q.insert(name("head", j), *v);
        }
        let cam = link_pose(&urdf, "camera_optical", &q);
        let fix = link_pose(&urdf, "fixture", &q);
        // A point, not a vector: the camera's translation applies.
        let in_eye = cam.inverse_transform_point(&nalgebra::Point3::from(fix.translation.vector));
        let ours = rig.fixture_in_eye(&params, &qa, &qh).unwrap();
        worst = worst.max((in_eye.coords - ours).norm());
    }
    eprintln!("{robot_file} seed {seed}: largest difference {worst:.1e} m over 200 configurations");
    assert!(
        worst < 1e-9,
        "{robot_file}: URDF and handeye differ by {worst:e} m"
    );
}

#[test]
fn urdf_forward_kinematics_equals_ours() {
    for seed in 0..3 {
        check("robots/robonaut_unit_a.json", seed);
        check("robots/jpl_modular_5dof.json", seed);
        check("fixtures/panda_mdh.json", seed);
    }
}

#[test]
fn an_exported_set_loads_back_with_the_same_numbers() {
    let dir = tempdir("set");
    let robot = Robot::load(root("robots/robonaut_unit_a.json")).unwrap();
    let nominal = robot.params(Some("full_ds1")).unwrap().clone();
    let pert = Perturbation {
        length_sigma: 0.003,
        angle_sigma: 0.3f64.to_radians(),
        scope: PerturbScope::Everything,
    };
    let params = perturb(&robot, &nominal, &pert, 9, "export");
    // A result file as `calibrate --out` writes it: parameters by name.
    let names: serde_json::Map<String, serde_json::Value> = robot
        .rig
        .layout()
        .iter()
        .zip(params.as_slice())
        .map(|(info, v)| (info.name.clone(), serde_json::json!(v)))
        .collect();
    let result = dir.join("result.json");
    std::fs::write(&result, serde_json::json!({ "params": names }).to_string()).unwrap();
    let out = dir.join("robot.json");
    let urdf = dir.join("robot.urdf");
    let o = handeye(&[
        "export",
        "--robot",
        &root("robots/robonaut_unit_a.json"),
        "--params",
        result.to_str().unwrap(),
        "--set-name",
        "mine",
        "--robot-out",
        out.to_str().unwrap(),
        "--urdf",
        urdf.to_str().unwrap(),
    ]);
    assert_ok(&o);
    let back = Robot::load(&out).unwrap();
    let got = back.params(Some("mine")).unwrap();
    let layout = back.rig.layout();
    for (i, (a, b)) in got.as_slice().iter().zip(params.as_slice()).enumerate() {
        // An angle comes back in (-pi, pi]: the same rotation, whole turns off.
        let b = if layout[i].kind == handeye::robot::ParamKind::Angle {
            handeye::robot::wrap_angle(*b)
        } else {
            *b
        };
        assert!(
            (a - b).abs() <= 1e-12 * (1.0 + b.abs()),
            "slot {i}: {a} vs {b}"
        );
        if layout[i].kind == handeye::robot::ParamKind::Angle {
            assert!(*a > -std::f64::consts::PI && *a <= std::f64::consts::PI);
        }
    }
    // The old sets are all still there, and a name clash is refused.
    assert!(back.params(Some("as_designed")).is_ok());
    let o = handeye(&[
        "export",
        "--robot",
        out.to_str().unwrap(),
        "--params",
        result.to_str().unwrap(),
        "--set-name",
        "mine",
        "--robot-out",
        dir.join("again.json").to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("already has a set"));
    assert!(!dir.join("again.json").exists(), "nothing half-written");
}

/// Unit B: every chain in one URDF tree; each arm's fixture, seen from the URDF's camera, is where
/// handeye predicts it, over random readings of every chain.
#[test]
fn a_two_armed_rig_exports_every_chain_to_urdf() {
    use handeye::robot::ChainId;
    let robot = Robot::load(root("robots/robonaut_unit_b.json")).unwrap();
    let nominal = robot.params(None).unwrap().clone();
    let pert = Perturbation {
        length_sigma: 0.01,
        angle_sigma: 2f64.to_radians(),
        scope: PerturbScope::Everything,
    };
    let params: Params = perturb(&robot, &nominal, &pert, 3, "urdf");
    let text = handeye::io::urdf::to_urdf(&robot, &params, "unit_b");
    let urdf = urdf_rs::read_from_string(&text).expect("urdf-rs parses what we write");
    let rig = &robot.rig;
    let mut r = rand::rngs::StdRng::seed_from_u64(3);
    let mut worst = 0.0f64;
    let mut sample = |c: ChainId| -> Vec<f64> {
        rig.joints(c)
            .iter()
            .map(|j| r.random_range(j.lower..=j.upper.max(j.lower + 1e-9)))
            .collect()
    };
    for _ in 0..100 {
        let qs: Vec<Vec<f64>> = rig.chains().into_iter().map(&mut sample).collect();
        // The robot file's joint names (its chains share none, so no prefix).
        let mut q = HashMap::new();
        for (c, v) in rig.chains().into_iter().zip(&qs) {
            for (j, x) in rig.joints(c).iter().zip(v) {
                assert!(q.insert(j.name.clone(), *x).is_none(), "{} twice", j.name);
            }
        }
        let qh = qs.last().unwrap();
        let cam = link_pose(&urdf, "camera_optical", &q);
        for (arm, qa) in qs.iter().enumerate().take(rig.n_arms()) {
            let name = format!("{}_fixture", rig.chain_name(ChainId::Arm(arm)));
            let fix = link_pose(&urdf, &name, &q);
            let in_eye =
                cam.inverse_transform_point(&nalgebra::Point3::from(fix.translation.vector));
            let ours = rig.fixture_in_eye_of(&params, arm, qa, qh).unwrap();
            worst = worst.max((in_eye.coords - ours).norm());
        }
    }
    assert!(worst < 1e-9, "URDF and handeye differ by {worst:e} m");
    assert!(text.contains("\"left_base\"") && text.contains("\"right_fixture\""));
}

/// Exported angles are in (-180, 180] deg: a joint offset that ran round the circle during a
/// search (here 7 and a half turns and 30 deg, and -200 deg) is written as the same rotation.
#[test]
fn exported_angles_are_wrapped_to_a_half_turn_either_way() {
    let dir = common::tempdir("export_wrap");
    let mut v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(root("fixtures/panda_mdh.json")).unwrap())
            .unwrap();
    let mut spun = v["parameter_sets"]["nominal"].clone();
    spun["arm"]["theta"][0] = (7.5 * 360.0 + 30.0).into();
    spun["arm"]["theta"][6] = (-200.0).into();
    v["parameter_sets"]["spun"] = spun;
    let robot_file = dir.join("panda.json");
    std::fs::write(&robot_file, v.to_string()).unwrap();
    let out = dir.join("out.json");
    let table = dir.join("table.md");
    common::assert_ok(&common::handeye(&[
        "export",
        "--robot",
        robot_file.to_str().unwrap(),
        "--params",
        "spun",
        "--robot-out",
        out.to_str().unwrap(),
        "--table",
        table.to_str().unwrap(),
    ]));
    let back: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
    let theta = &back["parameter_sets"]["calibrated"]["arm"]["theta"];
    let (t1, t7) = (theta[0].as_f64().unwrap(), theta[6].as_f64().unwrap());
    assert!((t1 - (-150.0)).abs() < 1e-9, "theta1 {t1}");
    assert!((t7 - 160.0).abs() < 1e-9, "theta7 {t7}");
    let md = std::fs::read_to_string(&table).unwrap();
    assert!(!md.contains("2730") && !md.contains("-200"), "{md}");
}
