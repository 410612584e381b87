//! Pruning to a sphere around the seed, and the paper's minimal-surface-area test: keep connected
//! surfaces (image neighbours with continuous depth) of at least a fraction of the ball's expected
//! pixel count.

use crate::depth::DepthMap;
use crate::robot::Intrinsics;
use nalgebra::Vector3;

/// A surviving depth pixel.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Point {
    /// Column.
    pub u: u32,
    /// Row.
    pub v: u32,
    /// z-depth, m.
    pub z: f64,
    /// The 3-D point, camera frame, m.
    pub p: Vector3<f64>,
}

/// The image rows and columns a sphere (camera-frame centre, radius) can cover, clipped to the image
/// (the whole image if the sphere reaches behind the camera).
pub fn sphere_bounds(k: &Intrinsics, c: &Vector3<f64>, r: f64) -> (u32, u32, u32, u32) {
    let (w, h) = (k.width, k.height);
    if c.z - r <= 1e-3 {
        return (0, w, 0, h);
    }
    let ext = |a: f64, f: f64, cc: f64, n: u32| {
        let disc = (a * a + c.z * c.z - r * r).max(0.0).sqrt();
        let den = c.z * c.z - r * r;
        let lo = f * (a * c.z - r * disc) / den + cc;
        let hi = f * (a * c.z + r * disc) / den + cc;
        let lo = (lo - 1.0).floor().clamp(0.0, n as f64) as u32;
        let hi = (hi + 2.0).ceil().clamp(0.0, n as f64) as u32;
        (lo, hi)
    };
    let (u0, u1) = ext(c.x, k.fx, k.cx, w);
    let (v0, v1) = ext(c.y, k.fy, k.cy, h);
    (u0, u1, v0, v1)
}

/// The pixels with data whose 3-D point lies within `radius` of `seed`, on the grid of every
/// `stride`-th row and column.
pub fn prune(
    map: &DepthMap,
    k: &Intrinsics,
    seed: &Vector3<f64>,
    radius: f64,
    stride: u32,
) -> Vec<Point> {
    let (u0, u1, v0, v1) = sphere_bounds(k, seed, radius);
    let s = stride.max(1);
    let (u0, v0) = (u0.div_ceil(s) * s, v0.div_ceil(s) * s);
    let r2 = radius * radius;
    let mut out = Vec::new();
    for v in (v0..v1).step_by(s as usize) {
        let yv = (v as f64 - k.cy) / k.fy;
        for u in (u0..u1).step_by(s as usize) {
            let z = map.data[(v * map.width + u) as usize] as f64;
            if !(z.is_finite() && z > 0.0) {
                continue;
            }
            let p = Vector3::new((u as f64 - k.cx) / k.fx * z, yv * z, z);
            if (p - seed).norm_squared() <= r2 {
                out.push(Point { u, v, z, p });
            }
        }
    }
    out
}

/// The ball's expected pixel count at distance `d`: its silhouette's area, about
/// `pi fx fy r^2 / (d^2 - r^2)`.
pub fn expected_pixels(k: &Intrinsics, r: f64, d: f64) -> f64 {
    let den = (d * d - r * r).max(r * r * 0.01);
    std::f64::consts::PI * k.fx * k.fy * r * r / den
}

/// Indices of the points (on the grid of every `stride`-th row and column, as [`prune`] gives
/// them) in connected regions (grid 4-neighbours whose depths differ by less than `continuity`) of
/// at least `min_size` full-resolution pixels.
pub fn large_regions(pts: &[Point], continuity: f64, min_size: f64, stride: u32) -> Vec<usize> {
    if pts.is_empty() {
        return Vec::new();
    }
    let s = stride.max(1);
    let min_size = min_size / (s * s) as f64;
    let (umin, umax) = pts
        .iter()
        .fold((u32::MAX, 0), |a, p| (a.0.min(p.u / s), a.1.max(p.u / s)));
    let (vmin, vmax) = pts
        .iter()
        .fold((u32::MAX, 0), |a, p| (a.0.min(p.v / s), a.1.max(p.v / s)));
    let (gw, gh) = ((umax - umin + 1) as usize, (vmax - vmin + 1) as usize);
    let mut grid = vec![u32::MAX; gw * gh];
    for (i, p) in pts.iter().enumerate() {
        grid[(p.v / s - vmin) as usize * gw + (p.u / s - umin) as usize] = i as u32;
    }
    // Union-find over grid neighbours.
    let mut parent: Vec<u32> = (0..pts.len() as u32).collect();
    fn find(parent: &mut [u32], mut x: u32) -> u32 {
        while parent[x as usize] != x {
            parent[x as usize] = parent[parent[x as usize] as usize];
            x = parent[x as usize];
        }
        x
    }
    for gy in 0..gh {
        for gx in 0..gw {
            let i = grid[gy * gw + gx];
            if i == u32::MAX {
                continue;
            }
            for (nx, ny) in [(gx + 1, gy), (gx, gy + 1)] {
                if nx >= gw || ny >= gh {
                    continue;
                }
                let j = grid[ny * gw + nx];
                if j == u32::MAX || (pts[i as usize].z - pts[j as usize].z).abs() >= continuity {
                    continue;
                }
                let (a, b) = (find(&mut parent, i), find(&mut parent, j));
                if a != b {
                    parent[a.max(b) as usize] = a.min(b);
                }
            }
        }
    }
    let roots: Vec<u32> = (0..pts.len() as u32)
        .map(|i| find(&mut parent, i))
        .collect();
    let mut size = vec![0usize; pts.len()];
    for &r in &roots {
        size[r as usize] += 1;
    }
    (0..pts.len())
        .filter(|&i| size[roots[i] as usize] as f64 >= min_size)
        .collect()
}
