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
        detail: without_source_paths(&e.to_string()),
    }
}

/// Zenoh's message without the source locations its errors append (` at /root/.cargo/registry/
/// .../endpoint.rs:615.`): they name the build machine's files, which say nothing to the user.
pub fn without_source_paths(message: &str) -> String {
    let mut out = String::with_capacity(message.len());
    let mut rest = message;
    while let Some(i) = rest.find(" at /") {
        let (head, tail) = rest.split_at(i);
        // The location runs to the first `.rs:<line>` and an optional `.` after it.
        let Some(rs) = tail.find(".rs:") else { break };
        let digits = tail[rs + 4..]
            .chars()
            .take_while(char::is_ascii_digit)
            .count();
        if digits == 0 {
            out.push_str(head);
            out.push_str(" at /");
            rest = &tail[5..];
            continue;
        }
        out.push_str(head);
        let mut end = rs + 4 + digits;
        if tail[end..].starts_with('.') {
            end += 1;
        }
        rest = &tail[end..];
    }
    out.push_str(rest);
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn zenoh_source_locations_are_cut_from_messages() {
        let m = "Json5Err(Message { msg: \"Endpoints must be of the form <protocol>/<address>: 127.0.0.1:33219 at /root/.cargo/registry/src/index.crates.io-1949cf8c6b5b557f/zenoh-protocol-1.10.2/src/core/endpoint.rs:615.\", location: None }) at /root/.cargo/registry/src/x/zenoh-1.10.2/src/api/config.rs:86.";
        assert_eq!(
            without_source_paths(m),
            "Json5Err(Message { msg: \"Endpoints must be of the form <protocol>/<address>: 127.0.0.1:33219\", location: None })"
        );
        assert_eq!(
            without_source_paths("listening at /tmp/x"),
            "listening at /tmp/x"
        );
    }
}
