//! Loading what the commands calibrate from: a dataset directory (with detections) or a CSV log.

use crate::calib::{Observation, Skipped};
use crate::io::{read_csv_log, Dataset};
use crate::robot::{Params, Robot};
use std::path::Path;

/// Observations of a dataset directory (`dataset.json` + `detections.json`) or a CSV joint log.
///
/// A dataset without `detections.json` is measured on the fly: the BallFinder on every depth image,
/// seeded from `seed_params` (what the calibration starts from), as `handeye detect` would.
pub fn load_observations(
    robot: &Robot,
    path: &Path,
    deg: bool,
    seed_params: &Params,
) -> anyhow::Result<(Vec<Observation>, Vec<Skipped>)> {
    if path
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("csv"))
    {
        let log = read_csv_log(robot, path, deg)?;
        return Ok((log.observations, log.skipped));
    }
    if deg {
        return Err(anyhow::Error::msg(
            "--deg applies to CSV logs only; a dataset.json declares its own units",
        ));
    }
    let ds = Dataset::load(path)?;
    if ds.index.robot != robot.rig.name() {
        return Err(anyhow::Error::msg(format!(
            "{}: the dataset is for robot `{}`, the robot file is `{}`",
            path.display(),
            ds.index.robot,
            robot.rig.name()
        )));
    }
    match ds.load_detections()? {
        Some(det) => Ok(ds.observations(&det)),
        None => {
            if ds.index.camera.is_none() {
                return Err(anyhow::Error::msg(format!(
                    "{}: no detections.json and no camera to detect with: run `handeye detect {}` or add `camera` to dataset.json",
                    path.display(),
                    path.display()
                )));
            }
            eprintln!(
                "{}: no detections.json: running the BallFinder on the depth images (save them with `handeye detect`)",
                path.display()
            );
            let camera = ds.index.camera.map(|c| c.stereo());
            let cfg = camera
                .as_ref()
                .map(crate::detect::FinderConfig::for_camera)
                .unwrap_or_default();
            let det = crate::detect::dataset::detect_dataset(&ds, robot, seed_params, &cfg)?;
            Ok(ds.observations(&det))
        }
    }
}

/// A parameter set by name, or a calibration result file (`*.json`) read as parameters.
pub fn start_params(robot: &Robot, start: Option<&str>) -> anyhow::Result<(Params, String)> {
    match start {
        Some(s) if s.ends_with(".json") => {
            let p = crate::calib::load_params(robot, Path::new(s))?;
            Ok((p, s.to_string()))
        }
        other => {
            let name = other.unwrap_or(&robot.default_set).to_string();
            Ok((robot.params(Some(&name))?.clone(), name))
        }
    }
}

/// Keeps the observations whose ids are in `ids` (comma-separated); unknown ids are an error.
pub fn select_ids(obs: Vec<Observation>, ids: &str) -> anyhow::Result<Vec<Observation>> {
    let want: Vec<&str> = ids
        .split(',')
        .map(str::trim)
        .filter(|s| !s.is_empty())
        .collect();
    if let Some(missing) = want.iter().find(|w| !obs.iter().any(|o| o.id == **w)) {
        return Err(anyhow::Error::msg(format!(
            "--train: pose `{missing}` is not among the usable poses of the data"
        )));
    }
    Ok(obs
        .into_iter()
        .filter(|o| want.contains(&o.id.as_str()))
        .collect())
}
