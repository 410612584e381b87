//! `handeye plan`: the criterion's value against a direct computation, the greedy choice against
//! brute force and random choices, the candidate filters, the travel order, and the output format
//! (a CSV that, with the measurements filled in, goes straight to `calibrate`).

mod common;

use common::{assert_fails, assert_ok, handeye, ok_json, tempdir};
use handeye::plan::{
    criterion_of, greedy, order_for_travel, path_length, reject, sample_candidates, Candidate,
    Criterion,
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

/// The two planned-against-random studies pass their `planned_vs_random` expectations (paired over
/// their eight seeds: planned no worse than the random mean at every size; 20 planned within
/// 10 % of 60 random).
#[test]
fn planned_poses_calibrate_no_worse_than_random_ones_in_both_studies() {
    let m = env!("CARGO_MANIFEST_DIR");
    let out = handeye(&[
        "suite",
        "-q",
        &format!("{m}/scenarios/studies/robonaut_planned_vs_random.json"),
        &format!("{m}/scenarios/studies/jpl_planned_vs_random.json"),
    ]);
    assert_ok(&out);
    let text = String::from_utf8_lossy(&out.stdout);
    // Every check judged (each study against its baseline), none failed.
    assert!(text.contains("all 2 scenario(s) pass"), "{text}");
    assert!(
        text.contains("20 planned poses within 10 % of 60 random"),
        "{text}"
    );
    assert_eq!(
        text.matches("the planned set no worse than random draws")
            .count(),
        9
    );
}
