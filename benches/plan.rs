//! Planning speed: 20 poses from 4,000 candidates (D-optimal), for Robonaut's full calibration
//! (19 free) and the JPL arm's (11 free, the camera mount included), one thread: scored under the
//! default family of 7 measurement models (robust) and under the assumed model alone.
//!
//! Run: `cargo bench --bench plan`.

use criterion::{criterion_group, criterion_main, Criterion as Bench};
use handeye::calib::{Extras, Mode, Selection};
use handeye::plan::{plan, sample_candidates, Criterion, MeasurementModel, PlanOptions};
use handeye::robot::Robot;
use handeye::sim::poses::PoseOptions;
use std::hint::black_box;

fn bench(c: &mut Bench) {
    let mut g = c.benchmark_group("plan");
    g.sample_size(10);
    for (file, set, camera_mount) in [
        ("robots/robonaut_unit_a.json", "as_designed", false),
        ("robots/jpl_modular_5dof.json", "nominal", true),
    ] {
        let robot = Robot::load(format!("{}/{file}", env!("CARGO_MANIFEST_DIR"))).unwrap();
        let start = robot.params(Some(set)).unwrap().clone();
        let (cands, _) =
            sample_candidates(&robot, &start, 4000, 1, &PoseOptions::default(), false).unwrap();
        for (label, robust_factor) in [("robust", 3.0), ("assumed model alone", 1.0)] {
            let opts = PlanOptions {
                selection: Selection::Mode {
                    mode: Mode::Full,
                    extras: Extras {
                        camera_mount,
                        ..Default::default()
                    },
                },
                poses: 20,
                criterion: Criterion::D,
                measurement: MeasurementModel {
                    robust_factor,
                    ..Default::default()
                },
                seed: 1,
                prior: None,
            };
            g.bench_function(format!("{} 20 of 4000, {label}", robot.rig.name()), |b| {
                b.iter(|| black_box(plan(&robot, &start, &cands, &opts).unwrap()))
            });
        }
    }
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
