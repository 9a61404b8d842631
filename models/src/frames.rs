//! World <-> object frame transforms used to learn the object dynamics in the object frame
//! (Eq 3.9–3.15).

use crate::types::{wrap_angle, wrap_angle_near, ObjectState, RobotState};
use nalgebra::Vector2;

/// The sine and cosine of a heading, computed once and shared by every rotation by it (a
/// rollout step rotates by the object's heading seven times: features, Eq 3.10–3.12, and the
/// world update, Eq 3.14).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Heading {
    /// sin θ
    pub sin: f64,
    /// cos θ
    pub cos: f64,
}

impl Heading {
    /// The heading θ's sine and cosine.
    pub fn of(theta: f64) -> Heading {
        let (sin, cos) = theta.sin_cos();
        Heading { sin, cos }
    }

    /// The sine and cosine of this heading less `other` (θ − θ'), by the angle-difference
    /// identities: no library call, and no wrap needed.
    pub fn minus(self, other: Heading) -> Heading {
        Heading {
            sin: self.sin * other.cos - self.cos * other.sin,
            cos: self.cos * other.cos + self.sin * other.sin,
        }
    }

    /// A world-frame vector in the frame of this heading (rows of Eq 3.10–3.12).
    pub fn world_to_frame(&self, v: Vector2<f64>) -> Vector2<f64> {
        let (s, c) = (self.sin, self.cos);
        Vector2::new(v.x * c + v.y * s, -v.x * s + v.y * c)
    }

    /// A vector in the frame of this heading in the world frame (rows of Eq 3.14).
    pub fn frame_to_world(&self, v: Vector2<f64>) -> Vector2<f64> {
        let (s, c) = (self.sin, self.cos);
        Vector2::new(v.x * c - v.y * s, v.x * s + v.y * c)
    }
}

/// Rotates a world-frame vector into the object frame of heading `theta_o` (rows of Eq 3.10–3.12).
pub fn world_vector_to_object(v: Vector2<f64>, theta_o: f64) -> Vector2<f64> {
    Heading::of(theta_o).world_to_frame(v)
}

/// Rotates an object-frame vector into the world frame (rows of Eq 3.14).
pub fn object_vector_to_world(v: Vector2<f64>, theta_o: f64) -> Vector2<f64> {
    Heading::of(theta_o).frame_to_world(v)
}

/// The robot state in the object frame, Eq 3.10: position, relative angle, velocity, relative yaw rate.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct RobotInObjectFrame {
    /// ᴼx_r
    pub x: f64,
    /// ᴼy_r
    pub y: f64,
    /// θ_r − θ_o (wrapped)
    pub theta: f64,
    /// ᴼẋ_r
    pub vx: f64,
    /// ᴼẏ_r
    pub vy: f64,
    /// ω_r − ω_o
    pub omega: f64,
}

/// Eq 3.10: the robot's state expressed in the object frame.
pub fn robot_in_object_frame(robot: &RobotState, object: &ObjectState) -> RobotInObjectFrame {
    robot_in_object_frame_with(
        robot,
        object,
        Heading::of(robot.pose.theta),
        Heading::of(object.pose.theta),
    )
}

/// [`robot_in_object_frame`] with the robot's and the object's headings already at hand.
pub fn robot_in_object_frame_with(
    robot: &RobotState,
    object: &ObjectState,
    robot_heading: Heading,
    object_heading: Heading,
) -> RobotInObjectFrame {
    let th = object.pose.theta;
    let p = object_heading.world_to_frame(robot.pose.position() - object.pose.position());
    let v = object_heading.world_to_frame(Vector2::new(
        robot.v * robot_heading.cos,
        robot.v * robot_heading.sin,
    ));
    RobotInObjectFrame {
        x: p.x,
        y: p.y,
        theta: wrap_angle(robot.pose.theta - th),
        vx: v.x,
        vy: v.y,
        omega: robot.omega - object.omega,
    }
}

/// Eq 3.11: the object's velocities in its own frame (ᴼẋ_o, ᴼẏ_o, ω_o).
pub fn object_velocity_in_object_frame(object: &ObjectState) -> (f64, f64, f64) {
    object_velocity_in_object_frame_with(object, Heading::of(object.pose.theta))
}

/// [`object_velocity_in_object_frame`] with the object's heading already at hand.
pub fn object_velocity_in_object_frame_with(
    object: &ObjectState,
    heading: Heading,
) -> (f64, f64, f64) {
    let v = heading.world_to_frame(Vector2::new(object.vx, object.vy));
    (v.x, v.y, object.omega)
}

/// A state difference Δx_o = [Δx, Δy, Δθ, Δvx, Δvy, Δω] (Eq 3.7), in the frame its caller says.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ObjectDelta {
    /// Δx
    pub dx: f64,
    /// Δy
    pub dy: f64,
    /// Δθ
    pub dtheta: f64,
    /// Δvx
    pub dvx: f64,
    /// Δvy
    pub dvy: f64,
    /// Δω
    pub domega: f64,
}

/// Eq 3.14: an object-frame state difference rotated into the world frame by θ_o,t.
pub fn object_delta_to_world(d: &ObjectDelta, theta_o: f64) -> ObjectDelta {
    object_delta_to_world_with(d, Heading::of(theta_o))
}

/// [`object_delta_to_world`] with the object's heading θ_o,t already at hand.
pub fn object_delta_to_world_with(d: &ObjectDelta, heading: Heading) -> ObjectDelta {
    let p = heading.frame_to_world(Vector2::new(d.dx, d.dy));
    let v = heading.frame_to_world(Vector2::new(d.dvx, d.dvy));
    ObjectDelta {
        dx: p.x,
        dy: p.y,
        dtheta: d.dtheta,
        dvx: v.x,
        dvy: v.y,
        domega: d.domega,
    }
}

/// The world-frame difference between two object states, rotated into the frame of `from`
/// (the learning target of Eq 3.7 in the object frame; inverse of Eq 3.14). Angles wrap.
pub fn object_delta_in_object_frame(from: &ObjectState, to: &ObjectState) -> ObjectDelta {
    let th = from.pose.theta;
    let p = world_vector_to_object(to.pose.position() - from.pose.position(), th);
    let v = world_vector_to_object(Vector2::new(to.vx - from.vx, to.vy - from.vy), th);
    ObjectDelta {
        dx: p.x,
        dy: p.y,
        dtheta: wrap_angle(to.pose.theta - from.pose.theta),
        dvx: v.x,
        dvy: v.y,
        domega: to.omega - from.omega,
    }
}

/// Eq 3.15: x_o,t+1 = x_o,t + ᵂΔx_o,t+1, with the angle wrapped.
pub fn apply_world_delta(object: &ObjectState, d: &ObjectDelta) -> ObjectState {
    let mut next = *object;
    next.pose.x += d.dx;
    next.pose.y += d.dy;
    // A step's turn is small: the heading is at most a turn outside (−π, π].
    next.pose.theta = wrap_angle_near(object.pose.theta + d.dtheta);
    next.vx += d.dvx;
    next.vy += d.dvy;
    next.omega += d.domega;
    next
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::types::Pose2;

    #[test]
    fn a_heading_difference_is_the_sine_and_cosine_of_the_wrapped_difference() {
        for i in 0..200 {
            let (a, b) = (i as f64 * 0.731 - 70.0, i as f64 * -0.377 + 3.0);
            let d = Heading::of(a).minus(Heading::of(b));
            let w = wrap_angle(a - b);
            assert!((d.sin - w.sin()).abs() < 1e-12 && (d.cos - w.cos()).abs() < 1e-12);
        }
    }

    #[test]
    fn robot_behind_object_is_at_negative_x() {
        let object = ObjectState::at_rest(Pose2::new(1.0, 1.0, std::f64::consts::FRAC_PI_2));
        let robot = RobotState {
            pose: Pose2::new(1.0, 0.345, std::f64::consts::FRAC_PI_2),
            v: 0.2,
            omega: 0.0,
        };
        let r = robot_in_object_frame(&robot, &object);
        assert!((r.x + 0.655).abs() < 1e-12 && r.y.abs() < 1e-12 && r.theta.abs() < 1e-12);
        assert!((r.vx - 0.2).abs() < 1e-12 && r.vy.abs() < 1e-12);
    }

    #[test]
    fn delta_round_trips_through_the_object_frame() {
        let from = ObjectState {
            pose: Pose2::new(0.5, -0.2, 3.0),
            vx: 0.1,
            vy: 0.05,
            omega: 0.1,
        };
        let to = ObjectState {
            pose: Pose2::new(0.52, -0.19, -3.1),
            vx: 0.12,
            vy: 0.04,
            omega: 0.2,
        };
        let d = object_delta_in_object_frame(&from, &to);
        assert!(d.dtheta.abs() < 0.3, "angle difference wraps: {}", d.dtheta);
        let back = apply_world_delta(&from, &object_delta_to_world(&d, from.pose.theta));
        assert!((back.pose.x - to.pose.x).abs() < 1e-12 && (back.pose.y - to.pose.y).abs() < 1e-12);
        assert!((wrap_angle(back.pose.theta - to.pose.theta)).abs() < 1e-12);
        assert!((back.vx - to.vx).abs() < 1e-12 && (back.omega - to.omega).abs() < 1e-12);
    }
}

#[cfg(test)]
mod round_trip_tests {
    use super::*;
    use crate::types::Pose2;

    #[test]
    fn eq_3_14_by_hand() {
        // θ_o = 90°: an object-frame step of (0.01, 0.002) is (−0.002, 0.01) in the world.
        let d = ObjectDelta {
            dx: 0.01,
            dy: 0.002,
            dtheta: 0.05,
            dvx: 0.1,
            dvy: 0.0,
            domega: 0.2,
        };
        let w = object_delta_to_world(&d, std::f64::consts::FRAC_PI_2);
        assert!((w.dx + 0.002).abs() < 1e-12 && (w.dy - 0.01).abs() < 1e-12);
        assert!(w.dvx.abs() < 1e-12 && (w.dvy - 0.1).abs() < 1e-12);
        assert_eq!((w.dtheta, w.domega), (0.05, 0.2));
    }

    #[test]
    fn world_object_world_is_exact_for_random_states() {
        // SplitMix64 stream: fixed seed, no RNG dependency in this module.
        let mut s = 12345u64;
        let mut r = || {
            s = s.wrapping_add(0x9e37_79b9_7f4a_7c15);
            let mut z = s;
            z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
            ((z ^ (z >> 31)) as f64 / u64::MAX as f64) * 2.0 - 1.0
        };
        for _ in 0..1000 {
            let from = ObjectState {
                pose: Pose2::new(5.0 * r(), 5.0 * r(), 3.1 * r()),
                vx: r(),
                vy: r(),
                omega: r(),
            };
            let to = ObjectState {
                pose: Pose2::new(
                    from.pose.x + 0.05 * r(),
                    from.pose.y + 0.05 * r(),
                    crate::wrap_angle(from.pose.theta + 0.2 * r()),
                ),
                vx: r(),
                vy: r(),
                omega: r(),
            };
            let back = apply_world_delta(
                &from,
                &object_delta_to_world(&object_delta_in_object_frame(&from, &to), from.pose.theta),
            );
            assert!(
                (back.pose.x - to.pose.x).abs() < 1e-9 && (back.pose.y - to.pose.y).abs() < 1e-9
            );
            assert!(crate::wrap_angle(back.pose.theta - to.pose.theta).abs() < 1e-9);
            assert!(
                (back.vx - to.vx).abs() < 1e-9
                    && (back.vy - to.vy).abs() < 1e-9
                    && (back.omega - to.omega).abs() < 1e-9
            );
        }
    }
}
