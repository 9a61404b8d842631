//! Planar geometry: oriented rectangles, circles, closest points, overlaps and ray casts.

use crate::types::Pose2;
use nalgebra::Vector2;
use serde::{Deserialize, Serialize};

/// An oriented rectangle: pose of its centre and half extents along its own x and y axes.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct OrientedRect {
    /// Centre and orientation.
    pub pose: Pose2,
    /// Half extent along the rectangle's x axis.
    pub half_x: f64,
    /// Half extent along the rectangle's y axis.
    pub half_y: f64,
}

/// Closest point of a rectangle's boundary to a point, in the rectangle's frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BoundaryPoint {
    /// The boundary point, rectangle frame.
    pub point: Vector2<f64>,
    /// Whether the query point is inside the rectangle.
    pub inside: bool,
}

impl OrientedRect {
    /// A rectangle.
    pub fn new(pose: Pose2, half_x: f64, half_y: f64) -> Self {
        OrientedRect {
            pose,
            half_x,
            half_y,
        }
    }

    /// The four corners in the world frame, counter-clockwise.
    pub fn corners(&self) -> [Vector2<f64>; 4] {
        let (hx, hy) = (self.half_x, self.half_y);
        [(hx, hy), (-hx, hy), (-hx, -hy), (hx, -hy)]
            .map(|(x, y)| self.pose.transform_point(Vector2::new(x, y)))
    }

    /// Closest boundary point to `p_local` (a point in the rectangle's frame).
    pub fn closest_boundary_point_local(&self, p_local: Vector2<f64>) -> BoundaryPoint {
        let (hx, hy) = (self.half_x, self.half_y);
        let inside = p_local.x.abs() <= hx && p_local.y.abs() <= hy;
        if !inside {
            return BoundaryPoint {
                point: Vector2::new(p_local.x.clamp(-hx, hx), p_local.y.clamp(-hy, hy)),
                inside,
            };
        }
        // Inside: project onto the nearest face.
        let dx = hx - p_local.x.abs();
        let dy = hy - p_local.y.abs();
        let point = if dx <= dy {
            Vector2::new(hx.copysign(p_local.x), p_local.y)
        } else {
            Vector2::new(p_local.x, hy.copysign(p_local.y))
        };
        BoundaryPoint { point, inside }
    }

    /// Whether a world point lies inside (or on) the rectangle.
    pub fn contains(&self, p: Vector2<f64>) -> bool {
        let l = self.pose.inverse_transform_point(p);
        l.x.abs() <= self.half_x && l.y.abs() <= self.half_y
    }

    /// Distance along a ray (origin, unit direction, world frame) to the rectangle, if hit at a
    /// distance ≥ 0 (slab method in the rectangle's frame). A ray starting inside hits at 0.
    pub fn ray_distance(&self, origin: Vector2<f64>, dir: Vector2<f64>) -> Option<f64> {
        slab(
            self.pose.inverse_transform_point(origin),
            self.pose.inverse_rotate(dir),
            self.half_x,
            self.half_y,
        )
    }

    /// Whether two rectangles overlap (separating axis theorem).
    pub fn overlaps(&self, other: &OrientedRect) -> bool {
        let a = self.corners();
        let b = other.corners();
        let axes = [
            self.pose.rotate(Vector2::x()),
            self.pose.rotate(Vector2::y()),
            other.pose.rotate(Vector2::x()),
            other.pose.rotate(Vector2::y()),
        ];
        axes.iter().all(|axis| {
            let (amin, amax) = project(&a, axis);
            let (bmin, bmax) = project(&b, axis);
            amax >= bmin && bmax >= amin
        })
    }

    /// Whether a circle (world centre, radius) overlaps the rectangle.
    pub fn overlaps_circle(&self, centre: Vector2<f64>, radius: f64) -> bool {
        let l = self.pose.inverse_transform_point(centre);
        let q = Vector2::new(
            l.x.clamp(-self.half_x, self.half_x),
            l.y.clamp(-self.half_y, self.half_y),
        );
        (l - q).norm() <= radius
    }
}

/// A rectangle prepared for casting many rays from one origin (a LiDAR scan): the origin is
/// moved into the rectangle's frame once, each ray then costs one rotation and a slab test.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RayTarget {
    to_centre: Vector2<f64>,
    radius: f64,
    cos: f64,
    sin: f64,
    origin: Vector2<f64>,
    half_x: f64,
    half_y: f64,
}

impl RayTarget {
    /// Prepares `rect` for rays from `origin` (world frame).
    pub fn new(rect: &OrientedRect, origin: Vector2<f64>) -> Self {
        let (sin, cos) = rect.pose.theta.sin_cos();
        RayTarget {
            to_centre: rect.pose.position() - origin,
            radius: rect.half_x.hypot(rect.half_y),
            cos,
            sin,
            origin: rect.pose.inverse_transform_point(origin),
            half_x: rect.half_x,
            half_y: rect.half_y,
        }
    }

    /// Distance along the unit world direction `dir` to the rectangle, as [`OrientedRect::ray_distance`].
    pub fn distance(&self, dir: Vector2<f64>) -> Option<f64> {
        // Cheap reject: the ray misses the rectangle's bounding circle.
        let along = self.to_centre.dot(&dir);
        let across = self.to_centre.x * dir.y - self.to_centre.y * dir.x;
        if across.abs() > self.radius || along < -self.radius {
            return None;
        }
        let d = Vector2::new(
            self.cos * dir.x + self.sin * dir.y,
            -self.sin * dir.x + self.cos * dir.y,
        );
        slab(self.origin, d, self.half_x, self.half_y)
    }
}

/// Slab test of a ray (local origin `o`, direction `d`) against [-hx, hx] × [-hy, hy].
fn slab(o: Vector2<f64>, d: Vector2<f64>, hx: f64, hy: f64) -> Option<f64> {
    let mut t_min = f64::NEG_INFINITY;
    let mut t_max = f64::INFINITY;
    for (oi, di, h) in [(o.x, d.x, hx), (o.y, d.y, hy)] {
        if di.abs() < 1e-15 {
            if oi.abs() > h {
                return None;
            }
        } else {
            let t1 = (-h - oi) / di;
            let t2 = (h - oi) / di;
            t_min = t_min.max(t1.min(t2));
            t_max = t_max.min(t1.max(t2));
        }
    }
    if t_max < t_min || t_max < 0.0 {
        return None;
    }
    Some(t_min.max(0.0))
}

fn project(pts: &[Vector2<f64>; 4], axis: &Vector2<f64>) -> (f64, f64) {
    pts.iter()
        .map(|p| p.dot(axis))
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
            (lo.min(v), hi.max(v))
        })
}

/// Pose after moving for `dt` with a constant body-frame twist (vx, vy, ω) of the frame's origin:
/// the exact SE(2) exponential.
pub fn integrate_body_twist(pose: &Pose2, vx: f64, vy: f64, omega: f64, dt: f64) -> Pose2 {
    let th = omega * dt;
    let (dx, dy) = if th.abs() < 1e-9 {
        (
            vx * dt - 0.5 * vy * omega * dt * dt,
            vy * dt + 0.5 * vx * omega * dt * dt,
        )
    } else {
        let (s, c) = th.sin_cos();
        (
            (s * vx - (1.0 - c) * vy) / omega,
            ((1.0 - c) * vx + s * vy) / omega,
        )
    };
    let d = pose.rotate(Vector2::new(dx, dy));
    Pose2::new(
        pose.x + d.x,
        pose.y + d.y,
        crate::types::wrap_angle(pose.theta + th),
    )
}

/// How near `goal` an object at `pose` comes when it only moves forward along its own x axis, m:
/// the distance from the goal to that ray (a cylinder lying on its side, pushed from behind its
/// −x face, rolls along it). With the goal behind the object, its distance from `pose`.
pub fn closest_approach_along_heading(pose: &Pose2, goal: [f64; 2]) -> f64 {
    let local = pose.inverse_transform_point(Vector2::new(goal[0], goal[1]));
    if local.x <= 0.0 {
        local.x.hypot(local.y)
    } else {
        local.y.abs()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ray_hits_the_near_face() {
        let r = OrientedRect::new(Pose2::new(5.0, 0.0, 0.0), 1.0, 1.0);
        let d = r
            .ray_distance(Vector2::zeros(), Vector2::x())
            .unwrap_or(f64::NAN);
        assert!((d - 4.0).abs() < 1e-12);
        assert!(r.ray_distance(Vector2::zeros(), -Vector2::x()).is_none());
        assert!(r.ray_distance(Vector2::zeros(), Vector2::y()).is_none());
    }

    #[test]
    fn overlap_and_containment() {
        let a = OrientedRect::new(Pose2::new(0.0, 0.0, 0.0), 1.0, 0.5);
        let b = OrientedRect::new(Pose2::new(1.6, 0.0, 0.785), 0.5, 0.5);
        let c = OrientedRect::new(Pose2::new(3.0, 0.0, 0.0), 0.5, 0.5);
        assert!(a.overlaps(&b) && !a.overlaps(&c));
        assert!(a.contains(Vector2::new(0.9, 0.4)) && !a.contains(Vector2::new(1.1, 0.0)));
        assert!(
            a.overlaps_circle(Vector2::new(1.5, 0.0), 0.6)
                && !a.overlaps_circle(Vector2::new(1.5, 0.0), 0.4)
        );
    }

    #[test]
    fn closest_boundary_point_inside_and_out() {
        let r = OrientedRect::new(Pose2::default(), 0.16, 0.24);
        let out = r.closest_boundary_point_local(Vector2::new(-0.5, 0.1));
        assert!(!out.inside && out.point == Vector2::new(-0.16, 0.1));
        let inside = r.closest_boundary_point_local(Vector2::new(-0.15, 0.0));
        assert!(inside.inside && inside.point == Vector2::new(-0.16, 0.0));
    }

    #[test]
    fn twist_integration_matches_a_circle() {
        let p = integrate_body_twist(&Pose2::default(), 1.0, 0.0, 1.0, std::f64::consts::PI);
        assert!(p.x.abs() < 1e-12 && (p.y - 2.0).abs() < 1e-12);
    }

    #[test]
    fn the_closest_approach_along_a_heading_is_to_the_ray_ahead() {
        let p = Pose2::new(1.0, 1.0, std::f64::consts::FRAC_PI_4);
        // On the ray, beside it, and behind the object.
        assert!(closest_approach_along_heading(&p, [3.0, 3.0]).abs() < 1e-12);
        let beside = closest_approach_along_heading(&p, [3.0, 1.0]);
        assert!((beside - 2.0_f64.sqrt()).abs() < 1e-12, "{beside}");
        let behind = closest_approach_along_heading(&p, [0.0, 1.0]);
        assert!((behind - 1.0).abs() < 1e-12, "{behind}");
        // 30° off a goal 3 m away: 1.5 m, as Table 4.2's widest start for (3, 0).
        let tilted = Pose2::new(0.0, 0.0, 30f64.to_radians());
        assert!((closest_approach_along_heading(&tilted, [3.0, 0.0]) - 1.5).abs() < 1e-12);
    }
}
