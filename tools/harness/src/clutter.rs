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
