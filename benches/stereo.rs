//! The rendered stereo head: semi-global block matching on a crop of Table 1's size, one camera's
//! image of it, and a whole frame (both images, matching, depth), on Robonaut's head in Table 1's
//! world at a typical pose.
//!
//! Run: `RAYON_NUM_THREADS=1 cargo bench --bench stereo` (one core's figures).

use criterion::{criterion_group, criterion_main, Criterion};
use handeye::robot::Robot;
use handeye::sim::matcher::{match_frame, right_camera, roi, MatcherConfig};
use handeye::sim::photo::shoot;
use handeye::sim::scene::{BoxSpec, Scene, Texture};
use handeye::sim::WorldConfig;
use handeye::stereo::{sgbm, SgbmParams};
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
    cfg.scene.link_radius_m = 0.05;
    cfg.scene.body = Some(BoxSpec {
        center_m: [-0.05, 0.0, -0.15],
        half_extents_m: [0.12, 0.2, 0.25],
    });
    let t = &mut cfg.scene.texture;
    (t.links, t.hand, t.fixture_parts, t.body) =
        (Texture::Weak, Texture::Weak, Texture::Weak, Texture::Weak);
    let world = handeye::sim::World::new(&robot, cfg.clone()).unwrap();
    let (frames, _) = world
        .generate(&truth, &model, 8, 1, "bench", false, None)
        .unwrap();
    let stereo = robot.stereo.unwrap();
    let mut mcfg = MatcherConfig::default();
    if std::env::var("NO_EDGES").is_ok() {
        mcfg.imaging.edge_samples = 1;
    }
    // The pose whose crop is the median of the eight.
    let mut by_size: Vec<_> = frames
        .iter()
        .map(|f| {
            let seeds = world.predicted_balls(&model, &f.pose);
            (roi(&stereo, &seeds, &mcfg).unwrap(), f.pose.clone())
        })
        .collect();
    by_size.sort_by_key(|(r, _)| r.crop.width * r.crop.height);
    let (r, pose) = by_size[4].clone();
    eprintln!(
        "crop {}x{} at {:.2} m, disparities {}..{}",
        r.crop.width,
        r.crop.height,
        pose.fixture_eye().z,
        r.min_disparity,
        r.min_disparity + r.num_disparities
    );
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
    let cam = robot.rig.camera_pose(&truth, &pose.physical_head).unwrap();
    let right = right_camera(&cam, &stereo, 1.0, 0.0);
    let k = stereo.intrinsics;
    let m = match_frame(&scene, &cam, &right, &stereo, r, &mcfg, (1, 1), true).unwrap();
    let (ls, rs) = m.shots.unwrap();
    let params = SgbmParams {
        min_disparity: r.min_disparity,
        num_disparities: r.num_disparities,
        ..SgbmParams::default()
    };
    let mut g = c.benchmark_group("rendered stereo head");
    g.sample_size(20);
    g.bench_function("sgbm on the crop", |b| {
        b.iter(|| sgbm(black_box(&ls.image), &rs.image, &params).unwrap())
    });
    g.bench_function("one camera's image of the crop", |b| {
        b.iter(|| {
            shoot(
                black_box(&scene),
                &cam,
                &k,
                r.crop,
                &mcfg.imaging,
                100.0,
                (1, 1, 0),
            )
        })
    });
    g.bench_function("whole frame (both images, matching, depth)", |b| {
        b.iter(|| {
            match_frame(
                black_box(&scene),
                &cam,
                &right,
                &stereo,
                r,
                &mcfg,
                (1, 1),
                false,
            )
            .unwrap()
        })
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
