//! The known-radius sphere fit along each pixel's ray.
//!
//! A pixel's ray is `a = (x', y', 1)` in the camera frame, so a depth `z` is the point `z a`. The
//! ball of centre `c` and radius `r` meets the ray first at
//! `t(c) = (b - sqrt(b^2 - A C)) / A` with `A = a.a`, `b = a.c`, `C = c.c - r^2`; the residual is
//! `z - t(c)`, which is the stereo head's error itself (it measures depth along the ray), so the fit
//! has no bias toward the camera, unlike the orthogonal distance `|z a - c| - r`, which tangential
//! noise pushes outward. `dt/dc = (a - (b a - A c) / sqrt(disc)) / A`. The cosine of the angle
//! between the ray and the surface normal at the hit is `sqrt(disc) / (r sqrt(A))`: pixels seen more
//! obliquely than `max_incidence_deg` (the limb: mixed pixels, grazing dropouts) are left out.

use super::{FinderConfig, Quality};
use crate::depth::DepthMap;
use crate::robot::Intrinsics;
use nalgebra::{Matrix3, Vector3};

/// The fitted ball.
#[derive(Clone, Debug, PartialEq)]
pub struct Fit {
    /// Centre, m.
    pub center: Vector3<f64>,
    /// Its covariance, m^2 (correlation of the matcher's noise included).
    pub covariance: Matrix3<f64>,
    /// Pixels used.
    pub inliers: usize,
    /// RMS of the depth residuals of the inliers, m.
    pub rms: f64,
    /// Trust.
    pub quality: Quality,
    /// How much this looks like the ball: pixels on the fitted sphere (within 3 sigma) minus pixels
    /// seen through it (more than 3 sigma behind: a ball cannot have them), over the pixels the
    /// sphere should show. About 1 for a ball in full view, less when occluded, low or negative for
    /// a ball of another radius or a link's rounded end.
    pub support: f64,
    /// The radius a free-radius fit over the same pixels finds, m, and its standard deviation: a
    /// check that this is the ball and not another round thing (a hand, a link's end, a distractor).
    pub free_radius: (f64, f64),
    /// Independent measurements the inliers carry: their count over the correlation area.
    pub independent: f64,
    /// The depth noise at 1 m the fit used (given, or estimated from its residuals), m.
    pub sigma_1m: f64,
}

/// How much of the ring just outside the silhouette of the ball `(c, r)` shows a surface at the
/// ball's rim depth (within `r / 2` of its centre's depth): the ring from `gap` px beyond the
/// silhouette (half the matcher's window and two pixels: the foreground's fattening) to 6 px
/// further. About 0 for a ball before its background (more where the hand or the handle joins
/// it), most of the ring for a patch of a larger smooth surface (a rounded hand) that a sphere of
/// the radius was fitted to: a ball has a silhouette, a patch of a surface does not. Pixels on the
/// ball `other` (centre, radius: another candidate beside this one) are left out: a ball next to
/// another is still a ball.
pub fn continuation(
    map: &DepthMap,
    k: &Intrinsics,
    c: &Vector3<f64>,
    r: f64,
    gap: f64,
    other: Option<(&Vector3<f64>, f64)>,
) -> f64 {
    if c.z <= r {
        return f64::NAN;
    }
    let Some((uc, vc)) = k.project(c) else {
        return f64::NAN;
    };
    let rho = k.fx * r / (c.z * c.z - r * r).sqrt();
    let (inner, outer) = (rho + gap, rho + gap + 6.0);
    let (w, h) = (map.width as i64, map.height as i64);
    let (u0, u1) = (
        ((uc - outer).floor() as i64).max(0),
        ((uc + outer).ceil() as i64).min(w - 1),
    );
    let (v0, v1) = (
        ((vc - outer).floor() as i64).max(0),
        ((vc + outer).ceil() as i64).min(h - 1),
    );
    let (mut ring, mut on) = (0usize, 0usize);
    for v in v0..=v1 {
        for u in u0..=u1 {
            let d2 = (u as f64 - uc).powi(2) + (v as f64 - vc).powi(2);
            if d2 < inner * inner || d2 > outer * outer {
                continue;
            }
            let z = map.data[(v * w + u) as usize] as f64;
            if let Some((o, ro)) = other {
                let p = k.ray(u as f64, v as f64) * z;
                if z.is_finite() && (p - o).norm() <= 1.3 * ro {
                    continue;
                }
            }
            ring += 1;
            if z.is_finite() && (z - c.z).abs() <= 0.5 * r {
                on += 1;
            }
        }
    }
    if ring == 0 {
        f64::NAN
    } else {
        on as f64 / ring as f64
    }
}

/// The support (see [`Fit::support`]) of the ball `(c, r)` among `rays` with depth noise
/// `s z^2`.
fn support_of(
    rays: &[RayDepth],
    c: &Vector3<f64>,
    r: f64,
    s: f64,
    cos_min: f64,
    expected: f64,
) -> f64 {
    let (mut on, mut through) = (0usize, 0usize);
    for rd in rays {
        if let Some((t, _, cos)) = rd.sphere(c, r) {
            if cos >= cos_min {
                let e = (rd.z - t) / (s * rd.z * rd.z);
                if e.abs() <= 3.0 {
                    on += 1;
                } else if e > 3.0 {
                    through += 1;
                }
            }
        }
    }
    (on as f64 - through as f64) / expected.max(1.0)
}

/// The support of a screened fit recomputed with depth noise `s` at 1 m: candidates compared at
/// one noise level (each fit's own estimate would widen the tolerance of a poor fit).
pub fn support_with(
    map: &DepthMap,
    k: &Intrinsics,
    r: f64,
    f: &Fit,
    s: f64,
    subsample: bool,
    cfg: &FinderConfig,
) -> f64 {
    let rays = gather(map, k, &f.center, r, subsample, cfg.vertical_lag_px);
    let cos_min = cfg.max_incidence_deg.to_radians().cos();
    let density = if subsample { 0.25 } else { 1.0 };
    let expected =
        super::region::expected_pixels(k, r, f.center.norm()) * (1.0 - cos_min.powi(2)) * density;
    support_of(&rays, &f.center, r, s, cos_min, expected)
}

/// One pixel's ray and depth.
#[derive(Clone, Copy, Debug)]
pub(crate) struct RayDepth {
    pub a: Vector3<f64>,
    /// `a . a` and `1 / |a|`, used by every evaluation of the ray.
    pub aa: f64,
    pub inv_len: f64,
    pub z: f64,
    /// `a' . a'` and `1 / |a'|` of the rays one pixel to each side (`a + ex`, `a - ex`, `a + ey`,
    /// `a - ey`), which the flattening model meets at every evaluation: computed once by
    /// [`Model::prepare`] where the model flattens (zeros before).
    pub neighbours: [(f64, f64); 4],
    /// Its pixel (column, row) in the map.
    pub px: (u32, u32),
    /// On the coarser grid the fit uses while its centre is still moving: even rows and columns
    /// of the full map, or every fourth of a subsample's.
    pub coarse: bool,
}

impl RayDepth {
    /// [`ray_sphere`] for this ray.
    #[inline]
    fn sphere(&self, c: &Vector3<f64>, r: f64) -> Option<(f64, Vector3<f64>, f64)> {
        ray_sphere_with(&self.a, self.aa, self.inv_len, c, r)
    }
}

/// The depth along ray `a` of the ball `(c, r)`, its gradient in `c`, and the cosine of incidence;
/// None if the ray misses the ball.
#[inline]
pub(crate) fn ray_sphere(
    a: &Vector3<f64>,
    c: &Vector3<f64>,
    r: f64,
) -> Option<(f64, Vector3<f64>, f64)> {
    let (aa, inv_len) = norms(a);
    ray_sphere_with(a, aa, inv_len, c, r)
}

/// `a . a` and `1 / |a|`: what [`ray_sphere_with`] needs of a ray besides its direction.
#[inline]
fn norms(a: &Vector3<f64>) -> (f64, f64) {
    let aa = a.dot(a);
    (aa, 1.0 / aa.sqrt())
}

/// [`ray_sphere`] given `aa = a . a` and `inv_len = 1 / |a|`.
#[inline]
fn ray_sphere_with(
    a: &Vector3<f64>,
    aa: f64,
    inv_len: f64,
    c: &Vector3<f64>,
    r: f64,
) -> Option<(f64, Vector3<f64>, f64)> {
    let b = a.dot(c);
    let cc = c.dot(c) - r * r;
    let disc = b * b - aa * cc;
    if disc <= 0.0 || cc <= 0.0 {
        return None;
    }
    let s = disc.sqrt();
    let inv_aa = inv_len * inv_len;
    let t = (b - s) * inv_aa;
    let grad = (a - (a * b - c * aa) * (1.0 / s)) * inv_aa;
    let cos = s * inv_len / r;
    Some((t, grad, cos))
}

/// What a block matcher reports of a sphere: each pixel gets about the mean disparity over its
/// window, so a curved surface comes out flatter than it is (nearer than the truth where it
/// curves away, which on a ball facing the camera moves its fitted centre away from the camera).
/// To second order the window's mean of the disparity `g = f B / t` is
/// `g + kappa lap(g)` with `kappa = (w^2 - 1) / 24` (a `w x w` window's variance `(w^2 - 1) / 12`
/// per axis, halved), the Laplacian over pixels; `f B` cancels in the depth
/// `1 / (1/t + kappa lap(1/t))`. `kappa = 0` is a pixel-wise sensor.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Model {
    kappa: f64,
    /// One pixel along x and along y, as a change of the ray `(x', y', 1)`.
    ex: Vector3<f64>,
    ey: Vector3<f64>,
}

impl Model {
    pub(crate) fn new(k: &Intrinsics, cfg: &FinderConfig) -> Model {
        let w = cfg.noise_correlation_px;
        Model {
            kappa: cfg.flattening * (w * w - 1.0).max(0.0) / 24.0,
            ex: Vector3::new(1.0 / k.fx, 0.0, 0.0),
            ey: Vector3::new(0.0, 1.0 / k.fy, 0.0),
        }
    }

    /// The smallest cosine of incidence the fit uses on the ball `(c, r)`: the configured limit.
    /// (Keeping every pixel whose window crosses the silhouette out as well, where the window
    /// mixes the ball with what lies behind it, was measured on the matcher's depth and is worse:
    /// more lateral error and outliers from the few pixels left.)
    pub(crate) fn cos_min(
        &self,
        k: &Intrinsics,
        c: &Vector3<f64>,
        r: f64,
        cfg: &FinderConfig,
    ) -> f64 {
        let limit = cfg.max_incidence_deg.to_radians().cos();
        let _ = (k, c, r, self.kappa);
        limit
    }

    /// The depth the matcher reports along `rd` for the ball `(c, r)`, its gradient in `c` (the
    /// plain sphere's: the correction's own is of second order) and the cosine of incidence;
    /// None where the ray or one of its neighbours misses the ball.
    ///
    /// The rays must have been through [`Model::prepare`].
    #[inline]
    fn predict(&self, rd: &RayDepth, c: &Vector3<f64>, r: f64) -> Option<(f64, Vector3<f64>, f64)> {
        let (t, g, cos) = rd.sphere(c, r)?;
        if self.kappa == 0.0 {
            return Some((t, g, cos));
        }
        let inv = |a: Vector3<f64>, (aa, inv_len): (f64, f64)| {
            ray_sphere_with(&a, aa, inv_len, c, r).map(|(t, _, _)| 1.0 / t)
        };
        let [px, mx, py, my] = rd.neighbours;
        let lap = inv(rd.a + self.ex, px)?
            + inv(rd.a - self.ex, mx)?
            + inv(rd.a + self.ey, py)?
            + inv(rd.a - self.ey, my)?
            - 4.0 / t;
        Some((1.0 / (1.0 / t + self.kappa * lap), g, cos))
    }

    /// `rays` with what [`Model::predict`] needs of each ray's neighbours (the same values
    /// [`ray_sphere`] computes of them, once per ray instead of once per evaluation).
    fn prepare(&self, mut rays: Vec<RayDepth>) -> Vec<RayDepth> {
        if self.kappa != 0.0 {
            for rd in &mut rays {
                rd.neighbours = [
                    norms(&(rd.a + self.ex)),
                    norms(&(rd.a - self.ex)),
                    norms(&(rd.a + self.ey)),
                    norms(&(rd.a - self.ey)),
                ];
            }
        }
        rays
    }
}

/// The weighted normal equations `J^T W J`, `J^T W e` of a centre fit, accumulated ray by ray
/// (the upper triangle only: six sums instead of nine).
#[derive(Default)]
struct Normal {
    jtj: [f64; 6],
    jtr: [f64; 3],
}

impl Normal {
    /// Adds a ray with residual `e`, gradient `g`, depth noise `sigma` and Cauchy scale `k`
    /// (`ik2 = 1 / k^2`): weight `1 / (sigma^2 (1 + (e / (k sigma))^2))`.
    #[inline]
    fn add(&mut self, e: f64, g: &Vector3<f64>, sigma: f64, ik2: f64) {
        let inv = 1.0 / sigma;
        let u = e * inv;
        let w = inv * inv / (1.0 + u * u * ik2);
        let (wx, wy, wz) = (g.x * w, g.y * w, g.z * w);
        let m = &mut self.jtj;
        m[0] += wx * g.x;
        m[1] += wx * g.y;
        m[2] += wx * g.z;
        m[3] += wy * g.y;
        m[4] += wy * g.z;
        m[5] += wz * g.z;
        self.jtr[0] += wx * e;
        self.jtr[1] += wy * e;
        self.jtr[2] += wz * e;
    }

    fn matrices(&self) -> (Matrix3<f64>, Vector3<f64>) {
        let m = &self.jtj;
        (
            Matrix3::new(m[0], m[1], m[2], m[1], m[3], m[4], m[2], m[4], m[5]),
            Vector3::new(self.jtr[0], self.jtr[1], self.jtr[2]),
        )
    }
}

/// The pixels near the ball `(c, r)` (within the silhouette of a slightly larger ball); with
/// `sub_only`, only those of the subsample (even rows and columns); each pixel's ray `lag` rows
/// above its own.
pub(crate) fn gather(
    map: &DepthMap,
    k: &Intrinsics,
    c: &Vector3<f64>,
    r: f64,
    sub_only: bool,
    lag: f64,
) -> Vec<RayDepth> {
    let (u0, u1, v0, v1) = super::region::sphere_bounds(k, c, r * 1.2 + 0.005);
    let step: u32 = if sub_only { 2 } else { 1 };
    let (u0, v0) = if sub_only {
        (u0.next_multiple_of(2), v0.next_multiple_of(2))
    } else {
        (u0, v0)
    };
    let mut out = Vec::with_capacity(((u1 - u0) * (v1 - v0) / (step * step)) as usize);
    for v in (v0..v1).step_by(step as usize) {
        let row = &map.data[(v * map.width) as usize..((v + 1) * map.width) as usize];
        for u in (u0..u1).step_by(step as usize) {
            let z = row[u as usize] as f64;
            if z.is_finite() && z > 0.0 {
                // The matcher reports at row v what it saw `lag` rows above (see
                // `FinderConfig::vertical_lag_px`).
                let a = k.ray(u as f64, v as f64 - lag);
                let (aa, inv_len) = norms(&a);
                out.push(RayDepth {
                    a,
                    aa,
                    inv_len,
                    z,
                    neighbours: [(0.0, 0.0); 4],
                    px: (u, v),
                    coarse: u % (2 * step) == 0 && v % (2 * step) == 0,
                });
            }
        }
    }
    out
}

/// Refines a centre from `c0`; None if it does not converge, leaves the neighbourhood of `c0`, or
/// keeps too few pixels.
pub fn refine(
    map: &DepthMap,
    k: &Intrinsics,
    r: f64,
    c0: &Vector3<f64>,
    cfg: &FinderConfig,
) -> Option<Fit> {
    refine_on(map, k, r, c0, cfg, false, true)
}

/// [`refine`] of a candidate already chosen: the centre, covariance, inliers, RMS and quality,
/// without the checks that tell candidates apart (its `support` and `free_radius` are NaN).
pub(crate) fn refine_chosen(
    map: &DepthMap,
    k: &Intrinsics,
    r: f64,
    c0: &Vector3<f64>,
    cfg: &FinderConfig,
) -> Option<Fit> {
    refine_on(map, k, r, c0, cfg, false, false)
}

/// [`refine`] on every other row and column only: a quarter of the work, to tell the ball from
/// other candidates. The matcher's noise is correlated over its window, so the subsample carries
/// nearly all the information: its covariance uses half the correlation length.
pub fn screen(
    map: &DepthMap,
    k: &Intrinsics,
    r: f64,
    c0: &Vector3<f64>,
    cfg: &FinderConfig,
) -> Option<Fit> {
    let sub = FinderConfig {
        noise_correlation_px: (cfg.noise_correlation_px / 2.0).max(1.0),
        ..cfg.clone()
    };
    refine_on(map, k, r, c0, &sub, true, true)
}

fn refine_on(
    map: &DepthMap,
    k: &Intrinsics,
    r: f64,
    c0: &Vector3<f64>,
    cfg: &FinderConfig,
    subsample: bool,
    checks: bool,
) -> Option<Fit> {
    let model = Model::new(k, cfg);
    let rays = model.prepare(gather(map, k, c0, r, subsample, cfg.vertical_lag_px));
    let density = if subsample { 0.25 } else { 1.0 };
    let cos_min = model.cos_min(k, c0, r, cfg);
    let mut c = *c0;
    // Depth noise grows as z^2: weights 1 / (s z^2)^2 with s estimated robustly (or given).
    let given = cfg.sigma_z_at_1m_m;
    let mut s = if given > 0.0 { given } else { 0.005 };
    let mut gate = 0.03_f64.max(r * 0.5);
    let mut converged = false;
    // Inliers are reselected for the first iterations; then the set is frozen (a pixel at the gate
    // or the incidence limit could otherwise flip in and out forever) and Gauss-Newton converges.
    const RESELECT: usize = 6;
    let mut chosen: Vec<usize> = Vec::new();
    let mut rows: Vec<(f64, Vector3<f64>, f64)> = Vec::new(); // (residual, gradient, z^2)
    let mut frozen: Vec<usize> = Vec::new();
    for iter in 0..40 {
        rows.clear();
        if iter < RESELECT {
            chosen.clear();
        } else if frozen.is_empty() {
            // Freeze the pixels that see the ball within the incidence limit from where the
            // centre is now (the last selection was made before its step): none of them is near
            // the limb, so none can slip off the sphere and back, which would make the fit cycle.
            frozen = chosen
                .iter()
                .copied()
                .filter(|&i| {
                    model
                        .predict(&rays[i], &c, r)
                        .is_some_and(|(_, _, cos)| cos >= cos_min)
                })
                .collect();
            chosen.clone_from(&frozen);
        }
        // While the centre is still moving, every fourth ray (every other row and column of the
        // gathered grid: the matcher's noise is correlated over its window anyway) is enough; the
        // last selection, which fixes the inliers, looks at all of them.
        let coarse = iter + 1 < RESELECT;
        let mut all = (0..rays.len()).filter(|&i| !coarse || rays[i].coarse);
        let candidates: &mut dyn Iterator<Item = usize> = if iter < RESELECT {
            &mut all
        } else {
            &mut frozen.iter().copied()
        };
        // With the noise level given, each ray goes straight into the normal equations; otherwise
        // they wait for the robust scale of all residuals.
        let direct = given > 0.0;
        let ik2 = 1.0 / (cfg.robust_k * cfg.robust_k);
        let mut normal = Normal::default();
        let mut count = 0usize;
        for i in candidates {
            let rd = &rays[i];
            if let Some((t, g, cos)) = model.predict(rd, &c, r) {
                let e = rd.z - t;
                if iter >= RESELECT || (cos >= cos_min && e.abs() <= gate) {
                    count += 1;
                    let z2 = rd.z * rd.z;
                    if direct {
                        normal.add(e, &g, s * z2, ik2);
                    } else {
                        rows.push((e, g, z2));
                    }
                    if iter < RESELECT {
                        chosen.push(i);
                    }
                }
            }
        }
        if count < 10 {
            return None;
        }
        // Robust scale of the normalised residuals (MAD), unless given.
        if !direct {
            s = robust_scale(&rows);
            for (e, g, z2) in &rows {
                normal.add(*e, g, s * z2, ik2);
            }
        }
        // Weighted Gauss-Newton step with Cauchy weights. Three unknowns whose information matrix
        // is well conditioned (the centre is about as well known along the ray as across it), so
        // the 3x3 normal equations by Cholesky lose nothing measurable and need no n x 3 matrix.
        let (jtj, jtr) = normal.matrices();
        let ch = jtj.cholesky()?;
        let step = ch.solve(&jtr);
        // The centre's standard deviation from this information (correlation included): with
        // few pixels the robust reweighting can keep stepping by a hair; a step far below the
        // uncertainty is converged.
        let sd = ch.inverse().trace().max(0.0).sqrt() * cfg.noise_correlation_px;
        c += step;
        if !c.iter().all(|v| v.is_finite()) || (c - c0).norm() > r {
            return None;
        }
        // Tighten the gate toward the noise while inliers are still being chosen.
        if iter + 1 < RESELECT {
            gate = gate
                .min((6.0 * s * c.z * c.z).max(0.002))
                .max(4.0 * s * c.z * c.z);
        }
        // 1 um (50 times below the best Cramer-Rao bound of the accuracy table) or 1 % of the sd.
        if step.norm() < (0.01 * sd).max(1e-6) && iter >= RESELECT {
            converged = true;
            break;
        }
    }
    if !converged {
        return None;
    }
    // The covariance at the solution, from the final rows (`fit_covariance`).
    let rows = final_rows(&rays, &chosen, &model, &c, r);
    if rows.len() < 10 {
        return None;
    }
    let (cov, ss) = solution_covariance(&rows, s, subsample, given == 0.0, cfg)?;
    let rms = (ss / rows.len() as f64).sqrt();
    // Trust: enough of the visible cap, and residuals like the noise.
    let expected =
        super::region::expected_pixels(k, r, c.norm()) * (1.0 - cos_min.powi(2)) * density;
    let (support, free_radius) = if checks {
        (
            support_of(&rays, &c, r, s, cos_min, expected),
            free_radius_fit(&rays, &chosen, &c, r, s, &model, cfg),
        )
    } else {
        (f64::NAN, (f64::NAN, f64::NAN))
    };
    let quality = quality_of(rows.len(), expected, rms, s, c.z);
    Some(Fit {
        center: c,
        covariance: cov,
        inliers: rows.len(),
        rms,
        quality,
        support,
        free_radius,
        independent: rows.len() as f64 / cfg.noise_correlation_px.powi(2),
        sigma_1m: s,
    })
}

/// Good where the fit has at least 0.3 of the `expected` pixels of the visible cap and residuals
/// like the noise (`s z^2` at the centre's depth `z`: RMS at most 3 of it + 0.1 mm); else weak.
fn quality_of(inliers: usize, expected: f64, rms: f64, s: f64, z: f64) -> Quality {
    if (inliers as f64) >= 0.3 * expected && rms <= 3.0 * s * z * z + 1e-4 {
        Quality::Good
    } else {
        Quality::Weak
    }
}

/// The robust scale of the normalised residuals `e / z^2`: 1.4826 times their median absolute
/// value, at least 1e-6.
fn robust_scale(rows: &[(f64, Vector3<f64>, f64)]) -> f64 {
    let mut nr: Vec<f64> = rows.iter().map(|(e, _, z2)| (e / z2).abs()).collect();
    let mid = nr.len() / 2;
    let (_, median, _) = nr.select_nth_unstable_by(mid, f64::total_cmp);
    (1.4826 * *median).max(1e-6)
}

/// The fit's rows at its solution `c`: each chosen ray the sphere still meets.
fn final_rows(
    rays: &[RayDepth],
    chosen: &[usize],
    model: &Model,
    c: &Vector3<f64>,
    r: f64,
) -> Vec<FitRow> {
    let mut rows: Vec<FitRow> = Vec::new();
    for &i in chosen {
        let rd = &rays[i];
        if let Some((t, g, _)) = model.predict(rd, c, r) {
            rows.push((rd.z - t, g, rd.z * rd.z, rd.px));
        }
    }
    rows
}

/// The centre's covariance from the final rows, and their residuals' sum of squares: for
/// screening (`subsample`) the N / w^2 rule; else the sandwich (`fit_covariance`; `estimated`:
/// the noise level was estimated from the residuals), the rule where the pixels barely span one
/// window (the sandwich singular, or nearly all its noise absorbed).
fn solution_covariance(
    rows: &[FitRow],
    s: f64,
    subsample: bool,
    estimated: bool,
    cfg: &FinderConfig,
) -> Option<(Matrix3<f64>, f64)> {
    let mut f = Matrix3::zeros();
    let mut ss = 0.0;
    for (e, g, z2, _) in rows {
        let sigma = s * z2;
        f += g * g.transpose() / (sigma * sigma);
        ss += e * e;
    }
    let cov = if subsample {
        f.try_inverse()? * cfg.noise_correlation_px.powi(2)
    } else {
        match fit_covariance(rows, s, estimated, &f, cfg) {
            Some(cov) => cov,
            None => f.try_inverse()? * cfg.noise_correlation_px.powi(2),
        }
    };
    Some((cov, ss))
}

/// One pixel of a fit at its solution: residual along the ray, the depth's gradient in the
/// centre, z^2, and the pixel (column, row).
type FitRow = (f64, Vector3<f64>, f64, (u32, u32));

/// The covariance of the known-radius fit's centre under noise correlated over the matcher's
/// window (`noise_correlation_px` times `correlation_scale`, w): the sandwich `A^-1 B A^-1` over the fit's pixels
/// ([`super::crb::ls_covariance`]'s, with the scale the fit measured), times
/// `N / (N - tr(A^-1 B))`. The `N / w^2` rule, `A^-1 w^2`, counts every pixel with a whole window
/// of correlated neighbours inside the cap; on a ball a few windows across, most windows cross
/// its rim and the rule overstates the variance. And the residuals' scale `s` is measured after
/// the fit has absorbed part of the noise: `E[sum r^2] = s^2 (N - tr(A^-1 B))` for N pixels, so
/// the scale is raised by that share (for white noise, the familiar N / (N - 3)) when it was
/// `estimated` (a given noise level absorbs nothing). None if singular or if the fit absorbed
/// nearly everything (fewer than 2 independent pixels' worth left).
/// `rows` are the fit's and `a` their information matrix.
fn fit_covariance(
    rows: &[FitRow],
    s: f64,
    estimated: bool,
    a: &Matrix3<f64>,
    cfg: &FinderConfig,
) -> Option<Matrix3<f64>> {
    let px: Vec<(i64, i64, Vector3<f64>)> = rows
        .iter()
        .map(|(_, g, z2, (u, v))| (*u as i64, *v as i64, g / (s * z2)))
        .collect();
    let n = px.len() as f64;
    let w = ((cfg.noise_correlation_px * cfg.correlation_scale).round() as usize).max(1);
    let b = super::crb::box_correlated_sum(&px, w);
    let ai = a.try_inverse()?;
    let absorbed = (ai * b).trace();
    if n - absorbed < 2.0 {
        return None;
    }
    Some(ai * b * ai * if estimated { n / (n - absorbed) } else { 1.0 })
}

/// A few robust Gauss-Newton steps over centre and radius from the known-radius solution, on its
/// pixels: the radius and its standard deviation (noise correlation included); NaN if singular.
/// `dt/dr = -r / sqrt(disc)`.
fn free_radius_fit(
    rays: &[RayDepth],
    chosen: &[usize],
    c0: &Vector3<f64>,
    r0: f64,
    s: f64,
    model: &Model,
    cfg: &FinderConfig,
) -> (f64, f64) {
    let (mut c, mut r) = (*c0, r0);
    let mut info = nalgebra::Matrix4::zeros();
    for _ in 0..8 {
        let mut jtj = nalgebra::Matrix4::zeros();
        let mut jtr = nalgebra::Vector4::zeros();
        for &i in chosen {
            let rd = &rays[i];
            let aa = rd.aa;
            let b = rd.a.dot(&c);
            let disc = b * b - aa * (c.dot(&c) - r * r);
            if disc <= 0.0 {
                continue;
            }
            let sq = disc.sqrt();
            let g = (rd.a - (rd.a * b - c * aa) / sq) / aa;
            // The depth as the matcher reports it (the flattening at this radius).
            let Some((t, _, _)) = model.predict(rd, &c, r) else {
                continue;
            };
            let jr = nalgebra::Vector4::new(g.x, g.y, g.z, -r / sq);
            let sigma = s * rd.z * rd.z;
            let e = rd.z - t;
            let u = e / sigma;
            let w = 1.0 / (1.0 + (u / cfg.robust_k).powi(2)) / (sigma * sigma);
            jtj += jr * jr.transpose() * w;
            jtr += jr * (e * w);
        }
        info = jtj;
        // Normal equations of a 4x4 problem with a Cholesky factor: well conditioned enough here
        // (the radius is what it measures), and this is a check, not the estimate.
        let Some(ch) = jtj.cholesky() else {
            return (f64::NAN, f64::NAN);
        };
        let step = ch.solve(&jtr);
        c += Vector3::new(step[0], step[1], step[2]);
        r += step[3];
        if !(r.is_finite() && r > 0.0) {
            return (f64::NAN, f64::NAN);
        }
        // Converged when the radius moves by less than a thousandth of its standard deviation
        // (or 10 nm): the check compares the radius with the known one in standard deviations.
        let sd_r = ch.inverse()[(3, 3)].max(0.0).sqrt() * cfg.noise_correlation_px;
        if step[3].abs() < (1e-3 * sd_r).max(1e-8) {
            break;
        }
    }
    match info.try_inverse() {
        Some(cov) => (r, (cov[(3, 3)].max(0.0)).sqrt() * cfg.noise_correlation_px),
        None => (f64::NAN, f64::NAN),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The flattening model on rays through [`Model::prepare`] gives, bit for bit, what it gives
    /// with each neighbour's ray met in full at every evaluation (as [`ray_sphere`] meets it); on
    /// rays that skipped `prepare` it does not.
    #[test]
    fn the_flattening_model_on_prepared_rays_is_the_model_met_in_full() {
        let k = Intrinsics {
            width: 640,
            height: 480,
            fx: 525.0,
            fy: 525.0,
            cx: 319.5,
            cy: 239.5,
        };
        let cfg = FinderConfig {
            flattening: 1.0,
            noise_correlation_px: 9.0,
            ..FinderConfig::default()
        };
        let model = Model::new(&k, &cfg);
        assert!(model.kappa > 0.0, "the model must flatten for this test");
        let (c, r) = (Vector3::new(0.031, -0.017, 0.72), 0.019);
        let full = |rd: &RayDepth| {
            let (t, g, cos) = ray_sphere(&rd.a, &c, r)?;
            let inv = |a: Vector3<f64>| ray_sphere(&a, &c, r).map(|(t, _, _)| 1.0 / t);
            let lap = inv(rd.a + model.ex)?
                + inv(rd.a - model.ex)?
                + inv(rd.a + model.ey)?
                + inv(rd.a - model.ey)?
                - 4.0 / t;
            Some((1.0 / (1.0 / t + model.kappa * lap), g, cos))
        };
        let (u0, v0) = k.project(&c).expect("in view");
        let mut rays = Vec::new();
        for dv in -16..=16 {
            for du in -16..=16 {
                let (u, v) = ((u0 as i64 + du) as u32, (v0 as i64 + dv) as u32);
                let a = k.ray(u as f64, v as f64);
                let (aa, inv_len) = norms(&a);
                rays.push(RayDepth {
                    a,
                    aa,
                    inv_len,
                    z: 0.7,
                    neighbours: [(0.0, 0.0); 4],
                    px: (u, v),
                    coarse: false,
                });
            }
        }
        let prepared = model.prepare(rays.clone());
        let mut on_ball = 0;
        for (raw, rd) in rays.iter().zip(&prepared) {
            let want = full(rd);
            assert_eq!(model.predict(rd, &c, r), want, "pixel {:?}", rd.px);
            if let Some(w) = want {
                on_ball += 1;
                assert_ne!(model.predict(raw, &c, r), Some(w), "pixel {:?}", rd.px);
            }
        }
        // The ball's silhouette is about 28 px across: most of the 33 x 33 pixels see it.
        assert!(on_ball > 400, "{on_ball} pixels on the ball");
    }
}
