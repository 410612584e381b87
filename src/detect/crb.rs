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

/// The covariance of the known-radius fit along the pixels' rays (each depth weighted by the
/// inverse of its variance, as the finder weighs it) under depth noise correlated over a stereo
/// matcher's window: the sandwich `A^-1 B A^-1` with `A = sum_i g_i g_i^T / s_i^2` and
/// `B = sum_ij g_i g_j^T Sigma_ij / (s_i^2 s_j^2)`, where `Sigma_ij = c_i c_j rho(du, dv) +
/// delta_ij q_i^2`, `rho = (w - |du|)(w - |dv|) / w^2` (white noise averaged over a w x w window),
/// `c(z)` the correlated part's and `q(z)` the white part's standard deviation (quantisation), and
/// `s_i^2 = c_i^2 + q_i^2`. For a cap much larger than the window this is also the Cramer-Rao bound
/// (least squares is asymptotically efficient under stationary noise, Grenander's theorem); it is
/// exact where [`crb`]'s `N / w^2` rule is an approximation. Pixels count when they have data
/// within `max(6 s, 1 cm)` of the sphere along their ray and see it within `max_incidence_deg` of
/// its normal. Returns the covariance and the number of pixels.
#[allow(clippy::too_many_arguments)]
pub fn ls_covariance(
    map: &DepthMap,
    k: &Intrinsics,
    c: &Vector3<f64>,
    r: f64,
    max_incidence_deg: f64,
    correlated: &dyn Fn(f64) -> f64,
    white: &dyn Fn(f64) -> f64,
    window: usize,
) -> Option<(Matrix3<f64>, usize)> {
    let cos_min = max_incidence_deg.to_radians().cos();
    let (u0, u1, v0, v1) = super::region::sphere_bounds(k, c, r);
    // Per pixel used: its place and `c g / s^2` (its correlated part's weight).
    let mut px: Vec<(i64, i64, Vector3<f64>)> = Vec::new();
    let mut a = Matrix3::zeros();
    let mut white_part = Matrix3::zeros();
    let mut n = 0;
    for v in v0..v1 {
        for u in u0..u1 {
            let z = map.data[(v * map.width + u) as usize];
            if !z.is_finite() {
                continue;
            }
            let ray = k.ray(u as f64, v as f64);
            let Some((t, g, cos)) = ray_sphere(&ray, c, r) else {
                continue;
            };
            let (sc, sq) = (correlated(t), white(t));
            let s2 = sc * sc + sq * sq;
            if cos < cos_min || (z as f64 - t).abs() > (6.0 * s2.sqrt()).max(0.01) {
                continue;
            }
            a += g * g.transpose() / s2;
            let gw = g / s2;
            white_part += gw * gw.transpose() * (sq * sq);
            px.push((u as i64, v as i64, gw * sc));
            n += 1;
        }
    }
    if n == 0 {
        return None;
    }
    // The correlated part: rho is the autocorrelation of a w x w box.
    let b = white_part + box_correlated_sum(&px, window);
    let ai = a.try_inverse()?;
    Some((ai * b * ai, n))
}

/// `sum_ij h_i h_j^T rho_ij` over pixels `(u, v, h_i)` (each pixel at most once), with
/// `rho = (w - |du|)(w - |dv|) / w^2` the autocorrelation of white noise averaged over a w x w
/// box: `(1 / w^2) sum_k S_k S_k^T`, where `S_k` sums h over the window at k (every window position
/// that overlaps the pixels), by separable running sums over the pixels' bounding box.
pub(crate) fn box_correlated_sum(px: &[(i64, i64, Vector3<f64>)], window: usize) -> Matrix3<f64> {
    let mut b = Matrix3::zeros();
    if px.is_empty() {
        return b;
    }
    let (u0, v0) = px
        .iter()
        .fold((i64::MAX, i64::MAX), |(u, v), p| (u.min(p.0), v.min(p.1)));
    let (u1, v1) = px
        .iter()
        .fold((i64::MIN, i64::MIN), |(u, v), p| (u.max(p.0), v.max(p.1)));
    let (cw, ch) = ((u1 - u0 + 1) as usize, (v1 - v0 + 1) as usize);
    let mut cells = vec![Vector3::zeros(); cw * ch];
    for (u, v, h) in px {
        cells[(v - v0) as usize * cw + (u - u0) as usize] += h;
    }
    let w = window.max(1);
    let (gw_, gh_) = (cw + w - 1, ch + w - 1);
    let mut rows = vec![Vector3::zeros(); gw_ * ch];
    for y in 0..ch {
        let mut acc = Vector3::zeros();
        for x in 0..gw_ {
            if x < cw {
                acc += cells[y * cw + x];
            }
            if x >= w && x - w < cw {
                acc -= cells[y * cw + x - w];
            }
            rows[y * gw_ + x] = acc;
        }
    }
    for x in 0..gw_ {
        let mut acc = Vector3::zeros();
        for y in 0..gh_ {
            if y < ch {
                acc += rows[y * gw_ + x];
            }
            if y >= w && y - w < ch {
                acc -= rows[(y - w) * gw_ + x];
            }
            b += acc * acc.transpose() / (w * w) as f64;
        }
    }
    b
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The running-sum form equals the direct double sum over pixel pairs, and with no correlation
    /// (a 1 px window, no white part) the sandwich is the plain inverse information of [`crb`].
    #[test]
    fn the_sandwich_equals_its_direct_sum() {
        let k = Intrinsics {
            width: 120,
            height: 100,
            fx: 150.0,
            fy: 150.0,
            cx: 59.5,
            cy: 49.5,
        };
        let (c, r) = (Vector3::new(0.03, -0.02, 0.6), 0.04);
        let mut map = DepthMap::empty(120, 100);
        for v in 0..100u32 {
            for u in 0..120u32 {
                if let Some((t, _, _)) = ray_sphere(&k.ray(u as f64, v as f64), &c, r) {
                    // Holes, so the pixel set is not a plain disc.
                    if (u * 7 + v * 3) % 11 != 0 {
                        map.data[(v * 120 + u) as usize] = t as f32;
                    }
                }
            }
        }
        let corr = |z: f64| 0.002 * z * z;
        let white = |z: f64| 0.0005 * z * z;
        let (got, n) = ls_covariance(&map, &k, &c, r, 70.0, &corr, &white, 5).unwrap();
        assert!(n > 100, "{n} pixels");
        // Direct: every pair of used pixels within the window.
        let cos_min = 70f64.to_radians().cos();
        let mut px = Vec::new();
        for v in 0..100u32 {
            for u in 0..120u32 {
                let z = map.data[(v * 120 + u) as usize];
                if !z.is_finite() {
                    continue;
                }
                if let Some((t, g, cos)) = ray_sphere(&k.ray(u as f64, v as f64), &c, r) {
                    if cos >= cos_min {
                        px.push((u as i64, v as i64, t, g));
                    }
                }
            }
        }
        assert_eq!(px.len(), n);
        let mut a = Matrix3::zeros();
        let mut b = Matrix3::zeros();
        for &(ui, vi, ti, gi) in &px {
            let si2 = corr(ti).powi(2) + white(ti).powi(2);
            a += gi * gi.transpose() / si2;
            for &(uj, vj, tj, gj) in &px {
                let sj2 = corr(tj).powi(2) + white(tj).powi(2);
                let (du, dv) = ((ui - uj).abs(), (vi - vj).abs());
                let mut cov = if du < 5 && dv < 5 {
                    corr(ti) * corr(tj) * ((5 - du) * (5 - dv)) as f64 / 25.0
                } else {
                    0.0
                };
                if du == 0 && dv == 0 {
                    cov += white(ti).powi(2);
                }
                b += gi * gj.transpose() * (cov / (si2 * sj2));
            }
        }
        let ai = a.try_inverse().unwrap();
        let want = ai * b * ai;
        assert!((got - want).norm() <= 1e-9 * want.norm(), "{got} vs {want}");
        // No correlation: the inverse information, as the N / w^2 rule with w = 1.
        let none = |_: f64| 0.0;
        let (plain, _) = ls_covariance(&map, &k, &c, r, 70.0, &corr, &none, 1).unwrap();
        let (rule, _) = crb(&map, &k, &c, r, 70.0, &corr, 1.0).unwrap();
        assert!(
            (plain - rule).norm() <= 1e-9 * rule.norm(),
            "{plain} vs {rule}"
        );
    }
}
