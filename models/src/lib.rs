//! The models of the pushing stack, as a library with no I/O.
//!
//! - [`types`]: poses, twists, robot and object states.
//! - [`kinematics`]: the non-holonomic robot (Eq 3.1), RK4, velocity and acceleration limits.
//! - [`convert`]: wire types <-> model types.
//! - [`dataset`]: trajectories, preprocessing (Sec 3.3.2), features and split.
//! - [`frames`]: world <-> object frame transforms (Eq 3.10–3.15).
//! - [`geometry`]: rectangles, circles, closest points, ray casts.
//! - [`quasistatic`]: the analytical quasi-static pushing model (ellipsoidal limit surface and
//!   the motion cone of Lynch et al.).
//! - [`stats`]: percentiles and a bounded sample window for timing figures.

pub mod convert;
pub mod dataset;
pub mod ensemble;
pub mod evaluation;
pub mod frames;
pub mod geometry;
pub mod kinematics;
pub mod network;
pub mod quasistatic;
pub mod recording;
pub mod rollout;
pub mod stats;
pub mod types;

pub use types::{path_length, wrap_angle, ObjectState, Pose2, RobotState, UnicycleCommand};
