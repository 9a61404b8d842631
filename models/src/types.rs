//! Named types for poses, twists and states. All SI, angles in radians, world frame unless a
//! function says otherwise.

use nalgebra::Vector2;
use serde::{Deserialize, Serialize};

/// Wraps an angle to (-π, π].
pub fn wrap_angle(a: f64) -> f64 {
    let two_pi = std::f64::consts::TAU;
    let mut r = (a + std::f64::consts::PI).rem_euclid(two_pi) - std::f64::consts::PI;
    if r <= -std::f64::consts::PI {
        r += two_pi;
    }
    r
}

/// [`wrap_angle`] for an angle that is at most one turn outside (−π, π] (a heading plus one
/// step's turn): a turn added or taken away, without the remainder's library call; any other
/// angle goes through [`wrap_angle`].
#[inline]
pub fn wrap_angle_near(a: f64) -> f64 {
    use std::f64::consts::{PI, TAU};
    let r = if a > PI {
        a - TAU
    } else if a <= -PI {
        a + TAU
    } else {
        a
    };
    if r > PI || r <= -PI {
        wrap_angle(a)
    } else {
        r
    }
}

/// Planar pose (x, y, θ).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Pose2 {
    /// x, metres.
    pub x: f64,
    /// y, metres.
    pub y: f64,
    /// Heading, radians.
    pub theta: f64,
}

impl Pose2 {
    /// A pose.
    pub const fn new(x: f64, y: f64, theta: f64) -> Self {
        Pose2 { x, y, theta }
    }

    /// Position as a vector.
    pub fn position(&self) -> Vector2<f64> {
        Vector2::new(self.x, self.y)
    }

    /// Maps a point given in this pose's frame to the parent frame.
    pub fn transform_point(&self, p: Vector2<f64>) -> Vector2<f64> {
        let (s, c) = self.theta.sin_cos();
        Vector2::new(self.x + c * p.x - s * p.y, self.y + s * p.x + c * p.y)
    }

    /// Maps a point given in the parent frame into this pose's frame.
    pub fn inverse_transform_point(&self, p: Vector2<f64>) -> Vector2<f64> {
        let (s, c) = self.theta.sin_cos();
        let d = p - self.position();
        Vector2::new(c * d.x + s * d.y, -s * d.x + c * d.y)
    }

    /// Rotates a vector from this pose's frame to the parent frame.
    pub fn rotate(&self, v: Vector2<f64>) -> Vector2<f64> {
        let (s, c) = self.theta.sin_cos();
        Vector2::new(c * v.x - s * v.y, s * v.x + c * v.y)
    }

    /// Rotates a vector from the parent frame into this pose's frame.
    pub fn inverse_rotate(&self, v: Vector2<f64>) -> Vector2<f64> {
        let (s, c) = self.theta.sin_cos();
        Vector2::new(c * v.x + s * v.y, -s * v.x + c * v.y)
    }

    /// Distance between the positions of two poses.
    pub fn distance(&self, other: &Pose2) -> f64 {
        (self.position() - other.position()).norm()
    }
}

/// Length of a path through the positions of `poses`, m.
pub fn path_length(poses: &[Pose2]) -> f64 {
    poses.windows(2).map(|w| w[0].distance(&w[1])).sum()
}

/// Velocity command of the unicycle: forward speed and yaw rate.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct UnicycleCommand {
    /// Forward speed, m/s.
    pub v: f64,
    /// Yaw rate, rad/s.
    pub omega: f64,
}

impl UnicycleCommand {
    /// A command.
    pub const fn new(v: f64, omega: f64) -> Self {
        UnicycleCommand { v, omega }
    }
    /// The stop command.
    pub const STOP: UnicycleCommand = UnicycleCommand { v: 0.0, omega: 0.0 };
}

/// Robot state x_r = [x, y, θ, v, ω] (Eq 3.1).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct RobotState {
    /// Pose in the world frame.
    pub pose: Pose2,
    /// Forward speed, m/s.
    pub v: f64,
    /// Yaw rate, rad/s.
    pub omega: f64,
}

impl RobotState {
    /// A robot at rest at `pose`.
    pub const fn at_rest(pose: Pose2) -> Self {
        RobotState {
            pose,
            v: 0.0,
            omega: 0.0,
        }
    }

    /// World-frame velocity of the robot centre.
    pub fn world_velocity(&self) -> Vector2<f64> {
        let (s, c) = self.pose.theta.sin_cos();
        Vector2::new(self.v * c, self.v * s)
    }

    /// World-frame velocity of a point `p` (world coordinates) rigidly attached to the robot.
    pub fn point_velocity(&self, p: Vector2<f64>) -> Vector2<f64> {
        let r = p - self.pose.position();
        self.world_velocity() + Vector2::new(-self.omega * r.y, self.omega * r.x)
    }
}

/// Object state x_o = [x, y, θ, vx, vy, ω], velocities in the world frame.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct ObjectState {
    /// Pose in the world frame.
    pub pose: Pose2,
    /// World-frame x velocity, m/s.
    pub vx: f64,
    /// World-frame y velocity, m/s.
    pub vy: f64,
    /// Yaw rate, rad/s.
    pub omega: f64,
}

impl ObjectState {
    /// An object at rest at `pose`.
    pub const fn at_rest(pose: Pose2) -> Self {
        ObjectState {
            pose,
            vx: 0.0,
            vy: 0.0,
            omega: 0.0,
        }
    }
}

/// Parses "X,Y" (a goal, a size) into two finite numbers, for command-line flags.
pub fn parse_xy(s: &str) -> Result<[f64; 2], String> {
    let (x, y) = s
        .split_once(',')
        .ok_or_else(|| format!("{s:?}: expected X,Y"))?;
    let p = |v: &str| v.trim().parse::<f64>().map_err(|e| format!("{s:?}: {e}"));
    let g = [p(x)?, p(y)?];
    if g.iter().all(|v| v.is_finite()) {
        Ok(g)
    } else {
        Err(format!("{s:?}: not finite"))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    #[test]
    fn the_near_wrap_is_the_wrap_within_a_turn_and_beyond() {
        let mut worst: f64 = 0.0;
        for i in -4000..=4000 {
            // Up to a turn outside (−π, π], the edges themselves, and far outside.
            let a = i as f64 * (2.0 * PI / 2000.0) + 1e-3;
            for a in [a, PI, -PI, PI + 1e-12, -PI - 1e-12, 50.0 * a] {
                let (near, full) = (wrap_angle_near(a), wrap_angle(a));
                assert!(near > -PI && near <= PI, "{a}: {near}");
                worst = worst.max((near - full).abs());
            }
        }
        assert!(worst < 1e-12, "{worst}");
    }

    #[test]
    fn wrap_angle_stays_in_range() {
        for k in -20..=20 {
            let a = k as f64 * 0.77;
            let w = wrap_angle(a);
            assert!(w > -PI && w <= PI, "{a} -> {w}");
            assert!(
                ((a - w) / (2.0 * PI)).fract().abs() < 1e-9
                    || ((a - w) / (2.0 * PI)).fract().abs() > 1.0 - 1e-9
            );
        }
        assert_eq!(wrap_angle(PI), PI);
        assert_eq!(wrap_angle(-PI), PI);
    }

    #[test]
    fn transforms_invert() {
        let p = Pose2::new(1.0, -2.0, 0.7);
        let q = Vector2::new(0.3, 0.4);
        let back = p.inverse_transform_point(p.transform_point(q));
        assert!((back - q).norm() < 1e-12);
    }
}
