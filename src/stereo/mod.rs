//! Stereo matching: from a rectified pair of 8-bit images to a disparity map and a depth map, as a
//! robot's stereo head computes them.
//!
//! [`sgbm`] is semi-global block matching as OpenCV's `StereoSGBM` (mode `MODE_SGBM`) does it: the
//! Birchfield-Tomasi cost on the clipped horizontal Sobel derivative and on the intensity, summed
//! over a block, aggregated along five paths with the penalties P1 and P2, winner-take-all with a
//! uniqueness margin, parabola sub-pixel interpolation (1/16 px), a left-right consistency check, a
//! 3x3 median and the speckle filter. Every step is integer arithmetic, so the same images give the
//! same disparities bit for bit; `tests/stereo_opencv.rs` holds it to OpenCV's own output on
//! committed pairs.
//!
//! No maintained crate does this: `sgm-rs` 0.1.0 (2021) is a 176-line sketch without the BT cost,
//! the uniqueness check, sub-pixel output or post-filtering, and the `opencv` crate binds the C++
//! library (a system dependency CI would have to build). It is written here, against OpenCV's
//! documented behaviour and checked against its output.
//!
//! ```
//! use handeye::stereo::{sgbm, GrayImage, SgbmParams};
//! // A random texture, and the same texture shifted 5 px left in the right image: disparity 5.
//! let (w, h) = (96, 40);
//! let tex = |x: i64, y: i64| ((x * 7919 + y * 104_729) % 211 + (x * x + 3 * y) % 37) as u8;
//! let left = GrayImage::from_fn(w, h, |x, y| tex(x as i64, y as i64));
//! let right = GrayImage::from_fn(w, h, |x, y| tex(x as i64 + 5, y as i64));
//! let params = SgbmParams { num_disparities: 16, block_size: 5, ..SgbmParams::default() };
//! let disp = sgbm(&left, &right, &params).unwrap();
//! assert_eq!(disp.get_px(60, 20), Some(5.0));
//! assert_eq!(disp.get_px(3, 20), None); // the leftmost num_disparities columns are never matched
//! ```

pub mod image;
pub mod png;
mod post;
mod sgbm;

pub use image::GrayImage;
pub use post::{filter_speckles, median3};
pub use sgbm::{raw_disparity, sgbm, Disparity, SgbmParams, DISP_SCALE};

use crate::depth::DepthMap;

/// Input the matcher cannot work with.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum StereoError {
    /// The two images differ in size, or an image holds the wrong number of pixels.
    #[error("{0}")]
    Size(String),
    /// A parameter is out of range.
    #[error("stereo matcher: {0}")]
    Params(String),
}

/// The depth map of a disparity map, for a rectified pair with focal length `fx` (px) and baseline
/// `baseline` (m): `z = fx B / d` where the disparity is positive; NaN where there is none.
pub fn disparity_to_depth(disp: &Disparity, fx: f64, baseline: f64) -> DepthMap {
    let fb = (fx * baseline) as f32;
    let mut out = DepthMap::empty(disp.width as u32, disp.height as u32);
    for (o, &d) in out.data.iter_mut().zip(&disp.data) {
        if d != disp.invalid && d > 0 {
            *o = fb * DISP_SCALE as f32 / d as f32;
        }
    }
    out
}
