//! The bundled robot files: contents as the paper's tables, round trips, validation errors, and the
//! head seeing the hand's workspace.

use handeye::robot::*;
use rand::rngs::StdRng;
use rand::{RngExt, SeedableRng};
use serde_json::{json, Value};

fn path(name: &str) -> String {
    format!("{}/robots/{name}", env!("CARGO_MANIFEST_DIR"))
}

fn load(name: &str) -> Robot {
    Robot::load(path(name)).expect("bundled robot loads")
}

fn raw(name: &str) -> Value {
    serde_json::from_str(&std::fs::read_to_string(path(name)).unwrap()).unwrap()
}

fn deg(v: f64) -> f64 {
    v.to_radians()
}

fn cm(v: f64) -> f64 {
    v / 100.0
}

#[test]
fn robonaut_sets_are_the_papers_tables() {
    let r = load("robonaut_unit_a.json");
    let rig = &r.rig;
    let names: Vec<_> = rig
        .joints(ChainId::Arm(0))
        .iter()
        .map(|j| j.name.as_str())
        .collect();
    assert_eq!(
        names,
        [
            "shoulder_roll",
            "shoulder_pitch",
            "elbow_roll",
            "elbow_pitch",
            "wrist_roll",
            "wrist_pitch",
            "wrist_yaw"
        ]
    );
    let get = |set: &str, name: &str| r.params(Some(set)).unwrap().get(rig, name).unwrap();
    let close = |a: f64, b: f64| (a - b).abs() < 1e-12;
    // Table 2.
    assert!(close(get("as_designed", "arm.d1"), cm(30.48)));
    assert!(close(get("as_designed", "arm.theta6"), deg(-90.0)));
    assert!(close(get("as_designed", "head.theta2"), deg(-60.0)));
    assert!(close(get("as_designed", "head.a2"), cm(-11.96)));
    // Footnote variants change exactly one value.
    let base = r.params(Some("as_designed")).unwrap();
    for (set, name, v) in [
        ("as_designed_shoulder_d_32_94", "arm.d1", 32.94),
        ("as_designed_neck_d_27_31", "head.d1", 27.31),
    ] {
        let p = r.params(Some(set)).unwrap();
        let i = rig.param_index(name).unwrap();
        assert!(close(p[i], cm(v)));
        let differ: Vec<_> = (0..p.len()).filter(|&k| p[k] != base[k]).collect();
        assert_eq!(differ, vec![i], "{set}");
    }
    // Table 3.
    assert!(close(get("full_ds1", "arm.theta1"), deg(-8.444)));
    assert!(close(get("full_ds1", "arm.a7"), cm(11.358)));
    assert!(close(get("full_ds1", "head.d3"), cm(2.537)));
    // Tables 4 and 5: theta from the table, everything else from Table 3.
    let t3 = r.params(Some("full_ds1")).unwrap();
    for (set, arm1, neck3) in [
        ("daily_ds2", -1.70, -93.078),
        ("daily_ds2a", 0.186, -93.620),
    ] {
        let p = r.params(Some(set)).unwrap();
        assert!(close(get(set, "arm.theta1"), deg(arm1)));
        assert!(close(get(set, "head.theta3"), deg(neck3)));
        for (k, info) in rig.layout().iter().enumerate() {
            let is_theta = matches!(
                info.role,
                ParamRole::Dh {
                    field: DhField::Theta,
                    ..
                }
            );
            if !is_theta {
                assert_eq!(p[k], t3[k], "{set} {}", info.name);
            }
        }
    }
    // Ties of the full calibration, and the neck roll left out of it.
    let tie = |a: &str, b: &str, rel| Tie {
        param: rig.param_index(a).unwrap(),
        to: rig.param_index(b).unwrap(),
        relation: rel,
    };
    assert_eq!(
        r.ties,
        vec![
            tie("arm.a2", "arm.a1", TieRelation::Opposite),
            tie("arm.a4", "arm.a3", TieRelation::Opposite),
            tie("arm.d5", "arm.d3", TieRelation::Equal),
        ]
    );
    assert_eq!(
        r.full_exclude,
        vec![rig.param_index("head.theta3").unwrap()]
    );
    // The tables honour the ties.
    for set in ["as_designed", "full_ds1"] {
        let p = r.params(Some(set)).unwrap();
        for t in &r.ties {
            assert!(close(p[t.param], t.relation.sign() * p[t.to]), "{set}");
        }
    }
    // Unit A's neck roll never moves.
    let roll = &rig.joints(ChainId::Head)[2];
    assert_eq!((roll.lower, roll.upper), (0.0, 0.0));
    assert_eq!(r.default_set, "as_designed");
    assert!((r.fixture_radius() - 0.0381).abs() < 1e-12);
}

#[test]
fn files_round_trip() {
    for name in ["robonaut_unit_a.json", "jpl_modular_5dof.json"] {
        let a = load(name);
        let text = a.to_json();
        let b = Robot::from_json(&text, "rewritten").unwrap();
        assert_eq!(a.sets.len(), b.sets.len());
        for (k, s) in &a.sets {
            let t = &b.sets[k];
            assert_eq!(s.source, t.source);
            for (x, y) in s.params.as_slice().iter().zip(t.params.as_slice()) {
                assert!((x - y).abs() < 1e-15, "{name} {k}");
            }
        }
        assert_eq!(a.ties, b.ties);
        assert_eq!(a.full_exclude, b.full_exclude);
        assert_eq!(a.stereo, b.stereo);
        assert_eq!(a.units, b.units);
        assert_eq!(a.rig.joints(ChainId::Arm(0)), b.rig.joints(ChainId::Arm(0)));
        assert_eq!(a.rig.joints(ChainId::Head), b.rig.joints(ChainId::Head));
        // Writing again gives the same text: nothing drifts.
        assert_eq!(text, b.to_json(), "{name}");
    }
}

/// Loads a mutated copy of the Robonaut file and returns the error message.
fn error_of(mutate: impl FnOnce(&mut Value)) -> String {
    let mut v = raw("robonaut_unit_a.json");
    mutate(&mut v);
    match Robot::from_json(&v.to_string(), "robots/mutated.json") {
        Ok(_) => panic!("the mutated file loaded"),
        Err(e) => e.to_string(),
    }
}

fn assert_names(msg: &str, parts: &[&str]) {
    assert!(msg.contains("robots/mutated.json"), "no file in: {msg}");
    for p in parts {
        assert!(msg.contains(p), "`{p}` missing in: {msg}");
    }
}

#[test]
fn validation_errors_name_the_file_and_the_field() {
    let m = error_of(|v| {
        v.as_object_mut().unwrap().remove("units");
    });
    assert_names(&m, &["missing field `units`"]);

    let m = error_of(|v| v["arm"]["joints"][2]["colour"] = json!("red"));
    assert_names(&m, &["arm.joints[2]", "unknown field `colour`"]);

    let m = error_of(|v| v["units"]["length"] = json!("inch"));
    assert_names(&m, &["units.length", "inch", "`cm`"]);

    let m = error_of(|v| v["units"]["angle"] = json!("grad"));
    assert_names(&m, &["units.angle", "grad"]);

    let m = error_of(|v| v["calibration"]["ties"][1]["to"] = json!("arm.a9"));
    assert_names(&m, &["calibration.ties[1].to", "arm.a9", "not a parameter"]);

    let m = error_of(|v| v["calibration"]["full_exclude"] = json!(["neck.theta3"]));
    assert_names(&m, &["calibration.full_exclude[0]", "neck.theta3"]);

    let m = error_of(|v| v["default_set"] = json!("table_7"));
    assert_names(&m, &["default_set", "table_7", "as_designed"]);

    let m = error_of(|v| v["parameter_sets"]["daily_ds2"]["base"] = json!("full_ds9"));
    assert_names(&m, &["parameter_sets.daily_ds2.base", "full_ds9"]);

    let m = error_of(|v| {
        v["parameter_sets"]["full_ds1"]["base"] = json!("daily_ds2");
    });
    assert_names(&m, &["cycle"]);

    let m = error_of(|v| v["parameter_sets"]["full_ds1"]["arm"]["d"] = json!([1, 2, 3]));
    assert_names(
        &m,
        &["parameter_sets.full_ds1.arm.d", "3 values", "7 joints"],
    );

    let m = error_of(|v| {
        v["parameter_sets"]["full_ds1"]["arm"]
            .as_object_mut()
            .unwrap()
            .remove("alpha");
    });
    assert_names(&m, &["parameter_sets.full_ds1.arm.alpha", "missing"]);

    let m = error_of(|v| v["parameter_sets"]["full_ds1"]["values"] = json!({"arm.q1": 1.0}));
    assert_names(&m, &["parameter_sets.full_ds1.values.arm.q1"]);

    let m = error_of(|v| v["fixture"]["radius"] = json!(-3.81));
    assert_names(&m, &["fixture.radius", "positive"]);

    let m = error_of(|v| v["stereo"]["baseline"] = json!(0));
    assert_names(&m, &["stereo", "baseline"]);

    let m = error_of(|v| v["stereo"]["fx"] = json!(-1));
    assert_names(&m, &["stereo", "fx"]);

    let m = error_of(|v| v["arm"]["joints"][0]["limits"] = json!([10, -10]));
    assert_names(&m, &["arm.joints[0].limits", "lower limit"]);

    let m = error_of(|v| v["arm"]["joints"][0]["type"] = json!("spherical"));
    assert_names(&m, &["arm.joints[0].type", "spherical"]);

    let m = error_of(|v| v["arm"]["joints"][1]["name"] = json!("shoulder_roll"));
    assert_names(&m, &["shoulder_roll", "twice"]);

    let m = error_of(|v| v["head"]["mount"]["xyz"] = json!([0, "up", 0]));
    assert_names(&m, &["head.mount.xyz"]);

    let m = error_of(|v| v["calibration"]["ties"][0]["relation"] = json!("double"));
    assert_names(&m, &["calibration.ties[0].relation", "double"]);

    let m = error_of(|v| v["calibration"]["ties"][0]["to"] = json!("arm.theta1"));
    assert_names(&m, &["calibration.ties[0]", "lengths or both angles"]);

    let m = error_of(|v| v["calibration"]["ties"][2]["to"] = json!("arm.a2"));
    assert_names(&m, &["calibration.ties[2].to", "itself tied"]);
}

#[test]
fn unreadable_and_malformed_files_are_errors() {
    let e = Robot::load("/nonexistent/robot.json").unwrap_err();
    assert!(e.to_string().contains("/nonexistent/robot.json"), "{e}");
    let text = std::fs::read_to_string(path("robonaut_unit_a.json")).unwrap();
    let truncated = &text[..text.len() / 2];
    let e = Robot::from_json(truncated, "half.json")
        .unwrap_err()
        .to_string();
    assert!(e.contains("half.json") && e.contains("EOF"), "{e}");
    let e = Robot::from_json("[1, 2]", "list.json")
        .unwrap_err()
        .to_string();
    assert!(e.contains("list.json"), "{e}");
    // JSON has no NaN; a NaN literal is a parse error at its position.
    let nan = text.replacen("\"d\": [30.48", "\"d\": [NaN", 1);
    assert_ne!(nan, text);
    let e = Robot::from_json(&nan, "nan.json").unwrap_err().to_string();
    assert!(
        e.contains("nan.json") && e.contains("parameter_sets"),
        "{e}"
    );
    let r = load("robonaut_unit_a.json");
    let e = r.params(Some("table_9")).unwrap_err().to_string();
    assert!(e.contains("table_9") && e.contains("full_ds1"), "{e}");
}

/// Fraction of random in-limit arm poses whose fixture, with the head servoed to it (if it has
/// joints), lies in front of the camera with the whole ball inside the image.
fn visible_fraction(robot: &Robot, n: usize, seed: u64) -> f64 {
    let rig = &robot.rig;
    let p = robot.params(None).unwrap();
    let stereo = robot.stereo.expect("the bundled robots have cameras");
    let mut rng = StdRng::seed_from_u64(seed);
    let mut seen = 0;
    let nh = rig.joints(ChainId::Head).len();
    for _ in 0..n {
        let q: Vec<f64> = rig
            .joints(ChainId::Arm(0))
            .iter()
            .map(|j| rng.random_range(j.lower..=j.upper))
            .collect();
        let target = rig.fixture_in_body(p, &q).unwrap();
        let (qh, _) = rig.aim_head(p, &target, &vec![0.0; nh]).unwrap();
        let ball = rig.fixture_in_eye(p, &q, &qh).unwrap();
        if ball.z > 0.0
            && stereo
                .intrinsics
                .sphere_inside(&ball, robot.fixture_radius(), 0.0)
        {
            seen += 1;
        }
    }
    seen as f64 / n as f64
}

#[test]
fn robonaut_head_sees_the_hand_for_most_poses() {
    let r = load("robonaut_unit_a.json");
    let f = visible_fraction(&r, 2000, 3);
    eprintln!(
        "robonaut: fixture in view for {:.1} % of random poses",
        100.0 * f
    );
    // "Most": at least four poses in five (the rest put the ball beyond the neck's range or too
    // close to the eyes; the simulator rejects those poses).
    assert!(f > 0.8, "{f}");
}

#[test]
fn jpl_fixed_head_sees_the_hand_for_most_poses() {
    let r = load("jpl_modular_5dof.json");
    let f = visible_fraction(&r, 2000, 4);
    eprintln!(
        "jpl: fixture in view for {:.1} % of random poses",
        100.0 * f
    );
    assert!(f > 0.6, "{f}");
}

#[test]
fn aiming_centres_the_fixture() {
    let r = load("robonaut_unit_a.json");
    let rig = &r.rig;
    let p = r.params(None).unwrap();
    let q = [-0.5, 1.4, 0.2, -1.0, 0.3, 0.1, -0.2];
    let target = rig.fixture_in_body(p, &q).unwrap();
    let (qh, angle) = rig.aim_head(p, &target, &[0.0; 3]).unwrap();
    assert!(angle < 1e-6, "{angle}");
    let ball = rig.fixture_in_eye(p, &q, &qh).unwrap();
    assert!(
        ball.x.abs() / ball.z < 1e-6 && ball.y.abs() / ball.z < 1e-6,
        "{ball}"
    );
    assert_eq!(qh[2], 0.0, "the unactuated roll stays at 0");
    // A target outside the head's range: the best the limits allow, with the angle reported.
    let behind = nalgebra::Vector3::new(-2.0, 0.0, 0.3);
    let (qh, angle) = rig.aim_head(p, &behind, &[0.0; 3]).unwrap();
    assert!(angle > 1.0, "{angle}");
    for (v, j) in qh.iter().zip(rig.joints(ChainId::Head)) {
        assert!(*v >= j.lower && *v <= j.upper);
    }
}
