//! Defects seeded on purpose, to show that the suite fails on them (its sensitivity, the evidence
//! rules' "a regression test must fail on a regression"). Never part of a scenario file: a run
//! takes them from [`super::run::RunOptions`], and the CLI only from the hidden `--inject-fault`
//! flag of `handeye suite`, which the sensitivity tests use.

use crate::robot::{Intrinsics, Robot, TieRelation};
use crate::sim::WorldConfig;
use nalgebra::Vector3;

/// The defects of one run (none by default).
#[derive(Clone, Debug, PartialEq)]
pub struct Faults {
    /// Every BallFinder centre moved this far along its view ray, away from the camera, m.
    pub finder_bias_along_ray_m: f64,
    /// The BallFinder told a ball radius this many times the fixture's.
    pub finder_radius_scale: f64,
    /// The BallFinder's back-projection with focal lengths this many times the camera's.
    pub finder_focal_scale: f64,
    /// The calibration's robot with this tie (index into the robot file's ties) of the wrong sign.
    pub flip_tie: Option<usize>,
    /// This parameter left out of every calibration mode.
    pub leave_out: Option<String>,
    /// World knobs scaled: joint compliance, joint reading noise, grasp variation.
    pub compliance_scale: f64,
    /// See `compliance_scale`.
    pub joint_noise_scale: f64,
    /// See `compliance_scale`.
    pub grasp_scale: f64,
}

impl Default for Faults {
    fn default() -> Self {
        Faults {
            finder_bias_along_ray_m: 0.0,
            finder_radius_scale: 1.0,
            finder_focal_scale: 1.0,
            flip_tie: None,
            leave_out: None,
            compliance_scale: 1.0,
            joint_noise_scale: 1.0,
            grasp_scale: 1.0,
        }
    }
}

impl Faults {
    /// Parses one `--inject-fault` value (`finder-bias-mm=1`, `finder-radius-scale=1.01`,
    /// `finder-focal-scale=1.005`, `flip-tie=0`, `leave-out=arm.theta1`, `compliance-scale=1.5`,
    /// `joint-noise-scale=1.5`, `grasp-scale=1.5`) into `self`.
    pub fn add(&mut self, spec: &str) -> Result<(), String> {
        let (k, v) = spec
            .split_once('=')
            .ok_or_else(|| format!("fault `{spec}`: give NAME=VALUE"))?;
        let num = || {
            v.parse::<f64>()
                .ok()
                .filter(|x| x.is_finite())
                .ok_or_else(|| format!("fault `{spec}`: `{v}` is not a number"))
        };
        match k {
            "finder-bias-mm" => self.finder_bias_along_ray_m = num()? / 1000.0,
            "finder-radius-scale" => self.finder_radius_scale = num()?,
            "finder-focal-scale" => self.finder_focal_scale = num()?,
            "flip-tie" => {
                self.flip_tie = Some(
                    v.parse()
                        .map_err(|_| format!("fault `{spec}`: give the tie's index"))?,
                )
            }
            "leave-out" => self.leave_out = Some(v.to_string()),
            "compliance-scale" => self.compliance_scale = num()?,
            "joint-noise-scale" => self.joint_noise_scale = num()?,
            "grasp-scale" => self.grasp_scale = num()?,
            _ => {
                return Err(format!(
                "fault `{k}`: not one of finder-bias-mm, finder-radius-scale, finder-focal-scale, \
                     flip-tie, leave-out, compliance-scale, joint-noise-scale, grasp-scale"
            ))
            }
        }
        Ok(())
    }

    /// Whether any defect is seeded.
    pub fn any(&self) -> bool {
        *self != Faults::default()
    }

    /// The world with its knobs scaled.
    pub fn world(&self, w: &WorldConfig) -> WorldConfig {
        let mut w = w.clone();
        w.unmodeled.compliance_deg_per_nm *= self.compliance_scale;
        w.unmodeled.joint_noise_deg *= self.joint_noise_scale;
        w.unmodeled.grasp_sigma_mm *= self.grasp_scale;
        w
    }

    /// The intrinsics and radius the BallFinder is told.
    pub fn finder_view(&self, k: &Intrinsics, radius: f64) -> (Intrinsics, f64) {
        let mut k = *k;
        k.fx *= self.finder_focal_scale;
        k.fy *= self.finder_focal_scale;
        (k, radius * self.finder_radius_scale)
    }

    /// A found centre as the defective finder reports it.
    pub fn finder_output(&self, c: Vector3<f64>) -> Vector3<f64> {
        if self.finder_bias_along_ray_m == 0.0 {
            return c;
        }
        c + c.normalize() * self.finder_bias_along_ray_m
    }

    /// The robot the calibration works with (the world keeps the true one). A robot without that
    /// tie is left as it is (the defect does not apply to it).
    pub fn calibration_robot(&self, robot: &Robot) -> Result<Robot, String> {
        let mut r = robot.clone();
        if let Some(t) = self.flip_tie.and_then(|k| r.ties.get_mut(k)) {
            t.relation = match t.relation {
                TieRelation::Equal => TieRelation::Opposite,
                TieRelation::Opposite => TieRelation::Equal,
            };
        }
        Ok(r)
    }

    /// The parameter to leave out of a calibration of `robot`, if it has it.
    pub fn left_out(&self, robot: &Robot) -> Option<String> {
        self.leave_out
            .clone()
            .filter(|n| robot.rig.param_index(n).is_some())
    }
}
