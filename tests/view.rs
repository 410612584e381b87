//! `handeye view`: the MCAP file Foxglove opens holds the rig's frames, the targets and the clouds
//! where the calibration puts them, read back with the mcap crate.

mod common;

use base64::Engine as _;
use common::{assert_fails, assert_ok, handeye, root, tempdir};
use nalgebra::{Quaternion, UnitQuaternion, Vector3};
use serde_json::Value;
use std::collections::BTreeMap;
use std::path::Path;

/// Every message of an MCAP file as (topic, schema name, JSON), in log-time order.
fn messages(path: &Path) -> Vec<(String, String, Value)> {
    let bytes = std::fs::read(path).unwrap();
    mcap::MessageStream::new(&bytes)
        .unwrap()
        .map(|m| {
            let m = m.unwrap();
            let schema = m.channel.schema.as_ref().unwrap();
            assert_eq!(schema.encoding, "jsonschema");
            assert_eq!(m.channel.message_encoding, "json");
            let json: Value = serde_json::from_slice(&m.data).unwrap();
            (m.channel.topic.clone(), schema.name.clone(), json)
        })
        .collect()
}

fn vec3(v: &Value) -> Vector3<f64> {
    Vector3::new(
        v["x"].as_f64().unwrap(),
        v["y"].as_f64().unwrap(),
        v["z"].as_f64().unwrap(),
    )
}

/// The transforms of one /tf message by child frame: rotation and translation.
fn frames(tf: &Value) -> BTreeMap<String, (UnitQuaternion<f64>, Vector3<f64>)> {
    tf["transforms"]
        .as_array()
        .unwrap()
        .iter()
        .map(|t| {
            assert_eq!(t["parent_frame_id"], "body");
            let r = &t["rotation"];
            let q = Quaternion::new(
                r["w"].as_f64().unwrap(),
                r["x"].as_f64().unwrap(),
                r["y"].as_f64().unwrap(),
                r["z"].as_f64().unwrap(),
            );
            assert!((q.norm() - 1.0).abs() < 1e-9, "a unit quaternion");
            (
                t["child_frame_id"].as_str().unwrap().to_string(),
                (UnitQuaternion::new_unchecked(q), vec3(&t["translation"])),
            )
        })
        .collect()
}

fn tiago_log() -> String {
    root("fixtures/tiago/logs/2023-11-27-center.csv")
}

#[test]
fn the_view_puts_frames_and_targets_where_the_calibration_does() {
    let dir = tempdir("tiago");
    let cal = dir.join("center.json");
    let robot = root("robots/tiago_head_camera.json");
    assert_ok(&handeye(&[
        "calibrate",
        "--robot",
        &robot,
        "--data",
        &tiago_log(),
        "--mode",
        "daily",
        "--fixture",
        "--camera-mount",
        "--out",
        cal.to_str().unwrap(),
    ]));
    let out = dir.join("view.mcap");
    let run = handeye(&[
        "view",
        "--robot",
        &robot,
        "--data",
        &tiago_log(),
        "--after",
        cal.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_ok(&run);
    let text = String::from_utf8_lossy(&run.stdout);
    assert!(text.contains("17 poses, 34 messages"), "{text}");
    let msgs = messages(&out);
    let tf: Vec<&Value> = msgs
        .iter()
        .filter(|(t, s, _)| t == "/tf" && s == "foxglove.FrameTransforms")
        .map(|m| &m.2)
        .collect();
    let scenes: Vec<&Value> = msgs
        .iter()
        .filter(|(t, s, _)| t == "/targets" && s == "foxglove.SceneUpdate")
        .map(|m| &m.2)
        .collect();
    assert_eq!((tf.len(), scenes.len(), msgs.len()), (17, 17, 34));

    // The calibration's own per-pose errors, computed by the calibration, not by the view.
    let result: Value = serde_json::from_str(&std::fs::read_to_string(&cal).unwrap()).unwrap();
    let per_pose = result["train"]["per_pose"].as_array().unwrap();
    assert_eq!(per_pose.len(), 17);
    for (k, (tf, scene)) in tf.iter().zip(&scenes).enumerate() {
        let f = frames(tf);
        // Each set's frames: the arm's 7 links and its mount, the head's 2 and its mount, the
        // camera and the target.
        for set in ["before", "after"] {
            for l in 0..=7 {
                assert!(f.contains_key(&format!("{set}/arm/{l}")), "{set}/arm/{l}");
            }
            for l in 0..=2 {
                assert!(f.contains_key(&format!("{set}/head/{l}")), "{set}/head/{l}");
            }
        }
        let entities = scene["entities"].as_array().unwrap();
        for (set, key) in [("before", "before_m"), ("after", "after_m")] {
            let e = entities
                .iter()
                .find(|e| e["id"] == format!("{set}/target"))
                .unwrap();
            assert_eq!(e["frame_id"], format!("{set}/camera"));
            let measured = vec3(&e["spheres"][0]["pose"]["position"]);
            let predicted = vec3(&e["spheres"][1]["pose"]["position"]);
            let line = e["lines"][0]["points"].as_array().unwrap();
            assert_eq!((vec3(&line[0]), vec3(&line[1])), (measured, predicted));
            // The line is the pose's residual under that set, as the calibration computed it.
            let want = per_pose[k][key].as_f64().unwrap();
            assert!(
                ((predicted - measured).norm() - want).abs() < 1e-9,
                "pose {k} {set}: {} against {want}",
                (predicted - measured).norm()
            );
            // The predicted target, carried by the camera's frame into the body, is the target
            // frame's origin the kinematics put there (no stereo slots in this robot file).
            let (rc, pc) = f[&format!("{set}/camera")];
            let (_, pt) = f[&format!("{set}/target")];
            assert!(
                (rc * predicted + pc - pt).norm() < 1e-9,
                "pose {k} {set}: camera and target frames disagree"
            );
        }
        // After calibration the measured board sits near the predicted one: within 40 mm on this
        // session (its largest residual is 38.6 mm), while before it is 0.18 m and more away.
        let after = &per_pose[k]["after_m"];
        assert!(after.as_f64().unwrap() < 0.04);
    }
}

#[test]
fn a_dataset_with_depth_images_gives_clouds_around_the_measured_ball() {
    let dir = tempdir("clouds");
    let data = dir.join("ds");
    assert_ok(&handeye(&[
        "import-bag",
        &root("fixtures/bags/panda_m.bag/panda_m.bag.mcap"),
        "--joints",
        "/joint_states",
        "--depth",
        "/camera/depth/image_raw",
        "--camera-info",
        "/camera/depth/camera_info",
        "--robot",
        &root("fixtures/panda_mdh.json"),
        "--out",
        data.to_str().unwrap(),
    ]));
    let out = dir.join("view.mcap");
    assert_ok(&handeye(&[
        "view",
        "--robot",
        &root("fixtures/panda_mdh.json"),
        "--data",
        data.to_str().unwrap(),
        "--cloud-stride",
        "1",
        "--out",
        out.to_str().unwrap(),
    ]));
    let msgs = messages(&out);
    let clouds: Vec<&Value> = msgs
        .iter()
        .filter(|(t, s, _)| t == "/before/cloud" && s == "foxglove.PointCloud")
        .map(|m| &m.2)
        .collect();
    let scenes: Vec<&Value> = msgs
        .iter()
        .filter(|(t, _, _)| t == "/targets")
        .map(|m| &m.2)
        .collect();
    assert!(!clouds.is_empty());
    assert_eq!(clouds.len(), scenes.len());
    for (cloud, scene) in clouds.iter().zip(&scenes) {
        assert_eq!(cloud["frame_id"], "before/camera");
        assert_eq!(cloud["point_stride"], 12);
        let data = base64::engine::general_purpose::STANDARD
            .decode(cloud["data"].as_str().unwrap())
            .unwrap();
        assert_eq!(data.len() % 12, 0);
        let points: Vec<Vector3<f64>> = data
            .chunks(12)
            .map(|c| {
                let f = |i: usize| f32::from_le_bytes(c[i..i + 4].try_into().unwrap()) as f64;
                Vector3::new(f(0), f(4), f(8))
            })
            .collect();
        // The ball the finder measured is in the cloud, in the same frame: points on its surface
        // lie one radius (2 cm in this robot file) from the measured centre.
        let e = &scene["entities"]
            .as_array()
            .unwrap()
            .iter()
            .find(|e| e["id"] == "before/target")
            .unwrap();
        let centre = vec3(&e["spheres"][0]["pose"]["position"]);
        let radius = e["spheres"][0]["size"]["x"].as_f64().unwrap() / 2.0;
        let on_ball = points
            .iter()
            .filter(|p| ((*p - centre).norm() - radius).abs() < 0.003)
            .count();
        assert!(on_ball > 50, "only {on_ball} points on the measured ball");
    }
}

#[test]
fn bad_view_input_is_an_error_and_writes_nothing() {
    let dir = tempdir("bad");
    let out = dir.join("v.mcap");
    let robot = root("robots/tiago_head_camera.json");
    for (args, says) in [
        (vec!["--data", "no/such.csv"], "no/such.csv"),
        (
            vec!["--data", &tiago_log() as &str, "--cloud-stride", "0"],
            "--cloud-stride",
        ),
        (
            vec!["--data", &tiago_log() as &str, "--after", "no_such_set"],
            "no_such_set",
        ),
    ] {
        let mut a = vec!["view", "--robot", &robot, "--out", out.to_str().unwrap()];
        a.extend(args);
        let run = handeye(&a);
        assert_fails(&run, &[says]);
        assert!(!out.exists());
        assert!(!dir.join("v.mcap.partial").exists());
    }
}
