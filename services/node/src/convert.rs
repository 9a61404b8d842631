//! Conversions between the wire types and the model types of `push-models`.

use push_models::corridor::{
    normalized_corridor, CorridorError, CorridorField, PathPoint, NO_POINT,
};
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
    let nearest = match nearest_from_msg(&c.nearest, geometry.len(), points.len())? {
        Some(n) => n,
        // A planner that does not send it: recompute it (and M with it, which equals the
        // planner's values: the same function of the same points).
        None => normalized_corridor(&geometry, &points, cap).1,
    };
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

/// The nearest path point of every cell from the wire's index + 1 (0: none): `None` when the
/// message has none, an error when it does not fill the grid or names a point the path lacks.
fn nearest_from_msg(
    wire: &[u32],
    cells: usize,
    points: usize,
) -> Result<Option<Vec<u32>>, CorridorError> {
    if wire.is_empty() {
        return Ok(None);
    }
    if wire.len() != cells {
        return Err(CorridorError::NearestSize {
            got: wire.len(),
            cells,
        });
    }
    wire.iter()
        .enumerate()
        .map(|(c, &v)| match v {
            0 => Ok(NO_POINT),
            v if (v as usize) <= points => Ok(v - 1),
            _ => Err(CorridorError::NearestPoint(c)),
        })
        .collect::<Result<Vec<u32>, _>>()
        .map(Some)
}

/// A corridor field to the wire (the normalised grid, the clearance, the path points and the
/// nearest point of every cell).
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
        nearest: field
            .nearest
            .iter()
            .map(|&k| if k == NO_POINT { 0 } else { k + 1 })
            .collect(),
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

#[cfg(test)]
mod tests {
    use super::*;
    use push_models::corridor::resample_path;
    use push_models::grid::GridGeometry;

    /// A corridor along y = 0 on a 3 m × 2 m grid, with a clearance grid.
    fn field() -> CorridorField {
        let g = GridGeometry {
            resolution: 0.05,
            width: 60,
            height: 40,
            origin: [-0.5, -1.0],
        };
        let mut points = resample_path(&[[0.0, 0.0], [2.0, 0.0]], 0.1);
        points.iter_mut().for_each(|p| p.radius = 0.4);
        let clearance = (0..g.len()).map(|c| (c % 7) as f32 * 0.1).collect();
        CorridorField::new(g, points, 2.0)
            .with_clearance(clearance)
            .unwrap_or_else(|e| panic!("{e}"))
    }

    #[test]
    fn a_corridor_crosses_the_wire_with_its_nearest_points_and_a_receiver_without_them_recomputes_them(
    ) {
        let f = field();
        let m = corridor_to_msg(&f, msg::Header::default(), [2.0, 0.0]);
        assert_eq!(m.nearest.len(), f.geometry.len());
        // Some cells are out of every point's reach (sent as 0) and some are not.
        assert!(m.nearest.contains(&0) && m.nearest.iter().any(|&k| k > 0));
        let back = corridor_from_msg(&m, 2.0).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(back.nearest, f.nearest);
        assert_eq!(back.normalized, f.normalized);
        assert_eq!(back.clearance, f.clearance);
        assert_eq!(back.fingerprint(), f.fingerprint());
        // An older planner sends none: the same field, found again.
        let older = msg::Corridor {
            nearest: Vec::new(),
            ..m.clone()
        };
        let again = corridor_from_msg(&older, 2.0).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(again.nearest, f.nearest);
    }

    #[test]
    fn nearest_points_that_do_not_fit_the_grid_or_the_path_are_refused() {
        let f = field();
        let m = corridor_to_msg(&f, msg::Header::default(), [2.0, 0.0]);
        let short = msg::Corridor {
            nearest: m.nearest[1..].to_vec(),
            ..m.clone()
        };
        assert!(matches!(
            corridor_from_msg(&short, 2.0),
            Err(CorridorError::NearestSize { got, cells }) if got + 1 == cells
        ));
        let mut unknown = m.clone();
        unknown.nearest[17] = f.points.len() as u32 + 1;
        assert_eq!(
            corridor_from_msg(&unknown, 2.0).err(),
            Some(CorridorError::NearestPoint(17))
        );
        // The last point is index + 1 = its count.
        let mut last = m;
        last.nearest[17] = f.points.len() as u32;
        let field = corridor_from_msg(&last, 2.0).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(field.nearest[17] as usize, f.points.len() - 1);
    }
}
