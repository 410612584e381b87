//! The rotation group's few formulas the calibration needs: `exp`, `log`, the skew matrix and the
//! right Jacobian with its inverse, for frames searched as rotation vectors (`calib::free`) and
//! for the measured-rotation rows (`calib::problem`).

use nalgebra::{Matrix3, Rotation3, Vector3};

/// `exp` of a rotation vector.
pub(crate) fn exp(r: &Vector3<f64>) -> Matrix3<f64> {
    Rotation3::from_scaled_axis(*r).into_inner()
}

/// The rotation vector of a rotation matrix (`log`).
pub(crate) fn log(m: &Matrix3<f64>) -> Vector3<f64> {
    Rotation3::from_matrix_unchecked(*m).scaled_axis()
}

/// The skew matrix of `a`: `skew(a) b = a x b`.
pub(crate) fn skew(a: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -a.z, a.y, a.z, 0.0, -a.x, -a.y, a.x, 0.0)
}

/// The right Jacobian at `r`: `exp(r + dr) = exp(r) exp(J_r(r) dr)` to first order.
pub(crate) fn right_jacobian(r: &Vector3<f64>) -> Matrix3<f64> {
    let t = r.norm();
    let k = skew(r);
    if t < 1e-6 {
        return Matrix3::identity() - k * 0.5 + k * k / 6.0;
    }
    Matrix3::identity() - k * ((1.0 - t.cos()) / (t * t)) + k * k * ((t - t.sin()) / (t * t * t))
}

/// The inverse right Jacobian at `e`: `log(exp(e) exp(d)) = e + J_r^-1(e) d` to first order.
pub(crate) fn right_jacobian_inverse(e: &Vector3<f64>) -> Matrix3<f64> {
    let t = e.norm();
    let k = skew(e);
    if t < 1e-6 {
        return Matrix3::identity() + k * 0.5 + k * k / 12.0;
    }
    let c = 1.0 / (t * t) - (1.0 + t.cos()) / (2.0 * t * t.sin());
    Matrix3::identity() + k * 0.5 + k * k * c
}
