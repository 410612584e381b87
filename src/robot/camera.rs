//! The robot's stereo camera: pinhole intrinsics in the OpenCV convention and the baseline.
//!
//! Pixel `(u, v)` = (column, row) has its centre at `u = fx x / z + cx`, `v = fy y / z + cy` for a
//! point `(x, y, z)` in the camera's optical frame (x right, y down, z forward); pixel `(0, 0)`'s
//! centre is at `(0, 0)`, so the image spans `[-0.5, width - 0.5] x [-0.5, height - 0.5]`.

use nalgebra::Vector3;

/// Pinhole intrinsics of one camera (pixels).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Intrinsics {
    /// Image width, pixels.
    pub width: u32,
    /// Image height, pixels.
    pub height: u32,
    /// Focal length along x, pixels.
    pub fx: f64,
    /// Focal length along y, pixels.
    pub fy: f64,
    /// Principal point, column.
    pub cx: f64,
    /// Principal point, row.
    pub cy: f64,
}

impl Intrinsics {
    /// Checks every value; the message names the field and says what is wrong.
    pub fn validate(&self) -> Result<(), String> {
        if self.width == 0 || self.height == 0 {
            return Err(format!(
                "image size {}x{} must be at least 1x1",
                self.width, self.height
            ));
        }
        for (name, v) in [("fx", self.fx), ("fy", self.fy)] {
            if !(v.is_finite() && v > 0.0) {
                return Err(format!(
                    "{name} = {v}: focal lengths must be positive pixels"
                ));
            }
        }
        for (name, v) in [("cx", self.cx), ("cy", self.cy)] {
            if !v.is_finite() {
                return Err(format!("{name} = {v} is not a finite number"));
            }
        }
        Ok(())
    }

    /// The pixel coordinates of a point in the optical frame, or `None` behind the camera.
    ///
    /// ```
    /// use handeye::robot::Intrinsics;
    /// let k = Intrinsics { width: 640, height: 480, fx: 500.0, fy: 500.0, cx: 319.5, cy: 239.5 };
    /// let (u, v) = k.project(&nalgebra::Vector3::new(0.1, -0.2, 1.0)).unwrap();
    /// assert!((u - 369.5).abs() < 1e-12 && (v - 139.5).abs() < 1e-12);
    /// ```
    pub fn project(&self, p: &Vector3<f64>) -> Option<(f64, f64)> {
        if p.z <= 0.0 {
            return None;
        }
        Some((self.fx * p.x / p.z + self.cx, self.fy * p.y / p.z + self.cy))
    }

    /// The ray direction `(x/z, y/z, 1)` through pixel `(u, v)`: scaled by a z-depth it gives the point.
    pub fn ray(&self, u: f64, v: f64) -> Vector3<f64> {
        Vector3::new((u - self.cx) / self.fx, (v - self.cy) / self.fy, 1.0)
    }

    /// True when a sphere of radius `r` centred at `p` (optical frame) projects entirely inside the
    /// image with `margin_px` pixels to spare on every side. Uses the sphere's exact silhouette extent
    /// along the image axes (the tangent cone), so it holds off the optical axis too.
    pub fn sphere_inside(&self, p: &Vector3<f64>, r: f64, margin_px: f64) -> bool {
        let d2 = p.norm_squared();
        if p.z <= r || d2 <= r * r {
            return false;
        }
        // Extent along x: the tangent planes through the camera containing the y axis touch the
        // sphere where x/z = (x z +- r sqrt(x^2 + z^2 - r^2)) / (z^2 - r^2).
        let extent = |a: f64, f: f64, c: f64, size: u32| {
            let z = p.z;
            let disc = a * a + z * z - r * r;
            if disc <= 0.0 {
                return false;
            }
            let den = z * z - r * r;
            let lo = (a * z - r * disc.sqrt()) / den;
            let hi = (a * z + r * disc.sqrt()) / den;
            let (ulo, uhi) = (f * lo + c, f * hi + c);
            ulo >= -0.5 + margin_px && uhi <= size as f64 - 0.5 - margin_px
        };
        extent(p.x, self.fx, self.cx, self.width) && extent(p.y, self.fy, self.cy, self.height)
    }
}

/// The stereo software that computes a head's depth, where known: the BallFinder models what it
/// does to a curved surface (see `detect::FinderConfig::for_camera`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum StereoMatcher {
    /// OpenCV's StereoSGBM in its default mode (MODE_SGBM: five paths, none from below), with
    /// the settings this project measured it with (a 9 px block, P1 = 8 x 81, P2 = 32 x 81).
    OpencvSgbm,
    /// A plain block matcher (a box window over the block, no paths).
    BlockMatching,
}

/// What to do about a robot file without a `stereo` section, for every command that needs one.
pub const ADD_STEREO: &str = "add one to the robot file, e.g. \"stereo\": {\"width\": 640, \"height\": 480, \"fx\": 525, \"fy\": 525, \"cx\": 319.5, \"cy\": 239.5, \"baseline\": 0.075, \"matcher_window_px\": 9} (the baseline in the file's length unit; the intrinsics from the left camera's CameraInfo K, the baseline from the right one's P: -Tx / fx), or import the URDF again with --stereo FX,FY,CX,CY,W,H,BASELINE[,WINDOW]";

/// A rectified stereo pair: both cameras share the intrinsics; the right camera sits `baseline`
/// metres along the left camera's +x axis. Depth maps live in the left camera's optical frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Stereo {
    /// Intrinsics of both cameras.
    pub intrinsics: Intrinsics,
    /// Distance between the optical centres, m.
    pub baseline: f64,
    /// The stereo matcher's window (block size), px, if known: a setting of the stereo software,
    /// read from its configuration or datasheet. Its depth noise is correlated over the window,
    /// which the BallFinder's covariance accounts for.
    pub matcher_window_px: Option<f64>,
    /// The stereo software, if known (`matcher` in robot files and datasets).
    pub matcher: Option<StereoMatcher>,
}

impl Stereo {
    /// Checks intrinsics and baseline.
    pub fn validate(&self) -> Result<(), String> {
        self.intrinsics.validate()?;
        if !(self.baseline.is_finite() && self.baseline > 0.0) {
            return Err(format!(
                "baseline = {}: the stereo baseline must be a positive length",
                self.baseline
            ));
        }
        if let Some(w) = self.matcher_window_px {
            if !(w.is_finite() && w >= 1.0) {
                return Err(format!(
                    "matcher_window_px = {w}: the matcher's window must be at least 1 px"
                ));
            }
        }
        Ok(())
    }

    /// A point of the left optical frame in the right camera's optical frame.
    pub fn to_right(&self, p: &Vector3<f64>) -> Vector3<f64> {
        Vector3::new(p.x - self.baseline, p.y, p.z)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn k() -> Intrinsics {
        Intrinsics {
            width: 640,
            height: 480,
            fx: 500.0,
            fy: 500.0,
            cx: 319.5,
            cy: 239.5,
        }
    }

    #[test]
    fn ray_inverts_projection() {
        let p = Vector3::new(0.3, -0.1, 1.7);
        let (u, v) = k().project(&p).unwrap();
        let back = k().ray(u, v) * p.z;
        assert!((back - p).norm() < 1e-12);
        assert!(k().project(&Vector3::new(0.0, 0.0, -1.0)).is_none());
    }

    #[test]
    fn sphere_inside_uses_the_silhouette() {
        // A ball of radius 0.1 at 1 m on the axis spans about +-50 px: inside.
        assert!(k().sphere_inside(&Vector3::new(0.0, 0.0, 1.0), 0.1, 0.0));
        // Its centre projects inside at u = 619.5 but the silhouette crosses the right edge.
        let p = Vector3::new(0.6, 0.0, 1.0);
        assert!(k().project(&p).unwrap().0 < 639.5);
        assert!(!k().sphere_inside(&p, 0.1, 0.0));
        // Behind or around the camera: never inside.
        assert!(!k().sphere_inside(&Vector3::new(0.0, 0.0, 0.05), 0.1, 0.0));
        // On the axis the silhouette spans cy +- f r / sqrt(z^2 - r^2) rows; the image's rows end at
        // -0.5 and 479.5, so the largest margin that still fits is 240 - that half-height.
        let half = 500.0 * 0.1 / (1.0f64 - 0.01).sqrt();
        let on_axis = Vector3::new(0.0, 0.0, 1.0);
        assert!(k().sphere_inside(&on_axis, 0.1, 240.0 - half - 1e-9));
        assert!(!k().sphere_inside(&on_axis, 0.1, 240.0 - half + 1e-9));
    }
}
