//! Depth rendering by ray casting: one ray per pixel of the left camera through the scene's parry
//! shapes. Each collider is bounded in the image first (its bounding box projected, or for a
//! capsule the boxes of a chain of spheres covering it) and only the pixels inside test that
//! collider, in the collider's own frame (`cast_local_ray`). Rows are independent and run in
//! parallel; the result does not depend on the thread count.

use super::raycast::{CapsuleCast, CylinderCast, EllipsoidCast};
use super::scene::{from_pvec, to_pvec, ItemKind, Scene};
use crate::robot::{Frame, Intrinsics};
use nalgebra::{Matrix3, Vector3};
use parry3d_f64::query::{Ray, RayCast};
use parry3d_f64::shape::ShapeType;
use rayon::prelude::*;

/// The ideal depth of a frame: z-depth, the cosine between the surface normal and the viewing ray,
/// per pixel (NaN / 0 where nothing is hit within range).
#[derive(Clone, Debug, PartialEq)]
pub struct TrueDepth {
    /// Columns.
    pub width: u32,
    /// Rows.
    pub height: u32,
    /// z-depth, m (NaN = nothing within range).
    pub z: Vec<f32>,
    /// |cos| of the angle between the surface normal and the viewing ray.
    pub cos_incidence: Vec<f32>,
    /// Whether the surface seen is weakly textured (a stereo matcher finds few matches on it).
    pub weak_texture: Vec<bool>,
}

/// A rectangle of pixels `[u0, u1) x [v0, v1)`.
#[derive(Clone, Copy, Debug)]
struct Rect {
    u0: usize,
    u1: usize,
    v0: usize,
    v1: usize,
}

/// The image rectangle covering the camera-frame points `pts` (the part of a bounded volume in
/// front of the near plane), or None.
fn rect_of(pts: &[Vector3<f64>], k: &Intrinsics) -> Option<Rect> {
    if pts.is_empty() {
        return None;
    }
    let near = 1e-3;
    let mut us = (f64::INFINITY, f64::NEG_INFINITY);
    let mut vs = (f64::INFINITY, f64::NEG_INFINITY);
    for q in pts {
        let z = q.z.max(near);
        let (u, v) = (k.fx * q.x / z + k.cx, k.fy * q.y / z + k.cy);
        us = (us.0.min(u), us.1.max(u));
        vs = (vs.0.min(v), vs.1.max(v));
    }
    let clip = |lo: f64, hi: f64, n: u32| -> (usize, usize) {
        let a = (lo - 0.5).floor().max(0.0);
        let b = (hi + 1.5).ceil().min(n as f64);
        if b <= a {
            (0, 0)
        } else {
            (a as usize, b as usize)
        }
    };
    let (u0, u1) = clip(us.0, us.1, k.width);
    let (v0, v1) = clip(vs.0, vs.1, k.height);
    (u1 > u0 && v1 > v0).then_some(Rect { u0, u1, v0, v1 })
}

/// The part in front of the near plane of the box `[mn, mx]` (body frame), as camera-frame points:
/// the corners in front and the points where the box's edges cross the plane.
fn box_points(cam: &Frame, mn: Vector3<f64>, mx: Vector3<f64>) -> Vec<Vector3<f64>> {
    let near = 1e-3;
    let corners: Vec<Vector3<f64>> = (0..8)
        .map(|c| {
            cam.inverse_transform_point(&Vector3::new(
                if c & 1 == 0 { mn.x } else { mx.x },
                if c & 2 == 0 { mn.y } else { mx.y },
                if c & 4 == 0 { mn.z } else { mx.z },
            ))
        })
        .collect();
    let mut pts: Vec<Vector3<f64>> = corners.iter().filter(|q| q.z > near).copied().collect();
    if pts.is_empty() {
        return pts;
    }
    for a in 0..8usize {
        for bit in [1usize, 2, 4] {
            let b = a | bit;
            if b == a {
                continue;
            }
            let (p, q) = (corners[a], corners[b]);
            if (p.z > near) != (q.z > near) {
                let t = (near - p.z) / (q.z - p.z);
                pts.push(p + (q - p) * t);
            }
        }
    }
    pts
}

/// The image rectangle of a sphere (centre in the camera frame): its exact silhouette extent along
/// each image axis (the tangent planes through the camera), or the near-plane box if the sphere
/// reaches behind the camera.
fn sphere_rect(
    c: &Vector3<f64>,
    r: f64,
    k: &Intrinsics,
    cam: &Frame,
    body_c: &Vector3<f64>,
) -> Option<Rect> {
    if c.z - r <= 1e-3 {
        let e = Vector3::repeat(r);
        return rect_of(&box_points(cam, body_c - e, body_c + e), k);
    }
    let ext = |a: f64| {
        let disc = (a * a + c.z * c.z - r * r).max(0.0).sqrt();
        let den = c.z * c.z - r * r;
        ((a * c.z - r * disc) / den, (a * c.z + r * disc) / den)
    };
    let (xl, xh) = ext(c.x);
    let (yl, yh) = ext(c.y);
    rect_of(&[Vector3::new(xl, yl, 1.0), Vector3::new(xh, yh, 1.0)], k)
}

/// Where a collider can appear in the image.
enum Cover {
    /// The union of rectangles.
    Rects(Vec<Rect>),
    /// A convex polygon (image coordinates) and the rows it spans.
    Hull(Vec<(f64, f64)>, usize, usize),
}

/// The convex hull of points (Andrew's monotone chain), counter-clockwise.
fn convex_hull(mut p: Vec<(f64, f64)>) -> Vec<(f64, f64)> {
    p.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.total_cmp(&b.1)));
    p.dedup();
    if p.len() < 3 {
        return p;
    }
    let cross = |o: (f64, f64), a: (f64, f64), b: (f64, f64)| {
        (a.0 - o.0) * (b.1 - o.1) - (a.1 - o.1) * (b.0 - o.0)
    };
    let chain = |pts: &mut dyn Iterator<Item = (f64, f64)>| {
        let mut c: Vec<(f64, f64)> = Vec::new();
        for q in pts {
            while c.len() >= 2 && cross(c[c.len() - 2], c[c.len() - 1], q) <= 0.0 {
                c.pop();
            }
            c.push(q);
        }
        c.pop();
        c
    };
    let mut hull = chain(&mut p.iter().copied());
    hull.extend(chain(&mut p.iter().rev().copied()));
    hull
}

/// A capsule's cover: it is the convex hull of its two end spheres, and perspective keeps convex
/// sets convex in front of the camera, so the convex hull of the spheres' silhouette boxes bounds it.
fn capsule_cover(
    a: Vector3<f64>,
    b: Vector3<f64>,
    r: f64,
    cam: &Frame,
    k: &Intrinsics,
) -> Option<Cover> {
    let (ca, cb) = (
        cam.inverse_transform_point(&a),
        cam.inverse_transform_point(&b),
    );
    if ca.z - r <= 1e-3 || cb.z - r <= 1e-3 {
        return None;
    }
    let ra = sphere_rect(&ca, r, k, cam, &a)?;
    let rb = sphere_rect(&cb, r, k, cam, &b);
    let mut pts = Vec::with_capacity(8);
    for rc in std::iter::once(ra).chain(rb) {
        for (u, v) in [
            (rc.u0, rc.v0),
            (rc.u1, rc.v0),
            (rc.u0, rc.v1),
            (rc.u1, rc.v1),
        ] {
            pts.push((u as f64, v as f64));
        }
    }
    let v0 = pts.iter().map(|p| p.1).fold(f64::INFINITY, f64::min) as usize;
    let v1 = pts.iter().map(|p| p.1).fold(0.0, f64::max) as usize;
    Some(Cover::Hull(convex_hull(pts), v0, v1.min(k.height as usize)))
}

/// Image regions that together cover a collider.
fn cover(co: &rapier3d_f64::geometry::Collider, cam: &Frame, k: &Intrinsics) -> Cover {
    // A capsule by the hull of its end spheres; a cylinder by its enclosing capsule's.
    let segment = match (co.shape().as_capsule(), co.shape().as_cylinder()) {
        (Some(c), _) => Some((c.segment.a, c.segment.b, c.radius)),
        (_, Some(c)) => {
            let h = parry3d_f64::math::Vector::new(0.0, c.half_height, 0.0);
            Some((-h, h, c.radius))
        }
        _ => None,
    };
    if let Some((a, b, r)) = segment {
        let p = co.position();
        let (a, b) = (from_pvec(p * a), from_pvec(p * b));
        if let Some(h) = capsule_cover(a, b, r, cam, k) {
            return h;
        }
    }
    Cover::Rects(cover_rects(co, cam, k))
}

fn cover_rects(co: &rapier3d_f64::geometry::Collider, cam: &Frame, k: &Intrinsics) -> Vec<Rect> {
    let full = Rect {
        u0: 0,
        u1: k.width as usize,
        v0: 0,
        v1: k.height as usize,
    };
    let aabb = co.compute_aabb();
    let (mn, mx) = (aabb.mins, aabb.maxs);
    if !(mn.is_finite() && mx.is_finite()) || (mx - mn).length() > 1e4 {
        return vec![full];
    }
    let p = co.position();
    let to_cam = |v: parry3d_f64::math::Vector| {
        let b = from_pvec(v);
        (cam.inverse_transform_point(&b), b)
    };
    if let Some(c) = co.shape().as_capsule() {
        // (Used when an end sphere reaches behind the camera; otherwise see `capsule_cover`.)
        // Spheres centred on the axis every s <= r, of radius sqrt(r^2 + (s/2)^2), cover the capsule.
        let (a, b) = (p * c.segment.a, p * c.segment.b);
        let (a, b) = (from_pvec(a), from_pvec(b));
        let r = c.radius;
        let n = (((b - a).norm() / r).ceil() as usize).max(1);
        let s = (b - a).norm() / n as f64;
        let rs = (r * r + s * s / 4.0).sqrt();
        let mut rects = Vec::with_capacity(n + 1);
        for i in 0..=n {
            let centre = a + (b - a) * (i as f64 / n as f64);
            let cc = cam.inverse_transform_point(&centre);
            if let Some(rc) = sphere_rect(&cc, rs, k, cam, &centre) {
                rects.push(rc);
            }
        }
        return rects;
    }
    if let Some(ball) = co.shape().as_ball() {
        let (cc, cb) = to_cam(p.translation);
        return sphere_rect(&cc, ball.radius, k, cam, &cb)
            .into_iter()
            .collect();
    }
    let mn = from_pvec(mn);
    let mx = from_pvec(mx);
    rect_of(&box_points(cam, mn, mx), k).into_iter().collect()
}

/// Column intervals of a cover on row `v` (pixel centres at integer coordinates).
fn cover_intervals(cover: &Cover, v: usize, w: usize, out: &mut Vec<(usize, usize)>) {
    match cover {
        Cover::Rects(r) => row_intervals(r, v, out),
        Cover::Hull(poly, v0, v1) => {
            out.clear();
            if v < *v0 || v > *v1 || poly.is_empty() {
                return;
            }
            let y = v as f64;
            let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
            let n = poly.len();
            for i in 0..n {
                let (p, q) = (poly[i], poly[(i + 1) % n]);
                if (p.1 <= y && y <= q.1) || (q.1 <= y && y <= p.1) {
                    let x = if (q.1 - p.1).abs() < 1e-12 {
                        lo = lo.min(p.0.min(q.0));
                        hi = hi.max(p.0.max(q.0));
                        continue;
                    } else {
                        p.0 + (y - p.1) * (q.0 - p.0) / (q.1 - p.1)
                    };
                    lo = lo.min(x);
                    hi = hi.max(x);
                }
            }
            if hi >= lo {
                let a = (lo - 1.0).max(0.0) as usize;
                let b = ((hi + 2.0).max(0.0) as usize).min(w);
                if b > a {
                    out.push((a, b));
                }
            }
        }
    }
}

/// Merged column intervals of the rectangles that cross row `v`.
fn row_intervals(rects: &[Rect], v: usize, out: &mut Vec<(usize, usize)>) {
    out.clear();
    out.extend(
        rects
            .iter()
            .filter(|r| r.v0 <= v && v < r.v1)
            .map(|r| (r.u0, r.u1)),
    );
    if out.len() < 2 {
        return;
    }
    out.sort_unstable();
    let mut merged = 0;
    for i in 1..out.len() {
        if out[i].0 <= out[merged].1 {
            out[merged].1 = out[merged].1.max(out[i].1);
        } else {
            merged += 1;
            out[merged] = out[i];
        }
    }
    out.truncate(merged + 1);
}

/// How a collider's normal follows from a hit point.
enum NormalRule {
    /// A plane: one normal everywhere.
    Constant(Vector3<f64>),
    /// A ball centred at the origin: the normalised point.
    Ball,
    /// A capsule: away from the closest point of its segment (`a`, `b - a`, `1 / |b - a|^2`).
    Capsule(Vector3<f64>, Vector3<f64>, f64),
    /// A cylinder along local y (half height, radius): a cap's normal or the radial one, whichever
    /// surface the point lies nearer.
    Cylinder(f64, f64),
    /// An ellipsoid about the origin (the inverse squared semi-axes): the gradient of its
    /// quadric.
    Ellipsoid(Vector3<f64>),
    /// Anything else: ask parry.
    Parry,
}

/// One collider's rays along a row: direction `base + u * step` (collider frame) from `origin`.
struct Span {
    origin: parry3d_f64::math::Vector,
    base: Vector3<f64>,
    step: Vector3<f64>,
    index: usize,
    /// The nearest z-depth the shape can have (0 when unknown).
    zmin: f64,
    /// An unbounded shape (a floor): cast last, and only where the current hit lies inside it.
    unbounded: bool,
}

impl Span {
    /// Casts along the spans with `hit` (the time of impact of a direction from `origin`, for a
    /// convex shape). The pixels of a row that hit a convex shape form one interval, so after a hit
    /// followed by a miss the rest of the row is skipped; misses are judged without a depth limit
    /// (a hit behind the current best still counts as the shape being there).
    #[inline]
    fn cast_convex(
        &self,
        spans: &[(usize, usize)],
        best: &mut [f64],
        who: &mut [usize],
        hit: impl Fn(&Vector3<f64>) -> Option<f64>,
    ) {
        let mut seen = false;
        for &(u0, u1) in spans {
            for u in u0..u1 {
                if best[u] <= self.zmin {
                    continue;
                }
                match hit(&(self.base + self.step * u as f64)) {
                    Some(toi) => {
                        seen = true;
                        if toi < best[u] {
                            best[u] = toi;
                            who[u] = self.index;
                        }
                    }
                    None if seen => return,
                    None => {}
                }
            }
        }
    }

    /// A half-space `n . x <= 0` (parry's `HalfSpace`, normal `n`), cast last: its ray equation
    /// `t = -(n . o) / (n . d)` (as parry's) is linear in the pixel along a row, so the row costs one
    /// division per pixel. Pixels that hit something outside it keep that hit (see `unbounded`).
    fn cast_halfspace(
        &self,
        hs: &parry3d_f64::shape::HalfSpace,
        spans: &[(usize, usize)],
        best: &mut [f64],
        who: &mut [usize],
    ) {
        let n = from_pvec(hs.normal);
        let o = from_pvec(self.origin);
        let no = n.dot(&o);
        let (nb, ns) = (n.dot(&self.base), n.dot(&self.step));
        let inside = no < 0.0; // the camera is inside the solid (n . o < 0): everything is at 0
        for &(u0, u1) in spans {
            for u in u0..u1 {
                if who[u] != usize::MAX {
                    // Keep an earlier hit unless it lies inside the half-space (below the floor).
                    let d = self.base + self.step * u as f64;
                    if n.dot(&(o + d * best[u])) <= 0.0 {
                        let t = -no / (nb + ns * u as f64);
                        if t >= 0.0 && t < best[u] {
                            best[u] = t;
                            who[u] = self.index;
                        }
                    }
                    continue;
                }
                let t = if inside {
                    0.0
                } else {
                    -no / (nb + ns * u as f64)
                };
                if t >= 0.0 && t < best[u] {
                    best[u] = t;
                    who[u] = self.index;
                }
            }
        }
    }

    fn cast_dyn(
        &self,
        shape: &dyn parry3d_f64::shape::Shape,
        spans: &[(usize, usize)],
        best: &mut [f64],
        who: &mut [usize],
    ) {
        for &(u0, u1) in spans {
            for u in u0..u1 {
                if best[u] <= self.zmin {
                    continue;
                }
                let d = self.base + self.step * u as f64;
                let ray = Ray::new(self.origin, to_pvec(&d));
                // An unbounded shape (a floor) cannot be in front of a hit lying outside it.
                if self.unbounded
                    && who[u] != usize::MAX
                    && !shape.contains_local_point(ray.point_at(best[u]))
                {
                    continue;
                }
                if let Some(toi) = shape.cast_local_ray(&ray, best[u], true) {
                    if toi < best[u] {
                        best[u] = toi;
                        who[u] = self.index;
                    }
                }
            }
        }
    }
}

/// Renders the scene from the left camera at `cam` (optical frame in the body frame). Nothing
/// beyond `max_range` metres of z-depth is returned.
pub fn render(scene: &Scene, cam: &Frame, k: &Intrinsics, max_range: f64) -> TrueDepth {
    let mut out = TrueDepth {
        width: k.width,
        height: k.height,
        z: Vec::new(),
        cos_incidence: Vec::new(),
        weak_texture: Vec::new(),
    };
    render_into(scene, cam, k, max_range, &mut out);
    out
}

/// A camera's view of the scene, prepared once per frame: where each collider can appear in the
/// image, the order to cast in, each collider's rays in its own frame and how its surface normal
/// follows from a hit. Rows are then cast independently ([`View::cast_row`]).
pub(crate) struct View<'s> {
    k: Intrinsics,
    colliders: Vec<&'s rapier3d_f64::geometry::Collider>,
    /// Each collider's kind (for textures).
    pub(crate) kinds: Vec<ItemKind>,
    weak: Vec<bool>,
    covers: Vec<Cover>,
    zmin: Vec<f64>,
    normals: Vec<NormalRule>,
    order: Vec<usize>,
    /// Per collider: `M = R_co^T R_cam` and the camera's origin in the collider frame.
    local: Vec<(Matrix3<f64>, Vector3<f64>)>,
    /// Constant normals seen in the camera frame.
    cam_normals: Vec<Vector3<f64>>,
    /// Per collider: its rotation into the body frame.
    rot: Vec<Matrix3<f64>>,
    /// Per collider: a closed-form cast from the camera's origin, where there is one.
    fast: Vec<FastCast>,
    /// Per collider: a ball's or a capsule's radius (NaN for other shapes), read once here rather
    /// than through the shape's type at every pixel.
    radius: Vec<f64>,
}

/// A single ray's cast against one collider from the camera's origin.
enum FastCast {
    Capsule(CapsuleCast),
    Cylinder(CylinderCast),
    Ellipsoid(EllipsoidCast),
    /// Anything else: parry's `cast_local_ray`.
    Parry,
}

impl<'s> View<'s> {
    pub(crate) fn new(scene: &'s Scene, cam: &Frame, k: &Intrinsics) -> View<'s> {
        let mut colliders = Vec::new();
        let mut kinds = Vec::new();
        let mut weak = Vec::new();
        let mut ellipsoids = Vec::new();
        for (c, kind, e) in scene.colliders() {
            colliders.push(c);
            kinds.push(kind);
            weak.push(scene.weak_texture(kind));
            ellipsoids.push(e);
        }
        let covers: Vec<Cover> = colliders.iter().map(|co| cover(co, cam, k)).collect();
        // Cast order: bounded shapes nearest first, each skipping pixels that already hold a hit
        // nearer than anything of it can be; half-spaces (floors) last and only where nothing was
        // hit: the side of a floor the camera is on is convex, so a floor never hides an object
        // standing on it.
        let zmin: Vec<f64> = colliders
            .iter()
            .map(|co| {
                let a = co.compute_aabb();
                if !(a.mins.is_finite() && a.maxs.is_finite()) || (a.maxs - a.mins).length() > 1e4 {
                    return f64::INFINITY; // unbounded: cast last, see `Span::unbounded`
                }
                // The nearest z-depth over the box's corners bounds the shape's from below.
                (0..8)
                    .map(|c| {
                        cam.inverse_transform_point(&Vector3::new(
                            if c & 1 == 0 { a.mins.x } else { a.maxs.x },
                            if c & 2 == 0 { a.mins.y } else { a.maxs.y },
                            if c & 4 == 0 { a.mins.z } else { a.maxs.z },
                        ))
                        .z
                    })
                    .fold(f64::INFINITY, f64::min)
                    .max(0.0)
            })
            .collect();
        // How each collider's surface normal follows from a hit point (collider frame).
        let normals: Vec<NormalRule> = colliders
            .iter()
            .zip(&ellipsoids)
            .map(|(co, e)| {
                let sh = co.shape();
                if let Some(e) = e {
                    NormalRule::Ellipsoid(e.map(|a| 1.0 / (a * a)))
                } else if let Some(hs) = sh.as_halfspace() {
                    NormalRule::Constant(from_pvec(hs.normal))
                } else if sh.as_ball().is_some() {
                    NormalRule::Ball
                } else if let Some(c) = sh.as_capsule() {
                    let a = from_pvec(c.segment.a);
                    let b = from_pvec(c.segment.b);
                    let ab = b - a;
                    NormalRule::Capsule(a, ab, 1.0 / ab.norm_squared().max(1e-300))
                } else if let Some(c) = sh.as_cylinder() {
                    NormalRule::Cylinder(c.half_height, c.radius)
                } else {
                    NormalRule::Parry
                }
            })
            .collect();
        let mut order: Vec<usize> = (0..colliders.len()).collect();
        order.sort_by(|&a, &b| zmin[a].total_cmp(&zmin[b]).then(a.cmp(&b)));
        // Per collider: the camera's rays in the collider's own frame. A pixel's ray direction in
        // the camera frame is (x', y', 1); in the collider frame it is M (x', y', 1) with
        // M = R_co^T R_cam, from the origin R_co^T (c - t_co): a per-row base plus x' times M's
        // first column.
        let mut rot = Vec::with_capacity(colliders.len());
        let local: Vec<(Matrix3<f64>, Vector3<f64>)> = colliders
            .iter()
            .map(|co| {
                let p = co.position();
                let r = nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
                    p.rotation.w,
                    p.rotation.x,
                    p.rotation.y,
                    p.rotation.z,
                ))
                .to_rotation_matrix()
                .into_inner();
                rot.push(r);
                let t = from_pvec(p.translation);
                (r.transpose() * cam.rot, r.transpose() * (cam.pos - t))
            })
            .collect();
        // Constant normals seen in the camera frame: n_cam = M^T n_local.
        let cam_normals: Vec<Vector3<f64>> = normals
            .iter()
            .zip(&local)
            .map(|(r, (m, _))| match r {
                NormalRule::Constant(n) => m.transpose() * n,
                _ => Vector3::zeros(),
            })
            .collect();
        let fast = colliders
            .iter()
            .zip(&local)
            .zip(&ellipsoids)
            .map(|((co, (_, o)), e)| {
                let sh = co.shape();
                if let Some(e) = e {
                    FastCast::Ellipsoid(EllipsoidCast::new(*o, *e))
                } else if let Some(c) = sh.as_capsule() {
                    FastCast::Capsule(CapsuleCast::new(
                        *o,
                        from_pvec(c.segment.a),
                        from_pvec(c.segment.b),
                        c.radius,
                    ))
                } else if let Some(c) = sh.as_cylinder() {
                    FastCast::Cylinder(CylinderCast::new(*o, c.half_height, c.radius))
                } else {
                    FastCast::Parry
                }
            })
            .collect();
        let radius = colliders
            .iter()
            .map(|co| {
                let sh = co.shape();
                sh.as_ball()
                    .map(|b| b.radius)
                    .or_else(|| sh.as_capsule().map(|c| c.radius))
                    .unwrap_or(f64::NAN)
            })
            .collect();
        View {
            fast,
            radius,
            k: *k,
            colliders,
            kinds,
            weak,
            covers,
            zmin,
            normals,
            order,
            local,
            cam_normals,
            rot,
        }
    }

    /// The nearest hit of every pixel of row `v`: `best[u]` its z-depth (`max_range` where none),
    /// `who[u]` the collider (`usize::MAX` where none).
    pub(crate) fn cast_row(
        &self,
        v: usize,
        max_range: f64,
        best: &mut [f64],
        who: &mut [usize],
        spans: &mut Vec<(usize, usize)>,
    ) {
        let k = &self.k;
        let w = k.width as usize;
        best.fill(max_range);
        who.fill(usize::MAX);
        let yv = (v as f64 - k.cy) / k.fy;
        for &index in &self.order {
            let c = &self.covers[index];
            cover_intervals(c, v, w, spans);
            if spans.is_empty() {
                continue;
            }
            let shape = self.colliders[index].shape();
            let (m, o) = &self.local[index];
            let base = m * Vector3::new(0.0, yv, 1.0);
            let col0 = m.column(0).into_owned() / k.fx;
            let unbounded = self.zmin[index].is_infinite();
            let span = Span {
                origin: to_pvec(o),
                base: base - col0 * k.cx,
                step: col0,
                index,
                zmin: if unbounded { 0.0 } else { self.zmin[index] },
                unbounded,
            };
            // The common shapes by their concrete type (the cast inlines into the loop); others
            // through the trait object.
            if let FastCast::Ellipsoid(cast) = &self.fast[index] {
                span.cast_convex(spans, best, who, |d| cast.cast(d));
                continue;
            }
            match shape.shape_type() {
                ShapeType::HalfSpace => {
                    span.cast_halfspace(shape.as_halfspace().expect("half-space"), spans, best, who)
                }
                ShapeType::Capsule => {
                    let c = shape.as_capsule().expect("capsule");
                    let cast = CapsuleCast::new(
                        *o,
                        from_pvec(c.segment.a),
                        from_pvec(c.segment.b),
                        c.radius,
                    );
                    span.cast_convex(spans, best, who, |d| cast.cast(d))
                }
                ShapeType::Cylinder => {
                    let c = shape.as_cylinder().expect("cylinder");
                    let cast = CylinderCast::new(*o, c.half_height, c.radius);
                    span.cast_convex(spans, best, who, |d| cast.cast(d))
                }
                ShapeType::Ball => {
                    let ball = shape.as_ball().expect("ball");
                    span.cast_convex(spans, best, who, |d| {
                        ball.cast_local_ray(&Ray::new(span.origin, to_pvec(d)), f64::MAX, true)
                    })
                }
                ShapeType::Cuboid => {
                    let cuboid = shape.as_cuboid().expect("cuboid");
                    span.cast_convex(spans, best, who, |d| {
                        cuboid.cast_local_ray(&Ray::new(span.origin, to_pvec(d)), f64::MAX, true)
                    })
                }
                _ => span.cast_dyn(shape, spans, best, who),
            }
        }
    }

    /// The surface normal of collider `i` where the ray of camera direction `dc = (x', y', 1)`
    /// hits it at z-depth `t`, in the collider frame (None where it is not finite).
    fn normal(&self, i: usize, dc: &Vector3<f64>, t: f64) -> Option<Vector3<f64>> {
        let (m, o) = &self.local[i];
        let d = m * dc;
        self.normal_at(i, &d, &(o + d * t), t)
    }

    /// [`View::normal`] from the ray's direction `d` in the collider frame and the point `p` it
    /// hits there (`o + d t`), for a caller that has them already.
    #[inline(always)]
    fn normal_at(
        &self,
        i: usize,
        d: &Vector3<f64>,
        p: &Vector3<f64>,
        t: f64,
    ) -> Option<Vector3<f64>> {
        let n = match &self.normals[i] {
            NormalRule::Constant(n) => Some(*n),
            NormalRule::Ball => Some(p.normalize()),
            NormalRule::Ellipsoid(inv2) => Some(p.component_mul(inv2).normalize()),
            NormalRule::Capsule(a, ab, inv) => {
                let s = ((p - a).dot(ab) * inv).clamp(0.0, 1.0);
                Some((p - (a + ab * s)).normalize())
            }
            NormalRule::Cylinder(hh, r) => {
                let radial = (p.x * p.x + p.z * p.z).sqrt();
                Some(if (p.y.abs() - hh).abs() < (radial - r).abs() {
                    Vector3::new(0.0, p.y.signum(), 0.0)
                } else {
                    Vector3::new(p.x, 0.0, p.z) / radial
                })
            }
            NormalRule::Parry => {
                let o = &self.local[i].1;
                let ray = Ray::new(to_pvec(o), to_pvec(d));
                self.colliders[i]
                    .shape()
                    .cast_local_ray_and_get_normal(&ray, t * (1.0 + 1e-9) + 1e-12, true)
                    .map(|hit| from_pvec(hit.normal))
            }
        };
        n.filter(|n| n.iter().all(|v| v.is_finite()))
    }

    /// |cos| of the angle between the surface normal and the ray at pixel `(u, v)`'s hit of
    /// collider `i` at z-depth `t` (0 where the normal is unknown).
    fn cos_incidence(&self, i: usize, u: usize, yv: f64, t: f64) -> f32 {
        let k = &self.k;
        let dc = Vector3::new((u as f64 - k.cx) / k.fx, yv, 1.0);
        if let NormalRule::Constant(_) = &self.normals[i] {
            return (self.cam_normals[i].dot(&dc) / dc.norm()).abs() as f32;
        }
        let d = self.local[i].0 * dc;
        match self.normal(i, &dc, t) {
            Some(n) => (n.dot(&d) / d.norm()).abs() as f32,
            None => 0.0,
        }
    }

    /// What a ray of camera direction `dc` sees at collider `i`, z-depth `t`: the point in the
    /// collider's frame (where its texture lives) and the surface normal in the body frame (zero
    /// where unknown).
    pub(crate) fn surface(
        &self,
        i: usize,
        dc: &Vector3<f64>,
        t: f64,
    ) -> (Vector3<f64>, Vector3<f64>) {
        let (m, o) = &self.local[i];
        let d = m * dc;
        let p = o + d * t;
        // A ball's and a capsule's normal from the point on the surface over the radius (no
        // square root: the point is on the surface to rounding); others by their rule.
        // (The rules Ball and Capsule are given to balls and capsules only.)
        let n = match &self.normals[i] {
            NormalRule::Ball => Some(p / self.radius[i]),
            NormalRule::Capsule(a, ab, inv) => {
                let s = ((p - a).dot(ab) * inv).clamp(0.0, 1.0);
                Some((p - (a + ab * s)) / self.radius[i])
            }
            _ => self.normal_at(i, &d, &p, t),
        };
        let n = n.map(|n| self.rot[i] * n).unwrap_or_else(Vector3::zeros);
        (p, n)
    }

    /// Each collider's cover intervals on row `v`, in cast order: what [`View::candidates_at`]
    /// reads for every pixel of the row.
    pub(crate) fn row_covers(&self, v: usize, out: &mut Vec<(usize, Vec<(usize, usize)>)>) {
        let w = self.k.width as usize;
        out.resize_with(self.order.len(), || (0, Vec::new()));
        for (slot, &index) in out.iter_mut().zip(&self.order) {
            slot.0 = index;
            cover_intervals(&self.covers[index], v, w, &mut slot.1);
        }
    }

    /// The colliders whose cover holds column `u` of the row whose [`View::row_covers`] are
    /// `row`, in cast order (the only ones a sub-pixel ray of that pixel can hit).
    pub(crate) fn candidates_at(
        row: &[(usize, Vec<(usize, usize)>)],
        u: usize,
        out: &mut Vec<usize>,
    ) {
        out.clear();
        for (index, spans) in row {
            if spans.iter().any(|&(a, b)| a <= u && u < b) {
                out.push(*index);
            }
        }
    }

    /// The nearest hit among `candidates` of the single ray of camera direction `dc`, within
    /// `max_range` of z-depth.
    pub(crate) fn cast_ray(
        &self,
        dc: &Vector3<f64>,
        candidates: &[usize],
        max_range: f64,
    ) -> Option<(f64, usize)> {
        let mut best: Option<(f64, usize)> = None;
        for &index in candidates {
            let (m, o) = &self.local[index];
            let d = m * dc;
            let limit = best.map_or(max_range, |b| b.0);
            let hit = match &self.fast[index] {
                FastCast::Capsule(c) => c.cast(&d),
                FastCast::Cylinder(c) => c.cast(&d),
                FastCast::Ellipsoid(c) => c.cast(&d),
                FastCast::Parry => self.colliders[index].shape().cast_local_ray(
                    &Ray::new(to_pvec(o), to_pvec(&d)),
                    limit,
                    true,
                ),
            };
            if let Some(t) = hit {
                if t < limit {
                    best = Some((t, index));
                }
            }
        }
        best
    }

    /// Whether collider `i`'s surface is weakly textured.
    pub(crate) fn weak(&self, i: usize) -> bool {
        self.weak[i]
    }
}

/// [`render`] into an existing buffer (reused from frame to frame).
pub fn render_into(
    scene: &Scene,
    cam: &Frame,
    k: &Intrinsics,
    max_range: f64,
    out: &mut TrueDepth,
) {
    let (w, h) = (k.width as usize, k.height as usize);
    let view = View::new(scene, cam, k);
    out.width = k.width;
    out.height = k.height;
    out.z.resize(w * h, f32::NAN);
    out.cos_incidence.resize(w * h, 0.0);
    out.weak_texture.resize(w * h, false);
    out.z
        .par_chunks_mut(w)
        .zip(out.cos_incidence.par_chunks_mut(w))
        .zip(out.weak_texture.par_chunks_mut(w))
        .enumerate()
        .for_each(|(v, ((zrow, crow), wrow))| {
            zrow.fill(f32::NAN);
            crow.fill(0.0);
            wrow.fill(false);
            let mut best = vec![max_range; w];
            let mut who = vec![usize::MAX; w];
            let mut spans = Vec::new();
            view.cast_row(v, max_range, &mut best, &mut who, &mut spans);
            let yv = (v as f64 - k.cy) / k.fy;
            // The surface normal of the winning hit only, by a rule resolved per collider.
            for u in 0..w {
                let i = who[u];
                if i == usize::MAX {
                    continue;
                }
                wrow[u] = view.weak[i];
                let t = best[u];
                zrow[u] = t as f32;
                crow[u] = view.cos_incidence(i, u, yv, t);
            }
        });
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn convex_hull_of_two_boxes() {
        let pts = vec![
            (0.0, 0.0),
            (2.0, 0.0),
            (0.0, 2.0),
            (2.0, 2.0),
            (5.0, 4.0),
            (7.0, 4.0),
            (5.0, 6.0),
            (7.0, 6.0),
            (3.0, 3.0), // inside
        ];
        let h = convex_hull(pts);
        assert_eq!(h.len(), 6, "{h:?}");
        for corner in [
            (0.0, 0.0),
            (2.0, 0.0),
            (7.0, 4.0),
            (7.0, 6.0),
            (5.0, 6.0),
            (0.0, 2.0),
        ] {
            assert!(h.contains(&corner), "{corner:?} missing from {h:?}");
        }
        // Row intervals follow the hull: at y = 1 it spans [0, 3] (the edge from (2, 0) to (7, 4)
        // is at x = 3.25 there), padded by a pixel each side.
        let mut out = Vec::new();
        cover_intervals(&Cover::Hull(h, 0, 6), 1, 100, &mut out);
        assert_eq!(out, vec![(0, 5)]);
    }
}
