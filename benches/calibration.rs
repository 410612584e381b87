//! Calibration speed: Robonaut full and daily (67 poses), a Panda-sized problem (29 free parameters,
//! 100 poses, 0.1 mm noise: the size on which Ceres 2.1's LM with dense QR is quoted at 8.9 ms and
//! SciPy's least_squares at 95-119 ms), the paper's Nelder-Mead, and how
//! the solve grows with the number of poses.
//!
//! Run: `cargo bench --bench calibration`.

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion};
use handeye::calib::{calibrate, CalibOptions, Extras, Mode, Selection, SolverKind, Start};
use handeye::sim::truth::{perturb_slots, PerturbScope, Perturbation};
use std::hint::black_box;

mod common;
use common::{observations, robot};

fn mode(m: Mode) -> CalibOptions {
    CalibOptions {
        selection: Selection::Mode {
            mode: m,
            extras: Extras::default(),
        },
        ..Default::default()
    }
}

/// The 29 identifiable parameters of the Panda with a fixed camera: every DH parameter but alpha7
/// and a7 (which act as combinations of d6, theta6 and d7 for a ball on the last axis), the ball's x
/// and y, and the camera's y and roll (the rest of the camera pose acts as the base DH parameters).
const PANDA_FREE: [&str; 29] = [
    "arm.theta1",
    "arm.d1",
    "arm.alpha1",
    "arm.a1",
    "arm.theta2",
    "arm.d2",
    "arm.alpha2",
    "arm.a2",
    "arm.theta3",
    "arm.d3",
    "arm.alpha3",
    "arm.a3",
    "arm.theta4",
    "arm.d4",
    "arm.alpha4",
    "arm.a4",
    "arm.theta5",
    "arm.d5",
    "arm.alpha5",
    "arm.a5",
    "arm.theta6",
    "arm.d6",
    "arm.alpha6",
    "arm.a6",
    "arm.theta7",
    "arm.d7",
    "fixture.x",
    "fixture.y",
    "head_mount.roll",
];

fn bench(c: &mut Criterion) {
    let robonaut = robot("robots/robonaut_unit_a.json");
    let t2 = robonaut.params(Some("as_designed")).unwrap().clone();
    let t3 = robonaut.params(Some("full_ds1")).unwrap().clone();
    let t4 = robonaut.params(Some("daily_ds2")).unwrap().clone();
    let ds1 = observations(&robonaut, &t2, &t3, 67, 0.0005);
    let ds2 = observations(&robonaut, &t3, &t4, 67, 0.0005);
    let full = mode(Mode::Full);
    let daily = mode(Mode::Daily);
    let cal = calibrate(&robonaut, Start::new(&t2, "t2"), &ds1, &full).unwrap();
    eprintln!(
        "robonaut full: {} free, {} iterations, {:.2} -> {:.2} mm",
        cal.free.len(),
        cal.iterations,
        cal.train.before.mean * 1e3,
        cal.train.after.mean * 1e3
    );
    let mut g = c.benchmark_group("calibrate");
    g.bench_function("robonaut full (19 free, 67 poses, LM)", |b| {
        b.iter(|| calibrate(&robonaut, Start::new(&t2, "t2"), black_box(&ds1), &full).unwrap())
    });
    g.bench_function("robonaut daily (10 free, 67 poses, LM)", |b| {
        b.iter(|| calibrate(&robonaut, Start::new(&t3, "t3"), black_box(&ds2), &daily).unwrap())
    });

    // Panda: 29 free parameters, 100 poses, 0.1 mm noise.
    let panda = robot("fixtures/panda_mdh.json");
    let nominal = panda.params(None).unwrap().clone();
    let slots: Vec<usize> = PANDA_FREE
        .iter()
        .map(|n| panda.rig.param_index(n).unwrap())
        .collect();
    let pert = Perturbation {
        length_sigma: 0.002,
        angle_sigma: 0.2f64.to_radians(),
        scope: PerturbScope::AllDh,
    };
    let truth = perturb_slots(&panda, &nominal, &slots, &pert, 3, "truth");
    let pobs = observations(&panda, &nominal, &truth, 100, 0.0001);
    let popts = CalibOptions {
        selection: Selection::Names {
            names: PANDA_FREE.iter().map(|s| s.to_string()).collect(),
            extras: Default::default(),
        },
        ..Default::default()
    };
    let pc = calibrate(&panda, Start::new(&nominal, "nominal"), &pobs, &popts).unwrap();
    eprintln!(
        "panda: {} free ({} fixed), {} iterations, RMS {:.2} -> {:.3} mm",
        pc.free.len(),
        pc.fixed_unidentifiable.len(),
        pc.iterations,
        pc.train.before.rms * 1e3,
        pc.train.after.rms * 1e3
    );
    g.bench_function("panda (29 free, 100 poses, LM)", |b| {
        b.iter(|| {
            calibrate(
                &panda,
                Start::new(&nominal, "nominal"),
                black_box(&pobs),
                &popts,
            )
            .unwrap()
        })
    });
    g.finish();

    let mut g = c.benchmark_group("nelder-mead");
    g.sample_size(10);
    let mut nm = full.clone();
    nm.solver.solver = SolverKind::NelderMead;
    let r = calibrate(&robonaut, Start::new(&t2, "t2"), &ds1, &nm).unwrap();
    eprintln!(
        "robonaut full, Nelder-Mead: {} iterations, {} evaluations, {:.2} -> {:.2} mm",
        r.iterations,
        r.evaluations,
        r.train.before.mean * 1e3,
        r.train.after.mean * 1e3
    );
    g.bench_function("robonaut full (19 free, 67 poses, paper objective)", |b| {
        b.iter(|| calibrate(&robonaut, Start::new(&t2, "t2"), black_box(&ds1), &nm).unwrap())
    });
    g.finish();

    let mut g = c.benchmark_group("scaling (robonaut full, LM)");
    g.sample_size(10);
    let many = observations(&robonaut, &t2, &t3, 10_000, 0.0005);
    for n in [10usize, 100, 1_000, 10_000] {
        let obs = &many[..n];
        g.bench_with_input(BenchmarkId::from_parameter(n), &n, |b, _| {
            b.iter(|| calibrate(&robonaut, Start::new(&t2, "t2"), black_box(obs), &full).unwrap())
        });
    }
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
