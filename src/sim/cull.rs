//! Where the finder will look: the pixels of a frame whose depth it can use, so that the world
//! renders (and matches) only those and what their depth depends on.
//!
//! The finder keeps only depth within its prune sphere around the ball the robot's model
//! predicts ([`crate::detect::region::prune`]). [`culled_need`] finds the rectangle of the pixels
//! whose point (the scene as the left camera truly sees it) lies within such a sphere, by casting
//! every other row of the spheres' image rectangle with depth alone: the room, the floor and the
//! body far behind the ball are dropped before anything is shaded. Each stereo model adds the
//! margins its own computation needs ([`super::matcher::culled_roi`], [`statistical_crop`]).

use super::photo::Crop;
use super::render::View;
use super::scene::Scene;
use crate::robot::{Frame, Stereo};
use nalgebra::Vector3;
use rayon::prelude::*;

/// Nothing beyond this z-depth is hit, m (the scene's room lies within it).
pub(crate) const MAX_RANGE_M: f64 = 100.0;

/// Pixels (columns `u0..u1`, rows `v0..v1`, not yet clipped to the image) whose depth the finder
/// may use.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Need {
    pub u0: i64,
    pub u1: i64,
    pub v0: i64,
    pub v1: i64,
}

impl Need {
    /// No pixel yet.
    pub const NONE: Need = Need {
        u0: i64::MAX,
        u1: i64::MIN,
        v0: i64::MAX,
        v1: i64::MIN,
    };

    /// This and the columns `u0..u1` of rows `v0..v1`.
    pub fn include(&mut self, u0: i64, u1: i64, v0: i64, v1: i64) {
        self.u0 = self.u0.min(u0);
        self.u1 = self.u1.max(u1);
        self.v0 = self.v0.min(v0);
        self.v1 = self.v1.max(v1);
    }

    /// Some pixel, or None.
    pub fn some(self) -> Option<Need> {
        (self.u0 != i64::MAX).then_some(self)
    }
}

/// The seeds a camera can see at all: in front of it, every coordinate finite.
pub(crate) fn usable(seeds: &[Vector3<f64>]) -> impl Iterator<Item = &Vector3<f64>> {
    seeds
        .iter()
        .filter(|c| c.z > 0.0 && c.iter().all(|v| v.is_finite()))
}

/// The rectangle of the seeds' spheres of radius `r` in the image.
pub(crate) fn sphere_need(stereo: &Stereo, seeds: &[Vector3<f64>], r: f64) -> Option<Need> {
    let k = &stereo.intrinsics;
    let (w, h) = (k.width as i64, k.height as i64);
    let mut need = Need::NONE;
    for c in usable(seeds) {
        let near = c.z - r;
        let (a, b, p, q) = if near <= 1e-3 {
            (0, w, 0, h)
        } else {
            let ext = |x: f64, f: f64, cc: f64| {
                let disc = (x * x + c.z * c.z - r * r).max(0.0).sqrt();
                let den = c.z * c.z - r * r;
                let lo = f * (x * c.z - r * disc) / den + cc;
                let hi = f * (x * c.z + r * disc) / den + cc;
                (lo.floor() as i64 - 1, hi.ceil() as i64 + 2)
            };
            let (a, b) = ext(c.x, k.fx, k.cx);
            let (p, q) = ext(c.y, k.fy, k.cy);
            (a, b, p, q)
        };
        need.include(a, b, p, q);
    }
    need.some()
}

/// How far a pixel's true point may lie outside a seed's sphere and still be kept by
/// [`culled_need`]: the head's depth is not the truth (a baseline off by a few per cent, a yawed
/// right camera: a few per cent of the range), so 4 % of the seed's range plus 2 cm.
fn cull_slack(seed: &Vector3<f64>) -> f64 {
    0.04 * seed.z + 0.02
}

/// Rows between the culling rays (every pixel of each such row is cast).
const CULL_ROW_STRIDE: usize = 2;

/// The rectangle of the pixels whose point (the scene as the left camera `cam` truly sees it)
/// lies within `radius` (plus [`cull_slack`]) of a seed, or None when no pixel's does. The truth
/// is read here only to skip work of the world's own renderer; nothing of it reaches the robot's
/// side but the depth the head would have computed.
pub(crate) fn culled_need(
    scene: &Scene,
    cam: &Frame,
    stereo: &Stereo,
    seeds: &[Vector3<f64>],
    radius: f64,
) -> Option<Need> {
    let need = sphere_need(stereo, seeds, radius)?;
    let k = &stereo.intrinsics;
    let (w, h) = (k.width as i64, k.height as i64);
    let rect = Crop {
        u0: need.u0.clamp(0, w) as usize,
        v0: need.v0.clamp(0, h) as usize,
        width: (need.u1.clamp(0, w) - need.u0.clamp(0, w)).max(0) as usize,
        height: (need.v1.clamp(0, h) - need.v0.clamp(0, h)).max(0) as usize,
    };
    if rect.width == 0 || rect.height == 0 {
        return None;
    }
    let kc = rect.intrinsics(k);
    let view = View::new(scene, cam, &kc);
    let reach: Vec<(Vector3<f64>, f64)> = usable(seeds)
        .map(|c| (*c, (radius + cull_slack(c)).powi(2)))
        .collect();
    let rows: Vec<usize> = (0..rect.height).step_by(CULL_ROW_STRIDE).collect();
    let spans: Vec<Option<(usize, usize, usize)>> = rows
        .par_iter()
        .map_init(
            || (vec![0.0; rect.width], vec![0; rect.width], Vec::new()),
            |(t, who, spans), &v| {
                view.cast_row(v, MAX_RANGE_M, t, who, spans);
                let y = (v as f64 - kc.cy) / kc.fy;
                let near = |u: usize| {
                    who[u] != usize::MAX && {
                        let p = Vector3::new((u as f64 - kc.cx) / kc.fx, y, 1.0) * t[u];
                        reach.iter().any(|(c, r2)| (p - c).norm_squared() <= *r2)
                    }
                };
                let first = (0..rect.width).find(|&u| near(u))?;
                let last = (first..rect.width).rev().find(|&u| near(u))?;
                Some((v, first, last))
            },
        )
        .collect();
    // Each cast row stands for the rows up to the next one cast, and those before it since the
    // last.
    let stride = CULL_ROW_STRIDE as i64;
    let mut cut = Need::NONE;
    for (v, a, b) in spans.into_iter().flatten() {
        let (v, a, b) = (
            (v + rect.v0) as i64,
            (a + rect.u0) as i64,
            (b + rect.u0) as i64,
        );
        cut.include(a, b + 1, v - stride + 1, v + stride);
    }
    cut.some()
}

/// The pixels a true ball of radius `r` at `p` (left optical frame) covers: its silhouette's
/// rectangle, not yet clipped to the image (None when it is not in front of the camera).
pub(crate) fn ball_need(stereo: &Stereo, p: &Vector3<f64>, r: f64) -> Option<Need> {
    if !(p.z > r && p.iter().all(|v| v.is_finite())) {
        return None;
    }
    sphere_need(stereo, std::slice::from_ref(p), r)
}

/// The crop of a frame the statistical stereo model ([`super::stereo::corrupt_crop_into`])
/// computes: `need` with `margin` px on every side and `right` px more to the right (the pixels
/// that can hide the need's from the right camera lie to their right), clipped to the image; None
/// when nothing of it is in the image.
pub(crate) fn statistical_crop(
    stereo: &Stereo,
    need: &Need,
    margin: i64,
    right: i64,
) -> Option<Crop> {
    let k = &stereo.intrinsics;
    let (w, h) = (k.width as i64, k.height as i64);
    let u0 = (need.u0 - margin).clamp(0, w);
    let u1 = (need.u1 + margin + right).clamp(0, w);
    let v0 = (need.v0 - margin).clamp(0, h);
    let v1 = (need.v1 + margin).clamp(0, h);
    (u1 > u0 && v1 > v0).then_some(Crop {
        u0: u0 as usize,
        v0: v0 as usize,
        width: (u1 - u0) as usize,
        height: (v1 - v0) as usize,
    })
}
