//! Raster figures (PNG): depth images with balls drawn on them (the paper's Figures 2 and 4).

use crate::depth::DepthMap;
use crate::io::write_atomic;
use crate::robot::Intrinsics;
use nalgebra::Vector3;
use std::path::Path;

/// An RGB image.
pub struct Rgb {
    /// Columns.
    pub width: u32,
    /// Rows.
    pub height: u32,
    /// Pixels, row-major, 3 bytes each.
    pub data: Vec<u8>,
}

impl Rgb {
    /// A black image.
    pub fn new(width: u32, height: u32) -> Rgb {
        Rgb {
            width,
            height,
            data: vec![0; width as usize * height as usize * 3],
        }
    }

    /// Sets a pixel (ignored outside).
    pub fn put(&mut self, u: i64, v: i64, c: [u8; 3]) {
        if u < 0 || v < 0 || u >= self.width as i64 || v >= self.height as i64 {
            return;
        }
        let i = (v as usize * self.width as usize + u as usize) * 3;
        self.data[i..i + 3].copy_from_slice(&c);
    }

    /// A depth map in a perceptual colour map (viridis: near yellow, far dark blue) scaled to the
    /// depths within 0.25 m of `around` (the fixture's depth; without it, the 1st-99th percentile),
    /// with a colour bar of that range along the right edge; no data is black. Returns the image
    /// and the range (near, far), m.
    pub fn from_depth_around(map: &DepthMap, around: Option<f64>) -> (Rgb, (f64, f64)) {
        let (lo, hi) = match around.filter(|z| z.is_finite() && *z > 0.0) {
            Some(z) => ((z - 0.25).max(0.0), z + 0.25),
            None => {
                let mut vals: Vec<f32> =
                    map.data.iter().copied().filter(|z| z.is_finite()).collect();
                vals.sort_by(f32::total_cmp);
                if vals.is_empty() {
                    (0.0, 1.0)
                } else {
                    let lo = vals[vals.len() / 100] as f64;
                    (lo, (vals[vals.len() * 99 / 100] as f64).max(lo + 1e-3))
                }
            }
        };
        let mut img = Rgb::new(map.width, map.height);
        for (i, &z) in map.data.iter().enumerate() {
            let c = if z.is_finite() {
                viridis(1.0 - ((z as f64 - lo) / (hi - lo)).clamp(0.0, 1.0))
            } else {
                [0, 0, 0]
            };
            img.data[i * 3..i * 3 + 3].copy_from_slice(&c);
        }
        // The colour bar: near (top) to far (bottom), 12 px wide, framed in white.
        let (w, h) = (map.width as i64, map.height as i64);
        for v in 0..h {
            let t = 1.0 - v as f64 / (h - 1).max(1) as f64;
            for u in (w - 14)..(w - 2) {
                img.put(u, v, viridis(t));
            }
            img.put(w - 15, v, [255, 255, 255]);
            img.put(w - 2, v, [255, 255, 255]);
        }
        (img, (lo, hi))
    }

    /// Draws the silhouette outline of a ball (camera frame centre, radius) in colour `c`.
    pub fn ball(&mut self, k: &Intrinsics, centre: &Vector3<f64>, r: f64, c: [u8; 3]) {
        if centre.z <= r {
            return;
        }
        // The silhouette is the cone tangent to the ball; sample its rim.
        let d = centre.norm();
        let axis = centre / d;
        let (e1, e2) = crate::robot::perpendicular_pair(&axis);
        let half = (r / d).asin();
        for s in 0..720 {
            let a = s as f64 * std::f64::consts::TAU / 720.0;
            let dir = axis * half.cos() + (e1 * a.cos() + e2 * a.sin()) * half.sin();
            if let Some((u, v)) = k.project(&dir) {
                for (du, dv) in [(0, 0), (1, 0), (0, 1)] {
                    self.put(u.round() as i64 + du, v.round() as i64 + dv, c);
                }
            }
        }
        if let Some((u, v)) = k.project(centre) {
            for t in -4..=4 {
                self.put(u.round() as i64 + t, v.round() as i64, c);
                self.put(u.round() as i64, v.round() as i64 + t, c);
            }
        }
    }

    /// Writes the image as PNG, atomically.
    pub fn write_png(&self, path: &Path) -> Result<(), crate::io::IoError> {
        let mut out = Vec::new();
        {
            let mut enc = png::Encoder::new(&mut out, self.width, self.height);
            enc.set_color(png::ColorType::Rgb);
            enc.set_depth(png::BitDepth::Eight);
            let mut w = enc
                .write_header()
                .map_err(|e| crate::io::IoError::new(path, e.to_string()))?;
            w.write_image_data(&self.data)
                .map_err(|e| crate::io::IoError::new(path, e.to_string()))?;
        }
        write_atomic(path, &out)
    }
}

/// The paper's Figure 4: the depth image with the winning ball drawn on it (red; the seed in
/// blue), beside the Hough vote slice through the winner (heat map, scaled to the image height).
pub fn ball_debug(
    map: &DepthMap,
    k: &Intrinsics,
    r: f64,
    seed: &Vector3<f64>,
    found: Option<&Vector3<f64>>,
    slice: Option<&(usize, usize, Vec<f32>)>,
) -> Rgb {
    let (mut left, _) = Rgb::from_depth_around(map, Some(seed.z));
    left.ball(k, seed, r, [60, 120, 255]);
    if let Some(c) = found {
        left.ball(k, c, r, [255, 40, 40]);
    }
    let side = map.height;
    let mut img = Rgb::new(map.width + side, map.height);
    for v in 0..map.height {
        let src = (v * map.width * 3) as usize;
        let dst = (v * img.width * 3) as usize;
        img.data[dst..dst + map.width as usize * 3]
            .copy_from_slice(&left.data[src..src + map.width as usize * 3]);
    }
    if let Some((rows, cols, votes)) = slice {
        let max = votes
            .iter()
            .copied()
            .fold(0.0f32, f32::max)
            .max(f32::MIN_POSITIVE) as f64;
        for v in 0..side {
            for u in 0..side {
                let (gy, gx) = (
                    (v as usize * rows) / side as usize,
                    (u as usize * cols) / side as usize,
                );
                let t = (votes[gy * cols + gx] as f64 / max).sqrt();
                // Black -> red -> yellow -> white.
                let c = [
                    (255.0 * (3.0 * t).min(1.0)) as u8,
                    (255.0 * (3.0 * t - 1.0).clamp(0.0, 1.0)) as u8,
                    (255.0 * (3.0 * t - 2.0).clamp(0.0, 1.0)) as u8,
                ];
                img.put((map.width + u) as i64, v as i64, c);
            }
        }
    }
    img
}

/// The viridis colour map at `t` in [0, 1] (dark blue to yellow), by linear interpolation between
/// nine of its samples: perceptually uniform, and readable in grey and by the colour-blind.
pub fn viridis(t: f64) -> [u8; 3] {
    const C: [[f64; 3]; 9] = [
        [68.0, 1.0, 84.0],
        [71.0, 44.0, 122.0],
        [59.0, 81.0, 139.0],
        [44.0, 113.0, 142.0],
        [33.0, 144.0, 141.0],
        [39.0, 173.0, 129.0],
        [92.0, 200.0, 99.0],
        [170.0, 220.0, 50.0],
        [253.0, 231.0, 37.0],
    ];
    let x = t.clamp(0.0, 1.0) * 8.0;
    let i = (x.floor() as usize).min(7);
    let f = x - i as f64;
    let mix = |k: usize| (C[i][k] + (C[i + 1][k] - C[i][k]) * f).round() as u8;
    [mix(0), mix(1), mix(2)]
}
