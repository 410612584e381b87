//! The free-parameter vector: a flat vector of search variables over a start parameter set that is
//! never edited. Each variable is one "root" slot of the rig's layout plus the slots tied to it
//! (`a2 = -a1` moves with `a1`), so a tied pair is one search dimension, as in the paper.

use super::so3::{exp as exp_so3, log as log_so3, right_jacobian, skew};
use crate::robot::{
    ChainId, DhField, Frame, JointKind, MountId, ParamKind, ParamRole, Params, Robot,
};
use nalgebra::{DMatrix, Matrix3, Vector3};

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
    /// Free the rotation of the target frame on the hand (every arm's): for targets whose
    /// orientation is measured (a board, a tag), searched about the frame's own axes as
    /// `fixture.rx`, `fixture.ry`, `fixture.rz`.
    pub fixture_rotation: bool,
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
    /// For a rotation about a mount's own axis: its block in [`FreeSet::rotations`] and the axis
    /// (0 x, 1 y, 2 z). `root` is then the roll, pitch or yaw slot it moves (for reports).
    pub local: Option<(usize, usize)>,
}

/// A 6-DOF mount's rotation searched as a rotation vector `r` about the mount's own axes from
/// its start rotation `R0`: the mount's rotation is `R0 exp(r)`, written into its roll, pitch and
/// yaw slots. Roll-pitch-yaw angles are singular at pitch = +-90 deg, where roll and yaw turn
/// about one axis: a head camera's optical frame sits there in its tilt joint's DH frame (its x
/// axis along the tilt axis), and searched as angles it could turn about two of its three axes
/// only. The rotation vector is regular everywhere (as the peers' `X0 hom(x)` corrections are).
#[derive(Clone, Debug, PartialEq)]
pub struct LocalRotation {
    /// Whose rotation: the camera frame, the head mount of a head without joints, or an arm's
    /// target frame on the hand.
    pub of: RotationOf,
    /// The frame's first slot in the layout (x; roll, pitch and yaw are at +3, +4 and +5).
    pub offset: usize,
    /// The camera frame's first slot (for the head mount of a head without joints, which the
    /// camera frame follows).
    pub camera_offset: usize,
    /// The start rotation `R0`.
    pub anchor: Matrix3<f64>,
    /// The variables (indices into [`FreeSet::params`]) of the rotation about x, y and z; None:
    /// held at zero (fixed as unidentifiable).
    pub vars: [Option<usize>; 3],
}

/// The frame a [`LocalRotation`] turns.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum RotationOf {
    /// A mount: the camera frame, or the head mount of a head without joints.
    Mount(MountId),
    /// Arm `k`'s target frame on its hand.
    Fixture(usize),
}

/// The search variables of a calibration.
#[derive(Clone, Debug, PartialEq)]
pub struct FreeSet {
    /// The variables, in layout order of their roots.
    pub params: Vec<FreeParam>,
    /// Mount rotations searched about the mounts' own axes (see [`LocalRotation`]).
    pub rotations: Vec<LocalRotation>,
}

/// The layout slots a free variable's name moves: its own slot, or for a frame's rotation searched
/// about its own axes (`camera.rx`, `fixture.ry`, ...) the frame's roll, pitch and yaw, which a
/// turn about any of its axes changes together. Empty for an unknown name.
pub fn name_slots(robot: &Robot, name: &str) -> Vec<usize> {
    let rig = &robot.rig;
    if let Some(k) = rig.param_index(name) {
        return vec![k];
    }
    let Some((prefix, axis)) = name.rsplit_once('.') else {
        return Vec::new();
    };
    if !["rx", "ry", "rz"].contains(&axis) {
        return Vec::new();
    }
    ["roll", "pitch", "yaw"]
        .iter()
        .filter_map(|f| rig.param_index(&format!("{prefix}.{f}")))
        .collect()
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
        Ok(Self::from_mask(robot, &chosen)?.localize(robot, start, extras))
    }

    /// Exactly the named parameters, plus the extras' fixture, camera mount and additions (less
    /// its removals); ties still fold followers into their roots.
    /// `start` anchors the camera mount's rotation (see [`LocalRotation`]).
    pub fn from_names(
        robot: &Robot,
        start: &Params,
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
        Ok(Self::from_mask(robot, &chosen)?.localize(robot, start, extras))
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
        if extras.fixture_rotation {
            for arm in 0..rig.n_arms() {
                let f = rig.fixture_offset_of(arm);
                chosen[f + 3..f + 6].iter_mut().for_each(|c| *c = true);
            }
        }
        if extras.stereo {
            let s = rig.stereo_offset();
            chosen[s..s + 2].iter_mut().for_each(|c| *c = true);
        }
        if extras.camera_mount {
            let o = rig.mount_offset(Self::camera_mount_of(robot));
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
                local: None,
            });
        }
        if params.is_empty() {
            return Err(SelectionError::Empty);
        }
        Ok(FreeSet {
            params,
            rotations: Vec::new(),
        })
    }

    /// The mount the camera-mount extra frees: the head mount for a head without joints, else the
    /// camera frame.
    fn camera_mount_of(robot: &Robot) -> MountId {
        if robot.rig.joints(ChainId::Head).is_empty() {
            MountId::HeadMount
        } else {
            MountId::Camera
        }
    }

    /// With the camera-mount extra: its roll, pitch and yaw variables (when all three are free
    /// and untied) become the rotation about the mount's own x, y and z axes (`camera.rx`,
    /// `camera.ry`, `camera.rz`, see [`LocalRotation`]), anchored at the start's rotation; with the
    /// fixture-rotation extra, each arm's target frame likewise (`fixture.rx`, ...).
    fn localize(mut self, robot: &Robot, start: &Params, extras: &Extras) -> FreeSet {
        if start.len() != robot.rig.n_params() {
            return self;
        }
        let rig = &robot.rig;
        let mut frames = Vec::new();
        if extras.camera_mount {
            let mount = Self::camera_mount_of(robot);
            frames.push((
                RotationOf::Mount(mount),
                rig.mount_offset(mount),
                rig.mount_name(mount),
            ));
        }
        if extras.fixture_rotation {
            for arm in 0..rig.n_arms() {
                let o = rig.fixture_offset_of(arm);
                let prefix = rig.layout()[o]
                    .name
                    .rsplit_once('.')
                    .map(|(p, _)| p.to_string())
                    .unwrap_or_default();
                frames.push((RotationOf::Fixture(arm), o, prefix));
            }
        }
        for (of, offset, prefix) in frames {
            self = self.localize_one(robot, start, of, offset, &prefix);
        }
        self
    }

    /// One frame's roll, pitch and yaw variables as a [`LocalRotation`] (see [`Self::localize`]).
    fn localize_one(
        mut self,
        robot: &Robot,
        start: &Params,
        of: RotationOf,
        offset: usize,
        prefix: &str,
    ) -> FreeSet {
        // Layout: x, y, z, roll, pitch, yaw; roll turns about x, pitch about y, yaw about z.
        let idx: Vec<Option<usize>> = (3..6)
            .map(|k| {
                self.params
                    .iter()
                    .position(|p| p.root == offset + k && p.followers.is_empty())
            })
            .collect();
        let tied = robot
            .ties
            .iter()
            .any(|t| (offset + 3..offset + 6).any(|k| t.param == k || t.to == k));
        if tied || idx.iter().any(|i| i.is_none()) {
            return self;
        }
        let block = self.rotations.len();
        let mut vars = [None; 3];
        for (axis, i) in idx.into_iter().enumerate() {
            let i = i.expect("checked");
            let p = &mut self.params[i];
            p.name = format!("{prefix}.r{}", ["x", "y", "z"][axis]);
            p.local = Some((block, axis));
            vars[axis] = Some(i);
        }
        let rpy = [start[offset + 3], start[offset + 4], start[offset + 5]];
        self.rotations.push(LocalRotation {
            of,
            offset,
            camera_offset: robot.rig.mount_offset(MountId::Camera),
            anchor: Frame::from_xyz_rpy([0.0; 3], rpy).rot,
            vars,
        });
        self
    }

    /// Number of search variables.
    pub fn len(&self) -> usize {
        self.params.len()
    }

    /// True when nothing is free.
    pub fn is_empty(&self) -> bool {
        self.params.is_empty()
    }

    /// The variables' values in a full parameter vector: the roots' values, and for a mount's
    /// local rotation the rotation vector from its anchor to the vector's rotation.
    pub fn values(&self, full: &Params) -> Vec<f64> {
        let local: Vec<Vector3<f64>> = self
            .rotations
            .iter()
            .map(|b| {
                let o = b.offset;
                let r = Frame::from_xyz_rpy([0.0; 3], [full[o + 3], full[o + 4], full[o + 5]]).rot;
                log_so3(&(b.anchor.transpose() * r))
            })
            .collect();
        self.params
            .iter()
            .map(|p| match p.local {
                Some((b, axis)) => local[b][axis],
                None => full[p.root],
            })
            .collect()
    }

    /// `base` with the variables set to `x` (roots and their followers).
    pub fn apply(&self, base: &Params, x: &[f64]) -> Params {
        let mut out = base.clone();
        self.apply_into(x, &mut out);
        out
    }

    /// The rotation vector of block `b` at `x` (its fixed axes at zero).
    fn local_vector(&self, b: &LocalRotation, x: &[f64]) -> Vector3<f64> {
        Vector3::from_fn(|axis, _| b.vars[axis].map(|i| x[i]).unwrap_or(0.0))
    }

    /// Sets the variables of `out` to `x` in place.
    pub fn apply_into(&self, x: &[f64], out: &mut Params) {
        for (p, &v) in self.params.iter().zip(x) {
            if p.local.is_some() {
                continue;
            }
            out[p.root] = v;
            for &(f, s) in &p.followers {
                out[f] = s * v;
            }
        }
        for b in &self.rotations {
            let r = Frame {
                rot: b.anchor * exp_so3(&self.local_vector(b, x)),
                pos: Vector3::zeros(),
            };
            let [roll, pitch, yaw] = r.rpy();
            out[b.offset + 3] = roll;
            out[b.offset + 4] = pitch;
            out[b.offset + 5] = yaw;
        }
    }

    /// Columns of the full 3 x P Jacobian gathered into the variables' 3 x n Jacobian (a tied
    /// variable's column is its root's column plus its followers' with sign), and with `angular`
    /// the target frame's angular columns likewise (from `kin.angular`). A local rotation has no
    /// slot column: its columns come from the pose's prediction (`p_eye` and the target's rotation
    /// in `kin`), at the full parameters `params` of the variables `x`, for arm `arm`'s target.
    #[allow(clippy::too_many_arguments)]
    pub fn gather(
        &self,
        kin: &crate::robot::FixtureJacobian,
        p_eye: &Vector3<f64>,
        arm: usize,
        params: &Params,
        x: &[f64],
        out: &mut DMatrix<f64>,
        mut angular: Option<&mut DMatrix<f64>>,
    ) {
        for (c, p) in self.params.iter().enumerate() {
            if p.local.is_some() {
                continue;
            }
            for r in 0..3 {
                let mut v = kin.params[(r, p.root)];
                let mut w = kin.angular[(r, p.root)];
                for &(f, s) in &p.followers {
                    v += s * kin.params[(r, f)];
                    w += s * kin.angular[(r, f)];
                }
                out[(r, c)] = v;
                if let Some(a) = angular.as_deref_mut() {
                    a[(r, c)] = w;
                }
            }
        }
        for b in &self.rotations {
            let (pos, ang) = self.local_columns(b, p_eye, &kin.target_rotation, arm, params, x);
            for (axis, var) in b.vars.iter().enumerate() {
                if let Some(c) = *var {
                    for r in 0..3 {
                        out[(r, c)] = pos[(r, axis)];
                        if let Some(a) = angular.as_deref_mut() {
                            a[(r, c)] = ang[(r, axis)];
                        }
                    }
                }
            }
        }
    }

    /// d p_eye / d r and the target's angular velocity in the eye frame per unit r, for a local
    /// rotation vector `r` at `x`. Turning the camera frame (the last frame of the head) by `w`
    /// about its own axes moves the point in it by `p_eye x w` and turns the target by `-w`;
    /// turning the head mount of a head without joints (the camera frame `C` after it) is turning
    /// the camera by `R_C^T w`, and moves the point by `R_C^T (p_m x w)`, `p_m = C p_eye` the
    /// point in the mount's frame; turning the target frame (rotation `R_t` in the eye) by `w`
    /// about its own axes turns it by `R_t w` and leaves its centre. Through
    /// `exp(r + dr) = exp(r) exp(J_r dr)`, the columns are those times the right Jacobian.
    fn local_columns(
        &self,
        b: &LocalRotation,
        p_eye: &Vector3<f64>,
        target_rotation: &Matrix3<f64>,
        arm: usize,
        params: &Params,
        x: &[f64],
    ) -> (Matrix3<f64>, Matrix3<f64>) {
        let jr = right_jacobian(&self.local_vector(b, x));
        let (pos, ang) = match b.of {
            RotationOf::Mount(MountId::HeadMount) => {
                let o = b.camera_offset;
                let cam = Frame::from_xyz_rpy(
                    [params[o], params[o + 1], params[o + 2]],
                    [params[o + 3], params[o + 4], params[o + 5]],
                );
                let ct = cam.rot.transpose();
                (ct * skew(&(cam.rot * p_eye + cam.pos)), -ct)
            }
            RotationOf::Mount(_) => (skew(p_eye), -Matrix3::identity()),
            RotationOf::Fixture(a) if a == arm => (Matrix3::zeros(), *target_rotation),
            RotationOf::Fixture(_) => (Matrix3::zeros(), Matrix3::zeros()),
        };
        (pos * jr, ang * jr)
    }

    /// The variables' names.
    pub fn names(&self) -> Vec<String> {
        self.params.iter().map(|p| p.name.clone()).collect()
    }

    /// The set without the variables at `drop` (indices into `params`); a dropped axis of a
    /// local rotation is held at zero.
    pub fn without(&self, drop: &[usize]) -> FreeSet {
        let kept: Vec<usize> = (0..self.params.len())
            .filter(|i| !drop.contains(i))
            .collect();
        let new_index = |i: usize| kept.iter().position(|&k| k == i);
        let rotations = self
            .rotations
            .iter()
            .map(|b| LocalRotation {
                vars: b.vars.map(|v| v.and_then(new_index)),
                ..b.clone()
            })
            .collect();
        FreeSet {
            params: kept.iter().map(|&i| self.params[i].clone()).collect(),
            rotations,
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
