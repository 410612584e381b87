//! `handeye import-urdf` against the URDFs themselves: the written robot file's forward kinematics
//! equal the URDF's, chained here independently (urdf-rs to parse, nalgebra isometries to chain),
//! to 1e-9 m over random configurations, for every robot of example-robot-data the fixtures hold
//! and for a made-up arm with every awkward case; the Panda's conversion is Franka's published DH
//! table; and every chain the model cannot represent is an error naming the joint, with nothing
//! written.

mod common;

use common::{assert_fails, handeye, tempdir};
use handeye::robot::urdf_import::{import_urdf, HeadSpec, UrdfSpec};
use handeye::robot::{ChainId, Robot};
use nalgebra::{Isometry3, Point3, Rotation3, Translation3, Unit, UnitQuaternion, Vector3};
use rand::rngs::StdRng;
use rand::{RngExt, SeedableRng};
use std::collections::BTreeMap;
use std::path::PathBuf;

fn urdf_path(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("fixtures/urdf")
        .join(name)
}

fn iso(xyz: [f64; 3], rpy: [f64; 3]) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(xyz[0], xyz[1], xyz[2]),
        UnitQuaternion::from_rotation_matrix(&Rotation3::from_euler_angles(rpy[0], rpy[1], rpy[2])),
    )
}

/// `link` in `root`'s frame at joint values `q` (by name), the URDF way: walk up from `link` to
/// `root`, composing each joint's origin and motion.
fn urdf_pose(
    u: &urdf_rs::Robot,
    root: &str,
    link: &str,
    q: &BTreeMap<String, f64>,
) -> Isometry3<f64> {
    let mut chain = Vec::new();
    let mut at = link.to_string();
    while at != root {
        let j = u
            .joints
            .iter()
            .find(|j| j.child.link == at)
            .unwrap_or_else(|| panic!("{link} is not below {root}"));
        chain.push(j);
        at = j.parent.link.clone();
    }
    chain.reverse();
    let mut t = Isometry3::identity();
    for j in chain {
        t *= iso(*j.origin.xyz, *j.origin.rpy);
        let v = q.get(&j.name).copied().unwrap_or(0.0);
        let a = Vector3::from(*j.axis.xyz);
        match j.joint_type {
            urdf_rs::JointType::Revolute | urdf_rs::JointType::Continuous => {
                t *= UnitQuaternion::from_axis_angle(&Unit::new_normalize(a), v)
            }
            urdf_rs::JointType::Prismatic => {
                t *= Translation3::from(a.normalize() * v);
            }
            _ => {}
        }
    }
    t
}

/// The common root of `a` and `b`: `b`'s pose in `a`'s frame at zero joints (for fixed paths).
fn between(u: &urdf_rs::Robot, a: &str, b: &str) -> Isometry3<f64> {
    let root = u
        .links
        .iter()
        .find(|l| !u.joints.iter().any(|j| j.child.link == l.name))
        .map(|l| l.name.clone())
        .unwrap();
    let none = BTreeMap::new();
    urdf_pose(u, &root, a, &none).inverse() * urdf_pose(u, &root, b, &none)
}

struct Case {
    file: &'static str,
    base: &'static str,
    tip: &'static str,
    head: Option<(&'static str, &'static str, &'static str)>,
}

/// Imports the case with fixture point `f` and returns the worst distance between the converted
/// model and the URDF over `n` random configurations (the fixture in the base link; the camera
/// frame's origin and unit points along its axes).
fn worst_difference(c: &Case, f: [f64; 3], n: usize) -> f64 {
    let spec = UrdfSpec {
        base: c.base.into(),
        tip: c.tip.into(),
        head: c.head.map(|(b, t, cam)| HeadSpec {
            base: b.into(),
            tip: t.into(),
            camera: cam.into(),
        }),
        fixture: f,
        radius: 0.03,
        name: None,
        more_arms: Vec::new(),
        arm_name: None,
        torso_tip: None,
    };
    let path = urdf_path(c.file);
    let v = import_urdf(&path, &spec).unwrap_or_else(|e| panic!("{}: {e}", c.file));
    let robot = Robot::from_json(&v.to_string(), c.file).unwrap();
    let u = urdf_rs::read_file(&path).unwrap();
    let params = robot.params(None).unwrap();
    let mut rng = StdRng::seed_from_u64(2026);
    let mut worst: f64 = 0.0;
    for _ in 0..n {
        let mut draw = |chain| {
            let mut q = Vec::new();
            let mut named = BTreeMap::new();
            for j in robot.rig.joints(chain) {
                let x = rng.random_range(j.lower..=j.upper);
                q.push(x);
                named.insert(j.name.clone(), x);
            }
            (q, named)
        };
        let (qa, na) = draw(ChainId::Arm(0));
        let (qh, nh) = draw(ChainId::Head);
        let ours = robot.rig.fixture_in_body(params, &qa).unwrap();
        let theirs = urdf_pose(&u, c.base, c.tip, &na) * Point3::from(Vector3::from(f));
        worst = worst.max((ours - theirs.coords).norm());
        if let Some((hb, ht, cam)) = c.head {
            let ours = robot.rig.camera_pose(params, &qh).unwrap();
            let theirs =
                between(&u, c.base, hb) * urdf_pose(&u, hb, ht, &nh) * between(&u, ht, cam);
            for p in [Vector3::zeros(), Vector3::x(), Vector3::y(), Vector3::z()] {
                let t = theirs * Point3::from(p);
                worst = worst.max((ours.transform_point(&p) - t.coords).norm());
            }
        }
    }
    worst
}

const CASES: &[Case] = &[
    Case {
        file: "panda.urdf",
        base: "panda_link0",
        tip: "panda_link8",
        head: None,
    },
    Case {
        file: "ur5_robot.urdf",
        base: "base_link",
        tip: "tool0",
        head: None,
    },
    Case {
        file: "ur10_robot.urdf",
        base: "base_link",
        tip: "tool0",
        head: None,
    },
    Case {
        file: "xarm7.urdf",
        base: "link_base",
        tip: "link_eef",
        head: None,
    },
    Case {
        file: "z1.urdf",
        base: "link00",
        tip: "link06",
        head: None,
    },
    Case {
        file: "kinova.urdf",
        base: "base",
        tip: "j2s6s200_end_effector",
        head: None,
    },
    Case {
        file: "baxter.urdf",
        base: "base",
        tip: "right_hand_link",
        head: Some(("base", "head", "head_camera_link")),
    },
    Case {
        file: "baxter.urdf",
        base: "base",
        tip: "left_gripper",
        head: Some(("torso", "head", "head_camera_link")),
    },
    Case {
        file: "synthetic.urdf",
        base: "base",
        tip: "tool",
        head: Some(("camera_mount", "neck2", "camera_optical")),
    },
];

#[test]
fn every_converted_chain_has_the_urdfs_forward_kinematics() {
    // Three fixture points: their positions pin the whole tip frame, not just one point of it.
    for c in CASES {
        for f in [[0.0, 0.0, 0.0], [0.1, 0.0, 0.05], [0.0, -0.08, 0.12]] {
            let w = worst_difference(c, f, 200);
            eprintln!(
                "{} {} -> {} fixture {f:?}: worst {w:.2e} m",
                c.file, c.base, c.tip
            );
            assert!(w < 1e-9, "{} {}: {w:e} m", c.file, c.tip);
        }
    }
}

#[test]
fn the_panda_becomes_frankas_published_table() {
    let spec = UrdfSpec {
        base: "panda_link0".into(),
        tip: "panda_link8".into(),
        head: None,
        fixture: [0.0, 0.0, 0.1],
        radius: 0.03,
        name: None,
        more_arms: Vec::new(),
        arm_name: None,
        torso_tip: None,
    };
    let v = import_urdf(&urdf_path("panda.urdf"), &spec).unwrap();
    let rows = &v["parameter_sets"]["nominal"]["arm"];
    let col = |k: &str| -> Vec<f64> {
        rows[k]
            .as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_f64().unwrap())
            .collect()
    };
    let deg = |v: Vec<f64>| v.iter().map(|x| x.to_degrees()).collect::<Vec<_>>();
    // Franka's modified-DH table (fixtures/panda_mdh.json): a, d, alpha; theta zero.
    let close = |a: &[f64], b: &[f64]| a.iter().zip(b).all(|(x, y)| (x - y).abs() < 1e-9);
    assert!(
        close(&col("a"), &[0.0, 0.0, 0.0, 0.0825, -0.0825, 0.0, 0.088]),
        "{:?}",
        col("a")
    );
    assert!(
        close(&col("d"), &[0.333, 0.0, 0.316, 0.0, 0.384, 0.0, 0.0]),
        "{:?}",
        col("d")
    );
    assert!(
        close(
            &deg(col("alpha")),
            &[0.0, -90.0, 90.0, 90.0, -90.0, 90.0, 90.0]
        ),
        "{:?}",
        deg(col("alpha"))
    );
    assert!(close(&col("theta"), &[0.0; 7]), "{:?}", col("theta"));
    // The flange is 0.107 m along the last axis: the ball 0.1 m beyond it.
    let p = v["fixture"]["point"].as_array().unwrap();
    assert!((p[2].as_f64().unwrap() - 0.207).abs() < 1e-12, "{p:?}");
    // The base is the mount: identity.
    assert_eq!(v["arm"]["mount"]["xyz"], serde_json::json!([0.0, 0.0, 0.0]));
}

#[test]
fn the_awkward_cases_follow_the_stated_conventions() {
    let spec = UrdfSpec {
        base: "base".into(),
        tip: "tool".into(),
        head: None,
        fixture: [0.0; 3],
        radius: 0.03,
        name: None,
        more_arms: Vec::new(),
        arm_name: None,
        torso_tip: None,
    };
    let v = import_urdf(&urdf_path("synthetic.urdf"), &spec).unwrap();
    let rows = &v["parameter_sets"]["nominal"]["arm"];
    let at = |k: &str, j: usize| rows[k][j].as_f64().unwrap();
    // j1 along the base's z: frame 0 is the base, d1 its height, theta1 its yaw.
    assert_eq!(at("d", 0), 0.4);
    assert!((at("theta", 0) - 0.2).abs() < 1e-12);
    // j2 intersects j1: a2 = 0.
    assert_eq!(at("a", 1), 0.0);
    // j3 parallel to j2: alpha3 = 0 and d3 = 0 by the convention.
    assert_eq!(at("alpha", 2), 0.0);
    assert_eq!(at("d", 2), 0.0);
    // j4 coincides with j3: a4 = alpha4 = 0, theta3 = 0.
    assert_eq!(at("a", 3), 0.0);
    assert_eq!(at("alpha", 3), 0.0);
    assert_eq!(at("theta", 2), 0.0);
    let joints = v["arm"]["joints"].as_array().unwrap();
    assert_eq!(joints[4]["type"], "prismatic");
    assert!(joints[6]["note"].as_str().unwrap().contains("continuous"));
}

#[test]
fn unrepresentable_chains_are_errors_naming_the_joint_and_nothing_is_written() {
    let dir = tempdir("urdf_bad");
    let good = std::fs::read_to_string(urdf_path("synthetic.urdf")).unwrap();
    // (case, URDF text, base, tip, what the error must say)
    let cases: Vec<(&str, String, &str, &str, &str)> = vec![
        (
            "mimic",
            good.replace(
                r#"<axis xyz="0 -1 0"/>"#,
                r#"<axis xyz="0 -1 0"/><mimic joint="j1" multiplier="1"/>"#,
            ),
            "base",
            "tool",
            "`j6` mimics `j1`",
        ),
        (
            "floating",
            good.replace(
                r#"<joint name="j5" type="prismatic">"#,
                r#"<joint name="j5" type="floating">"#,
            ),
            "base",
            "tool",
            "joint `j5` is Floating",
        ),
        (
            "zero_axis",
            good.replace(r#"<axis xyz="0 -1 0"/>"#, r#"<axis xyz="0 0 0"/>"#),
            "base",
            "tool",
            "joint `j6`: its axis",
        ),
        (
            "no_limits",
            good.replace(
                r#"<limit lower="-1.5" upper="1.5" effort="1" velocity="1"/>"#,
                "",
            ),
            "base",
            "tool",
            "joint `j6`: its limits",
        ),
        (
            "not_below",
            good.clone(),
            "l3",
            "neck2",
            "link `neck2` is not below link `l3`",
        ),
        (
            "unknown",
            good.clone(),
            "base",
            "no_such_link",
            "no link `no_such_link`",
        ),
        (
            "no_motion",
            good.clone(),
            "l3",
            "l3b",
            "no moving joint between `l3` and `l3b`",
        ),
        (
            "not_xml",
            "<robot name=".to_string(),
            "base",
            "tool",
            "not a URDF",
        ),
    ];
    for (name, text, base, tip, want) in cases {
        let f = dir.join(format!("{name}.urdf"));
        std::fs::write(&f, text).unwrap();
        let out_file = dir.join(format!("{name}.json"));
        let out = handeye(&[
            "import-urdf",
            f.to_str().unwrap(),
            "--base",
            base,
            "--tip",
            tip,
            "--out",
            out_file.to_str().unwrap(),
        ]);
        assert_fails(&out, &[want, f.to_str().unwrap()]);
        assert!(!out_file.exists(), "{name}: a file was written");
    }
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn the_cli_writes_a_robot_file_that_loads_and_calibrates_like_any_other_robot() {
    let dir = tempdir("urdf_cli");
    let out = dir.join("ur5.json");
    let o = handeye(&[
        "import-urdf",
        urdf_path("ur5_robot.urdf").to_str().unwrap(),
        "--base",
        "base_link",
        "--tip",
        "tool0",
        "--fixture",
        "0,0,0.05",
        "--radius",
        "0.025",
        "--name",
        "ur5_imported",
        "--out",
        out.to_str().unwrap(),
    ]);
    common::assert_ok(&o);
    let robot = Robot::load(&out).unwrap();
    assert_eq!(robot.rig.name(), "ur5_imported");
    assert_eq!(robot.rig.joints(ChainId::Arm(0)).len(), 6);
    assert_eq!(robot.fixture_radius(), 0.025);
    // `handeye fk` reads it.
    let fk = common::ok_json(&handeye(&[
        "fk",
        "--robot",
        out.to_str().unwrap(),
        "--chain",
        "arm",
        "--joints",
        "0,0,0,0,0,0",
    ]));
    assert!(fk["pose"].is_array(), "{fk}");
    // Daily calibration recovers joint offsets from a CSV log of the imported arm (a fixed camera
    // at the base link: the head the import writes without --head-base).
    let nominal = robot.params(None).unwrap().clone();
    let mut truth = nominal.clone();
    let offsets = [0.01, -0.02, 0.015, 0.005, -0.01, 0.02];
    for (j, o) in offsets.iter().enumerate() {
        let k = robot
            .rig
            .param_index(&format!("arm.theta{}", j + 1))
            .unwrap();
        truth[k] += o;
    }
    let names: Vec<String> = robot
        .rig
        .joints(ChainId::Arm(0))
        .iter()
        .map(|j| j.name.clone())
        .collect();
    let mut csv = format!("id,{},x,y,z\n", names.join(","));
    let mut rng = StdRng::seed_from_u64(5);
    for i in 0..30 {
        let q: Vec<f64> = robot
            .rig
            .joints(ChainId::Arm(0))
            .iter()
            .map(|j| rng.random_range((j.lower * 0.5)..=(j.upper * 0.5)))
            .collect();
        let m = robot.rig.fixture_in_eye(&truth, &q, &[]).unwrap();
        let qs: Vec<String> = q.iter().map(|v| format!("{v:.17e}")).collect();
        csv.push_str(&format!(
            "p{i},{},{:.17e},{:.17e},{:.17e}\n",
            qs.join(","),
            m.x,
            m.y,
            m.z
        ));
    }
    let log = dir.join("log.csv");
    std::fs::write(&log, csv).unwrap();
    let cal = common::ok_json(&handeye(&[
        "calibrate",
        "--robot",
        out.to_str().unwrap(),
        "--data",
        log.to_str().unwrap(),
        "--mode",
        "daily",
        "--json",
    ]));
    let before = cal["train"]["before"]["mean"].as_f64().unwrap();
    let after = cal["train"]["after"]["mean"].as_f64().unwrap();
    assert!(before > 1e-3 && after < 1e-6, "{before} -> {after}");
    std::fs::remove_dir_all(&dir).ok();
}

/// Baxter with both arms and the head from its URDF: every arm's ball, in the body frame, where the
/// URDF's own chain puts it (urdf-rs and nalgebra isometries, not the conversion), and the camera.
#[test]
fn baxter_imports_with_both_arms_and_the_head() {
    let spec = UrdfSpec {
        base: "base".into(),
        tip: "right_hand_link".into(),
        head: Some(HeadSpec {
            base: "base".into(),
            tip: "head".into(),
            camera: "head_camera_link".into(),
        }),
        fixture: [0.0, -0.08, 0.12],
        radius: 0.03,
        name: None,
        more_arms: vec![("left".into(), "left_hand_link".into())],
        arm_name: Some("right".into()),
        torso_tip: None,
    };
    let path = urdf_path("baxter.urdf");
    let v = import_urdf(&path, &spec).unwrap();
    let robot = Robot::from_json(&v.to_string(), "baxter.urdf").unwrap();
    let rig = &robot.rig;
    assert_eq!(rig.n_arms(), 2);
    assert!(
        rig.param_index("left.theta1").is_some() && rig.param_index("right_fixture.z").is_some()
    );
    let u = urdf_rs::read_file(&path).unwrap();
    let params = robot.params(None).unwrap();
    let mut rng = StdRng::seed_from_u64(2027);
    let mut worst: f64 = 0.0;
    for _ in 0..200 {
        let mut named = BTreeMap::new();
        let mut qs = Vec::new();
        for c in rig.chains() {
            let q: Vec<f64> = rig
                .joints(c)
                .iter()
                .map(|j| {
                    let x = rng.random_range(j.lower..=j.upper);
                    named.insert(j.name.clone(), x);
                    x
                })
                .collect();
            qs.push(q);
        }
        for (name, tip) in [("right", "right_hand_link"), ("left", "left_hand_link")] {
            let k = rig.arm_index(name).unwrap();
            let ours = rig.fixture_in_body_of(params, k, &qs[k]).unwrap();
            let theirs =
                urdf_pose(&u, "base", tip, &named) * Point3::from(Vector3::new(0.0, -0.08, 0.12));
            worst = worst.max((ours - theirs.coords).norm());
        }
        let cam = rig.camera_pose(params, qs.last().unwrap()).unwrap();
        let theirs = urdf_pose(&u, "base", "head_camera_link", &named);
        worst = worst.max((cam.pos - theirs.translation.vector).norm());
    }
    eprintln!("Baxter, both arms and the head: worst {worst:.2e} m over 200 configurations");
    assert!(worst < 1e-9, "{worst:e} m");
}

/// `export --urdf` of a robot file imported from a URDF: the URDF itself, rewritten. Under the
/// original joint names, its ball and camera are where the calibrated robot file puts them (to
/// 1e-9 m, on random configurations, chained independently here); every top-level element but the
/// changed joints' `<origin>` keeps its bytes; the changed joints are exactly those whose origin
/// the calibration moved.
fn calibrated_urdf_round_trip(file: &str, spec: UrdfSpec, camera: Option<&str>, seed: u64) {
    let path = urdf_path(file);
    let mut v = import_urdf(&path, &spec).unwrap_or_else(|e| panic!("{file}: {e}"));
    assert_eq!(
        v["urdf"]["base"],
        spec.base.as_str(),
        "{file}: the import records its source"
    );
    v["urdf"]["file"] = path.display().to_string().into();
    let robot = Robot::from_json(&v.to_string(), file).unwrap();
    let rig = &robot.rig;
    // A calibration: every length and angle slot moved (5 mm, 0.02 rad), the stereo head's own
    // slots (no place in URDF) left alone.
    let mut rng = StdRng::seed_from_u64(seed);
    let mut params = robot.params(None).unwrap().clone();
    let s0 = rig.stereo_offset();
    for (i, info) in rig.layout().iter().enumerate() {
        if i == s0 || i == s0 + 1 {
            continue;
        }
        params.as_mut_slice()[i] += match info.kind {
            handeye::robot::ParamKind::Length => rng.random_range(-0.005..0.005),
            handeye::robot::ParamKind::Angle => rng.random_range(-0.02..0.02),
            _ => 0.0,
        };
    }
    let text = std::fs::read_to_string(&path).unwrap();
    let src = robot.urdf.clone().unwrap();
    let out = handeye::io::urdf_rewrite::rewrite_urdf(&robot, &params, &text, &src)
        .unwrap_or_else(|e| panic!("{file}: {e}"));
    let u = urdf_rs::read_from_string(&out.text).unwrap_or_else(|e| panic!("{file}: {e}"));
    let several = spec.arms().len() > 1;
    let mut worst: f64 = 0.0;
    for _ in 0..50 {
        let mut named = BTreeMap::new();
        let mut qs = BTreeMap::new();
        for c in rig.chains() {
            let q: Vec<f64> = rig
                .joints(c)
                .iter()
                .map(|j| {
                    let x = rng.random_range(j.lower..=j.upper);
                    named.insert(j.name.clone(), x);
                    x
                })
                .collect();
            qs.insert(format!("{c:?}"), q);
        }
        for (k, (name, _)) in spec.arms().iter().enumerate() {
            let k = if several {
                rig.arm_index(name).unwrap()
            } else {
                k
            };
            let ours = rig
                .fixture_in_body_of(&params, k, &qs[&format!("{:?}", ChainId::Arm(k))])
                .unwrap();
            let link = if several {
                format!("{name}_handeye_fixture")
            } else {
                "handeye_fixture".into()
            };
            let theirs = urdf_pose(&u, &spec.base, &link, &named) * Point3::origin();
            worst = worst.max((ours - theirs.coords).norm());
        }
        if let Some(cam_link) = camera {
            let cam = rig
                .camera_pose(&params, &qs[&format!("{:?}", ChainId::Head)])
                .unwrap();
            let theirs = urdf_pose(&u, &spec.base, cam_link, &named);
            for p in [Vector3::zeros(), Vector3::x(), Vector3::y(), Vector3::z()] {
                let t = theirs * Point3::from(p);
                worst = worst.max((cam.transform_point(&p) - t.coords).norm());
            }
        }
    }
    assert!(
        worst < 1e-9,
        "{file}: the rewritten URDF is {worst:e} m off the calibration"
    );
    // Every element kept, byte for byte; the changed joints differ in their origin alone.
    let (a, b) = (
        roxmltree::Document::parse(&text).unwrap(),
        roxmltree::Document::parse(&out.text).unwrap(),
    );
    let tops = |d: &roxmltree::Document| -> Vec<(String, String)> {
        let t = d.input_text();
        d.root_element()
            .children()
            .filter(|n| n.is_element())
            .map(|n| {
                let mut s = t[n.range()].to_string();
                // A joint's text without its origin element.
                if let Some(o) = n.children().find(|c| c.has_tag_name("origin")) {
                    let r = o.range();
                    s = format!(
                        "{}{}",
                        &t[n.range().start..r.start],
                        &t[r.end..n.range().end]
                    );
                }
                (n.attribute("name").unwrap_or("").to_string(), s)
            })
            .collect()
    };
    let (ta, tb) = (tops(&a), tops(&b));
    assert_eq!(
        tb.len(),
        ta.len() + 2 * out.added.len(),
        "{file}: only the added links and joints are new"
    );
    let mut moved = Vec::new();
    for (i, (name, s)) in ta.iter().enumerate() {
        let whole = |d: &roxmltree::Document| {
            let n = d
                .root_element()
                .children()
                .filter(|n| n.is_element())
                .nth(i)
                .unwrap();
            d.input_text()[n.range()].to_string()
        };
        if whole(&a) != whole(&b) {
            moved.push(name.clone());
            // The origin alone changed (a joint without one gets one: compare without it).
            let stripped = tb[i].1.replace(char::is_whitespace, "");
            assert_eq!(
                stripped,
                s.replace(char::is_whitespace, ""),
                "{file}: joint `{name}` changed beyond its origin"
            );
        }
    }
    assert_eq!(
        moved, out.changed,
        "{file}: the joints reported changed are the ones that did"
    );
    assert!(!moved.is_empty());
    let meshes = |t: &str| t.matches("<mesh").count();
    assert_eq!(meshes(&text), meshes(&out.text), "{file}: every mesh kept");
}

#[test]
fn the_calibrated_urdf_of_an_imported_robot_is_that_urdf_with_the_calibrated_origins() {
    let arm = |base: &str, tip: &str, head: Option<(&str, &str, &str)>| UrdfSpec {
        base: base.into(),
        tip: tip.into(),
        head: head.map(|(b, t, c)| HeadSpec {
            base: b.into(),
            tip: t.into(),
            camera: c.into(),
        }),
        fixture: [0.01, -0.02, 0.1],
        radius: 0.03,
        name: None,
        more_arms: Vec::new(),
        arm_name: None,
        torso_tip: None,
    };
    calibrated_urdf_round_trip(
        "panda.urdf",
        arm("panda_link0", "panda_link8", None),
        None,
        1,
    );
    let mut baxter = arm(
        "base",
        "right_hand_link",
        Some(("base", "head", "head_camera_link")),
    );
    baxter.more_arms = vec![("left".into(), "left_hand_link".into())];
    baxter.arm_name = Some("right".into());
    calibrated_urdf_round_trip("baxter.urdf", baxter, Some("head_camera_link"), 2);
    calibrated_urdf_round_trip(
        "tiago/tiago_48_hey5.urdf",
        arm(
            "torso_lift_link",
            "arm_7_link",
            Some(("torso_lift_link", "head_2_link", "xtion_optical_frame")),
        ),
        Some("xtion_optical_frame"),
        3,
    );
}

/// The CLI way: `import-urdf` records the URDF beside the robot file (relative to it), `export
/// --urdf` rewrites that URDF (at the import's own parameters nothing moves: the document is the
/// URDF plus the ball's and the fixed camera's frames), and `--robot-out` elsewhere keeps naming
/// the same URDF.
#[test]
fn export_rewrites_the_urdf_the_robot_file_came_from() {
    let dir = tempdir("urdf_rewrite_cli");
    let robot_file = dir.join("robots/panda.json");
    common::assert_ok(&handeye(&[
        "import-urdf",
        urdf_path("panda.urdf").to_str().unwrap(),
        "--base",
        "panda_link0",
        "--tip",
        "panda_link8",
        "--fixture",
        "0.02,0,0.1",
        "--out",
        robot_file.to_str().unwrap(),
    ]));
    let robot = Robot::load(&robot_file).unwrap();
    let src = robot.urdf.clone().expect("the import records its URDF");
    // Relative to the robot file's directory where the two share more than the root (not here:
    // the test's files are in the temporary directory), else absolute: either way it resolves.
    assert_eq!(
        handeye::io::beside(&robot_file, &src.file)
            .canonicalize()
            .unwrap(),
        urdf_path("panda.urdf").canonicalize().unwrap()
    );
    let urdf_out = dir.join("out/panda.urdf");
    let moved = dir.join("elsewhere/deeper/panda.json");
    // Neither directory exists yet: the export makes them, and names the URDF from where the
    // robot file now is.
    let o = handeye(&[
        "export",
        "--robot",
        robot_file.to_str().unwrap(),
        "--params",
        "nominal",
        "--urdf",
        urdf_out.to_str().unwrap(),
        "--robot-out",
        moved.to_str().unwrap(),
    ]);
    common::assert_ok(&o);
    let said = String::from_utf8_lossy(&o.stdout);
    assert!(said.contains("origins of 0 joint(s)"), "{said}");
    let original = std::fs::read_to_string(urdf_path("panda.urdf")).unwrap();
    let written = std::fs::read_to_string(&urdf_out).unwrap();
    let close = original.rfind("</robot>").unwrap();
    assert_eq!(
        &written[..close],
        &original[..close],
        "nothing before the added frames changed"
    );
    assert_eq!(
        &written[written.len() - (original.len() - close)..],
        &original[close..]
    );
    let added = &written[close..written.len() - (original.len() - close)];
    assert!(
        added.contains("<link name=\"handeye_fixture\"/>")
            && added.contains("handeye_camera_optical"),
        "{added}"
    );
    // The moved robot file names the same URDF, relative to where it now is.
    let again = Robot::load(&moved).unwrap().urdf.unwrap();
    let resolved = handeye::io::beside(&moved, &again.file);
    assert_eq!(
        resolved.canonicalize().unwrap(),
        urdf_path("panda.urdf").canonicalize().unwrap(),
        "{}",
        again.file
    );
    // Paths relative to the working directory, and a --robot-out in a directory not made yet: the
    // file written names the URDF relative to itself.
    let work = dir.join("work");
    std::fs::create_dir_all(work.join("urdf")).unwrap();
    std::fs::copy(urdf_path("panda.urdf"), work.join("urdf/panda.urdf")).unwrap();
    let run = |args: &[&str]| {
        std::process::Command::new(env!("CARGO_BIN_EXE_handeye"))
            .args(args)
            .current_dir(&work)
            .output()
            .unwrap()
    };
    common::assert_ok(&run(&[
        "import-urdf",
        "urdf/panda.urdf",
        "--base",
        "panda_link0",
        "--tip",
        "panda_link8",
        "--fixture",
        "0.02,0,0.1",
        "--radius",
        "0.03",
        "--out",
        "robots/panda.json",
    ]));
    assert_eq!(
        Robot::load(work.join("robots/panda.json"))
            .unwrap()
            .urdf
            .unwrap()
            .file,
        "../urdf/panda.urdf"
    );
    common::assert_ok(&run(&[
        "export",
        "--robot",
        "robots/panda.json",
        "--params",
        "nominal",
        "--robot-out",
        "new/deeper/panda.json",
    ]));
    let f = Robot::load(work.join("new/deeper/panda.json"))
        .unwrap()
        .urdf
        .unwrap()
        .file;
    assert_eq!(f, "../../urdf/panda.urdf");
    // A robot file whose URDF is gone says which file it looked for.
    let lost = dir.join("lost/panda.json");
    std::fs::create_dir_all(lost.parent().unwrap()).unwrap();
    let mut v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&robot_file).unwrap()).unwrap();
    v["urdf"]["file"] = "gone/panda.urdf".into();
    std::fs::write(&lost, v.to_string()).unwrap();
    let o = handeye(&[
        "export",
        "--robot",
        lost.to_str().unwrap(),
        "--params",
        "nominal",
        "--urdf",
        dir.join("x.urdf").to_str().unwrap(),
    ]);
    assert_ne!(o.status.code(), Some(0));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("cannot read the URDF it was imported from") && err.contains("urdf.file"),
        "{err}"
    );
}

/// From a URDF to every command: `--stereo` and `--camera-xyz-rpy` write what `plan` and `detect`
/// need; the import prints its check and warns where it fell back to a default; a command that
/// needs the missing section says what to add; a detection run that measures nothing fails.
#[test]
fn an_imported_robot_reaches_every_command_or_is_told_what_is_missing() {
    let dir = tempdir("urdf_every_command");
    let bare = dir.join("bare.json");
    let o = handeye(&[
        "import-urdf",
        urdf_path("panda.urdf").to_str().unwrap(),
        "--base",
        "panda_link0",
        "--tip",
        "panda_link8",
        "--out",
        bare.to_str().unwrap(),
    ]);
    common::assert_ok(&o);
    let (out, err) = (
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr),
    );
    assert!(out.contains("largest difference"), "{out}");
    for w in [
        "no --radius",
        "no --fixture",
        "no stereo head",
        "no head chain",
    ] {
        assert!(err.contains(w), "{w}: {err}");
    }
    // plan needs the stereo section, and says how to add it.
    let o = handeye(&[
        "plan",
        "--robot",
        bare.to_str().unwrap(),
        "--mode",
        "daily",
        "--poses",
        "5",
        "--out",
        dir.join("p.csv").to_str().unwrap(),
    ]);
    let e = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{e}");
    assert!(
        e.contains("\"stereo\": {") && e.contains("--stereo FX,FY"),
        "{e}"
    );

    // With the camera and the stereo head: no fallbacks, and what was given is in the file.
    let full = dir.join("full.json");
    let o = handeye(&[
        "import-urdf",
        urdf_path("panda.urdf").to_str().unwrap(),
        "--base",
        "panda_link0",
        "--tip",
        "panda_link8",
        "--fixture",
        "0.03,0,0.1",
        "--radius",
        "0.03",
        "--camera-xyz-rpy",
        "1.2,0.1,0.6,-1.9,0.05,1.5",
        "--stereo",
        "250,250,159.5,119.5,320,240,0.12,9",
        "--out",
        full.to_str().unwrap(),
    ]);
    common::assert_ok(&o);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!err.contains("warning") && !err.contains("note"), "{err}");
    let robot = Robot::load(&full).unwrap();
    let st = robot.stereo.expect("the stereo section");
    assert_eq!(
        (st.intrinsics.width, st.intrinsics.fx, st.baseline),
        (320, 250.0, 0.12)
    );
    assert_eq!(st.matcher_window_px, Some(9.0));
    let cam = robot
        .rig
        .camera_pose(robot.params(None).unwrap(), &[])
        .unwrap();
    let want = handeye::robot::Frame::from_xyz_rpy([1.2, 0.1, 0.6], [-1.9, 0.05, 1.5]);
    assert!((cam.pos - want.pos).norm() < 1e-12 && (cam.rot - want.rot).norm() < 1e-12);
    for bad in [
        ("--stereo", "250,250,159.5"),
        ("--stereo", "250,250,159.5,119.5,320.5,240,0.12"),
        ("--camera-xyz-rpy", "1,2,3"),
    ] {
        let o = handeye(&[
            "import-urdf",
            urdf_path("panda.urdf").to_str().unwrap(),
            "--base",
            "panda_link0",
            "--tip",
            "panda_link8",
            bad.0,
            bad.1,
            "--out",
            dir.join("bad.json").to_str().unwrap(),
        ]);
        assert_fails(&o, &[bad.0]);
    }

    // The bag's depth frames with the camera where it was not (at the base, looking up): nothing
    // is measured, and detect says so with a non-zero exit (its file still written).
    let wrong = dir.join("wrong.json");
    common::assert_ok(&handeye(&[
        "import-urdf",
        urdf_path("panda.urdf").to_str().unwrap(),
        "--base",
        "panda_link0",
        "--tip",
        "panda_link8",
        "--fixture",
        "0.03,0,0.1",
        "--radius",
        "0.03",
        "--camera-xyz-rpy",
        "0,0,0,0,0,0",
        "--stereo",
        "250,250,159.5,119.5,320,240,0.12,9",
        "--out",
        wrong.to_str().unwrap(),
    ]));
    let full = wrong;
    let ds = dir.join("day1");
    common::assert_ok(&handeye(&[
        "import-bag",
        &format!("{}/fixtures/bags/panda_mm.bag", env!("CARGO_MANIFEST_DIR")),
        "--joints",
        "/joint_states",
        "--depth",
        "/camera/depth/image_raw",
        "--camera-info",
        "/camera/depth/camera_info",
        "--robot",
        full.to_str().unwrap(),
        "--out",
        ds.to_str().unwrap(),
    ]));
    let o = handeye(&[
        "detect",
        ds.to_str().unwrap(),
        "--robot",
        full.to_str().unwrap(),
    ]);
    let e = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{e}");
    assert!(
        e.contains("no pose measured") && e.contains("head.mount"),
        "{e}"
    );
    assert!(ds.join("detections.json").exists());
}
