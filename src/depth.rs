//! Depth maps: z-depth in metres per pixel of the left camera's optical frame, NaN where the stereo
//! head has no data. Row-major: pixel `(u, v)` (column, row) is `data[v * width + u]`.

use crate::robot::Intrinsics;
use nalgebra::Vector3;

/// A depth map (f32 storage: depth images are measurements, not computation).
#[derive(Clone, Debug, PartialEq)]
pub struct DepthMap {
    /// Columns.
    pub width: u32,
    /// Rows.
    pub height: u32,
    /// z-depth, m; NaN = no data.
    pub data: Vec<f32>,
}

impl DepthMap {
    /// A map with no data anywhere.
    pub fn empty(width: u32, height: u32) -> DepthMap {
        DepthMap {
            width,
            height,
            data: vec![f32::NAN; width as usize * height as usize],
        }
    }

    /// The depth at pixel `(u, v)`, NaN outside the map or where there is no data.
    pub fn get(&self, u: i64, v: i64) -> f32 {
        if u < 0 || v < 0 || u >= self.width as i64 || v >= self.height as i64 {
            return f32::NAN;
        }
        self.data[v as usize * self.width as usize + u as usize]
    }

    /// Pixels with data.
    pub fn valid_count(&self) -> usize {
        self.data.iter().filter(|z| z.is_finite()).count()
    }

    /// Checks the map against the camera it is said to come from.
    pub fn check_size(&self, k: &Intrinsics) -> Result<(), String> {
        if self.width != k.width || self.height != k.height {
            return Err(format!(
                "the depth image is {}x{} but the camera's intrinsics say {}x{}",
                self.width, self.height, k.width, k.height
            ));
        }
        Ok(())
    }

    /// The 3-D point of pixel `(u, v)` in the optical frame, if it has data.
    pub fn point(&self, k: &Intrinsics, u: u32, v: u32) -> Option<Vector3<f64>> {
        let z = self.get(u as i64, v as i64) as f64;
        z.is_finite().then(|| k.ray(u as f64, v as f64) * z)
    }
}
