//! Camera images of the scene: what each camera of the stereo head records, for the matcher to
//! match (see [`super::matcher`]).
//!
//! Image formation, per pixel:
//! - **Texture.** Every surface carries a solid texture fixed to it (a function of the point in
//!   the part's own frame, so it moves with the part and both cameras see the same pattern):
//!   fractal gradient noise (Perlin's improved noise, SIGGRAPH 2002), two octaves (the period
//!   and its half, at half the amplitude). It is band-limited per pixel: an octave whose period projects to fewer
//!   than 4 px fades out and is gone at 2 px (the Nyquist limit), as a mip-mapped texture would,
//!   so point sampling does not alias. The albedo is `base x (1 + c n)` with `n` of unit RMS and
//!   `c` the surface's contrast: well textured surfaces (`Texture::Good`: the ball, painted with a
//!   random pattern as stereo calibration targets are) `c = 0.3` at a 10 mm period; weakly
//!   textured ones (`Texture::Weak`: white fabric, smooth paint) `c = 0.02` at 30 mm and one
//!   octave, a fraction of a grey level above the sensor noise over a block.
//! - **Shading.** Lambert under a light fixed in the body frame plus ambient light
//!   (`0.4 + 0.6 max(0, n . l)`): a matte surface sends the same light to both cameras, which is
//!   what a stereo matcher assumes.
//! - **Antialiasing.** The texture needs none (band-limited); the silhouettes do: a pixel whose
//!   4-neighbours see another part (or nothing) is sampled by 3 x 3 rays and averaged.
//! - **Sensor.** Gaussian noise of 1.5 grey levels per pixel and camera (a machine-vision CMOS
//!   sensor at moderate gain; an Irwin-Hall sum of four uniforms, unit variance), rounding to 8
//!   bits and clipping. Rays that hit nothing see the room: a textured sphere of 3 m radius about
//!   the body origin.
//!
//! The right camera is rendered through the *true* stereo geometry (its baseline error and yaw),
//! so a head that is off its own calibration shows it in its depth, as a real one does.

use super::render::View;
use super::scene::{ItemKind, Scene};
use crate::base::rng;
use crate::robot::{Frame, Intrinsics};
use crate::stereo::GrayImage;
use nalgebra::Vector3;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// How the cameras see the scene: textures, light and sensor. Every field has a default (see the
/// module's documentation for their sources).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct Imaging {
    /// RMS albedo modulation of well textured surfaces.
    pub good_contrast: f64,
    /// Their texture's largest period, m.
    pub good_period_m: f64,
    /// RMS albedo modulation of weakly textured surfaces.
    pub weak_contrast: f64,
    /// Their texture's largest period, m.
    pub weak_period_m: f64,
    /// Ambient share of the light.
    pub ambient: f64,
    /// Direction toward the light, body frame (normalised when used).
    pub light_direction: [f64; 3],
    /// Grey level of a white surface facing the light (255 saturates).
    pub white_level: f64,
    /// Sensor noise, grey levels (standard deviation).
    pub noise_grey_levels: f64,
    /// Rays per side at silhouette pixels (1: no antialiasing).
    pub edge_samples: usize,
    /// The room around the robot: a textured sphere of this radius about the body origin, m.
    pub room_radius_m: f64,
}

impl Default for Imaging {
    fn default() -> Self {
        Imaging {
            good_contrast: 0.3,
            good_period_m: 0.010,
            weak_contrast: 0.02,
            weak_period_m: 0.030,
            ambient: 0.4,
            light_direction: [0.3, 0.2, 1.0],
            white_level: 230.0,
            noise_grey_levels: 1.5,
            edge_samples: 3,
            room_radius_m: 3.0,
        }
    }
}

impl Imaging {
    /// Checks every value; the message names the field.
    pub fn validate(&self) -> Result<(), String> {
        let nonneg = |n: &str, v: f64| {
            if v.is_finite() && v >= 0.0 {
                Ok(())
            } else {
                Err(format!("{n} = {v}: must be a non-negative number"))
            }
        };
        let pos = |n: &str, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(format!("{n} = {v}: must be positive"))
            }
        };
        nonneg("good_contrast", self.good_contrast)?;
        nonneg("weak_contrast", self.weak_contrast)?;
        pos("good_period_m", self.good_period_m)?;
        pos("weak_period_m", self.weak_period_m)?;
        pos("white_level", self.white_level)?;
        nonneg("noise_grey_levels", self.noise_grey_levels)?;
        pos("room_radius_m", self.room_radius_m)?;
        if !(0.0..=1.0).contains(&self.ambient) {
            return Err(format!("ambient = {}: must be in [0, 1]", self.ambient));
        }
        let l = Vector3::from(self.light_direction);
        if !(l.iter().all(|v| v.is_finite()) && l.norm() > 0.0) {
            return Err("light_direction must be a non-zero finite vector".into());
        }
        if !(1..=8).contains(&self.edge_samples) {
            return Err(format!(
                "edge_samples = {}: must be in 1..=8",
                self.edge_samples
            ));
        }
        Ok(())
    }
}

/// A rectangle of an image: columns `[u0, u0 + width)`, rows `[v0, v0 + height)`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Crop {
    /// First column.
    pub u0: usize,
    /// First row.
    pub v0: usize,
    /// Columns.
    pub width: usize,
    /// Rows.
    pub height: usize,
}

impl Crop {
    /// The whole image of `k`.
    pub fn full(k: &Intrinsics) -> Crop {
        Crop {
            u0: 0,
            v0: 0,
            width: k.width as usize,
            height: k.height as usize,
        }
    }

    /// The intrinsics of a camera that sees only this crop.
    pub fn intrinsics(&self, k: &Intrinsics) -> Intrinsics {
        Intrinsics {
            width: self.width as u32,
            height: self.height as u32,
            fx: k.fx,
            fy: k.fy,
            cx: k.cx - self.u0 as f64,
            cy: k.cy - self.v0 as f64,
        }
    }
}

/// One camera's picture of a crop, and what its pixel centres truly see.
#[derive(Clone, Debug, PartialEq)]
pub struct Shot {
    /// The image.
    pub image: GrayImage,
    /// The true z-depth at each pixel centre, m (NaN: the room).
    pub z: Vec<f32>,
    /// The part each pixel centre sees (None: the room).
    pub item: Vec<Option<ItemKind>>,
}

/// Albedo of each kind of part (assumptions, grey levels over white): a pale ball, white fabric
/// and white paint on the hand and links, grey metal fixture parts, a mid-grey floor.
fn base_albedo(kind: ItemKind) -> f64 {
    match kind {
        ItemKind::FixtureBall(_) => 0.6,
        ItemKind::Hand(_) => 0.85,
        ItemKind::Link(..) => 0.8,
        ItemKind::FixturePart(_) => 0.5,
        ItemKind::Body => 0.75,
        ItemKind::Floor => 0.4,
        ItemKind::Clutter(_) => 0.55,
    }
}

/// Improved Perlin noise's gradients: the twelve cube-edge directions, four repeated to make
/// sixteen (Perlin 2002), picked by the hash's low four bits.
const GRADIENTS: [[f64; 3]; 16] = [
    [1.0, 1.0, 0.0],
    [-1.0, 1.0, 0.0],
    [1.0, -1.0, 0.0],
    [-1.0, -1.0, 0.0],
    [1.0, 0.0, 1.0],
    [-1.0, 0.0, 1.0],
    [1.0, 0.0, -1.0],
    [-1.0, 0.0, -1.0],
    [0.0, 1.0, 1.0],
    [0.0, -1.0, 1.0],
    [0.0, 1.0, -1.0],
    [0.0, -1.0, -1.0],
    [1.0, 1.0, 0.0],
    [-1.0, 1.0, 0.0],
    [0.0, -1.0, 1.0],
    [0.0, -1.0, -1.0],
];

#[inline(always)]
fn grad(h: u64, x: f64, y: f64, z: f64) -> f64 {
    let g = &GRADIENTS[(h & 15) as usize];
    g[0] * x + g[1] * y + g[2] * z
}

/// `x.floor()` without a libm call (baseline x86-64 has no rounding instruction).
#[inline(always)]
fn floor(x: f64) -> f64 {
    let t = x as i64 as f64;
    if t > x {
        t - 1.0
    } else {
        t
    }
}

#[inline(always)]
fn fade(t: f64) -> f64 {
    t * t * t * (t * (t * 6.0 - 15.0) + 10.0)
}

#[inline(always)]
fn lerp(t: f64, a: f64, b: f64) -> f64 {
    a + t * (b - a)
}

/// Gradient noise at `p` (lattice units) for the lattice `key`: zero mean, about 0.22 RMS.
fn gradient_noise(key: u64, p: &Vector3<f64>) -> f64 {
    let (fx, fy, fz) = (floor(p.x), floor(p.y), floor(p.z));
    let (x, y, z) = (p.x - fx, p.y - fy, p.z - fz);
    let (ix, iy, iz) = (fx as i64, fy as i64, fz as i64);
    // A lattice point's hash: a multiply-xorshift of its coordinates and the key (one 64-bit
    // multiply; its top bits pick the gradient).
    let h = |dx: i64, dy: i64, dz: i64| {
        let mut x = key
            ^ ((ix + dx) as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15)
            ^ ((iy + dy) as u64).wrapping_mul(0xC2B2_AE3D_27D4_EB4F)
            ^ ((iz + dz) as u64).wrapping_mul(0x1656_67B1_9E37_79F9);
        x ^= x >> 29;
        x = x.wrapping_mul(0xBF58_476D_1CE4_E5B9);
        (x >> 32) ^ (x >> 59)
    };
    let (u, v, w) = (fade(x), fade(y), fade(z));
    lerp(
        w,
        lerp(
            v,
            lerp(
                u,
                grad(h(0, 0, 0), x, y, z),
                grad(h(1, 0, 0), x - 1.0, y, z),
            ),
            lerp(
                u,
                grad(h(0, 1, 0), x, y - 1.0, z),
                grad(h(1, 1, 0), x - 1.0, y - 1.0, z),
            ),
        ),
        lerp(
            v,
            lerp(
                u,
                grad(h(0, 0, 1), x, y, z - 1.0),
                grad(h(1, 0, 1), x - 1.0, y, z - 1.0),
            ),
            lerp(
                u,
                grad(h(0, 1, 1), x, y - 1.0, z - 1.0),
                grad(h(1, 1, 1), x - 1.0, y - 1.0, z - 1.0),
            ),
        ),
    )
}

/// Octaves of a well textured surface's texture: the period and its half. Two are enough for a
/// matcher (the finest a pixel can show is half the coarsest at the working range), and the
/// texture is the renderer's largest cost; weakly textured surfaces and the room have one (their
/// texture is there to be barely matched).
const OCTAVES: usize = 2;

/// The RMS of the octave sum below with every octave present (measured over 10^5 points: 0.2008, see the
/// test), so that `texture / TEXTURE_RMS` has unit RMS.
const TEXTURE_RMS: f64 = 0.2008;

/// The solid texture at `p` (m, the part's frame) with each octave's lattice key in `keys` (the
/// first `octaves` of them are used), the largest period `period` (m), where the pixel sees
/// `px_per_m` pixels per metre of the surface: octaves whose period projects to less than 4 px
/// fade out, gone at 2 px.
fn texture(keys: &[u64; 2], octaves: usize, p: &Vector3<f64>, period: f64, px_per_m: f64) -> f64 {
    let mut sum = 0.0;
    let mut amp = 1.0;
    let mut px = period * px_per_m;
    let mut scale = 1.0 / period;
    let mut norm = 0.0;
    for (octave, &key) in keys.iter().enumerate().take(octaves) {
        let weight = ((px - 2.0) * 0.5).clamp(0.0, 1.0);
        norm += amp;
        if weight > 0.0 {
            // Each octave its own lattice, offset so that no lattice point lies on another's.
            let q = p * scale + Vector3::new(0.37, 0.61, 0.13) * (octave as f64 + 1.0);
            sum += amp * weight * gradient_noise(key, &q);
        }
        amp *= 0.5;
        px *= 0.5;
        scale *= 2.0;
    }
    sum / norm
}

/// A part's octave keys.
fn octave_keys(part: u64) -> [u64; 2] {
    let key = rng::mix(part);
    [rng::mix(key), rng::mix(key ^ 1)]
}

/// Where a ray from `o` along `d` leaves the sphere of radius `r` about the origin (the camera
/// inside it).
fn room_hit(o: &Vector3<f64>, d: &Vector3<f64>, r: f64) -> Option<f64> {
    let (a, b, c) = (d.dot(d), o.dot(d), o.dot(o) - r * r);
    let disc = b * b - a * c;
    (disc >= 0.0 && c < 0.0).then(|| (-b + disc.sqrt()) / a)
}

/// The scene as the camera at `cam` (optical frame in the body frame) records the crop `crop` of
/// its image `k`. `camera` (0 left, 1 right), `seed` and `frame` key the sensor noise, drawn per
/// pixel of the full image so it does not depend on the crop. Nothing beyond `max_range` of
/// z-depth is hit.
#[allow(clippy::too_many_arguments)]
pub fn shoot(
    scene: &Scene,
    cam: &Frame,
    k: &Intrinsics,
    crop: Crop,
    imaging: &Imaging,
    max_range: f64,
    noise_key: (u64, u64, u64),
) -> Shot {
    let (image, truth) = expose(scene, cam, k, crop, imaging, max_range, noise_key, true);
    let (z, item) = truth.expect("asked for");
    Shot { image, z, item }
}

/// [`shoot`]'s image alone (what the matcher needs when nothing else of the shot is kept: the
/// true depth and parts per pixel are not gathered).
#[allow(clippy::too_many_arguments)]
pub fn shoot_image(
    scene: &Scene,
    cam: &Frame,
    k: &Intrinsics,
    crop: Crop,
    imaging: &Imaging,
    max_range: f64,
    noise_key: (u64, u64, u64),
) -> GrayImage {
    expose(scene, cam, k, crop, imaging, max_range, noise_key, false).0
}

/// What each pixel truly sees: its z-depth (NaN: the room) and part.
type PixelTruth = (Vec<f32>, Vec<Option<ItemKind>>);

/// The image of [`shoot`], and with `truth` what each pixel truly sees.
#[allow(clippy::too_many_arguments)]
fn expose(
    scene: &Scene,
    cam: &Frame,
    k: &Intrinsics,
    crop: Crop,
    imaging: &Imaging,
    max_range: f64,
    noise_key: (u64, u64, u64),
    truth: bool,
) -> (GrayImage, Option<PixelTruth>) {
    let kc = crop.intrinsics(k);
    let view = View::new(scene, cam, &kc);
    let (w, h) = (crop.width, crop.height);
    let light = Vector3::from(imaging.light_direction).normalize();
    let room_keys = octave_keys(0x800A);
    let part_keys: Vec<[u64; 2]> = (0..view.kinds.len())
        .map(|i| octave_keys(i as u64 + 1))
        .collect();
    // Primary rays.
    let mut t = vec![0f64; w * h];
    let mut who = vec![usize::MAX; w * h];
    t.par_chunks_mut(w)
        .zip(who.par_chunks_mut(w))
        .enumerate()
        .for_each_init(Vec::new, |spans, (v, (trow, wrow))| {
            view.cast_row(v, max_range, trow, wrow, spans);
        });
    // The radiance one ray brings: the part it hits, or the room.
    let radiance = |dc: &Vector3<f64>, hit: Option<(f64, usize)>| -> f64 {
        match hit {
            Some((tz, i)) => {
                let kind = view.kinds[i];
                let (p, n) = view.surface(i, dc, tz);
                // Pixels per metre of the surface: the pixel's angle times the range, stretched
                // by the tilt as the geometric mean of the footprint's two axes (its long axis
                // alone fades the ball's texture near its rim, and the matcher's error there
                // doubles: 0.82 against 0.53 mm median on the finder, measured).
                let len = dc.norm();
                let cos = (n.dot(&(cam.rot * dc)).abs() / len).max(0.05);
                let px_per_m = k.fx * cos.sqrt() / (tz * len);
                let (c, period, octaves) = if view.weak(i) {
                    (imaging.weak_contrast, imaging.weak_period_m, 1)
                } else {
                    (imaging.good_contrast, imaging.good_period_m, OCTAVES)
                };
                let tex = texture(&part_keys[i], octaves, &p, period, px_per_m) / TEXTURE_RMS;
                let albedo = (base_albedo(kind) * (1.0 + c * tex)).clamp(0.0, 1.0);
                let lambert = if n == Vector3::zeros() {
                    1.0
                } else {
                    n.dot(&light).max(0.0)
                };
                albedo * (imaging.ambient + (1.0 - imaging.ambient) * lambert)
            }
            None => {
                let d = cam.rot * dc;
                match room_hit(&cam.pos, &d, imaging.room_radius_m) {
                    Some(s) => {
                        let p = cam.pos + d * s;
                        let tex =
                            texture(&room_keys, 1, &p, 0.1, k.fx / (s * d.norm())) / TEXTURE_RMS;
                        (0.45 * (1.0 + 0.3 * tex)).clamp(0.0, 1.0) * 0.7
                    }
                    None => 0.3,
                }
            }
        }
    };
    let ray = |u: f64, v: f64| Vector3::new((u - kc.cx) / kc.fx, (v - kc.cy) / kc.fy, 1.0);
    // The pixel centres' ray coordinates, each computed once (the same values `ray` gives).
    let xs: Vec<f64> = (0..w).map(|u| (u as f64 - kc.cx) / kc.fx).collect();
    let n_sub = imaging.edge_samples;
    let sigma = imaging.noise_grey_levels;
    let (seed, frame, camera) = noise_key;
    let shot_key = rng::mix(seed ^ frame.rotate_left(23) ^ camera.rotate_left(47));
    let mut data = vec![0u8; w * h];
    data.par_chunks_mut(w).enumerate().for_each_init(
        || (Vec::new(), Vec::new()),
        |(covers, cands), (v, row)| {
            // The colliders' cover intervals on this row, found at its first edge pixel.
            let mut covered = false;
            let y = (v as f64 - kc.cy) / kc.fy;
            for (u, px) in row.iter_mut().enumerate() {
                let i = v * w + u;
                let me = who[i];
                let edge = (u > 0 && who[i - 1] != me)
                    || (u + 1 < w && who[i + 1] != me)
                    || (v > 0 && who[i - w] != me)
                    || (v + 1 < h && who[i + w] != me);
                let hit = (me != usize::MAX).then_some((t[i], me));
                let value = if edge && n_sub > 1 {
                    if !covered {
                        view.row_covers(v, covers);
                        covered = true;
                    }
                    View::candidates_at(covers, u, cands);
                    let mut sum = 0.0;
                    for a in 0..n_sub {
                        for b in 0..n_sub {
                            let du = (a as f64 + 0.5) / n_sub as f64 - 0.5;
                            let dv = (b as f64 + 0.5) / n_sub as f64 - 0.5;
                            let dc = ray(u as f64 + du, v as f64 + dv);
                            let sub = view.cast_ray(&dc, cands, max_range);
                            sum += radiance(&dc, sub);
                        }
                    }
                    sum / (n_sub * n_sub) as f64
                } else {
                    radiance(&Vector3::new(xs[u], y, 1.0), hit)
                };
                // Sensor noise keyed by the pixel of the full image.
                let (gu, gv) = ((u + crop.u0) as u64, (v + crop.v0) as u64);
                let bits = rng::mix(shot_key ^ (gv << 20 | gu));
                let irwin_hall = (0..4)
                    .map(|j| ((bits >> (16 * j)) & 0xFFFF) as f64 / 65536.0)
                    .sum::<f64>()
                    - 2.0;
                let grey = imaging.white_level * value + sigma * irwin_hall * 3f64.sqrt();
                *px = (grey + 0.5).clamp(0.0, 255.0) as u8;
            }
        },
    );
    let image = GrayImage {
        width: w,
        height: h,
        data,
    };
    let truth = truth.then(|| {
        let z = t
            .iter()
            .zip(&who)
            .map(|(&tz, &i)| if i == usize::MAX { f32::NAN } else { tz as f32 })
            .collect();
        let item = who
            .iter()
            .map(|&i| (i != usize::MAX).then(|| view.kinds[i]))
            .collect();
        (z, item)
    });
    (image, truth)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_texture_has_unit_rms_and_zero_mean() {
        let (mut s, mut s2) = (0.0, 0.0);
        let n = 100_000;
        for i in 0..n {
            let f = i as f64;
            let p = Vector3::new(
                (f * 0.61803).fract() * 0.37,
                (f * 0.41421).fract() * 0.29,
                (f * 0.73205).fract() * 0.31,
            );
            let x = texture(&octave_keys(7), OCTAVES, &p, 0.01, 1e5) / TEXTURE_RMS;
            s += x;
            s2 += x * x;
        }
        let mean = s / n as f64;
        let rms = (s2 / n as f64 - mean * mean).sqrt();
        assert!(mean.abs() < 0.03, "mean {mean}");
        assert!((rms - 1.0).abs() < 0.05, "rms {rms}");
    }

    #[test]
    fn fine_octaves_fade_below_the_pixel() {
        let p = Vector3::new(0.0123, 0.0456, 0.0789);
        // A pixel larger than half the largest period: nothing left.
        let keys = octave_keys(3);
        assert_eq!(texture(&keys, 2, &p, 0.01, 150.0), 0.0);
        // Every octave present: the same as a tiny pixel.
        assert_eq!(
            texture(&keys, 2, &p, 0.01, 1e4),
            texture(&keys, 2, &p, 0.01, 1e6)
        );
        // The finest octave half faded where its period is 3 px.
        let full = texture(&keys, 2, &p, 0.01, 1e4);
        let half = texture(&keys, 2, &p, 0.01, 600.0);
        assert!(full != half);
    }
}
