//! Motion-capture ingest (Sec 3.3.2, 4.3.2): OptiTrack NatNet over UDP, the mocap→world frame
//! mapping, and an Unscented Kalman filter per rigid body that estimates velocities from the
//! 120 Hz poses. The service publishes robot and object state on the simulator's keys, so the
//! controller runs unchanged on the real robot.
//!
//! - [`natnet`]: the wire protocol (parser and encoder for NatNet 3.x, 4.0, 4.1).
//! - [`frames`]: y-up mocap frame → z-up world, 3-D pose → planar pose.
//! - [`ukf`]: the filter (Merwe sigma points, angles on the circle, CV and coordinated-turn models).
//! - [`tracker`]: one body over time (dropouts, staleness, gating, restarts).
//! - [`config`], [`ingest`] (the logic without I/O), [`client`] (UDP sockets), [`service`] (the mesh).
//!
//! The synthetic truth of the benchmark and the NatNet test server are the harness's
//! (`push_harness::mocap_truth`, `push_harness::natnet_server`), not part of this library.

#![cfg_attr(test, allow(clippy::unwrap_used, clippy::expect_used))]

pub mod client;
pub mod config;
pub mod frames;
pub mod ingest;
pub mod natnet;
pub mod service;
pub mod tracker;
pub mod ukf;

pub use config::MocapConfig;
pub use service::{run, Outputs, ServiceStats, Source};
pub mod cli;

pub use cli::{filter_csv, run_service, FilterArgs, MocapArgs};
