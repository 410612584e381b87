//! The suite as evidence: it fails on every class of defect a regression test must catch
//! (sensitive), and it passes on world seeds other than its own (specific: no false alarms).
//!
//! Each defect is seeded into the real binary with the hidden `--inject-fault` flag, one at a
//! time, and bundled scenarios are run on their default seeds against the committed baselines: a
//! defect of the finder or of the calibration on Tables 1 and 6 and the ideal world (the
//! scenarios that measure the finder and the calibration against theory and the paper), a defect
//! of the world on the Robonaut scenarios whose depth is the statistical model's, which carry
//! Table 1's error budget (the rendered head's scenarios would render every frame again for each
//! such defect, minutes of CI apiece). The whole default suite on other seeds is the specificity
//! test.

mod common;

use common::{assert_ok, handeye};

/// The scenarios a defect of the finder or of the calibration is run on.
const FINDER_AND_CALIBRATION: [&str; 3] = [
    "scenarios/robonaut_table1.json",
    "scenarios/jpl_table6.json",
    "scenarios/robonaut_ideal.json",
];

/// The rendered head's scenarios once, unchanged, before any defect: they pass, and they fill the
/// test run's cache of rendered frames (`tests/common`), which every defect of the finder or the
/// calibration then reads instead of rendering the same frames again in parallel.
fn warm() {
    static WARM: std::sync::OnceLock<()> = std::sync::OnceLock::new();
    WARM.get_or_init(|| {
        assert_ok(&handeye(&[
            "suite",
            "-q",
            FINDER_AND_CALIBRATION[0],
            FINDER_AND_CALIBRATION[1],
        ]))
    });
}

/// The Robonaut scenarios in the statistical stereo model's world with Table 1's error budget.
const STATISTICAL_BUDGET: [&str; 3] = [
    "scenarios/robonaut_distractor.json",
    "scenarios/robonaut_distractor_same_radius.json",
    "scenarios/robonaut_paper_pipeline.json",
];

/// Runs the finder's and the calibration's scenarios with one defect; it must exit 1 and name a
/// failed expectation.
fn fails_with(fault: &str) {
    warm();
    fails_on(fault, &FINDER_AND_CALIBRATION);
}

/// Runs the suite on `paths` with one defect; it must exit 1 and name a failed expectation.
fn fails_on(fault: &str, paths: &[&str]) {
    let mut args = vec!["suite", "-q", "--inject-fault", fault];
    args.extend_from_slice(paths);
    let out = handeye(&args);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(
        out.status.code(),
        Some(1),
        "the suite did not fail with {fault}:\n{err}"
    );
    assert!(err.contains("expectation(s) failed"), "{fault}: {err}");
    eprintln!(
        "{fault}: {}",
        err.lines()
            .find(|l| l.contains("expectation(s) failed"))
            .unwrap_or("")
    );
}

/// A BallFinder that reports every centre 1 mm too far along the view ray.
#[test]
fn a_finder_biased_along_the_ray_by_1_mm_fails() {
    fails_with("finder-bias-mm=1");
}

/// A BallFinder that fits a ball 1 % larger than the fixture.
#[test]
fn a_finder_radius_1_percent_off_fails() {
    fails_with("finder-radius-scale=1.01");
}

/// The finder's back-projection with a focal length 0.5 % off: a scale error of every centre.
#[test]
fn a_focal_length_half_a_percent_off_fails() {
    fails_with("finder-focal-scale=1.005");
}

/// The calibration with the elbow's tie (Robonaut's `a4 = -a3`, the robot file's second) of the
/// wrong sign. (The shoulder's `a2 = -a1` of the wrong sign is invisible to any data: other free
/// parameters then reproduce every prediction exactly, and the ideal world's full calibration still
/// reaches its floor; `d5 = d3` of the wrong sign breaks the arm so badly that day 2 cannot even be
/// aimed, an error rather than a failed expectation.)
#[test]
fn a_tie_of_the_wrong_sign_fails() {
    fails_with("flip-tie=1");
}

/// A parameter (the shoulder's joint offset) left out of every calibration mode.
#[test]
fn a_parameter_left_out_of_a_mode_fails() {
    fails_with("leave-out=arm.theta2");
}

/// The world's joint compliance changed by half.
#[test]
fn the_compliance_changed_by_half_fails() {
    fails_on("compliance-scale=1.5", &STATISTICAL_BUDGET);
}

/// The world's joint reading noise changed by half.
#[test]
fn the_joint_noise_changed_by_half_fails() {
    fails_on("joint-noise-scale=1.5", &STATISTICAL_BUDGET);
}

/// The world's grasp variation changed by half.
#[test]
fn the_grasp_variation_changed_by_half_fails() {
    fails_on("grasp-scale=1.5", &STATISTICAL_BUDGET);
}

/// Sixteen world seeds none of the bundled scenarios uses: every expectation still holds (the
/// paper values inside these seeds' prediction intervals, the theory bounds, and the regression
/// against baselines measured on other seeds).
#[test]
fn sixteen_other_seeds_raise_no_false_alarm() {
    let out = handeye(&["suite", "-q", "--seeds", "101-116"]);
    assert_ok(&out);
}
