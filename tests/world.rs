//! The synthetic world against analytic truth: rendered depth of a ball and a plane, stereo noise
//! statistics, the occlusion shadow's side, active vision, determinism across thread counts, bad
//! configuration, and the paper check.

use handeye::robot::{Frame, Params, Robot};
use handeye::scenario::{model_mismatch, Scenario};
use handeye::sim::render::{render, TrueDepth};
use handeye::sim::scene::{ClutterItem, Scene, SceneConfig};
use handeye::sim::stereo::{corrupt, StereoCalibrationError, StereoNoise};
use handeye::sim::{World, WorldConfig};
use nalgebra::Vector3;

fn root(p: &str) -> String {
    format!("{}/{p}", env!("CARGO_MANIFEST_DIR"))
}

fn jpl() -> Robot {
    Robot::load(root("robots/jpl_modular_5dof.json")).unwrap()
}

/// The JPL arm turned to point backwards: only its base stays in the fixed camera's view (see
/// [`arm_mask`]).
const ARM_AWAY: [f64; 5] = [std::f64::consts::PI, 0.0, 0.0, 0.0, 0.0];

/// The pixels the arm itself covers at `ARM_AWAY` (rendered alone).
fn arm_mask(robot: &Robot, truth: &Params) -> Vec<bool> {
    let (scene, cam) = scene_with(robot, truth, &SceneConfig::default());
    let k = robot.stereo.unwrap().intrinsics;
    let d = render(&scene, &cam, &k, 10.0);
    let mask: Vec<bool> = d.z.iter().map(|z| z.is_finite()).collect();
    let n = mask.iter().filter(|m| **m).count();
    assert!(n < 5000, "the arm covers {n} pixels");
    mask
}

fn scene_with(robot: &Robot, truth: &Params, cfg: &SceneConfig) -> (Scene, Frame) {
    let mut scene = Scene::new(robot, truth, cfg).unwrap();
    scene
        .update(robot, truth, &ARM_AWAY, &[], &Vector3::zeros())
        .unwrap();
    let cam = robot.rig.camera_pose(truth, &[]).unwrap();
    (scene, cam)
}

fn ray_dir(robot: &Robot, cam: &Frame, u: f64, v: f64) -> Vector3<f64> {
    cam.rot * robot.stereo.unwrap().intrinsics.ray(u, v)
}

#[test]
fn a_ball_on_the_optical_axis_renders_its_exact_depth() {
    let robot = jpl();
    let truth = robot.params(None).unwrap().clone();
    let cam = robot.rig.camera_pose(&truth, &[]).unwrap();
    let (dist, r) = (0.8, 0.05);
    let centre = cam.transform_point(&Vector3::new(0.0, 0.0, dist));
    let cfg = SceneConfig {
        clutter: vec![ClutterItem::Ball {
            center_m: [centre.x, centre.y, centre.z],
            radius_m: r,
        }],
        ..SceneConfig::default()
    };
    let (scene, cam) = scene_with(&robot, &truth, &cfg);
    let k = robot.stereo.unwrap().intrinsics;
    let depth = render(&scene, &cam, &k, 10.0);
    // Pixel (320, 240) is half a pixel off the principal point (319.5, 239.5) in each direction:
    // intersect its ray (direction (x', y', 1), t = z-depth) with the sphere by hand.
    let (u, v) = (320usize, 240usize);
    let d = k.ray(u as f64, v as f64);
    let c = Vector3::new(0.0, 0.0, dist);
    let (a, b, cc) = (d.dot(&d), -2.0 * d.dot(&c), c.dot(&c) - r * r);
    let t = (-b - (b * b - 4.0 * a * cc).sqrt()) / (2.0 * a);
    let got = depth.z[v * k.width as usize + u] as f64;
    assert!((got - t).abs() < 1e-6, "{got} vs {t}");
    // About D - r: the half-pixel offset rho = D 0.5 sqrt(2) / f moves it by rho^2 / 2r = 1.8e-5 m.
    assert!((got - (dist - r)).abs() < 3e-5, "about D - r: {got}");
    // And at the centre pixel the surface faces the camera.
    assert!(depth.cos_incidence[v * k.width as usize + u] > 0.999);
}

#[test]
fn a_plane_renders_its_exact_depth_everywhere() {
    let robot = jpl();
    let truth = robot.params(None).unwrap().clone();
    let floor = -0.6;
    let cfg = SceneConfig {
        floor_z_m: Some(floor),
        ..SceneConfig::default()
    };
    let (scene, cam) = scene_with(&robot, &truth, &cfg);
    let k = robot.stereo.unwrap().intrinsics;
    let depth = render(&scene, &cam, &k, 10.0);
    let mask = arm_mask(&robot, &truth);
    let mut checked = 0;
    for v in 0..k.height as usize {
        for u in 0..k.width as usize {
            let d = ray_dir(&robot, &cam, u as f64, v as f64);
            let want = if d.z < 0.0 {
                (floor - cam.pos.z) / d.z
            } else {
                f64::INFINITY
            };
            let got = depth.z[v * k.width as usize + u] as f64;
            if mask[v * k.width as usize + u] {
                // The arm's base stands on the floor, in front of it.
                assert!(
                    got <= want + 1e-9,
                    "({u}, {v}): the arm at {got} behind the floor at {want}"
                );
                continue;
            }
            if want < 10.0 {
                assert!(
                    (got - want).abs() <= 1e-6 * want,
                    "({u}, {v}): {got} vs {want}"
                );
                checked += 1;
            } else {
                assert!(got.is_nan(), "({u}, {v}) sees nothing but rendered {got}");
            }
        }
    }
    assert!(checked > 100_000, "{checked}");
}

/// The floor seen by the JPL camera, rendered ideally.
fn floor_frame() -> (Robot, TrueDepth) {
    let robot = jpl();
    let truth = robot.params(None).unwrap().clone();
    let cfg = SceneConfig {
        floor_z_m: Some(-0.6),
        ..SceneConfig::default()
    };
    let (scene, cam) = scene_with(&robot, &truth, &cfg);
    let k = robot.stereo.unwrap().intrinsics;
    let depth = render(&scene, &cam, &k, 10.0);
    (robot, depth)
}

#[test]
fn depth_noise_grows_as_z_squared_and_is_correlated_over_the_window() {
    let (robot, ideal) = floor_frame();
    let stereo = robot.stereo.unwrap();
    let fb = stereo.intrinsics.fx * stereo.baseline;
    for (sigma_d, window) in [(0.1, 9usize), (0.25, 5)] {
        let noise = StereoNoise {
            disparity_sigma_px: sigma_d,
            window_px: window,
            occlusion: false,
            ..StereoNoise::ideal()
        };
        let meas = corrupt(
            &ideal,
            &stereo,
            &noise,
            &StereoCalibrationError::default(),
            7,
            1,
        );
        // Per pixel, the depth error in disparity units: (z_meas - z) f B / z^2 ~ N(0, sigma_d).
        let w = ideal.width as usize;
        let e: Vec<f64> = ideal
            .z
            .iter()
            .zip(&meas.data)
            .map(|(&z, &m)| {
                if z.is_finite() && m.is_finite() {
                    (m as f64 - z as f64) * fb / (z as f64 * m as f64)
                } else {
                    f64::NAN
                }
            })
            .collect();
        let vals: Vec<f64> = e.iter().copied().filter(|x| x.is_finite()).collect();
        let n = vals.len() as f64;
        let mean = vals.iter().sum::<f64>() / n;
        let sd = (vals.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n).sqrt();
        assert!(vals.len() > 100_000);
        assert!(
            (sd / sigma_d - 1.0).abs() < 0.05,
            "sigma {sigma_d}: measured {sd:.4} (ratio {:.3})",
            sd / sigma_d
        );
        // The depth-space statement: sigma_z = z^2 sigma_d / (f B) within 5 % in every depth band.
        for (lo, hi) in [(1.1, 1.4), (1.4, 1.8), (1.8, 2.6)] {
            let mut dz = Vec::new();
            let mut pred = Vec::new();
            for (&z, &m) in ideal.z.iter().zip(&meas.data) {
                if z.is_finite() && m.is_finite() && (z as f64) >= lo && (z as f64) < hi {
                    dz.push(m as f64 - z as f64);
                    pred.push((z as f64).powi(2) * sigma_d / fb);
                }
            }
            let rms = (dz.iter().map(|x| x * x).sum::<f64>() / dz.len() as f64).sqrt();
            let p = (pred.iter().map(|x| x * x).sum::<f64>() / pred.len() as f64).sqrt();
            assert!(dz.len() > 5000, "{lo}-{hi} m: {} px", dz.len());
            assert!(
                (rms / p - 1.0).abs() < 0.05,
                "{lo}-{hi} m: {rms:e} vs {p:e}"
            );
        }
        // Horizontal neighbours share (w - 1) of w window columns: correlation (w - 1) / w.
        let (mut sxy, mut sxx, mut cnt) = (0.0, 0.0, 0.0);
        for (i, x) in e.iter().enumerate() {
            if i % w + 1 < w && x.is_finite() && e[i + 1].is_finite() {
                sxy += (x - mean) * (e[i + 1] - mean);
                sxx += (x - mean).powi(2);
                cnt += 1.0;
            }
        }
        let rho = sxy / sxx;
        let want = (window as f64 - 1.0) / window as f64;
        assert!(cnt > 1e5);
        assert!(
            (rho - want).abs() < 0.03,
            "window {window}: rho {rho:.3} vs {want:.3}"
        );
        // Pixels a window apart are uncorrelated.
        let (mut s, mut c) = (0.0, 0.0);
        for (i, x) in e.iter().enumerate() {
            if i % w + window < w && x.is_finite() && e[i + window].is_finite() {
                s += (x - mean) * (e[i + window] - mean);
                c += (x - mean).powi(2);
            }
        }
        assert!((s / c).abs() < 0.03, "rho at {window} px: {}", s / c);
    }
}

#[test]
fn the_occlusion_shadow_falls_left_of_a_foreground_object() {
    // The right camera sits at +x of the left one: it sees past a foreground object's right side,
    // and the background just left of the object is hidden from it.
    let robot = jpl();
    let truth = robot.params(None).unwrap().clone();
    let cam = robot.rig.camera_pose(&truth, &[]).unwrap();
    let centre = cam.transform_point(&Vector3::new(0.0, 0.0, 0.5));
    let cfg = SceneConfig {
        floor_z_m: Some(-0.6),
        clutter: vec![ClutterItem::Ball {
            center_m: [centre.x, centre.y, centre.z],
            radius_m: 0.05,
        }],
        ..SceneConfig::default()
    };
    let (scene, cam) = scene_with(&robot, &truth, &cfg);
    let stereo = robot.stereo.unwrap();
    let ideal = render(&scene, &cam, &stereo.intrinsics, 10.0);
    let noise = StereoNoise {
        occlusion: true,
        ..StereoNoise::ideal()
    };
    let meas = corrupt(
        &ideal,
        &stereo,
        &noise,
        &StereoCalibrationError::default(),
        1,
        1,
    );
    let w = ideal.width as usize;
    let v = 240usize;
    let row = |d: &[f32]| d[v * w..(v + 1) * w].to_vec();
    let (zi, zm) = (row(&ideal.z), row(&meas.data));
    // The ball's silhouette on this row: pixels nearer than 0.6 m.
    let ball: Vec<usize> = (0..w).filter(|&u| zi[u] < 0.6).collect();
    let (left, right) = (ball[0], *ball.last().unwrap());
    // Expected shadow width: the disparity difference between ball edge and background.
    let fb = stereo.intrinsics.fx * stereo.baseline;
    let shadow = fb / zi[left] as f64 - fb / zi[left - 20] as f64;
    assert!(shadow > 5.0, "{shadow}");
    let hidden_left = (left.saturating_sub(shadow as usize + 3)..left)
        .filter(|&u| zm[u].is_nan())
        .count();
    let hidden_right = (right + 1..(right + 1 + shadow as usize + 3).min(w))
        .filter(|&u| zm[u].is_nan())
        .count();
    assert!(
        (hidden_left as f64 - shadow).abs() <= 2.0,
        "{hidden_left} hidden left of the ball, expected about {shadow:.1}"
    );
    assert_eq!(hidden_right, 0, "nothing is hidden right of the ball");
    // The ball stays visible but for a sliver of its left limb, which the right camera sees edge-on
    // from the other side (self-occlusion).
    let lost: Vec<usize> = ball.iter().copied().filter(|&u| zm[u].is_nan()).collect();
    assert!(
        lost.len() * 20 <= ball.len(),
        "{} of {} ball pixels lost",
        lost.len(),
        ball.len()
    );
    assert!(
        lost.iter().all(|&u| u < left + ball.len() / 4),
        "lost {lost:?} of {left}..={right}"
    );
    // The left image's leftmost columns are outside the right image: no data there.
    let d_floor = fb / zi[0] as f64;
    assert!(zm[..(d_floor as usize).saturating_sub(1)]
        .iter()
        .all(|z| z.is_nan()));
}

fn robonaut_world(cfg: WorldConfig) -> (Robot, Params) {
    let robot = Robot::load(root("robots/robonaut_unit_a.json")).unwrap();
    let truth = robot.params(Some("full_ds1")).unwrap().clone();
    let _ = World::new(&robot, cfg).unwrap();
    (robot, truth)
}

#[test]
fn active_vision_keeps_the_ball_near_the_image_centre() {
    let (robot, truth) = robonaut_world(WorldConfig::default());
    let world = World::new(&robot, WorldConfig::default()).unwrap();
    let k = robot.stereo.unwrap().intrinsics;
    let offset = |model: &Params| {
        let (frames, _) = world
            .generate(&truth, model, 30, 5, "aim", false, None)
            .unwrap();
        let offs: Vec<f64> = frames
            .iter()
            .map(|f| {
                let (u, v) = k.project(&f.pose.fixture_eye()).unwrap();
                ((u - k.cx).powi(2) + (v - k.cy).powi(2)).sqrt()
            })
            .collect();
        let mut s = offs.clone();
        s.sort_by(f64::total_cmp);
        s[s.len() / 2]
    };
    // Aimed with the true model, the 2 deg servo jitter (18 px per joint at f = 525 px) moves the ball
    // off centre, and where the neck runs into its limits it cannot centre it: the median pose is
    // within the jitter.
    let median = offset(&truth);
    assert!(median < 26.0, "median {median:.1} px");
    // Aimed with Table 2, the model's 12 cm error moves it further off centre.
    let t2 = robot.params(Some("as_designed")).unwrap().clone();
    let median2 = offset(&t2);
    assert!(median2 > median, "{median2} vs {median}");
}

#[test]
fn the_same_seed_gives_bit_identical_depth_maps_at_any_thread_count() {
    let (robot, truth) = robonaut_world(WorldConfig::default());
    let cfg = WorldConfig {
        scene: SceneConfig {
            floor_z_m: Some(-1.0),
            ..SceneConfig::default()
        },
        ..WorldConfig::default()
    };
    let model = robot.params(Some("as_designed")).unwrap().clone();
    let run = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        pool.install(|| {
            let world = World::new(&robot, cfg.clone()).unwrap();
            world
                .generate(&truth, &model, 3, 11, "det", true, None)
                .unwrap()
                .0
        })
    };
    let (a, b) = (run(1), run(2));
    for (fa, fb) in a.iter().zip(&b) {
        assert_eq!(fa.pose, fb.pose);
        let (da, db) = (fa.depth.as_ref().unwrap(), fb.depth.as_ref().unwrap());
        assert!(da.data.len() > 300_000);
        assert!(da
            .data
            .iter()
            .zip(&db.data)
            .all(|(x, y)| x.to_bits() == y.to_bits()));
    }
    // A different seed gives different data.
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(2)
        .build()
        .unwrap();
    let c = pool.install(|| {
        World::new(&robot, cfg.clone())
            .unwrap()
            .generate(&truth, &model, 1, 12, "det", true, None)
            .unwrap()
            .0
    });
    assert_ne!(c[0].pose, a[0].pose);
}

/// Loads a mutated copy of the Table 1 scenario.
fn scenario_error(mutate: impl FnOnce(&mut serde_json::Value)) -> String {
    let path = root("scenarios/robonaut_table1.json");
    let mut v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
    mutate(&mut v);
    let file: handeye::scenario::ScenarioFile = match serde_json::from_value(v) {
        Ok(f) => f,
        Err(e) => return e.to_string(),
    };
    match Scenario::resolve(file, std::path::Path::new(&path)) {
        Ok(_) => panic!("the mutated scenario loaded"),
        Err(e) => e.to_string(),
    }
}

#[test]
fn bad_world_values_are_errors_naming_the_field() {
    let m = scenario_error(|v| v["world"]["scene"]["link_radius_m"] = serde_json::json!(-0.04));
    assert!(m.contains("link_radius_m") && m.contains("positive"), "{m}");
    let m = scenario_error(|v| v["world"]["stereo"]["window_px"] = serde_json::json!(8));
    assert!(m.contains("window_px") && m.contains("odd"), "{m}");
    let m = scenario_error(|v| v["world"]["poses"]["min_range_m"] = serde_json::json!(3.0));
    assert!(m.contains("world.poses") && m.contains("range"), "{m}");
    let m = scenario_error(|v| {
        v["world"]["unmodeled"]["stereo"]["baseline_scale"] = serde_json::json!(0.0)
    });
    assert!(m.contains("baseline_scale"), "{m}");
    let m = scenario_error(|v| {
        v["world"]["scene"]["clutter"] =
            serde_json::json!([{"type": "ball", "center_m": [0, 0, 0], "radius_m": -1}])
    });
    assert!(m.contains("clutter[0].radius_m"), "{m}");
    let m = scenario_error(|v| v["datasets"][0]["day"] = serde_json::json!("day9"));
    assert!(m.contains("datasets[0].day") && m.contains("day9"), "{m}");
    let m = scenario_error(|v| v["datasets"][1]["aim_with"] = serde_json::json!("table_9"));
    assert!(
        m.contains("datasets[1].aim_with") && m.contains("table_9"),
        "{m}"
    );
    let m = scenario_error(|v| v["splits"][0]["into"][1]["poses"] = serde_json::json!(100));
    assert!(m.contains("splits[0].into") && m.contains("175"), "{m}");
    let m = scenario_error(|v| {
        v["experiments"][1]["start"] = serde_json::json!({"result_of": "Exp. 9"})
    });
    assert!(
        m.contains("experiments[1].start.result_of") && m.contains("Exp. 9"),
        "{m}"
    );
    let m = scenario_error(|v| v["world"]["stereo"]["colour"] = serde_json::json!(1));
    assert!(m.contains("colour"), "{m}");
    // A stereo head with zero baseline or a NaN focal length is the robot file's error.
    let robot_text = std::fs::read_to_string(root("robots/robonaut_unit_a.json")).unwrap();
    let mut rv: serde_json::Value = serde_json::from_str(&robot_text).unwrap();
    rv["stereo"]["baseline"] = serde_json::json!(0);
    let e = Robot::from_json(&rv.to_string(), "robots/zero.json")
        .unwrap_err()
        .to_string();
    assert!(e.contains("stereo") && e.contains("baseline"), "{e}");
}

#[test]
fn a_ball_that_never_fits_in_view_is_a_clear_error() {
    let robot = Robot::load(root("robots/robonaut_unit_a.json")).unwrap();
    let truth = robot.params(Some("full_ds1")).unwrap().clone();
    let mut cfg = WorldConfig::default();
    cfg.poses.margin_px = 300.0;
    cfg.poses.max_attempts = 20;
    let world = World::new(&robot, cfg).unwrap();
    let e = world
        .generate(&truth, &truth, 1, 1, "DS9", false, None)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("DS9 pose 0") && e.contains("20 random poses") && e.contains("left image"),
        "{e}"
    );
}

#[test]
fn the_paper_check_the_tables_reproduce_table_1s_before_mismatches() {
    // Table 3 as the day-1 truth, Table 2 as the model, 67 poses: near 13.75 cm; Table 3 + Table 4's
    // offsets as the day-2 truth, Table 3 as the model, 150 poses: near 7.94 cm (within +-35 %).
    // A check of the paper's tables against each other (in the suite, DS2 is aimed with Exp. 1's
    // result, not with Table 3).
    let sc = Scenario::load(std::path::Path::new(&root(
        "scenarios/robonaut_table1.json",
    )))
    .unwrap();
    let world = sc.world().unwrap();
    for (name, model, paper_cm) in [("DS1", "as_designed", 13.75), ("DS2", "full_ds1", 7.94)] {
        let spec = sc.file.datasets.iter().find(|d| d.name == name).unwrap();
        let params = sc.robot.params(Some(model)).unwrap().clone();
        let data = sc
            .capture(&world, spec, &params, false, &|_, _| {})
            .unwrap();
        assert_eq!(data.frames.len(), spec.poses);
        let m = model_mismatch(&sc.robot, &params, &data) * 100.0;
        eprintln!("paper check {name}: {m:.2} cm (paper {paper_cm} cm)");
        assert!(
            (m / paper_cm - 1.0).abs() <= 0.35,
            "{name}: {m:.2} cm vs {paper_cm} cm"
        );
    }
}

/// The BallFinder's errors against the truth join each observation to its frame by the
/// observation's whole id, so a one-arm dataset whose pose ids contain `:` (timestamps, say) is
/// still judged: every found ball is compared.
#[test]
fn finder_errors_join_ids_that_contain_a_colon() {
    use handeye::scenario::{metrics::finder_errors, run, Scenario, SimDataset};
    use std::sync::Arc;
    let sc = Scenario::load(std::path::Path::new(&root("scenarios/jpl_table6.json"))).unwrap();
    let world = sc.world().unwrap();
    let spec = &sc.file.datasets[0];
    let model = sc.robot.params(None).unwrap().clone();
    let mut spec = spec.clone();
    spec.poses = 6;
    let data = sc.capture(&world, &spec, &model, true, &|_, _| {}).unwrap();
    let frames = data
        .frames
        .iter()
        .map(|f| {
            let mut f = (**f).clone();
            f.pose.id = format!("2026-12-17T10:{}", f.pose.id);
            Arc::new(f)
        })
        .collect();
    let data = SimDataset { frames, ..data };
    let (obs, _) = run::measure(&sc, &data, &model, &sc.finder()).unwrap();
    assert!(obs.iter().all(|o| o.id.starts_with("2026-12-17T10:")));
    let e = finder_errors(&sc, &data, &obs).expect("the finder's errors");
    assert_eq!(e.found, obs.len());
    assert!(e.found > 0);
}

/// The statistical model computes only where the finder will look (the pixels whose point lies
/// within its prune sphere around each ball the model predicts, the true balls, and the margins
/// its steps need): the same frames with the whole image computed give the finder the same depth.
/// On 40 of day 1's frames of each of two worlds (Table 1's with the statistical model, and the
/// ideal world's), nearly every pixel the crop gives is the whole image's bit for bit (the rest lie
/// in occlusion shadows of surfaces nearer than the crop reaches to the right, or in its margins),
/// hardly a pixel the finder could use is lost (speckles of the room that fall into the prune
/// sphere), the finder answers alike (found or why not) on every frame, and its centre's moves
/// add at most 1 % to its error variance (their RMS at most a tenth of its RMS error against the
/// apparent ball) with a mean along the ray under 0.05 mm. The paper's Hough finder votes with
/// every point in the sphere, the lost speckles too: its answer is the same on at least 36 of 40
/// frames and moves by at most one cell on the others (a near tie between cells that a few random
/// votes decide; measured: 39 and 37 of 40 the same). Fails if a random number, a noise
/// value or a pixel's ray differs between the crop and the whole image (then most pixels
/// differ), or if the crop cuts what the finder uses.
#[test]
fn the_statistical_crop_gives_the_finder_what_the_whole_image_does() {
    use handeye::detect::{find_ball, Detection, FinderConfig};
    use handeye::scenario::AimWith;
    let rms = |v: &[f64]| (v.iter().map(|x| x * x).sum::<f64>() / v.len() as f64).sqrt();
    for file in [
        "scenarios/robonaut_paper_pipeline.json",
        "scenarios/robonaut_ideal.json",
    ] {
        let sc = Scenario::load(std::path::Path::new(&root(file))).unwrap();
        let spec = sc.file.datasets.iter().find(|d| d.name == "DS1").unwrap();
        let AimWith::Set(set) = &spec.aim_with else {
            panic!("{file}: DS1 is aimed with another experiment's result");
        };
        let truth = sc.days[&spec.day].clone();
        let aim = sc.robot.params(Some(set)).unwrap().clone();
        let mut world = sc.world().unwrap();
        assert!(!world.cfg.stereo.full_frame);
        let (cropped, _) = world
            .generate(&truth, &aim, 40, 1, "DS1", true, None)
            .unwrap();
        world.cfg.stereo.full_frame = true;
        let (whole, _) = world
            .generate(&truth, &aim, 40, 1, "DS1", true, None)
            .unwrap();
        let stereo = *world.stereo();
        let k = stereo.intrinsics;
        let finder = FinderConfig::for_camera(&stereo);
        let point = |i: usize, z: f32| {
            let (u, v) = ((i % k.width as usize) as f64, (i / k.width as usize) as f64);
            let z = z as f64;
            Vector3::new((u - k.cx) / k.fx * z, (v - k.cy) / k.fy * z, z)
        };
        let (mut given, mut differ, mut lost, mut usable) = (0usize, 0usize, 0usize, 0usize);
        let (mut area, mut area_whole) = (0usize, 0usize);
        let (mut moves, mut along, mut errors) = (Vec::new(), 0.0, Vec::new());
        let mut paper_same = 0;
        for (c, w) in cropped.iter().zip(&whole) {
            assert_eq!(c.pose, w.pose);
            let (dc, dw) = (c.depth.as_ref().unwrap(), w.depth.as_ref().unwrap());
            let seed = world.predicted_balls(&aim, &c.pose)[0];
            for (i, (a, b)) in dc.data.iter().zip(&dw.data).enumerate() {
                if a.is_finite() {
                    given += 1;
                    differ += (a.to_bits() != b.to_bits()) as usize;
                }
                if b.is_finite() && (point(i, *b) - seed).norm() <= finder.prune_radius_m {
                    usable += 1;
                    lost += !a.is_finite() as usize;
                }
            }
            area += dc.valid_count();
            area_whole += dw.valid_count();
            let r = world.robot.fixture_radii[c.pose.target];
            let answer =
                |d: &handeye::depth::DepthMap| match find_ball(d, &k, r, &seed, &finder).unwrap() {
                    Detection::Found { ball, .. } => Ok(ball.center),
                    Detection::NotFound { reason, .. } => Err(reason),
                };
            // The paper's finder votes with every point in the sphere: it sees the speckles too.
            let paper = FinderConfig::paper();
            let best_cell =
                |d: &handeye::depth::DepthMap| match find_ball(d, &k, r, &seed, &paper).unwrap() {
                    Detection::Found { ball, .. } => Ok(ball.center),
                    Detection::NotFound { reason, .. } => Err(reason),
                };
            match (best_cell(dw), best_cell(dc)) {
                (Ok(a), Ok(b)) if (a - b).norm() < 1e-9 => paper_same += 1,
                (Ok(a), Ok(b)) => {
                    let step = (a - b).norm();
                    assert!(
                        step <= paper.cell_m * 3f64.sqrt() + 1e-9,
                        "{file} pose {}: the paper's finder moved {step} m with the crop",
                        c.pose.id
                    );
                }
                (a, b) => {
                    assert_eq!(a.err(), b.err(), "{file} pose {}", c.pose.id);
                    paper_same += 1;
                }
            }
            match (answer(dw), answer(dc)) {
                (Ok(a), Ok(b)) => {
                    moves.push((a - b).norm());
                    along += (b - a).dot(&a.normalize());
                    let apparent = world
                        .cfg
                        .unmodeled
                        .stereo
                        .apparent(&stereo, &c.pose.fixture_eye());
                    errors.push((a - apparent).norm());
                }
                (a, b) => assert_eq!(
                    a.err(),
                    b.err(),
                    "{file} pose {}: the finder's answer changed with the crop",
                    c.pose.id
                ),
            }
        }
        let along = along / moves.len().max(1) as f64;
        println!(
            "{file}: the crop gives {:.1} % of the whole image's depth; {differ} of its {given} \
             pixels differ from the whole image's, {lost} of the {usable} the finder could use are \
             lost; the finder's centre moves on {} of {} frames found: largest {:.3} mm, RMS \
             {:.4} mm (its own RMS error {:.2} mm), mean along the ray {along:+.2e} m; the paper's \
             finder answers the same on {paper_same} of 40 frames",
            100.0 * area as f64 / area_whole as f64,
            moves.iter().filter(|&&m| m > 0.0).count(),
            moves.len(),
            moves.iter().cloned().fold(0.0, f64::max) * 1e3,
            rms(&moves) * 1e3,
            rms(&errors) * 1e3,
        );
        assert!(moves.len() >= 36, "{file}: found on {} of 40", moves.len());
        assert!(
            differ * 100 <= given,
            "{file}: {differ} of {given} pixels differ"
        );
        assert!(
            lost * 100 <= usable,
            "{file}: {lost} of {usable} usable pixels lost"
        );
        assert!(rms(&moves) <= 0.1 * rms(&errors), "{file}");
        assert!(along.abs() <= 0.05e-3, "{file}");
        assert!(
            paper_same >= 36,
            "{file}: the paper's finder moved on {} of 40",
            40 - paper_same
        );
    }
}
