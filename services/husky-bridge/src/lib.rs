//! The Husky's ROS 2 bridge: our mesh on one side, the robot's ROS 2 on the other, over Zenoh and
//! without a ROS install. Velocity commands go out (clamped, ramped, watched), odometry, LiDAR
//! scans, mocap poses and the e-stop come in.
//!
//! - [`ros`]: the ROS messages and their CDR (and JSON for the debugging tools).
//! - [`typehash`]: ROS type names and REP-2011 type hashes per distribution.
//! - [`ros_zenoh`]: rmw_zenoh and zenoh-bridge-ros2dds keys, attachments, liveliness tokens.
//! - [`safety`]: the last-hop gate (limits, steady rate, timeout, e-stop, controller liveliness).
//! - [`follow`]: which controller session the bridge obeys (one session, not a name).
//! - [`config`], [`service`], [`cli`].

#![cfg_attr(test, allow(clippy::unwrap_used, clippy::expect_used))]

pub mod cli;
pub mod config;
pub mod follow;
pub mod ros;
pub mod ros_zenoh;
pub mod safety;
pub mod service;
pub mod typehash;

pub use cli::{BridgeArgs, BridgeCommand};
pub use config::BridgeConfig;
pub use service::{run, BridgeStats};
