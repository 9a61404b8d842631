//! The planner in the lockstep harnesses (`pushctl plan`, `eval` in clutter, `bench planner`): the
//! simulator's scans into the planner, the corridor into the controllers.

use push_models::corridor::CorridorField;
use push_models::geometry::OrientedRect;
use push_models::world::WorldConfig;
use push_models::Pose2;
use push_planner::occupancy::ScanRays;
use push_planner::{OnNoPath, PlannerConfig, Replan, Replanner};
use push_sim::physics::Scan;
use push_sim::Simulator;
use std::sync::Arc;

/// A simulator scan as the planner reads it.
pub fn scan_rays<'a>(scan: &'a Scan, world: &WorldConfig) -> ScanRays<'a> {
    ScanRays {
        origin: [scan.pose.x, scan.pose.y],
        heading: scan.pose.theta,
        angle_min: scan.angle_min,
        angle_increment: scan.angle_increment,
        range_min: world.lidar.range_min,
        range_max: world.lidar.range_max,
        ranges: &scan.ranges,
    }
}

/// Why `goal` cannot be a push's goal in `world`, checked before anything starts: outside the
/// physical envelope every service enforces (the controller would refuse every cycle and the
/// robot never move), or where the box cannot lie (its footprint touches an obstacle at every
/// heading, e.g. obstacles-2's block at (3, 0)). `None`: a goal the box fits at.
pub fn goal_problem(world: &WorldConfig, goal: [f64; 2]) -> Option<String> {
    if let Err(e) = push_models::envelope::Envelope::default().check_goal(goal) {
        return Some(e.to_string());
    }
    let fits = goal_headings().any(|theta| !object_touches_obstacle(world, goal, theta));
    (!fits).then(|| {
        format!(
            "goal ({:?}, {:?}) is inside an obstacle: the {} touches one there at every heading",
            goal[0],
            goal[1],
            world.object.shape.as_str()
        )
    })
}

/// The headings a goal is tried at: every eighth of a half turn (a rectangle repeats after one).
pub fn goal_headings() -> impl Iterator<Item = f64> {
    (0..8).map(|k| k as f64 * std::f64::consts::PI / 8.0)
}

/// Whether the pushed object's footprint at `position` with heading `theta` touches an obstacle.
pub fn object_touches_obstacle(world: &WorldConfig, position: [f64; 2], theta: f64) -> bool {
    let at = object_rect(world, Pose2::new(position[0], position[1], theta));
    world.obstacles.iter().any(|o| o.rect().overlaps(&at))
}

/// The pushed box's footprint at `pose`.
pub fn object_rect(world: &WorldConfig, pose: Pose2) -> OrientedRect {
    OrientedRect::new(pose, world.object.half_x(), world.object.half_y())
}

/// The world's obstacles as rectangles.
pub fn obstacle_rects(world: &WorldConfig) -> Vec<OrientedRect> {
    world.obstacles.iter().map(|o| o.rect()).collect()
}

/// The planner of one episode: the planner service's core ([`Replanner`]) fed with the
/// simulator's scans. A failed replan keeps the last corridor (the controller goes on inside it).
pub struct EpisodePlanner {
    /// The scan → replan loop.
    pub replanner: Replanner,
    /// Goal of the object.
    pub goal: [f64; 2],
}

impl EpisodePlanner {
    /// An empty map for a goal.
    pub fn new(config: PlannerConfig, goal: [f64; 2]) -> Self {
        EpisodePlanner {
            replanner: Replanner::new(config, OnNoPath::KeepLast),
            goal,
        }
    }

    /// The current corridor.
    pub fn corridor(&self) -> Option<&Arc<CorridorField>> {
        self.replanner.corridor()
    }

    /// One scan from the simulator; replans when needed. Returns whether the corridor changed.
    pub fn on_scan(&mut self, sim: &mut Simulator) -> bool {
        let scan = sim.scan();
        let s = sim.snapshot();
        let world = sim.world();
        let outcome = self.replanner.on_scan(
            &scan_rays(&scan, world),
            &object_rect(world, s.object.pose),
            [s.robot.pose.x, s.robot.pose.y],
            Some(self.goal),
        );
        matches!(outcome, Replan::Planned { .. })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::Path;

    #[test]
    fn a_goal_outside_the_envelope_or_inside_an_obstacle_is_refused_with_the_reason() {
        let open = WorldConfig::load_or_default(None).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(goal_problem(&open, [3.0, 0.0]), None);
        for far in [[2000.0, 0.0], [1e308, 0.0], [0.0, f64::NAN]] {
            let why = goal_problem(&open, far).unwrap_or_default();
            assert!(why.contains("envelope") || why.contains("finite"), "{why}");
        }
        let block = WorldConfig::load(Path::new("obstacles-2")).unwrap_or_else(|e| panic!("{e}"));
        let why = goal_problem(&block, [3.0, 0.0]).unwrap_or_default();
        assert!(why.contains("inside an obstacle"), "{why}");
        assert_eq!(goal_problem(&block, [5.5, 0.0]), None, "Table 5.3's goal");
    }
}
