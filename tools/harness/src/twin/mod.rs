//! The lab's hardware played by the simulator (DESIGN.md, "The twin"): the simulator is the
//! world and the scorer; an OptiTrack Motive stand-in streams its poses over NatNet, a Husky
//! A200 stand-in on the ROS side takes `cmd_vel` over rmw_zenoh and drives the simulated robot
//! through the platform's velocity loop. The lab stack (mocap service + UKF, bridge, planner,
//! MPPI) runs unchanged against them and never reads the simulator's truth.
//!
//! ```text
//!  sim (world, truth) ──poses──▶ motive stand-in ──UDP NatNet──▶ mocap service (UKF) ──state──▶ mppi
//!       ▲                                                                                   │
//!       └── wheel velocity ◀── A200 stand-in ◀── rmw_zenoh cmd_vel ◀── husky-bridge ◀─cmd_vel┘
//!           A200 stand-in ──odom, scan (rmw_zenoh)──▶ husky-bridge ──scan──▶ planner ──corridor──▶ mppi
//! ```
//!
//! The world's services run under their own robot name (`<robot>_world`): the lab stack's keys
//! (`push/<robot>/...`) never carry the truth.
//!
//! - [`config`]: the twin file, every imperfection with its source;
//! - [`motive`], [`base`]: the stand-ins' cores, without I/O;
//! - [`service`]: their drivers on the mesh; [`cli`]: `pushctl twin motive|base`.

pub mod base;
pub mod cli;
pub mod config;
pub mod motive;
pub mod service;

pub use config::TwinConfig;

/// The robot name the world's services (simulator, stand-ins) run under, beside the lab's.
pub fn world_robot(robot: &str) -> String {
    format!("{robot}_world")
}
