//! The world: rendering a 640x480 depth map by ray casting, the stereo corruption, a whole frame
//! (scene update + render + corruption), and pose generation (poses/s).
//!
//! Run: `cargo bench --bench world`.

use criterion::{criterion_group, criterion_main, Criterion};
use handeye::depth::DepthMap;
use handeye::robot::Robot;
use handeye::sim::render::{render, render_into};
use handeye::sim::scene::{BoxSpec, Scene};
use handeye::sim::stereo::{corrupt_into, Scratch};
use handeye::sim::{World, WorldConfig};
use std::hint::black_box;

fn bench(c: &mut Criterion) {
    let robot = Robot::load(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/robots/robonaut_unit_a.json"
    ))
    .unwrap();
    let truth = robot.params(Some("full_ds1")).unwrap().clone();
    let model = robot.params(Some("as_designed")).unwrap().clone();
    let mut cfg = WorldConfig::default();
    cfg.scene.floor_z_m = Some(-1.0);
    cfg.scene.body = Some(BoxSpec {
        center_m: [-0.05, 0.0, -0.15],
        half_extents_m: [0.12, 0.2, 0.25],
    });
    let world = World::new(&robot, cfg.clone()).unwrap();
    let (frames, rej) = world
        .generate(&truth, &model, 67, 1, "bench", false, None)
        .unwrap();
    let attempts: usize = frames.iter().map(|f| f.pose.attempts).sum();
    eprintln!("67 poses: {attempts} candidates; rejected: {rej}");
    let pose = &frames[3].pose;
    let mut scene = Scene::new(&robot, &truth, &cfg.scene).unwrap();
    scene
        .update(
            &robot,
            &truth,
            pose.physical_arm(),
            &pose.physical_head,
            &pose.grasp_offset(),
        )
        .unwrap();
    let stereo = robot.stereo.unwrap();
    let cam = robot.rig.camera_pose(&truth, &pose.physical_head).unwrap();
    let ideal = render(&scene, &cam, &stereo.intrinsics, 10.0);
    let mut g = c.benchmark_group("world 640x480");
    let mut rbuf = ideal.clone();
    g.bench_function("render (ray casting)", |b| {
        b.iter(|| render_into(black_box(&scene), &cam, &stereo.intrinsics, 10.0, &mut rbuf))
    });
    let mut scratch = Scratch::default();
    let mut buf = ideal.clone();
    let mut out = DepthMap::empty(1, 1);
    g.bench_function("stereo corruption", |b| {
        b.iter(|| {
            corrupt_into(
                black_box(&ideal),
                &stereo,
                &cfg.stereo,
                &Default::default(),
                1,
                2,
                &mut scratch,
                &mut out,
            )
        })
    });
    // A dataset's frames differ (arm near or far, ball large or small): the frame benchmark cycles
    // through 20 accepted poses, so its time is the per-frame cost of a dataset.
    let mut next = 0usize;
    g.bench_function(
        "frame, 20 poses in turn (scene update + render + corruption)",
        |b| {
            b.iter(|| {
                let p = &frames[next % 20].pose;
                next += 1;
                scene
                    .update(
                        &robot,
                        &truth,
                        p.physical_arm(),
                        &p.physical_head,
                        &p.grasp_offset(),
                    )
                    .unwrap();
                let cam = robot.rig.camera_pose(&truth, &p.physical_head).unwrap();
                render_into(&scene, &cam, &stereo.intrinsics, 10.0, &mut buf);
                corrupt_into(
                    &buf,
                    &stereo,
                    &cfg.stereo,
                    &Default::default(),
                    1,
                    2,
                    &mut scratch,
                    &mut out,
                )
            })
        },
    );
    g.sample_size(10);
    g.bench_function(
        "dataset: 20 poses with depth maps (per frame: divide by 20)",
        |b| {
            b.iter(|| {
                world
                    .generate(&truth, &model, 20, 1, "bench", true, None)
                    .unwrap()
            })
        },
    );
    g.bench_function(
        "67 poses, no rendering (pose search with collision and occlusion checks)",
        |b| {
            b.iter(|| {
                world
                    .generate(&truth, &model, 67, 1, "bench", false, None)
                    .unwrap()
            })
        },
    );
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
