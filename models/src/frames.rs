//! World <-> object frame transforms used to learn the object dynamics in the object frame
//! (Eq 3.9–3.15).

use crate::types::{wrap_angle, ObjectState, RobotState};
use nalgebra::Vector2;

/// Rotates a world-frame vector into the object frame of heading `theta_o` (rows of Eq 3.10–3.12).
pub fn world_vector_to_object(v: Vector2<f64>, theta_o: f64) -> Vector2<f64> {
    let (s, c) = theta_o.sin_cos();
    Vector2::new(v.x * c + v.y * s, -v.x * s + v.y * c)
}

/// Rotates an object-frame vector into the world frame (rows of Eq 3.14).
pub fn object_vector_to_world(v: Vector2<f64>, theta_o: f64) -> Vector2<f64> {
    let (s, c) = theta_o.sin_cos();
    Vector2::new(v.x * c - v.y * s, v.x * s + v.y * c)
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
    let th = object.pose.theta;
    let p = world_vector_to_object(robot.pose.position() - object.pose.position(), th);
    let v = world_vector_to_object(robot.world_velocity(), th);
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
    let v = world_vector_to_object(Vector2::new(object.vx, object.vy), object.pose.theta);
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
    let p = object_vector_to_world(Vector2::new(d.dx, d.dy), theta_o);
    let v = object_vector_to_world(Vector2::new(d.dvx, d.dvy), theta_o);
    ObjectDelta { dx: p.x, dy: p.y, dtheta: d.dtheta, dvx: v.x, dvy: v.y, domega: d.domega }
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
    next.pose.theta = wrap_angle(object.pose.theta + d.dtheta);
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
    fn robot_behind_object_is_at_negative_x() {
        let object = ObjectState::at_rest(Pose2::new(1.0, 1.0, std::f64::consts::FRAC_PI_2));
        let robot = RobotState { pose: Pose2::new(1.0, 0.345, std::f64::consts::FRAC_PI_2), v: 0.2, omega: 0.0 };
        let r = robot_in_object_frame(&robot, &object);
        assert!((r.x + 0.655).abs() < 1e-12 && r.y.abs() < 1e-12 && r.theta.abs() < 1e-12);
        assert!((r.vx - 0.2).abs() < 1e-12 && r.vy.abs() < 1e-12);
    }

    #[test]
    fn delta_round_trips_through_the_object_frame() {
        let from = ObjectState { pose: Pose2::new(0.5, -0.2, 3.0), vx: 0.1, vy: 0.05, omega: 0.1 };
        let to = ObjectState { pose: Pose2::new(0.52, -0.19, -3.1), vx: 0.12, vy: 0.04, omega: 0.2 };
        let d = object_delta_in_object_frame(&from, &to);
        assert!(d.dtheta.abs() < 0.3, "angle difference wraps: {}", d.dtheta);
        let back = apply_world_delta(&from, &object_delta_to_world(&d, from.pose.theta));
        assert!((back.pose.x - to.pose.x).abs() < 1e-12 && (back.pose.y - to.pose.y).abs() < 1e-12);
        assert!((wrap_angle(back.pose.theta - to.pose.theta)).abs() < 1e-12);
        assert!((back.vx - to.vx).abs() < 1e-12 && (back.omega - to.omega).abs() < 1e-12);
    }
}
