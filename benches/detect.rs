//! The BallFinder on 640x480 frames, both presets: Robonaut frames as the world renders them (the
//! ball at 0.6-0.9 m, the arm, hand, chest and floor in view, a distractor ball beside the fixture,
//! the seed 15 cm off), and the hardest case for time, a 5 cm ball filling the view at 0.5 m.
//!
//! Run: `cargo bench --bench detect`.

use criterion::{criterion_group, criterion_main, Criterion};
use handeye::detect::{find_ball, FinderConfig, Preset};
use handeye::robot::Robot;
use handeye::sim::render::render;
use handeye::sim::scene::{BoxSpec, ClutterItem, Scene, SceneConfig};
use handeye::sim::stereo::{corrupt, StereoNoise};
use handeye::sim::{Distractor, World, WorldConfig};
use nalgebra::Vector3;
use std::hint::black_box;

fn config(preset: Preset, noise: &StereoNoise, fb: f64) -> FinderConfig {
    let s = (noise.disparity_sigma_px.powi(2) + noise.quantization_px.powi(2) / 12.0).sqrt();
    FinderConfig {
        preset,
        noise_correlation_px: noise.window_px as f64,
        sigma_z_at_1m_m: s / fb,
        ..FinderConfig::default()
    }
}

fn bench(c: &mut Criterion) {
    let root = env!("CARGO_MANIFEST_DIR");
    let robot = Robot::load(format!("{root}/robots/robonaut_unit_a.json")).unwrap();
    let truth = robot.params(Some("full_ds1")).unwrap().clone();
    let mut cfg = WorldConfig::default();
    cfg.scene.floor_z_m = Some(-1.0);
    cfg.scene.body = Some(BoxSpec {
        center_m: [-0.05, 0.0, -0.15],
        half_extents_m: [0.12, 0.2, 0.25],
    });
    cfg.distractor = Some(Distractor {
        radius_m: 0.025,
        min_distance_m: 0.12,
        max_distance_m: 0.2,
    });
    let world = World::new(&robot, cfg).unwrap();
    let (frames, _) = world
        .generate(&truth, &truth, 8, 3, "bench", true, None)
        .unwrap();
    let st = robot.stereo.unwrap();
    let fb = st.intrinsics.fx * st.baseline;
    let r = robot.fixture_radius();
    let seeds: Vec<Vector3<f64>> = frames
        .iter()
        .map(|f| f.pose.fixture_eye() + Vector3::new(0.09, -0.08, 0.09))
        .collect();
    let mut g = c.benchmark_group("find_ball");
    for preset in [Preset::Default, Preset::Paper] {
        let fc = config(preset, &world.cfg.stereo, fb);
        if preset == Preset::Paper {
            g.sample_size(10);
        }
        g.bench_function(
            format!("robonaut_8_frames_{preset:?}").to_lowercase(),
            |b| {
                b.iter(|| {
                    for (f, s) in frames.iter().zip(&seeds) {
                        let d = find_ball(f.depth.as_ref().unwrap(), &st.intrinsics, r, s, &fc)
                            .unwrap();
                        black_box(d);
                    }
                })
            },
        );
    }

    // A 5 cm ball at 0.5 m in front of the JPL arm's fixed camera: 4,400 ball pixels.
    let jpl = Robot::load(format!("{root}/robots/jpl_modular_5dof.json")).unwrap();
    let jt = jpl.params(None).unwrap().clone();
    let cam = jpl.rig.camera_pose(&jt, &[]).unwrap();
    let c_cam = Vector3::new(0.03, -0.02, 0.5);
    let cw = cam.transform_point(&c_cam);
    let sc = SceneConfig {
        floor_z_m: Some(-1.5),
        clutter: vec![ClutterItem::Ball {
            center_m: [cw.x, cw.y, cw.z],
            radius_m: 0.05,
        }],
        ..SceneConfig::default()
    };
    let mut scene = Scene::new(&jpl, &jt, &sc).unwrap();
    scene
        .update(
            &jpl,
            &jt,
            &[std::f64::consts::PI, 0.0, 0.0, 0.0, 0.0],
            &[],
            &Vector3::zeros(),
        )
        .unwrap();
    let jst = jpl.stereo.unwrap();
    let noise = StereoNoise::default();
    let map = corrupt(
        &render(&scene, &cam, &jst.intrinsics, 10.0),
        &jst,
        &noise,
        &Default::default(),
        1,
        1,
    );
    let seed = c_cam + Vector3::new(0.08, -0.05, 0.1);
    for preset in [Preset::Default, Preset::Paper] {
        let fc = config(preset, &noise, jst.intrinsics.fx * jst.baseline);
        g.bench_function(format!("jpl_5cm_at_0.5m_{preset:?}").to_lowercase(), |b| {
            b.iter(|| black_box(find_ball(&map, &jst.intrinsics, 0.05, &seed, &fc).unwrap()))
        });
    }
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
