//! The BallFinder against the truth the simulation knows: the Cramer-Rao bound over radius and
//! distance, bias along the view ray, robustness to a distractor ball, links and floor with a 15 cm
//! seed error, the paper's preset beside the default, bad input, and `handeye find-ball`.
//!
//! Run with `--nocapture` to see the tables these tests check (the error over the bound, the bias,
//! the frames found).

use handeye::depth::DepthMap;
use handeye::detect::{crb::crb, find_ball, FindError, FinderConfig, NotFound, Preset};
use handeye::robot::{Intrinsics, Robot, Stereo};
use handeye::scenario::Scenario;
use handeye::sim::render::render;
use handeye::sim::scene::{ClutterItem, Scene, SceneConfig};
use handeye::sim::stereo::{corrupt, StereoNoise};
use handeye::sim::{Distractor, World, WorldConfig};
use nalgebra::{Matrix3, Vector3};
use rayon::prelude::*;

mod common;

use common::{assert_ok, handeye, root, tempdir};

/// The finder configured with what the world's default stereo matcher does: its depth noise
/// (disparity noise plus quantisation) and its window, the noise's correlation length.
fn matched_config(preset: Preset, st: &Stereo, noise: &StereoNoise) -> FinderConfig {
    FinderConfig {
        preset,
        noise_correlation_px: noise.window_px as f64,
        sigma_z_at_1m_m: sigma_disparity(noise) / (st.intrinsics.fx * st.baseline),
        ..FinderConfig::default()
    }
}

fn sigma_disparity(noise: &StereoNoise) -> f64 {
    (noise.disparity_sigma_px.powi(2) + noise.quantization_px.powi(2) / 12.0).sqrt()
}

/// A fixed-camera rig (the JPL arm's head) looking at a clutter ball of radius `r` at distance
/// `dist` slightly off axis, the arm turned away and the floor far below the ball: the ideal depth
/// map, the camera and the ball's centre in the camera frame.
fn ball_frame(r: f64, dist: f64) -> (Stereo, handeye::sim::render::TrueDepth, Vector3<f64>) {
    let robot = Robot::load(root("robots/jpl_modular_5dof.json")).unwrap();
    let truth = robot.params(None).unwrap().clone();
    let cam = robot.rig.camera_pose(&truth, &[]).unwrap();
    let c_cam = Vector3::new(0.03, -0.02, dist);
    let c = cam.transform_point(&c_cam);
    let cfg = SceneConfig {
        floor_z_m: Some(-1.5),
        clutter: vec![ClutterItem::Ball {
            center_m: [c.x, c.y, c.z],
            radius_m: r,
        }],
        ..SceneConfig::default()
    };
    let mut scene = Scene::new(&robot, &truth, &cfg).unwrap();
    let away = [std::f64::consts::PI, 0.0, 0.0, 0.0, 0.0];
    scene
        .update(&robot, &truth, &away, &[], &Vector3::zeros())
        .unwrap();
    let st = robot.stereo.unwrap();
    (st, render(&scene, &cam, &st.intrinsics, 10.0), c_cam)
}

/// A unit vector from a frame number (a fixed, well-spread sequence).
fn direction(i: u64) -> Vector3<f64> {
    let z = 1.0 - 2.0 * ((i as f64 * 0.618_033_988_75) % 1.0);
    let phi = i as f64 * 2.399_963;
    let s = (1.0 - z * z).sqrt();
    Vector3::new(s * phi.cos(), s * phi.sin(), z)
}

struct Stats {
    n_found: usize,
    sd_along: f64,
    sd_perp: f64,
    bias_along: f64,
    crb_along: f64,
    crb_perp: f64,
    reported_along: f64,
    pixels: f64,
    paper_err: f64,
    default_err: f64,
}

/// Runs both finders on `frames` noisy renderings of one geometry.
fn measure(r: f64, dist: f64, frames: u64) -> Stats {
    let (st, ideal, c) = ball_frame(r, dist);
    let k = st.intrinsics;
    let noise = StereoNoise::default();
    let fb = k.fx * st.baseline;
    let s_d = sigma_disparity(&noise);
    let cfg = matched_config(Preset::Default, &st, &noise);
    let pcfg = matched_config(Preset::Paper, &st, &noise);
    // (error, CRB, reported covariance, CRB pixels, paper's error)
    type One = Option<(Vector3<f64>, Matrix3<f64>, Matrix3<f64>, usize, Option<f64>)>;
    let runs: Vec<One> = (0..frames)
        .into_par_iter()
        .map(|i| {
            let map = corrupt(&ideal, &st, &noise, &Default::default(), 1000 + i, 7);
            let seed = c + direction(i) * 0.05;
            let d = find_ball(&map, &k, r, &seed, &cfg).unwrap();
            if d.ball().is_none() {
                eprintln!("r {r} D {dist} frame {i}: not found: {:?}", d.reason());
            }
            let centre = d.center()?;
            let (bound, n) = crb(
                &map,
                &k,
                &c,
                r,
                cfg.max_incidence_deg,
                &|z| s_d * z * z / fb,
                noise.window_px as f64,
            )
            .unwrap();
            // The paper's finder is slow: every tenth frame.
            let paper = (i % 10 == 0)
                .then(|| find_ball(&map, &k, r, &seed, &pcfg).unwrap().center())
                .flatten()
                .map(|p| (p - c).norm());
            Some((centre - c, bound, d.ball()?.covariance.unwrap(), n, paper))
        })
        .collect();
    let found: Vec<_> = runs.iter().flatten().collect();
    let n = found.len() as f64;
    let view = c.normalize();
    let along: Vec<f64> = found.iter().map(|f| f.0.dot(&view)).collect();
    let mean_along = along.iter().sum::<f64>() / n;
    let sd_along = (along.iter().map(|a| (a - mean_along).powi(2)).sum::<f64>() / (n - 1.0)).sqrt();
    let mean = found.iter().fold(Vector3::zeros(), |a, f| a + f.0) / n;
    let perp2: f64 = found
        .iter()
        .map(|f| {
            let e = f.0 - mean;
            (e - view * e.dot(&view)).norm_squared()
        })
        .sum();
    let sd_perp = (perp2 / (n - 1.0) / 2.0).sqrt();
    let bound = found.iter().fold(Matrix3::zeros(), |a, f| a + f.1) / n;
    let reported = found.iter().fold(Matrix3::zeros(), |a, f| a + f.2) / n;
    let along_of = |m: &Matrix3<f64>| (view.transpose() * m * view)[0];
    let crb_along = along_of(&bound).sqrt();
    let crb_perp = ((bound.trace() - along_of(&bound)) / 2.0).sqrt();
    let paper: Vec<f64> = found.iter().filter_map(|f| f.4).collect();
    let default: Vec<f64> = found
        .iter()
        .zip(0..)
        .filter(|(_, i)| i % 10 == 0)
        .map(|(f, _)| f.0.norm())
        .collect();
    Stats {
        n_found: found.len(),
        sd_along,
        sd_perp,
        bias_along: mean_along,
        crb_along,
        crb_perp,
        reported_along: along_of(&reported).sqrt(),
        pixels: found.iter().map(|f| f.3 as f64).sum::<f64>() / n,
        paper_err: paper.iter().sum::<f64>() / paper.len().max(1) as f64,
        default_err: default.iter().sum::<f64>() / default.len().max(1) as f64,
    }
}

#[test]
fn the_default_finder_reaches_the_cramer_rao_bound_without_bias() {
    const FRAMES: u64 = 300;
    eprintln!(
        "| r cm | D m | found | pixels | along sd mm | CRB mm | ratio | bias/sd | perp sd mm | CRB mm | ratio | reported mm | paper err mm | default err mm |"
    );
    eprintln!("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|");
    let mut failures = Vec::new();
    for r in [0.025, 0.0381, 0.05] {
        for dist in [0.5, 1.0, 1.5] {
            let s = measure(r, dist, FRAMES);
            let (ra, rp) = (s.sd_along / s.crb_along, s.sd_perp / s.crb_perp);
            let bias = s.bias_along / s.sd_along;
            eprintln!(
                "| {:.2} | {dist:.1} | {}/{FRAMES} | {:.0} | {:.3} | {:.3} | {ra:.2} | {bias:+.2} | {:.3} | {:.3} | {rp:.2} | {:.3} | {:.2} | {:.2} |",
                r * 100.0,
                s.n_found,
                s.pixels,
                s.sd_along * 1e3,
                s.crb_along * 1e3,
                s.sd_perp * 1e3,
                s.crb_perp * 1e3,
                s.reported_along * 1e3,
                s.paper_err * 1e3,
                s.default_err * 1e3,
            );
            let tag = format!("r {r} m at {dist} m");
            if s.n_found != FRAMES as usize {
                failures.push(format!("{tag}: found {}/{FRAMES}", s.n_found));
            }
            // Within 1.2x the bound; and not far below it, which would mean the bound (its noise
            // model or effective pixel count) is wrong. With 300 frames a standard deviation is
            // known to about 4 %.
            for (what, ratio) in [("along the ray", ra), ("across it", rp)] {
                if !(0.45..=1.2).contains(&ratio) {
                    failures.push(format!("{tag}: sd / CRB {what} = {ratio:.2}"));
                }
            }
            // The mean's standard error is sd / sqrt(300) = 0.06 sd.
            if bias.abs() >= 0.2 {
                failures.push(format!("{tag}: bias along the ray {bias:+.2} sd"));
            }
            // The covariance the finder reports (the sandwich over its pixels, with the noise
            // level given here) is near the error it makes.
            let rep = s.reported_along / s.sd_along;
            if !(0.7..=2.2).contains(&rep) {
                failures.push(format!("{tag}: reported sd / actual sd = {rep:.2}"));
            }
            // The refinement is what the default adds: it beats the paper's cell centres (by far
            // near the camera, where the paper's 1 cm cells dominate its error).
            if s.default_err >= s.paper_err {
                failures.push(format!(
                    "{tag}: default error {:.2} mm is not below the paper's {:.2} mm",
                    s.default_err * 1e3,
                    s.paper_err * 1e3
                ));
            }
        }
    }
    assert!(failures.is_empty(), "{failures:#?}");
}

/// Robonaut's scene (chest, floor) with the arm's links in view and a 2.5 cm distractor ball 12-20
/// cm from the 3.81 cm fixture in every frame; the seed is 15 cm off the truth.
#[test]
fn robust_to_a_distractor_links_floor_and_a_15_cm_seed_error() {
    const POSES: usize = 1000;
    let sc = Scenario::load(std::path::Path::new(&root(
        "scenarios/robonaut_table1.json",
    )))
    .unwrap();
    let robot = &sc.robot;
    let truth = sc.days["day1"].clone();
    let cfg = WorldConfig {
        scene: sc.file.world.scene.clone(),
        distractor: Some(Distractor {
            radius_m: 0.025,
            min_distance_m: 0.12,
            max_distance_m: 0.20,
        }),
        ..WorldConfig::default()
    };
    let world = World::new(robot, cfg).unwrap();
    let (frames, _) = world
        .generate(&truth, &truth, POSES, 11, "robust", true, None)
        .unwrap();
    let st = robot.stereo.unwrap();
    let fcfg = matched_config(Preset::Default, &st, &world.cfg.stereo);
    let r = robot.fixture_radius();
    let results: Vec<(String, Option<f64>, Option<NotFound>, f64)> = frames
        .par_iter()
        .enumerate()
        .map(|(i, f)| {
            let truth = f.pose.fixture_eye();
            let seed = truth + direction(i as u64) * 0.15;
            let d = find_ball(f.depth.as_ref().unwrap(), &st.intrinsics, r, &seed, &fcfg).unwrap();
            // The world places the distractor wherever the fixture itself is seen (here: always,
            // the poses chosen with the true model).
            let to_distractor = f
                .pose
                .distractor_eye
                .map(|d| (d - truth).norm())
                .unwrap_or(f64::NAN);
            (
                f.pose.id.clone(),
                d.center().map(|c| (c - truth).norm()),
                d.reason(),
                to_distractor,
            )
        })
        .collect();
    let missed: Vec<_> = results.iter().filter(|r| r.1.is_none()).collect();
    let wrong: Vec<_> = results
        .iter()
        .filter(|r| r.1.is_some_and(|e| e > 0.01))
        .collect();
    let mut errs: Vec<f64> = results.iter().filter_map(|r| r.1).collect();
    errs.sort_by(f64::total_cmp);
    eprintln!(
        "{POSES} frames: {} found, {} missed {:?}, {} wrong (> 1 cm) {:?}; error median {:.2} mm, 99th percentile {:.2} mm",
        errs.len(),
        missed.len(),
        missed.iter().map(|m| (&m.0, m.2)).collect::<Vec<_>>(),
        wrong.len(),
        wrong.iter().map(|w| (&w.0, w.1)).collect::<Vec<_>>(),
        errs[errs.len() / 2] * 1e3,
        errs[errs.len() * 99 / 100] * 1e3
    );
    // The paper's finder on every 20th frame, for the table: the same frames, the same seeds.
    let pcfg = FinderConfig {
        preset: Preset::Paper,
        ..fcfg.clone()
    };
    let paper: Vec<Option<f64>> = frames
        .par_iter()
        .enumerate()
        .filter(|(i, _)| i % 20 == 0)
        .map(|(i, f)| {
            let truth = f.pose.fixture_eye();
            let seed = truth + direction(i as u64) * 0.15;
            let d = find_ball(f.depth.as_ref().unwrap(), &st.intrinsics, r, &seed, &pcfg).unwrap();
            d.center().map(|c| (c - truth).norm())
        })
        .collect();
    let p_found = paper.iter().flatten().count();
    let p_wrong = paper.iter().flatten().filter(|e| **e > 0.01).count();
    let mut p_err: Vec<f64> = paper.iter().flatten().copied().collect();
    p_err.sort_by(f64::total_cmp);
    eprintln!(
        "paper preset on {} of those frames: {p_found} found, {p_wrong} wrong (> 1 cm), error median {:.2} mm",
        paper.len(),
        p_err.get(p_err.len() / 2).copied().unwrap_or(f64::NAN) * 1e3
    );
    // The distractor really was near: within 20 cm in every frame.
    assert!(results.iter().all(|r| (0.12..=0.2 + 1e-9).contains(&r.3)));
    assert!(
        missed.len() * 200 <= POSES,
        "{} of {POSES} missed",
        missed.len()
    );
    assert!(
        wrong.len() * 1000 <= POSES,
        "{} of {POSES} wrong",
        wrong.len()
    );
}

fn ball_map() -> (DepthMap, Intrinsics, Vector3<f64>) {
    let (st, ideal, c) = ball_frame(0.04, 0.8);
    let map = corrupt(
        &ideal,
        &st,
        &StereoNoise::default(),
        &Default::default(),
        3,
        1,
    );
    (map, st.intrinsics, c)
}

#[test]
fn bad_input_is_an_error_or_a_reason_never_a_panic() {
    let (map, k, c) = ball_map();
    let cfg = FinderConfig::default();
    // All invalid: nothing near the seed.
    let empty = DepthMap::empty(k.width, k.height);
    let d = find_ball(&empty, &k, 0.04, &c, &cfg).unwrap();
    assert_eq!(d.reason(), Some(NotFound::NothingNearSeed));
    // A seed far from the ball: nothing near it either (the ball is out of reach, not found).
    let d = find_ball(&map, &k, 0.04, &(c + Vector3::new(0.5, 0.0, 0.0)), &cfg).unwrap();
    assert!(d.ball().is_none(), "{d:?}");
    // Only a speck of the ball left: too small a region.
    let mut speck = DepthMap::empty(k.width, k.height);
    let (u, v) = k.project(&c).unwrap();
    for dv in 0..3 {
        for du in 0..3 {
            let at = (v.round() as usize + dv) * k.width as usize + u.round() as usize + du;
            speck.data[at] = map.data[at];
        }
    }
    let d = find_ball(&speck, &k, 0.04, &c, &cfg).unwrap();
    assert_eq!(d.reason(), Some(NotFound::RegionTooSmall));
    // A size that contradicts the intrinsics.
    let small = DepthMap::empty(320, 240);
    let e = find_ball(&small, &k, 0.04, &c, &cfg).unwrap_err();
    assert!(matches!(e, FindError::Size(_)), "{e}");
    assert!(e.to_string().contains("320"), "{e}");
    // Seeds behind the camera or not finite.
    for s in [
        Vector3::new(0.0, 0.0, -0.8),
        Vector3::new(f64::NAN, 0.0, 0.8),
    ] {
        let e = find_ball(&map, &k, 0.04, &s, &cfg).unwrap_err();
        assert!(matches!(e, FindError::Seed(..)), "{e}");
    }
    // Radii that are not lengths.
    for r in [-0.04, 0.0, f64::NAN, f64::INFINITY] {
        let e = find_ball(&map, &k, r, &c, &cfg).unwrap_err();
        assert!(matches!(e, FindError::Radius(_)), "{e}");
    }
    // Broken configuration names the field.
    let bad = FinderConfig {
        cell_m: -1.0,
        ..FinderConfig::default()
    };
    let e = find_ball(&map, &k, 0.04, &c, &bad).unwrap_err();
    assert!(e.to_string().contains("cell_m"), "{e}");
    // NaN and inf in the map itself are no data, not a crash.
    let mut poisoned = map.clone();
    for (i, z) in poisoned.data.iter_mut().enumerate() {
        if i % 7 == 0 {
            *z = f32::INFINITY;
        } else if i % 11 == 0 {
            *z = -1.0;
        }
    }
    let d = find_ball(&poisoned, &k, 0.04, &c, &cfg).unwrap();
    assert!(d.center().is_some_and(|x| (x - c).norm() < 0.005), "{d:?}");
}

#[test]
fn find_ball_on_the_command_line() {
    let (map, k, c) = ball_map();
    let dir = tempdir("find_ball");
    let png = dir.join("frame.png");
    handeye::io::write_depth(&png, &map).unwrap();
    let intr = format!("{},{},{},{}", k.fx, k.fy, k.cx, k.cy);
    let seed = format!("{},{},{}", c.x + 0.1, c.y - 0.05, c.z + 0.08);
    let debug = dir.join("debug.png");
    let out = handeye(&[
        "find-ball",
        "--matcher-window-px",
        "1",
        "--depth",
        png.to_str().unwrap(),
        "--intrinsics",
        &intr,
        "--radius-m",
        "0.04",
        "--seed",
        &seed,
        "--json",
        "--debug-image",
        debug.to_str().unwrap(),
    ]);
    assert_ok(&out);
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["found"], true);
    let got: Vec<f64> = (0..3).map(|i| v["center_m"][i].as_f64().unwrap()).collect();
    // Millimetre PNG quantisation adds 0.3 mm per pixel; the centre is far better than that.
    assert!((Vector3::from_vec(got) - c).norm() < 0.003, "{v}");
    assert!(v["inliers"].as_u64().unwrap() > 500);
    assert_eq!(v["covariance_m2"].as_array().unwrap().len(), 3);
    // The debug image is a PNG twice the depth map's width (image + vote slice side by side).
    let bytes = std::fs::read(&debug).unwrap();
    assert_eq!(&bytes[1..4], b"PNG");

    // The paper's preset on the same file.
    let out = handeye(&[
        "find-ball",
        "--matcher-window-px",
        "1",
        "--depth",
        png.to_str().unwrap(),
        "--intrinsics",
        &intr,
        "--radius-m",
        "0.04",
        "--seed",
        &seed,
        "--preset",
        "paper",
        "--json",
    ]);
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["found"], true, "{v}");

    // Not found is an answer, not an error: exit 0 with the reason.
    let far = format!("{},{},{}", c.x + 0.6, c.y, c.z);
    let out = handeye(&[
        "find-ball",
        "--matcher-window-px",
        "1",
        "--depth",
        png.to_str().unwrap(),
        "--intrinsics",
        &intr,
        "--radius-m",
        "0.04",
        "--seed",
        &far,
        "--json",
    ]);
    assert!(out.status.success());
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["found"], false);
    // Only scraps of the floor and the arm's base lie within the prune sphere there.
    assert!(
        ["nothing_near_seed", "region_too_small"].contains(&v["code"].as_str().unwrap()),
        "{v}"
    );
    assert!(v["reason"].as_str().unwrap().len() > 20, "{v}");

    // Errors: exit 2 and a message naming the problem.
    let corrupt_png = dir.join("corrupt.png");
    let mut half = std::fs::read(&png).unwrap();
    half.truncate(half.len() / 2);
    std::fs::write(&corrupt_png, half).unwrap();
    let cases: Vec<(Vec<String>, &str)> = vec![
        (
            vec!["--depth".into(), corrupt_png.display().to_string()],
            "corrupt.png",
        ),
        (
            vec![
                "--depth".into(),
                dir.join("missing.png").display().to_string(),
            ],
            "missing.png",
        ),
    ];
    for (extra, expect) in cases {
        let mut args = vec![
            "find-ball".to_string(),
            "--matcher-window-px".into(),
            "1".into(),
        ];
        args.extend(extra);
        args.extend(
            ["--intrinsics", &intr, "--radius-m", "0.04", "--seed", &seed].map(String::from),
        );
        let refs: Vec<&str> = args.iter().map(|s| s.as_str()).collect();
        let out = handeye(&refs);
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{err}");
        assert!(err.contains(expect), "{err}");
        assert!(!err.contains("panicked"), "{err}");
    }
    // The matcher's window sets the covariance: it is asked for, not assumed.
    let out = handeye(&[
        "find-ball",
        "--depth",
        png.to_str().unwrap(),
        "--intrinsics",
        &intr,
        "--radius-m",
        "0.04",
        "--seed",
        &seed,
    ]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(err.contains("--matcher-window-px"), "{err}");
    for (radius, seed_arg, intr_arg, expect) in [
        ("-0.04", seed.as_str(), intr.as_str(), "radius"),
        ("NaN", seed.as_str(), intr.as_str(), "radius"),
        ("0.04", "0,0,-1", intr.as_str(), "seed"),
        ("0.04", seed.as_str(), "400,400,319.5", "--intrinsics"),
        (
            "0.04",
            seed.as_str(),
            "400,400,100,100000",
            "principal point",
        ),
    ] {
        let out = handeye(&[
            "find-ball",
            "--matcher-window-px",
            "1",
            "--depth",
            png.to_str().unwrap(),
            "--intrinsics",
            intr_arg,
            "--radius-m",
            radius,
            "--seed",
            seed_arg,
        ]);
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(
            out.status.code(),
            Some(2),
            "{radius} {seed_arg} {intr_arg}: {err}"
        );
        assert!(err.contains(expect), "{err}");
        assert!(!err.contains("panicked"), "{err}");
    }
}
