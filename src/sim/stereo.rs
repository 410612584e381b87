//! What a block-matching stereo head makes of an ideal depth map, in disparity `d = f B / z`:
//! occlusion shadows (left pixels the right camera cannot see), foreground fattening at depth
//! edges, Gaussian disparity noise correlated over the matcher's window, sub-pixel quantisation,
//! dropouts at grazing angles and at random, speckle outliers, and the disparity search range.
//! A stereo calibration error (true baseline off by a scale, the right camera turned by a small
//! yaw) biases the depth the head computes with its nominal calibration.
//!
//! Every random number is a function of (seed, frame, pixel) or drawn from a per-row stream, so the
//! result is the same at any thread count.

use super::render::TrueDepth;
use crate::base::rng;
use crate::depth::DepthMap;
use crate::robot::Stereo;
use nalgebra::Vector3;
use rand::rngs::Xoshiro256PlusPlus;
use rand::{Rng, SeedableRng};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// How the world's stereo head computes depth.
#[derive(
    Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema,
)]
#[serde(rename_all = "snake_case")]
pub enum StereoModel {
    /// A statistical model of a block matcher applied to the ideal depth (fast; its settings are
    /// this struct's other fields).
    #[default]
    Statistical,
    /// Both cameras' images rendered and matched by semi-global block matching (OpenCV's
    /// StereoSGBM): the depth a real head computes (`matcher` holds its settings).
    Matcher,
}

/// The stereo head: which model computes its depth, and each model's settings. The statistical
/// model's defaults: a typical block matcher on good texture
/// (sub-pixel disparity noise of 0.05-0.1 px on good texture, 0.2-0.3 px on weak texture; a 9 px
/// window; disparities in 1/16 px steps, as OpenCV's StereoBM and StereoSGBM report them).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct StereoNoise {
    /// How depth is computed: `statistical` (the fields below) or `matcher` (rendered images and
    /// semi-global block matching, with `matcher`'s settings).
    pub model: StereoModel,
    /// The rendered head's matcher and cameras (used by `model: matcher`).
    pub matcher: super::matcher::MatcherConfig,
    /// The statistical model computes the whole image (slow: for checks and exports that need
    /// it). Otherwise only where the finder will look: around each ball the model puts in view,
    /// the pixels whose point lies within `roi_radius_m`, and the true balls' pixels, with the
    /// margins the model's own steps need (`tests/world.rs` holds the finder on the crop to the
    /// finder on the whole image).
    pub full_frame: bool,
    /// The statistical model's sphere around each ball the model puts in view, m (the finder's
    /// prune radius).
    pub roi_radius_m: f64,
    /// Standard deviation of the disparity noise, px (0 = none).
    pub disparity_sigma_px: f64,
    /// Emulating a semi-global block matcher (see [`StereoNoise::opencv_sgbm`]): the true
    /// disparity is averaged over the window with this share of a uniform window's second moment
    /// before anything else, within continuous surfaces (0: none).
    pub flattening: f64,
    /// Emulating a matcher whose paths come only from above: the disparity field is carried this
    /// many pixels down the image (0: none).
    pub vertical_lag_px: f64,
    /// Emulating the parabola sub-pixel interpolation's pull toward whole pixels: the offset from
    /// the nearest whole disparity shrinks by this share (0: none).
    pub pixel_locking: f64,
    /// Matcher window, px: the noise is correlated over it and the fattening spreads half of it.
    pub window_px: usize,
    /// Disparity quantisation step, px (0 = none; 1/16 is common).
    pub quantization_px: f64,
    /// Surfaces seen more obliquely than this (angle between normal and viewing ray, deg) give no data.
    pub grazing_max_deg: f64,
    /// Fraction of pixels that randomly give no data.
    pub dropout_rate: f64,
    /// Fraction of pixels that give a random disparity in the search range.
    pub speckle_rate: f64,
    /// Foreground fattening: background pixels within this many pixels of a depth edge take the
    /// foreground's disparity with a probability falling linearly with distance (0 = none).
    pub fattening_px: f64,
    /// Disparity jump that counts as a depth edge, px.
    pub edge_jump_px: f64,
    /// The matcher's disparity search range, px: nearer or farther surfaces give no data.
    pub min_disparity_px: f64,
    /// See `min_disparity_px`.
    pub max_disparity_px: f64,
    /// Mark left pixels the right camera cannot see (occlusion shadow, outside the right image) as
    /// no data.
    pub occlusion: bool,
    /// On weakly textured surfaces (the scene's `texture`), the fraction of pixels the matcher
    /// matches: it finds matches in scattered patches and rejects the rest as ambiguous.
    pub weak_texture_matched: f64,
    /// The size of those patches, px (about the matcher's window).
    pub weak_texture_patch_px: usize,
    /// The disparity noise on weak texture over the base `disparity_sigma_px` (0.2-0.3 px against
    /// 0.05-0.1 px on good texture is typical).
    pub weak_texture_noise_scale: f64,
}

impl Default for StereoNoise {
    fn default() -> Self {
        StereoNoise {
            model: StereoModel::Statistical,
            matcher: super::matcher::MatcherConfig::default(),
            full_frame: false,
            roi_radius_m: 0.25,
            disparity_sigma_px: 0.08,
            flattening: 0.0,
            vertical_lag_px: 0.0,
            pixel_locking: 0.0,
            window_px: 9,
            quantization_px: 1.0 / 16.0,
            grazing_max_deg: 80.0,
            dropout_rate: 0.01,
            speckle_rate: 0.001,
            fattening_px: 4.0,
            edge_jump_px: 2.0,
            min_disparity_px: 1.0,
            max_disparity_px: 256.0,
            occlusion: true,
            weak_texture_matched: 0.25,
            weak_texture_patch_px: 8,
            weak_texture_noise_scale: 3.0,
        }
    }
}

impl StereoNoise {
    /// The statistical model refitted to the rendered head's matcher (OpenCV's StereoSGBM,
    /// MODE_SGBM, a 9 px block; `tests/stereo_world.rs` checks the finder sees the same on both):
    /// its flattening of curved surfaces and its downward carry (the finder's constants, measured
    /// on its output), its pull of the sub-pixel disparity halfway toward the nearest whole one
    /// (measured on a textured plane at 80 distances: the reported offset from the nearest whole
    /// disparity is about half the true one), and the disparity noise on a ball's texture that,
    /// with these, gives the finder the matcher's median error (fitted on Table 1's world, seed 1).
    pub fn opencv_sgbm() -> StereoNoise {
        StereoNoise {
            flattening: 0.5,
            vertical_lag_px: 0.65,
            pixel_locking: 0.5,
            disparity_sigma_px: 0.12,
            ..StereoNoise::default()
        }
    }

    /// An ideal matcher: exact disparity everywhere the right camera sees.
    pub fn ideal() -> StereoNoise {
        StereoNoise {
            disparity_sigma_px: 0.0,
            quantization_px: 0.0,
            grazing_max_deg: 90.0,
            dropout_rate: 0.0,
            speckle_rate: 0.0,
            fattening_px: 0.0,
            ..StereoNoise::default()
        }
    }

    /// Checks every value; the message names the field.
    pub fn validate(&self) -> Result<(), String> {
        let nonneg = |n: &str, v: f64| {
            if v.is_finite() && v >= 0.0 {
                Ok(())
            } else {
                Err(format!("{n} = {v}: must be a non-negative number"))
            }
        };
        self.matcher
            .validate()
            .map_err(|m| format!("matcher.{m}"))?;
        if !(self.roi_radius_m.is_finite() && self.roi_radius_m > 0.0) {
            return Err(format!(
                "roi_radius_m = {}: must be positive",
                self.roi_radius_m
            ));
        }
        nonneg("disparity_sigma_px", self.disparity_sigma_px)?;
        nonneg("flattening", self.flattening)?;
        if !(0.0..1.0).contains(&self.pixel_locking) {
            return Err(format!(
                "pixel_locking = {}: must be a share in [0, 1)",
                self.pixel_locking
            ));
        }
        if !(self.vertical_lag_px.is_finite() && self.vertical_lag_px.abs() <= 5.0) {
            return Err(format!(
                "vertical_lag_px = {}: must be within +-5 px",
                self.vertical_lag_px
            ));
        }
        nonneg("quantization_px", self.quantization_px)?;
        nonneg("fattening_px", self.fattening_px)?;
        nonneg("edge_jump_px", self.edge_jump_px)?;
        for (n, v) in [
            ("dropout_rate", self.dropout_rate),
            ("speckle_rate", self.speckle_rate),
        ] {
            if !(0.0..=1.0).contains(&v) {
                return Err(format!("{n} = {v}: must be a fraction in [0, 1]"));
            }
        }
        if !(self.grazing_max_deg > 0.0 && self.grazing_max_deg <= 90.0) {
            return Err(format!(
                "grazing_max_deg = {}: must be in (0, 90]",
                self.grazing_max_deg
            ));
        }
        if self.window_px == 0 || self.window_px.is_multiple_of(2) {
            return Err(format!(
                "window_px = {}: must be odd and positive",
                self.window_px
            ));
        }
        if !(0.0..=1.0).contains(&self.weak_texture_matched) {
            return Err(format!(
                "weak_texture_matched = {}: must be a fraction in [0, 1]",
                self.weak_texture_matched
            ));
        }
        if self.weak_texture_patch_px == 0 {
            return Err("weak_texture_patch_px must be at least 1".into());
        }
        nonneg("weak_texture_noise_scale", self.weak_texture_noise_scale)?;
        if !(self.min_disparity_px >= 0.0 && self.max_disparity_px > self.min_disparity_px) {
            return Err(format!(
                "disparity range [{}, {}] px: need 0 <= min < max",
                self.min_disparity_px, self.max_disparity_px
            ));
        }
        Ok(())
    }

    /// The stereo software this head is, as its user would describe it: OpenCV's StereoSGBM for
    /// the rendered head and for a statistical model that emulates it, none for a plain
    /// statistical model. The BallFinder models what the software does (`detect`'s
    /// `FinderConfig::for_camera`).
    pub fn software(&self) -> Option<crate::robot::StereoMatcher> {
        let emulates =
            self.flattening > 0.0 || self.vertical_lag_px != 0.0 || self.pixel_locking > 0.0;
        (self.model == StereoModel::Matcher || emulates)
            .then_some(crate::robot::StereoMatcher::OpencvSgbm)
    }

    /// Where this head's depth map shows a point `p` of the left optical frame, given its
    /// calibration error: the first-order mapping for the statistical model (which applies it
    /// so), the exact one of the rendered cameras for the matcher.
    pub fn apparent(
        &self,
        calib: &StereoCalibrationError,
        stereo: &Stereo,
        p: &Vector3<f64>,
    ) -> Vector3<f64> {
        match self.model {
            StereoModel::Statistical => calib.apparent(stereo, p),
            StereoModel::Matcher => calib.apparent_exact(stereo, p),
        }
    }

    /// The depth noise this matcher gives at depth `z` for a camera with `f B` (px m): the first-order
    /// `z^2 sigma_d / (f B)`, with the quantisation's `q^2 / 12` added to the disparity variance.
    pub fn depth_sigma(&self, z: f64, fb: f64) -> f64 {
        let var_d = self.disparity_sigma_px.powi(2) + self.quantization_px.powi(2) / 12.0;
        z * z * var_d.sqrt() / fb
    }
}

/// Stereo calibration error: how the true stereo pair differs from the calibration the head uses.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct StereoCalibrationError {
    /// True baseline over nominal (1 = exact): depth comes out scaled by its inverse.
    pub baseline_scale: f64,
    /// Yaw of the right camera against the calibration, deg: adds `f tan(yaw)` px to every disparity.
    pub right_yaw_deg: f64,
}

impl Default for StereoCalibrationError {
    fn default() -> Self {
        StereoCalibrationError {
            baseline_scale: 1.0,
            right_yaw_deg: 0.0,
        }
    }
}

impl StereoCalibrationError {
    /// Where a stereo head with this error, computing depth with its nominal calibration, sees a
    /// point `p` of its left optical frame: on the same pixel ray, at the depth
    /// `f B / (f B s / z + f tan(yaw))` instead of `z`. A ball's centre maps (to first order) to the
    /// centre of the ball the depth map shows, whose radius is scaled by the same depth ratio.
    pub fn apparent(&self, stereo: &Stereo, p: &Vector3<f64>) -> Vector3<f64> {
        let f = stereo.intrinsics.fx;
        let fb = f * stereo.baseline;
        let d = fb * self.baseline_scale / p.z + f * self.right_yaw_deg.to_radians().tan();
        p * (fb / d / p.z)
    }

    /// Where the rendered head (its right camera truly `baseline_scale` times the baseline along
    /// the left's x and turned `right_yaw_deg` about its y axis, see
    /// [`super::matcher::right_camera`]) sees `p`, computing depth with its nominal calibration:
    /// on `p`'s pixel ray at the depth `f B / d`, with `d` the disparity the true cameras give.
    /// To first order in the yaw this is [`StereoCalibrationError::apparent`]; exactly, the
    /// disparity offset grows with the pixel's distance from the image centre (by `1 + x'^2`).
    pub fn apparent_exact(&self, stereo: &Stereo, p: &Vector3<f64>) -> Vector3<f64> {
        let k = &stereo.intrinsics;
        let (s, c) = self.right_yaw_deg.to_radians().sin_cos();
        let t = p - Vector3::new(stereo.baseline * self.baseline_scale, 0.0, 0.0);
        // R_y(yaw)^T t.
        let q = Vector3::new(c * t.x - s * t.z, t.y, s * t.x + c * t.z);
        let d = k.fx * (p.x / p.z - q.x / q.z);
        p * (k.fx * stereo.baseline / d / p.z)
    }

    /// Whether the head is exactly as calibrated.
    pub fn is_none(&self) -> bool {
        self.baseline_scale == 1.0 && self.right_yaw_deg == 0.0
    }
}

/// `x.round()` for `x >= 0` without a libm call (baseline x86-64 has no rounding instruction).
#[inline(always)]
fn round_pos(x: f32) -> f32 {
    (x + 0.5) as i32 as f32
}

/// 64 random bits for (seed, frame, pixel, purpose), without state.
#[inline(always)]
fn bits(seed: u64, frame: u64, pixel: usize, purpose: u64) -> u64 {
    rng::mix(rng::mix(seed ^ frame.rotate_left(17) ^ purpose) ^ pixel as u64)
}

/// A uniform number in [0, 1) from the low or high 32 bits of a draw.
#[inline(always)]
fn unit(b: u64) -> f32 {
    (b & 0x00FF_FFFF) as f32 / 16_777_216.0
}

/// Buffers [`corrupt_into`] reuses from frame to frame (a fresh 640x480 f32 buffer costs hundreds
/// of page faults when first touched).
#[derive(Default)]
pub struct Scratch {
    d: Vec<f32>,
    hs: Vec<f32>,
    n: Vec<f32>,
    edges: Vec<usize>,
}

/// A semi-global block matcher's effects on the true disparity `d` (rows of `w`), as measured on
/// OpenCV's StereoSGBM (see [`StereoNoise::opencv_sgbm`]): each pixel the Gaussian-weighted mean
/// over the window of the neighbours on its own surface (within `edge_jump_px`), with the
/// second moment `flattening` times a uniform window's; then the field carried
/// `vertical_lag_px` rows down (linear between rows, within a surface).
fn emulate_surfaces(d: &mut [f32], w: usize, h: usize, noise: &StereoNoise) {
    let half = (noise.window_px / 2) as i64;
    let jump = noise.edge_jump_px as f32;
    if noise.flattening > 0.0 && half > 0 {
        let wpx = noise.window_px as f64;
        let var = noise.flattening * (wpx * wpx - 1.0) / 12.0;
        let weights: Vec<f32> = (-half..=half)
            .map(|k| (-(k * k) as f64 / (2.0 * var)).exp() as f32)
            .collect();
        let pass =
            |src: &[f32], dst: &mut [f32], stride: usize, len: usize, lines: usize, step: usize| {
                for line in 0..lines {
                    for i in 0..len {
                        let at = |j: i64| src[line * step + j as usize * stride];
                        let c = at(i as i64);
                        if !c.is_finite() {
                            dst[line * step + i * stride] = c;
                            continue;
                        }
                        let (mut sum, mut wsum) = (0.0f32, 0.0f32);
                        for (k, wk) in (-half..=half).zip(&weights) {
                            let j = i as i64 + k;
                            if j < 0 || j >= len as i64 {
                                continue;
                            }
                            let x = at(j);
                            if x.is_finite() && (x - c).abs() <= jump {
                                sum += wk * x;
                                wsum += wk;
                            }
                        }
                        dst[line * step + i * stride] = sum / wsum;
                    }
                }
            };
        let mut tmp = vec![0f32; d.len()];
        pass(d, &mut tmp, 1, w, h, w); // along rows
        pass(&tmp, d, w, h, w, 1); // along columns
    }
    let lag = noise.vertical_lag_px as f32;
    if lag != 0.0 {
        let n = lag.floor() as i64;
        let f = lag - n as f32;
        let src = d.to_vec();
        for v in 0..h as i64 {
            for u in 0..w {
                let at = |vv: i64| {
                    if vv < 0 || vv >= h as i64 {
                        f32::NAN
                    } else {
                        src[vv as usize * w + u]
                    }
                };
                let (c, a, b) = (at(v), at(v - n), at(v - n - 1));
                if c.is_finite()
                    && a.is_finite()
                    && b.is_finite()
                    && (a - c).abs() <= jump
                    && (b - c).abs() <= jump
                {
                    d[v as usize * w + u] = (1.0 - f) * a + f * b;
                }
            }
        }
    }
}

/// The depth map the stereo head reports for an ideal frame `truth` (see [`corrupt_into`]).
pub fn corrupt(
    truth: &TrueDepth,
    stereo: &Stereo,
    noise: &StereoNoise,
    calib: &StereoCalibrationError,
    seed: u64,
    frame: u64,
) -> DepthMap {
    let mut out = DepthMap::empty(truth.width, truth.height);
    corrupt_into(
        truth,
        stereo,
        noise,
        calib,
        seed,
        frame,
        &mut Scratch::default(),
        &mut out,
    );
    out
}

/// The depth map the stereo head reports for an ideal frame `truth`, written into `out`, using
/// `scratch` for the intermediate buffers.
#[allow(clippy::too_many_arguments)]
pub fn corrupt_into(
    truth: &TrueDepth,
    stereo: &Stereo,
    noise: &StereoNoise,
    calib: &StereoCalibrationError,
    seed: u64,
    frame: u64,
    scratch: &mut Scratch,
    out: &mut DepthMap,
) {
    let whole = super::photo::Crop {
        u0: 0,
        v0: 0,
        width: truth.width as usize,
        height: truth.height as usize,
    };
    let size = (truth.width, truth.height);
    corrupt_crop_into(
        truth, whole, size, stereo, noise, calib, seed, frame, scratch, out,
    );
}

/// [`corrupt_into`] for a crop of an image of `size` = (width, height) px: `truth` is the ideal
/// frame of `crop` alone, `out` the whole image's depth map, NaN outside the crop. Every random
/// number is the one the whole image draws for that pixel (the per-row streams are run on across
/// the columns left of the crop; the correlated noise field is the whole image's), so a pixel gets
/// what the whole image gives it wherever nothing outside the crop reaches it: the surface
/// emulation's window and the fattening near the crop's edges, and occlusion by what lies right of
/// the crop (a crop is cut with margins for them: [`super::cull::statistical_crop`]).
#[allow(clippy::too_many_arguments)]
pub fn corrupt_crop_into(
    truth: &TrueDepth,
    crop: super::photo::Crop,
    size: (u32, u32),
    stereo: &Stereo,
    noise: &StereoNoise,
    calib: &StereoCalibrationError,
    seed: u64,
    frame: u64,
    scratch: &mut Scratch,
    out: &mut DepthMap,
) {
    let (w, h) = (truth.width as usize, truth.height as usize);
    assert_eq!(
        (w, h),
        (crop.width, crop.height),
        "the ideal frame is the crop's"
    );
    let (fw, fh) = (size.0 as usize, size.1 as usize);
    assert!(
        crop.u0 + w <= fw && crop.v0 + h <= fh,
        "the crop lies in the image"
    );
    let cu0 = crop.u0;
    let f = stereo.intrinsics.fx;
    let fb_true = (f * stereo.baseline * calib.baseline_scale) as f32;
    let fb_nominal = (f * stereo.baseline) as f32;
    let yaw_px = (f * calib.right_yaw_deg.to_radians().tan()) as f32;
    let Scratch { d, hs, n, edges } = scratch;
    d.resize(w * h, 0.0);
    hs.resize(fw * fh, 0.0);
    n.resize(fw * fh, 0.0);
    out.width = size.0;
    out.height = size.1;
    if (w, h) == (fw, fh) {
        out.data.resize(fw * fh, f32::NAN); // every pixel is written below
    } else {
        out.data.clear();
        out.data.resize(fw * fh, f32::NAN);
    }

    // The noise field does not depend on the disparities: it is drawn while stages 1-2 run.
    rayon::join(
        || {
            true_disparity(d, truth, fb_true, cu0, noise.occlusion);

            // 1b. A semi-global block matcher's effects on surfaces (when emulated): the window's
            // mean over continuous surfaces (flattening), and the field carried down the image.
            emulate_surfaces(d, w, h, noise);

            fatten(d, edges, (w, h), noise, seed, frame, crop, fw);
        },
        || {
            noise_field(hs, n, noise, seed, frame, crop, (fw, fh));
        },
    );

    measure(
        truth,
        crop,
        fw,
        d,
        n,
        noise,
        (fb_nominal, yaw_px),
        seed,
        frame,
        out,
    );
}

/// Stage 1 of [`corrupt_crop_into`]: the true disparity `fb_true / z` of each pixel of the crop
/// (its first column `cu0` in the image); with `occlusion`, left pixels the right camera cannot
/// see get none: each row is forward-warped into the right image keeping the nearest (largest)
/// disparity.
fn true_disparity(d: &mut [f32], truth: &TrueDepth, fb_true: f32, cu0: usize, occlusion: bool) {
    let w = truth.width as usize;
    // 1. True disparity, per row; with occlusion, left pixels the right camera cannot see get none:
    // the row is forward-warped into the right image keeping the nearest (largest) disparity.
    d.par_chunks_mut(w)
        .zip(truth.z.par_chunks(w))
        .for_each(|(row, zrow)| {
            for (du, &z) in row.iter_mut().zip(zrow) {
                *du = if z > 0.0 { fb_true / z } else { f32::NAN };
            }
            if !occlusion {
                return;
            }
            // Right to left: pixel u is hidden from the right camera when a pixel further right
            // lands at or left of it in the right image (u'' - d'' < u - d, which makes it nearer:
            // d'' > d + (u'' - u)). The running minimum of u - d decides it in one pass.
            let mut m = f32::INFINITY;
            for u in (0..row.len()).rev() {
                let x = row[u];
                if x.is_finite() {
                    let ur = (cu0 + u) as f32 - x;
                    if ur < -0.5 || ur > m + 0.5 {
                        row[u] = f32::NAN; // outside the right image, or hidden behind something nearer
                    } else if ur < m {
                        m = ur;
                    }
                }
            }
        });
}

/// Stage 2 of [`corrupt_crop_into`]: foreground fattening at depth edges. The edge pixels (a
/// 4-neighbour farther by more than the jump) are found in parallel; each edge's disparity then
/// spreads over its neighbourhood in a fixed order (few pixels), so the result is deterministic.
/// `size` is the crop's, `fw` the image's width (the random numbers are keyed by the image's
/// pixel).
#[allow(clippy::too_many_arguments)]
fn fatten(
    d: &mut [f32],
    edges: &mut Vec<usize>,
    size: (usize, usize),
    noise: &StereoNoise,
    seed: u64,
    frame: u64,
    crop: super::photo::Crop,
    fw: usize,
) {
    let (w, h) = size;
    let (cu0, cv0) = (crop.u0, crop.v0);
    if noise.fattening_px > 0.0 {
        let r = noise.fattening_px.ceil() as i64;
        let jump = noise.edge_jump_px as f32;
        let src: &[f32] = d;
        let at = |u: i64, v: i64| -> f32 {
            if u < 0 || v < 0 || u >= w as i64 || v >= h as i64 {
                f32::NAN
            } else {
                src[v as usize * w + u as usize]
            }
        };
        // Per row a plain scan (rows in parallel); the order edges are listed in does not
        // matter below.
        let edge_rows: Vec<Vec<usize>> = (0..h)
            .into_par_iter()
            .map(|v| {
                let row = &src[v * w..(v + 1) * w];
                let up = if v > 0 {
                    &src[(v - 1) * w..v * w]
                } else {
                    &[][..]
                };
                let down = if v + 1 < h {
                    &src[(v + 1) * w..(v + 2) * w]
                } else {
                    &[][..]
                };
                let mut found = Vec::new();
                for u in 0..w {
                    let t = row[u] - jump;
                    // NaN compares false: a missing neighbour is not a farther one.
                    let edge = (u + 1 < w && row[u + 1] < t)
                        || (u > 0 && row[u - 1] < t)
                        || up.get(u).is_some_and(|&x| x < t)
                        || down.get(u).is_some_and(|&x| x < t);
                    if edge {
                        found.push(v * w + u);
                    }
                }
                found
            })
            .collect();
        edges.clear();
        for r in edge_rows {
            edges.extend(r);
        }
        // Each edge proposes its disparity to background neighbours (in parallel); a pixel keeps the
        // largest proposal, which does not depend on the order they are applied in.
        let changes: Vec<(usize, f32)> = edges
            .par_iter()
            .flat_map_iter(|&e| {
                let (u, v) = ((e % w) as i64, (e / w) as i64);
                let dp = src[e];
                let at = &at;
                (-r..=r).flat_map(move |dv| {
                    (-r..=r).filter_map(move |du| {
                        let dq = at(u + du, v + dv);
                        if dq.is_nan() || dq >= dp - jump {
                            return None;
                        }
                        let dist = du.abs().max(dv.abs()) as f64;
                        let p = 1.0 - dist / (noise.fattening_px + 1.0);
                        let (uq, vq) = ((u + du) as usize, (v + dv) as usize);
                        let idx = vq * w + uq;
                        let pixel = (cv0 + vq) * fw + cu0 + uq;
                        ((unit(bits(seed, frame, pixel, 1)) as f64) < p).then_some((idx, dp))
                    })
                })
            })
            .collect();
        for (idx, dp) in changes {
            if d[idx] < dp || !d[idx].is_finite() {
                d[idx] = dp;
            }
        }
    }
}

/// Stage 3 of [`corrupt_crop_into`]: the whole image's noise field (it does not depend on the
/// depth: every pixel of a crop gets the number the whole image gives it), in `n`; `hs` holds the
/// horizontal running sums. `size` is the image's.
#[allow(clippy::too_many_arguments)]
fn noise_field(
    hs: &mut [f32],
    n: &mut [f32],
    noise: &StereoNoise,
    seed: u64,
    frame: u64,
    crop: super::photo::Crop,
    size: (usize, usize),
) {
    let (w, h) = size;
    let (cu0, cv0) = (crop.u0, crop.v0);
    // 3. Correlated Gaussian disparity noise: white noise averaged over the window (a separable
    // box filter), rescaled so every pixel keeps the standard deviation sigma_d: the window holds
    // (columns in it) x (rows in it) samples, whose square roots come from two small tables.
    let sigma = noise.disparity_sigma_px as f32;
    let half = (noise.window_px / 2) as i64;
    // Only what the crop's pixels depend on: the rows down to the crop's last and the
    // window below it, the columns up to the crop's last (the running sums start at the
    // image's first row and column, so that a crop's numbers are the whole image's).
    let (v_end, u_end) = (cv0 + crop.height, cu0 + crop.width);
    let rows = (v_end + half as usize).min(h);
    let draws = (u_end + half as usize + 1).min(w);
    if sigma > 0.0 {
        hs.par_chunks_mut(w).take(rows).enumerate().for_each_init(
            || vec![0f32; w],
            |white, (v, srow)| {
                let mut r = Xoshiro256PlusPlus::seed_from_u64(rng::mix(
                    rng::mix(seed ^ 0xD15) ^ frame.wrapping_mul(0x9E37) ^ v as u64,
                ));
                // Unit-variance uniform white noise: the window's average of w^2 of them is
                // Gaussian to within the central limit theorem (81 samples for a 9 px window),
                // at a fraction of the cost of drawing normals.
                const SQRT12: f32 = 3.464_101_6;
                for pair in white[..draws].chunks_mut(2) {
                    let b = r.next_u64();
                    pair[0] = (unit(b) - 0.5) * SQRT12;
                    if let Some(x) = pair.get_mut(1) {
                        *x = (unit(b >> 32) - 0.5) * SQRT12;
                    }
                }
                let mut acc = 0.0f32;
                for x in white.iter().take((half as usize).min(w)) {
                    acc += x;
                }
                for u in 0..u_end as i64 {
                    if u + half < w as i64 {
                        acc += white[(u + half) as usize];
                    }
                    if u - half > 0 {
                        acc -= white[(u - half - 1) as usize];
                    }
                    srow[u as usize] = acc;
                }
            },
        );
        let inv_sqrt = |len: usize| -> Vec<f32> {
            (0..len as i64)
                .map(|i| {
                    let lo = (i - half).max(0);
                    let hi = (i + half).min(len as i64 - 1);
                    1.0 / ((hi - lo + 1) as f32).sqrt()
                })
                .collect()
        };
        let (cx, cy) = (inv_sqrt(w), inv_sqrt(h));
        // Vertical running sums, each thread a band of columns over all rows, written in
        // place (every band holds its part of every row).
        const BAND: usize = 128;
        let hs: &[f32] = hs;
        let mut bands: Vec<Vec<&mut [f32]>> = (0..w.div_ceil(BAND))
            .map(|_| Vec::with_capacity(h))
            .collect();
        for row in n.chunks_mut(w) {
            for (band, part) in bands.iter_mut().zip(row.chunks_mut(BAND)) {
                band.push(part);
            }
        }
        let first_band = cu0 / BAND;
        bands.drain(..first_band);
        bands.truncate(u_end.div_ceil(BAND) - first_band);
        bands.into_par_iter().enumerate().for_each(|(b, mut rows)| {
            let b = b + first_band;
            rows.truncate(v_end);
            let u0 = b * BAND;
            let bw = rows.first().map_or(0, |r| r.len());
            let u1 = u0 + bw;
            let mut acc = [0f32; BAND];
            let acc = &mut acc[..bw];
            for v in 0..(half as usize).min(h) {
                for (a, x) in acc.iter_mut().zip(&hs[v * w + u0..v * w + u1]) {
                    *a += x;
                }
            }
            for (v, out) in rows.iter_mut().enumerate() {
                let v = v as i64;
                if v + half < h as i64 {
                    let row = (v + half) as usize * w;
                    for (a, x) in acc.iter_mut().zip(&hs[row + u0..row + u1]) {
                        *a += x;
                    }
                }
                if v - half > 0 {
                    let row = (v - half - 1) as usize * w;
                    for (a, x) in acc.iter_mut().zip(&hs[row + u0..row + u1]) {
                        *a -= x;
                    }
                }
                let s_v = cy[v as usize] * sigma;
                for ((o, a), c) in out.iter_mut().zip(acc.iter()).zip(&cx[u0..u1]) {
                    *o = a * c * s_v;
                }
            }
        });
    } else {
        n.fill(0.0);
    }
}

/// Stage 4 of [`corrupt_crop_into`]: noise, calibration error (`fb_yaw`: the nominal focal length
/// times baseline, and the right camera's yaw in pixels), quantisation, dropouts, speckle, range;
/// back to depth with the nominal calibration, into the crop's rows of `out` (`fw` wide).
#[allow(clippy::too_many_arguments)]
fn measure(
    truth: &TrueDepth,
    crop: super::photo::Crop,
    fw: usize,
    d: &[f32],
    n: &[f32],
    noise: &StereoNoise,
    fb_yaw: (f32, f32),
    seed: u64,
    frame: u64,
    out: &mut DepthMap,
) {
    let (w, h) = (crop.width, crop.height);
    let (cu0, cv0) = (crop.u0, crop.v0);
    let (fb_nominal, yaw_px) = fb_yaw;
    let q = noise.quantization_px as f32;
    let locking = noise.pixel_locking as f32;
    let cos_max = noise.grazing_max_deg.to_radians().cos() as f32 - 1e-6;
    let (dmin, dmax) = (noise.min_disparity_px as f32, noise.max_disparity_px as f32);
    let (p_drop, p_speckle) = (noise.dropout_rate as f32, noise.speckle_rate as f32);
    let random = p_drop > 0.0 || p_speckle > 0.0;
    // Weak texture: matched patches on a grid shifted at random per frame.
    let weak_matched = noise.weak_texture_matched as f32;
    let weak_scale = noise.weak_texture_noise_scale as f32;
    let patch = noise.weak_texture_patch_px.max(1);
    let shift = rng::mix(seed ^ frame.wrapping_mul(0x7A7C));
    let (ox, oy) = (
        (shift % patch as u64) as usize,
        ((shift >> 32) % patch as u64) as usize,
    );
    let patches_per_row = fw / patch + 2;
    out.data[cv0 * fw..(cv0 + h) * fw]
        .par_chunks_mut(fw)
        .enumerate()
        .for_each(|(v, orow)| {
            let vf = cv0 + v; // the row in the whole image
                              // One stream per row, drawn in pixel order: dropout (low bits), speckle (high bits);
                              // run on across the columns left of the crop.
            let mut r = Xoshiro256PlusPlus::seed_from_u64(rng::mix(
                rng::mix(seed ^ 0xD0D0) ^ frame.wrapping_mul(0x51ED) ^ vf as u64,
            ));
            if random {
                for _ in 0..cu0 {
                    r.next_u64();
                }
            }
            for (u, o) in orow[cu0..cu0 + w].iter_mut().enumerate() {
                let i = v * w + u;
                let uf = cu0 + u;
                let pixel = vf * fw + uf; // in the whole image
                let b = if random { r.next_u64() } else { 0 };
                let mut di = d[i];
                *o = f32::NAN;
                if !di.is_finite() || truth.cos_incidence[i] < cos_max {
                    continue;
                }
                if random && unit(b) < p_drop {
                    continue;
                }
                let weak = truth.weak_texture.get(i).copied().unwrap_or(false);
                if weak {
                    let cell = ((vf + oy) / patch) * patches_per_row + (uf + ox) / patch;
                    if unit(bits(seed, frame, cell, 11)) >= weak_matched {
                        continue;
                    }
                }
                if random && unit(b >> 32) < p_speckle {
                    di = dmin + (dmax - dmin) * unit(bits(seed, frame, pixel, 3));
                } else if weak {
                    di += n[pixel] * weak_scale + yaw_px;
                } else {
                    di += n[pixel] + yaw_px;
                }
                if locking > 0.0 && di > 0.0 {
                    // The parabola's pull toward the nearest whole disparity.
                    let whole = round_pos(di);
                    di = whole + (di - whole) * (1.0 - locking);
                }
                if q > 0.0 && di > 0.0 {
                    di = round_pos(di / q) * q;
                }
                if di >= dmin && di <= dmax && di > 0.0 {
                    *o = fb_nominal / di;
                }
            }
        });
}
