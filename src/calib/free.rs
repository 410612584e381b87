//! The free-parameter vector: a flat vector of search variables over a start parameter set that is
//! never edited. Each variable is one "root" slot of the rig's layout plus the slots tied to it
//! (`a2 = -a1` moves with `a1`), so a tied pair is one search dimension, as in the paper.

use crate::robot::{ChainId, DhField, JointKind, MountId, ParamKind, ParamRole, Params, Robot};
use nalgebra::{DMatrix, Matrix3xX};

/// What to calibrate.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Mode {
    /// The joint offsets of arm and head (theta; d for prismatic joints).
    Daily,
    /// The joint offsets plus every non-zero d and a, and every alpha that is not a multiple of
    /// 90 deg, of both chains, with the robot file's ties and exclusions.
    Full,
}

impl Mode {
    /// `daily` or `full`.
    pub fn as_str(self) -> &'static str {
        match self {
            Mode::Daily => "daily",
            Mode::Full => "full",
        }
    }
}

/// Optional extra blocks either mode can add.
#[derive(Clone, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Extras {
    /// Free the fixture point in the hand frame (every arm's).
    pub fixture: bool,
    /// Free the stereo head's baseline error and disparity offset (`stereo.*`).
    pub stereo: bool,
    /// Only these chains' parameters (arm names and `head`; the camera frame and head mount count
    /// as the head's); empty: every chain. The stereo slots belong to no chain.
    pub chains: Vec<String>,
    /// Free the 6-DOF camera mount: the head mount for a head without joints, else the camera frame.
    pub camera_mount: bool,
    /// More parameters by name.
    pub add: Vec<String>,
    /// Parameters to leave out by name.
    pub remove: Vec<String>,
}

/// One search variable.
#[derive(Clone, Debug, PartialEq)]
pub struct FreeParam {
    /// The root slot's name (e.g. `arm.a1`).
    pub name: String,
    /// The root slot.
    pub root: usize,
    /// Slots that follow it, with sign (+1 equal, -1 opposite).
    pub followers: Vec<(usize, f64)>,
    /// Length or angle.
    pub kind: ParamKind,
}

/// The search variables of a calibration.
#[derive(Clone, Debug, PartialEq)]
pub struct FreeSet {
    /// The variables, in layout order of their roots.
    pub params: Vec<FreeParam>,
}

/// A parameter selection that cannot be built.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SelectionError {
    /// A name that is not a parameter of the robot.
    #[error("`{0}` is not a parameter of this robot (names look like arm.theta1, head.d2, arm_mount.yaw, camera.x, fixture.z)")]
    Unknown(String),
    /// The selection frees nothing.
    #[error("the selection frees no parameter")]
    Empty,
    /// A chain name that is not one of the robot's.
    #[error("`{0}` is not a chain of this robot (its chains: {1})")]
    UnknownChain(String, String),
}

fn is_multiple_of_90deg(v: f64) -> bool {
    let q = v / std::f64::consts::FRAC_PI_2;
    (q - q.round()).abs() < 1e-9
}

impl FreeSet {
    /// The slots a mode frees for `robot`, judged on the start values (`start` decides what is
    /// "non-zero"), with ties folded in.
    pub fn for_mode(
        robot: &Robot,
        start: &Params,
        mode: Mode,
        extras: &Extras,
    ) -> Result<FreeSet, SelectionError> {
        let rig = &robot.rig;
        let mut chosen = vec![false; rig.n_params()];
        for (k, info) in rig.layout().iter().enumerate() {
            if let ParamRole::Dh { chain, link, field } = info.role {
                let kind = rig.joints(chain)[link].kind;
                let offset = matches!(
                    (kind, field),
                    (JointKind::Revolute, DhField::Theta) | (JointKind::Prismatic, DhField::D)
                );
                chosen[k] = match mode {
                    Mode::Daily => offset,
                    Mode::Full => {
                        let v = start[k];
                        offset
                            || match field {
                                DhField::D | DhField::A => v.abs() > 1e-12,
                                DhField::Alpha => !is_multiple_of_90deg(v),
                                DhField::Theta => true,
                            }
                    }
                };
            }
        }
        if mode == Mode::Full {
            for &k in &robot.full_exclude {
                chosen[k] = false;
            }
        }
        Self::apply_extras(robot, &mut chosen, extras)?;
        Self::from_mask(robot, &chosen)
    }

    /// Exactly the named parameters, plus the extras' fixture, camera mount and additions (less
    /// its removals); ties still fold followers into their roots.
    pub fn from_names(
        robot: &Robot,
        names: &[String],
        extras: &Extras,
    ) -> Result<FreeSet, SelectionError> {
        let mut chosen = vec![false; robot.rig.n_params()];
        for n in names {
            let k = robot
                .rig
                .param_index(n)
                .ok_or_else(|| SelectionError::Unknown(n.clone()))?;
            chosen[k] = true;
        }
        Self::apply_extras(robot, &mut chosen, extras)?;
        Self::from_mask(robot, &chosen)
    }

    /// Marks the extras' slots in `chosen`: the fixture point, the camera mount (the head mount
    /// for a head without joints), then the names to add and to remove.
    fn apply_extras(
        robot: &Robot,
        chosen: &mut [bool],
        extras: &Extras,
    ) -> Result<(), SelectionError> {
        let rig = &robot.rig;
        if extras.fixture {
            for arm in 0..rig.n_arms() {
                let f = rig.fixture_offset_of(arm);
                chosen[f..f + 3].iter_mut().for_each(|c| *c = true);
            }
        }
        if extras.stereo {
            let s = rig.stereo_offset();
            chosen[s..s + 2].iter_mut().for_each(|c| *c = true);
        }
        if extras.camera_mount {
            let m = if rig.joints(ChainId::Head).is_empty() {
                MountId::HeadMount
            } else {
                MountId::Camera
            };
            let o = rig.mount_offset(m);
            chosen[o..o + 6].iter_mut().for_each(|c| *c = true);
        }
        for name in &extras.add {
            let k = rig
                .param_index(name)
                .ok_or_else(|| SelectionError::Unknown(name.clone()))?;
            chosen[k] = true;
        }
        for name in &extras.remove {
            let k = rig
                .param_index(name)
                .ok_or_else(|| SelectionError::Unknown(name.clone()))?;
            chosen[k] = false;
        }
        if !extras.chains.is_empty() {
            let mut keep = Vec::new();
            for name in &extras.chains {
                let c = rig.chain_by_name(name).ok_or_else(|| {
                    SelectionError::UnknownChain(
                        name.clone(),
                        rig.chains()
                            .into_iter()
                            .map(|c| rig.chain_name(c).to_string())
                            .collect::<Vec<_>>()
                            .join(", "),
                    )
                })?;
                keep.push(c);
            }
            for (k, c) in chosen.iter_mut().enumerate() {
                if let Some(chain) = rig.chain_of(k) {
                    if !keep.contains(&chain) {
                        *c = false;
                    }
                }
            }
        }
        Ok(())
    }

    fn from_mask(robot: &Robot, chosen: &[bool]) -> Result<FreeSet, SelectionError> {
        let rig = &robot.rig;
        let mut params = Vec::new();
        for (k, info) in rig.layout().iter().enumerate() {
            // A follower is never a variable of its own: it moves with its root when the root is free.
            let is_follower = robot.ties.iter().any(|t| t.param == k);
            let root_free_via_follower = robot.ties.iter().any(|t| t.to == k && chosen[t.param]);
            if is_follower || !(chosen[k] || root_free_via_follower) {
                continue;
            }
            let followers = robot
                .ties
                .iter()
                .filter(|t| t.to == k)
                .map(|t| (t.param, t.relation.sign()))
                .collect();
            params.push(FreeParam {
                name: info.name.clone(),
                root: k,
                followers,
                kind: info.kind,
            });
        }
        if params.is_empty() {
            return Err(SelectionError::Empty);
        }
        Ok(FreeSet { params })
    }

    /// Number of search variables.
    pub fn len(&self) -> usize {
        self.params.len()
    }

    /// True when nothing is free.
    pub fn is_empty(&self) -> bool {
        self.params.is_empty()
    }

    /// The variables' values in a full parameter vector (the roots' values).
    pub fn values(&self, full: &Params) -> Vec<f64> {
        self.params.iter().map(|p| full[p.root]).collect()
    }

    /// `base` with the variables set to `x` (roots and their followers).
    pub fn apply(&self, base: &Params, x: &[f64]) -> Params {
        let mut out = base.clone();
        self.apply_into(x, &mut out);
        out
    }

    /// Sets the variables of `out` to `x` in place.
    pub fn apply_into(&self, x: &[f64], out: &mut Params) {
        for (p, &v) in self.params.iter().zip(x) {
            out[p.root] = v;
            for &(f, s) in &p.followers {
                out[f] = s * v;
            }
        }
    }

    /// Columns of the full 3 x P Jacobian gathered into the variables' 3 x n Jacobian (a tied
    /// variable's column is its root's column plus its followers' with sign).
    pub fn gather(&self, full: &Matrix3xX<f64>, out: &mut DMatrix<f64>, row0: usize) {
        for (c, p) in self.params.iter().enumerate() {
            for r in 0..3 {
                let mut v = full[(r, p.root)];
                for &(f, s) in &p.followers {
                    v += s * full[(r, f)];
                }
                out[(row0 + r, c)] = v;
            }
        }
    }

    /// The variables' names.
    pub fn names(&self) -> Vec<String> {
        self.params.iter().map(|p| p.name.clone()).collect()
    }

    /// The set without the variables at `drop` (indices into `params`).
    pub fn without(&self, drop: &[usize]) -> FreeSet {
        FreeSet {
            params: self
                .params
                .iter()
                .enumerate()
                .filter(|(i, _)| !drop.contains(i))
                .map(|(_, p)| p.clone())
                .collect(),
        }
    }

    /// A readable description of the variable: `arm.a1 (= -arm.a2)`.
    pub fn describe(&self, robot: &Robot, i: usize) -> String {
        let p = &self.params[i];
        let mut s = p.name.clone();
        for &(f, sign) in &p.followers {
            let n = &robot.rig.layout()[f].name;
            s.push_str(&format!(" (= {}{n})", if sign < 0.0 { "-" } else { "" }));
        }
        s
    }
}
