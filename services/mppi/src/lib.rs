//! The MPPI pushing controller (Sec 4.1).
//!
//! - [`costs`]: the cost terms Eq 4.8–4.15, one function each.
//! - [`controller`]: sampling, importance weighting, warm start.
//! - [`episode`]: when a push is done (goal reached, stalled near the goal, time limit).

pub mod controller;
pub mod costs;
pub mod episode;

pub use controller::{Mppi, MppiConfig};
