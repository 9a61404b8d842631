//! The non-holonomic robot: Eq 3.1 integrated with RK4, with velocity and acceleration limits.

use crate::types::{wrap_angle, RobotState, UnicycleCommand};
use serde::{Deserialize, Serialize};

/// Velocity and acceleration limits of the base.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RobotLimits {
    /// Lowest forward speed, m/s (0: the pushing robot does not reverse).
    pub v_min: f64,
    /// Highest forward speed, m/s.
    pub v_max: f64,
    /// Highest |ω|, rad/s.
    pub omega_max: f64,
    /// Highest |a|, m/s².
    pub accel_max: f64,
    /// Highest |ξ| (angular acceleration), rad/s².
    pub alpha_max: f64,
}

impl Default for RobotLimits {
    /// The thesis's simulation bounds: v ∈ [0, 0.5] m/s, ω ∈ [-0.5, 0.5] rad/s.
    fn default() -> Self {
        RobotLimits {
            v_min: 0.0,
            v_max: 0.5,
            omega_max: 0.5,
            accel_max: 1.0,
            alpha_max: 2.0,
        }
    }
}

impl RobotLimits {
    /// The command clamped to the velocity bounds.
    pub fn clamp_command(&self, cmd: UnicycleCommand) -> UnicycleCommand {
        UnicycleCommand {
            v: cmd.v.clamp(self.v_min, self.v_max),
            omega: cmd.omega.clamp(-self.omega_max, self.omega_max),
        }
    }
}

/// Robot action u_r = [a, ξ]: linear and angular acceleration (Eq 3.1).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct RobotAction {
    /// Linear acceleration, m/s².
    pub a: f64,
    /// Angular acceleration, rad/s².
    pub xi: f64,
}

/// Time derivative of the robot state, Eq 3.1: ẋ = v cos θ, ẏ = v sin θ, θ̇ = ω, v̇ = a, ω̇ = ξ.
pub fn unicycle_derivative(s: &[f64; 5], u: RobotAction) -> [f64; 5] {
    let (sin, cos) = s[2].sin_cos();
    [s[3] * cos, s[3] * sin, s[4], u.a, u.xi]
}

/// One RK4 step of Eq 3.1 over `dt` with the action held constant.
pub fn rk4_step(state: &RobotState, u: RobotAction, dt: f64) -> RobotState {
    let s0 = [
        state.pose.x,
        state.pose.y,
        state.pose.theta,
        state.v,
        state.omega,
    ];
    let add = |s: &[f64; 5], k: &[f64; 5], h: f64| -> [f64; 5] {
        [
            s[0] + h * k[0],
            s[1] + h * k[1],
            s[2] + h * k[2],
            s[3] + h * k[3],
            s[4] + h * k[4],
        ]
    };
    let k1 = unicycle_derivative(&s0, u);
    let k2 = unicycle_derivative(&add(&s0, &k1, dt / 2.0), u);
    let k3 = unicycle_derivative(&add(&s0, &k2, dt / 2.0), u);
    let k4 = unicycle_derivative(&add(&s0, &k3, dt), u);
    let mut s = s0;
    for i in 0..5 {
        s[i] += dt / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
    }
    let mut out = RobotState::default();
    out.pose.x = s[0];
    out.pose.y = s[1];
    out.pose.theta = wrap_angle(s[2]);
    out.v = s[3];
    out.omega = s[4];
    out
}

/// The action that brings the velocities to the (clamped) command within `dt`, as fast as the
/// acceleration limits allow: the base's velocity controller.
pub fn tracking_action(
    state: &RobotState,
    cmd: UnicycleCommand,
    limits: &RobotLimits,
    dt: f64,
) -> RobotAction {
    let target = limits.clamp_command(cmd);
    RobotAction {
        a: ((target.v - state.v) / dt).clamp(-limits.accel_max, limits.accel_max),
        xi: ((target.omega - state.omega) / dt).clamp(-limits.alpha_max, limits.alpha_max),
    }
}

/// Advances the robot by `dt` under a velocity command: tracking action, then RK4 of Eq 3.1.
/// The resulting velocities are snapped to the target when within rounding of it, so that a
/// constant command gives exactly constant velocities.
pub fn step_robot(
    state: &RobotState,
    cmd: UnicycleCommand,
    limits: &RobotLimits,
    dt: f64,
) -> RobotState {
    let target = limits.clamp_command(cmd);
    let u = tracking_action(state, cmd, limits, dt);
    if u.a == 0.0 && u.xi == 0.0 {
        // Velocities already at the command: Eq 3.1 with constant v, ω has the exact arc solution
        // (what RK4 approximates), at a fraction of the cost.
        let pose =
            crate::geometry::integrate_body_twist(&state.pose, state.v, 0.0, state.omega, dt);
        return RobotState {
            pose,
            v: state.v,
            omega: state.omega,
        };
    }
    let mut next = rk4_step(state, u, dt);
    if (next.v - target.v).abs() < 1e-12 {
        next.v = target.v;
    }
    if (next.omega - target.omega).abs() < 1e-12 {
        next.omega = target.omega;
    }
    next
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::types::Pose2;

    #[test]
    fn straight_line_at_constant_speed() {
        let mut s = RobotState {
            pose: Pose2::new(0.0, 0.0, 0.0),
            v: 0.3,
            omega: 0.0,
        };
        let lim = RobotLimits::default();
        for _ in 0..100 {
            s = step_robot(&s, UnicycleCommand::new(0.3, 0.0), &lim, 0.01);
        }
        assert!((s.pose.x - 0.3).abs() < 1e-12);
        assert_eq!(s.pose.y, 0.0);
    }

    #[test]
    fn rk4_follows_a_circle() {
        // v = 0.5, ω = 0.5: a circle of radius 1; after π/ω seconds the robot is at (0, 2).
        let mut s = RobotState {
            pose: Pose2::new(0.0, 0.0, 0.0),
            v: 0.5,
            omega: 0.5,
        };
        let n = 1000;
        let dt = std::f64::consts::PI / 0.5 / n as f64;
        for _ in 0..n {
            s = rk4_step(&s, RobotAction::default(), dt);
        }
        assert!(
            s.pose.x.abs() < 1e-9 && (s.pose.y - 2.0).abs() < 1e-9,
            "{s:?}"
        );
    }

    #[test]
    fn acceleration_is_limited() {
        let lim = RobotLimits::default();
        let s = step_robot(
            &RobotState::default(),
            UnicycleCommand::new(0.5, -0.5),
            &lim,
            0.1,
        );
        assert!((s.v - 0.1).abs() < 1e-12, "a_max 1 m/s² for 0.1 s");
        assert!((s.omega + 0.2).abs() < 1e-12, "α_max 2 rad/s² for 0.1 s");
        let clamped = lim.clamp_command(UnicycleCommand::new(-1.0, 9.0));
        assert_eq!(clamped, UnicycleCommand::new(0.0, 0.5));
    }
}
