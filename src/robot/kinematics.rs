//! Forward kinematics and exact Jacobians of the fixture as the eye sees it.
//!
//! Every chain is a program of elementary screws (see [`Elementary`]): a 6-DOF mount is
//! `Tx Ty Tz Rz Ry Rx`, a modified-DH link is `Tx(a) Rx(alpha) Tz(d) Rz(theta + q)`. A screw's
//! parameter enters only through that screw, and `E(v + dv) = E(v) E(dv)`, so perturbing the
//! parameter moves everything after it by the same screw about the world axis `u` through the
//! world point `o` where the screw acts: a point `p` downstream moves by `u` (translation) or
//! `u x (p - o)` (rotation) per unit. One forward pass therefore gives the prediction and every
//! column of its Jacobian, analytically; no finite differences.

use super::frame::{Elementary, Frame};
use super::model::{ChainId, Params, Rig, Step};
use nalgebra::{Matrix3, Matrix3xX, Vector3};

/// A screw's world axis (unit vector) and a point on it.
pub(crate) type ScrewAxis = (Vector3<f64>, Vector3<f64>);

/// Invalid input to a kinematic evaluation.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum KinematicsError {
    /// The number of joint values does not match the chain.
    #[error("the {chain} chain has {expected} joints but {got} values were given")]
    JointCount {
        /// Which chain (its name: `arm`, `right`, `head`, ...).
        chain: String,
        /// Joints in the model.
        expected: usize,
        /// Values given.
        got: usize,
    },
    /// A joint value is NaN or infinite.
    #[error("joint {index} ({name}) of the {chain} chain is not a finite number ({value})")]
    NonFiniteJoint {
        /// Which chain.
        chain: String,
        /// 1-based joint index.
        index: usize,
        /// Joint name.
        name: String,
        /// The value.
        value: f64,
    },
    /// The parameter vector does not belong to this rig.
    #[error("the parameter vector has {got} values but the rig {rig} needs {expected}")]
    ParamCount {
        /// Rig name.
        rig: String,
        /// Slots in the layout.
        expected: usize,
        /// Values given.
        got: usize,
    },
    /// An arm the rig does not have.
    #[error("the rig {rig} has {arms} arm(s); arm {arm} does not exist")]
    NoSuchArm {
        /// Rig name.
        rig: String,
        /// Arms it has.
        arms: usize,
        /// The index asked for.
        arm: usize,
    },
}

/// The derivatives of the fixture position in the eye frame, and the scratch space to compute them
/// (allocate once with [`Rig::jacobian_buffer`], reuse for every pose: every call overwrites it).
#[derive(Clone, Debug)]
pub struct FixtureJacobian {
    /// `d p_eye / d params`: 3 x `rig.n_params()`, columns in layout order.
    pub params: Matrix3xX<f64>,
    /// The target frame's rotation in the eye frame (the fixture's frame, for a target whose
    /// orientation is measured), at the last evaluation.
    pub target_rotation: Matrix3<f64>,
    /// `d w / d params`: 3 x `rig.n_params()`, the target frame's angular velocity in the eye
    /// frame per unit change of each slot (`R_t -> exp(w dt) R_t`): a turn about a step's axis
    /// for a rotation slot, nothing for a length.
    pub angular: Matrix3xX<f64>,
    /// `d p_eye / d q_arm`: 3 x the joints of the arm of the last full evaluation.
    pub arm: Matrix3xX<f64>,
    /// `d p_eye / d q_head`: 3 x head joints.
    pub head: Matrix3xX<f64>,
    arm_axes: Vec<ScrewAxis>,
    head_axes: Vec<ScrewAxis>,
}

impl Rig {
    /// A Jacobian buffer sized for this rig.
    pub fn jacobian_buffer(&self) -> FixtureJacobian {
        let most = self.arms.iter().map(|a| a.steps.len()).max().unwrap_or(0);
        FixtureJacobian {
            params: Matrix3xX::zeros(self.n_params()),
            target_rotation: Matrix3::identity(),
            angular: Matrix3xX::zeros(self.n_params()),
            arm: Matrix3xX::zeros(self.readings(ChainId::Arm(0)).len()),
            head: Matrix3xX::zeros(self.readings(ChainId::Head).len()),
            arm_axes: vec![(Vector3::zeros(), Vector3::zeros()); most],
            head_axes: vec![(Vector3::zeros(), Vector3::zeros()); self.head_steps.len()],
        }
    }

    /// Checks a parameter vector and joint values against the model.
    pub fn check(&self, params: &Params, chain: ChainId, q: &[f64]) -> Result<(), KinematicsError> {
        if params.len() != self.n_params() {
            return Err(KinematicsError::ParamCount {
                rig: self.name().to_string(),
                expected: self.n_params(),
                got: params.len(),
            });
        }
        self.check_joints(chain, q)
    }

    /// Checks joint readings against a chain: that it exists, the count and finiteness.
    pub fn check_joints(&self, chain: ChainId, q: &[f64]) -> Result<(), KinematicsError> {
        if let ChainId::Arm(k) = chain {
            if k >= self.n_arms() {
                return Err(KinematicsError::NoSuchArm {
                    rig: self.name().to_string(),
                    arms: self.n_arms(),
                    arm: k,
                });
            }
        }
        let joints = self.readings(chain);
        if q.len() != joints.len() {
            return Err(KinematicsError::JointCount {
                chain: self.chain_name(chain).to_string(),
                expected: joints.len(),
                got: q.len(),
            });
        }
        if let Some((i, v)) = q.iter().enumerate().find(|(_, v)| !v.is_finite()) {
            return Err(KinematicsError::NonFiniteJoint {
                chain: self.chain_name(chain).to_string(),
                index: i + 1,
                name: joints[i].name.clone(),
                value: *v,
            });
        }
        Ok(())
    }

    /// Prepares a parameter vector for many evaluations: every run of pose-independent screws
    /// (mounts, camera, the `Tx(a) Rx(alpha) Tz(d)` of each link) is multiplied out once, and the
    /// joint offsets' sines and cosines are computed once; per pose only the joints remain. The value
    /// borrows `params` and cannot drift from it.
    pub fn prepare<'a>(&'a self, params: &'a Params) -> Result<Prepared<'a>, KinematicsError> {
        if params.len() != self.n_params() {
            return Err(KinematicsError::ParamCount {
                rig: self.name().to_string(),
                expected: self.n_params(),
                got: params.len(),
            });
        }
        Ok(Prepared {
            rig: self,
            params,
            arms: self
                .arms
                .iter()
                .map(|a| Program::compile(&a.steps, params))
                .collect(),
            head: Program::compile(&self.head_steps, params),
        })
    }

    /// The chain's last DH frame in the chain's own base frame: the product `A_1 ... A_n` alone
    /// (no mount, no camera), with `A_j = Trans(x, a_j) Rot(x, alpha_j) Trans(z, d_j) Rot(z, theta_j + q_j)`.
    ///
    /// ```
    /// # use handeye::robot::*;
    /// // A planar 2R arm, links 1 m and 0.5 m: A_1 = Rot(z, q1), A_2 = Trans(x, 1) Rot(z, q2),
    /// // the tip frame A_3 = Trans(x, 0.5) is a third link without a joint range.
    /// let j = |n: &str| Joint { name: n.into(), kind: JointKind::Revolute, lower: -3.0, upper: 3.0 };
    /// let rig = Rig::new("planar", vec![j("q1"), j("q2"), j("tip")], vec![]).unwrap();
    /// let mut p = rig.zero_params();
    /// p[rig.dh_index(ChainId::Arm(0), 1, DhField::A)] = 1.0;
    /// p[rig.dh_index(ChainId::Arm(0), 2, DhField::A)] = 0.5;
    /// let q = [std::f64::consts::FRAC_PI_2, -std::f64::consts::FRAC_PI_2, 0.0];
    /// let t = rig.chain_pose(&p, ChainId::Arm(0), &q).unwrap();
    /// assert!((t.pos - nalgebra::Vector3::new(0.5, 1.0, 0.0)).norm() < 1e-12);
    /// ```
    pub fn chain_pose(
        &self,
        params: &Params,
        chain: ChainId,
        q: &[f64],
    ) -> Result<Frame, KinematicsError> {
        self.prepare(params)?.chain_pose(chain, q)
    }

    /// Arm 0's hand frame (its last DH frame) in the body frame: the arm's mount, then
    /// `A_1 ... A_n`. For another arm see [`Rig::hand_pose_of`].
    pub fn hand_pose(&self, params: &Params, q_arm: &[f64]) -> Result<Frame, KinematicsError> {
        self.hand_pose_of(params, 0, q_arm)
    }

    /// Arm `arm`'s hand frame in the body frame.
    pub fn hand_pose_of(
        &self,
        params: &Params,
        arm: usize,
        q_arm: &[f64],
    ) -> Result<Frame, KinematicsError> {
        self.prepare(params)?.hand_pose_of(arm, q_arm)
    }

    /// The camera's optical frame (OpenCV: x right, y down, z forward) in the body frame: head mount,
    /// the head's `A_1 ... A_n`, then the camera transform.
    pub fn camera_pose(&self, params: &Params, q_head: &[f64]) -> Result<Frame, KinematicsError> {
        self.prepare(params)?.camera_pose(q_head)
    }

    /// Arm 0's fixture centre in the body frame.
    pub fn fixture_in_body(
        &self,
        params: &Params,
        q_arm: &[f64],
    ) -> Result<Vector3<f64>, KinematicsError> {
        self.prepare(params)?.fixture_in_body_of(0, q_arm)
    }

    /// Arm `arm`'s fixture centre in the body frame.
    pub fn fixture_in_body_of(
        &self,
        params: &Params,
        arm: usize,
        q_arm: &[f64],
    ) -> Result<Vector3<f64>, KinematicsError> {
        self.prepare(params)?.fixture_in_body_of(arm, q_arm)
    }

    /// The paper's prediction of arm 0's fixture in the eye (camera) frame,
    /// `P_e,i = (T_ce,i)^-1 T_c,i P_e`.
    pub fn fixture_in_eye(
        &self,
        params: &Params,
        q_arm: &[f64],
        q_head: &[f64],
    ) -> Result<Vector3<f64>, KinematicsError> {
        self.fixture_in_eye_of(params, 0, q_arm, q_head)
    }

    /// The prediction of arm `arm`'s fixture in the eye frame.
    pub fn fixture_in_eye_of(
        &self,
        params: &Params,
        arm: usize,
        q_arm: &[f64],
        q_head: &[f64],
    ) -> Result<Vector3<f64>, KinematicsError> {
        let prep = self.prepare(params)?;
        Ok(prep.fixture_in_eye_at(&self.prepare_pose_of(arm, q_arm, q_head)?))
    }

    /// What the stereo head reports for arm `arm`'s fixture (see [`Prepared::measured`]).
    pub fn measured(
        &self,
        params: &Params,
        arm: usize,
        q_arm: &[f64],
        q_head: &[f64],
    ) -> Result<Vector3<f64>, KinematicsError> {
        self.prepare(params)?.measured(arm, q_arm, q_head)
    }

    /// The prediction of [`Rig::fixture_in_eye`] and, in `jac`, its exact derivatives with respect
    /// to every parameter slot and every joint reading.
    ///
    /// ```
    /// # use handeye::robot::*;
    /// let j = |n: &str| Joint { name: n.into(), kind: JointKind::Revolute, lower: -3.0, upper: 3.0 };
    /// let rig = Rig::new("one link", vec![j("q1")], vec![]).unwrap();
    /// let mut p = rig.zero_params();
    /// p[rig.fixture_offset()] = 1.0; // ball 1 m along the hand's x axis
    /// let mut jac = rig.jacobian_buffer();
    /// let ball = rig.fixture_in_eye_jacobian(&p, &[0.0], &[], &mut jac).unwrap();
    /// assert!((ball - nalgebra::Vector3::new(1.0, 0.0, 0.0)).norm() < 1e-12);
    /// // Turning the joint moves the ball along +y at 1 m/rad.
    /// assert!((jac.arm.column(0) - nalgebra::Vector3::new(0.0, 1.0, 0.0)).norm() < 1e-12);
    /// ```
    pub fn fixture_in_eye_jacobian(
        &self,
        params: &Params,
        q_arm: &[f64],
        q_head: &[f64],
        jac: &mut FixtureJacobian,
    ) -> Result<Vector3<f64>, KinematicsError> {
        self.fixture_in_eye_jacobian_of(params, 0, q_arm, q_head, jac)
    }

    /// [`Rig::fixture_in_eye_jacobian`] for arm `arm`.
    pub fn fixture_in_eye_jacobian_of(
        &self,
        params: &Params,
        arm: usize,
        q_arm: &[f64],
        q_head: &[f64],
        jac: &mut FixtureJacobian,
    ) -> Result<Vector3<f64>, KinematicsError> {
        let prep = self.prepare(params)?;
        Ok(prep.fixture_in_eye_jacobian_at(&self.prepare_pose_of(arm, q_arm, q_head)?, jac))
    }
}

/// Which Jacobian columns a caller needs (a calibration needs only its free parameters'), by step.
/// Build once with [`Rig::step_mask`].
#[derive(Clone, Debug, PartialEq)]
pub struct StepMask {
    arms: Vec<Vec<bool>>,
    head: Vec<bool>,
    fixtures: Vec<[bool; 6]>,
}

impl Rig {
    /// The steps whose parameter slot is wanted (`wanted[slot]`, length `n_params`).
    pub fn step_mask(&self, wanted: &[bool]) -> StepMask {
        let get = |k: usize| wanted.get(k).copied().unwrap_or(false);
        StepMask {
            arms: self
                .arms
                .iter()
                .map(|a| a.steps.iter().map(|s| get(s.param)).collect())
                .collect(),
            head: self.head_steps.iter().map(|s| get(s.param)).collect(),
            fixtures: self
                .arms
                .iter()
                .map(|a| {
                    let f0 = a.fixture_offset;
                    std::array::from_fn(|k| get(f0 + k))
                })
                .collect(),
        }
    }

    fn full_mask(&self) -> StepMask {
        self.step_mask(&vec![true; self.n_params()])
    }

    /// Checks arm 0's and the head's readings and prepares them (see [`PreparedPose`]).
    pub fn prepare_pose(
        &self,
        q_arm: &[f64],
        q_head: &[f64],
    ) -> Result<PreparedPose, KinematicsError> {
        self.prepare_pose_of(0, q_arm, q_head)
    }

    /// Checks arm `arm`'s and the head's readings and prepares them: a pose in which arm `arm`'s
    /// fixture is seen.
    pub fn prepare_pose_of(
        &self,
        arm: usize,
        q_arm: &[f64],
        q_head: &[f64],
    ) -> Result<PreparedPose, KinematicsError> {
        self.check_joints(ChainId::Arm(arm), q_arm)?;
        self.check_joints(ChainId::Head, q_head)?;
        Ok(PreparedPose {
            arm,
            q_arm: q_arm.to_vec(),
            q_head: q_head.to_vec(),
            cs_arm: reading_trig(q_arm),
            cs_head: reading_trig(q_head),
        })
    }
}

/// Joint readings checked against a rig, with the cosine and sine of each reading computed once:
/// a calibration evaluates the same poses under thousands of parameter vectors.
#[derive(Clone, Debug, PartialEq)]
pub struct PreparedPose {
    arm: usize,
    q_arm: Vec<f64>,
    q_head: Vec<f64>,
    cs_arm: Vec<(f64, f64)>,
    cs_head: Vec<(f64, f64)>,
}

impl PreparedPose {
    /// The arm whose fixture this pose sees.
    pub fn arm(&self) -> usize {
        self.arm
    }

    /// The arm readings.
    pub fn q_arm(&self) -> &[f64] {
        &self.q_arm
    }

    /// The head readings.
    pub fn q_head(&self) -> &[f64] {
        &self.q_head
    }
}

/// A chain program with its pose-independent runs multiplied out.
#[derive(Clone, Debug)]
struct Program {
    ops: Vec<Op>,
    /// Per step: cosine and sine of the rotation parameter (of the offset, for a joint).
    cs: Vec<(f64, f64)>,
    /// Per step inside a fused run: its axis and point in the frame where the run starts.
    local: Vec<ScrewAxis>,
}

#[derive(Clone, Debug)]
enum Op {
    /// Steps `first..end`, none driven by a joint, as one transform.
    Fused {
        frame: Frame,
        first: usize,
        end: usize,
    },
    /// A joint-driven step.
    Joint(usize),
}

impl Program {
    fn compile(steps: &[Step], params: &Params) -> Program {
        let cs = step_trig(steps, params);
        let mut local = vec![(Vector3::zeros(), Vector3::zeros()); steps.len()];
        let mut ops = Vec::new();
        let mut k = 0;
        while k < steps.len() {
            if steps[k].joint.is_some() {
                ops.push(Op::Joint(k));
                k += 1;
                continue;
            }
            let first = k;
            let mut f = Frame::identity();
            while k < steps.len() && steps[k].joint.is_none() {
                let st = &steps[k];
                let axis = elem_axis(st.elem);
                local[k] = (f.rot.column(axis.index()).into_owned(), f.pos);
                match st.elem {
                    Elementary::Rot(a) => f.rotate_cs(a, cs[k].0, cs[k].1),
                    Elementary::Trans(a) => f.translate(a, params[st.param]),
                }
                k += 1;
            }
            ops.push(Op::Fused {
                frame: f,
                first,
                end: k,
            });
        }
        Program { ops, cs, local }
    }
}

fn elem_axis(e: Elementary) -> super::frame::Axis {
    match e {
        Elementary::Trans(a) | Elementary::Rot(a) => a,
    }
}

/// `f = f * E(step)` for a joint-driven step: rotation by angle addition of the prepared offset
/// trig and the reading's, or translation by offset plus reading.
#[inline(always)]
fn apply_joint(
    f: &mut Frame,
    st: &Step,
    cs: (f64, f64),
    params: &[f64],
    q: &[f64],
    q_cs: &[(f64, f64)],
) {
    let j = st.joint.unwrap_or(0);
    match st.elem {
        Elementary::Rot(axis) => {
            let (cq, sq) = q_cs[j];
            f.rotate_cs(axis, cs.0 * cq - cs.1 * sq, cs.1 * cq + cs.0 * sq)
        }
        Elementary::Trans(axis) => f.translate(axis, params[st.param] + q[j]),
    }
}

/// Runs a program at given readings; with `record`, stores the world axis and point of every step
/// the mask wants.
fn run_program(
    prog: &Program,
    steps: &[Step],
    params: &[f64],
    q: &[f64],
    q_cs: &[(f64, f64)],
    mut record: Option<(&[bool], &mut [ScrewAxis])>,
) -> Frame {
    let mut f = Frame::identity();
    for op in &prog.ops {
        match *op {
            Op::Fused {
                ref frame,
                first,
                end,
            } => {
                if let Some((want, axes)) = record.as_mut() {
                    for i in first..end {
                        if want[i] {
                            let (a, p) = &prog.local[i];
                            axes[i] = (f.rot * a, f.rot * p + f.pos);
                        }
                    }
                }
                f = f.compose(frame);
            }
            Op::Joint(k) => {
                let st = &steps[k];
                if let Some((want, axes)) = record.as_mut() {
                    if want[k] {
                        axes[k] = (f.rot.column(elem_axis(st.elem).index()).into_owned(), f.pos);
                    }
                }
                apply_joint(&mut f, st, prog.cs[k], params, q, q_cs);
            }
        }
    }
    f
}

/// A parameter vector ready for many evaluations (see [`Rig::prepare`]): immutable, derived from
/// the parameters it borrows.
#[derive(Clone, Debug)]
pub struct Prepared<'a> {
    rig: &'a Rig,
    params: &'a Params,
    arms: Vec<Program>,
    head: Program,
}

impl Prepared<'_> {
    /// The parameters this was prepared from.
    pub fn params(&self) -> &Params {
        self.params
    }

    fn chain_steps(&self, chain: ChainId) -> &[Step] {
        match chain {
            ChainId::Arm(k) => &self.rig.arms[k].steps,
            ChainId::Head => &self.rig.head_steps,
            ChainId::Torso => &self.rig.torso_steps,
        }
    }

    /// Where a chain's own DH steps start in its program: after its mount, and for a chain on
    /// the torso after the torso's mount and links and its own mount.
    fn own_dh_start(&self, chain: ChainId) -> usize {
        match self.rig.n_torso(chain) {
            0 => 6,
            nt => 6 + 4 * nt + 6,
        }
    }

    /// See [`Rig::chain_pose`].
    pub fn chain_pose(&self, chain: ChainId, q: &[f64]) -> Result<Frame, KinematicsError> {
        self.rig.check_joints(chain, q)?;
        let q_cs = reading_trig(q);
        // Only the chain's own DH links: no mount in front (nor the torso a chain rides on), no
        // camera behind. A rare call: step by step.
        let n_links = self.rig.joints(chain).len();
        let start = self.own_dh_start(chain);
        let steps = &self.chain_steps(chain)[start..start + 4 * n_links];
        let v = self.params.as_slice();
        let mut f = Frame::identity();
        for st in steps {
            if st.joint.is_some() {
                let (s, c) = v[st.param].sin_cos();
                apply_joint(&mut f, st, (c, s), v, q, &q_cs);
            } else {
                f.apply(st.elem, v[st.param]);
            }
        }
        Ok(f)
    }

    /// Every frame of a chain in the body frame: the mount frame, then the frame after each link
    /// (`[M, M A_1, ..., M A_1 ... A_n]`, n + 1 frames). For a chain on the torso the links are
    /// the torso's and then its own (one frame per reading), its own mount within the first of
    /// its own links' frames: `frames[j + 1]` is the frame joint `j` of its readings turns.
    pub fn link_frames(&self, chain: ChainId, q: &[f64]) -> Result<Vec<Frame>, KinematicsError> {
        self.rig.check_joints(chain, q)?;
        let q_cs = reading_trig(q);
        let n_links = self.rig.joints(chain).len();
        let steps = &self.chain_steps(chain)[..self.own_dh_start(chain) + 4 * n_links];
        let v = self.params.as_slice();
        let mut f = Frame::identity();
        let mut out = Vec::with_capacity(q.len() + 1);
        for (k, st) in steps.iter().enumerate() {
            if st.joint.is_some() {
                let (s, c) = v[st.param].sin_cos();
                apply_joint(&mut f, st, (c, s), v, q, &q_cs);
            } else {
                f.apply(st.elem, v[st.param]);
            }
            // A link ends with its theta screw; the first mount with its sixth step.
            let ends_link = matches!(
                self.rig.layout()[st.param].role,
                super::model::ParamRole::Dh {
                    field: super::model::DhField::Theta,
                    ..
                }
            );
            if k == 5 || ends_link {
                out.push(f);
            }
        }
        Ok(out)
    }

    fn hand_at(&self, arm: usize, q: &[f64], q_cs: &[(f64, f64)]) -> Frame {
        run_program(
            &self.arms[arm],
            &self.rig.arms[arm].steps,
            self.params.as_slice(),
            q,
            q_cs,
            None,
        )
    }

    fn camera_at(&self, q: &[f64], q_cs: &[(f64, f64)]) -> Frame {
        run_program(
            &self.head,
            &self.rig.head_steps,
            self.params.as_slice(),
            q,
            q_cs,
            None,
        )
    }

    /// See [`Rig::hand_pose`] (arm 0).
    pub fn hand_pose(&self, q_arm: &[f64]) -> Result<Frame, KinematicsError> {
        self.hand_pose_of(0, q_arm)
    }

    /// See [`Rig::hand_pose_of`].
    pub fn hand_pose_of(&self, arm: usize, q_arm: &[f64]) -> Result<Frame, KinematicsError> {
        self.rig.check_joints(ChainId::Arm(arm), q_arm)?;
        Ok(self.hand_at(arm, q_arm, &reading_trig(q_arm)))
    }

    /// See [`Rig::camera_pose`].
    pub fn camera_pose(&self, q_head: &[f64]) -> Result<Frame, KinematicsError> {
        self.rig.check_joints(ChainId::Head, q_head)?;
        Ok(self.camera_at(q_head, &reading_trig(q_head)))
    }

    /// See [`Rig::fixture_in_body`] (arm 0).
    pub fn fixture_in_body(&self, q_arm: &[f64]) -> Result<Vector3<f64>, KinematicsError> {
        self.fixture_in_body_of(0, q_arm)
    }

    /// See [`Rig::fixture_in_body_of`].
    pub fn fixture_in_body_of(
        &self,
        arm: usize,
        q_arm: &[f64],
    ) -> Result<Vector3<f64>, KinematicsError> {
        Ok(self
            .hand_pose_of(arm, q_arm)?
            .transform_point(&self.params.fixture_of(self.rig, arm)))
    }

    /// See [`Rig::fixture_in_eye`] (arm 0).
    pub fn fixture_in_eye(
        &self,
        q_arm: &[f64],
        q_head: &[f64],
    ) -> Result<Vector3<f64>, KinematicsError> {
        Ok(self.fixture_in_eye_at(&self.rig.prepare_pose(q_arm, q_head)?))
    }

    /// The fixture of the pose's arm in the eye frame at a prepared pose (no checks, no
    /// trigonometry left to do).
    pub fn fixture_in_eye_at(&self, pose: &PreparedPose) -> Vector3<f64> {
        let hand = self.hand_at(pose.arm, &pose.q_arm, &pose.cs_arm);
        let cam = self.camera_at(&pose.q_head, &pose.cs_head);
        cam.inverse_transform_point(
            &hand.transform_point(&self.params.fixture_of(self.rig, pose.arm)),
        )
    }

    /// The target frame of the pose's arm in the eye frame at a prepared pose: its centre (the
    /// fixture point, as [`Self::fixture_in_eye_at`]) and its rotation (the fixture's frame: what a
    /// board's or a tag's detected pose is compared with).
    pub fn target_in_eye_at(&self, pose: &PreparedPose) -> Frame {
        let hand = self.hand_at(pose.arm, &pose.q_arm, &pose.cs_arm);
        let cam = self.camera_at(&pose.q_head, &pose.cs_head);
        let target = hand.compose(&self.params.fixture_frame_of(self.rig, pose.arm));
        cam.inverse().compose(&target)
    }

    /// What the stereo head reports for arm `arm`'s fixture at these readings: the prediction a
    /// measurement is compared with ([`Rig::stereo_apparent`] of [`Rig::fixture_in_eye_of`]).
    pub fn measured(
        &self,
        arm: usize,
        q_arm: &[f64],
        q_head: &[f64],
    ) -> Result<Vector3<f64>, KinematicsError> {
        Ok(self.measured_at(&self.rig.prepare_pose_of(arm, q_arm, q_head)?))
    }

    /// What the stereo head reports for the fixture at a prepared pose: [`Self::fixture_in_eye_at`]
    /// through the stereo slots ([`Rig::stereo_apparent`]); the same point when both are zero.
    pub fn measured_at(&self, pose: &PreparedPose) -> Vector3<f64> {
        let p = self.fixture_in_eye_at(pose);
        self.rig.stereo_apparent(self.params, &p).0
    }

    /// See [`Rig::fixture_in_eye_jacobian`] (arm 0).
    pub fn fixture_in_eye_jacobian(
        &self,
        q_arm: &[f64],
        q_head: &[f64],
        jac: &mut FixtureJacobian,
    ) -> Result<Vector3<f64>, KinematicsError> {
        Ok(self.fixture_in_eye_jacobian_at(&self.rig.prepare_pose(q_arm, q_head)?, jac))
    }

    /// The fixture in the eye frame and its full Jacobian (every slot, every joint) at a prepared
    /// pose. The stereo columns are zero: this is the kinematic prediction.
    pub fn fixture_in_eye_jacobian_at(
        &self,
        pose: &PreparedPose,
        jac: &mut FixtureJacobian,
    ) -> Vector3<f64> {
        let all = self.rig.full_mask();
        let p = self.jacobian_impl(pose, &all, true, jac);
        let s0 = self.rig.stereo_offset();
        for k in 0..2 {
            jac.params.set_column(s0 + k, &Vector3::zeros());
            jac.angular.set_column(s0 + k, &Vector3::zeros());
        }
        p
    }

    /// The fixture in the eye frame and the Jacobian columns `mask` wants (the other columns of
    /// `jac.params` and the joint columns are left as they were).
    pub fn fixture_in_eye_jacobian_masked(
        &self,
        pose: &PreparedPose,
        mask: &StepMask,
        jac: &mut FixtureJacobian,
    ) -> Vector3<f64> {
        self.jacobian_impl(pose, mask, false, jac)
    }

    fn jacobian_impl(
        &self,
        pose: &PreparedPose,
        mask: &StepMask,
        joints: bool,
        jac: &mut FixtureJacobian,
    ) -> Vector3<f64> {
        let rig = self.rig;
        let arm = pose.arm;
        let arm_steps = &rig.arms[arm].steps;
        if jac.params.ncols() != rig.n_params()
            || jac.angular.ncols() != rig.n_params()
            || jac.arm_axes.len() < arm_steps.len()
            || jac.head_axes.len() != rig.head_steps.len()
        {
            *jac = rig.jacobian_buffer();
        }
        if joints && jac.arm.ncols() != rig.arms[arm].readings.len() {
            jac.arm = Matrix3xX::zeros(rig.arms[arm].readings.len());
        }
        let v = self.params.as_slice();
        let hand = run_program(
            &self.arms[arm],
            arm_steps,
            v,
            &pose.q_arm,
            &pose.cs_arm,
            Some((&mask.arms[arm], &mut jac.arm_axes[..arm_steps.len()])),
        );
        let cam = run_program(
            &self.head,
            &rig.head_steps,
            v,
            &pose.q_head,
            &pose.cs_head,
            Some((&mask.head, &mut jac.head_axes)),
        );
        let fixture = self.params.fixture_of(rig, arm);
        let p_body = hand.transform_point(&fixture);
        let rt = cam.rot.transpose();
        let p_eye = rt * (p_body - cam.pos);
        let fixture_frame = self.params.fixture_frame_of(rig, arm);
        jac.target_rotation = rt * hand.rot * fixture_frame.rot;

        // With a torso, a slot is in several programs (the torso's, under a chain on it and the
        // head on it): every wanted column starts at zero and each chain adds its motion, which
        // cancels when the torso carries both. Without one, each slot is in one program: this
        // arm's and the head's columns are set, the other arms' wanted ones zeroed (their slots do
        // not move this arm's fixture; not left from an earlier pose of theirs).
        let shared = !rig.torso_steps.is_empty();
        for (k, (steps, want)) in rig
            .arms
            .iter()
            .zip(&mask.arms)
            .map(|(a, m)| (&a.steps, m))
            .chain(std::iter::once((&rig.head_steps, &mask.head)))
            .enumerate()
        {
            if !shared && (k == arm || k == rig.arms.len()) {
                continue;
            }
            for (step, &w) in steps.iter().zip(want.iter()) {
                if w {
                    jac.params.set_column(step.param, &Vector3::zeros());
                    jac.angular.set_column(step.param, &Vector3::zeros());
                }
            }
        }
        // Arm screws move the fixture; head screws move the camera, i.e. the fixture by the opposite.
        for (sign, steps, want, axes, jq) in [
            (
                1.0,
                arm_steps,
                &mask.arms[arm],
                &jac.arm_axes[..arm_steps.len()],
                &mut jac.arm,
            ),
            (
                -1.0,
                &rig.head_steps,
                &mask.head,
                &jac.head_axes[..],
                &mut jac.head,
            ),
        ] {
            for ((step, (u, o)), &w) in steps.iter().zip(axes.iter()).zip(want.iter()) {
                if !w {
                    continue;
                }
                let (d_body, w_body) = match step.elem {
                    Elementary::Trans(_) => (*u, Vector3::zeros()),
                    Elementary::Rot(_) => (u.cross(&(p_body - o)), *u),
                };
                let col = (rt * d_body) * sign;
                let turn = (rt * w_body) * sign;
                if shared {
                    let mut p = jac.params.column_mut(step.param);
                    p += col;
                    let mut a = jac.angular.column_mut(step.param);
                    a += turn;
                } else {
                    jac.params.set_column(step.param, &col);
                    jac.angular.set_column(step.param, &turn);
                }
                if let (true, Some(j)) = (joints, step.joint) {
                    jq.set_column(j, &col);
                }
            }
        }
        // The other arms' fixtures do not move this arm's either.
        for (other, chain) in rig.arms.iter().enumerate() {
            if other == arm {
                continue;
            }
            for k in 0..6 {
                if mask.fixtures[other][k] {
                    jac.params
                        .set_column(chain.fixture_offset + k, &Vector3::zeros());
                    jac.angular
                        .set_column(chain.fixture_offset + k, &Vector3::zeros());
                }
            }
        }
        let d_fixture = rt * hand.rot;
        let f0 = rig.fixture_offset_of(arm);
        for k in 0..3 {
            if mask.fixtures[arm][k] {
                jac.params.set_column(f0 + k, &d_fixture.column(k));
                jac.angular.set_column(f0 + k, &Vector3::zeros());
            }
        }
        // The fixture's rotation slots turn the target, not its centre: Rz(yaw) about the hand's
        // z, Ry(pitch) about the y after the yaw, Rx(roll) about the x after both.
        let rz = nalgebra::Rotation3::from_axis_angle(&Vector3::z_axis(), self.params[f0 + 5]);
        let ry = nalgebra::Rotation3::from_axis_angle(&Vector3::y_axis(), self.params[f0 + 4]);
        let axes = [
            (3, rz * ry * Vector3::x()),
            (4, rz * Vector3::y()),
            (5, Vector3::z()),
        ];
        for (k, a) in axes {
            if mask.fixtures[arm][k] {
                jac.params.set_column(f0 + k, &Vector3::zeros());
                jac.angular.set_column(f0 + k, &(d_fixture * a));
            }
        }
        p_eye
    }
}

/// Cosine and sine of every rotation parameter of a program (for a joint-driven rotation, of its
/// offset theta; the reading is added by angle addition), (1, 0) for translations.
pub(crate) fn step_trig(steps: &[Step], params: &Params) -> Vec<(f64, f64)> {
    steps
        .iter()
        .map(|st| match st.elem {
            Elementary::Rot(_) => {
                let (s, c) = params[st.param].sin_cos();
                (c, s)
            }
            Elementary::Trans(_) => (1.0, 0.0),
        })
        .collect()
}

/// Cosine and sine of each reading.
fn reading_trig(q: &[f64]) -> Vec<(f64, f64)> {
    q.iter()
        .map(|v| {
            let (s, c) = v.sin_cos();
            (c, s)
        })
        .collect()
}

/// The head camera's pose and, per head step, the world axis and point it acts about (for aiming).
pub(crate) fn camera_with_axes(
    rig: &Rig,
    params: &Params,
    q_head: &[f64],
) -> (Frame, Vec<ScrewAxis>) {
    let prog = Program::compile(&rig.head_steps, params);
    let mut axes = vec![(Vector3::zeros(), Vector3::zeros()); rig.head_steps.len()];
    let want = vec![true; rig.head_steps.len()];
    let cam = run_program(
        &prog,
        &rig.head_steps,
        params.as_slice(),
        q_head,
        &reading_trig(q_head),
        Some((&want, &mut axes)),
    );
    (cam, axes)
}
