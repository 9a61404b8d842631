//! The scan → map → replan loop, without I/O: what the planner service runs on every scan from
//! the mesh and what the in-process evaluation runs on every simulated scan. A corridor is planned
//! again for a new goal and when [`replan_reason`] says so (no corridor, an obstacle inside it,
//! robot or box outside it).

use crate::occupancy::ScanRays;
use crate::planner::{replan_reason, PlanError, Planner, PlannerConfig};
use push_models::corridor::CorridorField;
use push_models::geometry::OrientedRect;
use std::sync::Arc;

/// What becomes of the current corridor when replanning finds no path.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum OnNoPath {
    /// Keep it: the controller goes on inside the last corridor (the in-process evaluation).
    KeepLast,
    /// Drop it: the service tells the controller there is no path, and it stands still.
    Drop,
}

/// What one scan led to.
#[derive(Debug, Clone)]
pub enum Replan {
    /// No reason to plan again.
    Unchanged,
    /// A new corridor, and why it was planned.
    Planned {
        /// Why.
        reason: &'static str,
        /// The corridor.
        field: Arc<CorridorField>,
    },
    /// Planning again found no path.
    NoPath {
        /// Why it planned.
        reason: &'static str,
        /// Why there is no path.
        error: PlanError,
    },
}

/// The planner of a run: integrates every scan, replans when needed, keeps the latest corridor.
pub struct Replanner {
    /// The pipeline (map, costmap, Voronoi, A*, corridor).
    pub planner: Planner,
    corridor: Option<Arc<CorridorField>>,
    planned_for: Option<[f64; 2]>,
    on_no_path: OnNoPath,
    /// Plans made.
    pub plans: usize,
    /// Plans that found no path.
    pub no_path: usize,
}

impl Replanner {
    /// An empty map.
    pub fn new(config: PlannerConfig, on_no_path: OnNoPath) -> Self {
        Replanner {
            planner: Planner::new(config),
            corridor: None,
            planned_for: None,
            on_no_path,
            plans: 0,
            no_path: 0,
        }
    }

    /// The current corridor.
    pub fn corridor(&self) -> Option<&Arc<CorridorField>> {
        self.corridor.as_ref()
    }

    /// One scan with the box's footprint at the time (its returns are not obstacles, and the
    /// corridor starts at its pose), the robot's position and the goal: the map is updated, and
    /// the corridor planned again if needed (never without a goal).
    pub fn on_scan(
        &mut self,
        rays: &ScanRays,
        object_footprint: &OrientedRect,
        robot: [f64; 2],
        goal: Option<[f64; 2]>,
    ) -> Replan {
        let pose = object_footprint.pose;
        let object = [pose.x, pose.y];
        let update = self.planner.integrate_scan(rays, Some(object_footprint));
        let Some(goal) = goal else {
            return Replan::Unchanged;
        };
        let reason = if self.planned_for != Some(goal) {
            Some("new goal")
        } else {
            replan_reason(self.corridor.as_deref(), &update.changes, robot, object)
        };
        let Some(reason) = reason else {
            return Replan::Unchanged;
        };
        self.plans += 1;
        self.planned_for = Some(goal);
        match self.planner.plan(pose, goal) {
            Ok(f) => {
                let field = Arc::new(f);
                self.corridor = Some(field.clone());
                Replan::Planned { reason, field }
            }
            Err(error) => {
                self.no_path += 1;
                if self.on_no_path == OnNoPath::Drop {
                    self.corridor = None;
                }
                Replan::NoPath { reason, error }
            }
        }
    }
}
