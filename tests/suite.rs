//! The main job as a user and CI run it: `handeye suite` on the bundled scenarios over their seeds
//! (the whole pipeline: depth maps, BallFinder, calibrations), its tables as a snapshot, its JSON
//! and JUnit, determinism across thread counts, expectations that must fail, `run`, `sweep` and
//! `schema`, and the suite's rows equal to the CLI's on the files it simulates.

mod common;

use common::{assert_ok, handeye, handeye_on_threads, masked, root, tempdir, without_times};
use serde_json::Value;
use std::path::{Path, PathBuf};

#[test]
fn the_bundled_suite_passes_every_check_over_its_seeds() {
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
    insta::assert_snapshot!("suite_tables", masked(&stdout));

    let v: Value = serde_json::from_slice(&std::fs::read(&json).unwrap()).unwrap();
    let scen = v["scenarios"].as_array().unwrap();
    assert_eq!(scen.len(), 6);
    let by_name = |n: &str| scen.iter().find(|s| s["name"] == n).unwrap();
    for s in scen {
        // Every bundled scenario runs on its eight seeds and is judged against its baseline.
        assert_eq!(
            s["seeds"],
            serde_json::json!([1, 2, 3, 4, 5, 6, 7, 8]),
            "{}",
            s["name"]
        );
        assert!(s["seeds_why"].as_str().unwrap().contains("none chosen"));
        let checks = s["checks"].as_array().unwrap();
        let regression = checks.iter().filter(|c| c["kind"] == "regression").count();
        assert!(
            regression >= 15,
            "{}: {regression} regression checks",
            s["name"]
        );
        // Every check judged, and it holds: none passes by default.
        let open: Vec<&Value> = checks.iter().filter(|c| c["verdict"] != "pass").collect();
        assert!(open.is_empty(), "{}: {open:?}", s["name"]);
    }
    // Table 1: the rows, what they evaluate, per-seed values, and a paper check on each.
    let t1 = by_name("robonaut_table1");
    let rows = t1["rows"].as_array().unwrap();
    let kinds: Vec<&str> = rows
        .iter()
        .map(|r| r["evaluated"]["kind"].as_str().unwrap())
        .collect();
    assert_eq!(
        kinds,
        ["start", "result", "start", "result", "start", "result", "result"]
    );
    let tests: Vec<&str> = rows.iter().map(|r| r["test"].as_str().unwrap()).collect();
    assert_eq!(tests, ["DS1", "DS1", "DS2", "DS2", "DS2A", "DS2A", "DS2B"]);
    assert_eq!(rows[1]["evaluated"]["train"], "DS1");
    assert_eq!(rows[2]["evaluated"]["start"], "result of Exp. 1");
    for r in rows {
        let values = r["mean_error_mm"]["values"].as_array().unwrap();
        assert_eq!(values.len(), 8);
        let (lo, hi, med) = (
            r["mean_error_mm"]["lo"].as_f64().unwrap(),
            r["mean_error_mm"]["hi"].as_f64().unwrap(),
            r["mean_error_mm"]["median"].as_f64().unwrap(),
        );
        assert!(lo <= med && med <= hi);
        // The truth's figures beside the paper's: a calibrated model cannot beat the world's
        // own floor on held-out poses by much, and the start is far from it.
        assert!(r["workspace_mm"]["median"].as_f64().unwrap() > 0.0);
    }
    let paper = t1["checks"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|c| c["kind"] == "paper")
        .count();
    assert_eq!(paper, 7);
    // The BallFinder against the truth on every dataset.
    for d in ["DS1", "DS2", "DS2A", "DS2B"] {
        let f = &t1["detection"][d];
        assert!(
            f["found_fraction"]["median"].as_f64().unwrap() > 0.95,
            "{d}"
        );
        assert_eq!(f["bias_along_mm"]["values"].as_array().unwrap().len(), 8);
    }
    // The ideal world: theory checks on the finder, the floor and the NEES.
    let ideal = by_name("robonaut_ideal")["checks"].as_array().unwrap();
    let theory: Vec<&Value> = ideal.iter().filter(|c| c["kind"] == "theory").collect();
    assert!(theory.iter().any(|c| c["metric"] == "NEES"));
    assert!(theory
        .iter()
        .any(|c| c["metric"] == "held-out whitened error / floor"));
    assert_eq!(
        theory
            .iter()
            .filter(|c| c["metric"] == "bias along the ray, mm")
            .count(),
        4
    );
    // A second ball of the fixture's radius: the default finder never reports it.
    let same = by_name("robonaut_distractor_same_radius")["checks"]
        .as_array()
        .unwrap();
    assert!(same
        .iter()
        .any(|c| c["metric"] == "wrong ball" && c["value"] == 0.0 && c["verdict"] == "pass"));
    // Table 6: the baseline and every size with its paper check.
    let sw = &by_name("jpl_table6")["sweep"];
    let sizes: Vec<u64> = sw["rows"]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| r["train_size"].as_u64().unwrap())
        .collect();
    assert_eq!(sizes, [1, 5, 10, 15, 20, 25, 50]);
    // The recorded sessions: TIAGo's, judged against the peer and the baseline, every check held.
    let rec = v["recorded"].as_array().unwrap();
    assert_eq!(rec.len(), 1);
    assert_eq!(rec[0]["name"], "tiago_head_camera");
    let rchecks = rec[0]["checks"].as_array().unwrap();
    assert_eq!(rchecks.iter().filter(|c| c["kind"] == "peer").count(), 3);
    assert!(rchecks.iter().filter(|c| c["kind"] == "regression").count() >= 100);
    let open: Vec<&Value> = rchecks.iter().filter(|c| c["verdict"] != "pass").collect();
    assert!(open.is_empty(), "tiago_head_camera: {open:?}");
    // JUnit: a test case per check, no failure.
    let xml = std::fs::read_to_string(&junit).unwrap();
    let checks: usize = scen
        .iter()
        .chain(rec)
        .map(|s| s["checks"].as_array().unwrap().len())
        .sum();
    assert_eq!(xml.matches("<testcase").count(), checks);
    assert_eq!(xml.matches("<failure").count(), 0);
    assert!(xml.starts_with("<?xml"));
}

/// On two threads two seeds run side by side (`run_seeds`), on one thread one after the other:
/// the same numbers.
#[test]
fn the_suite_gives_the_same_numbers_on_one_thread() {
    let dir = tempdir("threads");
    let run = |threads: &str| {
        let f = dir.join(format!("t{threads}.json"));
        let out = handeye_on_threads(
            &[
                "suite",
                "scenarios/jpl_table6.json",
                "--seeds",
                "2-3",
                "-q",
                "--json",
                f.to_str().unwrap(),
            ],
            threads,
        );
        // Two seeds of eight: the regression may or may not hold; the numbers must be equal.
        assert!(out.status.code().is_some_and(|c| c <= 1));
        let v: Value = serde_json::from_slice(&std::fs::read(&f).unwrap()).unwrap();
        assert_eq!(v["scenarios"][0]["seeds"], serde_json::json!([2, 3]));
        without_times(v)
    };
    assert_eq!(run("1"), run("2"));
}

/// The JPL scenario cut down (small datasets, two sizes, two seeds) with a given file tweak.
fn small_jpl(dir: &Path, tweak: impl FnOnce(&mut Value)) -> PathBuf {
    let mut v: Value =
        serde_json::from_str(&std::fs::read_to_string(root("scenarios/jpl_table6.json")).unwrap())
            .unwrap();
    v["robot"] = Value::String(root("robots/jpl_modular_5dof.json"));
    v["name"] = "small_jpl".into();
    v["seeds"]["count"] = 6.into();
    v["workspace_poses"] = 20.into();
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

/// `handeye suite SCENARIO -q EXTRA...`, which must exit with `code`: its stdout and stderr.
fn suite_exits(p: &Path, extra: &[&str], code: i32) -> (String, String) {
    let mut args = vec!["suite", p.to_str().unwrap(), "-q"];
    args.extend_from_slice(extra);
    let out = handeye(&args);
    let (stdout, stderr) = (
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    );
    assert_eq!(out.status.code(), Some(code), "{stderr}");
    (stdout, stderr)
}

#[test]
fn a_failed_expectation_exits_1_and_shows_in_junit() {
    let dir = tempdir("fail");
    // Without a baseline the regression is not judged: not a pass. Exit 1, the reason in the
    // output and in JUnit as skipped; `--allow-unjudged` lets it through, still saying so.
    let p = small_jpl(&dir, |_| {});
    let junit = dir.join("unjudged.xml");
    let (out, err) = suite_exits(&p, &["--junit", junit.to_str().unwrap()], 1);
    assert!(
        err.contains("1 check(s) not judged") && err.contains("no baseline file"),
        "{err}"
    );
    assert!(!out.contains("scenario(s) pass"));
    let xml = std::fs::read_to_string(&junit).unwrap();
    assert_eq!(
        xml.matches("<skipped message=\"not judged: no baseline file")
            .count(),
        1,
        "{xml}"
    );
    assert_eq!(xml.matches("<failure").count(), 0, "{xml}");
    let (out, _) = suite_exits(&p, &["--allow-unjudged"], 0);
    assert!(out.contains("1 not judged"));
    // A baseline holds the product's own numbers: one written with another weighting is refused
    // before anything runs (exit 2), and nothing is written (with a seeded defect:
    // tests/sensitivity.rs; the product has no such flag).
    let (_, err) = suite_exits(&p, &["--update-baseline", "--weighting", "finder"], 2);
    assert!(err.contains("--update-baseline with --weighting"), "{err}");
    assert!(!dir.join("baselines/small_jpl.json").exists());
    // Write a baseline for the small scenario, then judge it: every regression check holds.
    suite_exits(&p, &["--update-baseline"], 0);
    let written: Value = serde_json::from_str(
        &std::fs::read_to_string(dir.join("baselines/small_jpl.json")).unwrap(),
    )
    .unwrap();
    assert_eq!(
        written["written_by"],
        format!(
            "handeye suite {} --update-baseline --seeds 1-6",
            p.display()
        )
    );
    suite_exits(&p, &[], 0);

    // A paper value of 0.1 mm from 10 poses is no draw of this world: the paper check fails.
    let p = small_jpl(&dir, |v| {
        v["sweep"]["paper_mm"] = serde_json::json!([5.26, 0.1])
    });
    let junit = dir.join("j.xml");
    let (out, err) = suite_exits(&p, &["--junit", junit.to_str().unwrap()], 1);
    assert!(
        err.contains("1 expectation(s) failed") && err.contains("sweep: 10 training poses"),
        "{err}"
    );
    let xml = std::fs::read_to_string(&junit).unwrap();
    assert_eq!(xml.matches("<failure").count(), 1, "{xml}");
    assert!(out.contains("**FAIL**"));

    // A world knob doubled (the joint noise 0.3 deg for 0.15) fails the regression against the
    // baseline: worse, not stale.
    let p = small_jpl(&dir, |v| {
        v["world"]["unmodeled"]["joint_noise_deg"] = 0.3.into()
    });
    let (_, err) = suite_exits(&p, &[], 1);
    assert!(err.contains("regression"), "{err}");
    assert!(!err.contains("baseline is stale"), "{err}");

    // A world made kinder (its unmodeled errors at half their scale) improves beyond the
    // baseline's tolerance: that fails as a stale baseline, with the command that rewrites it (an
    // unexplained improvement is as suspect as a regression: a metric computed wrong reads as one).
    let p = small_jpl(&dir, |v| v["world"]["unmodeled"]["scale"] = 0.7.into());
    let (out, err) = suite_exits(&p, &[], 1);
    assert!(
        err.contains("the baseline is stale")
            && err.contains(&format!("handeye suite {} --update-baseline", p.display())),
        "{err}"
    );
    assert!(out.contains("**IMPROVED**"));

    // A baseline that names a metric the run does not have is out of date, and says so.
    let p = small_jpl(&dir, |v| v["sweep"]["sizes"] = serde_json::json!([1, 5]));
    let (_, err) = suite_exits(&p, &[], 1);
    assert!(err.contains("--update-baseline"), "{err}");
}

#[test]
fn bad_scenarios_are_errors_naming_the_field() {
    let dir = tempdir("bad");
    type Tweak = Box<dyn FnOnce(&mut Value)>;
    for (tweak, expect) in [
        (
            Box::new(|v: &mut Value| v["sweep"]["sizes"] = serde_json::json!([0, 5])) as Tweak,
            "sweep.sizes",
        ),
        (
            Box::new(|v: &mut Value| v["colour"] = "blue".into()) as Tweak,
            "colour",
        ),
        (
            Box::new(|v: &mut Value| v["sweep"]["test"] = "nowhere".into()) as Tweak,
            "sweep.test",
        ),
        (
            Box::new(|v: &mut Value| v["seed"] = 3.into()) as Tweak,
            "not both",
        ),
        (
            Box::new(|v: &mut Value| v["seeds"]["count"] = 0.into()) as Tweak,
            "seeds.count",
        ),
        (
            Box::new(|v: &mut Value| {
                v["datasets"][0]["aim_with"] = serde_json::json!({"result_of": "Exp. 7"})
            }) as Tweak,
            "datasets[0].aim_with.result_of",
        ),
        (
            Box::new(|v: &mut Value| v["world"]["unmodeled"]["scale"] = (-1.0).into()) as Tweak,
            "scale",
        ),
    ] {
        let p = small_jpl(&dir, tweak);
        let out = handeye(&["suite", p.to_str().unwrap(), "-q"]);
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{err}");
        assert!(err.contains(expect), "{expect}: {err}");
        assert!(!err.contains("panicked"), "{err}");
    }
    // The timeline: a dataset aimed with an experiment's result cannot train that experiment.
    let mut v: Value = serde_json::from_str(
        &std::fs::read_to_string(root("scenarios/robonaut_table1.json")).unwrap(),
    )
    .unwrap();
    v["robot"] = Value::String(root("robots/robonaut_unit_a.json"));
    v["datasets"][0]["aim_with"] = serde_json::json!({"result_of": "Exp. 1"});
    let p = dir.join("timeline.json");
    std::fs::write(&p, v.to_string()).unwrap();
    let out = handeye(&["suite", p.to_str().unwrap(), "-q"]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(
        err.contains("experiments[0].calibrate.train") && err.contains("captured after"),
        "{err}"
    );
    for (args, expect) in [
        (vec!["suite", "no/such/dir", "-q"], "no/such/dir"),
        (vec!["suite", "-q", "--seeds", "0"], "--seeds"),
        (vec!["suite", "-q", "--seeds", "9-3"], "--seeds"),
    ] {
        let out = handeye(&args);
        assert_eq!(out.status.code(), Some(2), "{args:?}");
        assert!(
            String::from_utf8_lossy(&out.stderr).contains(expect),
            "{args:?}"
        );
    }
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
    // No baseline for this copy: not judged, so `run` exits 1 and its report says why.
    assert_eq!(out.status.code(), Some(1));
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
    assert_eq!(report["first_seed"], 1);

    let json = dir.join("sweep.json");
    let out = handeye(&[
        "sweep",
        p.to_str().unwrap(),
        "-q",
        "--sizes",
        "2,4",
        "--trials",
        "2",
        "--seeds",
        "3,5",
        "--json",
        json.to_str().unwrap(),
    ]);
    assert_ok(&out);
    let v: Value = serde_json::from_slice(&std::fs::read(&json).unwrap()).unwrap();
    assert_eq!(v["seeds"], serde_json::json!([3, 5]));
    let sw = &v["sweep"];
    assert!(sw["baseline_mean_error_mm"]["median"].as_f64().unwrap() > 1.0);
    let rows = sw["rows"].as_array().unwrap();
    assert_eq!(rows.len(), 2);
    assert_eq!(rows[0]["train_size"], 2);
    assert_eq!(rows[1]["trials"], 2);
    assert_eq!(
        rows[0]["mean_error_mm"]["values"].as_array().unwrap().len(),
        2
    );
    assert_eq!(rows[0]["paper_mm"], Value::Null);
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
        "seeds",
        "theory",
    ] {
        assert!(s["properties"].get(k).is_some(), "schema lacks {k}");
    }
}

/// The mean error of `handeye evaluate --json`, mm.
fn evaluated_mm(robot: &str, params: &str, data: &Path) -> f64 {
    let out = handeye(&[
        "evaluate",
        "--robot",
        robot,
        "--params",
        params,
        "--data",
        data.to_str().unwrap(),
        "--json",
    ]);
    common::ok_json(&out)["mean_error_mm"].as_f64().unwrap()
}

/// The suite hands the pipeline nothing a user with only the files lacks: `simulate`, then
/// `detect`, `calibrate` and `evaluate` through the CLI, seeded and started as the scenario says,
/// give Table 1's rows exactly as the suite prints them for the same seed.
#[test]
fn the_cli_on_simulated_files_gives_the_suites_rows() {
    let dir = tempdir("cli_equals_suite");
    let data = dir.join("data");
    let sc = "scenarios/robonaut_table1.json";
    assert_ok(&handeye(&[
        "simulate",
        sc,
        "--out",
        data.to_str().unwrap(),
        "-q",
    ]));
    let json = dir.join("suite.json");
    let out = handeye(&[
        "suite",
        sc,
        "--seeds",
        "1-1",
        "-q",
        "--json",
        json.to_str().unwrap(),
    ]);
    // One seed judges no prediction interval: Table 1's seven paper checks are not judged, not
    // passed, and the suite exits 1 saying so.
    assert_eq!(out.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&out.stderr).contains("not judged"));
    let v: Value = serde_json::from_slice(&std::fs::read(&json).unwrap()).unwrap();
    let paper: Vec<&Value> = v["scenarios"][0]["checks"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|c| c["kind"] == "paper")
        .collect();
    assert_eq!(paper.len(), 7);
    assert!(paper.iter().all(|c| c["verdict"] == "not_judged"
        && c["note"]
            .as_str()
            .is_some_and(|n| n.starts_with("one seed"))));
    let suite: Vec<f64> = v["scenarios"][0]["rows"]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| r["mean_error_mm"]["median"].as_f64().unwrap())
        .collect();

    let robot = root("robots/robonaut_unit_a.json");
    let ds = |n: &str| data.join(n);
    let (full, daily2, daily3) = (
        dir.join("full.json"),
        dir.join("daily2.json"),
        dir.join("daily3.json"),
    );
    let detect = |n: &str, start: &str| {
        assert_ok(&handeye(&[
            "detect",
            ds(n).to_str().unwrap(),
            "--robot",
            &robot,
            "--start",
            start,
        ]))
    };
    let calibrate = |n: &str, mode: &str, start: &str, out: &Path| {
        assert_ok(&handeye(&[
            "calibrate",
            "--robot",
            &robot,
            "--data",
            ds(n).to_str().unwrap(),
            "--mode",
            mode,
            "--start",
            start,
            "--out",
            out.to_str().unwrap(),
        ]))
    };
    // Day 1: DS1 seeded with Table 2, full calibration from it.
    detect("DS1", "as_designed");
    calibrate("DS1", "full", "as_designed", &full);
    let before1 = {
        let out = handeye(&[
            "evaluate",
            "--robot",
            &robot,
            "--set",
            "as_designed",
            "--data",
            ds("DS1").to_str().unwrap(),
            "--json",
        ]);
        common::ok_json(&out)["mean_error_mm"].as_f64().unwrap()
    };
    let f = full.to_str().unwrap();
    // Day 2: DS2 and its halves seeded with Exp. 1's result, daily calibrations from it.
    for n in ["DS2", "DS2A", "DS2B"] {
        detect(n, f);
    }
    calibrate("DS2", "daily", f, &daily2);
    calibrate("DS2A", "daily", f, &daily3);
    let (d2, d3) = (daily2.to_str().unwrap(), daily3.to_str().unwrap());
    let cli = [
        before1,
        evaluated_mm(&robot, f, &ds("DS1")),
        evaluated_mm(&robot, f, &ds("DS2")),
        evaluated_mm(&robot, d2, &ds("DS2")),
        evaluated_mm(&robot, f, &ds("DS2A")),
        evaluated_mm(&robot, d3, &ds("DS2A")),
        evaluated_mm(&robot, d3, &ds("DS2B")),
    ];
    // To the digits the suite prints (cm to two decimals, i.e. 0.1 mm).
    for (i, (a, b)) in cli.iter().zip(&suite).enumerate() {
        assert_eq!(
            format!("{:.2}", a / 10.0),
            format!("{:.2}", b / 10.0),
            "row {i}: CLI {a} mm, suite {b} mm"
        );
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
    assert!(
        String::from_utf8_lossy(&out.stderr).contains("the BallFinder measured the depth images")
    );
    // `handeye detect` writes detections.json with a record per pose.
    let out = handeye(&["detect", pool.to_str().unwrap(), "--robot", &robot]);
    assert_ok(&out);
    let det: Value =
        serde_json::from_slice(&std::fs::read(pool.join("detections.json")).unwrap()).unwrap();
    let poses = det["poses"].as_array().unwrap();
    assert_eq!(poses.len(), 12);
    let found: Vec<&Value> = poses.iter().filter(|p| p["found"] == true).collect();
    assert!(found.len() >= 11, "{det}");
    // Each measured centre is within 1 cm of the truth the simulation kept aside (the stereo
    // head's own error included).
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
    // A corrupt depth image (the TIFF the finder reads first) is listed as not measured, naming
    // the file; the run goes on.
    let first = std::fs::read_dir(pool.join("depth"))
        .unwrap()
        .flatten()
        .map(|e| e.path())
        .find(|p| p.extension().is_some_and(|x| x == "tiff"))
        .unwrap();
    std::fs::write(&first, b"not a tiff").unwrap();
    let out = handeye(&["detect", pool.to_str().unwrap(), "--robot", &robot]);
    assert!(out.status.success());
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        text.contains("not measured")
            && text.contains(first.file_name().unwrap().to_str().unwrap()),
        "{text}"
    );
}

/// The theory checks hold on other seeds than the bundled ones (1-8): the ideal world's (the fit's
/// held-out error over its floor, the finder's bias and bound, the calibration's NEES against its
/// chi-square law) on three disjoint sets of sixteen seeds: 1-16 and 301-316 here, 101-116 in
/// `tests/sensitivity.rs`' specificity test (the whole suite, these checks among them, on those
/// seeds). (Before the finder reported its covariance by the sandwich over its own pixels, the
/// NEES ratio was 0.98, 0.78 and 0.67 on these sets and the last failed: the finder claimed about
/// 35 % too much variance.)
#[test]
fn the_theory_checks_hold_on_three_disjoint_seed_sets() {
    for seeds in ["1-16", "301-316"] {
        let dir = tempdir(&format!("theory-{seeds}"));
        let json = dir.join("suite.json");
        let out = handeye(&[
            "suite",
            "-q",
            "scenarios/robonaut_ideal.json",
            "--seeds",
            seeds,
            "--json",
            json.to_str().unwrap(),
        ]);
        assert!(
            matches!(out.status.code(), Some(0 | 1)),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let v: Value = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
        let checks = v["scenarios"][0]["checks"].as_array().unwrap();
        let theory: Vec<&Value> = checks.iter().filter(|c| c["kind"] == "theory").collect();
        assert!(
            theory.iter().any(|c| c["metric"] == "NEES") && theory.len() >= 10,
            "seeds {seeds}: {} theory checks",
            theory.len()
        );
        for c in theory {
            assert_eq!(
                c["verdict"], "pass",
                "seeds {seeds}: {} {}: {}",
                c["subject"], c["metric"], c["rule"]
            );
        }
    }
}

#[test]
fn seed_specs_name_the_seeds_or_say_what_is_accepted() {
    let sc = handeye::scenario::Scenario::load(std::path::Path::new(
        "scenarios/robonaut_distractor.json",
    ))
    .unwrap();
    assert_eq!(sc.seeds_of(None).unwrap(), (1..=8).collect::<Vec<u64>>());
    assert_eq!(sc.seeds_of(Some("3")).unwrap(), [1, 2, 3]);
    assert_eq!(sc.seeds_of(Some(" 3, 5,8 ")).unwrap(), [3, 5, 8]);
    assert_eq!(sc.seeds_of(Some("101-103")).unwrap(), [101, 102, 103]);
    for bad in ["0", "x", "5-3", "1-20000", ",", "3,x"] {
        let e = sc.seeds_of(Some(bad)).unwrap_err();
        assert!(e.contains("a list 3,5,8"), "{bad}: {e}");
    }
}
