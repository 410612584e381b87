//! Writing simulated datasets in the layout a real robot's logs use (see [`crate::io::dataset`]),
//! with the truth in a separate file a real dataset lacks.

use super::{Scenario, ScenarioError, SimDataset};
use crate::io::dataset::{CameraRecord, DatasetIndex, PoseRecord, DATASET_FORMAT};
use crate::io::{write_depth, write_json, Dataset};
use crate::robot::{AngleUnit, LengthUnit, Units};
use rayon::prelude::*;
use serde::Serialize;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// Format tag of `truth.json`.
pub const TRUTH_FORMAT: &str = "handeye-truth/1";

#[derive(Serialize)]
struct TruthPose<'a> {
    id: &'a str,
    /// The arm the neck looked at (the arm of the fields below), on a robot with several arms.
    #[serde(skip_serializing_if = "Option::is_none")]
    arm: Option<&'a str>,
    physical_arm_rad: &'a [f64],
    physical_head_rad: &'a [f64],
    grasp_offset_m: [f64; 3],
    fixture_eye_m: [f64; 3],
}

#[derive(Serialize)]
struct TruthFile<'a> {
    format: &'static str,
    units: &'static str,
    scenario: &'a str,
    dataset: &'a str,
    day: &'a str,
    aim_with: String,
    params: BTreeMap<&'a str, f64>,
    poses: Vec<TruthPose<'a>>,
}

/// Writes every dataset under `out/NAME/`: `dataset.json`, `depth/ID.png` (mm) and `depth/ID.tiff`
/// (m) when the frames have depth maps, and `truth.json`. A split's index points at its parent's
/// depth files. Returns the dataset directories.
pub fn write_datasets(
    sc: &Scenario,
    data: &BTreeMap<String, SimDataset>,
    out: &Path,
    progress: &(dyn Fn(&str, usize, usize) + Sync),
) -> Result<Vec<PathBuf>, ScenarioError> {
    let io = |e: crate::io::IoError| ScenarioError::Io(e);
    let mkdir = |p: &Path| {
        std::fs::create_dir_all(p).map_err(|e| {
            io(crate::io::IoError::new(
                p,
                format!("cannot create the directory: {e}"),
            ))
        })
    };
    // The camera as its user would describe it: the robot file's, running the software the
    // world's stereo model is.
    let stereo = sc.robot.stereo.as_ref().map(|s| {
        CameraRecord::from_stereo(&crate::robot::Stereo {
            matcher: sc.file.world.stereo.software(),
            ..*s
        })
    });
    // Where each frame's depth files were written first (splits reuse them).
    let mut written: BTreeMap<*const crate::sim::SimFrame, (String, String)> = BTreeMap::new();
    let mut dirs = Vec::new();
    // Parents first: datasets in file order, then splits.
    let order: Vec<&str> = sc
        .file
        .datasets
        .iter()
        .map(|d| d.name.as_str())
        .chain(
            sc.file
                .splits
                .iter()
                .flat_map(|s| s.into.iter().map(|p| p.name.as_str())),
        )
        .collect();
    for name in order {
        let ds = &data[name];
        let dir = out.join(name);
        mkdir(&dir)?;
        // The depth images of frames not written yet (a split's parent wrote its), in parallel.
        let fresh: Vec<&std::sync::Arc<crate::sim::SimFrame>> = ds
            .frames
            .iter()
            .filter(|f| f.depth.is_some() && !written.contains_key(&std::sync::Arc::as_ptr(f)))
            .collect();
        if !fresh.is_empty() {
            mkdir(&dir.join("depth"))?;
        }
        let done = std::sync::atomic::AtomicUsize::new(0);
        let total = fresh.len();
        fresh
            .par_iter()
            .map(|f| {
                let depth = f.depth.as_ref().expect("filtered");
                write_depth(&dir.join(format!("depth/{}.png", f.pose.id)), depth)?;
                write_depth(&dir.join(format!("depth/{}.tiff", f.pose.id)), depth)?;
                progress(
                    name,
                    done.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1,
                    total,
                );
                Ok(())
            })
            .collect::<Result<(), crate::io::IoError>>()
            .map_err(io)?;
        for f in fresh {
            written.insert(
                std::sync::Arc::as_ptr(f),
                (
                    format!("{name}/depth/{}.png", f.pose.id),
                    format!("{name}/depth/{}.tiff", f.pose.id),
                ),
            );
        }
        let rig = &sc.robot.rig;
        let poses: Vec<PoseRecord> = ds
            .frames
            .iter()
            .map(|f| pose_record(rig, f, &written, &dir, out))
            .collect();
        let index = DatasetIndex {
            format: DATASET_FORMAT.into(),
            robot: sc.robot.rig.name().into(),
            description: Some(format!(
                "Simulated by handeye from scenario `{}`: dataset {name}, {}, the neck aimed with `{}`",
                sc.file.name, ds.day, ds.aim_with.describe()
            )),
            units: Units {
                length: LengthUnit::M,
                angle: AngleUnit::Rad,
            },
            camera: stereo,
            fixture_radius_m: Some(sc.robot.fixture_radius()),
            poses,
        };
        Dataset {
            dir: dir.clone(),
            index,
        }
        .save()
        .map_err(io)?;
        write_truth(sc, name, ds, &dir).map_err(io)?;
        dirs.push(dir);
    }
    Ok(dirs)
}

/// A frame's entry in the dataset index: its readings and where its depth images were written.
fn pose_record(
    rig: &crate::robot::Rig,
    f: &std::sync::Arc<crate::sim::SimFrame>,
    written: &BTreeMap<*const crate::sim::SimFrame, (String, String)>,
    dir: &Path,
    out: &Path,
) -> PoseRecord {
    let several = rig.n_arms() > 1;
    let (png, tiff) = match written.get(&std::sync::Arc::as_ptr(f)) {
        Some((p, t)) => (
            Some(relative(dir, &out.join(p))),
            Some(relative(dir, &out.join(t))),
        ),
        None => (None, None),
    };
    PoseRecord {
        id: f.pose.id.clone(),
        q_arms: if several {
            f.pose
                .arms
                .iter()
                .enumerate()
                .map(|(k, a)| {
                    (
                        rig.chain_name(crate::robot::ChainId::Arm(k)).to_string(),
                        a.reading.clone(),
                    )
                })
                .collect()
        } else {
            Default::default()
        },
        q_arm: if several {
            Vec::new()
        } else {
            f.pose.reading_arm().to_vec()
        },
        q_head: f.pose.reading_head.clone(),
        depth_png: png,
        depth_tiff: tiff,
    }
}

/// The dataset's `truth.json`: the day's true parameters and each pose's physical angles, grasp
/// and true ball (what only the simulation knows, for evaluation).
fn write_truth(
    sc: &Scenario,
    name: &str,
    ds: &SimDataset,
    dir: &Path,
) -> Result<(), crate::io::IoError> {
    let (rig, several) = (&sc.robot.rig, sc.robot.rig.n_arms() > 1);
    let truth = &sc.days[&ds.day];
    let tf = TruthFile {
        format: TRUTH_FORMAT,
        units: "SI: metres and radians",
        scenario: &sc.file.name,
        dataset: name,
        day: &ds.day,
        aim_with: ds.aim_with.describe(),
        params: sc
            .robot
            .rig
            .layout()
            .iter()
            .zip(truth.as_slice())
            .map(|(i, v)| (i.name.as_str(), *v))
            .collect(),
        poses: ds
            .frames
            .iter()
            .map(|f| TruthPose {
                id: &f.pose.id,
                arm: several.then(|| rig.chain_name(crate::robot::ChainId::Arm(f.pose.target))),
                physical_arm_rad: f.pose.physical_arm(),
                physical_head_rad: &f.pose.physical_head,
                grasp_offset_m: [
                    f.pose.grasp_offset().x,
                    f.pose.grasp_offset().y,
                    f.pose.grasp_offset().z,
                ],
                fixture_eye_m: [
                    f.pose.fixture_eye().x,
                    f.pose.fixture_eye().y,
                    f.pose.fixture_eye().z,
                ],
            })
            .collect(),
    };
    write_json(&dir.join("truth.json"), &tf)
}

/// `target` relative to `from` (both under the same output directory).
fn relative(from: &Path, target: &Path) -> String {
    let f: Vec<_> = from.components().collect();
    let t: Vec<_> = target.components().collect();
    let common = f.iter().zip(&t).take_while(|(a, b)| a == b).count();
    let mut s = PathBuf::new();
    for _ in common..f.len() {
        s.push("..");
    }
    for c in &t[common..] {
        s.push(c);
    }
    s.to_string_lossy().replace('\\', "/")
}
