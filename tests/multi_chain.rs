//! Several chains at once: Robonaut Unit B's two arms sharing the Unit A neck and stereo head, the
//! stereo head's own calibration error as parameters, and the known ball radius.
//!
//! Synthetic points (the kinematics plus a stereo-like noise): the engine against the truth it
//! was given. The rendered world with two arms is the scenario's business.

use handeye::calib::*;
use handeye::robot::{ChainId, Params, Robot};
use handeye::sim::noise::PointNoise;
use handeye::sim::truth::{perturb_slots, PerturbScope, Perturbation};
use nalgebra::{Matrix3, Vector3};
use rand::rngs::StdRng;
use rand::{RngExt, SeedableRng};

fn load(name: &str) -> Robot {
    Robot::load(format!("{}/robots/{name}", env!("CARGO_MANIFEST_DIR"))).unwrap()
}

const NOISE: PointNoise = PointNoise {
    lateral: 0.0005,
    along_ray: 0.002,
    range_power: 0.0,
};

/// Uniform readings within a chain's limits.
fn random_q(robot: &Robot, chain: ChainId, rng: &mut StdRng) -> Vec<f64> {
    robot
        .rig
        .joints(chain)
        .iter()
        .map(|j| {
            if j.upper > j.lower {
                rng.random_range(j.lower..j.upper)
            } else {
                j.lower
            }
        })
        .collect()
}

/// `n` poses per listed arm: random arm readings, the neck aimed at the ball by the *model*,
/// kept when the true ball is in the image; measured with the truth through its stereo slots, plus
/// noise; the radius measured as the truth's stereo head sees it (sd 0.2 mm) when `radius`.
fn observations(
    robot: &Robot,
    model: &Params,
    truth: &Params,
    arms: &[usize],
    n: usize,
    seed: u64,
    radius: bool,
) -> Vec<Observation> {
    let rig = &robot.rig;
    let k = robot.stereo.unwrap().intrinsics;
    let mut rng = StdRng::seed_from_u64(seed);
    let mut out = Vec::new();
    for &arm in arms {
        let mut kept = 0;
        while kept < n {
            let qa = random_q(robot, ChainId::Arm(arm), &mut rng);
            let target = rig.fixture_in_body_of(model, arm, &qa).unwrap();
            let q0 = vec![0.0; rig.joints(ChainId::Head).len()];
            let (qh, off) = rig.aim_head(model, &target, &q0).unwrap();
            if off > 0.05 {
                continue;
            }
            let p = rig.fixture_in_eye_of(truth, arm, &qa, &qh).unwrap();
            if !k.sphere_inside(&p, robot.fixture_radii[arm], 5.0) || p.norm() > 1.5 {
                continue;
            }
            let seen = rig.measured(truth, arm, &qa, &qh).unwrap();
            let (m, cov) = NOISE.sample(&seen, &mut rng);
            let r = radius.then(|| {
                let (ra, ..) = rig.stereo_apparent_radius(truth, &p, robot.fixture_radii[arm]);
                (ra + 0.0002 * rng.random_range(-1.7..1.7), 0.0002)
            });
            out.push(Observation {
                rotation: None,
                id: format!("{arm}-{kept:03}"),
                arm,
                q_arm: qa,
                q_head: qh,
                measured: m,
                covariance: Some(cov),
                radius: r,
            });
            kept += 1;
        }
    }
    out
}

/// The nominal set with full calibration's slots perturbed (3 mm, 0.3 deg): a truth inside the
/// model class, so the held-out floor is reachable.
fn truth_of(robot: &Robot, seed: u64) -> Params {
    let base = robot.params(None).unwrap();
    let free = FreeSet::for_mode(robot, base, Mode::Full, &Extras::default()).unwrap();
    let slots: Vec<usize> = free
        .params
        .iter()
        .flat_map(|p| std::iter::once(p.root).chain(p.followers.iter().map(|f| f.0)))
        .collect();
    perturb_slots(
        robot,
        base,
        &slots,
        &Perturbation {
            length_sigma: 0.003,
            angle_sigma: 0.3f64.to_radians(),
            scope: PerturbScope::AllDh,
        },
        seed,
        "truth",
    )
}

fn opts(selection: Selection) -> CalibOptions {
    CalibOptions {
        selection,
        weighting: Weighting::Covariance {
            fallback_sigma: 0.002,
        },
        outlier_k: None,
        ..Default::default()
    }
}

fn full(extras: Extras) -> Selection {
    Selection::Mode {
        mode: Mode::Full,
        extras,
    }
}

fn mean_mm(robot: &Robot, p: &Params, obs: &[Observation]) -> f64 {
    evaluate(robot, p, obs).0.mean * 1000.0
}

#[test]
fn unit_b_names_carry_the_chain() {
    let b = load("robonaut_unit_b.json");
    let rig = &b.rig;
    assert_eq!(rig.n_arms(), 2);
    assert_eq!(rig.chain_name(ChainId::Arm(0)), "right");
    assert_eq!(rig.chain_name(ChainId::Arm(1)), "left");
    for name in [
        "right.theta1",
        "left.a3",
        "head.theta2",
        "right_mount.yaw",
        "left_mount.x",
        "right_fixture.z",
        "left_fixture.y",
        "head_mount.pitch",
        "camera.x",
        "stereo.baseline_error",
        "stereo.disparity_px",
    ] {
        assert!(rig.param_index(name).is_some(), "{name}");
    }
    assert!(rig.param_index("arm.theta1").is_none());
    assert!(rig.param_index("fixture.x").is_none());
    // Each arm has Unit A's three ties.
    assert_eq!(b.ties.len(), 6);
    // The one-arm file keeps its names, with the fixture's frame (centre, then the rotation of a
    // target whose orientation is seen) and the two stereo slots at the end.
    let a = load("robonaut_unit_a.json");
    let names: Vec<&str> = a.rig.layout().iter().map(|i| i.name.as_str()).collect();
    assert_eq!(names[0], "arm.theta1");
    assert_eq!(
        names[names.len() - 8..names.len() - 2],
        [
            "fixture.x",
            "fixture.y",
            "fixture.z",
            "fixture.roll",
            "fixture.pitch",
            "fixture.yaw"
        ]
    );
    assert_eq!(
        names[names.len() - 2..],
        ["stereo.baseline_error", "stereo.disparity_px"]
    );
}

#[test]
fn unit_b_right_arm_is_unit_a_arm_and_the_left_is_its_mirror() {
    let a = load("robonaut_unit_a.json");
    let b = load("robonaut_unit_b.json");
    let m = Matrix3::from_diagonal(&Vector3::new(1.0, -1.0, 1.0));
    let mut rng = StdRng::seed_from_u64(3);
    let mut worst = 0.0_f64;
    for set in ["as_designed", "full_ds1"] {
        let pa = a.params(Some(set)).unwrap();
        let pb = b.params(Some(set)).unwrap();
        for _ in 0..200 {
            let q = random_q(&a, ChainId::Arm(0), &mut rng);
            let qh = random_q(&a, ChainId::Head, &mut rng);
            let ua = a.rig.fixture_in_eye(pa, &q, &qh).unwrap();
            let ub = b.rig.fixture_in_eye_of(pb, 0, &q, &qh).unwrap();
            worst = worst.max((ua - ub).norm());
            // The mirrored pose: every reading negated.
            let ql: Vec<f64> = q.iter().map(|v| -v).collect();
            let right = b.rig.hand_pose_of(pb, 0, &q).unwrap();
            let left = b.rig.hand_pose_of(pb, 1, &ql).unwrap();
            worst = worst.max((left.pos - m * right.pos).norm());
            worst = worst.max((left.rot - m * right.rot * m).abs().max());
            let fr = b.rig.fixture_in_body_of(pb, 0, &q).unwrap();
            let fl = b.rig.fixture_in_body_of(pb, 1, &ql).unwrap();
            worst = worst.max((fl - m * fr).norm());
            // Mirrored readings are within the left arm's limits exactly when the right's are.
            for (j, v) in b.rig.joints(ChainId::Arm(1)).iter().zip(&ql) {
                assert!(*v >= j.lower - 1e-12 && *v <= j.upper + 1e-12, "{}", j.name);
            }
        }
    }
    assert!(worst < 1e-12, "worst {worst:e}");
}

#[test]
fn multi_arm_files_round_trip() {
    let b = load("robonaut_unit_b.json");
    let again = Robot::from_json(&b.to_json(), "rewritten").unwrap();
    assert_eq!(again.rig.n_arms(), 2);
    assert_eq!(
        again
            .rig
            .layout()
            .iter()
            .map(|i| &i.name)
            .collect::<Vec<_>>(),
        b.rig.layout().iter().map(|i| &i.name).collect::<Vec<_>>()
    );
    for (name, set) in &b.sets {
        let d = set
            .params
            .as_slice()
            .iter()
            .zip(again.sets[name].params.as_slice())
            .map(|(x, y)| (x - y).abs())
            .fold(0.0, f64::max);
        assert!(d < 1e-12, "{name}: {d}");
    }
    assert_eq!(again.ties, b.ties);
    assert_eq!(again.fixture_radii, b.fixture_radii);
    // Each arm's hand: the left's own (the right's mirrored), the right's the file's.
    assert_eq!(again.end_effectors, b.end_effectors);
    let grip_side = |r: &Robot, arm: usize| match &r.end_effector(arm).hand {
        handeye::robot::Hand::Gripping { palm_center, .. } => palm_center.y,
        _ => f64::NAN,
    };
    assert!(grip_side(&b, 0) > 0.0 && (grip_side(&b, 1) + grip_side(&b, 0)).abs() < 1e-12);
    // A one-arm file still writes `arm`, not `arms`.
    let a = load("robonaut_unit_a.json");
    let text = a.to_json();
    assert!(text.contains("\"arm\":") && !text.contains("\"arms\":"));
}

#[test]
fn bad_multi_arm_files_are_errors_naming_the_field() {
    let text = std::fs::read_to_string(format!(
        "{}/robots/robonaut_unit_b.json",
        env!("CARGO_MANIFEST_DIR")
    ))
    .unwrap();
    let good: serde_json::Value = serde_json::from_str(&text).unwrap();
    type Edit = Box<dyn Fn(&mut serde_json::Value)>;
    let cases: Vec<(&str, Edit)> = vec![
        (
            "arms.left.fixture",
            Box::new(|v| {
                v["arms"]["left"].as_object_mut().unwrap().remove("fixture");
            }),
        ),
        (
            "fixture",
            Box::new(|v| v["fixture"] = v["arms"]["left"]["fixture"].clone()),
        ),
        ("arms", Box::new(|v| v["arm"] = v["arms"]["left"].clone())),
        (
            "parameter_sets.as_designed.middle",
            Box::new(|v| {
                v["parameter_sets"]["as_designed"]["middle"] =
                    v["parameter_sets"]["as_designed"]["left"].clone()
            }),
        ),
        (
            "parameter_sets.as_designed.left.theta",
            Box::new(|v| {
                v["parameter_sets"]["as_designed"]["left"]
                    .as_object_mut()
                    .unwrap()
                    .remove("theta");
            }),
        ),
        (
            "arms",
            Box::new(|v| {
                let l = v["arms"]["left"].clone();
                v["arms"]["head"] = l;
            }),
        ),
        (
            "arms",
            Box::new(|v| {
                v["arms"]["left"]["joints"][0]["name"] = "right_shoulder_roll".into();
            }),
        ),
        (
            "calibration.ties[0].param",
            Box::new(|v| v["calibration"]["ties"][0]["param"] = "arm.a2".into()),
        ),
        (
            "arms.left.end_effector.handle_radius",
            Box::new(|v| v["arms"]["left"]["end_effector"]["handle_radius"] = (-1.0).into()),
        ),
    ];
    for (field, edit) in cases {
        let mut v = good.clone();
        edit(&mut v);
        let e = Robot::from_json(&v.to_string(), "edited.json").unwrap_err();
        assert!(
            e.to_string().contains(&format!("`{field}`")),
            "expected field {field}: {e}"
        );
    }
}

/// The problem's Jacobian (two arms, both stereo slots free and non-zero, radius rows) against
/// central differences of its residuals.
#[test]
fn problem_jacobian_with_two_arms_stereo_and_radius_matches_finite_differences() {
    let b = load("robonaut_unit_b.json");
    let rig = &b.rig;
    let mut truth = truth_of(&b, 5);
    let s0 = rig.stereo_offset();
    truth[s0] = 0.02;
    truth[s0 + 1] = 0.4;
    let model = b.params(None).unwrap();
    let obs = observations(&b, model, &truth, &[0, 1], 12, 9, true);
    let free = FreeSet::for_mode(
        &b,
        model,
        Mode::Full,
        &Extras {
            stereo: true,
            fixture: true,
            ..Default::default()
        },
    )
    .unwrap();
    let mut base = model.clone();
    base[s0] = 0.01;
    base[s0 + 1] = -0.3;
    for loss in [Loss::L2, Loss::Cauchy { k: 2.0 }] {
        let problem = Problem::new(
            rig,
            base.clone(),
            free.clone(),
            &obs,
            Weighting::Covariance {
                fallback_sigma: 0.002,
            },
            loss,
            None,
        )
        .with_radius(&b.fixture_radii);
        assert_eq!(problem.n_radius_rows(), obs.len());
        let x = free.values(&base);
        let mut buf = rig.jacobian_buffer();
        let lin = problem.linearize(&x, &mut buf);
        let r0 = problem.residuals(&x);
        assert!((&lin.residuals - &r0).norm() < 1e-9 * r0.norm());
        let mut worst = 0.0_f64;
        for c in 0..x.len() {
            let h = 1e-6 * x[c].abs().max(1e-2);
            let (mut xp, mut xm) = (x.clone(), x.clone());
            xp[c] += h;
            xm[c] -= h;
            let num = (problem.residuals(&xp) - problem.residuals(&xm)) / (2.0 * h);
            let ana = lin.jacobian.column(c);
            let e = (&num - ana).norm() / num.norm().max(1.0);
            worst = worst.max(e);
            assert!(e < 1e-5, "{loss:?} d/d{}: rel {e:e}", free.params[c].name);
        }
        eprintln!("{loss:?}: worst relative Jacobian error {worst:e}");
    }
}

/// Both arms and the neck at once recover a perturbed truth to the noise floor on held-out poses
/// of either arm; the sequential procedure (right with the neck, then left with the neck from the
/// right's result) is no better on either arm, and its neck is less certain.
#[test]
fn simultaneous_is_no_worse_than_sequential_and_knows_the_neck_better() {
    let b = load("robonaut_unit_b.json");
    let model = b.params(None).unwrap();
    let mut rows = Vec::new();
    for seed in 1..=4u64 {
        let truth = truth_of(&b, seed);
        let train = observations(&b, model, &truth, &[0, 1], 60, 100 + seed, false);
        let test_r = observations(&b, model, &truth, &[0], 100, 200 + seed, false);
        let test_l = observations(&b, model, &truth, &[1], 100, 300 + seed, false);
        let sim = calibrate(
            &b,
            Start::new(model, "as_designed"),
            &train,
            &opts(full(Extras::default())),
        )
        .unwrap();
        let right: Vec<Observation> = train.iter().filter(|o| o.arm == 0).cloned().collect();
        let left: Vec<Observation> = train.iter().filter(|o| o.arm == 1).cloned().collect();
        let chains = |c: &[&str]| Extras {
            chains: c.iter().map(|s| s.to_string()).collect(),
            ..Default::default()
        };
        let seq1 = calibrate(
            &b,
            Start::new(model, "as_designed"),
            &right,
            &opts(full(chains(&["right", "head"]))),
        )
        .unwrap();
        let seq2 = calibrate(
            &b,
            Start::new(&seq1.params.values, "seq1"),
            &left,
            &opts(full(chains(&["left"]))),
        )
        .unwrap();
        // The left step moved no neck or right-arm parameter.
        assert!(seq2.free.iter().all(|f| f.name.starts_with("left.")));
        let floor = [mean_mm(&b, &truth, &test_r), mean_mm(&b, &truth, &test_l)];
        let e_sim = [
            mean_mm(&b, &sim.params.values, &test_r),
            mean_mm(&b, &sim.params.values, &test_l),
        ];
        let e_seq = [
            mean_mm(&b, &seq2.params.values, &test_r),
            mean_mm(&b, &seq2.params.values, &test_l),
        ];
        let neck_std = |c: &Calibration| -> f64 {
            let v: Vec<f64> = c
                .free
                .iter()
                .filter(|f| f.name.starts_with("head."))
                .map(|f| f.std)
                .collect();
            v.iter().sum::<f64>() / v.len() as f64
        };
        rows.push((floor, e_sim, e_seq, neck_std(&sim), neck_std(&seq1)));
        eprintln!(
            "seed {seed}: floor {:.3}/{:.3} mm, simultaneous {:.3}/{:.3}, sequential {:.3}/{:.3}; neck std {:.4} vs {:.4} deg",
            floor[0], floor[1], e_sim[0], e_sim[1], e_seq[0], e_seq[1],
            neck_std(&sim).to_degrees(), neck_std(&seq1).to_degrees()
        );
    }
    for (floor, e_sim, _, std_sim, std_seq) in &rows {
        for a in 0..2 {
            // 41 free parameters from 360 rows: least squares expects the held-out error at about
            // sqrt(1 + p/n) = 1.06 times the floor; 1.15 leaves room for the test sets' own draw.
            assert!(
                e_sim[a] <= 1.15 * floor[a],
                "arm {a}: {} vs floor {}",
                e_sim[a],
                floor[a]
            );
        }
        assert!(std_sim < std_seq, "neck std {std_sim} vs {std_seq}");
    }
    // No worse on either arm: paired over the seeds, the mean difference is not positive beyond
    // the seed-to-seed noise (2 standard errors).
    for a in 0..2 {
        let d: Vec<f64> = rows.iter().map(|r| r.1[a] - r.2[a]).collect();
        let mean = d.iter().sum::<f64>() / d.len() as f64;
        let sd = (d.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (d.len() - 1) as f64).sqrt();
        assert!(
            mean <= 2.0 * sd / (d.len() as f64).sqrt(),
            "arm {a}: simultaneous worse by {mean} mm"
        );
    }
}

/// A head-mount rotation about the shoulders' common axis (both shoulder-roll axes are one lateral
/// line of the body, mirror images of each other) moves the camera exactly as turning both
/// shoulders the other way: with the head mount's six slots and both first joints free, the
/// analysis names the three chains.
#[test]
fn a_cross_chain_dependency_is_named() {
    let b = load("robonaut_unit_b.json");
    let model = b.params(None).unwrap();
    let obs = observations(&b, model, model, &[0, 1], 30, 11, false);
    let names: Vec<String> = [
        "right.theta1",
        "left.theta1",
        "head_mount.x",
        "head_mount.y",
        "head_mount.z",
        "head_mount.roll",
        "head_mount.pitch",
        "head_mount.yaw",
    ]
    .iter()
    .map(|s| s.to_string())
    .collect();
    // The identifiability analysis at the model, on `obs`, of the named parameters.
    let analyse = |names: &[String], obs: &[Observation]| {
        let free = FreeSet::from_names(&b, model, names, &Extras::default()).unwrap();
        let problem = Problem::new(
            &b.rig,
            model.clone(),
            free.clone(),
            obs,
            Weighting::Isotropic { sigma: 0.001 },
            Loss::L2,
            None,
        );
        let lin = problem.linearize(&free.values(model), &mut b.rig.jacobian_buffer());
        identify::analyse(&b, &free, &lin.jacobian)
    };
    let id = analyse(&names, &obs);
    let cross = id
        .null_directions
        .iter()
        .find(|d| d.chains.len() == 3)
        .unwrap_or_else(|| panic!("no cross-chain direction: {:?}", id.null_directions));
    assert!(
        cross.description.contains("across chains"),
        "{}",
        cross.description
    );
    for c in ["right", "left", "head"] {
        assert!(cross.chains.iter().any(|x| x == c));
    }
    // With one arm the same head rotation is one shoulder's.
    let one: Vec<Observation> = obs.iter().filter(|o| o.arm == 0).cloned().collect();
    let names1: Vec<String> = names
        .iter()
        .filter(|n| !n.starts_with("left"))
        .cloned()
        .collect();
    let id1 = analyse(&names1, &one);
    assert!(
        id1.null_directions
            .iter()
            .any(|d| d.chains == ["head", "right"]),
        "{:?}",
        id1.null_directions
    );
}

/// Every length free and the radius unused: the depth scale is one direction with the lengths,
/// and the analysis says so; the known radius separates them.
#[test]
fn the_depth_scale_needs_the_radius_when_every_length_is_free() {
    let a = load("robonaut_unit_a.json");
    let rig = &a.rig;
    let model = a.params(None).unwrap();
    let mut truth = truth_of(&a, 2);
    truth[rig.stereo_offset()] = 0.02;
    let obs = observations(&a, model, &truth, &[0], 80, 21, true);
    let mut names: Vec<String> = rig
        .layout()
        .iter()
        .enumerate()
        .filter(|(k, i)| i.kind == handeye::robot::ParamKind::Length && model[*k].abs() > 1e-9)
        .map(|(_, i)| i.name.clone())
        .collect();
    names.push("stereo.baseline_error".into());
    let sel = Selection::Names {
        names,
        extras: Extras::default(),
    };
    let no_radius = calibrate(
        &a,
        Start::new(model, "as_designed"),
        &obs,
        &opts(sel.clone()),
    )
    .unwrap();
    let d = no_radius
        .identifiability
        .null_directions
        .iter()
        .find(|d| d.parameter == "stereo.baseline_error")
        .expect("the depth scale reported unidentifiable");
    assert!(
        d.description.contains("known ball radius"),
        "{}",
        d.description
    );
    let with = calibrate(
        &a,
        Start::new(model, "as_designed"),
        &obs,
        &CalibOptions {
            use_radius: true,
            ..opts(sel)
        },
    )
    .unwrap();
    // (camera.z against head.d3 and fixture.z against arm.d7 stay one direction each: lengths
    // along one axis; the depth scale is no longer among them.)
    assert!(
        with.identifiability
            .null_directions
            .iter()
            .all(|d| !d.parameter.starts_with("stereo")),
        "{:?}",
        with.identifiability.null_directions
    );
    let e = with
        .free
        .iter()
        .find(|f| f.name == "stereo.baseline_error")
        .unwrap();
    assert!(
        (e.value - 0.02).abs() < 3.0 * e.std + 1e-4,
        "{} +- {}",
        e.value,
        e.std
    );
}

/// A stereo head 2 % off: absorbed into the DH lengths they come out scaled; estimated with the
/// radius they come out right, and so does the head's error.
#[test]
fn a_stereo_error_is_absorbed_into_the_lengths_unless_estimated() {
    let a = load("robonaut_unit_a.json");
    let rig = &a.rig;
    let model = a.params(None).unwrap();
    let mut truth = truth_of(&a, 4);
    truth[rig.stereo_offset()] = 0.02;
    truth[rig.stereo_offset() + 1] = 0.2;
    let train = observations(&a, model, &truth, &[0], 150, 31, true);
    let absorbed = calibrate(
        &a,
        Start::new(model, "as_designed"),
        &train,
        &opts(full(Extras::default())),
    )
    .unwrap();
    let estimated = calibrate(
        &a,
        Start::new(model, "as_designed"),
        &train,
        &CalibOptions {
            use_radius: true,
            ..opts(full(Extras {
                stereo: true,
                ..Default::default()
            }))
        },
    )
    .unwrap();
    let length_err = |p: &Params| -> f64 {
        let ks: Vec<usize> = absorbed
            .free
            .iter()
            .map(|f| rig.param_index(&f.name).unwrap())
            .filter(|&k| rig.layout()[k].kind == handeye::robot::ParamKind::Length)
            .collect();
        (ks.iter().map(|&k| (p[k] - truth[k]).powi(2)).sum::<f64>() / ks.len() as f64).sqrt()
    };
    let (la, le) = (
        length_err(&absorbed.params.values),
        length_err(&estimated.params.values),
    );
    eprintln!(
        "RMS length error: absorbed {:.2} mm, estimated {:.2} mm",
        la * 1e3,
        le * 1e3
    );
    assert!(le < 0.5 * la, "{le} vs {la}");
    let e = estimated
        .free
        .iter()
        .find(|f| f.name == "stereo.baseline_error")
        .unwrap();
    assert!(
        (e.value - 0.02).abs() < 3.0 * e.std,
        "{} +- {}",
        e.value,
        e.std
    );
}

/// The study on the rendered world of Table 1 (seeds 1-8, the scenario's own): with the stereo
/// head's error estimated and the radius in use, the held-out workspace error beats absorbing it
/// on every seed, in the camera frame and in the body frame, and the DH lengths come out nearer
/// the truth (medians); without the radius the baseline error is not determined.
#[test]
fn the_stereo_head_in_the_loop_study() {
    let m = env!("CARGO_MANIFEST_DIR");
    let dir = std::env::temp_dir().join(format!("handeye_stereo_{}", std::process::id()));
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_handeye"))
        .args(["run", "-q", "--out"])
        .arg(&dir)
        .arg(format!(
            "{m}/scenarios/studies/robonaut_stereo_in_the_loop.json"
        ))
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = std::fs::read_to_string(dir.join("report.json")).unwrap();
    let _ = std::fs::remove_dir_all(&dir);
    let v: serde_json::Value = serde_json::from_str(&text).unwrap();
    let rows = v["scenario"]["rows"].as_array().unwrap();
    let row = |exp: &str, evaluated: &str| {
        rows.iter()
            .find(|r| {
                r["experiment"] == exp
                    && r["evaluated"]["kind"].as_str().unwrap_or(evaluated) == evaluated
                    && (exp != "Exp. 1" || r["label"].as_str().unwrap().contains("absorbed"))
            })
            .unwrap_or_else(|| panic!("no row {exp}"))
    };
    let values = |r: &serde_json::Value, key: &str| -> Vec<f64> {
        r[key]["values"]
            .as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_f64().unwrap())
            .collect()
    };
    let absorbed = row("Exp. 1", "result");
    let estimated = row("Exp. 1s", "result");
    let unused = row("Exp. 1n", "result");
    for key in ["workspace_mm", "workspace_body_mm"] {
        let (a, e) = (values(absorbed, key), values(estimated, key));
        assert_eq!(a.len(), 8);
        for (s, (a, e)) in a.iter().zip(&e).enumerate() {
            assert!(
                e < a,
                "{key}, seed {}: estimated {e} vs absorbed {a}",
                s + 1
            );
        }
    }
    let median = |r: &serde_json::Value, key: &str| r[key]["median"].as_f64().unwrap();
    assert!(median(estimated, "length_error_mm") < median(absorbed, "length_error_mm"));
    // The true baseline is 1 + 0.02 x 1.112 = 2.22 % long, with a 0.51 px disparity offset that
    // the poses' narrow depth range partly trades with it (the README gives the figures). With the
    // known radius every seed sees a longer baseline; without it the estimate is not determined:
    // it spreads over seeds five times as far.
    let spread = |v: &[f64]| {
        v.iter().cloned().fold(f64::MIN, f64::max) - v.iter().cloned().fold(f64::MAX, f64::min)
    };
    let e = values(estimated, "stereo_baseline_error");
    assert!(e.iter().all(|x| *x > 0.0), "{e:?}");
    let u = values(unused, "stereo_baseline_error");
    assert!(spread(&u) > 5.0 * spread(&e), "{u:?} against {e:?}");
}

/// The measurement study (seeds 1-8): it passes its regression baseline (every size of both
/// curves), and the reduced (daily) case gets within 10 % of its asymptote with fewer poses than
/// the full one (the README quotes both sizes).
#[test]
fn the_measurement_study_passes_and_finds_both_knees() {
    let text = suite("robonaut_measurement_study");
    let knee = |curve: &str| -> usize {
        let line = text
            .lines()
            .find(|l| l.starts_with(&format!("- {curve}: ")))
            .unwrap_or_else(|| panic!("no knee for {curve}: {text}"));
        line[curve.len() + 4..]
            .split(' ')
            .next()
            .unwrap()
            .parse()
            .unwrap()
    };
    let (daily, full) = (knee("daily calibration"), knee("full calibration"));
    assert!(daily < full, "daily {daily} poses, full {full}");
    assert!(
        text.contains("regression:") && text.contains("all 1 scenario(s) pass"),
        "{text}"
    );
}

/// `handeye suite -q` on `scenarios/studies/NAME.json`: its standard output, asserting that it
/// exits 0 (every expectation passes).
fn suite(name: &str) -> String {
    let m = env!("CARGO_MANIFEST_DIR");
    let out = cli(&["suite", "-q", &format!("{m}/scenarios/studies/{name}.json")]);
    let text = String::from_utf8_lossy(&out.stdout).into_owned();
    assert!(
        out.status.success(),
        "{text}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    text
}

/// Writes `dir/dataset.json` for robot `robot` (readings in radians and metres).
fn save_dataset(
    dir: &std::path::Path,
    robot: &str,
    camera: Option<handeye::io::dataset::CameraRecord>,
    poses: Vec<handeye::io::PoseRecord>,
) {
    handeye::io::Dataset {
        dir: dir.to_path_buf(),
        index: handeye::io::DatasetIndex {
            format: handeye::io::dataset::DATASET_FORMAT.into(),
            robot: robot.into(),
            description: None,
            units: handeye::robot::Units {
                length: handeye::robot::LengthUnit::M,
                angle: handeye::robot::AngleUnit::Rad,
            },
            camera,
            fixture_radius_m: None,
            poses,
        },
    }
    .save()
    .unwrap();
}

fn cli(args: &[&str]) -> std::process::Output {
    std::process::Command::new(env!("CARGO_BIN_EXE_handeye"))
        .args(args)
        .output()
        .unwrap()
}

/// Unit B's data on disk: a CSV log with a `fixture` column and a dataset whose poses record
/// every arm (`q_arms`) with a detection per ball in view (some poses both). `calibrate` reads
/// both, calibrates both arms and the neck, and `export` writes every chain; a two-arm CSV without
/// `fixture`, and a two-arm pose with only `q_arm`, are errors naming why.
#[test]
fn two_armed_data_files_calibrate_and_export() {
    use handeye::io::{Dataset, DetectionRecord, DetectionsFile, PoseRecord};
    let b = load("robonaut_unit_b.json");
    let rig = &b.rig;
    let model = b.params(None).unwrap();
    let truth = truth_of(&b, 8);
    let obs = observations(&b, model, &truth, &[0, 1], 40, 41, false);
    let dir = std::env::temp_dir().join(format!("handeye_twoarm_{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let robot_path = format!("{}/robots/robonaut_unit_b.json", env!("CARGO_MANIFEST_DIR"));

    // CSV: every chain's joint columns by name; the other arm's cells at its zero.
    let names: Vec<String> = rig
        .chains()
        .into_iter()
        .flat_map(|c| {
            rig.joints(c)
                .iter()
                .map(|j| j.name.clone())
                .collect::<Vec<_>>()
        })
        .collect();
    let mut text = format!("id,fixture,{},x,y,z\n", names.join(","));
    for o in &obs {
        let mut cells = vec![
            o.id.clone(),
            rig.chain_name(ChainId::Arm(o.arm)).to_string(),
        ];
        for c in rig.chains() {
            let q: Vec<f64> = match c {
                ChainId::Arm(a) if a == o.arm => o.q_arm.clone(),
                ChainId::Arm(a) => vec![0.0; rig.joints(ChainId::Arm(a)).len()],
                ChainId::Head | ChainId::Torso => o.q_head.clone(),
            };
            cells.extend(q.iter().map(|v| format!("{v:.17e}")));
        }
        cells.extend([o.measured.x, o.measured.y, o.measured.z].map(|v| format!("{v:.17e}")));
        text.push_str(&cells.join(","));
        text.push('\n');
    }
    let csv = dir.join("log.csv");
    std::fs::write(&csv, &text).unwrap();
    let out_json = dir.join("cal.json");
    let run = cli(&[
        "calibrate",
        "--robot",
        &robot_path,
        "--data",
        csv.to_str().unwrap(),
        "--mode",
        "full",
        "--out",
        out_json.to_str().unwrap(),
        "--keep-outliers",
    ]);
    assert!(
        run.status.success(),
        "{}",
        String::from_utf8_lossy(&run.stderr)
    );
    let cal: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&out_json).unwrap()).unwrap();
    let free: Vec<&str> = cal["free"]
        .as_array()
        .unwrap()
        .iter()
        .map(|f| f["name"].as_str().unwrap())
        .collect();
    for prefix in ["right.", "left.", "head."] {
        assert!(free.iter().any(|n| n.starts_with(prefix)), "{free:?}");
    }
    assert_eq!(
        cal["train"]["per_pose"].as_array().unwrap().len(),
        obs.len()
    );
    let after = cal["train"]["after"]["mean"].as_f64().unwrap();
    let before = cal["train"]["before"]["mean"].as_f64().unwrap();
    // The fit reaches the noise: least squares fits its training data at least as well as the
    // truth does (in its weighted cost; the mean distance may differ by a few percent).
    let floor = evaluate(&b, &truth, &obs).0.mean;
    assert!(
        after <= 1.05 * floor && after < before,
        "{before} -> {after}, truth {floor}"
    );

    // Every chain exported: a new set of the robot file and a URDF with both arms.
    let robot_out = dir.join("unit_b_calibrated.json");
    let urdf = dir.join("unit_b.urdf");
    let run = cli(&[
        "export",
        "--robot",
        &robot_path,
        "--params",
        out_json.to_str().unwrap(),
        "--set-name",
        "calibrated",
        "--robot-out",
        robot_out.to_str().unwrap(),
        "--urdf",
        urdf.to_str().unwrap(),
    ]);
    assert!(
        run.status.success(),
        "{}",
        String::from_utf8_lossy(&run.stderr)
    );
    let again = Robot::load(&robot_out).unwrap();
    let set = &again.sets["calibrated"].params;
    let values = &cal["params"];
    for (k, info) in rig.layout().iter().enumerate() {
        let v = values[&info.name].as_f64().unwrap();
        assert!(
            (set[k] - v).abs() < 1e-9,
            "{}: {} vs {v}",
            info.name,
            set[k]
        );
    }
    let u = std::fs::read_to_string(&urdf).unwrap();
    assert!(
        u.contains("right_fixture") && u.contains("left_fixture") && u.contains("camera_optical")
    );

    // A dataset: poses with both arms' readings, a detection per ball seen (every fifth pose
    // sees both: its second record is the other arm's, measured at the same readings).
    let mut poses = Vec::new();
    let mut dets = Vec::new();
    let by_arm: Vec<Vec<&Observation>> = (0..2)
        .map(|a| obs.iter().filter(|o| o.arm == a).collect())
        .collect();
    for (i, (r, l)) in by_arm[0].iter().zip(&by_arm[1]).enumerate() {
        // The right arm's pose, the left arm at the left observation's readings (its ball not
        // necessarily in view from the right's head angles: only every fifth pose says it is).
        let id = format!("p{i:03}");
        let mut q_arms = indexmap::IndexMap::new();
        q_arms.insert("right".to_string(), r.q_arm.clone());
        q_arms.insert("left".to_string(), l.q_arm.clone());
        poses.push(PoseRecord {
            id: id.clone(),
            q_arm: Vec::new(),
            q_arms,
            q_head: r.q_head.clone(),
            depth_png: None,
            depth_tiff: None,
        });
        let rec = |fixture: &str, m: nalgebra::Vector3<f64>| DetectionRecord {
            id: id.clone(),
            found: true,
            center_m: Some([m.x, m.y, m.z]),
            covariance_m2: None,
            inliers: None,
            rms_m: None,
            radius_m: None,
            reason: None,
            fixture: Some(fixture.to_string()),
        };
        dets.push(rec("right", r.measured));
        if i % 5 == 0 {
            let seen = rig.measured(&truth, 1, &l.q_arm, &r.q_head).unwrap();
            dets.push(rec("left", seen));
        }
    }
    let n_dets = dets.len();
    let ds_dir = dir.join("ds");
    std::fs::create_dir_all(&ds_dir).unwrap();
    save_dataset(&ds_dir, rig.name(), None, poses);
    handeye::io::write_json(
        &ds_dir.join("detections.json"),
        &DetectionsFile {
            format: handeye::io::dataset::DETECTIONS_FORMAT.into(),
            detector: "test".into(),
            poses: dets,
        },
    )
    .unwrap();
    let loaded = handeye::detect::dataset::load_observations(&b, &ds_dir, false, model).unwrap();
    assert_eq!(loaded.observations.len(), n_dets);
    assert!(loaded
        .observations
        .iter()
        .any(|o| o.arm == 1 && o.id.ends_with(":left")));
    let both = loaded
        .observations
        .iter()
        .filter(|o| o.id.starts_with("p000:"))
        .count();
    assert_eq!(both, 2);

    // Errors.
    let header_only = text.replace("id,fixture,", "id,");
    let bad: String = header_only
        .lines()
        .map(|l| {
            let mut c: Vec<&str> = l.split(',').collect();
            if !l.starts_with("id,") {
                c.remove(1);
            }
            c.join(",")
        })
        .collect::<Vec<_>>()
        .join("\n");
    let bad_csv = dir.join("bad.csv");
    std::fs::write(&bad_csv, bad).unwrap();
    let run = cli(&[
        "calibrate",
        "--robot",
        &robot_path,
        "--data",
        bad_csv.to_str().unwrap(),
        "--mode",
        "full",
    ]);
    assert!(!run.status.success());
    let err = String::from_utf8_lossy(&run.stderr);
    assert!(err.contains("fixture") && err.contains("2 arms"), "{err}");
    let mut ds = Dataset::load(&ds_dir).unwrap();
    ds.index.poses[0].q_arm = ds.index.poses[0].q_arms["right"].clone();
    ds.index.poses[0].q_arms.clear();
    let (_, skipped) = ds.observations(
        &handeye::io::read_json(&ds_dir.join("detections.json")).unwrap(),
        &b,
    );
    assert!(
        skipped
            .iter()
            .any(|s| s.id == "p000" && s.reason.contains("q_arms")),
        "{skipped:?}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// `handeye detect` on a two-armed robot runs the finder once per fixture the model puts in the
/// image, seeded at that fixture's prediction: a depth map with both balls (ray-cast spheres with
/// 0.5 mm noise) gives a record per arm, each at its own ball.
#[test]
fn detect_runs_the_finder_once_per_fixture_in_view() {
    use handeye::depth::DepthMap;
    use handeye::io::PoseRecord;
    let b = load("robonaut_unit_b.json");
    let rig = &b.rig;
    let p = b.params(None).unwrap();
    let st = b.stereo.unwrap();
    let k = st.intrinsics;
    let r = b.fixture_radii[0];
    let mut rng = StdRng::seed_from_u64(17);
    // Both arms' readings at random and the neck aimed between the balls, until both are in view.
    let q0 = vec![0.0; rig.joints(ChainId::Head).len()];
    let (qr, ql, qh, pr, pl) = (0..100_000)
        .find_map(|_| {
            let qr = random_q(&b, ChainId::Arm(0), &mut rng);
            let ql = random_q(&b, ChainId::Arm(1), &mut rng);
            let br = rig.fixture_in_body_of(p, 0, &qr).ok()?;
            let bl = rig.fixture_in_body_of(p, 1, &ql).ok()?;
            if (br - bl).norm() > 0.4 || (br - bl).norm() < 4.0 * r {
                return None;
            }
            let (qh, _) = rig.aim_head(p, &((br + bl) / 2.0), &q0).ok()?;
            let pr = rig.fixture_in_eye_of(p, 0, &qr, &qh).ok()?;
            let pl = rig.fixture_in_eye_of(p, 1, &ql, &qh).ok()?;
            (k.sphere_inside(&pr, r, 20.0) && k.sphere_inside(&pl, r, 20.0))
                .then_some((qr, ql, qh, pr, pl))
        })
        .expect("a pose with both balls in view");
    let mut map = DepthMap::empty(k.width, k.height);
    for v in 0..k.height {
        for u in 0..k.width {
            let d = nalgebra::Vector3::new((u as f64 - k.cx) / k.fx, (v as f64 - k.cy) / k.fy, 1.0);
            let hit = [pr, pl]
                .iter()
                .filter_map(|c| {
                    let (a, bb, cc) = (d.dot(&d), d.dot(c), c.dot(c) - r * r);
                    let disc = bb * bb - a * cc;
                    (disc > 0.0).then(|| (bb - disc.sqrt()) / a)
                })
                .fold(f64::INFINITY, f64::min);
            if hit.is_finite() {
                let z = hit + 0.0005 * rng.random_range(-1.7..1.7);
                map.data[(v * k.width + u) as usize] = z as f32;
            }
        }
    }
    let dir = std::env::temp_dir().join(format!("handeye_detect2_{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(dir.join("depth")).unwrap();
    handeye::io::write_depth(&dir.join("depth/p0.tiff"), &map).unwrap();
    let mut q_arms = indexmap::IndexMap::new();
    q_arms.insert("right".to_string(), qr.clone());
    q_arms.insert("left".to_string(), ql.clone());
    save_dataset(
        &dir,
        rig.name(),
        Some(handeye::io::dataset::CameraRecord::from_stereo(&st)),
        vec![PoseRecord {
            id: "p0".into(),
            q_arm: Vec::new(),
            q_arms,
            q_head: qh.clone(),
            depth_png: None,
            depth_tiff: Some("depth/p0.tiff".into()),
        }],
    );
    let robot_path = format!("{}/robots/robonaut_unit_b.json", env!("CARGO_MANIFEST_DIR"));
    let run = cli(&["detect", "--robot", &robot_path, dir.to_str().unwrap()]);
    assert!(
        run.status.success(),
        "{}",
        String::from_utf8_lossy(&run.stderr)
    );
    let det: handeye::io::DetectionsFile =
        handeye::io::read_json(&dir.join("detections.json")).unwrap();
    let _ = std::fs::remove_dir_all(&dir);
    assert_eq!(det.poses.len(), 2, "{:?}", det.poses);
    for (name, truth) in [("right", pr), ("left", pl)] {
        let d = det
            .poses
            .iter()
            .find(|d| d.fixture.as_deref() == Some(name))
            .unwrap_or_else(|| panic!("no {name} record: {:?}", det.poses));
        assert!(d.found, "{name}: {:?}", d.reason);
        let c = nalgebra::Vector3::from(d.center_m.unwrap());
        assert!(
            (c - truth).norm() < 1e-3,
            "{name}: {:.2} mm off",
            (c - truth).norm() * 1e3
        );
    }
}

/// `handeye fk` on a two-armed robot: `--chain` takes the arm's name, `--fixture` says whose ball
/// `--arm` moves, and leaving it out is an error that says so.
#[test]
fn fk_names_the_arm() {
    let b = load("robonaut_unit_b.json");
    let robot_path = format!("{}/robots/robonaut_unit_b.json", env!("CARGO_MANIFEST_DIR"));
    let q = "-10,80,0,60,0,0,0";
    let out = cli(&[
        "fk",
        "--robot",
        &robot_path,
        "--fixture",
        "left",
        "--arm",
        q,
        "--head",
        "0,0,0",
        "--deg",
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let qa: Vec<f64> = q
        .split(',')
        .map(|s| s.parse::<f64>().unwrap().to_radians())
        .collect();
    let ours = b
        .rig
        .fixture_in_eye_of(b.params(None).unwrap(), 1, &qa, &[0.0; 3])
        .unwrap();
    for k in 0..3 {
        assert!((v["fixture_in_eye_m"][k].as_f64().unwrap() - ours[k]).abs() < 1e-12);
    }
    let out = cli(&[
        "fk",
        "--robot",
        &robot_path,
        "--chain",
        "left",
        "--joints",
        "0,0,0,0,0,0,0",
    ]);
    assert!(out.status.success());
    assert!(String::from_utf8_lossy(&out.stdout).contains("\"chain\": \"left\""));
    let out = cli(&["fk", "--robot", &robot_path, "--arm", q, "--head", "0,0,0"]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("--fixture NAME"));
}

/// The rendered world with two arms: every pose moves both arms within their limits and looks at
/// one arm's ball, the right's on even poses and the left's on odd ones; that ball is in view and
/// rendered where it truly is; the other arm's ball is rendered too (where it is in view, its
/// centre pixel shows it or something in front of it, never the background behind it); the same
/// seed gives the same frames.
#[test]
fn the_two_armed_world_moves_both_arms_and_looks_at_each_in_turn() {
    use handeye::sim::{World, WorldConfig};
    let b = load("robonaut_unit_b.json");
    // The robot knows its kinematics here (model = truth, no unmodeled error), so the ball it
    // looks at is where it believes.
    let truth = b.params(Some("full_ds1")).unwrap().clone();
    let model = truth.clone();
    let world = World::new(&b, WorldConfig::default()).unwrap();
    let k = b.stereo.unwrap().intrinsics;
    let (frames, _) = world
        .generate(&truth, &model, 40, 3, "two arms", true, None)
        .unwrap();
    let (again, _) = world
        .generate(&truth, &model, 40, 3, "two arms", true, None)
        .unwrap();
    // The same seed, the same frames (depth maps compared bit for bit: NaN marks no match).
    for (f, g) in frames.iter().zip(&again) {
        assert_eq!(f.pose, g.pose);
        let bits = |m: &handeye::depth::DepthMap| -> Vec<u32> {
            m.data.iter().map(|z| z.to_bits()).collect()
        };
        assert_eq!(
            bits(f.depth.as_ref().unwrap()),
            bits(g.depth.as_ref().unwrap())
        );
    }
    let depth_at = |map: &handeye::depth::DepthMap, p: &Vector3<f64>| -> f64 {
        let (u, v) = k.project(p).unwrap();
        // The median of the 5 x 5 pixels about the centre (the stereo noise is a few mm).
        let mut z: Vec<f64> = (-2..=2)
            .flat_map(|du| (-2..=2).map(move |dv| (du, dv)))
            .map(|(du, dv)| map.get(u as i64 + du, v as i64 + dv) as f64)
            .filter(|z| z.is_finite())
            .collect();
        z.sort_by(f64::total_cmp);
        z.get(z.len() / 2).copied().unwrap_or(f64::NAN)
    };
    let mut others_seen = 0;
    for (i, f) in frames.iter().enumerate() {
        let p = &f.pose;
        assert_eq!(p.target, i % 2, "pose {i}");
        assert_eq!(p.arms.len(), 2);
        for (a, arm) in p.arms.iter().enumerate() {
            for (q, j) in arm.reading.iter().zip(b.rig.joints(ChainId::Arm(a))) {
                // Readings are the commanded angles plus the joint noise (0.6 deg by default,
                // under 6 standard deviations here).
                assert!(
                    *q >= j.lower - 0.06 && *q <= j.upper + 0.06,
                    "pose {i} arm {a}"
                );
            }
        }
        let map = f.depth.as_ref().unwrap();
        let eye = p.fixture_eye();
        let r = b.fixture_radii[p.target];
        assert!(
            k.sphere_inside(&eye, r, 0.0),
            "pose {i}: the ball looked at is in view"
        );
        let z = depth_at(map, &eye);
        assert!(
            (z - (eye.z - r)).abs() < 0.02,
            "pose {i}: depth {z} at the ball's centre, its near side at {}",
            eye.z - r
        );
        let other = &p.arms[1 - p.target];
        let o = other.fixture_eye;
        if k.sphere_inside(&o, r, 0.0) {
            let z = depth_at(map, &o);
            assert!(
                z < o.z - r + 0.02,
                "pose {i}: depth {z} at the other ball's centre, its near side at {}",
                o.z - r
            );
            others_seen += 1;
        }
    }
    eprintln!("the other arm's ball in view in {others_seen} of 40 poses");
    assert!(
        others_seen > 0,
        "no pose of this seed shows the other arm's ball"
    );
}

/// The two-arm scenario: simultaneous daily calibration of both arms and the neck is no worse on
/// either arm's held-out workspace than the sequential one (the scenario's own `no_worse_than`
/// checks and its baseline), and it knows the shared neck better.
#[test]
fn the_both_arms_scenario_passes_and_knows_the_neck_better() {
    let text = suite("robonaut_both_arms");
    assert_eq!(
        text.matches("no worse than Sequential: left").count(),
        2,
        "{text}"
    );
    // The several-chains table's last column: the neck's free angles' median sd over seeds.
    let neck_sd = |exp: &str| -> f64 {
        let line = text
            .lines()
            .find(|l| l.starts_with(&format!("| {exp} | Daily")) && l.contains("| right |"))
            .unwrap_or_else(|| panic!("no row of {exp}: {text}"));
        let last = line.trim_end_matches('|').rsplit('|').next().unwrap();
        last.split_whitespace().next().unwrap().parse().unwrap()
    };
    let (sim, seq) = (neck_sd("Simultaneous"), neck_sd("Sequential: right"));
    assert!(sim < seq, "neck sd {sim} simultaneous vs {seq} sequential");
    assert!(text.contains("all 1 scenario(s) pass"), "{text}");
}

/// Baxter from its URDF, both arms and the head in the rendered world: full calibration of every
/// chain at once reaches the floor on either arm's held-out poses and is consistent with the truth;
/// the BallFinder is unbiased and at its bound; the baseline holds.
#[test]
fn the_baxter_scenario_passes() {
    let text = suite("baxter_both_arms");
    for arm in ["right", "left"] {
        assert!(
            text.contains(&format!(
                "| theory | Full / Full / held_out_1 / {arm} | held-out whitened error / floor"
            )),
            "{text}"
        );
    }
    assert!(
        text.contains("| theory | Full: calibration | NEES"),
        "{text}"
    );
    assert!(text.contains("all 1 scenario(s) pass"), "{text}");
}

/// The committed robots/baxter.json is what robots/make_baxter.sh's import gives today: each
/// arm's ball and the camera agree to 1e-9 m over 100 configurations.
#[test]
fn the_committed_baxter_file_is_the_urdfs_import() {
    let m = env!("CARGO_MANIFEST_DIR");
    let dir = std::env::temp_dir().join(format!("handeye-baxter-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let fresh_path = dir.join("baxter.json");
    let urdf = format!("{m}/fixtures/urdf/baxter.urdf");
    let out = cli(&[
        "import-urdf",
        &urdf,
        "--base",
        "base",
        "--arms",
        "right=right_hand_link,left=left_hand_link",
        "--head-base",
        "base",
        "--head-tip",
        "head",
        "--camera-link",
        "head_camera_link",
        "--fixture",
        "0,0,0.1",
        "--radius",
        "0.04",
        "--name",
        "baxter",
        "--out",
        fresh_path.to_str().unwrap(),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let fresh = Robot::load(&fresh_path).unwrap();
    std::fs::remove_dir_all(&dir).ok();
    let committed = load("baxter.json");
    assert!(committed.stereo.is_some());
    let (pf, pc) = (fresh.params(None).unwrap(), committed.params(None).unwrap());
    let mut rng = StdRng::seed_from_u64(5);
    let mut worst: f64 = 0.0;
    for _ in 0..100 {
        let qh = random_q(&committed, ChainId::Head, &mut rng);
        let cam = |r: &Robot, p: &Params| r.rig.camera_pose(p, &qh).unwrap().pos;
        worst = worst.max((cam(&fresh, pf) - cam(&committed, pc)).norm());
        for arm in 0..2 {
            let qa = random_q(&committed, ChainId::Arm(arm), &mut rng);
            let ball = |r: &Robot, p: &Params| r.rig.fixture_in_body_of(p, arm, &qa).unwrap();
            worst = worst.max((ball(&fresh, pf) - ball(&committed, pc)).norm());
        }
    }
    assert!(worst < 1e-9, "worst {worst:e} m");
}

/// A two-arm scenario's bad arm names and comparisons are errors naming the field.
#[test]
fn bad_two_arm_scenarios_are_errors_naming_the_field() {
    use handeye::scenario::{Scenario, ScenarioFile};
    let path = std::path::PathBuf::from(format!(
        "{}/scenarios/studies/robonaut_both_arms.json",
        env!("CARGO_MANIFEST_DIR")
    ));
    let good: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
    type Edit = Box<dyn Fn(&mut serde_json::Value)>;
    let cases: Vec<(&str, &str, Edit)> = vec![
        (
            "experiments[0].rows[0].arm",
            "not an arm",
            Box::new(|v| v["experiments"][0]["rows"][0]["arm"] = "middle".into()),
        ),
        (
            "experiments[1].calibrate.arms",
            "not an arm",
            Box::new(|v| v["experiments"][1]["calibrate"]["arms"] = serde_json::json!(["head"])),
        ),
        (
            "experiments[0].rows[4].compare_with",
            "no experiment `Sequential`",
            Box::new(|v| v["experiments"][0]["rows"][4]["compare_with"] = "Sequential".into()),
        ),
        (
            "experiments[0].rows[4].compare_with",
            "missing",
            Box::new(|v| {
                v["experiments"][0]["rows"][4]
                    .as_object_mut()
                    .unwrap()
                    .remove("compare_with");
            }),
        ),
        (
            "experiments[0].rows[4].compare_with",
            "only `no_worse_than`",
            Box::new(|v| v["experiments"][0]["rows"][4]["expect"] = serde_json::json!([])),
        ),
    ];
    for (field, what, edit) in cases {
        let mut v = good.clone();
        edit(&mut v);
        let file: ScenarioFile = serde_json::from_value(v).unwrap();
        let e = Scenario::resolve(file, &path).err().unwrap().to_string();
        assert!(e.contains(field) && e.contains(what), "{field}: {e}");
    }
}
