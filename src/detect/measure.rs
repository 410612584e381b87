//! One measurement step, shared by `handeye detect` and the scenario runner: seed the BallFinder
//! at the kinematic prediction of the ball, run it on the frame's depth map, and keep either the
//! centre (with its covariance) or the reason it was not found, in one wording.

use super::{find_ball, Ball, Detection, FinderConfig};
use crate::depth::DepthMap;
use crate::robot::Intrinsics;
use nalgebra::Vector3;

/// Measures one frame. `prediction` is where the robot's kinematics puts the ball in the eye
/// frame (or why it cannot say); the finder is seeded there. Returns the ball, or a sentence
/// saying why there is none.
pub fn measure_frame(
    map: &DepthMap,
    k: &Intrinsics,
    radius: f64,
    prediction: Result<Vector3<f64>, String>,
    cfg: &FinderConfig,
) -> Result<Ball, String> {
    let seed = prediction.map_err(|e| format!("no prediction to seed the BallFinder from: {e}"))?;
    if seed.z.is_nan() || seed.z <= 0.0 {
        return Err(format!(
            "the predicted ball is not in front of the camera (z = {:.3} m): nothing to seed the BallFinder at",
            seed.z
        ));
    }
    match find_ball(map, k, radius, &seed, cfg) {
        Ok(Detection::Found { ball, .. }) => Ok(ball),
        Ok(Detection::NotFound { reason, .. }) => Err(reason.describe().to_string()),
        Err(e) => Err(format!("the BallFinder cannot run: {e}")),
    }
}
