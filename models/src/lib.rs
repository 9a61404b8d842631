//! The models of the pushing stack, as a library with no I/O.
//!
//! - [`types`]: poses, twists, robot and object states.
//! - [`kinematics`]: the non-holonomic robot (Eq 3.1), RK4, velocity and acceleration limits.
//! - [`dataset`]: trajectories, preprocessing (Sec 3.3.2), features and split.
//! - [`frames`]: world <-> object frame transforms (Eq 3.10–3.15).
//! - [`corridor`]: the pushing corridor as a field of free space: M(x, y), path headings, the
//!   distance still to go, the clearance (what the controllers read of the planner's corridor).
//! - [`grid`]: grid geometry of the planner's layers and the corridor.
//! - [`geometry`]: rectangles, circles, closest points, ray casts.
//! - [`quasistatic`]: the analytical quasi-static pushing model (ellipsoidal limit surface and
//!   the motion cone of Lynch et al.).
//! - [`world`]: world files (TOML over the embedded default world): the robot and object
//!   geometry and limits, variability, physics settings, LiDAR, obstacles, starts. The one
//!   definition the simulator, the controllers, the planner and the model server read.
//! - [`inference`]: the ensemble packed for batched prediction (AVX-512 f32 or bf16 kernels,
//!   portable fallback), the rollouts' hot path.
//! - [`costs`]: the MPPI cost terms (Eq 4.8–4.18), one function each, as one table.
//! - [`sampling`]: MPPI's perturbed control sequences (Eq 4.4), one seeded stream per sample.
//! - [`scoring`]: a cycle's rollouts scored (Eq 4.8–4.15): the costs, the per-term statistics,
//!   the trajectories the diagnostics show; what a controller or a model server computes.
//! - [`envelope`]: the physical envelope inputs and outputs are checked against (finite, on the
//!   floor, within the limits).
//! - [`policy`]: the SAC baseline's policy as data (Sec 4.2.2): Table 4.1's observation, the
//!   acceleration action, Eq 4.32–4.34's reward, the actor's forward pass, the policy directory.
//! - [`stats`]: percentiles and a bounded sample window for timing figures.

#![cfg_attr(test, allow(clippy::unwrap_used, clippy::expect_used))]

pub mod corridor;
pub mod costs;
pub mod dataset;
pub mod ensemble;
pub mod envelope;
pub mod evaluation;
pub mod frames;
pub mod geometry;
pub mod grid;
pub mod inference;
pub mod kinematics;
pub mod network;
pub mod policy;
pub mod quasistatic;
pub mod rollout;
pub mod sampling;
pub mod scoring;
pub mod stats;
pub mod types;
pub mod world;

pub use types::{path_length, wrap_angle, ObjectState, Pose2, RobotState, UnicycleCommand};
