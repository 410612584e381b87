//! Errors a real robot has that the kinematic model does not describe, each a knob with units,
//! all off by default: joint reading noise and encoder quantisation, joint compliance under
//! gravity, fixture grasp variation, and stereo calibration error. They set the residual floor a
//! calibration cannot go below, as on a real robot.

use super::stereo::StereoCalibrationError;
use crate::robot::{ChainId, Params, Robot};
use nalgebra::Vector3;
use rand::Rng;
use rand_distr::{Distribution, Normal};
use serde::{Deserialize, Serialize};

/// The unmodeled error budget.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct Unmodeled {
    /// One overall scale of the knobs no one can measure on a real robot (joint noise,
    /// compliance, grasp variation, the stereo head's calibration error; not the encoder step, a
    /// specification): the budget's size, fitted to one number of the paper (`handeye
    /// fit-budget`), so the rest are predictions.
    pub scale: f64,
    /// Gaussian noise of each reported joint reading, deg (revolute) or mm (prismatic).
    pub joint_noise_deg: f64,
    /// Encoder resolution: readings are reported in steps of this, deg (0 = continuous).
    pub encoder_step_deg: f64,
    /// Joint compliance: deflection per gravity torque about the joint axis, deg per N m (arm only).
    pub compliance_deg_per_nm: f64,
    /// Mass of the arm's links per metre of link, kg/m (for the gravity torques).
    pub link_mass_kg_per_m: f64,
    /// Mass at the hand (hand plus fixture), kg.
    pub payload_kg: f64,
    /// Grasp variation: the fixture's offset in the hand moves by this much per pose (Gaussian per
    /// axis), mm.
    pub grasp_sigma_mm: f64,
    /// Stereo calibration error.
    pub stereo: StereoCalibrationError,
}

impl Default for Unmodeled {
    fn default() -> Self {
        Unmodeled {
            scale: 1.0,
            joint_noise_deg: 0.0,
            encoder_step_deg: 0.0,
            compliance_deg_per_nm: 0.0,
            link_mass_kg_per_m: 4.0,
            payload_kg: 1.5,
            grasp_sigma_mm: 0.0,
            stereo: StereoCalibrationError::default(),
        }
    }
}

impl Unmodeled {
    /// The knobs with the overall scale applied (and a scale of 1): what the world uses.
    pub fn effective(&self) -> Unmodeled {
        let s = self.scale;
        Unmodeled {
            scale: 1.0,
            joint_noise_deg: self.joint_noise_deg * s,
            encoder_step_deg: self.encoder_step_deg,
            compliance_deg_per_nm: self.compliance_deg_per_nm * s,
            link_mass_kg_per_m: self.link_mass_kg_per_m,
            payload_kg: self.payload_kg,
            grasp_sigma_mm: self.grasp_sigma_mm * s,
            stereo: StereoCalibrationError {
                baseline_scale: 1.0 + (self.stereo.baseline_scale - 1.0) * s,
                right_yaw_deg: self.stereo.right_yaw_deg * s,
            },
        }
    }

    /// Whether the world has none of these errors: the truth is then in the model class, and
    /// only the sensor's noise separates a calibration from it.
    pub fn is_none(&self) -> bool {
        let e = self.effective();
        e.joint_noise_deg == 0.0
            && e.encoder_step_deg == 0.0
            && e.compliance_deg_per_nm == 0.0
            && e.grasp_sigma_mm == 0.0
            && e.stereo.is_none()
    }

    /// Checks every value; the message names the field.
    pub fn validate(&self) -> Result<(), String> {
        if !(self.scale.is_finite() && self.scale > 0.0) {
            return Err(format!("scale = {}: must be a positive number", self.scale));
        }
        for (n, v) in [
            ("joint_noise_deg", self.joint_noise_deg),
            ("encoder_step_deg", self.encoder_step_deg),
            ("compliance_deg_per_nm", self.compliance_deg_per_nm),
            ("link_mass_kg_per_m", self.link_mass_kg_per_m),
            ("payload_kg", self.payload_kg),
            ("grasp_sigma_mm", self.grasp_sigma_mm),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(format!("{n} = {v}: must be a non-negative number"));
            }
        }
        let s = self.effective().stereo;
        if !(s.baseline_scale.is_finite() && s.baseline_scale > 0.5 && s.baseline_scale < 2.0) {
            return Err(format!(
                "stereo.baseline_scale = {}: the true over nominal baseline must be near 1",
                s.baseline_scale
            ));
        }
        if !(s.right_yaw_deg.is_finite() && s.right_yaw_deg.abs() < 10.0) {
            return Err(format!(
                "stereo.right_yaw_deg = {}: must be a small angle (|yaw| < 10 deg)",
                s.right_yaw_deg
            ));
        }
        Ok(())
    }
}

/// What one pose's unmodeled errors make of its joint angles and fixtures.
#[derive(Clone, Debug, PartialEq)]
pub struct PoseTruth {
    /// Each arm's readings the robot reports (quantised, noisy), in arm order.
    pub reading_arms: Vec<Vec<f64>>,
    /// The head's readings.
    pub reading_head: Vec<f64>,
    /// Each arm's physical joint angles (encoder angle plus compliance deflection).
    pub physical_arms: Vec<Vec<f64>>,
    /// The head's physical joint angles.
    pub physical_head: Vec<f64>,
    /// Each arm's fixture offset from its nominal place in its hand frame this pose, m.
    pub grasp_offsets: Vec<Vector3<f64>>,
}

fn read<R: Rng + ?Sized>(e: f64, step: f64, noise: &Normal<f64>, r: &mut R) -> f64 {
    let q = if step > 0.0 {
        (e / step).round() * step
    } else {
        e
    };
    q + noise.sample(r)
}

/// Applies the errors to encoder angles `enc_arms` (one slice per arm, in arm order) and
/// `enc_head` (the joints' true angles relative to their encoders' zeros), with the true
/// parameters `truth`. Draws arm 0's readings, the head's, arm 0's grasp, then each further arm's
/// readings and grasp: a one-arm robot's draws are those of one arm alone.
pub fn apply<R: Rng + ?Sized>(
    u: &Unmodeled,
    robot: &Robot,
    truth: &Params,
    enc_arms: &[&[f64]],
    enc_head: &[f64],
    r: &mut R,
) -> Result<PoseTruth, String> {
    let noise = Normal::new(0.0, u.joint_noise_deg.to_radians()).map_err(|e| e.to_string())?;
    let step = u.encoder_step_deg.to_radians();
    let grasp = Normal::new(0.0, u.grasp_sigma_mm / 1000.0).map_err(|e| e.to_string())?;
    let mut reading_arms = Vec::with_capacity(enc_arms.len());
    let mut physical_arms = Vec::with_capacity(enc_arms.len());
    let mut grasp_offsets = Vec::with_capacity(enc_arms.len());
    let mut reading_head = Vec::new();
    let rig = &robot.rig;
    // The budget is in degrees: a prismatic joint (a lift) reads its encoder exactly (the draw is
    // made all the same, so that the streams stay those of the revolute joints).
    let read_all = |chain: ChainId, enc: &[f64], r: &mut R| -> Vec<f64> {
        let kinds = rig.readings(chain);
        enc.iter()
            .enumerate()
            .map(|(j, &e)| {
                let v = read(e, step, &noise, r);
                match kinds.get(j).map(|k| k.kind) {
                    Some(crate::robot::JointKind::Prismatic) => e,
                    _ => v,
                }
            })
            .collect()
    };
    for (k, enc) in enc_arms.iter().enumerate() {
        reading_arms.push(read_all(ChainId::Arm(k), enc, r));
        if k == 0 {
            reading_head = read_all(ChainId::Head, enc_head, r);
        }
        grasp_offsets.push(Vector3::new(
            grasp.sample(r),
            grasp.sample(r),
            grasp.sample(r),
        ));
        // The compliance draws nothing.
        let mut physical = enc.to_vec();
        if u.compliance_deg_per_nm > 0.0 {
            let deflection = gravity_deflection(u, robot, truth, k, enc)?;
            let kinds = rig.readings(ChainId::Arm(k));
            for (j, (q, d)) in physical.iter_mut().zip(deflection).enumerate() {
                // Compliance turns a revolute joint; a lift does not give along its axis.
                if kinds.get(j).map(|k| k.kind) != Some(crate::robot::JointKind::Prismatic) {
                    *q += d;
                }
            }
        }
        physical_arms.push(physical);
    }
    let mut physical_head = enc_head.to_vec();
    // One torso, one reading and one physical value: the first chain on it (arm 0, else the
    // head) gives them to every other chain it carries.
    let lead = |c: ChainId| rig.n_torso(c);
    let from_arm = lead(ChainId::Arm(0)) > 0;
    let nt = rig.joints(ChainId::Torso).len();
    if nt > 0 {
        let (read_t, phys_t): (Vec<f64>, Vec<f64>) = if from_arm {
            (
                reading_arms[0][..nt].to_vec(),
                physical_arms[0][..nt].to_vec(),
            )
        } else if lead(ChainId::Head) > 0 {
            (reading_head[..nt].to_vec(), physical_head[..nt].to_vec())
        } else {
            (Vec::new(), Vec::new())
        };
        if !read_t.is_empty() {
            for k in 0..reading_arms.len() {
                if lead(ChainId::Arm(k)) > 0 {
                    reading_arms[k][..nt].copy_from_slice(&read_t);
                    physical_arms[k][..nt].copy_from_slice(&phys_t);
                }
            }
            if lead(ChainId::Head) > 0 {
                reading_head[..nt].copy_from_slice(&read_t);
                physical_head[..nt].copy_from_slice(&phys_t);
            }
        }
    }
    Ok(PoseTruth {
        reading_arms,
        reading_head,
        physical_arms,
        physical_head,
        grasp_offsets,
    })
}

/// Per joint of arm `arm`, the deflection (rad) of a compliant joint under the gravity torque of
/// the links beyond it (mass per metre at their midpoints) and the payload at the fixture. Gravity
/// is the body frame's -z.
pub fn gravity_deflection(
    u: &Unmodeled,
    robot: &Robot,
    truth: &Params,
    arm: usize,
    q_arm: &[f64],
) -> Result<Vec<f64>, String> {
    let rig = &robot.rig;
    let prep = rig.prepare(truth).map_err(|e| e.to_string())?;
    let frames = prep
        .link_frames(ChainId::Arm(arm), q_arm)
        .map_err(|e| e.to_string())?;
    let fixture = prep
        .fixture_in_body_of(arm, q_arm)
        .map_err(|e| e.to_string())?;
    let g = Vector3::new(0.0, 0.0, -9.81);
    let n = q_arm.len();
    let c = u.compliance_deg_per_nm.to_radians();
    let mut out = vec![0.0; n];
    for (j, o) in out.iter_mut().enumerate() {
        // Joint j turns frame j+1 about frame j+1's z axis through its origin (MDH).
        let axis = frames[j + 1].rot.column(2).into_owned();
        let origin = frames[j + 1].pos;
        let mut tau = 0.0;
        for k in (j + 1)..n {
            let (a, b) = (frames[k].pos, frames[k + 1].pos);
            let m = u.link_mass_kg_per_m * (b - a).norm();
            let centre = (a + b) * 0.5;
            tau += (centre - origin).cross(&(g * m)).dot(&axis);
        }
        tau += (fixture - origin).cross(&(g * u.payload_kg)).dot(&axis);
        *o = c * tau;
    }
    Ok(out)
}
