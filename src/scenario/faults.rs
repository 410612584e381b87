//! Defects seeded on purpose, to show that the suite fails on them (its sensitivity, the evidence
//! rules' "a regression test must fail on a regression"). Compiled only with the
//! `fault-injection` cargo feature: the product (`cargo build --release`, `cargo install`) has
//! neither this module nor the `--inject-fault` flag of `handeye suite` that sets it, and the
//! runner's path holds no hook. The sensitivity test (`tests/sensitivity.rs`,
//! `required-features = ["fault-injection"]`) builds with it.
//!
//! These are defects of the code: of what the BallFinder is told or reports, of the calibration's
//! model, of a truth metric. A defect of the world (an error source larger, smaller or switched
//! off) is a scenario edit instead, and the test makes it in a copy of the scenario file.

use super::record::RowResult;
use super::Scenario;
use crate::calib::{CalibOptions, Observation, Selection};
use crate::robot::{Robot, TieRelation};

/// The defects of one run (none by default).
#[derive(Clone, Debug, PartialEq)]
pub struct Faults {
    /// Every BallFinder centre moved this far along its view ray, away from the camera, m.
    pub finder_bias_along_ray_m: f64,
    /// The BallFinder told a ball radius this many times the fixture's.
    pub finder_radius_scale: f64,
    /// The robot file the finder reads with focal lengths this many times the camera's.
    pub finder_focal_scale: f64,
    /// The calibration's robot with this tie (index into the robot file's ties) of the wrong sign.
    pub flip_tie: Option<usize>,
    /// This parameter left out of every calibration mode.
    pub leave_out: Option<String>,
    /// The truth metric `workspace_mm` of every experiment's row computed this many times too large (below 1:
    /// wrong in the good direction, a world that looks better than it is).
    pub workspace_scale: f64,
}

impl Default for Faults {
    fn default() -> Self {
        Faults {
            finder_bias_along_ray_m: 0.0,
            finder_radius_scale: 1.0,
            finder_focal_scale: 1.0,
            flip_tie: None,
            leave_out: None,
            workspace_scale: 1.0,
        }
    }
}

const NAMES: &str = "finder-bias-mm, finder-radius-scale, finder-focal-scale, flip-tie, \
                     leave-out, workspace-scale";

impl Faults {
    /// Parses one `--inject-fault` value (`finder-bias-mm=1`, `finder-radius-scale=1.01`,
    /// `finder-focal-scale=1.005`, `flip-tie=0`, `leave-out=arm.theta1`, `workspace-scale=0.97`)
    /// into `self`.
    pub fn add(&mut self, spec: &str) -> Result<(), String> {
        let (k, v) = spec
            .split_once('=')
            .ok_or_else(|| format!("fault `{spec}`: give NAME=VALUE (one of {NAMES})"))?;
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
            "workspace-scale" => self.workspace_scale = num()?,
            _ => return Err(format!("fault `{k}`: not one of {NAMES}")),
        }
        Ok(())
    }

    /// Whether any defect is seeded.
    pub fn any(&self) -> bool {
        *self != Faults::default()
    }

    /// The scenario as the measuring step reads it: its robot file's focal lengths and fixture
    /// radii scaled (None: no such defect; the world renders with the true ones either way).
    pub fn measured_with(&self, sc: &Scenario) -> Option<Scenario> {
        if self.finder_focal_scale == 1.0 && self.finder_radius_scale == 1.0 {
            return None;
        }
        let mut s = sc.clone();
        if let Some(st) = s.robot.stereo.as_mut() {
            st.intrinsics.fx *= self.finder_focal_scale;
            st.intrinsics.fy *= self.finder_focal_scale;
        }
        for r in &mut s.robot.fixture_radii {
            *r *= self.finder_radius_scale;
        }
        Some(s)
    }

    /// The found centres as a biased finder reports them.
    pub fn report(&self, obs: &mut [Observation]) {
        if self.finder_bias_along_ray_m == 0.0 {
            return;
        }
        for o in obs {
            o.measured += o.measured.normalize() * self.finder_bias_along_ray_m;
        }
    }

    /// The calibration's robot and options with the defects of the model: a tie of the wrong
    /// sign, a parameter left out of the mode (each where the robot has it; the world keeps the
    /// true robot).
    pub fn calibration(&self, robot: &mut Robot, opts: &mut CalibOptions) {
        if let Some(t) = self.flip_tie.and_then(|k| robot.ties.get_mut(k)) {
            t.relation = match t.relation {
                TieRelation::Equal => TieRelation::Opposite,
                TieRelation::Opposite => TieRelation::Equal,
            };
        }
        let left_out = self
            .leave_out
            .clone()
            .filter(|n| robot.rig.param_index(n).is_some());
        if let (Some(p), Selection::Mode { extras, .. }) = (left_out, &mut opts.selection) {
            extras.remove.push(p);
        }
    }

    /// The rows as a defective truth metric computes them.
    pub fn rows(&self, rows: &mut [RowResult]) {
        for r in rows {
            r.workspace_mm *= self.workspace_scale;
        }
    }
}
