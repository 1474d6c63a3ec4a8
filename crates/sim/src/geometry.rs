//! Primitive shapes with signed distances and ray casts, rigid poses, and segment contact.

use nalgebra::{Matrix3, Vector3};
use serde::{Deserialize, Serialize};

/// A rigid pose: `rot` maps body-frame vectors into the parent frame, `pos` is the body origin.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Pose {
    /// Rotation (body → parent).
    pub rot: Matrix3<f64>,
    /// Origin in the parent frame.
    pub pos: Vector3<f64>,
}

impl Default for Pose {
    fn default() -> Self {
        Pose::identity()
    }
}

impl Pose {
    /// The identity.
    pub fn identity() -> Self {
        Pose {
            rot: Matrix3::identity(),
            pos: Vector3::zeros(),
        }
    }

    /// A pose from a rotation and a position.
    pub fn new(rot: Matrix3<f64>, pos: Vector3<f64>) -> Self {
        Pose { rot, pos }
    }

    /// A pure translation.
    pub fn translation(x: f64, y: f64, z: f64) -> Self {
        Pose {
            rot: Matrix3::identity(),
            pos: Vector3::new(x, y, z),
        }
    }

    /// A body point in the parent frame.
    pub fn apply(&self, p: &Vector3<f64>) -> Vector3<f64> {
        self.rot * p + self.pos
    }

    /// A parent-frame point in the body frame.
    pub fn inverse_apply(&self, p: &Vector3<f64>) -> Vector3<f64> {
        self.rot.tr_mul(&(p - self.pos))
    }

    /// `self ∘ other` (other is expressed in self's body frame).
    pub fn compose(&self, other: &Pose) -> Pose {
        Pose {
            rot: self.rot * other.rot,
            pos: self.rot * other.pos + self.pos,
        }
    }

    /// The inverse pose.
    pub fn inverse(&self) -> Pose {
        let rt = self.rot.transpose();
        Pose {
            rot: rt,
            pos: -(rt * self.pos),
        }
    }
}

/// Rotation about x by `a` (rad).
pub fn rot_x(a: f64) -> Matrix3<f64> {
    let (s, c) = a.sin_cos();
    Matrix3::new(1.0, 0.0, 0.0, 0.0, c, -s, 0.0, s, c)
}

/// Rotation about y by `a` (rad).
pub fn rot_y(a: f64) -> Matrix3<f64> {
    let (s, c) = a.sin_cos();
    Matrix3::new(c, 0.0, s, 0.0, 1.0, 0.0, -s, 0.0, c)
}

/// Rotation about z by `a` (rad).
pub fn rot_z(a: f64) -> Matrix3<f64> {
    let (s, c) = a.sin_cos();
    Matrix3::new(c, -s, 0.0, s, c, 0.0, 0.0, 0.0, 1.0)
}

/// A primitive in its own frame (cylinders and capsules along local z, centred at the origin).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Shape {
    /// A sphere of radius `radius`.
    Sphere {
        /// Radius (m).
        radius: f64,
    },
    /// A cylinder of radius `radius` and half-height `half_height`.
    Cylinder {
        /// Radius (m).
        radius: f64,
        /// Half the height (m).
        half_height: f64,
    },
    /// A box with half extents `half`.
    Box {
        /// Half extents along x, y, z (m).
        half: [f64; 3],
    },
    /// A capsule: the points within `radius` of the segment z ∈ [−half_length, half_length].
    Capsule {
        /// Radius (m).
        radius: f64,
        /// Half the length of the core segment (m).
        half_length: f64,
    },
}

impl Shape {
    /// Signed distance of a local point (negative inside).
    pub fn sdf(&self, p: &Vector3<f64>) -> f64 {
        match *self {
            Shape::Sphere { radius } => p.norm() - radius,
            Shape::Capsule {
                radius,
                half_length,
            } => {
                let z = p.z.clamp(-half_length, half_length);
                (p - Vector3::new(0.0, 0.0, z)).norm() - radius
            }
            Shape::Cylinder {
                radius,
                half_height,
            } => {
                let dx = (p.x * p.x + p.y * p.y).sqrt() - radius;
                let dz = p.z.abs() - half_height;
                let outside = (dx.max(0.0).powi(2) + dz.max(0.0).powi(2)).sqrt();
                outside + dx.max(dz).min(0.0)
            }
            Shape::Box { half } => {
                let q = Vector3::new(
                    p.x.abs() - half[0],
                    p.y.abs() - half[1],
                    p.z.abs() - half[2],
                );
                let outside = Vector3::new(q.x.max(0.0), q.y.max(0.0), q.z.max(0.0)).norm();
                outside + q.x.max(q.y).max(q.z).min(0.0)
            }
        }
    }

    /// Outward unit normal at a local point (the signed distance's gradient, by central
    /// differences).
    pub fn normal(&self, p: &Vector3<f64>) -> Vector3<f64> {
        const H: f64 = 1e-6;
        let g = Vector3::new(
            self.sdf(&(p + Vector3::x() * H)) - self.sdf(&(p - Vector3::x() * H)),
            self.sdf(&(p + Vector3::y() * H)) - self.sdf(&(p - Vector3::y() * H)),
            self.sdf(&(p + Vector3::z() * H)) - self.sdf(&(p - Vector3::z() * H)),
        );
        let n = g.norm();
        if n > 0.0 { g / n } else { Vector3::z() }
    }

    /// Radius of a sphere about the origin that holds the shape.
    pub fn bounding_radius(&self) -> f64 {
        match *self {
            Shape::Sphere { radius } => radius,
            Shape::Capsule {
                radius,
                half_length,
            } => radius + half_length,
            Shape::Cylinder {
                radius,
                half_height,
            } => (radius * radius + half_height * half_height).sqrt(),
            Shape::Box { half } => (half[0].powi(2) + half[1].powi(2) + half[2].powi(2)).sqrt(),
        }
    }

    /// Lowest local z of the shape (its bottom when standing upright).
    pub fn half_height(&self) -> f64 {
        match *self {
            Shape::Sphere { radius } => radius,
            Shape::Capsule {
                radius,
                half_length,
            } => radius + half_length,
            Shape::Cylinder { half_height, .. } => half_height,
            Shape::Box { half } => half[2],
        }
    }

    /// A length that scales with the shape: the radius of a sphere, cylinder or capsule, a
    /// box's first half extent (so `shape.scaled(s).length() == s * shape.length()`).
    pub fn length(&self) -> f64 {
        match *self {
            Shape::Sphere { radius }
            | Shape::Cylinder { radius, .. }
            | Shape::Capsule { radius, .. } => radius,
            Shape::Box { half } => half[0],
        }
    }

    /// The same shape with every length scaled by `s`.
    pub fn scaled(&self, s: f64) -> Shape {
        match *self {
            Shape::Sphere { radius } => Shape::Sphere { radius: radius * s },
            Shape::Capsule {
                radius,
                half_length,
            } => Shape::Capsule {
                radius: radius * s,
                half_length: half_length * s,
            },
            Shape::Cylinder {
                radius,
                half_height,
            } => Shape::Cylinder {
                radius: radius * s,
                half_height: half_height * s,
            },
            Shape::Box { half } => Shape::Box {
                half: [half[0] * s, half[1] * s, half[2] * s],
            },
        }
    }

    /// The same shape with its radial size (radius; box x and y) scaled by `s` and its height
    /// kept: a crushed cup.
    pub fn squeezed(&self, s: f64) -> Shape {
        match *self {
            Shape::Sphere { radius } => Shape::Sphere { radius: radius * s },
            Shape::Capsule {
                radius,
                half_length,
            } => Shape::Capsule {
                radius: radius * s,
                half_length,
            },
            Shape::Cylinder {
                radius,
                half_height,
            } => Shape::Cylinder {
                radius: radius * s,
                half_height,
            },
            Shape::Box { half } => Shape::Box {
                half: [half[0] * s, half[1] * s, half[2]],
            },
        }
    }

    /// First hit of the ray `o + t d` (local frame, `d` unit) with t in (0, `t_max`), by sphere
    /// tracing the signed distance from where the ray enters the bounding sphere. Returns t.
    pub fn ray(&self, o: &Vector3<f64>, d: &Vector3<f64>, t_max: f64) -> Option<f64> {
        let r = self.bounding_radius() + 1e-4;
        // Bounding-sphere entry.
        let b = o.dot(d);
        let c = o.norm_squared() - r * r;
        let disc = b * b - c;
        if disc < 0.0 {
            return None;
        }
        let sq = disc.sqrt();
        let (t0, t1) = (-b - sq, -b + sq);
        if t1 <= 0.0 || t0 >= t_max {
            return None;
        }
        let mut t = t0.max(0.0);
        let end = t1.min(t_max);
        for _ in 0..48 {
            let dist = self.sdf(&(o + d * t));
            if dist < 1e-4 {
                return Some(t);
            }
            t += dist;
            if t > end {
                return None;
            }
        }
        None
    }
}

/// Closest points of segments [p1, q1] and [p2, q2]: parameters (s, t) ∈ [0, 1]².
pub fn segment_segment(
    p1: &Vector3<f64>,
    q1: &Vector3<f64>,
    p2: &Vector3<f64>,
    q2: &Vector3<f64>,
) -> (f64, f64) {
    let d1 = q1 - p1;
    let d2 = q2 - p2;
    let r = p1 - p2;
    let a = d1.norm_squared();
    let e = d2.norm_squared();
    let f = d2.dot(&r);
    const EPS: f64 = 1e-18;
    if a <= EPS && e <= EPS {
        return (0.0, 0.0);
    }
    if a <= EPS {
        return (0.0, (f / e).clamp(0.0, 1.0));
    }
    let c = d1.dot(&r);
    if e <= EPS {
        return ((-c / a).clamp(0.0, 1.0), 0.0);
    }
    let b = d1.dot(&d2);
    let denom = a * e - b * b;
    let mut s = if denom > EPS {
        ((b * f - c * e) / denom).clamp(0.0, 1.0)
    } else {
        0.5
    };
    let mut t = (b * s + f) / e;
    if t < 0.0 {
        t = 0.0;
        s = (-c / a).clamp(0.0, 1.0);
    } else if t > 1.0 {
        t = 1.0;
        s = ((b - c) / a).clamp(0.0, 1.0);
    }
    (s, t)
}

/// The deepest point of a capsule (segment [a, b], radius `r`, both in the shape's frame)
/// against a shape: `(penetration depth > 0, segment parameter, outward shape normal at the
/// contact)`, or `None` when they do not touch.
pub fn capsule_contact(
    shape: &Shape,
    a: &Vector3<f64>,
    b: &Vector3<f64>,
    r: f64,
) -> Option<(f64, f64, Vector3<f64>)> {
    // Broad phase: segment vs the bounding sphere.
    let ab = b - a;
    let t_near = if ab.norm_squared() > 0.0 {
        (-a.dot(&ab) / ab.norm_squared()).clamp(0.0, 1.0)
    } else {
        0.0
    };
    if (a + ab * t_near).norm() > shape.bounding_radius() + r {
        return None;
    }
    let t = match *shape {
        Shape::Sphere { .. } => t_near,
        Shape::Capsule { half_length, .. } => {
            let (s, _) = segment_segment(
                a,
                b,
                &Vector3::new(0.0, 0.0, -half_length),
                &Vector3::new(0.0, 0.0, half_length),
            );
            s
        }
        // The distance to a convex set is convex along a segment: golden-section search.
        Shape::Cylinder { .. } | Shape::Box { .. } => {
            let f = |t: f64| shape.sdf(&(a + ab * t));
            golden_min(f, 0.0, 1.0, 40)
        }
    };
    let p = a + ab * t;
    let d = shape.sdf(&p);
    (d < r).then(|| (r - d, t, shape.normal(&p)))
}

/// Minimiser of a convex function on [lo, hi] by golden-section search.
fn golden_min(f: impl Fn(f64) -> f64, mut lo: f64, mut hi: f64, iters: usize) -> f64 {
    const G: f64 = 0.618_033_988_749_894_8;
    let mut x1 = hi - G * (hi - lo);
    let mut x2 = lo + G * (hi - lo);
    let (mut f1, mut f2) = (f(x1), f(x2));
    for _ in 0..iters {
        if f1 <= f2 {
            hi = x2;
            x2 = x1;
            f2 = f1;
            x1 = hi - G * (hi - lo);
            f1 = f(x1);
        } else {
            lo = x1;
            x1 = x2;
            f1 = f2;
            x2 = lo + G * (hi - lo);
            f2 = f(x2);
        }
    }
    let mid = 0.5 * (lo + hi);
    // A flat minimum (a segment lying along a face) has many minimisers: prefer the end points
    // when they are as close, so the contact is reported where the segment first meets.
    let fm = f(mid);
    [0.0, 1.0]
        .into_iter()
        .find(|&e| f(e) <= fm + 1e-12)
        .unwrap_or(mid)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn signed_distances_of_known_points() {
        let s = Shape::Sphere { radius: 0.1 };
        assert!((s.sdf(&Vector3::new(0.3, 0.0, 0.0)) - 0.2).abs() < 1e-15);
        let c = Shape::Cylinder {
            radius: 0.05,
            half_height: 0.1,
        };
        assert!((c.sdf(&Vector3::new(0.08, 0.0, 0.0)) - 0.03).abs() < 1e-15);
        assert!((c.sdf(&Vector3::new(0.0, 0.0, 0.15)) - 0.05).abs() < 1e-15);
        assert!((c.sdf(&Vector3::new(0.0, 0.0, 0.0)) + 0.05).abs() < 1e-15);
        // Past the rim: distance to the edge circle.
        let rim = c.sdf(&Vector3::new(0.08, 0.0, 0.14));
        assert!((rim - (0.03f64.hypot(0.04))).abs() < 1e-12);
        let b = Shape::Box {
            half: [0.1, 0.2, 0.3],
        };
        assert!((b.sdf(&Vector3::new(0.0, 0.0, 0.5)) - 0.2).abs() < 1e-15);
        assert!((b.sdf(&Vector3::new(0.05, 0.0, 0.0)) + 0.05).abs() < 1e-15);
        let k = Shape::Capsule {
            radius: 0.02,
            half_length: 0.1,
        };
        assert!((k.sdf(&Vector3::new(0.0, 0.0, 0.15)) - 0.03).abs() < 1e-15);
        assert!((k.sdf(&Vector3::new(0.05, 0.0, 0.05)) - 0.03).abs() < 1e-15);
    }

    #[test]
    fn normals_point_outward() {
        let c = Shape::Cylinder {
            radius: 0.05,
            half_height: 0.1,
        };
        let n = c.normal(&Vector3::new(0.0, 0.07, 0.0));
        assert!((n - Vector3::y()).norm() < 1e-6);
        let b = Shape::Box {
            half: [0.1, 0.1, 0.1],
        };
        assert!((b.normal(&Vector3::new(0.0, 0.0, 0.2)) - Vector3::z()).norm() < 1e-6);
    }

    #[test]
    fn capsule_contacts_find_the_deepest_point() {
        // A finger segment lying across a cylinder side, 4 mm deep (radius 5 mm).
        let c = Shape::Cylinder {
            radius: 0.03,
            half_height: 0.1,
        };
        let a = Vector3::new(0.031, -0.05, 0.0);
        let b = Vector3::new(0.031, 0.05, 0.0);
        let (depth, t, n) = capsule_contact(&c, &a, &b, 0.005).unwrap();
        assert!((depth - 0.004).abs() < 1e-6, "{depth}");
        assert!((t - 0.5).abs() < 1e-3, "{t}");
        assert!((n - Vector3::x()).norm() < 1e-3);
        // Against a sphere and a capsule: exact.
        let s = Shape::Sphere { radius: 0.05 };
        let (d, t, _) = capsule_contact(
            &s,
            &Vector3::new(-0.1, 0.0, 0.052),
            &Vector3::new(0.1, 0.0, 0.052),
            0.01,
        )
        .unwrap();
        assert!((d - 0.008).abs() < 1e-12 && (t - 0.5).abs() < 1e-12);
        // Far away: nothing.
        assert!(
            capsule_contact(
                &s,
                &Vector3::new(1.0, 0.0, 0.0),
                &Vector3::new(1.0, 0.1, 0.0),
                0.01
            )
            .is_none()
        );
    }

    #[test]
    fn segment_closest_points() {
        let (s, t) = segment_segment(
            &Vector3::new(0.0, 0.0, 0.0),
            &Vector3::new(1.0, 0.0, 0.0),
            &Vector3::new(0.3, -1.0, 1.0),
            &Vector3::new(0.3, 1.0, 1.0),
        );
        assert!((s - 0.3).abs() < 1e-12 && (t - 0.5).abs() < 1e-12);
    }

    #[test]
    fn rays_hit_where_the_surface_is() {
        let s = Shape::Sphere { radius: 0.1 };
        let t = s
            .ray(&Vector3::new(-1.0, 0.0, 0.0), &Vector3::x(), 10.0)
            .unwrap();
        assert!((t - 0.9).abs() < 2e-4);
        assert!(
            s.ray(&Vector3::new(-1.0, 0.2, 0.0), &Vector3::x(), 10.0)
                .is_none()
        );
        let b = Shape::Box {
            half: [0.1, 0.1, 0.1],
        };
        let t = b
            .ray(&Vector3::new(0.0, 0.0, 1.0), &(-Vector3::z()), 10.0)
            .unwrap();
        assert!((t - 0.9).abs() < 2e-4);
    }

    #[test]
    fn poses_compose_and_invert() {
        let p = Pose::new(rot_z(0.3) * rot_x(-0.2), Vector3::new(0.1, 0.2, 0.3));
        let q = Pose::new(rot_y(0.5), Vector3::new(-0.3, 0.0, 0.1));
        let x = Vector3::new(0.4, -0.1, 0.7);
        let pq = p.compose(&q);
        assert!((pq.apply(&x) - p.apply(&q.apply(&x))).norm() < 1e-14);
        assert!((p.inverse().apply(&p.apply(&x)) - x).norm() < 1e-14);
        assert!((p.inverse_apply(&p.apply(&x)) - x).norm() < 1e-14);
    }
}
