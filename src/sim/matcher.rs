//! The stereo head as a real one computes its depth: both cameras' images rendered
//! ([`super::photo`]) and matched by semi-global block matching ([`crate::stereo::sgbm`], OpenCV's
//! StereoSGBM), the disparities turned into depth with the head's own (nominal) calibration.
//!
//! Only where the finder will look is rendered and matched: around each ball the robot's model
//! puts in view (the robot's belief, not the truth: the finder prunes around it), the sphere of
//! `roi_radius_m` (the finder's prune radius); within its image rectangle, only the rectangle of
//! the pixels whose point lies in that sphere ([`culled_roi`]: the room, the floor and the body
//! far behind the ball are dropped unseen), plus the matcher's block and a run-in for its paths,
//! over the head's whole disparity range. A matcher run on a crop differs from one on the whole
//! image only near the crop's edges (block sums and paths start there, the speckle filter sees
//! regions cut); `tests/stereo_world.rs` holds the finder's answers on the crop to those on the
//! whole image.

use super::cull::{culled_need, sphere_need, Need, MAX_RANGE_M};
use super::photo::{shoot, shoot_image, Crop, Imaging, Shot};
use super::scene::Scene;
use crate::depth::DepthMap;
use crate::robot::{Frame, Stereo};
use crate::stereo::{disparity_to_depth, sgbm, Disparity, GrayImage, SgbmParams};
use nalgebra::{Matrix3, Vector3};
use serde::{Deserialize, Serialize};

/// The rendered stereo head: its matcher's settings, where it matches, how its cameras see.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct MatcherConfig {
    /// The matcher (OpenCV's StereoSGBM settings), its disparity range the head's on every frame.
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
/// when none is in front of the camera: each seed's sphere of `roi_radius_m`, its image rectangle
/// with the matcher's margins. [`culled_roi`] matches less for the same depth where it matters.
pub fn roi(stereo: &Stereo, seeds: &[Vector3<f64>], cfg: &MatcherConfig) -> Option<Roi> {
    if cfg.full_frame {
        return Some(full_roi(stereo, cfg));
    }
    let need = sphere_need(stereo, seeds, cfg.roi_radius_m)?;
    with_margins(stereo, &need, cfg, 0)
}

/// The whole image with the head's own disparity range.
pub fn full_roi(stereo: &Stereo, cfg: &MatcherConfig) -> Roi {
    Roi {
        crop: Crop::full(&stereo.intrinsics),
        min_disparity: cfg.sgbm.min_disparity,
        num_disparities: cfg.sgbm.num_disparities,
    }
}

/// The crop and disparities that match `need`: the head's whole range (a range cut to the
/// spheres' depths changes what the paths' minima and the uniqueness test see: on one of 16 of
/// Table 1's frames it moved the finder's centre by 0.9 mm), the block's margin (plus `run_in`
/// px) around the rectangle, and the search range to its left (the matcher matches no column
/// left of num + min disparity within its image).
fn with_margins(stereo: &Stereo, need: &Need, cfg: &MatcherConfig, run_in: i64) -> Option<Roi> {
    let k = &stereo.intrinsics;
    let (w, h) = (k.width as i64, k.height as i64);
    let (min_disparity, num_disparities) = (cfg.sgbm.min_disparity, cfg.sgbm.num_disparities);
    let margin = cfg.sgbm.block_size as i64 / 2 + 3 + run_in;
    let max_disp = (min_disparity + num_disparities) as i64;
    let cu0 = (need.u0 - margin - max_disp).clamp(0, w);
    let cu1 = (need.u1 + margin).clamp(0, w);
    let cv0 = (need.v0 - margin).clamp(0, h);
    let cv1 = (need.v1 + margin).clamp(0, h);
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

/// Pixels beyond the block's margin kept around what the finder can use, for the matcher's paths
/// to run in (they start afresh at a crop's edge) and its speckle filter to see the regions it
/// judges (a region cut by the edge looks smaller). 8 px: on 40 of Table 1's day-1 frames
/// (`the_culled_crop_matches_as_the_whole_image_does` in `tests/stereo_world.rs`, which holds it to
/// the whole image) the finder's centre moves against the whole image by 0.005 mm median, 0.53 mm
/// at most, RMS 0.085 mm against the finder's own RMS error of 1.19 mm (0.5 % of its error
/// variance; the test allows 1 %); at 16 px 0.034 mm RMS, at 24 px 0.023 mm, for 13 % and 24 %
/// more pixels to render and match.
pub const CULL_RUN_IN_PX: i64 = 8;

/// The region [`roi`] gives, cut to where the finder can use the depth: the rectangle of the
/// pixels whose point (the scene as the left camera `cam` truly sees it) lies within a seed's
/// sphere (plus [`super::cull`]'s slack), with the block's margin and [`CULL_RUN_IN_PX`] for the matcher's
/// paths. The finder keeps only depth within its prune sphere, so the rest of the sphere's
/// rectangle (the room, the floor, the body far behind) is neither rendered nor matched; what
/// changes is only what a matcher's crop always changes near its edges, measured on the ball in
/// `tests/stereo_world.rs`. The truth is read here only to skip work of the world's own renderer;
/// nothing of it reaches the robot's side but the depth the head would have matched. None: no
/// pixel's point is near a seed (the finder would find nothing there).
pub fn culled_roi(
    scene: &Scene,
    cam: &Frame,
    stereo: &Stereo,
    seeds: &[Vector3<f64>],
    cfg: &MatcherConfig,
) -> Option<Roi> {
    if cfg.full_frame {
        return Some(full_roi(stereo, cfg));
    }
    let cut = culled_need(scene, cam, stereo, seeds, cfg.roi_radius_m)?;
    with_margins(stereo, &cut, cfg, CULL_RUN_IN_PX)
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
    let (lc, rc) = (part(left_from, crop.width), part(0, right_to));
    let key = |camera: u64| (noise.0, noise.1, camera);
    let im = &cfg.imaging;
    // The images pasted into the crop (the columns not rendered black, seeing nothing).
    let paste_image = |img: &GrayImage, from: usize| {
        let (w, sw) = (crop.width, img.width);
        let mut out = GrayImage::new(w, crop.height);
        for v in 0..crop.height {
            let (dst, src) = (v * w + from, v * sw);
            out.data[dst..dst + sw].copy_from_slice(&img.data[src..src + sw]);
        }
        out
    };
    // With `keep`, the whole shots (what each pixel truly sees too); otherwise the images alone.
    let (images, shots) = if keep {
        let paste = |shot: Shot, from: usize| {
            let (w, sw) = (crop.width, shot.image.width);
            let mut out = Shot {
                image: paste_image(&shot.image, from),
                z: vec![f32::NAN; w * crop.height],
                item: vec![None; w * crop.height],
            };
            for v in 0..crop.height {
                let (dst, src) = (v * w + from, v * sw);
                out.z[dst..dst + sw].copy_from_slice(&shot.z[src..src + sw]);
                out.item[dst..dst + sw].copy_from_slice(&shot.item[src..src + sw]);
            }
            out
        };
        let (ls, rs) = rayon::join(
            || shoot(scene, left, k, lc, im, MAX_RANGE_M, key(0)),
            || shoot(scene, right, k, rc, im, MAX_RANGE_M, key(1)),
        );
        let (ls, rs) = (paste(ls, left_from), paste(rs, 0));
        ((ls.image.clone(), rs.image.clone()), Some((ls, rs)))
    } else {
        let (l, r) = rayon::join(
            || shoot_image(scene, left, k, lc, im, MAX_RANGE_M, key(0)),
            || shoot_image(scene, right, k, rc, im, MAX_RANGE_M, key(1)),
        );
        ((paste_image(&l, left_from), paste_image(&r, 0)), None)
    };
    let params = SgbmParams {
        min_disparity: roi.min_disparity,
        num_disparities: roi.num_disparities,
        ..cfg.sgbm.clone()
    };
    let disp = sgbm(&images.0, &images.1, &params).map_err(|e| e.to_string())?;
    Ok(Matched {
        depth: depth_of(&disp, roi, stereo),
        roi,
        shots,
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
