//! Several chains at once: Robonaut Unit B's two arms and the neck, full calibration of every
//! chain with both fixture points and the camera frame (the free set printed below) from 300 poses (150 per arm), with LM. One solve with the
//! finder's covariances, and the whole `calibrate` (the model-error estimate refits a few times).
//!
//! Run: `cargo bench --bench multi_chain`. The target: at most 10 ms.

use criterion::{criterion_group, criterion_main, Criterion};
use handeye::calib::{calibrate, CalibOptions, Extras, FreeSet, Mode, Selection, Start, Weighting};
use handeye::sim::truth::{perturb_slots, PerturbScope, Perturbation};
use std::hint::black_box;

mod common;
use common::{observations_per_arm, robot};

fn bench(c: &mut Criterion) {
    let b = robot("robots/robonaut_unit_b.json");
    let model = b.params(None).unwrap().clone();
    // Every chain's full set, both fixture points and the camera frame: 44 variables, of which
    // the camera frame's roll and yaw (its pitch is 90 deg, a gimbal lock) and the camera's z
    // (along the last neck axis, as head.d3) cannot be told apart from the neck's: the calibration
    // fixes them and reports so.
    let extras = Extras {
        fixture: true,
        camera_mount: true,
        ..Default::default()
    };
    let free = FreeSet::for_mode(&b, &model, Mode::Full, &extras).unwrap();
    let slots: Vec<usize> = free
        .params
        .iter()
        .flat_map(|p| std::iter::once(p.root).chain(p.followers.iter().map(|f| f.0)))
        .collect();
    let truth = perturb_slots(
        &b,
        &model,
        &slots,
        &Perturbation {
            length_sigma: 0.003,
            angle_sigma: 0.3f64.to_radians(),
            scope: PerturbScope::AllDh,
        },
        7,
        "truth",
    );
    let obs = observations_per_arm(&b, &model, &truth, 150, 0.0005);
    eprintln!(
        "Unit B full + both fixtures: {} free parameters, {} poses",
        free.len(),
        obs.len()
    );
    let one = CalibOptions {
        selection: Selection::Mode {
            mode: Mode::Full,
            extras: extras.clone(),
        },
        weighting: Weighting::Covariance {
            fallback_sigma: 0.002,
        },
        outlier_k: None,
        ..Default::default()
    };
    let cal = calibrate(&b, Start::new(&model, "as_designed"), &obs, &one).unwrap();
    assert!(cal.converged, "{:?}", cal.termination);
    eprintln!(
        "solved for {} ({} fixed as unidentifiable: {})",
        cal.free.len(),
        cal.fixed_unidentifiable.len(),
        cal.fixed_unidentifiable.join(", ")
    );
    let mut g = c.benchmark_group("multi_chain");
    g.sample_size(30);
    g.bench_function("unit_b_full_300_poses_lm_one_solve", |bch| {
        bch.iter(|| {
            black_box(calibrate(&b, Start::new(&model, "as_designed"), &obs, &one).unwrap())
        })
    });
    let pipeline = CalibOptions {
        selection: one.selection.clone(),
        ..Default::default()
    };
    g.bench_function("unit_b_full_300_poses_calibrate", |bch| {
        bch.iter(|| {
            black_box(calibrate(&b, Start::new(&model, "as_designed"), &obs, &pipeline).unwrap())
        })
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
