//! The Sphere Hough Transform: a Cartesian accumulator of candidate centres (the radius is known).
//! The paper's voting: each point votes for M centres sampled on a sphere of the radius around it.
//! The default: each point votes only a few times, along its local surface normal, behind the
//! surface as the camera sees it; a ball's points then agree on one cell, orders of magnitude fewer
//! votes than the paper's.

use super::region::Point;
use super::FinderConfig;
use crate::base::rng::mix;
use crate::depth::DepthMap;
use crate::robot::Intrinsics;
use nalgebra::Vector3;

/// Votes in a cube of cells around the seed. Only a box of it is stored: the cells that can get
/// votes (within the radius of the voting points), which is most often a fraction of the cube, so
/// the finder neither clears nor scans the rest.
pub struct Accumulator {
    /// The cube's corner and cell size, m, and cells per side.
    origin: Vector3<f64>,
    cell: f64,
    n: usize,
    /// The stored box: its first cell (x, y, z) in the cube, and its size in cells.
    lo: [usize; 3],
    dims: [usize; 3],
    votes: Vec<f32>,
}

/// The winning cell.
#[derive(Clone, Debug, PartialEq)]
pub struct Peak {
    /// Cell index (x, y, z).
    pub cell: [usize; 3],
    /// Its centre, m.
    pub cell_center: Vector3<f64>,
    /// Sub-cell estimate: the vote-weighted centroid of the 3x3x3 neighbourhood, m.
    pub refined: Vector3<f64>,
    /// Votes in the cell (see [`super::Detection::votes`]).
    pub votes: f64,
    /// Whether a distant second peak has almost as many.
    pub ambiguous: bool,
}

impl Accumulator {
    /// An empty accumulator covering centres within `half` of `seed`.
    pub fn new(seed: &Vector3<f64>, half: f64, cell: f64) -> Accumulator {
        let mut acc = Accumulator::unstored(seed, half, cell);
        acc.dims = [acc.n; 3];
        acc.votes = vec![0.0; acc.dims.iter().product()];
        acc
    }

    /// The cube around `seed` with no cell stored yet.
    fn unstored(seed: &Vector3<f64>, half: f64, cell: f64) -> Accumulator {
        let n = ((2.0 * half / cell).ceil() as usize).clamp(1, 400);
        Accumulator {
            origin: seed - Vector3::repeat(n as f64 * cell / 2.0),
            cell,
            n,
            lo: [0; 3],
            dims: [0; 3],
            votes: Vec::new(),
        }
    }

    /// [`Accumulator::new`], storing only the cells within `reach` of some point of `pts` (votes
    /// elsewhere are ignored, as outside the cube). The cells, their centres and the order of ties
    /// are those of the whole cube.
    pub fn around(
        seed: &Vector3<f64>,
        half: f64,
        cell: f64,
        pts: impl Iterator<Item = Vector3<f64>>,
        reach: f64,
    ) -> Accumulator {
        let mut acc = Accumulator::unstored(seed, half, cell);
        let (mut mn, mut mx) = (
            Vector3::repeat(f64::INFINITY),
            Vector3::repeat(f64::NEG_INFINITY),
        );
        for p in pts {
            mn = mn.inf(&p);
            mx = mx.sup(&p);
        }
        if !(mn.iter().all(|v| v.is_finite()) && mx.iter().all(|v| v.is_finite())) {
            return acc;
        }
        let n = acc.n as f64;
        for k in 0..3 {
            let a = ((mn[k] - reach - acc.origin[k]) / cell)
                .floor()
                .clamp(0.0, n);
            let b = ((mx[k] + reach - acc.origin[k]) / cell)
                .floor()
                .clamp(-1.0, n - 1.0)
                + 1.0;
            acc.lo[k] = a as usize;
            acc.dims[k] = (b - a).max(0.0) as usize;
        }
        acc.votes = vec![0.0; acc.dims.iter().product()];
        acc
    }

    /// Adds a vote of weight `w` for centre `c` (ignored outside the cube).
    #[inline]
    pub fn vote(&mut self, c: &Vector3<f64>, w: f32) {
        let q = (c - self.origin) / self.cell;
        if q.x < 0.0 || q.y < 0.0 || q.z < 0.0 {
            return;
        }
        let (x, y, z) = (q.x as usize, q.y as usize, q.z as usize);
        let [d0, d1, d2] = self.dims;
        let (x, y, z) = (
            x.wrapping_sub(self.lo[0]),
            y.wrapping_sub(self.lo[1]),
            z.wrapping_sub(self.lo[2]),
        );
        if x < d0 && y < d1 && z < d2 {
            self.votes[(z * d1 + y) * d0 + x] += w;
        }
    }

    /// The cube cell of a stored index.
    fn cell_of(&self, i: usize) -> [usize; 3] {
        let [d0, d1, _] = self.dims;
        [
            self.lo[0] + i % d0,
            self.lo[1] + (i / d0) % d1,
            self.lo[2] + i / (d0 * d1),
        ]
    }

    /// The votes of a cube cell (0 outside the stored box).
    fn at(&self, c: [usize; 3]) -> f32 {
        let [d0, d1, d2] = self.dims;
        let (x, y, z) = (
            c[0].wrapping_sub(self.lo[0]),
            c[1].wrapping_sub(self.lo[1]),
            c[2].wrapping_sub(self.lo[2]),
        );
        if x < d0 && y < d1 && z < d2 {
            self.votes[(z * d1 + y) * d0 + x]
        } else {
            0.0
        }
    }

    fn center_of(&self, c: [usize; 3]) -> Vector3<f64> {
        self.origin
            + Vector3::new(c[0] as f64 + 0.5, c[1] as f64 + 0.5, c[2] as f64 + 0.5) * self.cell
    }

    /// The most-voted cell (lowest index on ties), refined to sub-cell precision, and whether a cell
    /// farther than `radius` from it has at least `ratio` of its votes.
    pub fn peak(&self, radius: f64, ratio: f64) -> Option<Peak> {
        let (best, &v) = self
            .votes
            .iter()
            .enumerate()
            .max_by(|a, b| a.1.total_cmp(b.1).then(b.0.cmp(&a.0)))?;
        if v <= 0.0 {
            return None;
        }
        let cell = self.cell_of(best);
        let centre = self.center_of(cell);
        let refined = self.refine(cell);
        // A second peak: the best cell farther than the radius (and two cells) from this one.
        let far = (radius.max(2.0 * self.cell)) / self.cell;
        let mut second = 0.0f32;
        for (i, &votes) in self.votes.iter().enumerate() {
            if votes <= second {
                continue;
            }
            let c = self.cell_of(i);
            let d2: f64 = (0..3).map(|k| (c[k] as f64 - cell[k] as f64).powi(2)).sum();
            if d2 > far * far {
                second = votes;
            }
        }
        Some(Peak {
            cell,
            cell_center: centre,
            refined,
            votes: v as f64,
            ambiguous: second as f64 >= ratio * v as f64,
        })
    }

    /// Up to `k` candidate centres, strongest first: cells with at least `min_fraction` of the best
    /// cell's votes, each farther than `separation` from every stronger one (non-maximum
    /// suppression), each refined to sub-cell precision. For the default finder, which lets the fit
    /// decide between them (a distractor ball or a link's rounded end can gather as many votes as the
    /// ball).
    pub fn candidates(&self, k: usize, min_fraction: f64, separation: f64) -> Vec<Peak> {
        let best = self.votes.iter().copied().fold(0.0f32, f32::max);
        if best <= 0.0 {
            return Vec::new();
        }
        let floor = best * min_fraction as f32;
        // Most votes first, lowest index on ties: deterministic. A heap gives them in that order
        // without sorting every cell above the floor (thousands; a few dozen are looked at).
        let mut cells: std::collections::BinaryHeap<Ranked> = self
            .votes
            .iter()
            .enumerate()
            .filter(|(_, &v)| v >= floor)
            .map(|(i, &v)| Ranked(v, i))
            .collect();
        let sep2 = (separation / self.cell).powi(2);
        let mut out: Vec<Peak> = Vec::new();
        while let Some(Ranked(votes, i)) = cells.pop() {
            let cell = self.cell_of(i);
            let far = out.iter().all(|p| {
                (0..3)
                    .map(|a| (p.cell[a] as f64 - cell[a] as f64).powi(2))
                    .sum::<f64>()
                    > sep2
            });
            if far {
                out.push(Peak {
                    cell,
                    cell_center: self.center_of(cell),
                    refined: self.refine(cell),
                    votes: votes as f64,
                    ambiguous: false,
                });
                if out.len() == k {
                    break;
                }
            }
        }
        out
    }

    /// The vote-weighted centroid of the 3x3x3 neighbourhood of `cell`.
    fn refine(&self, cell: [usize; 3]) -> Vector3<f64> {
        let n = self.n;
        let (mut sum, mut w) = (Vector3::zeros(), 0.0);
        for dz in -1i64..=1 {
            for dy in -1i64..=1 {
                for dx in -1i64..=1 {
                    let c = [
                        cell[0] as i64 + dx,
                        cell[1] as i64 + dy,
                        cell[2] as i64 + dz,
                    ];
                    if c.iter().any(|&x| x < 0 || x >= n as i64) {
                        continue;
                    }
                    let c = [c[0] as usize, c[1] as usize, c[2] as usize];
                    let votes = self.at(c) as f64;
                    sum += self.center_of(c) * votes;
                    w += votes;
                }
            }
        }
        if w > 0.0 {
            sum / w
        } else {
            self.center_of(cell)
        }
    }

    /// The x-y slice of votes at the cell's z (rows = y, columns = x).
    pub fn slice_at(&self, cell: &[usize; 3]) -> (usize, usize, Vec<f32>) {
        let n = self.n;
        let mut out = vec![0.0; n * n];
        for y in 0..n {
            for x in 0..n {
                out[y * n + x] = self.at([x, y, cell[2]]);
            }
        }
        (n, n, out)
    }
}

/// A cell's votes and index, ordered by votes and then by the lower index first (a max-heap of
/// these pops the strongest cell, the lowest index on ties).
struct Ranked(f32, usize);

impl PartialEq for Ranked {
    fn eq(&self, other: &Self) -> bool {
        self.cmp(other).is_eq()
    }
}

impl Eq for Ranked {}

impl PartialOrd for Ranked {
    fn partial_cmp(&self, other: &Self) -> Option<std::cmp::Ordering> {
        Some(self.cmp(other))
    }
}

impl Ord for Ranked {
    fn cmp(&self, other: &Self) -> std::cmp::Ordering {
        self.0.total_cmp(&other.0).then(other.1.cmp(&self.1))
    }
}

/// A deterministic unit vector for index `h`: uniform on the sphere.
fn unit_vector(h: u64) -> Vector3<f64> {
    let u1 = (h >> 11) as f64 / (1u64 << 53) as f64;
    let u2 = (mix(h) >> 11) as f64 / (1u64 << 53) as f64;
    let z = 2.0 * u1 - 1.0;
    let phi = std::f64::consts::TAU * u2;
    let rxy = (1.0 - z * z).max(0.0).sqrt();
    Vector3::new(rxy * phi.cos(), rxy * phi.sin(), z)
}

/// Directions the paper's voting draws from: 4096 independent uniform unit vectors, made once.
const DIRECTIONS: usize = 4096;

fn directions() -> &'static [Vector3<f64>] {
    static TABLE: std::sync::OnceLock<Vec<Vector3<f64>>> = std::sync::OnceLock::new();
    TABLE.get_or_init(|| {
        (0..DIRECTIONS as u64)
            .map(|k| unit_vector(mix(k ^ 0x5EED_D1E5)))
            .collect()
    })
}

/// The accumulator for votes at `radius` from the kept points: the cube around the seed the
/// prune radius allows, stored only where those votes can land.
fn accumulator_for(
    pts: &[Point],
    kept: &[usize],
    seed: &Vector3<f64>,
    radius: f64,
    cfg: &FinderConfig,
) -> Accumulator {
    Accumulator::around(
        seed,
        cfg.prune_radius_m + radius,
        cfg.cell_m,
        kept.iter().map(|&i| pts[i].p),
        radius + cfg.cell_m,
    )
}

/// The paper's voting: every kept point votes for `paper_votes_per_point` centres sampled on a
/// sphere of `radius` around it.
pub fn vote_sphere(
    pts: &[Point],
    kept: &[usize],
    seed: &Vector3<f64>,
    radius: f64,
    cfg: &FinderConfig,
) -> Accumulator {
    let mut acc = accumulator_for(pts, kept, seed, radius, cfg);
    // Each point's random centres: a run of the table's independent directions from a random
    // start (one hash per point instead of a hash and a sine and cosine per vote).
    let dirs = directions();
    for &i in kept {
        let p = pts[i].p;
        let start = mix(i as u64) as usize;
        for s in 0..cfg.paper_votes_per_point {
            acc.vote(&(p + dirs[(start + s) % DIRECTIONS] * radius), 1.0);
        }
    }
    acc
}

/// The surface normal at pixel `(u, v)` from the depth of its neighbours two pixels away, pointing
/// away from the camera; the viewing ray where neighbours are missing.
pub fn normal_at(map: &DepthMap, k: &Intrinsics, u: u32, v: u32, p: &Vector3<f64>) -> Vector3<f64> {
    let view = p.normalize();
    let get = |du: i64, dv: i64| -> Option<Vector3<f64>> {
        let (uu, vv) = (u as i64 + du, v as i64 + dv);
        let z = map.get(uu, vv) as f64;
        (z.is_finite() && (z - p.z).abs() < 0.05).then(|| k.ray(uu as f64, vv as f64) * z)
    };
    let (Some(a), Some(b), Some(c), Some(d)) = (get(2, 0), get(-2, 0), get(0, 2), get(0, -2))
    else {
        return view;
    };
    let n = (a - b).cross(&(c - d));
    let len = n.norm();
    if len < 1e-12 {
        return view;
    }
    let n = n / len;
    if n.dot(&view) < 0.0 {
        -n
    } else {
        n
    }
}

/// The default voting: every kept point votes `directed_votes_per_point` times, along its normal
/// (away from the camera) and on a cone of `directed_cone_deg` around it. A vote weighs the surface
/// area the pixel sees (cm^2, shared by its votes): the accumulator then holds how much surface
/// faces each cell, so a plane seen obliquely or close up (many pixels per cm^2) cannot outvote
/// the ball, whose whole visible cap faces its centre.
#[allow(clippy::too_many_arguments)]
pub fn vote_directed(
    pts: &[Point],
    kept: &[usize],
    map: &DepthMap,
    k: &Intrinsics,
    seed: &Vector3<f64>,
    radius: f64,
    stride: u32,
    cfg: &FinderConfig,
) -> Accumulator {
    let mut acc = accumulator_for(pts, kept, seed, radius, cfg);
    let m = cfg.directed_votes_per_point;
    let cone = cfg.directed_cone_deg.to_radians();
    let (cc, sc) = (cone.cos(), cone.sin());
    // The directions on the cone, as (cos, sin) of their angle around the normal.
    let ring: Vec<(f64, f64)> = (0..m.saturating_sub(1))
        .map(|s| {
            let a = std::f64::consts::TAU * s as f64 / (m - 1) as f64;
            (a.cos() * sc, a.sin() * sc)
        })
        .collect();
    // A grid point stands for stride^2 pixels.
    let pix_area = 1e4 * (stride * stride) as f64 / (k.fx * k.fy);
    for &i in kept {
        let pt = &pts[i];
        let n = normal_at(map, k, pt.u, pt.v, &pt.p);
        let cos = (n.dot(&pt.p) / pt.p.norm()).max(0.25);
        let w = (pt.z * pt.z * pix_area / (cos * m as f64)) as f32;
        acc.vote(&(pt.p + n * radius), w);
        if !ring.is_empty() {
            let (e1, e2) = crate::robot::perpendicular_pair(&n);
            let axis = n * (cc * radius);
            let (e1, e2) = (e1 * radius, e2 * radius);
            for &(ca, sa) in &ring {
                acc.vote(&(pt.p + axis + e1 * ca + e2 * sa), w);
            }
        }
    }
    acc
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The stored box changes nothing: the same votes give the same peak, candidates and slice as
    /// the whole cube.
    #[test]
    fn a_box_of_the_cube_answers_as_the_cube() {
        let seed = Vector3::new(0.01, -0.02, 0.8);
        let (half, cell, radius) = (0.29, 0.01, 0.04);
        // Points of two balls and a patch of plane, as surfaces near the seed would give.
        let mut pts = Vec::new();
        for i in 0..400 {
            let d = directions()[i % DIRECTIONS];
            pts.push(Vector3::new(0.05, 0.0, 0.82) + d * radius);
            pts.push(Vector3::new(-0.1, 0.05, 0.75) + d * 0.025);
            pts.push(Vector3::new(
                -0.2 + (i % 20) as f64 * 0.01,
                0.1,
                0.7 + (i / 20) as f64 * 0.005,
            ));
        }
        let mut full = Accumulator::new(&seed, half, cell);
        let mut part = Accumulator::around(&seed, half, cell, pts.iter().copied(), radius + cell);
        assert!(
            part.votes.len() * 4 < full.votes.len(),
            "the box should be smaller"
        );
        for (i, p) in pts.iter().enumerate() {
            for s in 0..20 {
                let c = p + unit_vector(mix(i as u64 * 64 + s as u64)) * radius;
                full.vote(&c, 1.0 + (s % 3) as f32);
                part.vote(&c, 1.0 + (s % 3) as f32);
            }
        }
        assert_eq!(
            full.votes.iter().sum::<f32>(),
            part.votes.iter().sum::<f32>()
        );
        assert_eq!(full.peak(radius, 0.8), part.peak(radius, 0.8));
        let (a, b) = (
            full.candidates(5, 0.25, radius),
            part.candidates(5, 0.25, radius),
        );
        assert_eq!(a.len(), 5);
        assert_eq!(a, b);
        assert_eq!(full.slice_at(&a[0].cell), part.slice_at(&a[0].cell));
        // No points: nothing stored, nothing found.
        let empty = Accumulator::around(&seed, half, cell, std::iter::empty(), radius);
        assert!(empty.candidates(5, 0.25, radius).is_empty());
        assert!(empty.peak(radius, 0.8).is_none());
    }
}
