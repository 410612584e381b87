//! Closed-form ray casts for the two shapes the renderer meets most often besides balls and
//! planes: a capsule (every link, the fixture's handle) and a cylinder (the hand guard).
//!
//! parry casts a cylinder by GJK (about 0.6 us a ray here) and a capsule through a general routine
//! that normalises the ray; a frame casts tens of thousands of such rays from one origin, so these
//! casts take the origin once ([`CapsuleCast::new`], [`CylinderCast::new`]) and then cost a few dot
//! products and a square root per ray. They answer exactly what parry's
//! `cast_local_ray(ray, f64::MAX, true)` answers (solid shapes: a ray starting inside hits at 0),
//! and `tests` check them against parry on random rays.
//!
//! Times of impact are in units of the (unnormalised) direction `d`, as parry's are.

use nalgebra::Vector3;

/// Rays from one origin against a solid capsule: the points within `radius` of segment `a`-`b`.
#[derive(Clone, Copy, Debug)]
pub struct CapsuleCast {
    ba: Vector3<f64>,
    oa: Vector3<f64>,
    ob: Vector3<f64>,
    baba: f64,
    baoa: f64,
    /// |ba|^2 (|oa|^2 - r^2) - (ba . oa)^2: the cylinder quadratic's constant term.
    c_side: f64,
    c_a: f64,
    c_b: f64,
    inside: bool,
}

impl CapsuleCast {
    /// Casts from `origin` against the capsule of segment `a`-`b` and `radius`.
    pub fn new(origin: Vector3<f64>, a: Vector3<f64>, b: Vector3<f64>, radius: f64) -> CapsuleCast {
        let ba = b - a;
        let oa = origin - a;
        let ob = origin - b;
        let baba = ba.norm_squared();
        let baoa = ba.dot(&oa);
        let r2 = radius * radius;
        // Distance from the origin to the segment decides whether it starts inside.
        let s = if baba > 0.0 {
            (baoa / baba).clamp(0.0, 1.0)
        } else {
            0.0
        };
        let inside = (oa - ba * s).norm_squared() <= r2;
        CapsuleCast {
            ba,
            oa,
            ob,
            baba,
            baoa,
            c_side: baba * (oa.norm_squared() - r2) - baoa * baoa,
            c_a: oa.norm_squared() - r2,
            c_b: ob.norm_squared() - r2,
            inside,
        }
    }

    /// The time of impact of the ray `origin + t d`, `t >= 0`, or None.
    ///
    /// ```
    /// use handeye::sim::raycast::CapsuleCast;
    /// use nalgebra::Vector3;
    /// // A capsule along x from -1 to 1, radius 0.5; a ray down from z = 2 meets its top at z = 0.5.
    /// let c = CapsuleCast::new(Vector3::new(0.3, 0.0, 2.0), Vector3::new(-1.0, 0.0, 0.0),
    ///                          Vector3::new(1.0, 0.0, 0.0), 0.5);
    /// let t = c.cast(&Vector3::new(0.0, 0.0, -2.0)).unwrap();
    /// assert!((t - 0.75).abs() < 1e-15); // 1.5 m at 2 m per unit of t
    /// // Past the end cap (x = 1.5 + 0.1) it misses.
    /// let c = CapsuleCast::new(Vector3::new(1.6, 0.0, 2.0), Vector3::new(-1.0, 0.0, 0.0),
    ///                          Vector3::new(1.0, 0.0, 0.0), 0.5);
    /// assert!(c.cast(&Vector3::new(0.0, 0.0, -1.0)).is_none());
    /// ```
    #[inline]
    pub fn cast(&self, d: &Vector3<f64>) -> Option<f64> {
        if self.inside {
            return Some(0.0);
        }
        let dd = d.norm_squared();
        let bard = self.ba.dot(d);
        let a = self.baba * dd - bard * bard;
        let b = self.baba * self.oa.dot(d) - self.baoa * bard;
        // The infinite cylinder around the axis contains the capsule: missing it misses everything.
        // (A ray along the axis, a = 0, can only meet the end spheres.)
        let y = if a > 1e-12 * self.baba * dd {
            let h = b * b - a * self.c_side;
            if h < 0.0 {
                return None;
            }
            let t = (-b - h.sqrt()) / a;
            let y = self.baoa + t * bard;
            if y > 0.0 && y < self.baba {
                return (t >= 0.0).then_some(t);
            }
            y
        } else {
            // Along the axis: the sphere met first is the one the ray points away from.
            -bard
        };
        // Beyond an end of the segment: the sphere at that end.
        let (oc, c) = if y <= 0.0 {
            (&self.oa, self.c_a)
        } else {
            (&self.ob, self.c_b)
        };
        let b = d.dot(oc);
        let h = b * b - dd * c;
        if h < 0.0 {
            return None;
        }
        let t = (-b - h.sqrt()) / dd;
        (t >= 0.0).then_some(t)
    }
}

/// Rays from one origin against a solid cylinder in parry's convention: axis along local y, from
/// `-half_height` to `half_height`, of `radius`.
#[derive(Clone, Copy, Debug)]
pub struct CylinderCast {
    o: Vector3<f64>,
    half_height: f64,
    /// ox^2 + oz^2 - r^2.
    c: f64,
}

impl CylinderCast {
    /// Casts from `origin` (in the cylinder's frame).
    pub fn new(origin: Vector3<f64>, half_height: f64, radius: f64) -> CylinderCast {
        CylinderCast {
            o: origin,
            half_height,
            c: origin.x * origin.x + origin.z * origin.z - radius * radius,
        }
    }

    /// The time of impact of the ray `origin + t d`, `t >= 0`, or None: the slab between the caps
    /// intersected with the infinite cylinder, each an interval of t.
    ///
    /// ```
    /// use handeye::sim::raycast::CylinderCast;
    /// use nalgebra::Vector3;
    /// // A disc 2 cm thick, 5 cm in radius, seen along its axis from 1 m: the face at y = 0.01.
    /// let c = CylinderCast::new(Vector3::new(0.02, 1.0, 0.0), 0.01, 0.05);
    /// let t = c.cast(&Vector3::new(0.0, -1.0, 0.0)).unwrap();
    /// assert!((t - 0.99).abs() < 1e-15);
    /// // Seen edge on from the side, the rim at x = 0.05.
    /// let c = CylinderCast::new(Vector3::new(1.0, 0.0, 0.0), 0.01, 0.05);
    /// assert!((c.cast(&Vector3::new(-1.0, 0.0, 0.0)).unwrap() - 0.95).abs() < 1e-15);
    /// ```
    #[inline]
    pub fn cast(&self, d: &Vector3<f64>) -> Option<f64> {
        let o = &self.o;
        // The slab |y| <= half_height.
        let (mut lo, mut hi) = if d.y != 0.0 {
            let inv = 1.0 / d.y;
            let t1 = (-self.half_height - o.y) * inv;
            let t2 = (self.half_height - o.y) * inv;
            (t1.min(t2), t1.max(t2))
        } else if o.y.abs() <= self.half_height {
            (f64::NEG_INFINITY, f64::INFINITY)
        } else {
            return None;
        };
        // The infinite cylinder x^2 + z^2 <= r^2.
        let a = d.x * d.x + d.z * d.z;
        let b = o.x * d.x + o.z * d.z;
        if a > 0.0 {
            let h = b * b - a * self.c;
            if h < 0.0 {
                return None;
            }
            let s = h.sqrt();
            lo = lo.max((-b - s) / a);
            hi = hi.min((-b + s) / a);
        } else if self.c > 0.0 {
            return None;
        }
        (lo <= hi && hi >= 0.0).then_some(lo.max(0.0))
    }
}

/// Rays from one origin against a solid ellipsoid centred at the frame's origin with semi-axes
/// along its axes: scaled by the semi-axes it is the unit ball.
#[derive(Clone, Copy, Debug)]
pub struct EllipsoidCast {
    inv: Vector3<f64>,
    o: Vector3<f64>,
    /// |o'|^2 - 1.
    c: f64,
}

impl EllipsoidCast {
    /// Casts from `origin` (in the ellipsoid's frame) against semi-axes `semi_axes`.
    pub fn new(origin: Vector3<f64>, semi_axes: Vector3<f64>) -> EllipsoidCast {
        let inv = semi_axes.map(|a| 1.0 / a);
        let o = origin.component_mul(&inv);
        EllipsoidCast {
            inv,
            o,
            c: o.norm_squared() - 1.0,
        }
    }

    /// The time of impact of the ray `origin + t d`, `t >= 0`, or None.
    ///
    /// ```
    /// use handeye::sim::raycast::EllipsoidCast;
    /// use nalgebra::Vector3;
    /// // Semi-axes 0.1, 0.2, 0.3, seen along -y from 1 m: the surface at y = 0.2.
    /// let e = EllipsoidCast::new(Vector3::new(0.0, 1.0, 0.0), Vector3::new(0.1, 0.2, 0.3));
    /// assert!((e.cast(&Vector3::new(0.0, -1.0, 0.0)).unwrap() - 0.8).abs() < 1e-15);
    /// assert!(e.cast(&Vector3::new(1.0, 0.0, 0.0)).is_none());
    /// ```
    #[inline]
    pub fn cast(&self, d: &Vector3<f64>) -> Option<f64> {
        if self.c <= 0.0 {
            return Some(0.0);
        }
        let d = d.component_mul(&self.inv);
        let (a, b) = (d.norm_squared(), self.o.dot(&d));
        let h = b * b - a * self.c;
        if h < 0.0 || b >= 0.0 {
            return None;
        }
        Some((-b - h.sqrt()) / a)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use parry3d_f64::math::Vector as PVec;
    use parry3d_f64::query::{Ray, RayCast};
    use parry3d_f64::shape::{Capsule, Cylinder};
    use rand::rngs::Xoshiro256PlusPlus;
    use rand::{RngExt, SeedableRng};

    fn pv(v: &Vector3<f64>) -> PVec {
        PVec::new(v.x, v.y, v.z)
    }

    fn rand_vec(r: &mut Xoshiro256PlusPlus, s: f64) -> Vector3<f64> {
        Vector3::new(
            r.random_range(-s..s),
            r.random_range(-s..s),
            r.random_range(-s..s),
        )
    }

    /// Agreement with parry: same hit / miss, same time of impact. Rays are aimed at a random
    /// point near the shape so that most hit and many graze; a ray whose answer differs must lie
    /// within a hair of the surface (parry's own tolerance) to be excused.
    #[test]
    fn capsule_matches_parry() {
        let mut r = Xoshiro256PlusPlus::seed_from_u64(7);
        let (mut hits, mut n) = (0, 0);
        for _ in 0..20_000 {
            let a = rand_vec(&mut r, 0.3);
            let b = if r.random_bool(0.05) {
                a
            } else {
                rand_vec(&mut r, 0.3)
            };
            let rad = r.random_range(0.01..0.1);
            let o = if r.random_bool(0.02) {
                a + (b - a) * 0.5
            } else {
                rand_vec(&mut r, 2.0)
            };
            let target = a + (b - a) * r.random_range(-0.3..1.3) + rand_vec(&mut r, 0.12);
            let d = (target - o) * r.random_range(0.2..3.0);
            let ours = CapsuleCast::new(o, a, b, rad).cast(&d);
            let theirs = Capsule::new(pv(&a), pv(&b), rad).cast_local_ray(
                &Ray::new(pv(&o), pv(&d)),
                f64::MAX,
                true,
            );
            n += 1;
            match (ours, theirs) {
                (Some(x), Some(y)) => {
                    hits += 1;
                    assert!((x - y).abs() <= 1e-9 * (1.0 + y), "toi {x} vs parry {y}");
                }
                (None, None) => {}
                (x, y) => {
                    // Only a grazing ray may disagree: its closest approach is at the radius.
                    let seg = parry3d_f64::shape::Segment::new(pv(&a), pv(&b));
                    let dist = (0..=2000)
                        .map(|i| {
                            let p = o + d * (i as f64 / 2000.0 * 4.0);
                            use parry3d_f64::query::PointQuery;
                            seg.distance_to_local_point(pv(&p), true)
                        })
                        .fold(f64::INFINITY, f64::min);
                    assert!(
                        (dist - rad).abs() < 1e-4,
                        "ours {x:?}, parry {y:?}, approach {dist} vs r {rad}"
                    );
                }
            }
        }
        assert!(
            hits > n / 3 && hits < n,
            "{hits} of {n} hit: the rays do not test both outcomes"
        );
    }

    #[test]
    fn cylinder_matches_parry() {
        let mut r = Xoshiro256PlusPlus::seed_from_u64(8);
        let (mut hits, mut n) = (0, 0);
        for i in 0..20_000 {
            let hh = r.random_range(0.002..0.2);
            let rad = r.random_range(0.01..0.2);
            let o = if i % 50 == 0 {
                Vector3::new(0.0, hh * 0.5, 0.0) // inside
            } else {
                rand_vec(&mut r, 1.5)
            };
            let mut target = rand_vec(&mut r, 0.15);
            if i % 7 == 0 {
                target.x = o.x; // rays parallel to the axis
                target.z = o.z;
            }
            if i % 11 == 0 {
                target.y = o.y; // rays parallel to the caps
            }
            let d = (target - o) * r.random_range(0.2..3.0);
            let ours = CylinderCast::new(o, hh, rad).cast(&d);
            if i % 50 == 0 {
                // A solid cast from inside hits at once (parry's GJK gives up on some of these).
                assert_eq!(ours, Some(0.0));
                continue;
            }
            let theirs =
                Cylinder::new(hh, rad).cast_local_ray(&Ray::new(pv(&o), pv(&d)), f64::MAX, true);
            n += 1;
            match (ours, theirs) {
                (Some(x), Some(y)) => {
                    hits += 1;
                    // parry's GJK stops at its own tolerance.
                    assert!((x - y).abs() * d.norm() <= 1e-6, "toi {x} vs parry {y}");
                }
                (None, None) => {}
                (x, y) => {
                    // A disagreement must be a graze: a point of the ray within a hair of the surface.
                    let t = x.or(y).unwrap();
                    let p = o + d * t;
                    let radial = (p.x * p.x + p.z * p.z).sqrt();
                    let gap = (radial - rad).max(p.y.abs() - hh);
                    assert!(gap.abs() < 1e-6, "ours {x:?}, parry {y:?}: gap {gap}");
                }
            }
        }
        assert!(hits > n / 4 && hits < n, "{hits} of {n} hit");
    }
}
