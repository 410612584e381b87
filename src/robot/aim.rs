//! Active vision: turn the head so the camera's optical axis points at a point.

use super::kinematics::KinematicsError;
use super::model::{ChainId, Params, Rig};
use nalgebra::{DMatrix, DVector, Matrix3xX, Vector3};

impl Rig {
    /// A point given in the body frame, seen from the camera at head joints `q_head`, and the
    /// derivative of that eye-frame position with respect to the head joints (3 x head joints).
    pub fn point_in_eye_head_jacobian(
        &self,
        params: &Params,
        p_body: &Vector3<f64>,
        q_head: &[f64],
    ) -> Result<(Vector3<f64>, Matrix3xX<f64>), KinematicsError> {
        self.check(params, ChainId::Head, q_head)?;
        let n = q_head.len();
        let (cam, axes) = super::kinematics::camera_with_axes(self, params, q_head);
        let rt = cam.rot.transpose();
        let mut jac = Matrix3xX::zeros(n);
        for (step, (u, o)) in self.head_steps.iter().zip(axes.iter()) {
            if let Some(j) = step.joint {
                let d_body = match step.elem {
                    super::Elementary::Trans(_) => *u,
                    super::Elementary::Rot(_) => u.cross(&(p_body - o)),
                };
                jac.set_column(j, &(-(rt * d_body)));
            }
        }
        Ok((rt * (p_body - cam.pos), jac))
    }

    /// Head joints that point the optical axis at `target` (body frame), starting from `q_start`, within
    /// the joint limits (joints whose limits are equal stay put). Damped Gauss-Newton on the target's
    /// normalised image coordinates `(x/z, y/z)`. Returns the joints and the remaining angle between the
    /// optical axis and the target direction (rad); the caller decides whether that is close enough
    /// (a target outside the head's range leaves a large angle).
    pub fn aim_head(
        &self,
        params: &Params,
        target: &Vector3<f64>,
        q_start: &[f64],
    ) -> Result<(Vec<f64>, f64), KinematicsError> {
        self.check(params, ChainId::Head, q_start)?;
        // The torso a head rides on is not the neck's to move.
        let joints = self.readings(ChainId::Head);
        let free: Vec<usize> = (self.n_torso(ChainId::Head)..joints.len())
            .filter(|&j| joints[j].upper > joints[j].lower)
            .collect();
        let mut q = q_start.to_vec();
        for (j, joint) in joints.iter().enumerate() {
            q[j] = q[j].clamp(joint.lower, joint.upper);
        }
        let off_axis = |p: &Vector3<f64>| {
            let n = p.norm();
            if n == 0.0 {
                0.0
            } else {
                (p.z / n).clamp(-1.0, 1.0).acos()
            }
        };
        if free.is_empty() {
            let (p, _) = self.point_in_eye_head_jacobian(params, target, &q)?;
            return Ok((q, off_axis(&p)));
        }
        let mut lambda = 1e-3;
        for _ in 0..50 {
            let (p, jac) = self.point_in_eye_head_jacobian(params, target, &q)?;
            let angle = off_axis(&p);
            if angle < 1e-9 {
                return Ok((q, angle));
            }
            // Residual: the direction's components across the optical axis, on the unit sphere, which
            // stays well defined when the target is beside or behind the camera.
            let n = p.norm();
            let r = DVector::from_vec(vec![p.x / n, p.y / n]);
            let mut jr = DMatrix::zeros(2, free.len());
            for (c, &j) in free.iter().enumerate() {
                let dp = jac.column(j);
                let dn = p.dot(&dp) / n;
                jr[(0, c)] = (dp[0] * n - p.x * dn) / (n * n);
                jr[(1, c)] = (dp[1] * n - p.y * dn) / (n * n);
            }
            let jtj = jr.transpose() * &jr;
            let g = jr.transpose() * &r;
            let mut improved = false;
            for _ in 0..10 {
                let mut a = jtj.clone();
                for k in 0..free.len() {
                    a[(k, k)] += lambda * (1.0 + jtj[(k, k)]);
                }
                let Some(step) = a.lu().solve(&g) else {
                    lambda *= 10.0;
                    continue;
                };
                let mut trial = q.clone();
                for (c, &j) in free.iter().enumerate() {
                    trial[j] = (q[j] - step[c]).clamp(joints[j].lower, joints[j].upper);
                }
                let (pt, _) = self.point_in_eye_head_jacobian(params, target, &trial)?;
                if off_axis(&pt) < angle {
                    q = trial;
                    lambda = (lambda * 0.3).max(1e-12);
                    improved = true;
                    break;
                }
                lambda *= 10.0;
            }
            if !improved {
                break;
            }
        }
        let (p, _) = self.point_in_eye_head_jacobian(params, target, &q)?;
        Ok((q, off_axis(&p)))
    }
}
