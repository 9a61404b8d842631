//! Conversions between the wire types and the model types of `push-models`.

use push_models::corridor::{normalized_corridor, CorridorError, CorridorField, PathPoint};
use push_models::costs::{CostWeights, PushGeometry, TERMS};
use push_models::grid::GridGeometry;
use push_models::kinematics::RobotLimits;
use push_models::rollout::{RolloutOutput, RolloutSpec};
use push_models::sampling::{generator_state, NoiseSpec};
use push_models::scoring::{SampleTrajectory, Scores, ScoringContext, TermStats};
use push_models::types::{ObjectState, Pose2, RobotState, UnicycleCommand};
use push_proto::msg;
use std::sync::Arc;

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
        sampling: None,
        scoring: None,
        ..Default::default()
    }
}

/// The wire's precision of a model's one.
pub fn precision_to_msg(p: push_models::inference::Precision) -> msg::Precision {
    match p {
        push_models::inference::Precision::F32 => msg::Precision::F32,
        push_models::inference::Precision::Bf16 => msg::Precision::Bf16,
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

/// A scoring context or a scored reply that cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum ScoringWireError {
    /// The weights do not parse as `CostWeights`.
    #[error("scoring weights: {0}")]
    Weights(String),
    /// The corridor is not a usable field.
    #[error("scoring corridor: {0}")]
    Corridor(#[from] CorridorError),
    /// A term the client does not know.
    #[error("unknown cost term {0:?}")]
    UnknownTerm(String),
    /// A trajectory of the wrong length or sample.
    #[error("trajectory: {0}")]
    Trajectory(String),
}

/// A cycle's noise on the wire (the nominal sequence, the noise, the sampling limits); `None`
/// when the generator's state cannot be read (then send the controls).
pub fn sampling_to_msg(
    nominal: &[[f64; 2]],
    noise: &NoiseSpec,
    limits: &RobotLimits,
) -> Option<msg::ControlSampling> {
    let state = generator_state(&noise.generator)?;
    Some(msg::ControlSampling {
        nominal: nominal.iter().flatten().copied().collect(),
        std_v: noise.std[0],
        std_omega: noise.std[1],
        correlation: noise.correlation,
        generator_lo: state as u64,
        generator_hi: (state >> 64) as u64,
        limits: Some(limits_to_msg(limits)),
    })
}

/// A cycle's nominal sequence, noise and sampling limits from the wire (`None` without limits).
pub fn sampling_from_msg(
    s: &msg::ControlSampling,
) -> Option<(Vec<[f64; 2]>, NoiseSpec, RobotLimits)> {
    let limits = limits_from_msg(s.limits.as_ref()?);
    let nominal = s.nominal.chunks_exact(2).map(|u| [u[0], u[1]]).collect();
    let state = (s.generator_hi as u128) << 64 | s.generator_lo as u128;
    let noise = NoiseSpec {
        std: [s.std_v, s.std_omega],
        correlation: s.correlation,
        generator: rand_pcg::Pcg64Mcg::new(state),
    };
    Some((nominal, noise, limits))
}

/// A scoring context on the wire (its corridor as the planner sends one).
pub fn scoring_context_to_msg(c: &ScoringContext) -> msg::ScoringContext {
    let g = &c.geometry;
    msg::ScoringContext {
        // Serialising a struct of numbers cannot fail.
        weights_json: serde_json::to_string(&c.weights).unwrap_or_default(),
        robot_length: g.robot_length,
        robot_width: g.robot_width,
        bumper_half_angle_deg: g.bumper_half_angle_deg,
        object_size_x: g.object_size[0],
        object_size_y: g.object_size[1],
        goal_x: c.goal[0],
        goal_y: c.goal[1],
        corridor: c
            .corridor
            .as_deref()
            .map(|f| corridor_to_msg(f, msg::Header::default(), c.goal)),
    }
}

/// A scoring context from the wire; `cap` is the corridor's M beyond reach (the controller's).
pub fn scoring_context_from_msg(
    c: &msg::ScoringContext,
    cap: f64,
) -> Result<ScoringContext, ScoringWireError> {
    let weights: CostWeights = serde_json::from_str(&c.weights_json)
        .map_err(|e| ScoringWireError::Weights(e.to_string()))?;
    let corridor = match &c.corridor {
        Some(m) => Some(Arc::new(corridor_from_msg(m, cap)?)),
        None => None,
    };
    Ok(ScoringContext {
        weights,
        geometry: PushGeometry {
            robot_length: c.robot_length,
            robot_width: c.robot_width,
            bumper_half_angle_deg: c.bumper_half_angle_deg,
            object_size: [c.object_size_x, c.object_size_y],
        },
        goal: [c.goal_x, c.goal_y],
        corridor,
    })
}

/// A sample's trajectory on the wire.
pub fn trajectory_to_msg(t: &SampleTrajectory) -> msg::Trajectory2D {
    msg::Trajectory2D {
        robot: t.robot.iter().map(pose_to_msg).collect(),
        object: t.object.iter().map(pose_to_msg).collect(),
        cost: t.cost,
        weight: 0.0,
        sample: t.index as u32,
    }
}

/// The scores of a scored rollout reply into it (its arrays stay empty). `weights` gives each
/// term's weight beside its statistics.
pub fn scores_to_reply(reply: &mut msg::RolloutReply, scores: &Scores, weights: &CostWeights) {
    reply.costs = scores.costs.clone();
    reply.best_sample = scores.best as u32;
    reply.terms = scores
        .terms
        .iter()
        .map(|s| msg::CostTermStats {
            name: s.name.into(),
            weight: weights.weight_of(s.name),
            mean: s.mean,
            min: s.min,
            max: s.max,
            chosen: s.best,
        })
        .collect();
    reply.trajectories = scores.trajectories.iter().map(trajectory_to_msg).collect();
}

/// The scores of a scored rollout reply (validated: K finite costs, the best in range), checked
/// against the samples `k` and horizon `t` the client asked for: every term known, every
/// trajectory T poses long and of a sample in range.
pub fn scores_from_reply(reply: msg::RolloutReply, t: usize) -> Result<Scores, ScoringWireError> {
    let k = reply.costs.len();
    let terms = reply
        .terms
        .into_iter()
        .map(|s| {
            let name = TERMS
                .iter()
                .find(|n| **n == s.name)
                .ok_or(ScoringWireError::UnknownTerm(s.name))?;
            Ok(TermStats {
                name,
                mean: s.mean,
                min: s.min,
                max: s.max,
                best: s.chosen,
            })
        })
        .collect::<Result<Vec<_>, ScoringWireError>>()?;
    let trajectories = reply
        .trajectories
        .into_iter()
        .map(|m| {
            if m.robot.len() != t || m.object.len() != t || m.sample as usize >= k {
                return Err(ScoringWireError::Trajectory(format!(
                    "sample {} with {} robot and {} object poses (K={k}, T={t})",
                    m.sample,
                    m.robot.len(),
                    m.object.len()
                )));
            }
            Ok(SampleTrajectory {
                index: m.sample as usize,
                cost: m.cost,
                robot: m.robot.iter().map(pose_from_msg).collect(),
                object: m.object.iter().map(pose_from_msg).collect(),
            })
        })
        .collect::<Result<Vec<_>, ScoringWireError>>()?;
    Ok(Scores {
        costs: reply.costs,
        terms,
        best: reply.best_sample as usize,
        trajectories,
    })
}
