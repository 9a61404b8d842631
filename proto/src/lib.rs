//! The wire of the pushing stack.
//!
//! - [`msg`]: the generated prost types of `proto/push.proto` (package `push.v1`).
//! - [`keys`]: the one module that owns every Zenoh key expression.
//! - [`validate`]: checks a decoded message before it is used (finite numbers, header, sizes).
//! - [`descriptor`]: the FileDescriptorSet, for MCAP schemas.
//! - [`node`]: the node runtime (session from config + CLI/env overrides, typed
//!   publish/subscribe/query over prost messages, liveliness, shutdown, logging).

#[allow(clippy::all, missing_docs)]
pub mod msg {
    include!(concat!(env!("OUT_DIR"), "/push.v1.rs"));
}

pub mod descriptor;
pub mod keys;
pub mod node;
pub mod record;
pub mod validate;

pub use validate::{Validate, ValidationError};

/// The Zenoh crate the runtime is built on, re-exported so every crate uses the same version.
pub use zenoh;
