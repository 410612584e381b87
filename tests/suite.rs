//! The main job as a user and CI run it: `handeye suite` on the bundled scenarios (the whole
//! pipeline: depth maps, BallFinder, calibrations), its tables as a snapshot, its JSON and JUnit,
//! determinism across thread counts, an expectation that must fail, `run`, `sweep` and `schema`.

mod common;

use common::{assert_ok, handeye, handeye_on_threads, root, tempdir};
use serde_json::Value;
use std::path::{Path, PathBuf};

/// The JSON without wall times (the only thing allowed to differ between runs).
fn without_times(mut v: Value) -> Value {
    if let Some(s) = v["scenarios"].as_array_mut() {
        for sc in s {
            sc.as_object_mut().unwrap().remove("wall_time_s");
        }
    }
    v
}

#[test]
fn the_bundled_suite_reproduces_tables_1_and_6() {
    let dir = tempdir("bundled");
    let (json, junit) = (dir.join("suite.json"), dir.join("suite.xml"));
    let out = handeye(&[
        "suite",
        "-q",
        "--json",
        json.to_str().unwrap(),
        "--junit",
        junit.to_str().unwrap(),
    ]);
    let stdout = String::from_utf8_lossy(&out.stdout).to_string();
    assert!(
        out.status.success(),
        "exit {:?}\n{stdout}\n{}",
        out.status.code(),
        String::from_utf8_lossy(&out.stderr)
    );
    // The tables as printed, wall times masked.
    let masked: String = stdout
        .lines()
        .map(|l| match (l.starts_with("## "), l.rfind(" (")) {
            (true, Some(i)) => format!("{} (time)", &l[..i]),
            _ => l.to_string(),
        })
        .collect::<Vec<_>>()
        .join("\n");
    insta::assert_snapshot!("suite_tables", masked);

    let v: Value = serde_json::from_slice(&std::fs::read(&json).unwrap()).unwrap();
    let scen = v["scenarios"].as_array().unwrap();
    let by_name = |n: &str| scen.iter().find(|s| s["name"] == n).unwrap();
    // Table 1: the rows, what they evaluate, and the paper's rules re-checked here.
    let t1 = by_name("robonaut_table1")["experiments"]
        .as_array()
        .unwrap();
    let sets: Vec<&str> = t1.iter().map(|r| r["dh_set"].as_str().unwrap()).collect();
    assert_eq!(
        sets,
        [
            "as_designed",
            "full",
            "full",
            "daily",
            "full",
            "daily",
            "daily"
        ]
    );
    let tests: Vec<&str> = t1.iter().map(|r| r["test"].as_str().unwrap()).collect();
    assert_eq!(tests, ["DS1", "DS1", "DS2", "DS2", "DS2A", "DS2A", "DS2B"]);
    assert_eq!(t1[0]["train"], Value::Null);
    assert_eq!(t1[1]["train"], "DS1");
    for (i, r) in t1.iter().enumerate() {
        let (m, p) = (
            r["mean_error_mm"].as_f64().unwrap(),
            r["paper_mean_error_mm"].as_f64().unwrap(),
        );
        if r["train"].is_null() {
            assert!(
                (m - p).abs() <= 0.35 * p,
                "row {i}: before {m:.1} mm vs paper {p:.1}"
            );
        } else {
            assert!(m <= p, "row {i}: after {m:.1} mm vs paper {p:.1}");
            // Where the paper's residuals are: not far below either (the error budget is real).
            assert!(
                m >= 0.5 * p,
                "row {i}: after {m:.1} mm is far below the paper's {p:.1}"
            );
        }
        assert_eq!(r["pass"], true);
    }
    // The ideal scenario converges to the floor; the distractor does not move Exp. 1.
    for r in by_name("robonaut_ideal")["experiments"].as_array().unwrap() {
        assert_eq!(r["pass"], true, "{r}");
    }
    let clean = t1[1]["mean_error_mm"].as_f64().unwrap();
    let cluttered = by_name("robonaut_distractor")["experiments"][1]["mean_error_mm"]
        .as_f64()
        .unwrap();
    assert!(
        (cluttered - clean).abs() < 0.1 * clean,
        "{cluttered} vs {clean}"
    );
    // Table 6: the baseline and every size; error falls from 1 to 50 training poses.
    let t6 = by_name("jpl_table6");
    let rows = t6["sweep"]["rows"].as_array().unwrap();
    let sizes: Vec<u64> = rows
        .iter()
        .map(|r| r["train_size"].as_u64().unwrap())
        .collect();
    assert_eq!(sizes, [1, 5, 10, 15, 20, 25, 50]);
    assert!(rows.iter().all(|r| r["trials"] == 20 && r["pass"] == true));
    let mean = |i: usize| rows[i]["mean_error_mm"].as_f64().unwrap();
    assert!(mean(0) > mean(6), "{} vs {}", mean(0), mean(6));
    let base = t6["sweep"]["baseline_mean_error_mm"].as_f64().unwrap();
    assert!((base - 15.26).abs() <= 0.35 * 15.26, "baseline {base}");
    // JUnit: a test case per row, no failure.
    let xml = std::fs::read_to_string(&junit).unwrap();
    // Table 1's 7 rows, Table 6's 8, the paper pipeline's 3, the distractor's 2, the ideal's 6.
    assert_eq!(xml.matches("<testcase").count(), 7 + 8 + 3 + 2 + 6);
    assert_eq!(xml.matches("<failure").count(), 0);
    assert!(xml.starts_with("<?xml"));
}

#[test]
fn the_suite_gives_the_same_numbers_on_one_thread() {
    let dir = tempdir("threads");
    let run = |threads: &str| {
        let f = dir.join(format!("t{threads}.json"));
        let out = handeye_on_threads(
            &[
                "suite",
                "scenarios/jpl_table6.json",
                "-q",
                "--json",
                f.to_str().unwrap(),
            ],
            threads,
        );
        assert_ok(&out);
        without_times(serde_json::from_slice(&std::fs::read(&f).unwrap()).unwrap())
    };
    assert_eq!(run("1"), run("2"));
}

/// The JPL scenario cut down (a small pool, two sizes) with a given file tweak.
fn small_jpl(dir: &Path, tweak: impl FnOnce(&mut Value)) -> PathBuf {
    let mut v: Value =
        serde_json::from_str(&std::fs::read_to_string(root("scenarios/jpl_table6.json")).unwrap())
            .unwrap();
    v["robot"] = Value::String(root("robots/jpl_modular_5dof.json"));
    v["datasets"][0]["poses"] = 12.into();
    v["datasets"][1]["poses"] = 12.into();
    v["sweep"]["sizes"] = serde_json::json!([1, 10]);
    v["sweep"]["paper_mm"] = serde_json::json!([5.26, 3.37]);
    v["sweep"]["trials"] = 3.into();
    tweak(&mut v);
    let p = dir.join("small.json");
    std::fs::write(&p, serde_json::to_string_pretty(&v).unwrap()).unwrap();
    p
}

#[test]
fn a_failed_expectation_exits_1_and_shows_in_junit() {
    let dir = tempdir("fail");
    // 10 training poses cannot reach 0.1 mm: the expectation must fail.
    let p = small_jpl(&dir, |v| {
        v["sweep"]["paper_mm"] = serde_json::json!([5.26, 0.1])
    });
    let junit = dir.join("j.xml");
    let out = handeye(&[
        "suite",
        p.to_str().unwrap(),
        "-q",
        "--junit",
        junit.to_str().unwrap(),
    ]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(
        err.contains("1 expectation(s) failed") && err.contains("10 poses"),
        "{err}"
    );
    let xml = std::fs::read_to_string(&junit).unwrap();
    assert_eq!(xml.matches("<failure").count(), 1, "{xml}");
    assert!(String::from_utf8_lossy(&out.stdout).contains("**FAIL**"));

    // And the same scenario with a reachable value passes: the rule, not the data, failed.
    let p = small_jpl(&dir, |v| {
        v["sweep"]["paper_mm"] = serde_json::json!([5.26, 5.0])
    });
    let out = handeye(&["suite", p.to_str().unwrap(), "-q"]);
    assert_ok(&out);
}

#[test]
fn bad_scenarios_are_errors_naming_the_field() {
    let dir = tempdir("bad");
    for (tweak, expect) in [
        (
            Box::new(|v: &mut Value| v["sweep"]["sizes"] = serde_json::json!([0, 5]))
                as Box<dyn FnOnce(&mut Value)>,
            "sweep.sizes",
        ),
        (
            Box::new(|v: &mut Value| v["colour"] = "blue".into()),
            "colour",
        ),
        (
            Box::new(|v: &mut Value| v["sweep"]["test"] = "nowhere".into()),
            "sweep.test",
        ),
    ] {
        let p = small_jpl(&dir, tweak);
        let out = handeye(&["suite", p.to_str().unwrap(), "-q"]);
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{err}");
        assert!(err.contains(expect), "{expect}: {err}");
        assert!(!err.contains("panicked"), "{err}");
    }
    let out = handeye(&["suite", "no/such/dir", "-q"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("no/such/dir"));
}

#[test]
fn run_sweep_and_schema() {
    let dir = tempdir("run");
    let p = small_jpl(&dir, |_| {});
    let out_dir = dir.join("out");
    let out = handeye(&[
        "run",
        p.to_str().unwrap(),
        "-q",
        "--out",
        out_dir.to_str().unwrap(),
    ]);
    assert_ok(&out);
    for f in ["report.json", "report.md", "table6.svg"] {
        assert!(out_dir.join(f).exists(), "{f}");
    }
    let svg = std::fs::read_to_string(out_dir.join("table6.svg")).unwrap();
    assert!(
        svg.contains("<svg") && svg.contains("training poses"),
        "an SVG with its axis label"
    );
    let report: Value =
        serde_json::from_slice(&std::fs::read(out_dir.join("report.json")).unwrap()).unwrap();
    assert_eq!(
        report["scenario"]["sweep"]["rows"]
            .as_array()
            .unwrap()
            .len(),
        2
    );

    let json = dir.join("sweep.json");
    let out = handeye(&[
        "sweep",
        p.to_str().unwrap(),
        "-q",
        "--sizes",
        "2,4",
        "--trials",
        "2",
        "--json",
        json.to_str().unwrap(),
    ]);
    assert_ok(&out);
    let v: Value = serde_json::from_slice(&std::fs::read(&json).unwrap()).unwrap();
    assert!(v["baseline_mean_error_mm"].as_f64().unwrap() > 1.0);
    let rows = v["rows"].as_array().unwrap();
    assert_eq!(rows.len(), 2);
    assert_eq!(rows[0]["train_size"], 2);
    assert_eq!(rows[1]["trials"], 2);
    assert!(rows[0]["std_mm"].as_f64().unwrap() >= 0.0);
    assert_eq!(rows[0]["paper_mean_error_mm"], Value::Null);
    // A size larger than the pool is an error, not a panic.
    let out = handeye(&["sweep", p.to_str().unwrap(), "-q", "--sizes", "500"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("500"));

    let out = handeye(&["schema"]);
    let s: Value = serde_json::from_slice(&out.stdout).unwrap();
    for k in [
        "robot",
        "truth",
        "datasets",
        "experiments",
        "sweep",
        "world",
    ] {
        assert!(s["properties"].get(k).is_some(), "schema lacks {k}");
    }
}

#[test]
fn a_simulated_dataset_on_disk_is_detected_and_calibrated_like_a_real_one() {
    let dir = tempdir("disk");
    let p = small_jpl(&dir, |_| {});
    let data = dir.join("data");
    let out = handeye(&[
        "simulate",
        p.to_str().unwrap(),
        "--out",
        data.to_str().unwrap(),
        "-q",
    ]);
    assert_ok(&out);
    let robot = root("robots/jpl_modular_5dof.json");
    let pool = data.join("pool");
    // Calibrating a dataset without detections.json measures it on the fly, and says so.
    let out = handeye(&[
        "calibrate",
        "--robot",
        &robot,
        "--data",
        pool.to_str().unwrap(),
        "--mode",
        "full",
        "--json",
    ]);
    assert_ok(&out);
    assert!(String::from_utf8_lossy(&out.stderr).contains("running the BallFinder"));
    // `handeye detect` writes detections.json with a record per pose.
    let out = handeye(&["detect", pool.to_str().unwrap(), "--robot", &robot]);
    assert_ok(&out);
    let det: Value =
        serde_json::from_slice(&std::fs::read(pool.join("detections.json")).unwrap()).unwrap();
    let poses = det["poses"].as_array().unwrap();
    assert_eq!(poses.len(), 12);
    let found: Vec<&Value> = poses.iter().filter(|p| p["found"] == true).collect();
    assert!(found.len() >= 11, "{det}");
    // Each measured centre is within 1 cm of the truth the simulation kept aside.
    let truth: Value =
        serde_json::from_slice(&std::fs::read(pool.join("truth.json")).unwrap()).unwrap();
    let truth_poses = truth["poses"].as_array().unwrap();
    for f in &found {
        let t = truth_poses.iter().find(|t| t["id"] == f["id"]).unwrap();
        let d: f64 = (0..3)
            .map(|i| {
                (f["center_m"][i].as_f64().unwrap() - t["fixture_eye_m"][i].as_f64().unwrap())
                    .powi(2)
            })
            .sum::<f64>()
            .sqrt();
        assert!(d < 0.01, "pose {}: {d} m", f["id"]);
        assert_eq!(f["covariance_m2"].as_array().unwrap().len(), 3);
    }
    // PLY point clouds for MeshLab: a well-formed header, as many vertices as it says, the
    // detected centre in red.
    let ply = dir.join("ply");
    let out = handeye(&[
        "detect",
        pool.to_str().unwrap(),
        "--robot",
        &robot,
        "--ply",
        ply.to_str().unwrap(),
    ]);
    assert_ok(&out);
    let text = std::fs::read_to_string(ply.join("0000.ply")).unwrap();
    let (head, body) = text.split_once("end_header\n").unwrap();
    let n: usize = head
        .lines()
        .find_map(|l| l.strip_prefix("element vertex "))
        .unwrap()
        .parse()
        .unwrap();
    assert_eq!(body.lines().count(), n);
    assert!(n > 1000 && body.lines().any(|l| l.ends_with(" 230 40 40")));
    // A corrupt depth image is listed as not measured, naming the file; the run goes on.
    let first = std::fs::read_dir(pool.join("depth"))
        .unwrap()
        .flatten()
        .map(|e| e.path())
        .find(|p| p.extension().is_some_and(|x| x == "png"))
        .unwrap();
    std::fs::write(&first, b"not a png").unwrap();
    let out = handeye(&["detect", pool.to_str().unwrap(), "--robot", &robot]);
    assert!(out.status.success());
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        text.contains("not measured")
            && text.contains(first.file_name().unwrap().to_str().unwrap()),
        "{text}"
    );
}
