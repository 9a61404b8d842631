//! Obstacle-aware pushing (Sec 4.1.3, 4.4.1): the robot builds the free pushing space from its
//! LiDAR and the controller keeps robot and box inside it.
//!
//! - [`grid`]: grid geometry shared by the layers.
//! - [`occupancy`]: occupancy grid from scans with ray clearing (step 1–2).
//! - [`costmap`]: Nav2's inflation layer (step 2).
//! - [`voronoi`]: dynamic Euclidean distance map and Voronoi diagram, Lau et al. (step 3).
//! - [`astar`]: A* and the connectors to the diagram (step 4).
//! - [`corridor`]: corridor circles, the normalised corridor M(x, y), θ_path (step 5–6).
//! - [`planner`]: the pipeline; [`service`]: it on the Zenoh mesh (`push/<robot>/corridor`).

pub mod astar;
pub mod corridor;
pub mod costmap;
pub mod grid;
pub mod occupancy;
pub mod planner;
pub mod voronoi;

pub use corridor::CorridorField;
pub use planner::{replan_reason, PlanError, Planner, PlannerConfig};
