//! Errors of the node runtime.

use push_proto::keys;
use push_proto::WireError;
use thiserror::Error;

/// Errors of the node runtime.
#[derive(Debug, Error)]
pub enum NodeError {
    /// The Zenoh configuration could not be read or applied.
    #[error("zenoh config: {0}")]
    Config(String),
    /// A Zenoh operation failed.
    #[error("zenoh {op}: {detail}")]
    Zenoh {
        /// What was attempted.
        op: &'static str,
        /// Zenoh's message.
        detail: String,
    },
    /// A name is not a valid key chunk.
    #[error(transparent)]
    Name(#[from] keys::InvalidName),
    /// A reply or message did not decode or validate.
    #[error(transparent)]
    Wire(#[from] WireError),
    /// A query got no reply in time.
    #[error("no reply from {key} within {timeout_ms} ms")]
    NoReply {
        /// Queried key.
        key: String,
        /// Timeout.
        timeout_ms: u64,
    },
    /// The queried service answered with an error.
    #[error("{key} replied with an error: {detail}")]
    ReplyError {
        /// Queried key.
        key: String,
        /// The error payload as text.
        detail: String,
    },
}

pub(crate) fn zerr(op: &'static str) -> impl FnOnce(zenoh::Error) -> NodeError {
    move |e| NodeError::Zenoh {
        op,
        detail: e.to_string(),
    }
}
