//! Conversions between the wire types and the model types of `push-models`.

use crate::rollout::{RolloutOutput, RolloutSpec};
use crate::types::{ObjectState, Pose2, RobotState, UnicycleCommand};
use push_proto::msg;

/// Wire pose from a model pose.
pub fn pose_to_msg(p: &Pose2) -> msg::Pose2D {
    msg::Pose2D {
        x: p.x,
        y: p.y,
        theta: p.theta,
    }
}

/// Model pose from a wire pose.
pub fn pose_from_msg(p: &msg::Pose2D) -> Pose2 {
    Pose2::new(p.x, p.y, p.theta)
}

/// Wire robot state.
pub fn robot_to_msg(r: &RobotState, header: msg::Header) -> msg::RobotState {
    msg::RobotState {
        header: Some(header),
        x: r.pose.x,
        y: r.pose.y,
        theta: r.pose.theta,
        v: r.v,
        omega: r.omega,
        covariance: Vec::new(),
    }
}

/// Model robot state from the wire.
pub fn robot_from_msg(r: &msg::RobotState) -> RobotState {
    RobotState {
        pose: Pose2::new(r.x, r.y, r.theta),
        v: r.v,
        omega: r.omega,
    }
}

/// Wire object state.
pub fn object_to_msg(o: &ObjectState, header: msg::Header) -> msg::ObjectState {
    msg::ObjectState {
        header: Some(header),
        x: o.pose.x,
        y: o.pose.y,
        theta: o.pose.theta,
        vx: o.vx,
        vy: o.vy,
        omega: o.omega,
        covariance: Vec::new(),
    }
}

/// Model object state from the wire.
pub fn object_from_msg(o: &msg::ObjectState) -> ObjectState {
    ObjectState {
        pose: Pose2::new(o.x, o.y, o.theta),
        vx: o.vx,
        vy: o.vy,
        omega: o.omega,
    }
}

/// Model command from the wire.
pub fn command_from_msg(c: &msg::VelocityCommand) -> UnicycleCommand {
    UnicycleCommand::new(c.v, c.omega)
}

/// Wire command.
pub fn command_to_msg(c: &UnicycleCommand, header: msg::Header) -> msg::VelocityCommand {
    msg::VelocityCommand {
        header: Some(header),
        v: c.v,
        omega: c.omega,
    }
}

/// Robot and object of a validated `PushState` (validation guarantees both are present).
pub fn push_state_from_msg(s: &msg::PushState) -> Option<(RobotState, ObjectState)> {
    Some((
        robot_from_msg(s.robot.as_ref()?),
        object_from_msg(s.object.as_ref()?),
    ))
}

/// The rollout query of one control cycle (DESIGN: one query per cycle, never one per step): the
/// start states, the K × T × 2 controls and the shape of `spec`, every part stamped with `header`.
pub fn rollout_request_to_msg(
    header: msg::Header,
    model: &str,
    robot: &RobotState,
    object: &ObjectState,
    spec: &RolloutSpec,
    controls: Vec<f32>,
) -> msg::RolloutRequest {
    msg::RolloutRequest {
        header: Some(header.clone()),
        model: model.to_string(),
        robot: Some(robot_to_msg(robot, header.clone())),
        object: Some(object_to_msg(object, header)),
        samples: spec.samples as u32,
        horizon: spec.horizon as u32,
        dt: spec.dt,
        controls,
    }
}

/// The rollouts a model server answered with.
pub fn rollout_output_from_msg(reply: msg::RolloutReply) -> RolloutOutput {
    RolloutOutput {
        object_mean: reply.object_mean,
        object_var: reply.object_var,
        robot: reply.robot,
    }
}
