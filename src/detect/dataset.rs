//! The BallFinder over a whole dataset: every pose's depth image, seeded from the kinematic
//! prediction of a parameter set, giving the `detections.json` that calibration reads.

use super::{measure_frame, FinderConfig};
use crate::io::{read_depth, Dataset, DetectionRecord, DetectionsFile, IoError, DETECTIONS_FORMAT};
use crate::robot::{Params, Robot};
use rayon::prelude::*;

/// Runs the finder on every pose of `ds` that has a depth image (the lossless TIFF preferred, else
/// the PNG), seeded where `params` predicts the ball ([`measure_frame`], the step the scenario
/// runner takes too). A pose the finder cannot measure, whose image is missing or unreadable, or
/// whose prediction is behind the camera, gets `found: false` and the reason: one bad frame does
/// not stop a run. No camera in the index is an error.
pub fn detect_dataset(
    ds: &Dataset,
    robot: &Robot,
    params: &Params,
    cfg: &FinderConfig,
) -> Result<DetectionsFile, IoError> {
    let index_file = ds.dir.join("dataset.json");
    let camera = ds.index.camera.as_ref().ok_or_else(|| {
        IoError::field(
            &index_file,
            "camera".into(),
            "missing: the BallFinder needs the camera intrinsics of the depth images".into(),
        )
    })?;
    let k = camera.stereo().intrinsics;
    let radius = ds.index.fixture_radius_m.unwrap_or(robot.fixture_radius);
    let name = match cfg.preset {
        super::Preset::Paper => "handeye BallFinder, paper preset",
        super::Preset::Default => "handeye BallFinder, default preset",
    };
    let poses: Vec<DetectionRecord> = ds
        .index
        .poses
        .par_iter()
        .map(|p| {
            let not = |reason: String| DetectionRecord {
                id: p.id.clone(),
                found: false,
                center_m: None,
                covariance_m2: None,
                inliers: None,
                rms_m: None,
                reason: Some(reason),
            };
            // The lossless TIFF (metres, f32) first: the PNG holds whole millimetres.
            let Some(rel) = p.depth_tiff.as_ref().or(p.depth_png.as_ref()) else {
                return not("no depth image in the index".into());
            };
            let map = match read_depth(&ds.path_of(rel)) {
                Ok(m) => m,
                Err(e) => return not(format!("cannot read the depth image: {e}")),
            };
            let (qa, qh) = ds.joints_si(p);
            let prediction = robot
                .rig
                .fixture_in_eye(params, &qa, &qh)
                .map_err(|e| e.to_string());
            match measure_frame(&map, &k, radius, prediction, cfg) {
                Ok(f) => DetectionRecord {
                    id: p.id.clone(),
                    found: true,
                    center_m: Some([f.center.x, f.center.y, f.center.z]),
                    covariance_m2: f
                        .covariance
                        .map(|m| [0, 1, 2].map(|r| [0, 1, 2].map(|c| m[(r, c)]))),
                    inliers: Some(f.inliers),
                    rms_m: f.rms.is_finite().then_some(f.rms),
                    reason: None,
                },
                Err(reason) => not(reason),
            }
        })
        .collect();
    Ok(DetectionsFile {
        format: DETECTIONS_FORMAT.into(),
        detector: name.into(),
        poses,
    })
}
