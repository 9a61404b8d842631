//! The node runtime every service and every `pushctl` command that joins the mesh runs on.
//!
//! - [`mesh`]: the mesh flags ([`MeshArgs`]), the Zenoh session they configure (a json5 file with
//!   CLI/env overrides), and a running service ([`Node`]) with its liveliness token.
//! - [`pubsub`]: typed publish, subscribe and query over prost messages (a payload that does not
//!   decode or validate is logged, counted and dropped, never a panic), with the stack's QoS.
//! - [`liveliness`]: which services are on the mesh.
//! - [`ratelimit`]: warnings at most once a second per cause, with a count.
//! - [`runtime`]: headers with sequence numbers, clocks, graceful shutdown, tracing.
//! - [`codec`]: the Zenoh encoding that names a message's type.
//! - [`convert`]: wire types <-> model types.
//! - [`record`]: MCAP record I/O (write, read, recover a cut-off file).
//! - [`recording`]: pushing datasets as MCAP recordings.
//! - [`secure`]: the secure mesh (mutual TLS or passwords, identities, the access policy);
//!   [`refusals`]: what it refused (a denied put, a refused certificate), logged with the
//!   identity and the key.

#![cfg_attr(test, allow(clippy::unwrap_used, clippy::expect_used))]

pub mod codec;
pub mod convert;
pub mod error;
pub mod liveliness;
pub mod mesh;
pub mod pubsub;
pub mod ratelimit;
pub mod record;
pub mod recording;
pub mod refusals;
pub mod runtime;
pub mod secure;

pub use codec::{encoding_of, message_type_of};
pub use error::NodeError;
pub use liveliness::{list_alive, wait_for_service, AliveService, AliveWatch};
pub use mesh::{MeshArgs, Node};
pub use pubsub::{
    query, send_query, CallbackSubscriber, Latest, PendingReply, Qos, Received, TypedPublisher,
    TypedQuery, TypedQueryable, TypedSubscriber,
};
pub use push_proto::{decode_checked, WireError};
pub use ratelimit::RateLimited;
pub use runtime::{
    free_loopback_endpoint, init_tracing, init_tracing_verbose, now_ns, shutdown_signal, Sequencer,
};

/// The tracing crate, for [`warn_every_second!`].
pub use tracing;

/// The Zenoh crate the runtime is built on, re-exported so every crate uses the same version.
pub use zenoh;
