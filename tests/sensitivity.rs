//! The suite as evidence: it fails on every class of defect a regression test must catch
//! (sensitive), and names the check that catches each; it passes on world seeds other than its own
//! (specific: no false alarms).
//!
//! A defect of the code (what the BallFinder is told or reports, the calibration's model, a truth
//! metric) is seeded into the real binary with `--inject-fault`, which only a build with the
//! `fault-injection` feature has (this test's `required-features`; the product has neither the
//! flag nor a hook). A defect of the world (an error source larger, or switched off) is an edit of
//! a copy of the scenario file, judged against the bundled scenario's own baseline. Each defect is
//! run alone on bundled scenarios' default seeds: a defect of the finder or of a truth metric on
//! Table 1 (the rendered head's depth) and the ideal world (the finder against its theory), a
//! defect of the calibration on the ideal world (where a full calibration reaches the truth's
//! floor, so a wrong model shows; Tables 1 and 6 hide it in their unmodeled errors), a defect of
//! the world on the Robonaut scenarios
//! whose depth is the statistical model's, which carry Table 1's error budget (the rendered head's
//! scenarios would render every frame again for each such defect, minutes of CI apiece). The
//! suite must exit 1 and the check meant to catch the defect must be among those failed: a world
//! made kinder or a truth metric wrong in the good direction must fail as an improvement (the
//! baseline stale), not pass. A defect of the planner (a measurement model that is not the
//! sensor's) is an edit of a planned-against-random study's variant, caught by its
//! `planned_vs_random` theory checks. The whole default suite on other seeds is the specificity
//! test.

mod common;

use common::{assert_ok, handeye, root, tempdir};
use serde_json::Value;
use std::path::{Path, PathBuf};

/// The scenarios a defect of the finder or of a truth metric is run on: Table 1, whose depth is the
/// rendered head's (a real matcher's), and the ideal world, whose theory checks hold the finder to
/// its bound. (Table 6 catches the finder's defects too, by the same regression checks as Table 1:
/// run on it as well, they added minutes of CI and no check of their own.)
const FINDER_SCENARIOS: [&str; 2] = [
    "scenarios/robonaut_table1.json",
    "scenarios/robonaut_ideal.json",
];

/// The scenario a defect of the calibration is run on: the ideal world, where the full calibration
/// reaches the truth's own floor, so a model that is wrong shows. (Tables 1 and 6 were run on them
/// too: neither caught a flipped tie or a left-out parameter, their unmodeled errors hide both, and
/// a wrong calibration moves the head's aim, so Table 1 rendered its day-2 frames again for each.)
const CALIBRATION_SCENARIOS: [&str; 1] = ["scenarios/robonaut_ideal.json"];

/// Table 1 once, unchanged, before any defect: it passes, and it fills the test run's cache of
/// rendered frames (`tests/common`), which every defect of the finder then reads instead of
/// rendering the same frames again in parallel (its day-1 frames: a defect of the finder moves the
/// day-1 calibration and so where the head looks on day 2).
fn warm() {
    static WARM: std::sync::OnceLock<()> = std::sync::OnceLock::new();
    WARM.get_or_init(|| assert_ok(&handeye(&["suite", "-q", FINDER_SCENARIOS[0]])));
}

/// The Robonaut scenarios in the statistical stereo model's world with Table 1's error budget.
const STATISTICAL_BUDGET: [&str; 3] = [
    "robonaut_distractor",
    "robonaut_distractor_same_radius",
    "robonaut_paper_pipeline",
];

/// The check meant to catch a defect: its kind, a part of its subject, its metric, and its
/// verdict (`fail`, or `improved` for a defect that makes things look better).
struct Catcher {
    kind: &'static str,
    subject: &'static str,
    metric: &'static str,
    verdict: &'static str,
}

const fn caught(
    kind: &'static str,
    subject: &'static str,
    metric: &'static str,
    verdict: &'static str,
) -> Catcher {
    Catcher {
        kind,
        subject,
        metric,
        verdict,
    }
}

/// Runs the suite on `paths` with `extra` arguments; it must exit 1, and every one of `expect`
/// must match a check that did not pass. Prints the checks that did not pass; returns the run's
/// JSON.
fn fails_on(what: &str, extra: &[&str], paths: &[String], expect: &[Catcher]) -> Value {
    let dir = tempdir(&what.replace(|c: char| !c.is_ascii_alphanumeric(), "_"));
    let json = dir.join("suite.json");
    let mut args = vec!["suite", "-q", "--json", json.to_str().unwrap()];
    args.extend_from_slice(extra);
    args.extend(paths.iter().map(String::as_str));
    let out = handeye(&args);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(
        out.status.code(),
        Some(1),
        "the suite did not fail with {what}:\n{err}"
    );
    let v: Value = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let bad: Vec<(String, &Value)> = v["scenarios"]
        .as_array()
        .unwrap()
        .iter()
        .flat_map(|s| {
            let name = s["name"].as_str().unwrap().to_string();
            s["checks"]
                .as_array()
                .unwrap()
                .iter()
                .filter(|c| c["verdict"] != "pass" && c["verdict"] != "not_judged")
                .map(move |c| (name.clone(), c))
        })
        .collect();
    let line = |(s, c): &(String, &Value)| {
        format!(
            "{s}: {} {} {} {} = {:.4}",
            c["verdict"].as_str().unwrap_or(""),
            c["kind"].as_str().unwrap_or(""),
            c["subject"].as_str().unwrap_or(""),
            c["metric"].as_str().unwrap_or(""),
            c["value"].as_f64().unwrap_or(f64::NAN)
        )
    };
    let listed: Vec<String> = bad.iter().map(line).collect();
    eprintln!("{what}: {} checks did not pass", bad.len());
    for e in expect {
        let hits: Vec<&String> = bad
            .iter()
            .zip(&listed)
            .filter(|((_, c), _)| {
                c["kind"] == e.kind
                    && c["metric"] == e.metric
                    && c["verdict"] == e.verdict
                    && c["subject"].as_str().unwrap_or("").contains(e.subject)
            })
            .map(|(_, l)| l)
            .collect();
        assert!(
            !hits.is_empty(),
            "{what}: no {} {} check of `{}` on `{}`; the checks that did not pass:\n{}",
            e.verdict,
            e.kind,
            e.metric,
            e.subject,
            listed.join("\n")
        );
        eprintln!("  caught by {}", hits[0]);
    }
    v
}

/// A defect of the code, seeded with `--inject-fault`, on `scenarios`.
fn code_fault(fault: &str, scenarios: &[&str], expect: &[Catcher]) {
    if scenarios.contains(&FINDER_SCENARIOS[0]) {
        warm();
    }
    let paths: Vec<String> = scenarios.iter().map(|p| p.to_string()).collect();
    fails_on(fault, &["--inject-fault", fault], &paths, expect);
}

/// A copy of the bundled scenario `name` (under `scenarios/`, e.g. `robonaut_ideal` or
/// `studies/jpl_planned_vs_random`) in `dir`, edited by `edit`, with its robot file named by its
/// absolute path and the bundled baseline beside it: the edited world is judged against the
/// bundled scenario's numbers.
fn edited_copy(dir: &Path, name: &str, edit: &dyn Fn(&mut Value)) -> PathBuf {
    let file = root(&format!("scenarios/{name}.json"));
    let text = std::fs::read_to_string(&file).unwrap();
    let mut v: Value = serde_json::from_str(&text).unwrap();
    let robot = v["robot"].as_str().unwrap().to_string();
    let from = Path::new(&file).parent().unwrap();
    v["robot"] = Value::from(from.join(robot).display().to_string());
    edit(&mut v);
    let stem = Path::new(name).file_name().unwrap().to_str().unwrap();
    let p = dir.join(format!("{stem}.json"));
    std::fs::write(&p, serde_json::to_string_pretty(&v).unwrap()).unwrap();
    std::fs::create_dir_all(dir.join("baselines")).unwrap();
    std::fs::copy(
        from.join(format!("baselines/{stem}.json")),
        dir.join(format!("baselines/{stem}.json")),
    )
    .unwrap();
    p
}

/// A defect of the world: `knob` of `world.unmodeled` set to `f(its value)` in copies of the
/// statistical-budget scenarios. Its signature is the floor: what the true parameters themselves
/// get on held-out poses (`workspace_floor_mm`), which no defect of the code can move.
fn world_fault(what: &str, knob: &str, f: fn(f64) -> f64, expect: &[Catcher]) {
    let dir = tempdir(&format!("world-{knob}"));
    let paths: Vec<String> = STATISTICAL_BUDGET
        .iter()
        .map(|name| {
            edited_copy(&dir, name, &|v| {
                let u = &mut v["world"]["unmodeled"][knob];
                let was = u.as_f64().unwrap_or_else(|| panic!("{name}: no {knob}"));
                *u = Value::from(f(was));
            })
            .display()
            .to_string()
        })
        .collect();
    fails_on(what, &[], &paths, expect);
}

/// A BallFinder that reports every centre 1 mm too far along the view ray.
#[test]
fn a_finder_biased_along_the_ray_by_1_mm_fails() {
    code_fault(
        "finder-bias-mm=1",
        &FINDER_SCENARIOS,
        &[
            caught("regression", "BallFinder on", "bias_along_mm", "fail"),
            caught("theory", "BallFinder on", "bias along the ray, mm", "fail"),
        ],
    );
}

/// A BallFinder that fits a ball 1 % larger than the fixture.
#[test]
fn a_finder_radius_1_percent_off_fails() {
    code_fault(
        "finder-radius-scale=1.01",
        &FINDER_SCENARIOS,
        &[caught(
            "regression",
            "BallFinder on",
            "bias_along_mm",
            "fail",
        )],
    );
}

/// The robot file the finder reads with a focal length 0.5 % off: a scale error of every centre.
#[test]
fn a_focal_length_half_a_percent_off_fails() {
    code_fault(
        "finder-focal-scale=1.005",
        &FINDER_SCENARIOS,
        &[caught("regression", "BallFinder on", "median_mm", "fail")],
    );
}

/// The calibration with the elbow's tie (Robonaut's `a4 = -a3`, the robot file's second) of the
/// wrong sign. (The shoulder's `a2 = -a1` of the wrong sign is invisible to any data: other free
/// parameters then reproduce every prediction exactly, and the ideal world's full calibration still
/// reaches its floor; `d5 = d3` of the wrong sign breaks the arm so badly that day 2 cannot even be
/// aimed, an error rather than a failed expectation.)
#[test]
fn a_tie_of_the_wrong_sign_fails() {
    code_fault(
        "flip-tie=1",
        &CALIBRATION_SCENARIOS,
        &[caught("regression", "Full", "workspace_mm", "fail")],
    );
}

/// A parameter (the shoulder's joint offset) left out of every calibration mode.
#[test]
fn a_parameter_left_out_of_a_mode_fails() {
    code_fault(
        "leave-out=arm.theta2",
        &CALIBRATION_SCENARIOS,
        &[caught("regression", "Full", "workspace_mm", "fail")],
    );
}

/// The truth metric `workspace_mm` computed a fifth too small: wrong in the good direction, a
/// calibration that looks better than it is. It must fail as an improvement (the baseline stale),
/// not pass.
#[test]
fn a_truth_metric_wrong_in_the_good_direction_fails() {
    code_fault(
        "workspace-scale=0.8",
        &FINDER_SCENARIOS,
        &[caught("regression", "", "workspace_mm", "improved")],
    );
}

/// The world's joint compliance changed by half.
#[test]
fn the_compliance_changed_by_half_fails() {
    world_fault(
        "compliance x1.5",
        "compliance_deg_per_nm",
        |x| 1.5 * x,
        &[caught("regression", "", "workspace_floor_mm", "fail")],
    );
}

/// The world's joint reading noise changed by half.
#[test]
fn the_joint_noise_changed_by_half_fails() {
    world_fault(
        "joint noise x1.5",
        "joint_noise_deg",
        |x| 1.5 * x,
        &[caught("regression", "", "mean_error_mm", "fail")],
    );
}

/// The world's grasp variation changed by half.
#[test]
fn the_grasp_variation_changed_by_half_fails() {
    world_fault(
        "grasp x1.5",
        "grasp_sigma_mm",
        |x| 1.5 * x,
        &[caught("regression", "", "mean_error_mm", "fail")],
    );
}

/// A world made kinder: its joint compliance silently switched off. Every error it leaves out
/// makes the calibration look better than the robot's would be; it must fail as an improvement.
#[test]
fn a_world_made_kinder_fails() {
    world_fault(
        "compliance off",
        "compliance_deg_per_nm",
        |_| 0.0,
        &[caught("regression", "", "workspace_floor_mm", "improved")],
    );
}

/// The verdicts of the checks of `v` (a suite's JSON) whose subject contains `subject`.
fn verdicts_of<'a>(v: &'a Value, subject: &str) -> Vec<&'a str> {
    v["scenarios"]
        .as_array()
        .unwrap()
        .iter()
        .flat_map(|s| s["checks"].as_array().unwrap())
        .filter(|c| c["subject"].as_str().unwrap_or("").contains(subject))
        .map(|c| c["verdict"].as_str().unwrap_or(""))
        .collect()
}

/// The planner regression of the Robonaut study: its model error left out
/// (`planned_model_sigma_mm: 0`), so it plans for the finder's noise alone (the ball near the
/// cameras) where 12 mm of model error dominates. Its 20 poses come to 1.15 x 60 random; the check
/// needs more seeds than the rendered study's CI time allows to tell that from 1.10 (on 32 it
/// passes by 0.0004), so the study runs here on 128 seeds with its depth maps replaced by points
/// (the same world and error budget, no rendering), on the sizes 20 and 60 with 10 random draws
/// each. The planner as bundled (12 mm) passes the same run.
#[test]
fn a_planner_without_its_model_error_fails() {
    let dir = tempdir("planner-no-model-error");
    let p = edited_copy(&dir, "studies/robonaut_planned_vs_random", &|v| {
        v["measurement"] = Value::from("points");
        // The sizes the 20-against-60 check judges, and 10 random draws per seed: a quarter of
        // the CI time of the study's own 4 sizes x 20 draws.
        v["sweep"]["sizes"] = serde_json::json!([20, 60]);
        v["sweep"]["trials"] = Value::from(10);
        let bundled = v["sweep"]["variants"][0].clone();
        assert_eq!(bundled["planned_model_sigma_mm"].as_f64(), Some(12.0));
        let mut none = bundled.clone();
        none["name"] = Value::from("planned without model error");
        none["planned_model_sigma_mm"] = Value::from(0.0);
        v["sweep"]["variants"] = Value::from(vec![bundled, none]);
    });
    let v = fails_on(
        "no model error in the plan",
        &["--seeds", "1-128"],
        &[p.display().to_string()],
        &[caught(
            "theory",
            "20 planned (planned without model error)",
            "planned(20) / random(60)",
            "fail",
        )],
    );
    let bundled = verdicts_of(&v, "20 planned (planned (D-optimal, 12.0 mm model error))");
    assert_eq!(bundled, ["pass"], "the bundled planner on the same run");
}

/// A baseline holds the product's own numbers: one written with a seeded defect is refused before
/// anything runs (exit 2), and nothing is written; a defect the flag does not know is an error
/// naming it.
#[test]
fn a_baseline_is_never_written_with_a_defect() {
    let dir = tempdir("no-baseline");
    let p = edited_copy(&dir, "jpl_table6", &|_| {});
    std::fs::remove_file(dir.join("baselines/jpl_table6.json")).unwrap();
    let out = handeye(&[
        "suite",
        "-q",
        p.to_str().unwrap(),
        "--update-baseline",
        "--inject-fault",
        "finder-bias-mm=1",
    ]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(
        err.contains("--update-baseline with --inject-fault"),
        "{err}"
    );
    assert!(!dir.join("baselines/jpl_table6.json").exists());
    let out = handeye(&["suite", "-q", "--inject-fault", "gremlins=1"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("gremlins"));
}

/// Sixteen world seeds none of the bundled scenarios uses: every expectation still holds (the
/// paper values inside these seeds' prediction intervals, the theory bounds, and the regression
/// against baselines measured on other seeds).
#[test]
fn sixteen_other_seeds_raise_no_false_alarm() {
    let out = handeye(&["suite", "-q", "--seeds", "101-116"]);
    assert_ok(&out);
}
