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
    /// Share of the ball's silhouette the left camera sees.
    visible: f64,
    /// The finder's answer: centre and covariance, or why not.
    found: Result<(Vector3<f64>, nalgebra::Matrix3<f64>), NotFound>,
    /// The ball as the depth map shows it (the true ball through the head's calibration error).
    apparent: Vector3<f64>,
    /// The known-radius fit on exactly the ball's true pixels (None: too few).
    reference: Option<Vector3<f64>>,
    /// Pixels of the crop matched.
    pixels: usize,
}

/// The frames of `n` poses of a scenario's dataset, rendered and matched, and the finder on each.
fn study(
    scenario: &str,
    dataset: &str,
    seed: u64,
    n: usize,
    edit: impl Fn(&mut WorldConfig),
) -> Vec<FrameResult> {
    let mut sc = Scenario::load(std::path::Path::new(&root(scenario)))
        .unwrap()
        .for_seed(seed)
        .unwrap();
    edit(&mut sc.file.world);
    sc.file.world.stereo.model = StereoModel::Matcher;
    let world = sc.world().unwrap();
    let spec = sc
        .file
        .datasets
        .iter()
        .find(|d| d.name == dataset)
        .unwrap()
        .clone();
    let truth = sc.days[&spec.day].clone();
    let AimWith::Set(set) = &spec.aim_with else {
        panic!("{dataset} is aimed with another experiment's result");
    };
    let aim = sc.robot.params(Some(set)).unwrap().clone();
    let (frames, _) = world
        .generate(&truth, &aim, n, seed, &spec.name, false, None)
        .unwrap();
    let poses: Vec<(usize, SimPose)> = frames.into_iter().map(|f| f.pose).enumerate().collect();
    let matched = world
        .matched_frames(&truth, &aim, &poses, seed, &spec.name)
        .unwrap();
    poses
        .iter()
        .zip(&matched)
        .map(|((_, pose), m)| judge(&world, &aim, pose, m))
        .collect()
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
    let (left, _) = m.shots.as_ref().unwrap();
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
    let cfg = FinderConfig::for_camera(&stereo);
    let reference = fit::refine(&truth_map, &k, r, &apparent, &cfg).map(|f| f.center);
    let seed = robot
        .rig
        .fixture_in_eye_of(aim, pose.target, pose.reading_arm(), &pose.reading_head)
        .unwrap();
    let found = match find_ball(&m.depth, &k, r, &seed, &cfg).unwrap() {
        Detection::Found { ball, .. } => Ok((ball.center, ball.covariance.unwrap())),
        Detection::NotFound { reason, .. } => Err(reason),
    };
    FrameResult {
        visible: seen as f64 / silhouette.max(1) as f64,
        found,
        apparent,
        reference,
        pixels: crop.width * crop.height,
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
            nees += (e.transpose() * cov.try_inverse().unwrap() * e)[(0, 0)];
        }
        if let Some(c) = r.reference {
            refs.push((c - r.apparent).norm() * 1e3);
            ref_along.push((c - r.apparent).dot(&ray) * 1e3);
        }
    }
    let reasons: Vec<String> = vis
        .iter()
        .filter_map(|r| r.found.as_ref().err().map(|e| format!("{e:?}")))
        .collect();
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
    let res = study("scenarios/robonaut_ideal.json", "DS1", 1, 40, |_| {});
    summary("ideal world, DS1, seed 1", &res);
}

#[test]
#[ignore]
fn print_pose_depths() {
    let sc = Scenario::load(std::path::Path::new(&root(
        "scenarios/robonaut_table1.json",
    )))
    .unwrap();
    let world = sc.world().unwrap();
    let truth = sc.days["day1"].clone();
    let aim = sc.robot.params(Some("as_designed")).unwrap().clone();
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
