//! Rigid transforms as a rotation matrix plus a translation, and the elementary screws
//! (translation along / rotation about one coordinate axis) every kinematic chain here is built from.

use nalgebra::{Matrix3, Matrix4, Vector3};

/// One of the three coordinate axes of a frame.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Axis {
    /// The x axis.
    X,
    /// The y axis.
    Y,
    /// The z axis.
    Z,
}

impl Axis {
    /// Column index of this axis in a rotation matrix.
    pub const fn index(self) -> usize {
        match self {
            Axis::X => 0,
            Axis::Y => 1,
            Axis::Z => 2,
        }
    }

    /// The unit vector along this axis.
    pub fn unit(self) -> Vector3<f64> {
        let mut v = Vector3::zeros();
        v[self.index()] = 1.0;
        v
    }
}

/// An elementary screw: a translation along, or a rotation about, one axis of the current frame.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Elementary {
    /// `Trans(axis, v)`: translate by `v` metres along `axis`.
    Trans(Axis),
    /// `Rot(axis, v)`: rotate by `v` radians about `axis` (right-hand rule).
    Rot(Axis),
}

/// A rigid transform `x -> R x + t`. When it describes frame B in frame A, the columns of `rot` are
/// B's axes expressed in A and `pos` is B's origin in A.
///
/// ```
/// use handeye::robot::{Axis, Elementary, Frame};
/// use nalgebra::Vector3;
/// // Trans(x, 1) then Rot(z, 90 deg): the point (1, 0, 0) of the new frame sits at (1, 1, 0).
/// let mut f = Frame::identity();
/// f.apply(Elementary::Trans(Axis::X), 1.0);
/// f.apply(Elementary::Rot(Axis::Z), std::f64::consts::FRAC_PI_2);
/// let p = f.transform_point(&Vector3::new(1.0, 0.0, 0.0));
/// assert!((p - Vector3::new(1.0, 1.0, 0.0)).norm() < 1e-12);
/// ```
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Frame {
    /// Rotation: the columns are this frame's axes in the parent frame.
    pub rot: Matrix3<f64>,
    /// Translation: this frame's origin in the parent frame.
    pub pos: Vector3<f64>,
}

impl Default for Frame {
    fn default() -> Self {
        Self::identity()
    }
}

impl Frame {
    /// The identity transform.
    pub fn identity() -> Self {
        Frame {
            rot: Matrix3::identity(),
            pos: Vector3::zeros(),
        }
    }

    /// Right-multiplies this frame by the elementary screw `e` of amount `v` (metres or radians),
    /// i.e. `self = self * E(v)`, in place.
    #[inline]
    pub fn apply(&mut self, e: Elementary, v: f64) {
        match e {
            Elementary::Trans(axis) => self.translate(axis, v),
            Elementary::Rot(axis) => {
                let (s, c) = v.sin_cos();
                self.rotate_cs(axis, c, s);
            }
        }
    }

    /// `self = self * Rot(axis, v)` given `cos v` and `sin v`.
    #[inline]
    pub fn rotate_cs(&mut self, axis: Axis, c: f64, s: f64) {
        // Rot(axis, v) maps the two other axes (i, j), taken in cyclic order, to
        // i' = c i + s j and j' = -s i + c j. The matrix is stored column-major.
        let (i, j) = match axis {
            Axis::X => (3, 6),
            Axis::Y => (6, 0),
            Axis::Z => (0, 3),
        };
        let m = self.rot.as_mut_slice();
        for k in 0..3 {
            let (a, b) = (m[i + k], m[j + k]);
            m[i + k] = a * c + b * s;
            m[j + k] = b * c - a * s;
        }
    }

    /// `self = self * Trans(axis, v)`.
    #[inline]
    pub fn translate(&mut self, axis: Axis, v: f64) {
        let o = 3 * axis.index();
        let m = self.rot.as_slice();
        let d = [m[o] * v, m[o + 1] * v, m[o + 2] * v];
        self.pos.x += d[0];
        self.pos.y += d[1];
        self.pos.z += d[2];
    }

    /// The elementary screw as a frame of its own.
    pub fn elementary(e: Elementary, v: f64) -> Frame {
        let mut f = Frame::identity();
        f.apply(e, v);
        f
    }

    /// Composition `self * other` (other expressed in self).
    pub fn compose(&self, other: &Frame) -> Frame {
        Frame {
            rot: self.rot * other.rot,
            pos: self.rot * other.pos + self.pos,
        }
    }

    /// The inverse transform.
    pub fn inverse(&self) -> Frame {
        let rt = self.rot.transpose();
        Frame {
            rot: rt,
            pos: -(rt * self.pos),
        }
    }

    /// Maps a point given in this frame into the parent frame.
    pub fn transform_point(&self, p: &Vector3<f64>) -> Vector3<f64> {
        self.rot * p + self.pos
    }

    /// Maps a point given in the parent frame into this frame.
    pub fn inverse_transform_point(&self, p: &Vector3<f64>) -> Vector3<f64> {
        self.rot.transpose() * (p - self.pos)
    }

    /// The homogeneous 4x4 matrix.
    pub fn to_matrix(&self) -> Matrix4<f64> {
        let mut m = Matrix4::identity();
        m.fixed_view_mut::<3, 3>(0, 0).copy_from(&self.rot);
        m.fixed_view_mut::<3, 1>(0, 3).copy_from(&self.pos);
        m
    }

    /// The 4x4 matrix as rows, for JSON output.
    pub fn to_rows(&self) -> [[f64; 4]; 4] {
        let m = self.to_matrix();
        let mut rows = [[0.0; 4]; 4];
        for (r, row) in rows.iter_mut().enumerate() {
            for (c, v) in row.iter_mut().enumerate() {
                *v = m[(r, c)];
            }
        }
        rows
    }

    /// A frame from a translation and URDF roll-pitch-yaw angles:
    /// `Trans(xyz) * Rz(yaw) * Ry(pitch) * Rx(roll)`.
    pub fn from_xyz_rpy(xyz: [f64; 3], rpy: [f64; 3]) -> Frame {
        let mut f = Frame::identity();
        for (e, v) in MOUNT_STEPS.iter().zip(mount_values(xyz, rpy)) {
            f.apply(*e, v);
        }
        f
    }

    /// The URDF roll-pitch-yaw angles of this frame's rotation (inverse of [`Frame::from_xyz_rpy`]);
    /// pitch is in [-pi/2, pi/2]. Accurate to rounding everywhere, near gimbal lock too: the pitch
    /// from its sine and cosine, the yaw from the first column, and the roll from the rotation
    /// with that yaw taken out, so that an ill-defined yaw near pitch = +-pi/2 is compensated in
    /// the roll (the rotation they make is the frame's to rounding; at the lock exactly, yaw 0).
    pub fn rpy(&self) -> [f64; 3] {
        let r = &self.rot;
        // R = Rz(y) Ry(p) Rx(r): R[2,0] = -sin p, R[1,0] = sin y cos p, R[0,0] = cos y cos p.
        let cp = r[(0, 0)].hypot(r[(1, 0)]);
        let pitch = (-r[(2, 0)]).atan2(cp);
        let yaw = r[(1, 0)].atan2(r[(0, 0)]);
        // Rz(y)^T R = Ry(p) Rx(r), whose row 1 is (0, cos r, -sin r).
        let (sy, cy) = yaw.sin_cos();
        let roll = (sy * r[(0, 2)] - cy * r[(1, 2)]).atan2(cy * r[(1, 1)] - sy * r[(0, 1)]);
        [roll, pitch, yaw]
    }
}

/// The six elementary screws of a 6-DOF mount `Trans(x) Trans(y) Trans(z) Rz(yaw) Ry(pitch) Rx(roll)`,
/// in the order the mount parameters `x, y, z, yaw, pitch, roll` are applied.
pub(crate) const MOUNT_STEPS: [Elementary; 6] = [
    Elementary::Trans(Axis::X),
    Elementary::Trans(Axis::Y),
    Elementary::Trans(Axis::Z),
    Elementary::Rot(Axis::Z),
    Elementary::Rot(Axis::Y),
    Elementary::Rot(Axis::X),
];

/// The values for [`MOUNT_STEPS`] from xyz and rpy.
pub(crate) fn mount_values(xyz: [f64; 3], rpy: [f64; 3]) -> [f64; 6] {
    [xyz[0], xyz[1], xyz[2], rpy[2], rpy[1], rpy[0]]
}

/// Two unit vectors perpendicular to the unit vector `axis` and to each other, `(e1, e2)` with
/// `e1 = axis x h / |axis x h|` for a helper axis `h` not near `axis`, and `e2 = axis x e1`.
pub fn perpendicular_pair(axis: &Vector3<f64>) -> (Vector3<f64>, Vector3<f64>) {
    let helper = if axis.x.abs() < 0.9 {
        Vector3::x()
    } else {
        Vector3::y()
    };
    let e1 = axis.cross(&helper).normalize();
    let e2 = axis.cross(&e1);
    (e1, e2)
}

/// `a` (rad) brought into (-pi, pi] by whole turns: the same rotation.
///
/// ```
/// use handeye::robot::wrap_angle;
/// use std::f64::consts::PI;
/// assert!((wrap_angle(3.0 * PI / 2.0) + PI / 2.0).abs() < 1e-12);
/// assert_eq!(wrap_angle(PI), PI);
/// assert_eq!(wrap_angle(-PI), PI);
/// assert_eq!(wrap_angle(0.25), 0.25);
/// ```
pub fn wrap_angle(a: f64) -> f64 {
    use std::f64::consts::{PI, TAU};
    if a > -PI && a <= PI {
        return a;
    }
    let w = a - TAU * (a / TAU).round();
    if w <= -PI {
        w + TAU
    } else {
        w
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::FRAC_PI_2;

    fn close(a: &Matrix4<f64>, b: &Matrix4<f64>) -> bool {
        (a - b).abs().max() < 1e-12
    }

    #[test]
    fn elementary_rotations_match_textbook_matrices() {
        let t = 0.3_f64;
        let (s, c) = t.sin_cos();
        let rx = Matrix3::new(1.0, 0.0, 0.0, 0.0, c, -s, 0.0, s, c);
        let ry = Matrix3::new(c, 0.0, s, 0.0, 1.0, 0.0, -s, 0.0, c);
        let rz = Matrix3::new(c, -s, 0.0, s, c, 0.0, 0.0, 0.0, 1.0);
        for (axis, m) in [(Axis::X, rx), (Axis::Y, ry), (Axis::Z, rz)] {
            let f = Frame::elementary(Elementary::Rot(axis), t);
            assert!((f.rot - m).abs().max() < 1e-15, "{axis:?}");
            assert_eq!(f.pos, Vector3::zeros());
        }
    }

    #[test]
    fn translation_follows_the_rotated_axes() {
        let mut f = Frame::identity();
        f.apply(Elementary::Rot(Axis::Z), FRAC_PI_2);
        f.apply(Elementary::Trans(Axis::X), 2.0);
        assert!((f.pos - Vector3::new(0.0, 2.0, 0.0)).norm() < 1e-12);
    }

    #[test]
    fn compose_and_inverse_are_consistent() {
        let a = Frame::from_xyz_rpy([0.1, -0.2, 0.3], [0.4, -0.5, 0.6]);
        let b = Frame::from_xyz_rpy([-0.7, 0.8, 0.05], [-1.0, 0.2, 2.5]);
        let ab = a.compose(&b);
        assert!(close(&ab.to_matrix(), &(a.to_matrix() * b.to_matrix())));
        let id = ab.compose(&ab.inverse());
        assert!(close(&id.to_matrix(), &Matrix4::identity()));
        let p = Vector3::new(0.3, 0.2, -0.1);
        assert!((ab.inverse_transform_point(&ab.transform_point(&p)) - p).norm() < 1e-12);
    }

    #[test]
    fn rpy_round_trips_and_matches_urdf_order() {
        let xyz = [0.1, 0.2, 0.3];
        let rpy = [0.3, -0.7, 2.0];
        let f = Frame::from_xyz_rpy(xyz, rpy);
        // URDF: R = Rz(yaw) Ry(pitch) Rx(roll).
        let m = Frame::elementary(Elementary::Rot(Axis::Z), rpy[2])
            .compose(&Frame::elementary(Elementary::Rot(Axis::Y), rpy[1]))
            .compose(&Frame::elementary(Elementary::Rot(Axis::X), rpy[0]));
        assert!((f.rot - m.rot).abs().max() < 1e-14);
        assert!((f.pos - Vector3::from(xyz)).norm() < 1e-15);
        let back = f.rpy();
        for k in 0..3 {
            assert!((back[k] - rpy[k]).abs() < 1e-12, "{back:?} vs {rpy:?}");
        }
        // At gimbal lock and near it (where roll and yaw each come from entries of size cos p), the
        // angles still give the rotation to rounding.
        for pitch in [
            FRAC_PI_2,
            -FRAC_PI_2,
            FRAC_PI_2 - 5e-12,
            -FRAC_PI_2 + 3e-9,
            // A URDF's 90 deg to 11 digits.
            FRAC_PI_2 - 3.2e-12,
        ] {
            let g = Frame::from_xyz_rpy([0.0; 3], [0.4, pitch, -0.3]);
            let g2 = Frame::from_xyz_rpy([0.0; 3], g.rpy());
            let err = (g.rot - g2.rot).abs().max();
            assert!(err < 1e-14, "pitch {pitch}: {err:e}");
        }
    }
}
