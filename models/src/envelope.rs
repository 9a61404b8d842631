//! The physical envelope every service checks what it consumes and produces against, in one
//! place: finite values, positions on a lab's floor, speeds a ground robot and a pushed box can
//! have, commands within the robot's limits. A value outside it is refused with the field named
//! (a state at x = 1e30 is finite but no robot is there; MPPI's costs turn it into NaN).

use crate::kinematics::RobotLimits;
use crate::types::{ObjectState, RobotState, UnicycleCommand};
use thiserror::Error;

/// What is physically possible here.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Envelope {
    /// Largest |x| and |y| of a position, m (a lab's floor with a wide margin).
    pub half_extent: f64,
    /// Largest linear speed of a body, m/s.
    pub max_speed: f64,
    /// Largest angular speed of a body, rad/s.
    pub max_turn_rate: f64,
}

impl Default for Envelope {
    /// 1 km around the origin, 10 m/s and 20 rad/s: far beyond a Husky and a pushed box, far
    /// below what overflows the costs.
    fn default() -> Self {
        Envelope {
            half_extent: 1000.0,
            max_speed: 10.0,
            max_turn_rate: 20.0,
        }
    }
}

/// A value outside the envelope.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum EnvelopeError {
    /// Not a finite number.
    #[error("{0} is not finite")]
    NonFinite(&'static str),
    /// Finite but physically impossible here.
    #[error("{field} = {} is outside the envelope (|{field}| <= {limit})", short(*value))]
    Outside {
        /// Which value.
        field: &'static str,
        /// Its value.
        value: f64,
        /// The bound.
        limit: f64,
    },
}

/// A number as a person reads it: 1e308 as `1e308`, not 309 digits.
fn short(v: f64) -> String {
    if v.abs() >= 1e6 {
        format!("{v:e}")
    } else {
        format!("{v}")
    }
}

impl Envelope {
    fn check(&self, field: &'static str, value: f64, limit: f64) -> Result<(), EnvelopeError> {
        if !value.is_finite() {
            return Err(EnvelopeError::NonFinite(field));
        }
        if value.abs() > limit {
            return Err(EnvelopeError::Outside {
                field,
                value,
                limit,
            });
        }
        Ok(())
    }

    /// A position (x, y) and heading.
    pub fn check_pose(
        &self,
        what: [&'static str; 3],
        x: f64,
        y: f64,
        theta: f64,
    ) -> Result<(), EnvelopeError> {
        self.check(what[0], x, self.half_extent)?;
        self.check(what[1], y, self.half_extent)?;
        // Any finite heading is an angle; a huge one has lost its precision.
        self.check(what[2], theta, 1e6)
    }

    /// The robot's and the box's state.
    pub fn check_state(&self, r: &RobotState, o: &ObjectState) -> Result<(), EnvelopeError> {
        self.check_pose(
            ["robot.x", "robot.y", "robot.theta"],
            r.pose.x,
            r.pose.y,
            r.pose.theta,
        )?;
        self.check("robot.v", r.v, self.max_speed)?;
        self.check("robot.omega", r.omega, self.max_turn_rate)?;
        self.check_pose(
            ["object.x", "object.y", "object.theta"],
            o.pose.x,
            o.pose.y,
            o.pose.theta,
        )?;
        self.check("object.vx", o.vx, self.max_speed)?;
        self.check("object.vy", o.vy, self.max_speed)?;
        self.check("object.omega", o.omega, self.max_turn_rate)
    }

    /// A goal position.
    pub fn check_goal(&self, g: [f64; 2]) -> Result<(), EnvelopeError> {
        self.check("goal.x", g[0], self.half_extent)?;
        self.check("goal.y", g[1], self.half_extent)
    }

    /// A command to send: finite and within the robot's velocity limits.
    pub fn check_command(
        &self,
        c: &UnicycleCommand,
        limits: &RobotLimits,
    ) -> Result<(), EnvelopeError> {
        if !c.v.is_finite() {
            return Err(EnvelopeError::NonFinite("command.v"));
        }
        if !c.omega.is_finite() {
            return Err(EnvelopeError::NonFinite("command.omega"));
        }
        // Within the limits up to rounding.
        let eps = 1e-9;
        if c.v < limits.v_min - eps || c.v > limits.v_max + eps {
            return Err(EnvelopeError::Outside {
                field: "command.v",
                value: c.v,
                limit: limits.v_max.max(limits.v_min.abs()),
            });
        }
        self.check("command.omega", c.omega, limits.omega_max + eps)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::types::Pose2;

    #[test]
    fn finite_but_absurd_states_goals_and_commands_are_refused_with_the_field_named() {
        let e = Envelope::default();
        let r = RobotState::at_rest(Pose2::new(-0.655, 0.0, 0.0));
        let o = ObjectState::at_rest(Pose2::new(0.0, 0.0, 0.0));
        assert!(e.check_state(&r, &o).is_ok());
        let far = RobotState::at_rest(Pose2::new(1e30, 0.0, 0.0));
        assert!(matches!(
            e.check_state(&far, &o),
            Err(EnvelopeError::Outside {
                field: "robot.x",
                ..
            })
        ));
        let nan = ObjectState { vx: f64::NAN, ..o };
        assert_eq!(
            e.check_state(&r, &nan),
            Err(EnvelopeError::NonFinite("object.vx"))
        );
        assert!(e.check_goal([3.0, 0.0]).is_ok());
        assert_eq!(
            e.check_goal([1e308, 0.0]).map_err(|e| e.to_string()),
            Err("goal.x = 1e308 is outside the envelope (|goal.x| <= 1000)".to_string())
        );
        assert!(e.check_goal([0.0, f64::INFINITY]).is_err());
        let l = RobotLimits::default();
        assert!(e
            .check_command(&UnicycleCommand::new(0.5, -0.5), &l)
            .is_ok());
        assert!(e
            .check_command(&UnicycleCommand::new(0.51, 0.0), &l)
            .is_err());
        assert!(e
            .check_command(&UnicycleCommand::new(f64::NAN, 0.0), &l)
            .is_err());
        assert!(e
            .check_command(&UnicycleCommand::new(0.1, 0.6), &l)
            .is_err());
    }
}
