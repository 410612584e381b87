//! The rendered stereo head in the world: the BallFinder on the depth a real matcher (semi-global
//! block matching, as OpenCV's StereoSGBM) computes from rendered image pairs, with the hand in
//! view, against what only the simulation knows.

use handeye::detect::{find_ball, fit, Detection, FinderConfig, NotFound};
use handeye::robot::Params;
use handeye::scenario::{AimWith, Scenario};
use handeye::sim::matcher::Matched;
use handeye::sim::scene::ItemKind;
use handeye::sim::stereo::StereoModel;
use handeye::sim::{SimPose, World, WorldConfig};
use nalgebra::Vector3;

fn root(p: &str) -> String {
    format!("{}/{p}", env!("CARGO_MANIFEST_DIR"))
}

/// One frame's outcome.
#[derive(Debug)]
struct FrameResult {
    /// Share of the ball's silhouette the camera that sees less of it sees.
    visible: f64,
    /// The finder's answer: centre and covariance, or why not.
    found: Result<(Vector3<f64>, nalgebra::Matrix3<f64>), NotFound>,
    /// The ball as the depth map shows it (the true ball through the head's calibration error).
    apparent: Vector3<f64>,
    /// The known-radius fit on exactly the ball's true pixels (None: too few).
    reference: Option<Vector3<f64>>,
    /// Pixels of the crop matched.
    pixels: usize,
    /// The distractor as the depth map shows it, where there is one in view.
    distractor: Option<Vector3<f64>>,
    /// The plain known-radius fit on the ball's true pixels (no model of the matcher): the
    /// reference the finder is held to.
    plain_reference: Option<Vector3<f64>>,
}

/// The frames of `n` poses of a scenario's dataset, rendered and matched, and the finder on each.
fn study(
    scenario: &str,
    dataset: &str,
    seed: u64,
    n: usize,
    edit: impl Fn(&mut WorldConfig),
) -> Vec<FrameResult> {
    study_with(scenario, dataset, seed, n, edit, None)
}

fn study_with(
    scenario: &str,
    dataset: &str,
    seed: u64,
    n: usize,
    edit: impl Fn(&mut WorldConfig),
    robot: Option<handeye::robot::Robot>,
) -> Vec<FrameResult> {
    let mut sc = Scenario::load(std::path::Path::new(&root(scenario)))
        .unwrap()
        .for_seed(seed)
        .unwrap();
    if let Some(r) = robot {
        sc.robot = r;
    }
    edit(&mut sc.file.world);
    sc.file.world.stereo.model = StereoModel::Matcher;
    let world = sc.world().unwrap();
    let (truth, aim) = truth_and_aim(&sc, dataset);
    let (frames, _) = world
        .generate(&truth, &aim, n, seed, dataset, false, None)
        .unwrap();
    let poses: Vec<(usize, SimPose)> = frames.into_iter().map(|f| f.pose).enumerate().collect();
    let matched = world
        .matched_frames(&truth, &aim, &poses, seed, dataset)
        .unwrap();
    matched
        .iter()
        .map(|(pose, m)| judge(&world, &aim, pose, m))
        .collect()
}

/// A dataset's day's truth and the parameter set it is aimed with.
fn truth_and_aim(sc: &Scenario, dataset: &str) -> (Params, Params) {
    let spec = sc.file.datasets.iter().find(|d| d.name == dataset).unwrap();
    let AimWith::Set(set) = &spec.aim_with else {
        panic!("{dataset} is aimed with another experiment's result");
    };
    (
        sc.days[&spec.day].clone(),
        sc.robot.params(Some(set)).unwrap().clone(),
    )
}

/// Table 1's scenario, day 1's truth and the as-designed set DS1 is aimed with.
fn table1_day1() -> (Scenario, Params, Params) {
    let sc = Scenario::load(std::path::Path::new(&root(
        "scenarios/robonaut_table1.json",
    )))
    .unwrap();
    let (truth, aim) = truth_and_aim(&sc, "DS1");
    (sc, truth, aim)
}

/// The NEES of an error `e` under the covariance `cov`.
fn nees(e: &Vector3<f64>, cov: &nalgebra::Matrix3<f64>) -> f64 {
    (e.transpose() * cov.try_inverse().unwrap() * e)[(0, 0)]
}

/// Robonaut with a gloved fist (an ellipsoid of semi-axes 4.5, 6 and 3.5 cm about the grip)
/// instead of its hand.
fn gloved() -> handeye::robot::Robot {
    let mut file: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(root("robots/robonaut_unit_a.json")).unwrap(),
    )
    .unwrap();
    file["end_effector"]["hand"] = serde_json::json!({
        "type": "glove", "center": [-9.5, 1.5, 0.0], "semi_axes": [4.5, 6.0, 3.5]
    });
    let path = std::env::temp_dir().join(format!("robonaut_glove_{}.json", std::process::id()));
    std::fs::write(&path, file.to_string()).unwrap();
    let robot = handeye::robot::Robot::load(&path).unwrap();
    std::fs::remove_file(&path).ok();
    robot
}

fn judge(world: &World, aim: &Params, pose: &SimPose, m: &Matched) -> FrameResult {
    let robot = world.robot;
    let stereo = *world.stereo();
    let k = stereo.intrinsics;
    let r = robot.fixture_radii[pose.target];
    let apparent = world
        .cfg
        .unmodeled
        .stereo
        .apparent(&stereo, &pose.fixture_eye());
    let (left, right) = m.shots.as_ref().unwrap();
    let crop = m.roi.crop;
    // The ball's silhouette (pixels whose ray meets the true ball) against the pixels that see it.
    let c = pose.fixture_eye();
    let (mut silhouette, mut seen) = (0usize, 0usize);
    let mut truth_map = handeye::depth::DepthMap::empty(k.width, k.height);
    for v in 0..k.height {
        for u in 0..k.width {
            let a = k.ray(u as f64, v as f64);
            let (aa, b, cc) = (a.dot(&a), a.dot(&c), c.dot(&c) - r * r);
            if b * b - aa * cc <= 0.0 {
                continue;
            }
            silhouette += 1;
            let (cu, cv) = (u as i64 - crop.u0 as i64, v as i64 - crop.v0 as i64);
            if cu < 0 || cv < 0 || cu >= crop.width as i64 || cv >= crop.height as i64 {
                continue;
            }
            let i = cv as usize * crop.width + cu as usize;
            if left.item[i] == Some(ItemKind::FixtureBall(pose.target)) {
                seen += 1;
                let z = m.depth.data[(v * k.width + u) as usize];
                truth_map.data[(v * k.width + u) as usize] = z;
            }
        }
    }
    // The right camera's share of its own silhouette of the ball.
    let cr = stereo.to_right(&c);
    let cr = if world.cfg.unmodeled.stereo.is_none() {
        cr
    } else {
        c
    };
    let (mut sil_r, mut seen_r) = (0usize, 0usize);
    for v in 0..crop.height {
        for u in 0..crop.width {
            let a = k.ray((u + crop.u0) as f64, (v + crop.v0) as f64);
            let (aa, b, cc) = (a.dot(&a), a.dot(&cr), cr.dot(&cr) - r * r);
            if b * b - aa * cc <= 0.0 {
                continue;
            }
            sil_r += 1;
            if right.item[v * crop.width + u] == Some(ItemKind::FixtureBall(pose.target)) {
                seen_r += 1;
            }
        }
    }
    let visible_right = seen_r as f64 / sil_r.max(1) as f64;
    let mut cfg = FinderConfig::for_camera(&stereo);
    if let Ok(f) = std::env::var("FLATTENING") {
        cfg.flattening = f.parse().unwrap();
    }
    if let Ok(f) = std::env::var("LAG") {
        cfg.vertical_lag_px = f.parse().unwrap();
    }
    let reference = fit::refine(&truth_map, &k, r, &apparent, &cfg).map(|f| f.center);
    let plain = FinderConfig {
        flattening: 0.0,
        vertical_lag_px: 0.0,
        ..cfg.clone()
    };
    let plain_reference = fit::refine(&truth_map, &k, r, &apparent, &plain).map(|f| f.center);
    let distractor = pose.distractor_eye.map(|d| {
        world
            .cfg
            .stereo
            .apparent(&world.cfg.unmodeled.stereo, &stereo, &d)
    });
    let seed = robot
        .rig
        .fixture_in_eye_of(aim, pose.target, pose.reading_arm(), &pose.reading_head)
        .unwrap();
    let found = match find_ball(&m.depth, &k, r, &seed, &cfg).unwrap() {
        Detection::Found { ball, .. } => Ok((ball.center, ball.covariance.unwrap())),
        Detection::NotFound { reason, .. } => Err(reason),
    };
    let wrong = matches!(&found, Ok((c, _)) if (c - apparent).norm() > 0.02);
    if (wrong || found == Err(NotFound::AmbiguousPeak)) && std::env::var("EXPLAIN").is_ok() {
        let what = match &found {
            Ok((c, _)) => format!("found {:.1} mm off", (c - apparent).norm() * 1e3),
            Err(_) => "ambiguous".into(),
        };
        println!("{} {what} (truth at {:.3?}):", pose.id, apparent);
        for c in handeye::detect::explain(&m.depth, &k, r, &seed, &cfg).unwrap() {
            let f = &c.fit;
            let cont = fit::continuation(&m.depth, &k, &f.center, r, 6.5, None);
            println!(
                "  {:6.1} mm from the truth: continuation {cont:.2}, votes {:.1}, support {:.2}, radius {:.2} +- {:.2} mm, {:.0} independent, {:?}",
                (f.center - apparent).norm() * 1e3,
                c.votes,
                f.support,
                f.free_radius.0 * 1e3,
                f.free_radius.1 * 1e3,
                f.independent,
                f.quality
            );
        }
    }
    FrameResult {
        visible: (seen as f64 / silhouette.max(1) as f64).min(visible_right),
        found,
        apparent,
        reference,
        pixels: crop.width * crop.height,
        distractor,
        plain_reference,
    }
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    if v.is_empty() {
        f64::NAN
    } else {
        v[v.len() / 2]
    }
}

fn summary(name: &str, res: &[FrameResult]) {
    let vis: Vec<&FrameResult> = res.iter().filter(|r| r.visible >= 0.8).collect();
    let found = vis.iter().filter(|r| r.found.is_ok()).count();
    let mut errs = Vec::new();
    let mut along = Vec::new();
    let mut nees = 0.0;
    let mut refs = Vec::new();
    let mut ref_along = Vec::new();
    for r in &vis {
        let ray = r.apparent.normalize();
        if let Ok((c, cov)) = &r.found {
            let e = c - r.apparent;
            errs.push(e.norm() * 1e3);
            along.push(e.dot(&ray) * 1e3);
            nees += self::nees(&e, cov);
        }
        if let Some(c) = r.reference {
            refs.push((c - r.apparent).norm() * 1e3);
            ref_along.push((c - r.apparent).dot(&ray) * 1e3);
        }
    }
    let wrong = vis
        .iter()
        .filter(|r| matches!(&r.found, Ok((c, _)) if (c - r.apparent).norm() > 0.02))
        .count();
    println!("{name}: {wrong} wrong balls");
    let reasons: Vec<String> = vis
        .iter()
        .filter_map(|r| r.found.as_ref().err().map(|e| format!("{e:?}")))
        .collect();
    if std::env::var("PERFRAME").is_ok() {
        for r in &vis {
            if let Ok((c, cov)) = &r.found {
                let e = c - r.apparent;
                let ray = r.apparent.normalize();
                let nees = self::nees(&e, cov);
                let e1 = Vector3::y().cross(&ray).normalize();
                let e2 = ray.cross(&e1);
                println!(
                    "  y shift {:+.2} px, x shift {:+.2} px; z {:.2} visible {:.2}: error {:.2} mm (along {:+.2}), NEES {:.1}, sd along {:.2} mm",
                    e.dot(&e2) * 525.0 / r.apparent.z,
                    e.dot(&e1) * 525.0 / r.apparent.z,
                    r.apparent.z,
                    r.visible,
                    e.norm() * 1e3,
                    e.dot(&ray) * 1e3,
                    nees,
                    (ray.transpose() * cov * ray)[(0, 0)].sqrt() * 1e3
                );
            }
        }
    }
    if std::env::var("COMPONENTS").is_ok() {
        // RMS error along and across the ray against the covariance's own sd there.
        let (mut ea, mut ex, mut sa, mut sx, mut n) = (0.0, 0.0, 0.0, 0.0, 0.0);
        for r in &vis {
            if let Ok((c, cov)) = &r.found {
                let ray = r.apparent.normalize();
                let e = c - r.apparent;
                let along = e.dot(&ray);
                ea += along * along;
                ex += (e - ray * along).norm_squared() / 2.0;
                sa += (ray.transpose() * cov * ray)[(0, 0)];
                sx += (cov.trace() - (ray.transpose() * cov * ray)[(0, 0)]) / 2.0;
                n += 1.0;
            }
        }
        let (mut mx, mut my, mut rx, mut ry) = (0.0, 0.0, 0.0, 0.0);
        for r in &vis {
            if let Ok((c, _)) = &r.found {
                let ray = r.apparent.normalize();
                let e1 = Vector3::y().cross(&ray).normalize();
                let e2 = ray.cross(&e1);
                let e = c - r.apparent;
                mx += e.dot(&e1);
                my += e.dot(&e2);
                rx += e.dot(&e1).powi(2);
                ry += e.dot(&e2).powi(2);
            }
        }
        println!(
            "  across: image x mean {:+.2} mm RMS {:.2}, image y mean {:+.2} mm RMS {:.2}",
            mx / n * 1e3,
            (rx / n).sqrt() * 1e3,
            my / n * 1e3,
            (ry / n).sqrt() * 1e3
        );
        println!(
            "  along: RMS error {:.2} mm, claimed {:.2} mm; across (per axis): {:.2} mm, claimed {:.2} mm",
            (ea / n).sqrt() * 1e3,
            (sa / n).sqrt() * 1e3,
            (ex / n).sqrt() * 1e3,
            (sx / n).sqrt() * 1e3
        );
    }
    println!(
        "{name}: {} frames, {} with >= 80 % of the ball in view, found {found}; median error {:.2} mm \
         (reference fit on the ball's true pixels {:.2} mm), mean along the ray {:+.2} mm (reference {:+.2}); \
         NEES {:.1} over {} dof; median crop {} px; not found: {reasons:?}",
        res.len(),
        vis.len(),
        median(errs.clone()),
        median(refs.clone()),
        along.iter().sum::<f64>() / along.len().max(1) as f64,
        ref_along.iter().sum::<f64>() / ref_along.len().max(1) as f64,
        nees,
        3 * errs.len(),
        median(res.iter().map(|r| r.pixels as f64).collect()),
    );
}

/// Prints the finder's statistics on matcher depth (`cargo test --release --test stereo_world --
/// --ignored --nocapture`).
#[test]
#[ignore]
fn study_the_finder_on_matcher_depth() {
    let t = std::time::Instant::now();
    let res = study("scenarios/robonaut_table1.json", "DS1", 1, 40, |_| {});
    println!("{:.1} s", t.elapsed().as_secs_f64());
    summary("Table 1 world, DS1, seed 1", &res);
    let calibrated = |w: &mut WorldConfig| {
        w.unmodeled.stereo = Default::default();
        if let Ok(a) = std::env::var("AMBIENT") {
            w.stereo.matcher.imaging.ambient = a.parse().unwrap();
        }
    };
    let res = study("scenarios/robonaut_table1.json", "DS1", 1, 40, calibrated);
    summary("Table 1 world, head as calibrated, DS1, seed 1", &res);
    let res = study("scenarios/robonaut_ideal.json", "DS1", 1, 40, |_| {});
    summary("ideal world, DS1, seed 1", &res);
    let res = study_with(
        "scenarios/robonaut_table1.json",
        "DS1",
        1,
        40,
        calibrated,
        Some(gloved()),
    );
    summary(
        "Table 1 world, head as calibrated, gloved hand, DS1, seed 1",
        &res,
    );
}

#[test]
#[ignore]
fn print_pose_depths() {
    let (sc, truth, aim) = table1_day1();
    let world = sc.world().unwrap();
    let (frames, _) = world
        .generate(&truth, &aim, 67, 1, "DS1", false, None)
        .unwrap();
    let mut z: Vec<f64> = frames.iter().map(|f| f.pose.fixture_eye().z).collect();
    z.sort_by(f64::total_cmp);
    println!(
        "{:?}",
        z.iter()
            .map(|v| (v * 100.0).round() / 100.0)
            .collect::<Vec<_>>()
    );
}

/// Prints the matcher's disparity error on a textured fronto-parallel plane against the true
/// disparity's fraction: the pixel locking and the noise the statistical model is refitted to
/// (`cargo test --release --test stereo_world measure_locking -- --ignored --nocapture`).
#[test]
#[ignore]
fn measure_locking() {
    use handeye::robot::Frame;
    use handeye::sim::photo::{shoot, Crop, Imaging};
    use handeye::sim::scene::{ClutterItem, Scene, SceneConfig};
    use handeye::stereo::{sgbm, SgbmParams};
    use nalgebra::Matrix3;
    let robot = handeye::robot::Robot::load(root("robots/robonaut_unit_a.json")).unwrap();
    let stereo = robot.stereo.unwrap();
    let k = stereo.intrinsics;
    let fb = k.fx * stereo.baseline;
    let truth = robot.params(None).unwrap().clone();
    let cam = Frame {
        rot: Matrix3::from_columns(&[
            Vector3::new(0.0, -1.0, 0.0),
            Vector3::new(0.0, 0.0, -1.0),
            Vector3::new(1.0, 0.0, 0.0),
        ]),
        pos: Vector3::new(6.0, 6.0, 6.0),
    };
    let right = Frame {
        pos: cam.pos + cam.rot * Vector3::new(stereo.baseline, 0.0, 0.0),
        ..cam
    };
    let imaging = Imaging {
        light_direction: [-1.0, 0.2, 0.3],
        ..Imaging::default()
    };
    let weak = std::env::var("WEAK").is_ok();
    let mut rows = Vec::new();
    for i in 0..80 {
        let d_true = 36.0 + i as f64 * 0.2618;
        let z = fb / d_true;
        let mut cfg = SceneConfig {
            clutter: vec![ClutterItem::Box {
                center_m: [6.0 + z + 0.005, 6.0, 6.0],
                half_extents_m: [0.005, 1.0, 1.0],
            }],
            ..SceneConfig::default()
        };
        if weak {
            cfg.texture.clutter = handeye::sim::scene::Texture::Weak;
        }
        let scene = Scene::new(&robot, &truth, &cfg).unwrap();
        let sg = SgbmParams {
            num_disparities: 64,
            ..SgbmParams::default()
        };
        let crop = Crop {
            u0: 320 - 100 - 64,
            v0: 240 - 60,
            width: 200 + 64,
            height: 120,
        };
        let l = shoot(&scene, &cam, &k, crop, &imaging, 100.0, (i as u64, 1, 0));
        let r = shoot(&scene, &right, &k, crop, &imaging, 100.0, (i as u64, 1, 1));
        let d = sgbm(&l.image, &r.image, &sg).unwrap();
        let mut errs = Vec::new();
        let mut n = 0;
        for v in 10..110 {
            for u in 74..254 {
                n += 1;
                if let Some(x) = d.get_px(u, v) {
                    errs.push(x - d_true);
                }
            }
        }
        let valid = errs.len() as f64 / n as f64;
        errs.sort_by(f64::total_cmp);
        let med = errs[errs.len() / 2];
        let mut dev: Vec<f64> = errs.iter().map(|e| (e - med).abs()).collect();
        dev.sort_by(f64::total_cmp);
        let sd = 1.4826 * dev[dev.len() / 2];
        rows.push((d_true.fract(), med, sd, valid));
    }
    let (mut ss, mut sc, mut n) = (0.0, 0.0, 0.0);
    for (phi, med, _, _) in &rows {
        let w = std::f64::consts::TAU * phi;
        ss += med * w.sin();
        sc += med * w.cos();
        n += 1.0;
    }
    let sds: Vec<f64> = rows.iter().map(|r| r.2).collect();
    for (phi, med, sd, valid) in &rows {
        println!("{phi:.3} {med:+.4} {sd:.4} {valid:.3}");
    }
    println!(
        "bias = {:+.4} sin(2 pi phi) {:+.4} cos(2 pi phi) + {:+.4}; median sd {:.4} px",
        2.0 * ss / n,
        2.0 * sc / n,
        rows.iter().map(|r| r.1).sum::<f64>() / n,
        median(sds)
    );
}

/// Prints the candidates of frames where the finder took the distractor for the fixture
/// (`cargo test --release --test stereo_world explain_wrong_balls -- --ignored --nocapture`).
#[test]
#[ignore]
fn explain_wrong_balls() {
    let sc = Scenario::load(std::path::Path::new(&root(
        "scenarios/robonaut_distractor_same_radius.json",
    )))
    .unwrap();
    for seed in 1..=3 {
        let sc = sc.for_seed(seed).unwrap();
        let world = sc.world().unwrap();
        let truth = sc.days["day1"].clone();
        let aim = sc.robot.params(Some("as_designed")).unwrap().clone();
        let (frames, _) = world
            .generate(&truth, &aim, 67, seed, "DS1", true, None)
            .unwrap();
        let stereo = *world.stereo();
        let k = stereo.intrinsics;
        let cfg = sc.finder();
        for f in &frames {
            let pose = &f.pose;
            let Some(d) = pose.distractor_eye else {
                continue;
            };
            let r = sc.robot.fixture_radii[0];
            let seedp = sc
                .robot
                .rig
                .fixture_in_eye_of(&aim, 0, pose.reading_arm(), &pose.reading_head)
                .unwrap();
            let map = f.depth.as_ref().unwrap();
            if let Ok(Detection::Found { ball, .. }) = find_ball(map, &k, r, &seedp, &cfg) {
                let app = world.cfg.stereo.apparent(
                    &world.cfg.unmodeled.stereo,
                    &stereo,
                    &pose.fixture_eye(),
                );
                let dd = world
                    .cfg
                    .stereo
                    .apparent(&world.cfg.unmodeled.stereo, &stereo, &d);
                if (ball.center - dd).norm() < (ball.center - app).norm() {
                    println!("seed {seed} pose {}: wrong ball", pose.id);
                    for c in handeye::detect::explain(map, &k, r, &seedp, &cfg).unwrap() {
                        let f = &c.fit;
                        println!(
                            "  {:6.1} mm from the fixture, {:6.1} from the distractor: support {:.2}, radius {:.2} +- {:.2} mm, {:.0} independent, {:?}",
                            (f.center - app).norm() * 1e3,
                            (f.center - dd).norm() * 1e3,
                            f.support,
                            f.free_radius.0 * 1e3,
                            f.free_radius.1 * 1e3,
                            f.independent,
                            f.quality,
                        );
                    }
                }
            }
        }
    }
}

/// What the finder must do on a real matcher's depth (the frames of seeds 2 and 3: the matcher
/// constants were measured on seed 1): found where at least 80 % of the ball is in view, never
/// the wrong ball, ambiguous only beside another ball of its radius, within 1.2 times the error of
/// a plain known-radius fit on exactly the ball's true pixels, unbiased along the ray to 0.5 mm,
/// and its covariance honest (the NEES of the frames in its 99 % chi-square interval).
fn check(name: &str, res: &[FrameResult], same_radius_rival: bool) {
    let vis: Vec<&FrameResult> = res.iter().filter(|r| r.visible >= 0.8).collect();
    assert!(
        vis.len() >= res.len() * 3 / 4,
        "{name}: {} of {} frames in view",
        vis.len(),
        res.len()
    );
    let r = 0.0381;
    let mut errors = Vec::new();
    let mut plain = Vec::new();
    let (mut along, mut found, mut ambiguous, mut beside) = (0.0, 0usize, 0usize, 0usize);
    let mut nees = Vec::new();
    for f in &vis {
        if let Some(c) = f.plain_reference {
            plain.push((c - f.apparent).norm());
        }
        if f.distractor.is_some() {
            beside += 1;
        }
        match &f.found {
            Ok((c, cov)) => {
                let e = c - f.apparent;
                assert!(
                    e.norm() < r,
                    "{name}: a centre {:.1} mm off: the wrong ball",
                    e.norm() * 1e3
                );
                found += 1;
                errors.push(e.norm());
                along += e.dot(&f.apparent.normalize());
                nees.push(self::nees(&e, cov));
            }
            Err(NotFound::AmbiguousPeak) => {
                assert!(
                    same_radius_rival && f.distractor.is_some(),
                    "{name}: ambiguous without a ball of the fixture's radius in view"
                );
                ambiguous += 1;
            }
            Err(other) => panic!("{name}: not found ({other:?}) with the ball in view"),
        }
    }
    if same_radius_rival {
        // Beside a ball of its own radius the finder says so (in about half the frames the
        // statistical world's same scenario gives) instead of guessing.
        assert!(
            ambiguous * 5 >= beside,
            "{name}: ambiguous in {ambiguous} of {beside} frames with the rival in view"
        );
        return;
    }
    assert!(
        found * 100 >= vis.len() * 95,
        "{name}: found {found} of {}",
        vis.len()
    );
    let (m, mp) = (median(errors.clone()), median(plain));
    assert!(
        m <= 1.2 * mp,
        "{name}: median error {:.2} mm against the plain fit's {:.2}",
        m * 1e3,
        mp * 1e3
    );
    let bias = along / found as f64;
    assert!(
        bias.abs() <= 5e-4,
        "{name}: bias along the ray {:+.2} mm",
        bias * 1e3
    );
    // The covariance is honest when each frame's NEES follows chi-square with 3 degrees of
    // freedom: its median over the frames lies in the 99 % interval of a sample median of that
    // many (the k-th order statistic of n uniforms is Beta(k, n + 1 - k)), and no more than 5 %
    // of frames are gross (beyond the 99.9 % point, 16.27): the matcher's own failures, which no
    // covariance describes and a calibration's outlier rejection takes out.
    use statrs::distribution::{Beta, ChiSquared, ContinuousCDF};
    let chi = ChiSquared::new(3.0).unwrap();
    let n = nees.len();
    let kth = (n + 1) as f64 / 2.0;
    let order = Beta::new(kth, n as f64 + 1.0 - kth).unwrap();
    let (lo, hi) = (
        chi.inverse_cdf(order.inverse_cdf(0.005)),
        chi.inverse_cdf(order.inverse_cdf(0.995)),
    );
    let gross = nees.iter().filter(|&&x| x > chi.inverse_cdf(0.999)).count();
    let med_nees = median(nees.clone());
    println!(
        "{name}: found {found} of {}, median error {:.2} mm (plain fit on the true pixels {:.2}), bias {:+.2} mm, median NEES {med_nees:.2} in {lo:.2}-{hi:.2}, {gross} gross",
        vis.len(),
        m * 1e3,
        mp * 1e3,
        bias * 1e3
    );
    assert!(
        (lo..=hi).contains(&med_nees),
        "{name}: median NEES {med_nees:.2} outside {lo:.2}-{hi:.2}"
    );
    assert!(gross * 20 <= n, "{name}: {gross} of {n} frames gross");
}

#[test]
fn the_finder_survives_a_real_matcher() {
    let calibrated = |w: &mut WorldConfig| w.unmodeled.stereo = Default::default();
    let (mut hand, mut glove) = (Vec::new(), Vec::new());
    for seed in [2, 3] {
        hand.extend(study(
            "scenarios/robonaut_table1.json",
            "DS1",
            seed,
            40,
            calibrated,
        ));
        glove.extend(study_with(
            "scenarios/robonaut_table1.json",
            "DS1",
            seed,
            40,
            calibrated,
            Some(gloved()),
        ));
    }
    check("the hand, seeds 2-3", &hand, false);
    // The statistical model refitted to the matcher says what the matcher's depth does to the
    // finder, on the same poses: its median error within 30 %, its bias within 0.3 mm, both found.
    let (m, b, _, f) = statistical(
        "scenarios/robonaut_table1.json",
        "DS1",
        &[2, 3],
        40,
        &handeye::sim::stereo::StereoNoise::opencv_sgbm(),
    );
    let vis: Vec<&FrameResult> = hand.iter().filter(|r| r.visible >= 0.8).collect();
    let errs: Vec<f64> = vis
        .iter()
        .filter_map(|r| r.found.as_ref().ok().map(|(c, _)| (c - r.apparent).norm()))
        .collect();
    let bias = vis
        .iter()
        .filter_map(|r| {
            r.found
                .as_ref()
                .ok()
                .map(|(c, _)| (c - r.apparent).dot(&r.apparent.normalize()))
        })
        .sum::<f64>()
        / errs.len() as f64;
    let mm = median(errs);
    println!(
        "the statistical model, seeds 2-3: median error {:.2} mm (matcher {:.2}), bias {:+.2} mm (matcher {:+.2}), found {:.0} %",
        m * 1e3,
        mm * 1e3,
        b * 1e3,
        bias * 1e3,
        f * 100.0
    );
    assert!(
        (m / mm - 1.0).abs() <= 0.3,
        "statistical {m} against the matcher's {mm}"
    );
    assert!((b - bias).abs() <= 3e-4, "bias {b} against {bias}");
    assert!(f >= 0.95);
    check("a gloved fist, seeds 2-3", &glove, false);
    let res = study(
        "scenarios/robonaut_distractor_same_radius.json",
        "DS1",
        2,
        40,
        calibrated,
    );
    check("a second ball of the fixture's radius, seed 2", &res, true);
}

#[test]
#[ignore]
fn study_seed() {
    let seed: u64 = std::env::var("SEED")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(2);
    let calibrated = |w: &mut WorldConfig| w.unmodeled.stereo = Default::default();
    let res = study(
        "scenarios/robonaut_table1.json",
        "DS1",
        seed,
        40,
        calibrated,
    );
    summary(&format!("hand, seed {seed}"), &res);
    let res = study_with(
        "scenarios/robonaut_table1.json",
        "DS1",
        seed,
        40,
        calibrated,
        Some(gloved()),
    );
    summary(&format!("glove, seed {seed}"), &res);
}

#[test]
#[ignore]
fn study_distractor() {
    let calibrated = |w: &mut WorldConfig| w.unmodeled.stereo = Default::default();
    let res = study(
        "scenarios/robonaut_distractor_same_radius.json",
        "DS1",
        2,
        40,
        calibrated,
    );
    for r in &res {
        if r.found == Err(NotFound::AmbiguousPeak) && r.distractor.is_none() {
            println!("ambiguous with no distractor: visible {:.2}", r.visible);
        }
    }
}

#[test]
#[ignore]
fn study_jpl() {
    for seed in 1..=8 {
        let res = study("scenarios/jpl_table6.json", "pool", seed, 100, |_| {});
        summary(&format!("JPL, pool, seed {seed}"), &res);
    }
}

/// The finder's errors on the statistical model's depth (the same poses as `study`): median error,
/// mean bias along the ray, median NEES, found share.
fn statistical(
    scenario: &str,
    dataset: &str,
    seeds: &[u64],
    n: usize,
    noise: &handeye::sim::stereo::StereoNoise,
) -> (f64, f64, f64, f64) {
    let (mut errs, mut along, mut nees, mut found, mut total) = (Vec::new(), 0.0, Vec::new(), 0, 0);
    for &seed in seeds {
        let mut sc = Scenario::load(std::path::Path::new(&root(scenario)))
            .unwrap()
            .for_seed(seed)
            .unwrap();
        sc.file.world.unmodeled.stereo = Default::default();
        sc.file.world.stereo = noise.clone();
        let world = sc.world().unwrap();
        let (truth, aim) = truth_and_aim(&sc, dataset);
        let (frames, _) = world
            .generate(&truth, &aim, n, seed, dataset, true, None)
            .unwrap();
        let stereo = *world.stereo();
        let k = stereo.intrinsics;
        let cfg = FinderConfig::for_camera(&stereo);
        for f in &frames {
            let pose = &f.pose;
            let r = sc.robot.fixture_radii[0];
            let seedp = sc
                .robot
                .rig
                .fixture_in_eye_of(&aim, 0, pose.reading_arm(), &pose.reading_head)
                .unwrap();
            total += 1;
            if let Ok(Detection::Found { ball, .. }) =
                find_ball(f.depth.as_ref().unwrap(), &k, r, &seedp, &cfg)
            {
                let c = pose.fixture_eye();
                let e = ball.center - c;
                if e.norm() > r {
                    continue;
                }
                found += 1;
                errs.push(e.norm());
                along += e.dot(&c.normalize());
                nees.push(self::nees(&e, &ball.covariance.unwrap()));
            }
        }
    }
    (
        median(errs),
        along / found as f64,
        median(nees),
        found as f64 / total as f64,
    )
}

#[test]
#[ignore]
fn study_statistical() {
    let sigma: f64 = std::env::var("SIGMA")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(0.08);
    let noise = handeye::sim::stereo::StereoNoise {
        disparity_sigma_px: sigma,
        ..handeye::sim::stereo::StereoNoise::opencv_sgbm()
    };
    let (m, b, nees, f) = statistical("scenarios/robonaut_table1.json", "DS1", &[1], 40, &noise);
    println!("statistical sigma {sigma}: median error {:.2} mm, bias {:+.2} mm, median NEES {nees:.2}, found {:.0} %", m * 1e3, b * 1e3, f * 100.0);
}

/// Writes the README's figure of the rendered head (`fixtures/readme/stereo_head.png`): one pose of
/// Table 1's world, the left and right images of the crop the head matches, the matcher's depth,
/// and that depth with the true ball (white), the model's prediction (blue) and the finder's ball
/// (red) (`cargo test --release --test stereo_world write_readme_figure -- --ignored`).
#[test]
#[ignore]
fn write_readme_figure() {
    use handeye::report::figures::Rgb;
    let (sc, truth, aim) = table1_day1();
    let world = sc.world().unwrap();
    let (frames, _) = world
        .generate(&truth, &aim, 8, 1, "DS1", false, None)
        .unwrap();
    let poses: Vec<(usize, SimPose)> = frames.into_iter().map(|f| f.pose).enumerate().collect();
    let matched = world
        .matched_frames(&truth, &aim, &poses[3..4], 1, "DS1")
        .unwrap();
    let (pose, m) = &matched[0];
    let (l, r) = m.shots.as_ref().unwrap();
    let stereo = *world.stereo();
    let k = stereo.intrinsics;
    let crop = m.roi.crop;
    let kc = handeye::sim::photo::Crop::intrinsics(&crop, &k);
    let radius = sc.robot.fixture_radii[0];
    let seed = sc
        .robot
        .rig
        .fixture_in_eye_of(&aim, 0, pose.reading_arm(), &pose.reading_head)
        .unwrap();
    let cfg = FinderConfig::for_camera(&stereo);
    let found = find_ball(&m.depth, &k, radius, &seed, &cfg).unwrap();
    let app = world
        .cfg
        .stereo
        .apparent(&world.cfg.unmodeled.stereo, &stereo, &pose.fixture_eye());
    // The depth of the crop alone.
    let mut depth = handeye::depth::DepthMap::empty(crop.width as u32, crop.height as u32);
    for v in 0..crop.height {
        for u in 0..crop.width {
            depth.data[v * crop.width + u] =
                m.depth.data[(v + crop.v0) * k.width as usize + u + crop.u0];
        }
    }
    let (mut dimg, _) = Rgb::from_depth_around(&depth, Some(app.z));
    let plain = Rgb::from_depth_around(&depth, Some(app.z)).0;
    dimg.ball(&kc, &app, radius, [255, 255, 255]);
    dimg.ball(&kc, &seed, radius, [60, 120, 255]);
    if let Some(c) = found.center() {
        dimg.ball(&kc, &c, radius, [255, 40, 40]);
    }
    let (w, h) = (crop.width, crop.height);
    let mut out = Rgb::new(2 * w as u32 + 4, 2 * h as u32 + 4);
    let grey = |img: &handeye::stereo::GrayImage, out: &mut Rgb, ox: usize, oy: usize| {
        for v in 0..h {
            for u in 0..w {
                let g = img.data[v * w + u];
                out.put((u + ox) as i64, (v + oy) as i64, [g, g, g]);
            }
        }
    };
    grey(&l.image, &mut out, 0, 0);
    grey(&r.image, &mut out, w + 4, 0);
    for (img, ox) in [(&plain, 0), (&dimg, w + 4)] {
        for v in 0..h {
            for u in 0..w {
                let i = (v * w + u) * 3;
                out.put(
                    (u + ox) as i64,
                    (v + h + 4) as i64,
                    [img.data[i], img.data[i + 1], img.data[i + 2]],
                );
            }
        }
    }
    out.write_png(&std::path::PathBuf::from(root(
        "fixtures/readme/stereo_head.png",
    )))
    .unwrap();
    println!(
        "pose {}: crop {}x{} at ({}, {}), disparities {}..{}, ball at {:.3} m, found {:.2} mm off",
        pose.id,
        w,
        h,
        crop.u0,
        crop.v0,
        m.roi.min_disparity,
        m.roi.min_disparity + m.roi.num_disparities,
        app.z,
        found.center().map_or(f64::NAN, |c| (c - app).norm() * 1e3)
    );
}

/// The frame cache returns the frames themselves: a world rendered with the cache, again from it,
/// and without it give the same depth maps to the bit.
#[test]
fn cached_frames_are_the_frames() {
    let dir = std::env::temp_dir().join(format!("handeye-cache-test-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let (mut sc, truth, aim) = table1_day1();
    sc.file.world.stereo.model = StereoModel::Matcher;
    let run = |cache: bool| {
        let world = sc
            .world()
            .unwrap()
            .with_frame_cache(cache.then(|| dir.clone()));
        let (frames, _) = world
            .generate(&truth, &aim, 4, 7, "DS1", true, None)
            .unwrap();
        frames
            .into_iter()
            .map(|f| {
                f.depth
                    .unwrap()
                    .data
                    .iter()
                    .map(|z| z.to_bits())
                    .collect::<Vec<u32>>()
            })
            .collect::<Vec<_>>()
    };
    let fresh = run(false);
    let stored = run(true);
    let files = std::fs::read_dir(&dir).unwrap().count();
    let read = run(true);
    assert_eq!(files, 4, "one file per frame");
    assert_eq!(fresh, stored);
    assert_eq!(fresh, read);
    std::fs::remove_dir_all(&dir).ok();
}

/// Where the finder's covariance falls short on matcher depth: for the ideal world's frames (no
/// stereo error, no unmodeled error), each found centre's error split along the ray and across
/// it, each against its share of the covariance, and the along-ray excess as a disparity error
/// common to the whole ball (`sigma_d = (e_a^2 - u'Cu) (f B / z^2)^2`, its mean and median)
/// (`cargo test --release --test stereo_world nees_decomposition -- --ignored --nocapture`).
#[test]
#[ignore]
fn nees_decomposition() {
    let file = "scenarios/studies/robonaut_ideal_matcher.json";
    let sc = Scenario::load(std::path::Path::new(&root(file))).unwrap();
    let st = *sc.world().unwrap().stereo();
    let fb = st.intrinsics.fx * st.baseline;
    for seed in [1u64, 2] {
        let res = study(file, "DS1", seed, 67, |_| {});
        let (mut nees, mut along, mut across, mut excess) = (vec![], vec![], vec![], vec![]);
        let mut errs: Vec<Vector3<f64>> = vec![];
        let mut pix: Vec<(f64, f64)> = vec![];
        for f in res.iter().filter(|r| r.visible >= 0.8) {
            let Ok((c, cov)) = &f.found else { continue };
            let e = c - f.apparent;
            let u = f.apparent.normalize();
            let ea = e.dot(&u);
            let va = (u.transpose() * cov * u)[(0, 0)];
            let ep = e - u * ea;
            let vp = cov.trace() - va;
            nees.push(self::nees(&e, cov));
            along.push(ea * ea / va);
            across.push(ep.norm_squared() / vp);
            let z = f.apparent.norm();
            excess.push((ea * ea - va) * (fb / (z * z)).powi(2));
            errs.push(e);
            // The error as an image offset (px): across the ray, over the depth.
            let zc = f.apparent.z;
            pix.push((
                st.intrinsics.fx * (c.x / c.z - f.apparent.x / zc),
                st.intrinsics.fy * (c.y / c.z - f.apparent.y / zc),
            ));
        }
        // The mean error in the camera frame (x right, y down, z forward) and in pixels, with
        // standard errors: a systematic offset the calibration cannot average away.
        let n = errs.len() as f64;
        let m: Vector3<f64> = errs.iter().sum::<Vector3<f64>>() / n;
        let se: Vector3<f64> = errs
            .iter()
            .map(|e| (e - m).component_mul(&(e - m)))
            .sum::<Vector3<f64>>()
            .map(|v| (v / (n - 1.0) / n).sqrt());
        let (mu, mv) = (
            pix.iter().map(|p| p.0).sum::<f64>() / n,
            pix.iter().map(|p| p.1).sum::<f64>() / n,
        );
        let (su, sv) = (
            (pix.iter().map(|p| (p.0 - mu).powi(2)).sum::<f64>() / (n - 1.0) / n).sqrt(),
            (pix.iter().map(|p| (p.1 - mv).powi(2)).sum::<f64>() / (n - 1.0) / n).sqrt(),
        );
        println!(
            "seed {seed}: mean error x {:+.3} +- {:.3}, y {:+.3} +- {:.3}, z {:+.3} +- {:.3} mm; in the image u {:+.3} +- {:.3}, v {:+.3} +- {:.3} px",
            m.x * 1e3, se.x * 1e3, m.y * 1e3, se.y * 1e3, m.z * 1e3, se.z * 1e3, mu, su, mv, sv
        );
        let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
        println!(
            "seed {seed}: {} frames; NEES mean {:.2} median {:.2} (chi2(3): 3, 2.37); along-ray e^2/var mean {:.2} median {:.2} (1, 0.45); across e^2/var mean {:.2} median {:.2} (1, ~0.69); common disparity excess: mean {:.4} px^2 (sd {:.3} px), median {:.4} px^2",
            nees.len(),
            mean(&nees),
            median(nees.clone()),
            mean(&along),
            median(along.clone()),
            mean(&across),
            median(across.clone()),
            mean(&excess),
            mean(&excess).max(0.0).sqrt(),
            median(excess.clone()),
        );
    }
}

/// The world renders and matches only the rectangle of the pixels whose point lies in the
/// finder's prune sphere (`culled_roi`), not the whole image as a real head does. What that may
/// change is what any crop changes near its edges (the block sums and the paths start there, the
/// speckle filter sees regions cut). On 40 of Table 1's day-1 frames (the head calibrated, so that
/// the finder's error is its own), against the whole image matched with the same settings: the
/// finder's answer is the same wherever it fails (and why), and where it is found the crop's
/// moves of its centre add at most 1 % to the finder's error variance (their RMS at most a tenth
/// of the finder's RMS error against the apparent ball) and shift its mean along the ray by at
/// most a tenth of the 0.5 mm bias the finder is allowed on matcher depth.
#[test]
fn the_culled_crop_matches_as_the_whole_image_does() {
    use handeye::base::rng;
    use handeye::sim::matcher::{culled_roi, full_roi, match_frame, roi};
    let (mut sc, truth, aim) = table1_day1();
    sc.file.world.stereo.model = StereoModel::Matcher;
    sc.file.world.unmodeled.stereo = Default::default();
    let world = sc.world().unwrap();
    let seed = 1;
    let (frames, _) = world
        .generate(&truth, &aim, 40, seed, "DS1", false, None)
        .unwrap();
    let mut scene = world.scene(&truth).unwrap();
    let cfg = &world.cfg.stereo.matcher;
    let stereo = *world.stereo();
    let k = stereo.intrinsics;
    let finder = FinderConfig::for_camera(&stereo);
    let (mut area, mut area_culled, mut sizes) = (0usize, 0usize, Vec::new());
    let (mut moves, mut along, mut errors) = (Vec::new(), 0.0, Vec::new());
    for (i, f) in frames.into_iter().enumerate() {
        let mut pose = f.pose;
        let (cam, right) = world
            .stage(&mut scene, &truth, &mut pose, seed, "DS1", i)
            .unwrap();
        let seeds = world.predicted_balls(&aim, &pose);
        let frame_id = rng::mix(rng::stream_key("DS1") ^ rng::mix(i as u64));
        let depth = |r| {
            match_frame(
                &scene,
                &cam,
                &right,
                &stereo,
                r,
                cfg,
                (seed, frame_id),
                false,
            )
            .unwrap()
            .depth
        };
        let culled = culled_roi(&scene, &cam, &stereo, &seeds, cfg).unwrap();
        area += roi(&stereo, &seeds, cfg).map_or(0, |r| r.crop.width * r.crop.height);
        area_culled += culled.crop.width * culled.crop.height;
        sizes.push((culled.crop.width, culled.crop.height));
        let target = world
            .robot
            .rig
            .fixture_in_eye_of(&aim, pose.target, pose.reading_arm(), &pose.reading_head)
            .unwrap();
        let r = world.robot.fixture_radii[pose.target];
        let answer =
            |d: &handeye::depth::DepthMap| match find_ball(d, &k, r, &target, &finder).unwrap() {
                Detection::Found { ball, .. } => Ok(ball.center),
                Detection::NotFound { reason, .. } => Err(reason),
            };
        let apparent = world
            .cfg
            .unmodeled
            .stereo
            .apparent(&stereo, &pose.fixture_eye());
        match (
            answer(&depth(full_roi(&stereo, cfg))),
            answer(&depth(culled)),
        ) {
            (Ok(a), Ok(b)) => {
                moves.push((a - b).norm());
                along += (b - a).dot(&a.normalize());
                errors.push((a - apparent).norm());
            }
            (a, b) => assert_eq!(
                a.err(),
                b.err(),
                "pose {}: the finder's answer changed with the crop",
                pose.id
            ),
        }
    }
    let rms = |v: &[f64]| (v.iter().map(|x| x * x).sum::<f64>() / v.len() as f64).sqrt();
    let along = along / moves.len() as f64;
    println!(
        "{} frames found: the culled crop is {:.0} % of the sphere's rectangle (median {} x {} px); the finder's \
         centre moves against the whole image: median {:.4} mm, largest {:.3} mm, RMS {:.3} mm \
         (its own RMS error {:.2} mm), mean along the ray {along:+.4e} m",
        moves.len(),
        100.0 * area_culled as f64 / area as f64,
        median(sizes.iter().map(|s| s.0 as f64).collect()),
        median(sizes.iter().map(|s| s.1 as f64).collect()),
        median(moves.clone()) * 1e3,
        moves.iter().cloned().fold(0.0, f64::max) * 1e3,
        rms(&moves) * 1e3,
        rms(&errors) * 1e3,
    );
    assert!(moves.len() >= 36, "found on {} of 40", moves.len());
    assert!(rms(&moves) <= 0.1 * rms(&errors));
    assert!(along.abs() <= 0.05e-3);
}

/// The world's own frames (generated with depth: the images are rendered without what each pixel
/// truly sees, which only checks keep) are the frames `matched_frames` renders with it: the same
/// depth maps bit for bit, on four of Table 1's day-1 poses. Fails if the two paths render or
/// match differently (a different crop, noise key or image).
#[test]
fn the_worlds_frames_are_the_frames_the_checks_see() {
    let (sc, truth, aim) = table1_day1();
    let world = sc.world().unwrap();
    let (frames, _) = world
        .generate(&truth, &aim, 4, 1, "DS1", true, None)
        .unwrap();
    let poses: Vec<(usize, SimPose)> = frames.iter().map(|f| f.pose.clone()).enumerate().collect();
    let matched = world
        .matched_frames(&truth, &aim, &poses, 1, "DS1")
        .unwrap();
    for (f, (_, m)) in frames.iter().zip(&matched) {
        let depth = f.depth.as_ref().unwrap();
        assert!(m.shots.is_some());
        assert!(depth.valid_count() > 1000, "pose {}: no depth", f.pose.id);
        let same = depth
            .data
            .iter()
            .zip(&m.depth.data)
            .all(|(a, b)| a.to_bits() == b.to_bits());
        assert!(same, "pose {}: the depth maps differ", f.pose.id);
    }
}
