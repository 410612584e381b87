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
use nalgebra::{Matrix3xX, Vector3};

/// Invalid input to a kinematic evaluation.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum KinematicsError {
    /// The number of joint values does not match the chain.
    #[error("the {chain} has {expected} joints but {got} values were given")]
    JointCount {
        /// Which chain.
        chain: ChainId,
        /// Joints in the model.
        expected: usize,
        /// Values given.
        got: usize,
    },
    /// A joint value is NaN or infinite.
    #[error("joint {index} ({name}) of the {chain} is not a finite number ({value})")]
    NonFiniteJoint {
        /// Which chain.
        chain: ChainId,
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
}

/// The derivatives of the fixture position in the eye frame, and the scratch space to compute them
/// (allocate once with [`Rig::jacobian_buffer`], reuse for every pose: every call overwrites it).
#[derive(Clone, Debug)]
pub struct FixtureJacobian {
    /// `d p_eye / d params`: 3 x `rig.n_params()`, columns in layout order.
    pub params: Matrix3xX<f64>,
    /// `d p_eye / d q_arm`: 3 x arm joints.
    pub arm: Matrix3xX<f64>,
    /// `d p_eye / d q_head`: 3 x head joints.
    pub head: Matrix3xX<f64>,
    arm_axes: Vec<(Vector3<f64>, Vector3<f64>)>,
    head_axes: Vec<(Vector3<f64>, Vector3<f64>)>,
}

impl Rig {
    /// A Jacobian buffer sized for this rig.
    pub fn jacobian_buffer(&self) -> FixtureJacobian {
        FixtureJacobian {
            params: Matrix3xX::zeros(self.n_params()),
            arm: Matrix3xX::zeros(self.joints(ChainId::Arm).len()),
            head: Matrix3xX::zeros(self.joints(ChainId::Head).len()),
            arm_axes: vec![(Vector3::zeros(), Vector3::zeros()); self.arm_steps.len()],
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
        let joints = self.joints(chain);
        if q.len() != joints.len() {
            return Err(KinematicsError::JointCount {
                chain,
                expected: joints.len(),
                got: q.len(),
            });
        }
        if let Some((i, v)) = q.iter().enumerate().find(|(_, v)| !v.is_finite()) {
            return Err(KinematicsError::NonFiniteJoint {
                chain,
                index: i + 1,
                name: joints[i].name.clone(),
                value: *v,
            });
        }
        Ok(())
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
    /// p.0[rig.dh_index(ChainId::Arm, 1, DhField::A)] = 1.0;
    /// p.0[rig.dh_index(ChainId::Arm, 2, DhField::A)] = 0.5;
    /// let q = [std::f64::consts::FRAC_PI_2, -std::f64::consts::FRAC_PI_2, 0.0];
    /// let t = rig.chain_pose(&p, ChainId::Arm, &q).unwrap();
    /// assert!((t.pos - nalgebra::Vector3::new(0.5, 1.0, 0.0)).norm() < 1e-12);
    /// ```
    pub fn chain_pose(
        &self,
        params: &Params,
        chain: ChainId,
        q: &[f64],
    ) -> Result<Frame, KinematicsError> {
        self.check(params, chain, q)?;
        let steps = match chain {
            ChainId::Arm => &self.arm_steps[6..],
            ChainId::Head => &self.head_steps[6..self.head_steps.len() - 6],
        };
        Ok(run(steps, params.as_slice(), q))
    }

    /// The hand frame (last arm DH frame) in the body frame: arm mount, then `A_1 ... A_n`.
    pub fn hand_pose(&self, params: &Params, q_arm: &[f64]) -> Result<Frame, KinematicsError> {
        self.check(params, ChainId::Arm, q_arm)?;
        Ok(run(&self.arm_steps, params.as_slice(), q_arm))
    }

    /// The camera's optical frame (OpenCV: x right, y down, z forward) in the body frame: head mount,
    /// the head's `A_1 ... A_n`, then the camera transform.
    pub fn camera_pose(&self, params: &Params, q_head: &[f64]) -> Result<Frame, KinematicsError> {
        self.check(params, ChainId::Head, q_head)?;
        Ok(run(&self.head_steps, params.as_slice(), q_head))
    }

    /// The fixture centre in the body frame.
    pub fn fixture_in_body(
        &self,
        params: &Params,
        q_arm: &[f64],
    ) -> Result<Vector3<f64>, KinematicsError> {
        Ok(self
            .hand_pose(params, q_arm)?
            .transform_point(&params.fixture(self)))
    }

    /// The paper's prediction of the fixture in the eye (camera) frame,
    /// `P_e,i = (T_ce,i)^-1 T_c,i P_e`.
    pub fn fixture_in_eye(
        &self,
        params: &Params,
        q_arm: &[f64],
        q_head: &[f64],
    ) -> Result<Vector3<f64>, KinematicsError> {
        let p_body = self.fixture_in_body(params, q_arm)?;
        let cam = self.camera_pose(params, q_head)?;
        Ok(cam.inverse_transform_point(&p_body))
    }

    /// The prediction of [`Rig::fixture_in_eye`] and, in `jac`, its exact derivatives with respect
    /// to every parameter slot and every joint reading.
    ///
    /// ```
    /// # use handeye::robot::*;
    /// let j = |n: &str| Joint { name: n.into(), kind: JointKind::Revolute, lower: -3.0, upper: 3.0 };
    /// let rig = Rig::new("one link", vec![j("q1")], vec![]).unwrap();
    /// let mut p = rig.zero_params();
    /// p.0[rig.fixture_offset()] = 1.0; // ball 1 m along the hand's x axis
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
        self.check(params, ChainId::Arm, q_arm)?;
        self.check(params, ChainId::Head, q_head)?;
        if jac.params.ncols() != self.n_params()
            || jac.arm_axes.len() != self.arm_steps.len()
            || jac.head_axes.len() != self.head_steps.len()
        {
            *jac = self.jacobian_buffer();
        }
        let v = params.as_slice();
        let hand = run_recording(&self.arm_steps, v, q_arm, &mut jac.arm_axes);
        let cam = run_recording(&self.head_steps, v, q_head, &mut jac.head_axes);
        let fixture = params.fixture(self);
        let p_body = hand.transform_point(&fixture);
        let rt = cam.rot.transpose();
        let p_eye = rt * (p_body - cam.pos);

        // Arm screws move the fixture; head screws move the camera, i.e. the fixture by the opposite.
        for (sign, steps, axes, jq) in [
            (1.0, &self.arm_steps, &jac.arm_axes, &mut jac.arm),
            (-1.0, &self.head_steps, &jac.head_axes, &mut jac.head),
        ] {
            for (step, (u, o)) in steps.iter().zip(axes.iter()) {
                let d_body = match step.elem {
                    Elementary::Trans(_) => *u,
                    Elementary::Rot(_) => u.cross(&(p_body - o)),
                };
                let col = (rt * d_body) * sign;
                jac.params.set_column(step.param, &col);
                if let Some(j) = step.joint {
                    jq.set_column(j, &col);
                }
            }
        }
        let d_fixture = rt * hand.rot;
        let f0 = self.fixture_offset();
        for k in 0..3 {
            jac.params.set_column(f0 + k, &d_fixture.column(k));
        }
        Ok(p_eye)
    }
}

/// The value a step applies: its parameter plus, where a joint drives it, the joint reading.
#[inline]
fn step_value(step: &Step, params: &[f64], q: &[f64]) -> f64 {
    match step.joint {
        Some(j) => params[step.param] + q[j],
        None => params[step.param],
    }
}

/// Runs a chain program from the identity.
fn run(steps: &[Step], params: &[f64], q: &[f64]) -> Frame {
    let mut f = Frame::identity();
    for s in steps {
        f.apply(s.elem, step_value(s, params, q));
    }
    f
}

/// Runs a chain program and records, per step, the world axis and point it acts about.
pub(crate) fn run_recording(
    steps: &[Step],
    params: &[f64],
    q: &[f64],
    axes: &mut [(Vector3<f64>, Vector3<f64>)],
) -> Frame {
    let mut f = Frame::identity();
    for (s, slot) in steps.iter().zip(axes.iter_mut()) {
        let axis = match s.elem {
            Elementary::Trans(a) | Elementary::Rot(a) => a.index(),
        };
        *slot = (f.rot.column(axis).into_owned(), f.pos);
        f.apply(s.elem, step_value(s, params, q));
    }
    f
}
