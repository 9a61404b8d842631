//! The evaluation harness: what `pushctl eval`, `pushctl bench` and the data commands run, as a
//! library with its own tests.
//!
//! - [`eval`]: the benchmark suites (Table 5.2, 5.3), the episode runner, per-run records,
//!   aggregates and reports; lockstep, in-process, on all cores.
//! - [`eval_mesh`]: the same episodes through the services over a loopback mesh.
//! - [`eval_twin`]: the same episodes through the lab's loop in the twin (`--twin`).
//! - [`cycles`]: the controller's cycle statistics of a live run, from its diagnostics.
//! - [`clutter`]: the planner in the loop of an in-process episode (scan → replan → corridor).
//! - [`bench`]: benchmarks (simulator, mesh, model, MPPI, planner, logger, mocap, bridge).
//! - [`mocap_truth`]: synthetic rigid-body truth and the filter accuracy measures;
//!   [`natnet_server`]: a NatNet server for tests and for trying the stack without Motive.
//! - [`datagen`]: data collection in the simulator (Sec 3.3.1) written as MCAP;
//!   [`dataset`]: a dataset or recording read, filtered and split for training;
//!   [`training`]: training the ensemble and evaluating a model against the prediction floor.
//! - [`sac`]: the SAC baseline trained on the simulator (Sec 4.2.2): environment, replay buffer,
//!   learner, learning curve.
//! - [`playback`]: recordings: inspect, recover, and play back into the mesh.
//! - [`twin`]: the lab's hardware played by the simulator (OptiTrack and A200 stand-ins).
//! - [`plot`]: the figures the reports carry; [`progress`]: progress bars.

#![cfg_attr(test, allow(clippy::unwrap_used, clippy::expect_used))]

pub mod allocator;
pub mod bench;
pub mod clutter;
pub mod cycles;
pub mod datagen;
pub mod dataset;
pub mod eval;
pub mod eval_mesh;
pub mod eval_twin;
pub mod mocap_truth;
pub mod natnet_server;
pub mod playback;
pub mod plot;
pub mod probe;
pub mod progress;
pub mod sac;
pub mod secure;
pub mod stack;
pub mod training;
pub mod twin;
