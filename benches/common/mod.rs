//! What several benches share: loading a robot and synthetic observations (the kinematics plus a
//! stereo-like noise).

#![allow(dead_code)]

use handeye::calib::Observation;
use handeye::robot::{ChainId, Params, Robot};
use handeye::sim::noise::PointNoise;
use handeye::sim::point_observations;
use handeye::sim::poses::{generate_poses, PoseOptions};
use rand::rngs::StdRng;
use rand::{RngExt, SeedableRng};

/// A robot file by its path from the crate root.
pub fn robot(name: &str) -> Robot {
    Robot::load(format!("{}/{name}", env!("CARGO_MANIFEST_DIR"))).unwrap()
}

/// `n` poses of arm 0 from the world's pose generator, measured with the truth plus noise
/// (`noise` across the ray, four times that along it).
pub fn observations(
    robot: &Robot,
    model: &Params,
    truth: &Params,
    n: usize,
    noise: f64,
) -> Vec<Observation> {
    let poses =
        generate_poses(robot, model, truth, &PoseOptions::default(), 7, "bench", n).unwrap();
    let noise = PointNoise {
        lateral: noise,
        along_ray: 4.0 * noise,
        range_power: 0.0,
    };
    point_observations(robot, truth, &poses, &noise, 7, "bench-noise")
}

/// `n` poses per arm of a rig with several arms: random readings within the limits, the neck
/// aimed at the ball by `model`, kept when the true ball is in the image; measured with the truth
/// plus noise as in [`observations`].
pub fn observations_per_arm(
    robot: &Robot,
    model: &Params,
    truth: &Params,
    n: usize,
    noise: f64,
) -> Vec<Observation> {
    let rig = &robot.rig;
    let k = robot.stereo.unwrap().intrinsics;
    let noise = PointNoise {
        lateral: noise,
        along_ray: 4.0 * noise,
        range_power: 0.0,
    };
    let mut rng = StdRng::seed_from_u64(7);
    let q_in = |chain: ChainId, rng: &mut StdRng| -> Vec<f64> {
        rig.joints(chain)
            .iter()
            .map(|j| {
                if j.upper > j.lower {
                    rng.random_range(j.lower..j.upper)
                } else {
                    j.lower
                }
            })
            .collect()
    };
    let mut out = Vec::new();
    for arm in 0..rig.n_arms() {
        let mut kept = 0;
        while kept < n {
            let qa = q_in(ChainId::Arm(arm), &mut rng);
            let target = rig.fixture_in_body_of(model, arm, &qa).unwrap();
            let q0 = vec![0.0; rig.joints(ChainId::Head).len()];
            let (qh, off) = rig.aim_head(model, &target, &q0).unwrap();
            let p = rig.fixture_in_eye_of(truth, arm, &qa, &qh).unwrap();
            if off > 0.05 || !k.sphere_inside(&p, robot.fixture_radii[arm], 5.0) {
                continue;
            }
            let (measured, cov) =
                noise.sample(&rig.measured(truth, arm, &qa, &qh).unwrap(), &mut rng);
            out.push(Observation {
                rotation: None,
                id: format!("{arm}-{kept}"),
                arm,
                q_arm: qa,
                q_head: qh,
                measured,
                covariance: Some(cov),
                radius: None,
            });
            kept += 1;
        }
    }
    out
}
