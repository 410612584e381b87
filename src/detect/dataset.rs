//! The BallFinder over a whole dataset: every pose's depth image, seeded from the kinematic
//! prediction of a parameter set, giving the `detections.json` that calibration reads; and
//! loading observations from a dataset (measuring it on the fly when it has no detections yet) or
//! a CSV log.

use super::{measure_frame, FinderConfig};
use crate::base::{Observation, Skipped};
use crate::io::{
    read_csv_log, read_depth, Dataset, DetectionRecord, DetectionsFile, IoError, DETECTIONS_FORMAT,
};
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
    let radius = ds.index.fixture_radius_m.unwrap_or(robot.fixture_radius());
    let name = match cfg.preset {
        super::Preset::Paper => "handeye BallFinder, paper preset",
        super::Preset::Default => "handeye BallFinder, default preset",
    };
    let several = robot.rig.n_arms() > 1;
    let per_pose: Vec<Vec<DetectionRecord>> = ds
        .index
        .poses
        .par_iter()
        .map(|p| {
            let not = |reason: String, fixture: Option<String>| DetectionRecord {
                id: p.id.clone(),
                found: false,
                center_m: None,
                covariance_m2: None,
                inliers: None,
                rms_m: None,
                radius_m: None,
                reason: Some(reason),
                fixture,
            };
            // The lossless TIFF (metres, f32) first: the PNG holds whole millimetres.
            let Some(rel) = p.depth_tiff.as_ref().or(p.depth_png.as_ref()) else {
                return vec![not("no depth image in the index".into(), None)];
            };
            let map = match read_depth(&ds.path_of(rel)) {
                Ok(m) => m,
                Err(e) => return vec![not(format!("cannot read the depth image: {e}"), None)],
            };
            let (q_arms, qh) = match ds.joints_of(p, robot) {
                Ok(j) => j,
                Err(e) => return vec![not(e, None)],
            };
            // The finder once per fixture, seeded at that fixture's prediction: with several arms,
            // every arm whose ball the model puts in the image.
            let mut out = Vec::new();
            for (arm, qa) in q_arms.iter().enumerate() {
                let fixture = several.then(|| {
                    robot
                        .rig
                        .chain_name(crate::robot::ChainId::Arm(arm))
                        .to_string()
                });
                let prediction = robot
                    .rig
                    .fixture_in_eye_of(params, arm, qa, &qh)
                    .map_err(|e| e.to_string());
                // One arm: the dataset's radius if it gives one; several: each arm's own.
                let r = if several {
                    robot.fixture_radii[arm]
                } else {
                    radius
                };
                if several
                    && !prediction
                        .as_ref()
                        .is_ok_and(|c| k.sphere_inside(c, r, 0.0))
                {
                    continue;
                }
                out.push(match measure_frame(&map, &k, r, prediction, cfg) {
                    Ok(f) => DetectionRecord {
                        id: p.id.clone(),
                        found: true,
                        center_m: Some([f.center.x, f.center.y, f.center.z]),
                        covariance_m2: f
                            .covariance
                            .map(|m| [0, 1, 2].map(|r| [0, 1, 2].map(|c| m[(r, c)]))),
                        inliers: Some(f.inliers),
                        rms_m: f.rms.is_finite().then_some(f.rms),
                        radius_m: f.radius.map(|(r, s)| [r, s]),
                        reason: None,
                        fixture,
                    },
                    Err(reason) => not(reason.to_string(), fixture),
                });
            }
            if out.is_empty() {
                out.push(not(
                    "no arm's ball is where the model puts it in the image".into(),
                    None,
                ));
            }
            out
        })
        .collect();
    let poses = per_pose.into_iter().flatten().collect();
    Ok(DetectionsFile {
        format: DETECTIONS_FORMAT.into(),
        detector: name.into(),
        poses,
    })
}

/// Observations loaded by [`load_observations`].
#[derive(Clone, Debug, PartialEq)]
pub struct Loaded {
    /// The usable poses.
    pub observations: Vec<Observation>,
    /// The poses left out, each with its reason.
    pub skipped: Vec<Skipped>,
    /// True when the dataset had no `detections.json` and the BallFinder measured it just now.
    pub detected_now: bool,
}

/// Observations of a dataset directory (`dataset.json` + `detections.json`) or a CSV joint log
/// (`*.csv`; `deg`: its joint values are degrees).
///
/// A dataset without `detections.json` is measured on the fly: the BallFinder on every depth image,
/// seeded from `seed_params` (what the calibration starts from), as `handeye detect` would.
pub fn load_observations(
    robot: &Robot,
    path: &std::path::Path,
    deg: bool,
    seed_params: &Params,
) -> Result<Loaded, IoError> {
    if path
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("csv"))
    {
        let log = read_csv_log(robot, path, deg)?;
        return Ok(Loaded {
            observations: log.observations,
            skipped: log.skipped,
            detected_now: false,
        });
    }
    if deg {
        return Err(IoError::new(
            path,
            "degrees apply to CSV logs only; a dataset.json declares its own units".into(),
        ));
    }
    let ds = Dataset::load(path)?;
    if ds.index.robot != robot.rig.name() {
        return Err(IoError::new(
            path,
            format!(
                "the dataset is for robot `{}`, the robot file is `{}`",
                ds.index.robot,
                robot.rig.name()
            ),
        ));
    }
    let (det, detected_now) = match ds.load_detections()? {
        Some(det) => (det, false),
        None => {
            let Some(camera) = ds.index.camera.as_ref().map(|c| c.stereo()) else {
                return Err(IoError::new(
                    path,
                    format!(
                        "no detections.json and no camera to detect with: run `handeye detect {}` or add `camera` to dataset.json",
                        path.display()
                    ),
                ));
            };
            let cfg = FinderConfig::for_camera(&camera);
            (detect_dataset(&ds, robot, seed_params, &cfg)?, true)
        }
    };
    let (observations, skipped) = ds.observations(&det, robot);
    Ok(Loaded {
        observations,
        skipped,
        detected_now,
    })
}
