//! The calibration engine against the truth the simulation knows (sensor noise only, unmodeled
//! errors off): held-out accuracy against the floor, recovered parameters against their reported
//! standard deviations, LM against Nelder-Mead, the prior with one pose, and bad input.
//!
//! Run with `cargo test --release --test calibration -- --nocapture` to see the tables.

use handeye::calib::*;
use handeye::robot::{ParamKind, Params, Robot};
use handeye::sim::noise::PointNoise;
use handeye::sim::point_observations;
use handeye::sim::poses::{generate_poses, PoseOptions};
use handeye::sim::truth::{perturb_slots, PerturbScope, Perturbation};

fn load(name: &str) -> Robot {
    Robot::load(format!("{}/robots/{name}", env!("CARGO_MANIFEST_DIR"))).unwrap()
}

/// A stereo-like point noise: 0.5 mm across the view ray, 2 mm along it.
const NOISE: PointNoise = PointNoise {
    lateral: 0.0005,
    along_ray: 0.002,
    range_power: 0.0,
};

struct Data {
    train: Vec<Observation>,
    test: Vec<Observation>,
}

fn data(
    robot: &Robot,
    model: &Params,
    truth: &Params,
    n_train: usize,
    n_test: usize,
    seed: u64,
) -> Data {
    let opts = PoseOptions::default();
    let poses = generate_poses(robot, model, truth, &opts, seed, "train", n_train).unwrap();
    let test_poses = generate_poses(robot, model, truth, &opts, seed, "test", n_test).unwrap();
    Data {
        train: point_observations(robot, truth, &poses, &NOISE, seed, "train-noise"),
        test: point_observations(robot, truth, &test_poses, &NOISE, seed, "test-noise"),
    }
}

fn full() -> Selection {
    Selection::Mode {
        mode: Mode::Full,
        extras: Extras::default(),
    }
}

fn mean_mm(robot: &Robot, p: &Params, obs: &[Observation]) -> f64 {
    evaluate(robot, p, obs).0.mean * 1000.0
}

/// Per seed: held-out error of the calibrated model against the floor (the true model on the same
/// held-out measurements), and how many free parameters landed within 3 reported sigma of the truth.
fn accuracy_run(
    robot: &Robot,
    start: &Params,
    truth: &Params,
    opts: &CalibOptions,
    n_train: usize,
    seeds: std::ops::Range<u64>,
    label: &str,
) -> (Vec<f64>, usize, usize) {
    let mut ratios = Vec::new();
    let (mut within, mut total) = (0, 0);
    eprintln!("{label}: seed | train | before mm | after mm | floor mm | after/floor | free | identifiable within 3 sigma");
    for seed in seeds {
        // The robot aims its neck with the model it starts from.
        let d = data(robot, start, truth, n_train, 300, seed);
        let cal = calibrate(robot, Start::new(start, "start"), &d.train, opts).unwrap();
        assert!(cal.converged, "seed {seed}: {}", cal.termination_detail);
        let floor = mean_mm(robot, truth, &d.test);
        let after = mean_mm(robot, &cal.params.values, &d.test);
        let before = mean_mm(robot, start, &d.test);
        // Parameters in a null direction are not identifiable one by one (after fixing arm.d4,
        // arm.d3 carries the sum of both): only the others are compared with the truth.
        let in_null = |name: &str| {
            let first = |s: &str| s.split(' ').next() == Some(name);
            cal.identifiability
                .null_directions
                .iter()
                .any(|d| first(&d.parameter) || d.acts_as.iter().any(|c| first(&c.0)))
        };
        let identifiable: Vec<_> = cal.free.iter().filter(|f| !in_null(&f.name)).collect();
        // The truth in the free variables' terms (a frame's rotation vector from its start).
        let fs = match &opts.selection {
            Selection::Mode { mode, extras } => FreeSet::for_mode(robot, start, *mode, extras),
            Selection::Names { names, extras } => FreeSet::from_names(robot, start, names, extras),
        }
        .unwrap();
        let true_value: std::collections::BTreeMap<String, f64> =
            fs.names().into_iter().zip(fs.values(truth)).collect();
        let mut w = 0;
        for f in &identifiable {
            if (f.value - true_value[&f.name]).abs() <= 3.0 * f.std {
                w += 1;
            }
        }
        within += w;
        total += identifiable.len();
        ratios.push(after / floor);
        eprintln!(
            "{label}: {seed} | {n_train} | {before:.2} | {after:.3} | {floor:.3} | {:.3} | {} | {w}/{}",
            after / floor,
            cal.free.len(),
            identifiable.len()
        );
    }
    (ratios, within, total)
}

#[test]
fn robonaut_full_calibration_reaches_the_floor() {
    // Day-1 truth = Table 3; the robot starts from Table 2 (the paper's Experiment 1), 67 poses.
    let robot = load("robonaut_unit_a.json");
    let start = robot.params(Some("as_designed")).unwrap().clone();
    let truth = robot.params(Some("full_ds1")).unwrap().clone();
    let opts = CalibOptions {
        selection: full(),
        ..Default::default()
    };
    let (ratios, within, total) =
        accuracy_run(&robot, &start, &truth, &opts, 67, 0..6, "robonaut full");
    // sqrt(1 + p / 3n) = sqrt(1 + 19 / 201) = 1.05 is what p fitted parameters cost on new poses.
    for r in &ratios {
        assert!(*r <= 1.10, "held-out error {r:.3} x floor (limit 1.10)");
    }
    let frac = within as f64 / total as f64;
    eprintln!(
        "robonaut full: {within}/{total} identifiable parameters within 3 sigma ({:.1} %)",
        100.0 * frac
    );
    assert!(frac >= 0.95, "{frac}");
}

const JPL_PERT: Perturbation = Perturbation {
    length_sigma: 0.005,
    angle_sigma: 0.5 * std::f64::consts::PI / 180.0,
    scope: PerturbScope::AllDh,
};

fn jpl_full_opts() -> CalibOptions {
    CalibOptions {
        selection: Selection::Mode {
            mode: Mode::Full,
            extras: Extras {
                camera_mount: true,
                ..Default::default()
            },
        },
        ..Default::default()
    }
}

/// The slots a calibration frees (roots and their tied followers).
fn calibrated_slots(robot: &Robot, start: &Params, opts: &CalibOptions) -> Vec<usize> {
    let Selection::Mode { mode, extras } = &opts.selection else {
        unreachable!()
    };
    let free = FreeSet::for_mode(robot, start, *mode, extras).unwrap();
    free.params.iter().map(|p| p.root).collect()
}

#[test]
fn jpl_full_calibration_reaches_the_floor() {
    // Truth = nominal + 5 mm / 0.5 deg on every parameter the calibration frees (the full DH set and
    // the 6-DOF camera mount), so the model can represent it: sensor noise only. Fitting p = 16
    // parameters from n poses by least squares leaves E|e_new|^2 = sigma^2 (1 + p / 3n) on new
    // poses (3n equations), so the held-out error grows by about sqrt(1 + p / 3n): 1.125 at 20 poses,
    // 1.085 at 30. So from 20 poses the average over seeds is within 10 % of the floor, and from 30
    // poses every seed is.
    let robot = load("jpl_modular_5dof.json");
    let nominal = robot.params(None).unwrap().clone();
    let opts = jpl_full_opts();
    let slots = calibrated_slots(&robot, &nominal, &opts);
    let (mut within, mut total) = (0, 0);
    for n in [20, 30] {
        let mut ratios = Vec::new();
        for seed in 0..6 {
            let truth = perturb_slots(&robot, &nominal, &slots, &JPL_PERT, seed, "truth");
            let (r, w, t) = accuracy_run(
                &robot,
                &nominal,
                &truth,
                &opts,
                n,
                seed..seed + 1,
                "jpl full",
            );
            ratios.extend(r);
            within += w;
            total += t;
        }
        let mean = ratios.iter().sum::<f64>() / ratios.len() as f64;
        eprintln!("jpl full, {n} poses: mean held-out error / floor {mean:.3}");
        if n == 20 {
            assert!(mean <= 1.10, "{n} poses: mean ratio {mean:.3}");
        } else {
            for r in &ratios {
                assert!(
                    *r <= 1.10,
                    "{n} poses: held-out error {r:.3} x floor (limit 1.10)"
                );
            }
        }
    }
    let frac = within as f64 / total as f64;
    eprintln!(
        "jpl full: {within}/{total} identifiable parameters within 3 sigma ({:.1} %)",
        100.0 * frac
    );
    assert!(frac >= 0.95, "{frac}");
}

#[test]
fn jpl_identifiability_names_the_parallel_axis_offsets() {
    let robot = load("jpl_modular_5dof.json");
    let nominal = robot.params(None).unwrap().clone();
    let d = data(&robot, &nominal, &nominal, 30, 1, 3);
    let opts = CalibOptions {
        selection: Selection::Mode {
            mode: Mode::Full,
            extras: Extras {
                camera_mount: true,
                ..Default::default()
            },
        },
        ..Default::default()
    };
    let cal = calibrate(&robot, Start::new(&nominal, "nominal"), &d.train, &opts).unwrap();
    let dirs: Vec<&str> = cal
        .identifiability
        .null_directions
        .iter()
        .map(|d| d.description.as_str())
        .collect();
    eprintln!(
        "null directions: {dirs:?}; fixed {:?}",
        cal.fixed_unidentifiable
    );
    // The offsets along the three parallel pitch axes only act through their sum.
    assert!(
        dirs.iter()
            .any(|d| d.contains("arm.d3") && d.contains("arm.d4")),
        "{dirs:?}"
    );
    // The azimuth offset turns the whole arm about the body's z axis: the free camera mount can
    // undo that exactly.
    assert!(dirs.iter().any(|d| d.contains("arm.theta1")), "{dirs:?}");
    assert_eq!(cal.fixed_unidentifiable.len(), dirs.len());
    assert!(cal.warnings.iter().any(|w| w.contains("fixed")));
    assert_eq!(
        cal.identifiability.rank + dirs.len(),
        cal.identifiability.n_params
    );
}

#[test]
fn robonaut_daily_identifiability_finds_the_coaxial_neck_joints() {
    // Table 2's neck roll has a3 = 0 and alpha3 = 0: its axis is the neck pitch axis itself.
    let robot = load("robonaut_unit_a.json");
    let truth = robot.params(Some("daily_ds2")).unwrap().clone();
    let start = robot.params(Some("full_ds1")).unwrap().clone();
    let d = data(&robot, &start, &truth, 40, 1, 5);
    let cal = calibrate(
        &robot,
        Start::new(&start, "full_ds1"),
        &d.train,
        &CalibOptions::default(),
    )
    .unwrap();
    let dirs = &cal.identifiability.null_directions;
    assert_eq!(dirs.len(), 1, "{dirs:?}");
    // Exactly coaxial: the roll offset acts as the pitch offset, one for one.
    assert_eq!(dirs[0].parameter, "head.theta3");
    assert_eq!(dirs[0].acts_as.len(), 1);
    assert_eq!(dirs[0].acts_as[0].0, "head.theta2");
    assert!((dirs[0].acts_as[0].1 - 1.0).abs() < 1e-6, "{:?}", dirs[0]);
    assert_eq!(cal.fixed_unidentifiable, ["head.theta3"]);
    assert_eq!(cal.free.len(), 9);
}

#[test]
fn lm_and_nelder_mead_reach_the_same_minimum_on_the_daily_problem() {
    let robot = load("robonaut_unit_a.json");
    let truth = robot.params(Some("daily_ds2")).unwrap().clone();
    let start = robot.params(Some("full_ds1")).unwrap().clone();
    let d = data(&robot, &start, &truth, 67, 1, 9);
    let iso = Weighting::Isotropic { sigma: 0.001 };
    // Least squares: LM, and NM on LM's own objective.
    let lm = CalibOptions {
        weighting: iso,
        ..Default::default()
    };
    let mut nm = lm.clone();
    nm.solver.solver = SolverKind::NelderMead;
    nm.solver.nm_objective = NmObjective::LeastSquares;
    let a = calibrate(&robot, Start::new(&start, "t3"), &d.train, &lm).unwrap();
    let b = calibrate(&robot, Start::new(&start, "t3"), &d.train, &nm).unwrap();
    // The paper's objective: NM on the sum of distances, LM on the same sum through the Distance loss.
    let mut lm_d = lm.clone();
    lm_d.loss = Loss::Distance;
    let mut nm_d = lm.clone();
    nm_d.solver.solver = SolverKind::NelderMead;
    nm_d.solver.nm_objective = NmObjective::PaperDistance;
    let c = calibrate(&robot, Start::new(&start, "t3"), &d.train, &lm_d).unwrap();
    let e = calibrate(&robot, Start::new(&start, "t3"), &d.train, &nm_d).unwrap();
    let ls = |cal: &Calibration| {
        cal.train
            .per_pose
            .iter()
            .map(|p| p.after_m * p.after_m)
            .sum::<f64>()
    };
    let dist = |cal: &Calibration| cal.train.per_pose.iter().map(|p| p.after_m).sum::<f64>();
    eprintln!(
        "least squares: LM {:.9e} ({} it) NM {:.9e} ({} it, {} evals)",
        ls(&a),
        a.iterations,
        ls(&b),
        b.iterations,
        b.evaluations
    );
    eprintln!(
        "sum of distances: LM {:.9} ({} it) NM {:.9} ({} it, {} evals)",
        dist(&c),
        c.iterations,
        dist(&e),
        e.iterations,
        e.evaluations
    );
    assert!(
        (ls(&a) - ls(&b)).abs() <= 1e-6 * ls(&a),
        "{} vs {}",
        ls(&a),
        ls(&b)
    );
    assert!(
        (dist(&c) - dist(&e)).abs() <= 1e-6 * dist(&c),
        "{} vs {}",
        dist(&c),
        dist(&e)
    );
    // Same minimum, same parameters (to well within their uncertainty).
    for (x, y) in a.free.iter().zip(&b.free) {
        assert_eq!(x.name, y.name);
        assert!(
            (x.value - y.value).abs() < 0.05 * x.std.max(1e-9),
            "{}",
            x.name
        );
    }
}

#[test]
fn one_pose_with_the_prior_is_no_worse_than_before() {
    // The paper's Table 6 trains from a single pose. The prior is the truth's own spread: 5 mm and
    // 0.5 deg on every calibrated parameter.
    let robot = load("jpl_modular_5dof.json");
    let nominal = robot.params(None).unwrap().clone();
    let mut opts = jpl_full_opts();
    opts.prior = Some(PriorSpec::uniform(
        JPL_PERT.length_sigma,
        JPL_PERT.angle_sigma,
    ));
    let slots = calibrated_slots(&robot, &nominal, &opts);
    for seed in 0..8 {
        let truth = perturb_slots(&robot, &nominal, &slots, &JPL_PERT, seed, "truth");
        let d = data(&robot, &nominal, &truth, 1, 50, 100 + seed);
        let cal = calibrate(&robot, Start::new(&nominal, "nominal"), &d.train, &opts).unwrap();
        assert!(
            cal.warnings.iter().any(|w| w.contains("prior")),
            "{:?}",
            cal.warnings
        );
        let before = mean_mm(&robot, &nominal, &d.test);
        let after = mean_mm(&robot, &cal.params.values, &d.test);
        eprintln!("1 pose, prior: seed {seed}: before {before:.2} mm, after {after:.2} mm");
        assert!(after <= before, "seed {seed}: {after} > {before}");
    }
}

#[test]
fn too_few_poses_without_a_prior_is_a_clear_error() {
    let robot = load("robonaut_unit_a.json");
    let start = robot.params(None).unwrap().clone();
    let d = data(&robot, &start, &start, 2, 1, 1);
    let opts = CalibOptions {
        selection: full(),
        ..Default::default()
    };
    let e = calibrate(&robot, Start::new(&start, "as_designed"), &d.train, &opts).unwrap_err();
    let m = e.to_string();
    assert!(m.contains("2 usable poses") && m.contains("prior"), "{m}");
}

#[test]
fn bad_poses_are_skipped_and_listed() {
    let robot = load("robonaut_unit_a.json");
    let truth = robot.params(Some("daily_ds2")).unwrap().clone();
    let start = robot.params(Some("full_ds1")).unwrap().clone();
    let mut d = data(&robot, &start, &truth, 20, 1, 2);
    d.train[3].q_arm[2] = f64::NAN;
    d.train[5].measured.x = f64::NAN;
    d.train[7].q_head.pop();
    let cal = calibrate(
        &robot,
        Start::new(&start, "full_ds1"),
        &d.train,
        &CalibOptions::default(),
    )
    .unwrap();
    let ids: Vec<&str> = cal.skipped.iter().map(|s| s.id.as_str()).collect();
    assert_eq!(ids, ["0003", "0005", "0007"]);
    assert!(
        cal.skipped[0].reason.contains("elbow_roll"),
        "{:?}",
        cal.skipped
    );
    assert!(cal.skipped[1].reason.contains("no detection"));
    assert!(cal.skipped[2].reason.contains("3 joints"));
    assert_eq!(cal.train.after.n, 17);
    // All poses bad: an error, not an empty result.
    let bad: Vec<Observation> = d.train[3..4].to_vec();
    assert!(matches!(
        calibrate(
            &robot,
            Start::new(&start, "x"),
            &bad,
            &CalibOptions::default()
        ),
        Err(CalibError::NoObservations { .. })
    ));
}

#[test]
fn divergence_keeps_the_start_values() {
    // The guard every solve passes through.
    assert!(accept_solution(1.0, 0.5, &[0.1, 0.2]));
    assert!(accept_solution(1.0, 1.0, &[0.1]));
    assert!(!accept_solution(1.0, 1.5, &[0.1]), "worse than the start");
    assert!(!accept_solution(1.0, f64::NAN, &[0.1]), "NaN objective");
    assert!(
        !accept_solution(1.0, 0.5, &[f64::INFINITY]),
        "non-finite parameters"
    );
    assert!(
        accept_solution(f64::INFINITY, 2.0, &[0.1]),
        "recovering from an infinite start"
    );
}

#[test]
fn an_implausible_measurement_is_skipped_not_fitted() {
    let robot = load("robonaut_unit_a.json");
    let start = robot.params(Some("full_ds1")).unwrap().clone();
    let mut d = data(&robot, &start, &start, 10, 1, 4);
    // A finite but absurd measurement (a parser or unit bug upstream) would overflow the objective.
    d.train[0].measured.x = 1e200;
    let cal = calibrate(
        &robot,
        Start::new(&start, "full_ds1"),
        &d.train,
        &CalibOptions::default(),
    )
    .unwrap();
    assert_eq!(cal.skipped.len(), 1);
    assert!(
        cal.skipped[0].reason.contains("plausible"),
        "{:?}",
        cal.skipped
    );
    assert!(!cal.diverged);
    assert!(cal.train.after.mean < 0.01);
}

#[test]
fn results_round_trip_as_parameters() {
    let robot = load("robonaut_unit_a.json");
    let truth = robot.params(Some("daily_ds2")).unwrap().clone();
    let start = robot.params(Some("full_ds1")).unwrap().clone();
    let d = data(&robot, &start, &truth, 30, 1, 6);
    let cal = calibrate(
        &robot,
        Start::new(&start, "full_ds1"),
        &d.train,
        &CalibOptions::default(),
    )
    .unwrap();
    let dir = std::env::temp_dir().join(format!("handeye-test-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let f = dir.join("result.json");
    std::fs::write(&f, cal.to_json_string()).unwrap();
    let back = load_params(&robot, &f).unwrap();
    assert_eq!(back, cal.params.values);
    // A result for another robot is refused.
    let jpl = load("jpl_modular_5dof.json");
    let e = load_params(&jpl, &f).unwrap_err().to_string();
    assert!(e.contains("robonaut_unit_a"), "{e}");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn mode_selections_are_what_table_3_shows_moving() {
    let robot = load("robonaut_unit_a.json");
    let start = robot.params(Some("as_designed")).unwrap();
    let full = FreeSet::for_mode(&robot, start, Mode::Full, &Extras::default()).unwrap();
    let names: Vec<String> = (0..full.len()).map(|i| full.describe(&robot, i)).collect();
    assert_eq!(
        names,
        [
            "arm.theta1",
            "arm.d1",
            "arm.a1 (= -arm.a2)",
            "arm.theta2",
            "arm.theta3",
            "arm.d3 (= arm.d5)",
            "arm.a3 (= -arm.a4)",
            "arm.theta4",
            "arm.theta5",
            "arm.theta6",
            "arm.theta7",
            "arm.d7",
            "arm.a7",
            "head.theta1",
            "head.d1",
            "head.a1",
            "head.theta2",
            "head.a2",
            "head.d3",
        ]
    );
    let daily = FreeSet::for_mode(&robot, start, Mode::Daily, &Extras::default()).unwrap();
    assert_eq!(daily.len(), 10);
    assert!(daily
        .params
        .iter()
        .all(|p| robot.rig.layout()[p.root].name.contains("theta")));
    // Tied variables move their followers.
    let mut x = full.values(start);
    let a1 = names.iter().position(|n| n.starts_with("arm.a1")).unwrap();
    x[a1] = -0.07;
    let p = full.apply(start, &x);
    assert_eq!(p.get(&robot.rig, "arm.a2"), Some(0.07));
    // Extras and explicit lists.
    let with = FreeSet::for_mode(
        &robot,
        start,
        Mode::Daily,
        &Extras {
            fixture: true,
            camera_mount: true,
            ..Default::default()
        },
    )
    .unwrap();
    assert_eq!(with.len(), 10 + 3 + 6);
    let e = FreeSet::from_names(&robot, start, &["arm.q9".to_string()], &Default::default())
        .unwrap_err();
    assert!(e.to_string().contains("arm.q9"));
    let kinds: Vec<ParamKind> = with.params.iter().map(|p| p.kind).collect();
    assert!(kinds.contains(&ParamKind::Length) && kinds.contains(&ParamKind::Angle));
}
