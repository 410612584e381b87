//! Re-registration: the kinematics kept, the frames at the chains' ends refitted (the camera in
//! the head, the target on the hand), and each pose predicted by the frames refitted without it.
//!
//! A session re-grasps the target and may move the camera: what carries over from a calibration
//! to a new session is the kinematics (the joint offsets, the DH lengths), not the frames. The
//! leave-one-out error of a re-registration scores that part alone, on a session the calibration
//! never saw; it is the transfer metric of FIGAROH's TIAGo head-camera study.

use super::{
    calibrate, CalibError, CalibOptions, Calibration, Extras, Observation, Selection, Start,
};
use crate::robot::{Params, Robot};
use rayon::prelude::*;

/// One pose predicted by the frames refitted on the others.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct LeftOut {
    /// The pose id.
    pub id: String,
    /// Distance between the measured target and where the refitted frames predict it, m.
    pub error_m: f64,
    /// For a target whose rotation is measured: the angle between the measured and the
    /// predicted target frames, rad.
    pub rotation_error_rad: Option<f64>,
}

/// A re-registration of the frames and its leave-one-out scores.
#[derive(Clone, Debug, serde::Serialize)]
pub struct Reregistration {
    /// The frames refitted on every usable pose, the kinematics kept.
    pub fit: Calibration,
    /// RMS over the poses of the refitted frames' residuals, m.
    pub fit_rms_m: f64,
    /// Each pose predicted by the frames refitted on the others, in the order of the fit's poses.
    pub left_out: Vec<LeftOut>,
    /// RMS of the left-out errors (square root of their mean square), m.
    pub loo_rmse_m: f64,
    /// RMS of the left-out rotation errors, rad, where rotations are measured and used.
    pub loo_rotation_rms_rad: Option<f64>,
}

/// The calibration options of a re-registration: `opts` with the free set the frames alone (the
/// fixture point and/or the camera mount of `frames`) and every pose kept (a held-out score
/// leaves none out as an outlier).
pub fn frames_only(opts: &CalibOptions, frames: &Extras) -> CalibOptions {
    CalibOptions {
        selection: Selection::Names {
            names: Vec::new(),
            extras: Extras {
                fixture: frames.fixture,
                fixture_rotation: frames.fixture_rotation,
                camera_mount: frames.camera_mount,
                ..Extras::default()
            },
        },
        outlier_k: None,
        ..opts.clone()
    }
}

/// Refits the frames of `frames` (fixture point and rotation, camera mount) on `obs` with the rest of `params`
/// kept, then once per pose without it, starting from the fit on all (only the start sees the
/// pose; the minimum is over the others), and predicts the pose. Deterministic on any number of
/// threads (each fold is its own solve).
///
/// ```
/// # use handeye::calib::{reregister::reregister, CalibOptions, Extras, Observation};
/// # use handeye::robot::Robot;
/// let robot = Robot::load(concat!(env!("CARGO_MANIFEST_DIR"), "/robots/tiago_head_camera.json")).unwrap();
/// let log = handeye::io::read_csv_log(
///     &robot,
///     concat!(env!("CARGO_MANIFEST_DIR"), "/fixtures/tiago/logs/2023-11-27-topleft.csv").as_ref(),
///     false,
/// ).unwrap();
/// let frames = Extras { fixture: true, camera_mount: true, ..Default::default() };
/// let nominal = robot.params(None).unwrap();
/// let r = reregister(&robot, nominal, &log.observations, &frames, &CalibOptions::default()).unwrap();
/// assert_eq!(r.left_out.len(), 18);
/// // The nominal kinematics, re-registered on the board's poses (its whole frame refitted): the
/// // peer's figure on this session is 31.51 mm (it refits a depth scale too).
/// assert!(r.loo_rmse_m > r.fit_rms_m && r.loo_rmse_m < 0.035);
/// ```
pub fn reregister(
    robot: &Robot,
    params: &Params,
    obs: &[Observation],
    frames: &Extras,
    opts: &CalibOptions,
) -> Result<Reregistration, CalibError> {
    // With measured target rotations in use, the target's whole frame is the target: refitting
    // its point refits its rotation too.
    let rotations = opts.rotation_rad_per_m.is_some() && obs.iter().any(|o| o.rotation.is_some());
    let frames = Extras {
        fixture_rotation: frames.fixture_rotation || (frames.fixture && rotations),
        ..frames.clone()
    };
    let o = frames_only(opts, &frames);
    let fit = calibrate(robot, Start::new(params, "kept"), obs, &o)?;
    let used: Vec<&Observation> = fit
        .train
        .per_pose
        .iter()
        .filter_map(|p| obs.iter().find(|ob| ob.id == p.id))
        .collect();
    let fit_rms_m = fit.train.after.rms;
    let warm = fit.params.values.clone();
    let left_out: Vec<LeftOut> = (0..used.len())
        .into_par_iter()
        .map(|i| {
            let others: Vec<Observation> = used
                .iter()
                .enumerate()
                .filter(|(k, _)| *k != i)
                .map(|(_, ob)| (*ob).clone())
                .collect();
            let fold = calibrate(robot, Start::new(&warm, "kept"), &others, &o)?;
            let ob = used[i];
            let err = |e: crate::robot::KinematicsError| {
                CalibError::Option(format!("pose {}: {e}", ob.id))
            };
            let prep = robot.rig.prepare(&fold.params.values).map_err(err)?;
            let pred = prep.measured(ob.arm, &ob.q_arm, &ob.q_head).map_err(err)?;
            let rotation_error_rad = match (ob.rotation, o.rotation_rad_per_m) {
                (Some(m), Some(_)) => {
                    let pose = robot
                        .rig
                        .prepare_pose_of(ob.arm, &ob.q_arm, &ob.q_head)
                        .map_err(err)?;
                    let r = prep.target_in_eye_at(&pose).rot;
                    Some(nalgebra::Rotation3::from_matrix_unchecked(m.transpose() * r).angle())
                }
                _ => None,
            };
            Ok(LeftOut {
                id: ob.id.clone(),
                error_m: (pred - ob.measured).norm(),
                rotation_error_rad,
            })
        })
        .collect::<Result<_, CalibError>>()?;
    let loo_rmse_m = (left_out.iter().map(|l| l.error_m.powi(2)).sum::<f64>()
        / left_out.len().max(1) as f64)
        .sqrt();
    let rot: Vec<f64> = left_out
        .iter()
        .filter_map(|l| l.rotation_error_rad)
        .collect();
    let loo_rotation_rms_rad = (!rot.is_empty())
        .then(|| (rot.iter().map(|v| v * v).sum::<f64>() / rot.len() as f64).sqrt());
    Ok(Reregistration {
        fit,
        fit_rms_m,
        left_out,
        loo_rmse_m,
        loo_rotation_rms_rad,
    })
}
