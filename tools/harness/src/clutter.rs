//! The planner in the lockstep harnesses (`pushctl plan`, `eval` in clutter, `bench planner`): the
//! simulator's scans into the planner, the corridor into the controllers.

use push_models::corridor::CorridorField;
use push_models::geometry::OrientedRect;
use push_models::world::WorldConfig;
use push_models::Pose2;
use push_planner::occupancy::ScanRays;
use push_planner::{replan_reason, PlanError, Planner, PlannerConfig};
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

/// The pushed box's footprint at `pose`.
pub fn object_rect(world: &WorldConfig, pose: Pose2) -> OrientedRect {
    OrientedRect::new(pose, world.object.half_x(), world.object.half_y())
}

/// The world's obstacles as rectangles.
pub fn obstacle_rects(world: &WorldConfig) -> Vec<OrientedRect> {
    world.obstacles.iter().map(|o| o.rect()).collect()
}

/// The planner of one episode: integrates every scan, replans by [`replan_reason`], keeps the
/// latest corridor.
pub struct EpisodePlanner {
    /// The pipeline.
    pub planner: Planner,
    /// Goal of the object.
    pub goal: [f64; 2],
    /// The current corridor.
    pub corridor: Option<Arc<CorridorField>>,
    /// Plans made.
    pub plans: usize,
    /// The last planning error, if the last attempt failed.
    pub last_error: Option<PlanError>,
}

impl EpisodePlanner {
    /// An empty map for a goal.
    pub fn new(config: PlannerConfig, goal: [f64; 2]) -> Self {
        EpisodePlanner {
            planner: Planner::new(config),
            goal,
            corridor: None,
            plans: 0,
            last_error: None,
        }
    }

    /// One scan from the simulator; replans when needed. Returns whether the corridor changed.
    pub fn on_scan(&mut self, sim: &mut Simulator) -> bool {
        let scan = sim.scan();
        let s = sim.snapshot();
        let world = sim.world();
        let update = self.planner.integrate_scan(
            &scan_rays(&scan, world),
            Some(&object_rect(world, s.object.pose)),
        );
        let robot = [s.robot.pose.x, s.robot.pose.y];
        let object = [s.object.pose.x, s.object.pose.y];
        if replan_reason(self.corridor.as_deref(), &update.changes, robot, object).is_none() {
            return false;
        }
        self.plans += 1;
        match self.planner.plan(object, self.goal) {
            Ok(f) => {
                self.corridor = Some(Arc::new(f));
                self.last_error = None;
                true
            }
            Err(e) => {
                // Keep the last corridor (if any): the controller goes on inside it.
                self.last_error = Some(e);
                false
            }
        }
    }
}
