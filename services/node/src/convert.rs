//! Conversions between the wire types and the model types of `push-models`.

use push_models::corridor::{normalized_corridor, CorridorError, CorridorField, PathPoint};
use push_models::grid::GridGeometry;
use push_models::kinematics::RobotLimits;
use push_models::rollout::{RolloutOutput, RolloutSpec};
use push_models::types::{ObjectState, Pose2, RobotState, UnicycleCommand};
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
        substeps: spec.substeps as u32,
        limits: Some(limits_to_msg(&spec.limits)),
    }
}

/// Wire robot limits.
pub fn limits_to_msg(l: &RobotLimits) -> msg::RobotLimits {
    msg::RobotLimits {
        v_min: l.v_min,
        v_max: l.v_max,
        omega_max: l.omega_max,
        accel_max: l.accel_max,
        alpha_max: l.alpha_max,
    }
}

/// Model robot limits from the wire.
pub fn limits_from_msg(l: &msg::RobotLimits) -> RobotLimits {
    RobotLimits {
        v_min: l.v_min,
        v_max: l.v_max,
        omega_max: l.omega_max,
        accel_max: l.accel_max,
        alpha_max: l.alpha_max,
    }
}

/// The rollout a request asks for: its shape and its physics (`None` for a request that carries
/// no physics, from an older client).
pub fn rollout_spec_from_msg(req: &msg::RolloutRequest) -> Option<RolloutSpec> {
    let limits = req.limits.as_ref()?;
    (req.substeps > 0).then(|| RolloutSpec {
        samples: req.samples as usize,
        horizon: req.horizon as usize,
        dt: req.dt,
        substeps: req.substeps as usize,
        limits: limits_from_msg(limits),
    })
}

/// The rollouts a model server answered with.
pub fn rollout_output_from_msg(reply: msg::RolloutReply) -> RolloutOutput {
    RolloutOutput {
        object_mean: reply.object_mean,
        object_var: reply.object_var,
        robot: reply.robot,
    }
}

/// A corridor field from the wire, checking sizes and values.
pub fn corridor_from_msg(c: &msg::Corridor, cap: f64) -> Result<CorridorField, CorridorError> {
    let g = c.normalized.as_ref().ok_or(CorridorError::NoGrid)?;
    let origin = g.origin.as_ref().map_or([0.0, 0.0], |o| [o.x, o.y]);
    let geometry = GridGeometry {
        resolution: g.resolution,
        width: g.width as usize,
        height: g.height as usize,
        origin,
    };
    geometry.validate().map_err(CorridorError::Geometry)?;
    if g.values.len() != geometry.len() {
        return Err(CorridorError::Size {
            got: g.values.len(),
            width: g.width,
            height: g.height,
        });
    }
    if c.path.is_empty() {
        return Err(CorridorError::NoPath);
    }
    let mut points: Vec<PathPoint> = Vec::with_capacity(c.path.len());
    for (i, p) in c.path.iter().enumerate() {
        if !(p.x.is_finite()
            && p.y.is_finite()
            && p.heading.is_finite()
            && p.radius.is_finite()
            && p.radius >= 0.0)
        {
            return Err(CorridorError::BadPoint(i));
        }
        points.push(PathPoint {
            x: p.x,
            y: p.y,
            heading: p.heading,
            radius: p.radius,
            remaining: 0.0,
        });
    }
    for i in (0..points.len().saturating_sub(1)).rev() {
        points[i].remaining = points[i + 1].remaining
            + (points[i + 1].x - points[i].x).hypot(points[i + 1].y - points[i].y);
    }
    // The nearest-point field is not on the wire; recompute it (and M with it, which equals
    // the planner's values: the same function of the same points).
    let (_, nearest) = normalized_corridor(&geometry, &points, cap);
    let field = CorridorField {
        geometry,
        normalized: g.values.clone(),
        nearest,
        points,
        cap,
        clearance: Vec::new(),
    };
    match c.clearance.as_ref() {
        Some(cl) => {
            let same = cl.width == g.width
                && cl.height == g.height
                && cl.resolution == g.resolution
                && cl.origin == g.origin;
            if !same {
                return Err(CorridorError::ClearanceGrid);
            }
            field.with_clearance(cl.values.clone())
        }
        None => Ok(field),
    }
}

/// A corridor field to the wire (the normalised grid, the clearance and the path points).
pub fn corridor_to_msg(
    field: &CorridorField,
    header: msg::Header,
    goal: [f64; 2],
) -> msg::Corridor {
    let g = &field.geometry;
    let grid = |values: &Vec<f32>| msg::FloatGrid {
        resolution: g.resolution,
        width: g.width as u32,
        height: g.height as u32,
        origin: Some(msg::Pose2D {
            x: g.origin[0],
            y: g.origin[1],
            theta: 0.0,
        }),
        values: values.clone(),
    };
    msg::Corridor {
        goal: Some(msg::Goal {
            header: Some(header.clone()),
            x: goal[0],
            y: goal[1],
            tolerance: 0.0,
        }),
        header: Some(header),
        status: msg::CorridorStatus::Ok as i32,
        message: String::new(),
        path: field
            .points
            .iter()
            .map(|p| msg::CorridorPoint {
                x: p.x,
                y: p.y,
                heading: p.heading,
                radius: p.radius,
            })
            .collect(),
        normalized: Some(grid(&field.normalized)),
        clearance: (!field.clearance.is_empty()).then(|| grid(&field.clearance)),
    }
}
