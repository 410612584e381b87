//! The synthetic world: true robots, calibration poses, and measurement noise.
//!
//! Every random quantity is drawn from a stream derived from the scenario seed ([`crate::base::rng::stream`]), so
//! the same files and seed give the same numbers on every run and at any thread count.

mod cull;
mod frame_cache;
pub mod matcher;
pub mod noise;
pub mod photo;
pub mod poses;
pub mod raycast;
pub mod render;
pub mod scene;
pub mod stereo;
pub mod truth;
pub mod unmodeled;
pub mod world;

pub use world::{
    Distractor, PoseConfig, Rejections, SimError, SimFrame, SimPose, World, WorldConfig,
};

use crate::base::{rng, Observation};
use crate::robot::{Params, Robot};

/// Observations of the true robot at `poses` through point noise alone (no depth rendering): the
/// measured fixture is the true one plus [`noise::PointNoise`], with its covariance attached. Pose
/// `i`'s noise comes from stream (`seed`, `stream`, `i`).
pub fn point_observations(
    robot: &Robot,
    truth: &Params,
    poses: &[poses::Pose],
    noise: &noise::PointNoise,
    seed: u64,
    stream: &str,
) -> Vec<Observation> {
    poses
        .iter()
        .enumerate()
        .map(|(i, p)| {
            let truth_eye = robot
                .rig
                .fixture_in_eye(truth, &p.q_arm, &p.q_head)
                .unwrap_or_else(|_| nalgebra::Vector3::repeat(f64::NAN));
            let mut r = rng::stream(seed, stream, i as u64);
            let (measured, cov) = noise.sample(&truth_eye, &mut r);
            Observation {
                rotation: None,
                id: format!("{i:04}"),
                arm: 0,
                radius: None,
                q_arm: p.q_arm.clone(),
                q_head: p.q_head.clone(),
                measured,
                covariance: Some(cov),
            }
        })
        .collect()
}
