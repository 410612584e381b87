//! One measurement step, shared by `handeye detect` and the scenario runner: seed the BallFinder
//! at the kinematic prediction of the ball, run it on the frame's depth map, and keep either the
//! centre (with its covariance) or the reason it was not found, in one wording.

use super::{find_ball, FinderConfig};
use crate::depth::DepthMap;
use crate::robot::Intrinsics;
use nalgebra::{Matrix3, Vector3};

/// A ball found in a frame.
#[derive(Clone, Debug, PartialEq)]
pub struct Found {
    /// Its centre in the left camera's optical frame, m.
    pub center: Vector3<f64>,
    /// The centre's covariance, m^2 (the paper's finder gives none).
    pub covariance: Option<Matrix3<f64>>,
    /// Pixels the fit used.
    pub inliers: usize,
    /// RMS of the fit's depth residuals, m (NaN for the paper's finder).
    pub rms: f64,
}

/// Measures one frame. `prediction` is where the robot's kinematics puts the ball in the eye
/// frame (or why it cannot say); the finder is seeded there. Returns the ball, or a sentence
/// saying why there is none.
pub fn measure_frame(
    map: &DepthMap,
    k: &Intrinsics,
    radius: f64,
    prediction: Result<Vector3<f64>, String>,
    cfg: &FinderConfig,
) -> Result<Found, String> {
    let seed = prediction.map_err(|e| format!("no prediction to seed the BallFinder from: {e}"))?;
    if seed.z.is_nan() || seed.z <= 0.0 {
        return Err(format!(
            "the predicted ball is not in front of the camera (z = {:.3} m): nothing to seed the BallFinder at",
            seed.z
        ));
    }
    match find_ball(map, k, radius, &seed, cfg) {
        Ok(d) => match (d.found, d.center) {
            (true, Some(center)) => Ok(Found {
                center,
                covariance: d.covariance,
                inliers: d.inliers,
                rms: d.rms,
            }),
            _ => Err(d
                .reason
                .map(|r| r.describe().to_string())
                .unwrap_or_else(|| "not found".into())),
        },
        Err(e) => Err(format!("the BallFinder cannot run: {e}")),
    }
}
