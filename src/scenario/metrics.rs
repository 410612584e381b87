//! Metrics referenced to the truth, which only the simulation knows: where the ball really is,
//! what the parameters really are, how noisy the stereo head really is. The paper could only
//! measure the residual between vision and kinematics; a finder bias hides there (the calibration
//! absorbs it), but not in these. Only evaluation and reports call this module.

pub use super::record::{FinderErrors, FloorRatio, Nees};
use super::{Scenario, SimDataset};
use crate::calib::{Calibration, Observation};
use crate::robot::{Params, Robot};
use crate::sim::SimPose;
use nalgebra::{Matrix3, Vector3};
use rayon::prelude::*;
use std::collections::BTreeMap;

/// Mean distance between where `params` predicts the ball at each pose's readings and where the
/// ball truly is (left camera frame), m: the error a visually guided grasp would have.
pub fn workspace_error(robot: &Robot, params: &Params, poses: &[SimPose]) -> f64 {
    let Ok(prep) = robot.rig.prepare(params) else {
        return f64::NAN;
    };
    let d: f64 = poses
        .iter()
        .map(|p| {
            robot
                .rig
                .prepare_pose_of(p.target, p.reading_arm(), &p.reading_head)
                .map(|pose| (prep.fixture_in_eye_at(&pose) - p.fixture_eye()).norm())
                .unwrap_or(f64::NAN)
        })
        .sum();
    d / poses.len().max(1) as f64
}

/// Mean distance between where `params` puts the ball in the body frame (the arm chain alone, at
/// the readings) and where it truly is there (the true camera at the physical head angles, then
/// the true ball in it), m: what a grasp planned in the body frame would miss by. Unlike
/// [`workspace_error`] it does not cancel an error the arm and the head share, such as every
/// length scaled by the stereo head's depth scale.
pub fn workspace_body_error(
    robot: &Robot,
    params: &Params,
    truth: &Params,
    poses: &[SimPose],
) -> f64 {
    let (Ok(prep), Ok(true_prep)) = (robot.rig.prepare(params), robot.rig.prepare(truth)) else {
        return f64::NAN;
    };
    let d: f64 = poses
        .iter()
        .map(|p| {
            let model = prep.fixture_in_body_of(p.target, p.reading_arm());
            let cam = true_prep.camera_pose(&p.physical_head);
            match (model, cam) {
                (Ok(m), Ok(c)) => (m - c.transform_point(&p.fixture_eye())).norm(),
                _ => f64::NAN,
            }
        })
        .sum();
    d / poses.len().max(1) as f64
}

/// RMS over the DH lengths (every chain's `d` and `a` that the truth or `params` has non-zero)
/// of `params - truth`, m: how far a calibration's link lengths are from the real arm's.
pub fn length_error(robot: &Robot, params: &Params, truth: &Params) -> f64 {
    let ks: Vec<usize> = robot
        .rig
        .layout()
        .iter()
        .enumerate()
        .filter(|(k, i)| {
            matches!(
                i.role,
                crate::robot::ParamRole::Dh {
                    field: crate::robot::DhField::D | crate::robot::DhField::A,
                    ..
                }
            ) && (truth[*k].abs() > 1e-12 || params[*k].abs() > 1e-12)
        })
        .map(|(k, _)| k)
        .collect();
    let ss: f64 = ks.iter().map(|&k| (params[k] - truth[k]).powi(2)).sum();
    (ss / ks.len().max(1) as f64).sqrt()
}

/// The median of a chi-square with 3 degrees of freedom.
const CHI2_3_MEDIAN: f64 = 2.365_973_884;

fn quantile(sorted: &[f64], q: f64) -> f64 {
    super::stats::quantile(sorted, q)
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    quantile(&v, 0.5)
}

/// One found centre against the truth.
struct FrameError {
    /// Found minus the apparent centre (the ball as the depth map shows it), m.
    e: Vector3<f64>,
    /// Its component along the view ray, m.
    along: f64,
    /// Its components across the ray (the ray's image-aligned basis), m.
    across: (f64, f64),
    /// Distance of the found centre from the true centre, m.
    total: f64,
    /// The inverse of the bound's covariance, and the ray's direction.
    bound: Option<(Matrix3<f64>, Vector3<f64>)>,
    /// The apparent centre's depth, m.
    z: f64,
    /// Whether it is nearer the distractor than the fixture (None without one).
    wrong: Option<bool>,
    /// `e^T C^-1 e` with C the covariance the finder reported (None without one).
    reported: Option<f64>,
}

/// The finder's errors on a dataset's found centres.
pub fn finder_errors(
    sc: &Scenario,
    data: &SimDataset,
    obs: &[Observation],
) -> Option<FinderErrors> {
    let stereo = sc.robot.stereo?;
    let world = &sc.file.world;
    let k = stereo.intrinsics;
    let fb = k.fx * stereo.baseline;
    let correlated = |z: f64| z * z * world.stereo.disparity_sigma_px / fb;
    let white = |z: f64| z * z * world.stereo.quantization_px / 12f64.sqrt() / fb;
    let max_incidence = sc.finder().max_incidence_deg;
    let calib_error = world.unmodeled.effective().stereo;
    // Each frame under the id of every observation it can give (`POSE:ARM` with several arms).
    let rig = &sc.robot.rig;
    let frames: BTreeMap<String, &crate::sim::SimFrame> = data
        .frames
        .iter()
        .flat_map(|f| {
            (0..rig.n_arms()).map(move |a| (rig.observation_id(&f.pose.id, a), f.as_ref()))
        })
        .collect();
    let per: Vec<FrameError> = obs
        .par_iter()
        .filter_map(|o| {
            let f = frames.get(&o.id)?;
            let truth = f.pose.arms.get(o.arm)?.fixture_eye;
            let app = world.stereo.apparent(&calib_error, &stereo, &truth);
            let e = o.measured - app;
            let ray = app.normalize();
            // Across the ray: x right, y down in the image, both perpendicular to the ray.
            let e1 = Vector3::y().cross(&ray).normalize();
            let e2 = ray.cross(&e1);
            // The bound needs the noise model the depth was made with: the statistical one's.
            let statistical = world.stereo.model == crate::sim::stereo::StereoModel::Statistical;
            let bound = f.depth.as_ref().filter(|_| statistical).and_then(|map| {
                let r = sc.robot.fixture_radii[o.arm] * app.z / truth.z;
                let (c, n) = crate::detect::crb::ls_covariance(
                    map,
                    &k,
                    &app,
                    r,
                    max_incidence,
                    &correlated,
                    &white,
                    world.stereo.window_px,
                )?;
                (n >= 10).then_some(())?;
                c.try_inverse().map(|inv| (inv, ray))
            });
            let wrong = f.pose.distractor_eye.map(|d| {
                let d = world.stereo.apparent(&calib_error, &stereo, &d);
                (o.measured - d).norm() < (o.measured - app).norm()
            });
            Some(FrameError {
                e,
                along: e.dot(&ray),
                across: (e.dot(&e1), e.dot(&e2)),
                total: (o.measured - truth).norm(),
                bound,
                z: app.z,
                wrong,
                reported: o
                    .covariance
                    .and_then(|c| c.try_inverse())
                    .map(|inv| (e.transpose() * inv * e)[0]),
            })
        })
        .collect();
    if per.is_empty() {
        return None;
    }
    let mut dist: Vec<f64> = per.iter().map(|p| p.e.norm()).collect();
    dist.sort_by(f64::total_cmp);
    let along: Vec<f64> = per.iter().map(|p| p.along).collect();
    let med_along = median(along.clone());
    let mad = median(along.iter().map(|a| (a - med_along).abs()).collect());
    let across = (
        median(per.iter().map(|p| p.across.0).collect()),
        median(per.iter().map(|p| p.across.1).collect()),
    );
    let quad = |e: &Vector3<f64>, inv: &Matrix3<f64>| (e.transpose() * inv * e)[0];
    let whitened: Vec<f64> = per
        .iter()
        .filter_map(|p| p.bound.map(|(inv, _)| quad(&p.e, &inv)))
        .collect();
    // Gross errors are a frame's own: the dataset's common bias along the rays taken out first
    // (a stereo head's scale error moves every centre along its ray).
    let gross: Vec<f64> = per
        .iter()
        .filter_map(|p| {
            p.bound
                .map(|(inv, ray)| quad(&(p.e - ray * med_along), &inv))
        })
        .collect();
    let fraction = |v: &[f64], limit: f64| {
        if v.is_empty() {
            f64::NAN
        } else {
            v.iter().filter(|w| **w > limit).count() as f64 / v.len() as f64
        }
    };
    let wrong: Vec<bool> = per.iter().filter_map(|p| p.wrong).collect();
    Some(FinderErrors {
        found: per.len(),
        median_mm: quantile(&dist, 0.5) * 1e3,
        p95_mm: quantile(&dist, 0.95) * 1e3,
        bias_along_mm: med_along * 1e3,
        sd_along_mm: 1.4826 * mad * 1e3,
        bias_across_mm: across.0.hypot(across.1) * 1e3,
        bound_ratio: if whitened.is_empty() {
            f64::NAN
        } else {
            (median(whitened.clone()) / CHI2_3_MEDIAN).sqrt()
        },
        reported_ratio: {
            let r: Vec<f64> = per.iter().filter_map(|p| p.reported).collect();
            if r.is_empty() {
                f64::NAN
            } else {
                (median(r) / CHI2_3_MEDIAN).sqrt()
            }
        },
        gross_fraction: fraction(&gross, 100.0),
        median_total_mm: median(per.iter().map(|p| p.total).collect()) * 1e3,
        wrong_ball_fraction: (!wrong.is_empty())
            .then(|| wrong.iter().filter(|x| **x).count() as f64 / wrong.len() as f64),
        second_order_mm: {
            let z = median(per.iter().map(|p| p.z).collect());
            (correlated(z).powi(2) + white(z).powi(2)) / sc.robot.fixture_radius() * 1e3
        },
    })
}

/// The estimate's NEES against the truth, where the truth is in the model class (a world with no
/// unmodeled errors) and no prior pulls the estimate: None otherwise.
pub fn nees(
    sc: &Scenario,
    truth: &Params,
    cal: &Calibration,
    train: &[Observation],
) -> Option<Nees> {
    if !sc.file.world.unmodeled.is_none() || !cal.regularized.is_empty() {
        return None;
    }
    // Every parameter the calibration holds must have its true value (directions it fixed as
    // unidentifiable excepted: the data cannot see them, so the prediction does not depend on
    // them): otherwise the truth is not in this calibration's model class.
    let mut moved = vec![false; sc.robot.rig.n_params()];
    let mut mark = |name: &str| {
        let name = name.trim().trim_start_matches(['-', '(', '=']).trim();
        let name = name.trim_start_matches('-').trim_end_matches(')');
        for k in crate::calib::free::name_slots(&sc.robot, name) {
            moved[k] = true;
        }
    };
    for f in &cal.free {
        mark(&f.name);
        f.followers.iter().for_each(|n| mark(n));
    }
    for d in &cal.fixed_unidentifiable {
        // `arm.a1 (= -arm.a2)`
        d.split(" (= ").for_each(&mut mark);
    }
    let held_true = cal
        .params
        .values
        .as_slice()
        .iter()
        .zip(truth.as_slice())
        .zip(&moved)
        .all(|((v, t), m)| *m || (v - t).abs() <= 1e-12 * t.abs().max(1.0));
    if !held_true {
        return None;
    }
    let left_out: Vec<&str> = cal
        .skipped
        .iter()
        .map(|s| s.id.as_str())
        .chain(cal.outliers.iter().map(|o| o.id.as_str()))
        .collect();
    let used: Vec<Observation> = train
        .iter()
        .filter(|o| !left_out.contains(&o.id.as_str()))
        .cloned()
        .collect();
    let est = predictions(&sc.robot, &cal.params.values, &used)?;
    let tru = predictions(&sc.robot, truth, &used)?;
    let w = weights(cal, &used);
    let value: f64 = est
        .iter()
        .zip(&tru)
        .zip(&w)
        .map(|((a, b), w)| (w * (a - b)).norm_squared())
        .sum();
    Some(Nees {
        value,
        dof: cal.identifiability.rank,
    })
}

/// The whitening of each observation under the weighting `cal` used (the finder's covariance plus
/// the model error it settled on).
fn weights(cal: &Calibration, obs: &[Observation]) -> Vec<nalgebra::Matrix3<f64>> {
    obs.iter().map(|o| cal.weighting.whitening(o)).collect()
}

/// Where `params` predicts the ball at each observation's readings (None if it cannot).
fn predictions(
    robot: &Robot,
    params: &Params,
    obs: &[Observation],
) -> Option<Vec<nalgebra::Vector3<f64>>> {
    let prep = robot.rig.prepare(params).ok()?;
    obs.iter()
        .map(|o| prep.measured(o.arm, &o.q_arm, &o.q_head).ok())
        .collect()
}

/// On held-out data `test`: the whitened error of `params` over that of `truth`, with what
/// least-squares theory expects of a calibration with p free parameters from N training rows.
pub fn floor_ratio(
    sc: &Scenario,
    cal: &Calibration,
    params: &Params,
    truth: &Params,
    test: &[Observation],
) -> Option<FloorRatio> {
    let (good, _) = crate::calib::check_observations(&sc.robot, test);
    let w = weights(cal, &good);
    let ss = |p: &Params| -> Option<f64> {
        let pred = predictions(&sc.robot, p, &good)?;
        Some(
            pred.iter()
                .zip(&good)
                .zip(&w)
                .map(|((e, o), w)| (w * (e - o.measured)).norm_squared())
                .sum(),
        )
    };
    let p = cal.free.len();
    let rows = 3 * cal.train.per_pose.len();
    if rows <= p + 1 {
        return None;
    }
    Some(FloorRatio {
        ratio: (ss(params)? / ss(truth)?).sqrt(),
        expected: (1.0 + p as f64 / (rows - p - 1) as f64).sqrt(),
        free: p,
        rows,
    })
}
