//! Loading what the commands calibrate from: a dataset directory (with detections) or a CSV log.

use handeye::calib::{Observation, Skipped};
use handeye::robot::{Params, Robot};
use std::path::Path;

/// [`handeye::detect::dataset::load_observations`], with the CLI's wording of a `--deg` misuse and a
/// note on stderr when the dataset was measured on the fly.
pub fn load_observations(
    robot: &Robot,
    path: &Path,
    deg: bool,
    seed_params: &Params,
) -> anyhow::Result<(Vec<Observation>, Vec<Skipped>)> {
    let csv = path
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("csv"));
    if deg && !csv {
        return Err(anyhow::Error::msg(
            "--deg applies to CSV logs only; a dataset.json declares its own units",
        ));
    }
    let l = handeye::detect::dataset::load_observations(robot, path, deg, seed_params)?;
    let source = if csv {
        handeye::calib::units::Source::Csv { deg }
    } else {
        handeye::calib::units::Source::Dataset
    };
    handeye::calib::units::check_units(robot, &l.observations, source)
        .map_err(|e| anyhow::Error::msg(format!("{}: {e}", path.display())))?;
    if l.detected_now {
        eprintln!(
            "{}: no detections.json: the BallFinder measured the depth images just now (save them with `handeye detect`)",
            path.display()
        );
    }
    Ok((l.observations, l.skipped))
}

/// A parameter set by name, or a calibration result file (`*.json`) read as parameters.
pub fn start_params(robot: &Robot, start: Option<&str>) -> anyhow::Result<(Params, String)> {
    match start {
        Some(s) if s.ends_with(".json") => {
            let p = handeye::calib::load_params(robot, Path::new(s))?;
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
