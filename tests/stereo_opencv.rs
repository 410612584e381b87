//! The project's stereo matcher held to OpenCV's. `fixtures/stereo/` holds small rendered pairs
//! (a textured plane at three distances, Robonaut's ball in its hand, the ball before a rounded
//! glove) and what OpenCV 5.0's StereoSGBM made of each (`fixtures/stereo/make.sh` writes both:
//! the pairs with `write_opencv_pairs` below, OpenCV's disparities with `opencv_sgbm.py`). CI needs
//! neither Python nor OpenCV: the committed disparities are the reference.

use handeye::depth::DepthMap;
use handeye::detect::{fit, FinderConfig};
use handeye::io::stereo_image::{read_disparity, read_gray, write_gray};
use handeye::robot::{Frame, Intrinsics, Robot};
use handeye::scenario::Scenario;
use handeye::sim::photo::{shoot, Crop, Imaging};
use handeye::sim::scene::{ClutterItem, ItemKind, Scene, SceneConfig};
use handeye::sim::stereo::StereoCalibrationError;
use handeye::stereo::{disparity_to_depth, sgbm, Disparity, GrayImage, SgbmParams};
use nalgebra::{Matrix3, Vector3};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

fn root(p: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join(p)
}

/// What a fixture pair shows, as the renderer knew it.
#[derive(Debug, Serialize, Deserialize)]
struct Truth {
    /// `plane`, `ball` or `glove`.
    kind: String,
    /// The crop's intrinsics (the Robonaut head's, principal point moved into the crop).
    width: u32,
    height: u32,
    fx: f64,
    fy: f64,
    cx: f64,
    cy: f64,
    baseline_m: f64,
    /// The matcher's settings (OpenCV's names).
    sgbm: SgbmParams,
    /// The plane's depth, m (plane pairs).
    plane_depth_m: Option<f64>,
    /// The ball's centre in the left optical frame and its radius, m (ball and glove pairs).
    ball_center_m: Option<[f64; 3]>,
    ball_radius_m: Option<f64>,
    /// Where the scene comes from.
    source: String,
}

impl Truth {
    fn intrinsics(&self) -> Intrinsics {
        Intrinsics {
            width: self.width,
            height: self.height,
            fx: self.fx,
            fy: self.fy,
            cx: self.cx,
            cy: self.cy,
        }
    }
}

fn dir() -> PathBuf {
    root("fixtures/stereo")
}

/// The fixture pairs' names, in order.
fn names() -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(dir())
        .unwrap()
        .filter_map(|e| {
            let n = e.unwrap().file_name().to_string_lossy().to_string();
            n.strip_suffix(".json").map(|s| s.to_string())
        })
        .collect();
    v.sort();
    v
}

struct Pair {
    truth: Truth,
    left: GrayImage,
    right: GrayImage,
    opencv: Disparity,
    mask: Option<GrayImage>,
}

fn load(name: &str) -> Pair {
    let d = dir();
    let truth: Truth =
        serde_json::from_str(&std::fs::read_to_string(d.join(format!("{name}.json"))).unwrap())
            .unwrap();
    let invalid = ((truth.sgbm.min_disparity - 1) * 16) as i16;
    let mask = d.join(format!("{name}_ball.png"));
    Pair {
        left: read_gray(&d.join(format!("{name}_left.png"))).unwrap(),
        right: read_gray(&d.join(format!("{name}_right.png"))).unwrap(),
        opencv: read_disparity(&d.join(format!("{name}_opencv.png")), invalid).unwrap(),
        mask: mask.exists().then(|| read_gray(&mask).unwrap()),
        truth,
    }
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

#[test]
fn the_fixtures_are_there() {
    let n = names();
    for kind in ["plane", "ball", "glove"] {
        assert!(
            n.iter().any(|x| x.starts_with(kind)),
            "no {kind} pair in fixtures/stereo: run fixtures/stereo/make.sh"
        );
    }
}

/// On every pair: the same pixels matched, the same disparities (the bar: median
/// difference at most 0.1 px and 90 % within 0.5 px on pixels both match, the same validity on at
/// least 90 %; the matcher is integer arithmetic done OpenCV's way, so it is in fact exact).
#[test]
fn the_matcher_gives_opencvs_disparities() {
    for name in names() {
        let p = load(&name);
        let ours = sgbm(&p.left, &p.right, &p.truth.sgbm).unwrap();
        let cv = &p.opencv;
        assert_eq!((ours.width, ours.height), (cv.width, cv.height), "{name}");
        let n = ours.data.len();
        let (mut same_validity, mut both, mut within, mut exact) = (0usize, 0, 0, 0);
        let mut diffs = Vec::new();
        for (&a, &b) in ours.data.iter().zip(&cv.data) {
            let (va, vb) = (a != ours.invalid, b != cv.invalid);
            same_validity += (va == vb) as usize;
            exact += (a == b) as usize;
            if va && vb {
                both += 1;
                let d = (a as f64 - b as f64).abs() / 16.0;
                within += (d <= 0.5) as usize;
                diffs.push(d);
            }
        }
        assert!(
            both > n / 4,
            "{name}: only {both} of {n} pixels matched by both"
        );
        assert!(median(diffs) <= 0.1, "{name}: median difference");
        assert!(
            within * 10 >= both * 9,
            "{name}: {within} of {both} within 0.5 px"
        );
        assert!(
            same_validity * 10 >= n * 9,
            "{name}: validity agrees on {same_validity} of {n}"
        );
        assert_eq!(
            exact, n,
            "{name}: {exact} of {n} disparities equal OpenCV's"
        );
    }
}

/// The plane's pixel locking (the median disparity where the truth is fractional) is OpenCV's
/// within 0.1 px at each distance.
#[test]
fn the_plane_locks_to_whole_pixels_as_opencvs_does() {
    let mut seen = 0;
    for name in names().into_iter().filter(|n| n.starts_with("plane")) {
        let p = load(&name);
        let ours = sgbm(&p.left, &p.right, &p.truth.sgbm).unwrap();
        let z = p.truth.plane_depth_m.unwrap();
        let truth = p.truth.fx * p.truth.baseline_m / z;
        let med = |d: &Disparity| {
            median(
                d.data
                    .iter()
                    .filter(|&&v| v != d.invalid)
                    .map(|&v| v as f64 / 16.0)
                    .collect(),
            )
        };
        let (a, b) = (med(&ours), med(&p.opencv));
        println!("{name}: truth {truth:.3} px, ours {a:.4}, OpenCV's {b:.4}");
        assert!((a - b).abs() <= 0.1, "{name}: {a} against {b}");
        seen += 1;
    }
    assert_eq!(seen, 3);
}

/// A known-radius fit on exactly the ball's true pixels gives the same centre, within 0.3 mm, on
/// the project's depth and on OpenCV's.
#[test]
fn a_fit_on_the_balls_true_pixels_agrees_with_opencvs() {
    let mut seen = 0;
    for name in names()
        .into_iter()
        .filter(|n| n.starts_with("ball") || n.starts_with("glove"))
    {
        let p = load(&name);
        let t = &p.truth;
        let k = t.intrinsics();
        let mask = p.mask.as_ref().unwrap();
        let c = Vector3::from(t.ball_center_m.unwrap());
        let r = t.ball_radius_m.unwrap();
        let on_ball = |d: &Disparity| -> DepthMap {
            let mut z = disparity_to_depth(d, t.fx, t.baseline_m);
            for (zi, &m) in z.data.iter_mut().zip(&mask.data) {
                if m == 0 {
                    *zi = f32::NAN;
                }
            }
            z
        };
        let ours = sgbm(&p.left, &p.right, &t.sgbm).unwrap();
        let cfg = FinderConfig {
            noise_correlation_px: t.sgbm.block_size as f64,
            ..FinderConfig::default()
        };
        let a = fit::refine(&on_ball(&ours), &k, r, &c, &cfg)
            .unwrap()
            .center;
        let b = fit::refine(&on_ball(&p.opencv), &k, r, &c, &cfg)
            .unwrap()
            .center;
        println!(
            "{name}: ours {:.2} mm from the truth, OpenCV's {:.2} mm, {:.3} mm apart",
            (a - c).norm() * 1e3,
            (b - c).norm() * 1e3,
            (a - b).norm() * 1e3
        );
        assert!((a - b).norm() <= 3e-4, "{name}");
        seen += 1;
    }
    assert!(seen >= 4);
}

/// The committed pairs are what the renderer draws today (a change to the world's image formation
/// shows here first: rerun `fixtures/stereo/make.sh` and review the new pairs and OpenCV's output).
#[test]
fn the_renderer_still_draws_the_committed_pairs() {
    let tmp = std::env::temp_dir().join(format!("handeye-stereo-pairs-{}", std::process::id()));
    render_pairs(&tmp);
    for name in names() {
        for side in ["left", "right"] {
            let file = format!("{name}_{side}.png");
            let a = read_gray(&dir().join(&file)).unwrap();
            let b = read_gray(&tmp.join(&file)).unwrap();
            assert_eq!((a.width, a.height), (b.width, b.height), "{file}");
            let off: Vec<i32> = a
                .data
                .iter()
                .zip(&b.data)
                .map(|(&x, &y)| (x as i32 - y as i32).abs())
                .filter(|&d| d > 0)
                .collect();
            // Bit for bit on this machine kind; a grey level here and there elsewhere (a libm
            // that rounds a trigonometric function differently).
            assert!(
                off.len() * 1000 <= a.data.len() && off.iter().all(|&d| d <= 1),
                "{file}: {} pixels differ, by up to {:?}",
                off.len(),
                off.iter().max()
            );
        }
    }
    std::fs::remove_dir_all(&tmp).ok();
}

/// Writes the pairs (`fixtures/stereo/make.sh` runs this, then OpenCV on them).
#[test]
#[ignore]
fn write_opencv_pairs() {
    render_pairs(&dir());
}

/// The matcher's settings for a pair whose nearest depth is `near`: the world's (OpenCV's settings
/// the issue measured with), searching from 0 to past `near`'s disparity.
fn params_for(fb: f64, near: f64) -> SgbmParams {
    let max = (fb / near).ceil() as i32 + 2;
    SgbmParams {
        min_disparity: 0,
        num_disparities: (max + 15) / 16 * 16,
        ..SgbmParams::default()
    }
}

fn write_pair(out: &Path, name: &str, left: &GrayImage, right: &GrayImage, truth: &Truth) {
    write_gray(&out.join(format!("{name}_left.png")), left).unwrap();
    write_gray(&out.join(format!("{name}_right.png")), right).unwrap();
    std::fs::write(
        out.join(format!("{name}.json")),
        serde_json::to_string_pretty(truth).unwrap() + "\n",
    )
    .unwrap();
}

fn render_pairs(out: &Path) {
    std::fs::create_dir_all(out).unwrap();
    let robot = Robot::load(root("robots/robonaut_unit_a.json")).unwrap();
    let stereo = robot.stereo.unwrap();
    let k = stereo.intrinsics;
    let fb = k.fx * stereo.baseline;

    // 1. A fronto-parallel textured plane at 0.6, 0.75 and 0.95 m (disparities 58.625, 46.900 and
    //    37.026 px): a camera far from the robot looking along the body's +x at a box, lit from
    //    the camera's side.
    let cam = Frame {
        rot: Matrix3::from_columns(&[
            Vector3::new(0.0, -1.0, 0.0),
            Vector3::new(0.0, 0.0, -1.0),
            Vector3::new(1.0, 0.0, 0.0),
        ]),
        pos: Vector3::new(6.0, 6.0, 6.0),
    };
    let imaging = Imaging {
        light_direction: [-1.0, 0.2, 0.3],
        ..Imaging::default()
    };
    let right = Frame {
        pos: cam.pos + cam.rot * Vector3::new(stereo.baseline, 0.0, 0.0),
        ..cam
    };
    let truth = robot.params(None).unwrap().clone();
    for z in [0.6, 0.75, 0.95] {
        let cfg = SceneConfig {
            clutter: vec![ClutterItem::Box {
                center_m: [6.0 + z + 0.005, 6.0, 6.0],
                half_extents_m: [0.005, 1.0, 1.0],
            }],
            ..SceneConfig::default()
        };
        let scene = Scene::new(&robot, &truth, &cfg).unwrap();
        let sg = params_for(fb, z);
        let max_d = (sg.min_disparity + sg.num_disparities) as usize;
        let crop = Crop {
            u0: 320 - 60 - max_d,
            v0: 240 - 40,
            width: 120 + max_d,
            height: 80,
        };
        let l = shoot(&scene, &cam, &k, crop, &imaging, 100.0, (1, 1, 0));
        let r = shoot(&scene, &right, &k, crop, &imaging, 100.0, (1, 1, 1));
        let kc = crop.intrinsics(&k);
        let t = Truth {
            kind: "plane".into(),
            width: kc.width,
            height: kc.height,
            fx: kc.fx,
            fy: kc.fy,
            cx: kc.cx,
            cy: kc.cy,
            baseline_m: stereo.baseline,
            sgbm: sg,
            plane_depth_m: Some(z),
            ball_center_m: None,
            ball_radius_m: None,
            source: format!(
                "a textured box face {z} m before Robonaut Unit A's left camera (robots/robonaut_unit_a.json)"
            ),
        };
        write_pair(
            out,
            &format!("plane_{:04}", (z * 1000.0) as u32),
            &l.image,
            &r.image,
            &t,
        );
    }

    // 2. The ball in Robonaut's hand and 3. before a gloved fist: Table 1's world (its scene, seed
    //    1, DS1's poses) with the stereo head exactly as calibrated.
    let mut glove_file: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(root("robots/robonaut_unit_a.json")).unwrap(),
    )
    .unwrap();
    glove_file["end_effector"]["hand"] = serde_json::json!({
        "type": "glove", "center": [-9.5, 1.5, 0.0], "semi_axes": [4.5, 6.0, 3.5]
    });
    let glove_path = out.join("robonaut_glove.json.tmp");
    std::fs::write(&glove_path, glove_file.to_string()).unwrap();
    let gloved = Robot::load(&glove_path).unwrap();
    std::fs::remove_file(&glove_path).ok();
    for (kind, robot) in [("ball", &robot), ("glove", &gloved)] {
        let mut sc = Scenario::load(&root("scenarios/robonaut_table1.json")).unwrap();
        sc.robot = robot.clone();
        sc.file.world.unmodeled.stereo = StereoCalibrationError::default();
        // The budget's scale the pairs were rendered with (Table 1's before its refit to the
        // rendered head): pinned, so refitting the scenario leaves the committed pairs valid.
        sc.file.world.unmodeled.scale = 1.112;
        let world = sc.world().unwrap();
        let truth = sc.days["day1"].clone();
        let aim = robot.params(Some("as_designed")).unwrap().clone();
        let (frames, _) = world
            .generate(&truth, &aim, 40, 1, "DS1", false, None)
            .unwrap();
        let mut scene = world.scene(&truth).unwrap();
        let mut written = 0;
        for (i, f) in frames.into_iter().enumerate() {
            let mut pose = f.pose;
            let (lc, rc) = world
                .stage(&mut scene, &truth, &mut pose, 1, "DS1", i)
                .unwrap();
            let c = pose.fixture_eye();
            let r = robot.fixture_radii[0];
            let sg = params_for(fb, c.z - 0.15);
            let max_d = (sg.min_disparity + sg.num_disparities) as i64;
            let (u, v) = k.project(&c).unwrap();
            let half = (k.fx * r / c.z) as i64 + 30;
            let (u0, v0) = (u as i64 - half - max_d, v as i64 - half);
            if u0 < 0 || v0 < 0 || u as i64 + half > 639 || v as i64 + half > 479 {
                continue;
            }
            let crop = Crop {
                u0: u0 as usize,
                v0: v0 as usize,
                width: (2 * half + max_d) as usize,
                height: (2 * half) as usize,
            };
            let l = shoot(
                &scene,
                &lc,
                &k,
                crop,
                &sc.file.world.stereo.matcher.imaging,
                100.0,
                (1, i as u64, 0),
            );
            let rr = shoot(
                &scene,
                &rc,
                &k,
                crop,
                &sc.file.world.stereo.matcher.imaging,
                100.0,
                (1, i as u64, 1),
            );
            let ball: Vec<bool> = l
                .item
                .iter()
                .map(|it| *it == Some(ItemKind::FixtureBall(0)))
                .collect();
            let hand = l
                .item
                .iter()
                .filter(|it| **it == Some(ItemKind::Hand(0)))
                .count();
            // The ball at least 90 % in view, and for the glove pairs, the glove beside it.
            let silhouette = std::f64::consts::PI * (k.fx * r).powi(2) / (c.norm_squared() - r * r);
            let seen = ball.iter().filter(|b| **b).count() as f64;
            if seen < 0.9 * silhouette || (kind == "glove" && hand < 400) {
                continue;
            }
            let kc = crop.intrinsics(&k);
            let t = Truth {
                kind: kind.into(),
                width: kc.width,
                height: kc.height,
                fx: kc.fx,
                fy: kc.fy,
                cx: kc.cx,
                cy: kc.cy,
                baseline_m: stereo.baseline,
                sgbm: sg,
                plane_depth_m: None,
                ball_center_m: Some([c.x, c.y, c.z]),
                ball_radius_m: Some(r),
                source: format!(
                    "scenarios/robonaut_table1.json, seed 1, DS1 pose {i} ({}), its stereo head as calibrated",
                    if kind == "glove" {
                        "the hand a gloved fist: an ellipsoid of semi-axes 4.5, 6 and 3.5 cm about the grip"
                    } else {
                        "robots/robonaut_unit_a.json's hand"
                    }
                ),
            };
            let name = format!("{kind}_{written}");
            write_pair(out, &name, &l.image, &rr.image, &t);
            let mask = GrayImage {
                width: crop.width,
                height: crop.height,
                data: ball.iter().map(|&b| if b { 255 } else { 0 }).collect(),
            };
            write_gray(&out.join(format!("{name}_ball.png")), &mask).unwrap();
            written += 1;
            if written == 3 {
                break;
            }
        }
        assert_eq!(written, 3, "{kind}: fewer than three usable poses");
    }
}
