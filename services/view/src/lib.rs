//! The live view: the mesh as a Foxglove scene.
//!
//! - [`scene`]: the core, without I/O. Our messages in, Foxglove messages out: the robot and its
//!   bumper arc, the box, the goal, the world's obstacles, the trails, MPPI's chosen and sampled
//!   trajectories coloured by cost, the corridor and its clearance grid, the LiDAR scan, mocap
//!   bodies, episode events as logs. `pushctl log scene` runs the same code over a recording.
//! - [`service`]: the thin driver. It joins the mesh like any service, subscribes to
//!   `push/<robot>/**` and serves the Foxglove WebSocket protocol through the official `foxglove`
//!   SDK (default `ws://127.0.0.1:8765`). Every stream is also passed through under its own key
//!   with our protobuf schema, so Foxglove's plot panel reads `push/<robot>/cmd_vel.v` (commanded)
//!   beside `push/<robot>/state.robot.v` (measured).

#![cfg_attr(test, allow(clippy::unwrap_used, clippy::expect_used))]

pub mod scene;
pub mod service;

pub use scene::{
    decode_stream, stream_of_key, Output, SceneBuilder, SceneConfig, StreamMessage, ViewMessage,
};
pub use service::{run_service, ViewArgs};
