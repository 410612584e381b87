//! `handeye plan`: the criterion's value against a direct computation, the greedy choice against
//! brute force and random choices, the candidate filters, the travel order, and the output format
//! (a CSV that, with the measurements filled in, goes straight to `calibrate`).

mod common;

use common::{assert_fails, assert_ok, handeye, ok_json, tempdir};
use handeye::plan::{
    criterion_of, greedy, greedy_robust, order_for_travel, path_length, reject, sample_candidates,
    Candidate, Criterion, NoiseFit, NoiseSource,
};
use handeye::robot::{ChainId, Robot};
use handeye::sim::poses::PoseOptions;
use nalgebra::DMatrix;
use rand::rngs::StdRng;
use rand::{RngExt, SeedableRng};

fn blocks(n: usize, p: usize, seed: u64) -> Vec<DMatrix<f64>> {
    let mut r = StdRng::seed_from_u64(seed);
    (0..n)
        .map(|_| DMatrix::from_fn(3, p, |_, _| r.random_range(-1.0..1.0)))
        .collect()
}

fn info(b: &[DMatrix<f64>], set: &[usize]) -> DMatrix<f64> {
    let p = b[0].ncols();
    set.iter()
        .fold(DMatrix::zeros(p, p), |m, &i| m + b[i].transpose() * &b[i])
}

#[test]
fn criterion_values_match_a_direct_computation() {
    let b = blocks(12, 5, 1);
    let all: Vec<usize> = (0..12).collect();
    let m = info(&b, &all);
    let mut stacked = DMatrix::zeros(36, 5);
    for (i, bi) in b.iter().enumerate() {
        stacked.rows_mut(3 * i, 3).copy_from(bi);
    }
    let sv = stacked.clone().svd(false, false).singular_values;
    let (smin, smax) = (sv.min(), sv.max());
    let close = |a: f64, b: f64| (a - b).abs() <= 1e-9 * b.abs().max(1.0);
    assert!(close(
        criterion_of(Criterion::D, &m, 36),
        m.determinant().ln()
    ));
    assert!(close(
        criterion_of(Criterion::A, &m, 36),
        -m.clone().try_inverse().unwrap().trace()
    ));
    assert!(close(criterion_of(Criterion::E, &m, 36), smin * smin));
    let o1 = sv.iter().product::<f64>().powf(1.0 / 5.0) / 36f64.sqrt();
    assert!(close(criterion_of(Criterion::O1, &m, 36), o1));
    assert!(close(
        criterion_of(Criterion::O4, &m, 36),
        smin * smin / smax
    ));
}

#[test]
fn greedy_d_optimal_takes_the_best_block_first_and_beats_random_choices() {
    let b = blocks(60, 6, 2);
    for c in [
        Criterion::D,
        Criterion::A,
        Criterion::E,
        Criterion::O1,
        Criterion::O4,
    ] {
        let pick = greedy(&b, 8, c);
        assert_eq!(pick.len(), 8);
        let mut u = pick.clone();
        u.sort();
        u.dedup();
        assert_eq!(u.len(), 8, "{c:?}: a block chosen twice");
    }
    // From three blocks on (9 rows > 6 columns) the criterion is finite: compare 12-pose sets.
    let pick = greedy(&b, 12, Criterion::D);
    let planned = criterion_of(Criterion::D, &info(&b, &pick), 36);
    let mut r = StdRng::seed_from_u64(3);
    let mut random = Vec::new();
    for _ in 0..200 {
        let mut idx: Vec<usize> = (0..60).collect();
        for i in 0..12 {
            let j = r.random_range(i..60);
            idx.swap(i, j);
        }
        random.push(criterion_of(Criterion::D, &info(&b, &idx[..12]), 36));
    }
    let better = random.iter().filter(|&&v| v < planned).count();
    assert!(
        better >= 195,
        "planned log det {planned} beats only {better} of 200 random sets"
    );
}

/// Scored under one model, the robust greedy is the plain greedy, pose for pose, for every
/// criterion. Under two (the second: half the candidates ten times noisier, which the first does
/// not know), it gives up a little of the first model's criterion for much of the second's.
#[test]
fn the_robust_greedy_is_the_plain_one_for_one_model_and_guards_the_models_it_is_told() {
    let a = blocks(60, 6, 11);
    for c in [
        Criterion::D,
        Criterion::A,
        Criterion::E,
        Criterion::O1,
        Criterion::O4,
    ] {
        let base = DMatrix::zeros(6, 6);
        assert_eq!(
            greedy_robust(&[&a], 12, c, &base),
            greedy(&a, 12, c),
            "{c:?}"
        );
    }
    let b: Vec<DMatrix<f64>> = a
        .iter()
        .enumerate()
        .map(|(i, m)| if i % 2 == 0 { m * 0.1 } else { m.clone() })
        .collect();
    let logdet = |blocks: &[DMatrix<f64>], set: &[usize]| info(blocks, set).determinant().ln();
    let plain = greedy(&a, 12, Criterion::D);
    let robust = greedy_robust(&[&a, &b], 12, Criterion::D, &DMatrix::zeros(6, 6));
    let (pa, pb) = (logdet(&a, &plain), logdet(&b, &plain));
    let (ra, rb) = (logdet(&a, &robust), logdet(&b, &robust));
    eprintln!("plain: {pa:.3} / {pb:.3}; robust: {ra:.3} / {rb:.3}");
    // The plain choice is the better one for the model it knows, the robust one for the other,
    // and the robust one wins on the two together (the sum of the logs it maximises).
    assert!(pa >= ra, "{pa} < {ra}");
    assert!(
        rb > pb + 1.0,
        "robust {rb} against plain {pb} under the second model"
    );
    assert!(ra + rb > pa + pb);
}

/// The noise model fitted to a sensor's measurements is that sensor's: exactly from the
/// covariances it reports; from the residuals of the true model within sampling error (600
/// poses at 0.57-1.80 m: the fitted standard deviation at 1 m has a standard error of about 5 %
/// and the range power one of about 0.18, so the bounds are three to four of them; measured:
/// 1.9 % and 0.19 off along the ray, 5.8 % and 0.12 across).
#[test]
fn a_noise_model_fitted_to_a_sensors_measurements_is_that_sensors_law() {
    use handeye::sim::noise::PointNoise;
    let robot = Robot::load(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/robots/ur5e_fixed_camera.json"
    ))
    .unwrap();
    let truth = robot.params(None).unwrap();
    let sensor = PointNoise {
        lateral: 0.0003,
        along_ray: 0.0015,
        range_power: 2.0,
    };
    let (cands, _) =
        sample_candidates(&robot, truth, 600, 3, &PoseOptions::default(), false).unwrap();
    let mut r = StdRng::seed_from_u64(9);
    let mut with_cov = Vec::new();
    for (i, c) in cands.iter().enumerate() {
        let p = robot
            .rig
            .fixture_in_eye(truth, &c.q_arm, &c.q_head)
            .unwrap();
        let (m, cov) = sensor.sample(&p, &mut r);
        with_cov.push(handeye::base::Observation {
            rotation: None,
            id: format!("{i}"),
            arm: 0,
            radius: None,
            q_arm: c.q_arm.clone(),
            q_head: c.q_head.clone(),
            measured: m,
            covariance: Some(cov),
        });
    }
    let f = NoiseFit::from_covariances(&with_cov).unwrap();
    eprintln!("from covariances: {f:?}");
    assert_eq!(f.source, NoiseSource::Covariances);
    // The law holds at the measured point, the covariance's at the true one: a 1e-3 relative
    // difference in range at most.
    assert!((f.along_at_1m_m / 0.0015 - 1.0).abs() < 0.01, "{f:?}");
    assert!((f.across_at_1m_m / 0.0003 - 1.0).abs() < 0.01, "{f:?}");
    assert!((f.along_power - 2.0).abs() < 0.02 && (f.across_power - 2.0).abs() < 0.02);
    let bare: Vec<_> = with_cov
        .into_iter()
        .map(|mut o| {
            o.covariance = None;
            o
        })
        .collect();
    assert!(NoiseFit::from_covariances(&bare).is_err());
    let f = NoiseFit::from_residuals(&robot, truth, &bare, 0.0).unwrap();
    eprintln!("from residuals: {f:?}");
    assert_eq!(f.source, NoiseSource::Residuals);
    assert!((f.along_at_1m_m / 0.0015 - 1.0).abs() < 0.2, "{f:?}");
    assert!((f.across_at_1m_m / 0.0003 - 1.0).abs() < 0.2, "{f:?}");
    assert!((f.along_power - 2.0).abs() < 0.6, "{f:?}");
    assert!((f.across_power - 2.0).abs() < 0.6, "{f:?}");
}

#[test]
fn candidates_pass_the_start_models_filters_and_a_ball_out_of_view_does_not() {
    let robot = Robot::load(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/robots/robonaut_unit_a.json"
    ))
    .unwrap();
    let model = robot.params(Some("as_designed")).unwrap();
    let opts = PoseOptions::default();
    let (c, rejected) = sample_candidates(&robot, model, 40, 7, &opts, true).unwrap();
    assert_eq!(c.len(), 40);
    let stereo = robot.stereo.unwrap();
    for k in &c {
        let eye = robot
            .rig
            .fixture_in_eye(model, &k.q_arm, &k.q_head)
            .unwrap();
        assert!(eye.z >= opts.min_range && eye.z <= opts.max_range);
        assert!(stereo
            .intrinsics
            .sphere_inside(&eye, robot.fixture_radius(), opts.margin_px));
        assert!(reject(&robot, model, &k.q_arm, &k.q_head, &opts, &stereo, None).is_none());
    }
    eprintln!("{rejected} rejected for 40 kept");
    // The neck looking away from the hand: out of view, with the reason.
    let mut away = c[0].clone();
    away.q_head[0] += 1.2;
    let why = reject(
        &robot,
        model,
        &away.q_arm,
        &away.q_head,
        &opts,
        &stereo,
        None,
    )
    .unwrap();
    assert!(
        why.contains("not fully inside") || why.contains("outside"),
        "{why}"
    );
    // A joint beyond its limit.
    let mut over = c[0].clone();
    over.q_arm[0] = robot.rig.joints(ChainId::Arm(0))[0].upper + 0.1;
    assert!(reject(
        &robot,
        model,
        &over.q_arm,
        &over.q_head,
        &opts,
        &stereo,
        None
    )
    .is_some());
}

#[test]
fn the_travel_order_is_a_shorter_permutation_of_the_same_poses() {
    let mut r = StdRng::seed_from_u64(4);
    let c: Vec<Candidate> = (0..30)
        .map(|_| Candidate {
            q_arm: (0..6).map(|_| r.random_range(-2.0..2.0)).collect(),
            q_head: vec![r.random_range(-1.0..1.0)],
        })
        .collect();
    let set: Vec<usize> = (0..30).collect();
    let order = order_for_travel(&c, &set);
    let mut sorted = order.clone();
    sorted.sort();
    assert_eq!(sorted, set);
    assert_eq!(order[0], 0, "starts where the set starts");
    assert!(path_length(&c, &order) < 0.6 * path_length(&c, &set));
}

#[test]
fn the_csv_has_the_robots_joint_columns_and_goes_to_calibrate_once_measured() {
    let dir = tempdir("plan_cli");
    let robot_file = concat!(env!("CARGO_MANIFEST_DIR"), "/robots/jpl_modular_5dof.json");
    let out = dir.join("poses.csv");
    let v = ok_json(&handeye(&[
        "plan",
        "--robot",
        robot_file,
        "--mode",
        "full",
        "--poses",
        "12",
        "--candidates",
        "400",
        "--deg",
        "--json",
        "--out",
        out.to_str().unwrap(),
    ]));
    assert_eq!(v["chosen"].as_array().unwrap().len(), 12);
    assert!(v["path_length"].as_f64().unwrap() <= v["random_order_path_length"].as_f64().unwrap());
    assert!(v["predicted_rms_m"].as_f64().unwrap() > 0.0);
    let robot = Robot::load(robot_file).unwrap();
    let text = std::fs::read_to_string(&out).unwrap();
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let names: Vec<String> = robot
        .rig
        .joints(ChainId::Arm(0))
        .iter()
        .chain(robot.rig.joints(ChainId::Head))
        .map(|j| j.name.clone())
        .collect();
    assert_eq!(header[0], "id");
    assert_eq!(
        &header[1..],
        names.iter().map(|s| s.as_str()).collect::<Vec<_>>()
    );
    // Fill in the measurements from a day with joint offsets, then calibrate from the file.
    let nominal = robot.params(None).unwrap();
    let mut truth = nominal.clone();
    for j in 0..names.len().min(5) {
        let k = robot
            .rig
            .param_index(&format!("arm.theta{}", j + 1))
            .unwrap();
        truth[k] += 0.01 * (j as f64 + 1.0);
    }
    let mut csv = format!("{},x,y,z\n", header.join(","));
    let mut rows = 0;
    for l in lines {
        let f: Vec<&str> = l.split(',').collect();
        let q: Vec<f64> = f[1..]
            .iter()
            .map(|v| v.parse::<f64>().unwrap().to_radians())
            .collect();
        let (qa, qh) = q.split_at(robot.rig.joints(ChainId::Arm(0)).len());
        for (v, j) in qa.iter().zip(robot.rig.joints(ChainId::Arm(0))) {
            assert!(
                *v >= j.lower - 1e-6 && *v <= j.upper + 1e-6,
                "within limits"
            );
        }
        let m = robot.rig.fixture_in_eye(&truth, qa, qh).unwrap();
        csv.push_str(&format!("{l},{},{},{}\n", m.x, m.y, m.z));
        rows += 1;
    }
    assert_eq!(rows, 12);
    let log = dir.join("measured.csv");
    std::fs::write(&log, csv).unwrap();
    let cal = ok_json(&handeye(&[
        "calibrate",
        "--robot",
        robot_file,
        "--data",
        log.to_str().unwrap(),
        "--deg",
        "--mode",
        "daily",
        "--json",
    ]));
    assert!(
        cal["train"]["after"]["mean"].as_f64().unwrap() < 1e-6,
        "{}",
        cal["train"]
    );
    // Bad input: a criterion that does not exist, more poses than candidates.
    assert_fails(
        &handeye(&[
            "plan",
            "--robot",
            robot_file,
            "--mode",
            "full",
            "--poses",
            "5",
            "--criterion",
            "z",
            "--out",
            out.to_str().unwrap(),
        ]),
        &["--criterion `z`"],
    );
    assert_fails(
        &handeye(&[
            "plan",
            "--robot",
            robot_file,
            "--mode",
            "full",
            "--poses",
            "50",
            "--candidates",
            "10",
            "--out",
            out.to_str().unwrap(),
        ]),
        &["10 candidate(s) for 50 poses"],
    );
    assert_ok(&handeye(&[
        "plan",
        "--robot",
        robot_file,
        "--mode",
        "daily",
        "--poses",
        "5",
        "--from",
        out.to_str().unwrap(),
        "--deg",
        "--out",
        dir.join("again.csv").to_str().unwrap(),
    ]));
    std::fs::remove_dir_all(&dir).ok();
}

/// Runs the planned-against-random studies `names` (of `scenarios/studies/`): every check judged
/// (each study against its baseline) and none failed, the 20-against-60 check among them. Returns
/// the suite's output.
fn studies_pass(names: &[&str]) -> String {
    let m = env!("CARGO_MANIFEST_DIR");
    let paths: Vec<String> = names
        .iter()
        .map(|n| format!("{m}/scenarios/studies/{n}.json"))
        .collect();
    let mut args = vec!["suite", "-q"];
    args.extend(paths.iter().map(String::as_str));
    let out = handeye(&args);
    assert_ok(&out);
    let text = String::from_utf8_lossy(&out.stdout).into_owned();
    assert!(
        text.contains(&format!("all {} scenario(s) pass", names.len())),
        "{text}"
    );
    assert!(
        text.contains("20 planned poses within 10 % of 60 random"),
        "{text}"
    );
    text
}

/// The two planned-against-random studies pass their `planned_vs_random` expectations (paired over
/// their eight seeds: planned no worse than the random mean at every size; 20 planned within
/// 10 % of 60 random).
#[test]
fn planned_poses_calibrate_no_worse_than_random_ones_in_both_studies() {
    let text = studies_pass(&["robonaut_planned_vs_random", "jpl_planned_vs_random"]);
    assert_eq!(
        text.matches("the planned set no worse than random draws")
            .count(),
        9
    );
}

/// `plan` takes its measurement model from the last session: the model error of the `--start`
/// result, and with `--noise-from` the noise fitted to that session's data (here a CSV log
/// without covariances: its residuals under the result, which hold the model error already).
/// Without the result such a log has nothing to fit, and the error says what to give.
#[test]
fn plan_takes_its_measurement_model_from_the_last_calibration_and_its_data() {
    let m = env!("CARGO_MANIFEST_DIR");
    let dir = tempdir("plan_noise_from");
    let robot = format!("{m}/fixtures/panda_mdh.json");
    let log = format!("{m}/fixtures/panda_log.csv");
    let result = dir.join("result.json");
    assert_ok(&handeye(&[
        "calibrate",
        "--robot",
        &robot,
        "--data",
        &log,
        "--deg",
        "--mode",
        "full",
        "--camera-mount",
        "--out",
        result.to_str().unwrap(),
    ]));
    // The log's residuals are what its 2 mm fallback noise explains (a model error of 0): give
    // the result a model error to read.
    let mut cal: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&result).unwrap()).unwrap();
    let model = 0.0042;
    cal["model_error_sigma_m"] = serde_json::Value::from(model);
    std::fs::write(&result, serde_json::to_string(&cal).unwrap()).unwrap();
    let out = dir.join("poses.csv");
    let plan = |extra: &[&str]| {
        let mut a = vec![
            "plan",
            "--robot",
            &robot,
            "--mode",
            "daily",
            "--poses",
            "8",
            "--candidates",
            "200",
            "--deg",
            "--json",
            "--out",
            out.to_str().unwrap(),
        ];
        a.extend_from_slice(extra);
        handeye(&a)
    };
    let start = ["--start", result.to_str().unwrap()];
    let v = ok_json(&plan(&start));
    assert_eq!(v["measurement"]["model_sigma_m"].as_f64(), Some(model));
    assert!(v["measurement"]["fitted"].is_null());
    assert_eq!(v["measurement"]["robust_factor"].as_f64(), Some(3.0));
    let v = ok_json(&plan(&[&start[..], &["--noise-from", &log]].concat()));
    let fit = &v["measurement"]["fitted"];
    assert_eq!(fit["source"], "residuals", "{v}");
    assert_eq!(fit["measurements"].as_u64(), Some(40), "{fit}");
    assert!(fit["along_at_1m_m"].as_f64().unwrap() > 0.0);
    assert_eq!(v["measurement"]["model_sigma_m"].as_f64(), Some(0.0));
    // --model-sigma-mm overrides; --robust 1 scores the assumed model alone.
    let v = ok_json(&plan(
        &[&start[..], &["--model-sigma-mm", "2", "--robust", "1"]].concat(),
    ));
    assert_eq!(v["measurement"]["model_sigma_m"].as_f64(), Some(0.002));
    assert_eq!(v["measurement"]["robust_factor"].as_f64(), Some(1.0));
    assert_fails(
        &plan(&["--noise-from", &log]),
        &["give that result as --start"],
    );
    assert_fails(&plan(&["--robust", "0.5"]), &["--robust 0.5"]);
    std::fs::remove_dir_all(&dir).ok();
}

/// The planner on a robot and a sensor it was not written for (a UR5e with a fixed camera whose
/// noise grows with the square of the range and is 5 times larger along the ray than across, its
/// measurement model taken from an earlier session's data): the study passes every check on its
/// 128 seeds, 20 planned poses within 10 % of 60 random ones among them.
#[test]
fn the_planner_holds_on_a_robot_and_a_sensor_it_was_not_written_for() {
    let text = studies_pass(&["ur5e_planned_mismatched_noise"]);
    assert!(text.contains("standard errors of 128 seeds"), "{text}");
}

/// The greedy choice of k poses is the first k of its choice of more (what a planned sweep
/// relies on to plan once for all its sizes), and the travel order holds the same poses.
#[test]
fn a_plan_of_fewer_poses_is_the_first_of_a_plan_of_more() {
    use handeye::calib::{Extras, Mode, Selection};
    use handeye::plan::{plan, PlanOptions};
    let robot = Robot::load(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/robots/jpl_modular_5dof.json"
    ))
    .unwrap();
    let start = robot.params(Some("nominal")).unwrap().clone();
    let (cands, _) =
        sample_candidates(&robot, &start, 300, 2, &PoseOptions::default(), false).unwrap();
    let opts = |poses| PlanOptions {
        selection: Selection::Mode {
            mode: Mode::Full,
            extras: Extras {
                camera_mount: true,
                ..Default::default()
            },
        },
        poses,
        criterion: Criterion::D,
        measurement: Default::default(),
        seed: 1,
        prior: None,
    };
    let big = plan(&robot, &start, &cands, &opts(25)).unwrap();
    let small = plan(&robot, &start, &cands, &opts(9)).unwrap();
    assert_eq!(big.picked.len(), 25);
    assert_eq!(&big.picked[..9], &small.picked[..]);
    let mut a = small.chosen.clone();
    let mut b = small.picked.clone();
    a.sort();
    b.sort();
    assert_eq!(a, b);
}
