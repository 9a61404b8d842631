//! The last check of a command before it goes out (extension, not in the thesis): does holding it
//! for one control period and then braking as hard as the base can keep the robot and the box
//! clear of every obstacle of the planner's map?
//!
//! MPPI's command is a weighted average of sampled sequences (Eq 4.7). Each sample that touched
//! an obstacle paid C_exit, but the average of collision-free samples that pass an obstacle on
//! either side can itself run into it, and C_exit is a cost, not a constraint. So the command is
//! checked as the robot will execute it: the base's velocity controller tracks it for one period
//! ([`step_robot`], the simulator's robot model), then stops at its acceleration limits. The
//! robot's footprint is checked all along that path; the box's too, carried rigidly in the
//! robot's frame while the bumper can reach it (a quasi-static box moves only while pushed and
//! stops with the robot), left where it is otherwise. A command whose path comes closer to an
//! obstacle than `clearance` (and closer than the bodies already are, so that a robot already
//! near a wall may always move away) is replaced by the best sample's first control when that
//! passes, else by a stop.
//!
//! Why braking is always safe: every command sent passed the check, and the check includes the
//! stop that follows it, so the state the next cycle starts from still has a clear stop ahead of
//! it (up to the map, the state estimate and the box's response: the check uses the map the
//! controller has and the box's rigid motion, not the learned model).

use push_models::corridor::CorridorField;
use push_models::kinematics::{step_robot, RobotLimits};
use push_models::world::PushGeometry;
use push_models::{ObjectState, Pose2, RobotState, UnicycleCommand};

/// Substeps a control period is checked at: 10 ms at 10 Hz, 5 mm at the robot's top speed.
const SUBSTEPS: usize = 10;

/// At most this many braking substeps (a stop from any speed within the limits ends sooner).
const MAX_BRAKING_SUBSTEPS: usize = 400;

/// Which command the guard let through.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum GuardVerdict {
    /// The controller's own command was clear (or there was no map to check against).
    #[default]
    Clear,
    /// The controller's command was not; the best sample's first control was.
    BestSample,
    /// Neither was: the robot stops.
    Stop,
}

/// The robot's poses while it holds `cmd` for `dt` and then brakes to a stop, every `dt /`
/// [`SUBSTEPS`], starting with its pose now.
pub fn braking_path(
    robot: &RobotState,
    cmd: UnicycleCommand,
    limits: &RobotLimits,
    dt: f64,
) -> Vec<Pose2> {
    let h = dt / SUBSTEPS as f64;
    let mut state = *robot;
    let mut path = vec![state.pose];
    for _ in 0..SUBSTEPS {
        state = step_robot(&state, cmd, limits, h);
        path.push(state.pose);
    }
    for _ in 0..MAX_BRAKING_SUBSTEPS {
        if state.v == 0.0 && state.omega == 0.0 {
            break;
        }
        state = step_robot(&state, UnicycleCommand::STOP, limits, h);
        path.push(state.pose);
    }
    path
}

/// Points on the boundary of a rectangle of half extents (hx, hy) in its own frame, at most
/// `spacing` apart, corners included: with every point `spacing / 2` clear of the obstacles, so
/// is every edge between them.
pub fn outline_points(hx: f64, hy: f64, spacing: f64) -> Vec<[f64; 2]> {
    let corners = [[hx, hy], [-hx, hy], [-hx, -hy], [hx, -hy]];
    let mut points = Vec::new();
    for i in 0..4 {
        let (a, b) = (corners[i], corners[(i + 1) % 4]);
        let length = ((b[0] - a[0]).powi(2) + (b[1] - a[1]).powi(2)).sqrt();
        let n = (length / spacing.max(1e-3)).ceil().max(1.0) as usize;
        for k in 0..n {
            let t = k as f64 / n as f64;
            points.push([a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1])]);
        }
    }
    points
}

/// The least clearance (m) of the map `field` at the `points` of a body at `pose`.
fn least_clearance(field: &CorridorField, pose: &Pose2, points: &[[f64; 2]]) -> f64 {
    let (sin, cos) = pose.theta.sin_cos();
    points
        .iter()
        .map(|p| {
            let x = pose.x + cos * p[0] - sin * p[1];
            let y = pose.y + sin * p[0] + cos * p[1];
            field.clearance_interpolated(x, y).unwrap_or(f64::INFINITY)
        })
        .fold(f64::INFINITY, f64::min)
}

/// Distance from the centre of `robot` to the box's footprint at `object` (0 inside).
fn distance_to_box(robot: &Pose2, object: &Pose2, half: [f64; 2]) -> f64 {
    let q = object.inverse_transform_point(robot.position());
    let dx = (q.x.abs() - half[0]).max(0.0);
    let dy = (q.y.abs() - half[1]).max(0.0);
    (dx * dx + dy * dy).sqrt()
}

/// The robot and the box of one push, and the map they must stay clear of.
pub struct CollisionGuard<'a> {
    /// The planner's map (its clearance grid).
    pub field: &'a CorridorField,
    /// The robot's and the box's extents.
    pub geometry: &'a PushGeometry,
    /// The robot's limits (its base brakes at `accel_max`, `alpha_max`).
    pub limits: &'a RobotLimits,
    /// The control period, s.
    pub dt: f64,
    /// The least clearance a path may keep from an obstacle, m.
    pub clearance: f64,
}

/// The outlines of the robot and the box in their own frames, points one map cell apart.
struct Outlines {
    robot: Vec<[f64; 2]>,
    object: Vec<[f64; 2]>,
}

impl CollisionGuard<'_> {
    fn outlines(&self) -> Outlines {
        let (g, spacing) = (self.geometry, self.field.geometry.resolution);
        Outlines {
            robot: outline_points(g.robot_length / 2.0, g.robot_width / 2.0, spacing),
            object: outline_points(g.object_size[0] / 2.0, g.object_size[1] / 2.0, spacing),
        }
    }

    /// The least clearance (m) of the two outlines with the robot at `robot` and the box at
    /// `object`.
    fn bodies_clearance(&self, outlines: &Outlines, robot: &Pose2, object: &Pose2) -> f64 {
        least_clearance(self.field, robot, &outlines.robot).min(least_clearance(
            self.field,
            object,
            &outlines.object,
        ))
    }

    /// The least clearance (m) of the robot's and the box's outlines where they are now.
    pub fn clearance_now(&self, robot: &RobotState, object: &ObjectState) -> f64 {
        self.bodies_clearance(&self.outlines(), &robot.pose, &object.pose)
    }

    /// The least clearance (m) of the robot's and the box's outlines along the path of `cmd`
    /// from `robot` and `object` ([`braking_path`]); infinite where the map says nothing.
    pub fn path_clearance(
        &self,
        robot: &RobotState,
        object: &ObjectState,
        cmd: UnicycleCommand,
    ) -> f64 {
        let g = self.geometry;
        let outlines = self.outlines();
        let half = [g.object_size[0] / 2.0, g.object_size[1] / 2.0];
        let path = braking_path(robot, cmd, self.limits, self.dt);
        // The bumper reaches the box within this path: it is carried along it.
        let travel: f64 = path.windows(2).map(|w| w[0].distance(&w[1])).sum();
        let reach = g.robot_length / 2.0 + travel + self.field.geometry.resolution;
        let carried = distance_to_box(&robot.pose, &object.pose, half) <= reach;
        let offset = robot.pose.inverse_transform_point(object.pose.position());
        let turn = object.pose.theta - robot.pose.theta;
        path.iter()
            .map(|pose| {
                let body = if carried {
                    let p = pose.transform_point(offset);
                    Pose2::new(p.x, p.y, pose.theta + turn)
                } else {
                    object.pose
                };
                self.bodies_clearance(&outlines, pose, &body)
            })
            .fold(f64::INFINITY, f64::min)
    }

    /// Whether a path of clearance `along` may go out from bodies of clearance `now` (computed
    /// only when needed): it keeps `clearance`, or comes no closer to an obstacle than the
    /// bodies are now (moving away from a wall they are already near).
    fn passes(&self, along: f64, now: &mut impl FnMut() -> f64) -> bool {
        along >= self.clearance || along >= now()
    }

    /// Whether `cmd` may go out: its path keeps `clearance`, or comes no closer to an obstacle
    /// than the robot and the box are now (moving away from a wall they are already near).
    pub fn allows(&self, robot: &RobotState, object: &ObjectState, cmd: UnicycleCommand) -> bool {
        let along = self.path_clearance(robot, object, cmd);
        self.passes(along, &mut || self.clearance_now(robot, object))
    }

    /// The command to send: `cmd` when it is allowed, else `fallback` when that is, else a stop.
    pub fn choose(
        &self,
        robot: &RobotState,
        object: &ObjectState,
        cmd: UnicycleCommand,
        fallback: UnicycleCommand,
    ) -> (UnicycleCommand, GuardVerdict) {
        let mut known = None;
        let mut now = || *known.get_or_insert_with(|| self.clearance_now(robot, object));
        if self.passes(self.path_clearance(robot, object, cmd), &mut now) {
            (cmd, GuardVerdict::Clear)
        } else if self.passes(self.path_clearance(robot, object, fallback), &mut now) {
            (fallback, GuardVerdict::BestSample)
        } else {
            (UnicycleCommand::STOP, GuardVerdict::Stop)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use push_models::corridor::PathPoint;
    use push_models::grid::GridGeometry;

    /// A 10 × 6 m map at 5 cm with a wall across x ∈ [wall, wall + 0.2]: clearance is the distance
    /// to the wall's nearer face.
    fn wall_field(wall: f64) -> CorridorField {
        let geometry = GridGeometry {
            resolution: 0.05,
            width: 200,
            height: 120,
            origin: [-5.0, -3.0],
        };
        let mut clearance = Vec::with_capacity(geometry.len());
        for _row in 0..geometry.height {
            for i in 0..geometry.width {
                let x = geometry.origin[0] + (i as f64 + 0.5) * geometry.resolution;
                let d = if x < wall {
                    wall - x
                } else if x <= wall + 0.2 {
                    0.0
                } else {
                    x - wall - 0.2
                };
                clearance.push(d as f32);
            }
        }
        let points = vec![PathPoint {
            x: 0.0,
            y: 0.0,
            heading: 0.0,
            radius: 1.0,
            remaining: 0.0,
        }];
        CorridorField::new(geometry, points, 2.0)
            .with_clearance(clearance)
            .unwrap()
    }

    fn pushing(x: f64, v: f64) -> (RobotState, ObjectState) {
        let g = PushGeometry::default();
        let robot = RobotState {
            pose: Pose2::new(x, 0.0, 0.0),
            v,
            omega: 0.0,
        };
        let object = ObjectState {
            pose: Pose2::new(x + g.robot_length / 2.0 + g.object_size[0] / 2.0, 0.0, 0.0),
            ..ObjectState::default()
        };
        (robot, object)
    }

    fn guard<'a>(
        field: &'a CorridorField,
        geometry: &'a PushGeometry,
        limits: &'a RobotLimits,
    ) -> CollisionGuard<'a> {
        CollisionGuard {
            field,
            geometry,
            limits,
            dt: 0.1,
            clearance: 0.03,
        }
    }

    #[test]
    fn the_braking_path_holds_the_command_then_stops_within_the_limits() {
        let limits = RobotLimits::default();
        let robot = RobotState {
            pose: Pose2::new(0.0, 0.0, 0.0),
            v: 0.5,
            omega: 0.0,
        };
        let path = braking_path(&robot, UnicycleCommand::new(0.5, 0.0), &limits, 0.1);
        let end = path.last().unwrap();
        // 0.05 m in the period, then v² / 2a = 0.125 m of braking.
        assert!((end.x - 0.175).abs() < 1e-3, "{end:?}");
        assert_eq!(path.len(), 1 + 10 + 50);
    }

    #[test]
    fn the_outline_is_dense_and_closed() {
        let points = outline_points(0.5, 0.3, 0.05);
        assert_eq!(points.len(), 2 * 20 + 2 * 12);
        assert!(points.contains(&[0.5, 0.3]) && points.contains(&[-0.5, -0.3]));
        for w in points.windows(2) {
            let d = ((w[1][0] - w[0][0]).powi(2) + (w[1][1] - w[0][1]).powi(2)).sqrt();
            assert!(d <= 0.05 + 1e-12, "{d}");
        }
    }

    #[test]
    fn a_push_that_would_carry_the_box_into_a_wall_is_stopped_and_a_clear_one_passes() {
        let (g, limits) = (PushGeometry::default(), RobotLimits::default());
        // The box's front face is at x + 0.495 + size; the wall 0.12 m beyond it.
        let (robot, object) = pushing(0.0, 0.3);
        let front = object.pose.x + g.object_size[0] / 2.0;
        let field = wall_field(front + 0.12);
        let guard = guard(&field, &g, &limits);
        let on = UnicycleCommand::new(0.5, 0.0);
        // 0.03 + 0.05 (period at 0.3-0.5 m/s) + 0.125 braking > 0.12 - 0.03.
        assert!(!guard.allows(&robot, &object, on));
        assert_eq!(
            guard.choose(&robot, &object, on, on),
            (UnicycleCommand::STOP, GuardVerdict::Stop)
        );
        // Stopping (0.045 m of braking from 0.3 m/s) keeps 0.075 m: the fallback goes out.
        let slow = UnicycleCommand::new(0.0, 0.0);
        assert_eq!(
            guard.choose(&robot, &object, on, slow),
            (slow, GuardVerdict::BestSample)
        );
        // With the wall 1 m ahead, the push goes on.
        let far = wall_field(front + 1.0);
        let guard = CollisionGuard {
            field: &far,
            ..guard
        };
        assert_eq!(
            guard.choose(&robot, &object, on, slow),
            (on, GuardVerdict::Clear)
        );
    }

    #[test]
    fn near_a_wall_already_the_robot_may_stop_but_not_push_on() {
        let (g, limits) = (PushGeometry::default(), RobotLimits::default());
        let (robot, object) = pushing(0.0, 0.0);
        let front = object.pose.x + g.object_size[0] / 2.0;
        // The box 3 cm from the wall: inside the clearance already.
        let field = wall_field(front + 0.03);
        let guard = CollisionGuard {
            clearance: 0.05,
            ..guard(&field, &g, &limits)
        };
        assert!(guard.allows(&robot, &object, UnicycleCommand::STOP));
        assert!(!guard.allows(&robot, &object, UnicycleCommand::new(0.2, 0.0)));
    }

    #[test]
    fn a_box_out_of_the_bumpers_reach_stays_where_it_is() {
        let (g, limits) = (PushGeometry::default(), RobotLimits::default());
        let (robot, mut object) = pushing(0.0, 0.0);
        // The box 2 m ahead, 5 cm from the wall: turning in place is clear, as it does not move.
        object.pose.x += 2.0;
        let front = object.pose.x + g.object_size[0] / 2.0;
        let field = wall_field(front + 0.05);
        let guard = CollisionGuard {
            clearance: 0.02,
            ..guard(&field, &g, &limits)
        };
        assert!(guard.allows(&robot, &object, UnicycleCommand::new(0.0, 0.5)));
    }
}
