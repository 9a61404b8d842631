//! The wire of the pushing stack.
//!
//! - [`msg`]: the generated prost types of `proto/push.proto` (package `push.v1`).
//! - [`keys`]: the one module that owns every Zenoh key expression.
//! - [`decode`]: decode and validate a payload in one step ([`decode_checked`]).
//! - [`validate`]: checks a decoded message before it is used (finite numbers, header, sizes).
//! - [`descriptor`]: the FileDescriptorSet, for MCAP schemas.
//!
//! No Zenoh and no I/O here: the runtime that carries these messages is `push-node`.

#![cfg_attr(test, allow(clippy::unwrap_used, clippy::expect_used))]

#[allow(clippy::all, missing_docs)]
pub mod msg {
    include!(concat!(env!("OUT_DIR"), "/push.v1.rs"));
}

pub mod decode;
pub mod descriptor;
pub mod keys;
pub mod validate;

pub use decode::{decode_checked, WireError};
pub use validate::{Validate, ValidationError};
