//! The stereo head as a real one computes its depth: both cameras' images rendered
//! ([`super::photo`]) and matched by semi-global block matching ([`crate::stereo::sgbm`], OpenCV's
//! StereoSGBM), the disparities turned into depth with the head's own (nominal) calibration.
//!
//! Only where the finder will look is rendered and matched: around each ball the robot's model
//! puts in view, the sphere of `roi_radius_m` (the finder's prune radius), its image rectangle
//! plus the matcher's block, and the disparities of its depths (never the truth's: the robot
//! chooses what to match from what it believes). A matcher run on a crop differs from one on the
//! whole image only near the crop's edges (block sums and paths start there); the crop keeps a
//! block's margin around the sphere's rectangle, and `tests/stereo_world.rs` measures what is
//! left of the difference on the ball.

use super::photo::{shoot, Crop, Imaging, Shot};
use super::scene::Scene;
use crate::depth::DepthMap;
use crate::robot::{Frame, Stereo};
use crate::stereo::{disparity_to_depth, sgbm, Disparity, SgbmParams};
use nalgebra::{Matrix3, Vector3};
use serde::{Deserialize, Serialize};

/// The rendered stereo head: its matcher's settings, where it matches, how its cameras see.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct MatcherConfig {
    /// The matcher (OpenCV's StereoSGBM settings). Its disparity range is the head's: from
    /// `min_disparity` on, at most `num_disparities`, and per frame no further than the nearest
    /// depth of the region matched needs (unless `full_frame`).
    pub sgbm: SgbmParams,
    /// Match the whole image with `sgbm`'s own disparity range (slow: for checks).
    pub full_frame: bool,
    /// Around each ball the model puts in view, the matcher covers a sphere of this radius, m (the
    /// finder's prune radius).
    pub roi_radius_m: f64,
    /// How the cameras see the scene.
    pub imaging: Imaging,
}

impl Default for MatcherConfig {
    fn default() -> Self {
        MatcherConfig {
            // A VGA head's usual search: 128 disparities from 0 (Robonaut's: every depth beyond
            // 0.28 m).
            sgbm: SgbmParams {
                num_disparities: 128,
                ..SgbmParams::default()
            },
            full_frame: false,
            roi_radius_m: 0.25,
            imaging: Imaging::default(),
        }
    }
}

impl MatcherConfig {
    /// Checks every value; the message names the field.
    pub fn validate(&self) -> Result<(), String> {
        self.sgbm.validate().map_err(|m| format!("sgbm.{m}"))?;
        self.imaging
            .validate()
            .map_err(|m| format!("imaging.{m}"))?;
        if !(self.roi_radius_m.is_finite() && self.roi_radius_m > 0.0) {
            return Err(format!(
                "roi_radius_m = {}: must be positive",
                self.roi_radius_m
            ));
        }
        Ok(())
    }
}

/// What is matched: a crop of both images and the disparities searched.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Roi {
    /// The crop (the same rows and columns of both images).
    pub crop: Crop,
    /// The smallest disparity searched, px.
    pub min_disparity: i32,
    /// How many (a multiple of 16).
    pub num_disparities: i32,
}

/// The region to match for balls the model predicts at `seeds` (left optical frame), or None
/// when none is in front of the camera.
pub fn roi(stereo: &Stereo, seeds: &[Vector3<f64>], cfg: &MatcherConfig) -> Option<Roi> {
    let k = &stereo.intrinsics;
    let (w, h) = (k.width as i64, k.height as i64);
    if cfg.full_frame {
        return Some(Roi {
            crop: Crop::full(k),
            min_disparity: cfg.sgbm.min_disparity,
            num_disparities: cfg.sgbm.num_disparities,
        });
    }
    let fb = k.fx * stereo.baseline;
    let r = cfg.roi_radius_m;
    let max_d = (cfg.sgbm.min_disparity + cfg.sgbm.num_disparities) as f64;
    let (mut u0, mut u1, mut v0, mut v1) = (i64::MAX, i64::MIN, i64::MAX, i64::MIN);
    let mut d_hi = 0.0f64;
    for c in seeds
        .iter()
        .filter(|c| c.z > 0.0 && c.iter().all(|v| v.is_finite()))
    {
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
        u0 = u0.min(a);
        u1 = u1.max(b);
        v0 = v0.min(p);
        v1 = v1.max(q);
        d_hi = d_hi.max(if near <= 1e-3 { max_d } else { fb / near });
    }
    if u0 == i64::MAX {
        return None;
    }
    // The head's range from its start, cut above the nearest depth the sphere holds (plus 2 px):
    // what lies beyond it in depth is matched as the head matches it, so nothing the finder sees
    // is out of range but what is nearer than its sphere.
    let min_disparity = cfg.sgbm.min_disparity;
    let span = (d_hi.min(max_d).ceil() as i32 + 2 - min_disparity).max(1);
    let num_disparities = ((span + 15) / 16 * 16).min(cfg.sgbm.num_disparities);
    // The block's margin around the sphere's rectangle, and the search range to its left (the
    // matcher matches no column left of num + min disparity within its image).
    let margin = cfg.sgbm.block_size as i64 / 2 + 3;
    let max_disp = (min_disparity + num_disparities) as i64;
    let cu0 = (u0 - margin - max_disp).clamp(0, w);
    let cu1 = (u1 + margin).clamp(0, w);
    let cv0 = (v0 - margin).clamp(0, h);
    let cv1 = (v1 + margin).clamp(0, h);
    if cu1 <= cu0 || cv1 <= cv0 {
        return None;
    }
    Some(Roi {
        crop: Crop {
            u0: cu0 as usize,
            v0: cv0 as usize,
            width: (cu1 - cu0) as usize,
            height: (cv1 - cv0) as usize,
        },
        min_disparity,
        num_disparities,
    })
}

/// The true right camera: `baseline_scale` times the calibrated baseline along the left's x, turned
/// `yaw` (rad) about its y axis (its optical axis toward +x: every disparity grows by about
/// `f tan(yaw)`).
pub fn right_camera(left: &Frame, stereo: &Stereo, baseline_scale: f64, yaw: f64) -> Frame {
    let (s, c) = yaw.sin_cos();
    let ry = Matrix3::new(c, 0.0, s, 0.0, 1.0, 0.0, -s, 0.0, c);
    Frame {
        rot: left.rot * ry,
        pos: left.pos + left.rot * Vector3::new(stereo.baseline * baseline_scale, 0.0, 0.0),
    }
}

/// A matched frame: the depth map the head reports (full size, NaN outside the crop) and, when
/// asked for, both cameras' shots and the disparities.
pub struct Matched {
    /// The depth map, left camera, nominal calibration.
    pub depth: DepthMap,
    /// What was matched.
    pub roi: Roi,
    /// The left and right shots of the crop (with `keep`).
    pub shots: Option<(Shot, Shot)>,
    /// The disparities of the crop.
    pub disparity: Disparity,
}

/// Renders and matches one frame: `left` and `right` the true cameras, `stereo` the head's own
/// calibration (its depth uses it), `noise` = (seed, frame) keys the sensor noise.
#[allow(clippy::too_many_arguments)]
pub fn match_frame(
    scene: &Scene,
    left: &Frame,
    right: &Frame,
    stereo: &Stereo,
    roi: Roi,
    cfg: &MatcherConfig,
    noise: (u64, u64),
    keep: bool,
) -> Result<Matched, String> {
    let k = &stereo.intrinsics;
    let crop = roi.crop;
    // The matcher reads the left image from its column min + num - 1 on and the right image up
    // to num_disparities + min short of the right edge: only those are rendered.
    let max_d = (roi.min_disparity + roi.num_disparities) as usize;
    let left_from = (max_d.saturating_sub(1)).min(crop.width);
    let right_to = (crop.width + 1)
        .saturating_sub(roi.min_disparity as usize)
        .min(crop.width);
    let part = |from: usize, to: usize| Crop {
        u0: crop.u0 + from,
        width: to - from,
        ..crop
    };
    let max_range = 100.0;
    let (ls, rs) = rayon::join(
        || {
            shoot(
                scene,
                left,
                k,
                part(left_from, crop.width),
                &cfg.imaging,
                max_range,
                (noise.0, noise.1, 0),
            )
        },
        || {
            shoot(
                scene,
                right,
                k,
                part(0, right_to),
                &cfg.imaging,
                max_range,
                (noise.0, noise.1, 1),
            )
        },
    );
    // The shots pasted into the crop (the columns not rendered black, seeing nothing).
    let paste = |shot: Shot, from: usize| {
        let (w, sw) = (crop.width, shot.image.width);
        let mut out = Shot {
            image: crate::stereo::GrayImage::new(w, crop.height),
            z: vec![f32::NAN; w * crop.height],
            item: vec![None; w * crop.height],
        };
        for v in 0..crop.height {
            let (dst, src) = (v * w + from, v * sw);
            out.image.data[dst..dst + sw].copy_from_slice(&shot.image.data[src..src + sw]);
            out.z[dst..dst + sw].copy_from_slice(&shot.z[src..src + sw]);
            out.item[dst..dst + sw].copy_from_slice(&shot.item[src..src + sw]);
        }
        out
    };
    let (ls, rs) = (paste(ls, left_from), paste(rs, 0));
    let params = SgbmParams {
        min_disparity: roi.min_disparity,
        num_disparities: roi.num_disparities,
        ..cfg.sgbm.clone()
    };
    let disp = sgbm(&ls.image, &rs.image, &params).map_err(|e| e.to_string())?;
    Ok(Matched {
        depth: depth_of(&disp, roi, stereo),
        roi,
        shots: keep.then_some((ls, rs)),
        disparity: disp,
    })
}

/// The full-size depth map of a crop's disparities (NaN outside the crop), with the head's own
/// calibration.
pub fn depth_of(disp: &Disparity, roi: Roi, stereo: &Stereo) -> DepthMap {
    let k = &stereo.intrinsics;
    let crop = roi.crop;
    let z = disparity_to_depth(disp, k.fx, stereo.baseline);
    let mut depth = DepthMap::empty(k.width, k.height);
    for v in 0..crop.height {
        let dst = (crop.v0 + v) * k.width as usize + crop.u0;
        depth.data[dst..dst + crop.width]
            .copy_from_slice(&z.data[v * crop.width..(v + 1) * crop.width]);
    }
    depth
}
