//! The Cramer-Rao bound of a known-radius ball's centre from depth pixels: the inverse of the Fisher
//! information `sum_i g_i g_i^T / sigma_i^2` of the depths along the pixels' rays (`g_i = dt_i/dc`,
//! see [`super::fit`]), times the noise correlation's variance factor (a matcher window of w pixels
//! leaves N / w^2 independent measurements).

use super::fit::ray_sphere;
use crate::depth::DepthMap;
use crate::robot::Intrinsics;
use nalgebra::{Matrix3, Vector3};

/// The bound for the pixels of `map` that have data and see the ball `(c, r)` within
/// `max_incidence_deg` of the surface normal; `sigma(z)` is the depth noise at depth z. Returns the
/// bound and the number of pixels.
pub fn crb(
    map: &DepthMap,
    k: &Intrinsics,
    c: &Vector3<f64>,
    r: f64,
    max_incidence_deg: f64,
    sigma: &dyn Fn(f64) -> f64,
    correlation_px: f64,
) -> Option<(Matrix3<f64>, usize)> {
    let cos_min = max_incidence_deg.to_radians().cos();
    let (u0, u1, v0, v1) = super::region::sphere_bounds(k, c, r);
    let mut f = Matrix3::zeros();
    let mut n = 0;
    for v in v0..v1 {
        for u in u0..u1 {
            let z = map.data[(v * map.width + u) as usize];
            if !z.is_finite() {
                continue;
            }
            let a = k.ray(u as f64, v as f64);
            if let Some((t, g, cos)) = ray_sphere(&a, c, r) {
                if cos >= cos_min {
                    let s = sigma(t);
                    f += g * g.transpose() / (s * s);
                    n += 1;
                }
            }
        }
    }
    Some((f.try_inverse()? * correlation_px.powi(2), n))
}
