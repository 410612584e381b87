//! `handeye calibrate` and `handeye evaluate` on a CSV log and on a dataset directory.

use handeye::calib::Observation;
use handeye::io::{Dataset, DatasetIndex, DetectionRecord, DetectionsFile, PoseRecord};
use handeye::robot::{AngleUnit, LengthUnit, Robot, Units};
use handeye::sim::noise::PointNoise;
use handeye::sim::point_observations;
use handeye::sim::poses::{generate_poses, PoseOptions};
use serde_json::Value;
use std::path::Path;

mod common;

use common::{assert_fails, assert_ok, handeye, ok_json, tempdir};

const ROBONAUT: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/robots/robonaut_unit_a.json");

/// Day-2 observations (truth Table 3 + Table 4 offsets), 0.5 / 2 mm noise.
fn day2(n: usize, seed: u64) -> (Robot, Vec<Observation>) {
    let robot = Robot::load(ROBONAUT).unwrap();
    let model = robot.params(Some("full_ds1")).unwrap().clone();
    let truth = robot.params(Some("daily_ds2")).unwrap().clone();
    let poses = generate_poses(
        &robot,
        &model,
        &truth,
        &PoseOptions::default(),
        seed,
        "p",
        n,
    )
    .unwrap();
    let noise = PointNoise {
        lateral: 0.0005,
        along_ray: 0.002,
        range_power: 0.0,
    };
    let obs = point_observations(&robot, &truth, &poses, &noise, seed, "n");
    (robot, obs)
}

fn write_csv(robot: &Robot, obs: &[Observation], path: &Path, deg: bool) {
    let mut s = String::from("id");
    for c in [
        handeye::robot::ChainId::Arm(0),
        handeye::robot::ChainId::Head,
    ] {
        for j in robot.rig.joints(c) {
            s.push(',');
            s.push_str(&j.name);
        }
    }
    s.push_str(",x,y,z\n");
    let k = if deg {
        180.0 / std::f64::consts::PI
    } else {
        1.0
    };
    for o in obs {
        s.push_str(&o.id);
        for v in o.q_arm.iter().chain(&o.q_head) {
            s.push_str(&format!(",{}", v * k));
        }
        s.push_str(&format!(
            ",{},{},{}\n",
            o.measured.x, o.measured.y, o.measured.z
        ));
    }
    std::fs::write(path, s).unwrap();
}

#[test]
fn daily_calibration_from_a_csv_log_then_evaluation() {
    let dir = tempdir("csv");
    let (robot, obs) = day2(40, 1);
    let csv = dir.join("log.csv");
    write_csv(&robot, &obs, &csv, true);
    let out = dir.join("daily.json");
    let v = ok_json(&handeye(&[
        "calibrate",
        "--robot",
        ROBONAUT,
        "--data",
        csv.to_str().unwrap(),
        "--deg",
        "--mode",
        "daily",
        "--start",
        "full_ds1",
        "--out",
        out.to_str().unwrap(),
        "--json",
    ]));
    assert_eq!(v["mode"], "daily");
    assert_eq!(v["start_set"], "full_ds1");
    let before = v["train"]["before"]["mean"].as_f64().unwrap();
    let after = v["train"]["after"]["mean"].as_f64().unwrap();
    assert!(before > 0.03 && after < 0.003, "{before} -> {after}");
    // The paper's layout is there, in the robot file's units (degrees, cm).
    assert_eq!(v["paper_table"]["units"]["angle"], "deg");
    assert_eq!(v["paper_table"]["joints"][0], "shoulder_roll");
    let theta1 = v["paper_table"]["theta"][0].as_f64().unwrap();
    assert!(
        (theta1 - (-1.70)).abs() < 0.3,
        "Table 4 has -1.70 deg: {theta1}"
    );
    // Written files: JSON and Markdown; the JSON loads back as parameters.
    assert!(out.exists() && out.with_extension("md").exists());
    let md = std::fs::read_to_string(out.with_extension("md")).unwrap();
    assert!(
        md.contains("| theta_j (deg) |") && md.contains("Shoulder Roll"),
        "{md}"
    );
    let e = ok_json(&handeye(&[
        "evaluate",
        "--robot",
        ROBONAUT,
        "--params",
        out.to_str().unwrap(),
        "--data",
        csv.to_str().unwrap(),
        "--deg",
        "--json",
    ]));
    assert_eq!(e["poses"], 40);
    assert!((e["mean_error_mm"].as_f64().unwrap() - after * 1000.0).abs() < 1e-6);
    // Held-out: the same result on new poses of the same day.
    let (_, test) = day2(30, 2);
    let csv2 = dir.join("test.csv");
    write_csv(&robot, &test, &csv2, false);
    let h = ok_json(&handeye(&[
        "evaluate",
        "--robot",
        ROBONAUT,
        "--params",
        out.to_str().unwrap(),
        "--data",
        csv2.to_str().unwrap(),
        "--json",
    ]));
    assert!(h["mean_error_mm"].as_f64().unwrap() < 3.0, "{h}");
    let t3 = ok_json(&handeye(&[
        "evaluate",
        "--robot",
        ROBONAUT,
        "--set",
        "full_ds1",
        "--data",
        csv2.to_str().unwrap(),
        "--json",
    ]));
    assert!(t3["mean_error_mm"].as_f64().unwrap() > 30.0, "{t3}");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn calibration_from_a_dataset_directory_skips_failed_detections() {
    let dir = tempdir("ds");
    let (robot, obs) = day2(30, 3);
    let index = DatasetIndex {
        format: handeye::io::dataset::DATASET_FORMAT.into(),
        robot: robot.rig.name().into(),
        description: None,
        units: Units {
            length: LengthUnit::M,
            angle: AngleUnit::Rad,
        },
        camera: None,
        fixture_radius_m: None,
        poses: obs
            .iter()
            .map(|o| PoseRecord {
                id: o.id.clone(),
                q_arms: Default::default(),
                q_arm: o.q_arm.clone(),
                q_head: o.q_head.clone(),
                depth_png: None,
                depth_tiff: None,
            })
            .collect(),
    };
    Dataset {
        dir: dir.clone(),
        index,
    }
    .save()
    .unwrap();
    let det = DetectionsFile {
        format: handeye::io::dataset::DETECTIONS_FORMAT.into(),
        detector: "test".into(),
        poses: obs
            .iter()
            .enumerate()
            .filter(|(i, _)| *i != 4)
            .map(|(i, o)| DetectionRecord {
                id: o.id.clone(),
                found: i != 7,
                radius_m: None,
                center_m: (i != 7).then(|| [o.measured.x, o.measured.y, o.measured.z]),
                covariance_m2: o.covariance.map(|c| {
                    [
                        [c[(0, 0)], c[(0, 1)], c[(0, 2)]],
                        [c[(1, 0)], c[(1, 1)], c[(1, 2)]],
                        [c[(2, 0)], c[(2, 1)], c[(2, 2)]],
                    ]
                }),
                inliers: None,
                rms_m: None,
                reason: (i == 7).then(|| "region too small".to_string()),
                fixture: None,
            })
            .collect(),
    };
    handeye::io::write_json(&dir.join("detections.json"), &det).unwrap();
    let out = handeye(&[
        "calibrate",
        "--robot",
        ROBONAUT,
        "--data",
        dir.to_str().unwrap(),
        "--mode",
        "daily",
        "--start",
        "full_ds1",
        "--json",
    ]);
    let v = ok_json(&out);
    let skipped: Vec<&str> = v["skipped"]
        .as_array()
        .unwrap()
        .iter()
        .map(|s| s["id"].as_str().unwrap())
        .collect();
    assert_eq!(skipped, ["0004", "0007"]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("region too small") && err.contains("no detection"),
        "{err}"
    );
    assert_eq!(v["train"]["after"]["n"], 28);
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn bad_calibration_input_is_a_clear_error() {
    let dir = tempdir("bad");
    let (robot, obs) = day2(3, 4);
    let csv = dir.join("few.csv");
    write_csv(&robot, &obs, &csv, false);
    let c = csv.to_str().unwrap();
    // Too few poses for the full mode.
    assert_fails(
        &handeye(&[
            "calibrate",
            "--robot",
            ROBONAUT,
            "--data",
            c,
            "--mode",
            "full",
        ]),
        &["3 usable poses", "--prior"],
    );
    // ... but a prior makes it a (warned) result.
    let out = handeye(&[
        "calibrate",
        "--robot",
        ROBONAUT,
        "--data",
        c,
        "--mode",
        "full",
        "--prior",
        "5,0.5",
    ]);
    assert_ok(&out);
    assert!(String::from_utf8_lossy(&out.stderr).contains("prior"));
    // A missing dataset, a missing column, a bad loss, an unknown start set.
    assert_fails(
        &handeye(&[
            "calibrate",
            "--robot",
            ROBONAUT,
            "--data",
            "/no/such/dir",
            "--mode",
            "daily",
        ]),
        &["/no/such/dir"],
    );
    let text = std::fs::read_to_string(&csv)
        .unwrap()
        .replace("elbow_roll,", "");
    let broken = dir.join("broken.csv");
    std::fs::write(&broken, text).unwrap();
    assert_fails(
        &handeye(&[
            "calibrate",
            "--robot",
            ROBONAUT,
            "--data",
            broken.to_str().unwrap(),
            "--mode",
            "daily",
        ]),
        &["broken.csv", "elbow_roll"],
    );
    assert_fails(
        &handeye(&[
            "calibrate",
            "--robot",
            ROBONAUT,
            "--data",
            c,
            "--mode",
            "daily",
            "--loss",
            "huber",
        ]),
        &["--loss"],
    );
    assert_fails(
        &handeye(&[
            "calibrate",
            "--robot",
            ROBONAUT,
            "--data",
            c,
            "--mode",
            "daily",
            "--start",
            "table_9",
        ]),
        &["table_9"],
    );
    assert_fails(
        &handeye(&[
            "calibrate",
            "--robot",
            ROBONAUT,
            "--data",
            c,
            "--mode",
            "daily",
            "--train",
            "0000,zz",
        ]),
        &["zz"],
    );
    let malformed = dir.join("ds");
    std::fs::create_dir_all(&malformed).unwrap();
    std::fs::write(
        malformed.join("dataset.json"),
        "{\"format\": \"handeye-dataset/1\", \"robot\": 3}",
    )
    .unwrap();
    assert_fails(
        &handeye(&[
            "calibrate",
            "--robot",
            ROBONAUT,
            "--data",
            malformed.to_str().unwrap(),
            "--mode",
            "daily",
        ]),
        &["dataset.json", "robot"],
    );
    std::fs::remove_dir_all(&dir).ok();
}

/// `fixtures/panda_log_outliers.csv` is `panda_log.csv` with two poses whose ball was "found" 12 cm
/// off (a distractor): the fit flags them, leaves them out and repeats, landing where the clean log
/// does; `--keep-outliers` keeps them and the fit is dragged.
#[test]
fn outlier_poses_are_flagged_listed_and_refit_without() {
    let robot = format!("{}/fixtures/panda_mdh.json", env!("CARGO_MANIFEST_DIR"));
    let data = |f: &str| format!("{}/fixtures/{f}", env!("CARGO_MANIFEST_DIR"));
    let run = |file: &str, extra: &[&str]| -> Value {
        let mut args = vec![
            "calibrate",
            "--robot",
            &robot,
            "--data",
            file,
            "--deg",
            "--mode",
            "full",
            "--camera-mount",
            "--fixture",
            "--json",
        ];
        args.extend_from_slice(extra);
        let out = handeye(&args);
        assert_ok(&out);
        serde_json::from_slice(&out.stdout).unwrap()
    };
    let clean = run(&data("panda_log.csv"), &[]);
    assert_eq!(
        clean["outliers"].as_array().unwrap().len(),
        0,
        "a clean log has none"
    );
    let dirty = run(&data("panda_log_outliers.csv"), &[]);
    let ids: Vec<&str> = dirty["outliers"]
        .as_array()
        .unwrap()
        .iter()
        .map(|o| o["id"].as_str().unwrap())
        .collect();
    assert_eq!(ids, ["0007", "0023"]);
    let after = |v: &Value| v["train"]["after"]["mean"].as_f64().unwrap();
    assert!(
        (after(&dirty) - after(&clean)).abs() < 0.1 * after(&clean),
        "{} vs {}",
        after(&dirty),
        after(&clean)
    );
    assert!(dirty["with_outliers"]["mean"].as_f64().unwrap() > 5.0 * after(&clean));
    // Listed with the skipped poses too, with the reason.
    let skipped = dirty["skipped"].as_array().unwrap();
    assert!(skipped
        .iter()
        .any(|s| s["id"] == "0007" && s["reason"].as_str().unwrap().contains("outlier")));
    let kept = run(&data("panda_log_outliers.csv"), &["--keep-outliers"]);
    assert_eq!(kept["outliers"].as_array().unwrap().len(), 0);
    assert!(after(&kept) > 5.0 * after(&clean));
}

/// The README's walkthrough for a CSV log of an arm the suites do not use (a Franka-like Panda
/// from its DH table), command by command: calibrate, export to a robot-file set and URDF, then
/// use the exported set.
#[test]
fn the_readme_csv_walkthrough_works_end_to_end() {
    let m = env!("CARGO_MANIFEST_DIR");
    let dir = tempdir("walkthrough");
    let (result, robot_out, urdf) = (
        dir.join("panda.json"),
        dir.join("panda_calibrated.json"),
        dir.join("panda.urdf"),
    );
    let robot = format!("{m}/fixtures/panda_mdh.json");
    let log = format!("{m}/fixtures/panda_log.csv");
    let out = handeye(&[
        "calibrate",
        "--robot",
        &robot,
        "--data",
        &log,
        "--deg",
        "--mode",
        "full",
        "--camera-mount",
        "--fixture",
        "--out",
        result.to_str().unwrap(),
    ]);
    assert_ok(&out);
    let report = String::from_utf8_lossy(&out.stdout);
    assert!(
        report.contains("| before | 40 |") && report.contains("| after | 40 |"),
        "{report}"
    );
    // The template's ball sits on joint 7's axis: a turn of joint 7 moves nothing, so its offset is
    // fixed and said to be (not walked to 1e8 rad along a column of rounding noise), and every
    // free parameter left has a finite uncertainty.
    let v: Value = serde_json::from_str(&std::fs::read_to_string(&result).unwrap()).unwrap();
    let fixed: Vec<&str> = v["fixed_unidentifiable"]
        .as_array()
        .unwrap()
        .iter()
        .map(|n| n.as_str().unwrap())
        .collect();
    assert!(fixed.contains(&"arm.theta7"), "{fixed:?}");
    assert!(
        report.contains("arm.theta7 does not move the predictions at all"),
        "{report}"
    );
    for f in v["free"].as_array().unwrap() {
        let sd = f["std"].as_f64().unwrap_or(f64::NAN);
        assert!(sd.is_finite(), "{f}");
        assert!(f["value"].as_f64().unwrap().abs() < 10.0, "{f}");
    }
    let out = handeye(&[
        "export",
        "--robot",
        &robot,
        "--params",
        result.to_str().unwrap(),
        "--set-name",
        "calibrated",
        "--robot-out",
        robot_out.to_str().unwrap(),
        "--urdf",
        urdf.to_str().unwrap(),
    ]);
    assert_ok(&out);
    assert!(std::fs::read_to_string(&urdf).unwrap().contains("<robot"));
    // The exported set evaluates like the result file on the log.
    let eval = |args: &[&str]| -> f64 {
        let mut a = vec!["evaluate", "--data", &log, "--deg", "--json"];
        a.extend_from_slice(args);
        let out = handeye(&a);
        assert_ok(&out);
        let v: Value = serde_json::from_slice(&out.stdout).unwrap();
        v["mean_error_mm"].as_f64().unwrap()
    };
    let by_set = eval(&[
        "--robot",
        robot_out.to_str().unwrap(),
        "--set",
        "calibrated",
    ]);
    let by_file = eval(&["--robot", &robot, "--params", result.to_str().unwrap()]);
    let nominal = eval(&["--robot", &robot]);
    assert!((by_set - by_file).abs() < 1e-6, "{by_set} vs {by_file}");
    assert!(
        by_set < 0.2 * nominal,
        "calibrated {by_set} mm vs nominal {nominal} mm"
    );
}

/// `--fixture` and `--camera-mount` free their slots with `--params` as with `--mode`: on the
/// Panda log, the 29 named DH parameters with the fixture free fit far better than without it
/// (the log's fixture is not at the file's nominal point).
#[test]
fn params_list_honours_fixture_and_camera_mount() {
    let m = env!("CARGO_MANIFEST_DIR");
    let robot = format!("{m}/fixtures/panda_mdh.json");
    let log = format!("{m}/fixtures/panda_log.csv");
    let names = "arm.theta2,arm.theta3,arm.theta4,arm.theta5,arm.theta6,arm.theta7,arm.d3,arm.d5,arm.a4,arm.a5";
    let run = |extra: &[&str]| -> Value {
        let mut a = vec![
            "calibrate",
            "--robot",
            &robot,
            "--data",
            &log,
            "--deg",
            "--params",
            names,
            "--json",
        ];
        a.extend_from_slice(extra);
        ok_json(&handeye(&a))
    };
    let free_names = |v: &Value| -> Vec<String> {
        v["free"]
            .as_array()
            .unwrap()
            .iter()
            .map(|f| f["name"].as_str().unwrap().to_string())
            .collect()
    };
    let plain = run(&[]);
    let with = run(&["--fixture", "--camera-mount"]);
    let (p, w) = (free_names(&plain), free_names(&with));
    assert!(!p.iter().any(|n| n.starts_with("fixture.")), "{p:?}");
    // A head without joints: the camera mount is the head mount (its rotation searched about its
    // own axes).
    for n in [
        "fixture.x",
        "fixture.y",
        "fixture.z",
        "head_mount.x",
        "head_mount.rz",
    ] {
        assert!(
            w.iter().any(|f| f == n) || with["fixed_unidentifiable"].to_string().contains(n),
            "{n} not freed: {w:?}"
        );
    }
    let after = |v: &Value| v["train"]["after"]["mean"].as_f64().unwrap();
    assert!(
        after(&with) < 0.5 * after(&plain),
        "{} vs {}",
        after(&with),
        after(&plain)
    );
}

/// The README's sample CSV row is the fixture's first row, to the digit.
#[test]
fn the_readme_sample_csv_row_is_the_fixtures_first_row() {
    let m = env!("CARGO_MANIFEST_DIR");
    let log = std::fs::read_to_string(format!("{m}/fixtures/panda_log.csv")).unwrap();
    let readme = std::fs::read_to_string(format!("{m}/README.md")).unwrap();
    let mut lines = log.lines();
    let (header, first) = (lines.next().unwrap(), lines.next().unwrap());
    assert!(
        readme.contains(&format!("{header}\n{first}\n")),
        "README's sample is not:\n{header}\n{first}"
    );
}

/// Units that cannot pass silently: the Panda log in degrees read without `--deg`, and the same
/// log with its points in centimetres, are errors that name the unit the numbers look like (before,
/// the first calibrated to nonsense without a word, the second lost 33 of 40 poses as "100 m away").
#[test]
fn a_log_in_the_wrong_unit_is_an_error_that_names_the_unit() {
    let root = env!("CARGO_MANIFEST_DIR");
    let robot = format!("{root}/fixtures/panda_mdh.json");
    let log = format!("{root}/fixtures/panda_log.csv");
    let calibrate = |data: &str, deg: bool| {
        let mut a = vec![
            "calibrate",
            "--robot",
            &robot,
            "--data",
            data,
            "--mode",
            "full",
            "--camera-mount",
        ];
        if deg {
            a.push("--deg");
        }
        handeye(&a)
    };
    assert_ok(&calibrate(&log, true));
    assert_fails(
        &calibrate(&log, false),
        &[
            "panda_log.csv",
            "outside the joints' limits",
            "look like degrees: give --deg",
        ],
    );
    // The same log, its x, y, z in centimetres.
    let dir = tempdir("units_cm");
    let text = std::fs::read_to_string(&log).unwrap();
    let mut lines = text.lines();
    let mut cm = format!("{}\n", lines.next().unwrap());
    for l in lines {
        let mut v: Vec<String> = l.split(',').map(String::from).collect();
        let n = v.len();
        for x in &mut v[n - 3..] {
            *x = format!("{}", x.parse::<f64>().unwrap() * 100.0);
        }
        cm.push_str(&v.join(","));
        cm.push('\n');
    }
    let cm_log = dir.join("cm.csv");
    std::fs::write(&cm_log, cm).unwrap();
    assert_fails(
        &calibrate(cm_log.to_str().unwrap(), true),
        &["median range", "look like centimetres"],
    );
}
