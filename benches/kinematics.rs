//! Forward kinematics and the fixture prediction with its full Jacobian, per pose.
//!
//! Run: `cargo bench --bench kinematics`.

use criterion::{criterion_group, criterion_main, Criterion};
use handeye::robot::Robot;
use std::hint::black_box;

fn bench(c: &mut Criterion) {
    let robot = Robot::load(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/robots/robonaut_unit_a.json"
    ))
    .expect("bundled robot");
    let rig = &robot.rig;
    let p = robot.params(Some("full_ds1")).unwrap().clone();
    let qa = [-0.5, 1.4, 0.2, -1.0, 0.3, 0.1, -0.2];
    let qh = [0.1, 0.2, 0.0];
    let mut jac = rig.jacobian_buffer();
    let mut g = c.benchmark_group("robonaut");
    g.bench_function("fixture_in_eye", |b| {
        b.iter(|| {
            rig.fixture_in_eye(black_box(&p), black_box(&qa), black_box(&qh))
                .unwrap()
        })
    });
    g.bench_function(
        format!(
            "fixture_in_eye_jacobian ({} params + 10 joints)",
            rig.n_params()
        ),
        |b| {
            b.iter(|| {
                rig.fixture_in_eye_jacobian(black_box(&p), black_box(&qa), black_box(&qh), &mut jac)
                    .unwrap()
            })
        },
    );
    // The path a calibration takes: parameters and pose prepared once, evaluated many times.
    let prep = rig.prepare(&p).unwrap();
    let pose = rig.prepare_pose(&qa, &qh).unwrap();
    g.bench_function("prepared fixture_in_eye_at", |b| {
        b.iter(|| prep.fixture_in_eye_at(black_box(&pose)))
    });
    g.bench_function(
        format!(
            "prepared fixture_in_eye_jacobian_at ({} params + 10 joints)",
            rig.n_params()
        ),
        |b| b.iter(|| prep.fixture_in_eye_jacobian_at(black_box(&pose), &mut jac)),
    );
    g.bench_function("prepare (per parameter vector)", |b| {
        b.iter(|| rig.prepare(black_box(&p)).unwrap())
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
