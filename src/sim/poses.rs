//! Calibration poses: joint readings sampled within limits, the neck servoed to look at the fixture
//! where the robot's model predicts it (active vision), kept only if the real ball is seen.

use crate::base::rng;
use crate::robot::{ChainId, Params, Robot, Stereo};
use rand::RngExt;

/// How poses are generated and which are kept.
#[derive(Clone, Debug, PartialEq)]
pub struct PoseOptions {
    /// Random error of the neck servo (rad, per head joint, uniform in +-jitter): the ball is near,
    /// not at, the image centre.
    pub aim_jitter: f64,
    /// Nearest depth of the ball's centre the stereo head measures, m.
    pub min_range: f64,
    /// Farthest depth of the ball's centre the stereo head measures, m.
    pub max_range: f64,
    /// Pixels the ball's silhouette must keep from every image edge, in both cameras.
    pub margin_px: f64,
    /// Attempts per pose before giving up.
    pub max_attempts: usize,
}

impl Default for PoseOptions {
    fn default() -> Self {
        PoseOptions {
            aim_jitter: 2f64.to_radians(),
            min_range: 0.3,
            max_range: 1.5,
            margin_px: 4.0,
            max_attempts: 200,
        }
    }
}

/// Joint readings of one pose, as the robot reports them.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Pose {
    /// Arm readings, rad (m for prismatic joints).
    pub q_arm: Vec<f64>,
    /// Head readings.
    pub q_head: Vec<f64>,
}

/// Why no pose could be generated.
#[derive(Debug, thiserror::Error)]
pub enum PoseError {
    /// No attempt put the ball in view.
    #[error(
        "pose {index}: none of {attempts} random arm poses put the ball fully inside both images \
         within {min_range}-{max_range} m (last rejection: {last}); check the robot's camera, mounts \
         and joint limits, or the scenario's range and margin"
    )]
    NeverInView {
        /// Pose index.
        index: usize,
        /// Attempts made.
        attempts: usize,
        /// Range limits, m.
        min_range: f64,
        /// Range limits, m.
        max_range: f64,
        /// Reason of the last rejection.
        last: String,
    },
    /// The robot has no stereo head.
    #[error("the robot file has no `stereo` section: poses need the camera to check the ball is in view; {}", crate::robot::ADD_STEREO)]
    NoCamera,
}

/// Why a candidate pose was rejected (also used for reports).
pub fn rejection(
    robot: &Robot,
    stereo: &Stereo,
    truth: &Params,
    pose: &Pose,
    opts: &PoseOptions,
) -> Option<String> {
    rejection_of(robot, stereo, truth, 0, &pose.q_arm, &pose.q_head, opts)
}

/// Why arm `arm`'s ball at readings `q_arm`, `q_head` is not in view by `params`: outside the
/// stereo range, or not fully inside either image (None: in view).
pub fn rejection_of(
    robot: &Robot,
    stereo: &Stereo,
    params: &Params,
    arm: usize,
    q_arm: &[f64],
    q_head: &[f64],
    opts: &PoseOptions,
) -> Option<String> {
    match robot.rig.fixture_in_eye_of(params, arm, q_arm, q_head) {
        Ok(ball) => in_view(stereo, &ball, robot.fixture_radii[arm], opts),
        Err(e) => Some(e.to_string()),
    }
}

/// Why a ball of radius `radius` centred at `ball` (left camera frame) is not in view: outside
/// the stereo range, or not fully inside either image with the margin (None: in view). The one
/// check behind every pose's choice, the world's and the planner's.
pub fn in_view(
    stereo: &Stereo,
    ball: &nalgebra::Vector3<f64>,
    radius: f64,
    opts: &PoseOptions,
) -> Option<String> {
    if ball.z < opts.min_range || ball.z > opts.max_range {
        return Some(format!(
            "ball outside the stereo range: at depth {:.2} m",
            ball.z
        ));
    }
    let k = &stereo.intrinsics;
    if !k.sphere_inside(ball, radius, opts.margin_px) {
        return Some("ball not fully inside the left image".into());
    }
    if !k.sphere_inside(&stereo.to_right(ball), radius, opts.margin_px) {
        return Some("ball not fully inside the right image".into());
    }
    None
}

/// One candidate pose: arm readings uniform within the limits, the neck servoed to where `model`
/// predicts the fixture, plus the servo's jitter. Draws from `r` only. A robot with several arms
/// draws every arm's readings (see [`sample_candidate_arms`]) and returns arm 0's.
pub fn sample_candidate<R: rand::Rng + ?Sized>(
    robot: &Robot,
    model: &Params,
    opts: &PoseOptions,
    r: &mut R,
) -> Result<Pose, String> {
    let (mut arms, q_head) = sample_candidate_arms(robot, model, 0, opts, r)?;
    Ok(Pose {
        q_arm: arms.swap_remove(0),
        q_head,
    })
}

/// One candidate pose of every arm: each arm's readings uniform within its limits (arm 0's drawn
/// first), the neck servoed to where `model` predicts arm `target`'s fixture, plus the servo's
/// jitter. Returns each arm's readings and the head's. Draws from `r` only.
pub fn sample_candidate_arms<R: rand::Rng + ?Sized>(
    robot: &Robot,
    model: &Params,
    target: usize,
    opts: &PoseOptions,
    r: &mut R,
) -> Result<(Vec<Vec<f64>>, Vec<f64>), String> {
    let rig = &robot.rig;
    let mut draw = |j: &crate::robot::Joint| {
        if j.upper > j.lower {
            r.random_range(j.lower..=j.upper)
        } else {
            j.lower
        }
    };
    // The torso's readings first (none without a torso): one draw, in every chain it carries.
    let q_torso: Vec<f64> = rig.joints(ChainId::Torso).iter().map(&mut draw).collect();
    let lead = |c: ChainId| &q_torso[..rig.n_torso(c)];
    let q_arms: Vec<Vec<f64>> = (0..rig.n_arms())
        .map(|k| {
            let c = ChainId::Arm(k);
            let own: Vec<f64> = rig.joints(c).iter().map(&mut draw).collect();
            lead(c).iter().copied().chain(own).collect()
        })
        .collect();
    let heads = rig.readings(ChainId::Head);
    let nth = rig.n_torso(ChainId::Head);
    if heads.is_empty() {
        return Ok((q_arms, Vec::new()));
    }
    let q_target = q_arms
        .get(target)
        .ok_or_else(|| format!("the robot has no arm {target}"))?;
    let target = rig
        .fixture_in_body_of(model, target, q_target)
        .map_err(|e| e.to_string())?;
    let start: Vec<f64> = lead(ChainId::Head)
        .iter()
        .copied()
        .chain(
            rig.joints(ChainId::Head)
                .iter()
                .map(|j| 0.0f64.clamp(j.lower, j.upper)),
        )
        .collect();
    let (mut q, _) = rig
        .aim_head(model, &target, &start)
        .map_err(|e| e.to_string())?;
    for (v, j) in q.iter_mut().zip(heads).skip(nth) {
        if j.upper > j.lower {
            let jitter = if opts.aim_jitter > 0.0 {
                r.random_range(-opts.aim_jitter..=opts.aim_jitter)
            } else {
                0.0
            };
            *v = (*v + jitter).clamp(j.lower, j.upper);
        }
    }
    Ok((q_arms, q))
}

/// Generates pose `index` of a set: readings drawn from stream (`seed`, `stream`, `index`) so each
/// pose is independent of the others and of thread count. `model` is what the robot believes (it
/// aims the neck with it), `truth` what the world is (it decides what the camera sees). `accept` may
/// reject further (collisions, occlusion); it returns a reason to reject.
#[allow(clippy::too_many_arguments)]
pub fn generate_pose(
    robot: &Robot,
    model: &Params,
    truth: &Params,
    opts: &PoseOptions,
    seed: u64,
    stream: &str,
    index: usize,
    accept: &mut dyn FnMut(&Pose) -> Option<String>,
) -> Result<Pose, PoseError> {
    let stereo = robot.stereo.as_ref().ok_or(PoseError::NoCamera)?;
    let mut r = rng::stream(seed, stream, index as u64);
    let mut last = String::from("none tried");
    for _ in 0..opts.max_attempts.max(1) {
        let pose = match sample_candidate(robot, model, opts, &mut r) {
            Ok(p) => p,
            Err(e) => {
                last = e;
                continue;
            }
        };
        if let Some(why) = rejection(robot, stereo, truth, &pose, opts) {
            last = why;
            continue;
        }
        if let Some(why) = accept(&pose) {
            last = why;
            continue;
        }
        return Ok(pose);
    }
    Err(PoseError::NeverInView {
        index,
        attempts: opts.max_attempts.max(1),
        min_range: opts.min_range,
        max_range: opts.max_range,
        last,
    })
}

/// `n` poses (see [`generate_pose`]) with no further acceptance test.
pub fn generate_poses(
    robot: &Robot,
    model: &Params,
    truth: &Params,
    opts: &PoseOptions,
    seed: u64,
    stream: &str,
    n: usize,
) -> Result<Vec<Pose>, PoseError> {
    (0..n)
        .map(|i| generate_pose(robot, model, truth, opts, seed, stream, i, &mut |_| None))
        .collect()
}
