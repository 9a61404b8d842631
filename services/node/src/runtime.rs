//! Headers, clocks, shutdown, logging and loopback endpoints.

use crate::error::NodeError;
use push_proto::msg;

/// Hands out headers with a per-publisher sequence number.
#[derive(Debug, Default)]
pub struct Sequencer {
    next: u64,
}

impl Sequencer {
    /// Next header for a message stamped `stamp_ns` in `frame`.
    pub fn header(&mut self, stamp_ns: u64, frame: &str) -> msg::Header {
        let seq = self.next;
        self.next += 1;
        msg::Header {
            stamp_ns,
            seq,
            frame_id: frame.to_string(),
        }
    }
}

/// Current Unix time in nanoseconds.
pub fn now_ns() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_nanos() as u64)
        .unwrap_or(0)
}

/// Resolves on Ctrl-C or SIGTERM.
pub async fn shutdown_signal() {
    let ctrl_c = async {
        if let Err(e) = tokio::signal::ctrl_c().await {
            tracing::warn!(error = %e, "cannot listen for Ctrl-C");
            std::future::pending::<()>().await;
        }
    };
    #[cfg(unix)]
    let term = async {
        match tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()) {
            Ok(mut s) => {
                s.recv().await;
            }
            Err(e) => {
                tracing::warn!(error = %e, "cannot listen for SIGTERM");
                std::future::pending::<()>().await;
            }
        }
    };
    #[cfg(not(unix))]
    let term = std::future::pending::<()>();
    tokio::select! {
        _ = ctrl_c => tracing::info!("Ctrl-C: shutting down"),
        _ = term => tracing::info!("SIGTERM: shutting down"),
    }
}

/// The log filter without `RUST_LOG` or `-v`: our own lines at info, Zenoh's at error only. Its
/// warnings (a late reply the controller already counts as a fallback, a query the router no
/// longer knows, a channel closed at shutdown) are internal and would bury a command's own
/// progress; `-v` shows them. The Foxglove SDK's per-client lines (a client that sent garbage or
/// went away) are off: a viewer's mistakes are not the operator's, and the view keeps serving the
/// others.
pub const DEFAULT_LOG_FILTER: &str = "info,zenoh=error,foxglove::websocket::connected_client=off";

/// The filter with `-v`: Zenoh's warnings and the Foxglove SDK's client lines too.
pub const VERBOSE_LOG_FILTER: &str = "info,zenoh=warn";

/// The filter with `-vv`: everything at debug.
pub const DEBUG_LOG_FILTER: &str = "debug";

/// Installs the tracing subscriber at the default verbosity (see [`init_tracing_verbose`]).
pub fn init_tracing() {
    init_tracing_verbose(0)
}

/// Installs the tracing subscriber, logging to stderr: `RUST_LOG` if set, otherwise
/// [`DEFAULT_LOG_FILTER`], [`VERBOSE_LOG_FILTER`] (`verbose` 1) or [`DEBUG_LOG_FILTER`] (2 and
/// more).
pub fn init_tracing_verbose(verbose: u8) {
    let fallback = match verbose {
        0 => DEFAULT_LOG_FILTER,
        1 => VERBOSE_LOG_FILTER,
        _ => DEBUG_LOG_FILTER,
    };
    use tracing_subscriber::layer::SubscriberExt;
    use tracing_subscriber::util::SubscriberInitExt;
    use tracing_subscriber::Layer;
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new(fallback));
    // Colour only on a terminal: a log written to a file or a pipe stays plain text.
    let fmt = tracing_subscriber::fmt::layer()
        .with_writer(std::io::stderr)
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
        .with_filter(filter);
    // What the secure mesh refuses, read from Zenoh's own lines (only a router has any).
    let (tx, rx) = std::sync::mpsc::channel();
    let refusals =
        crate::refusals::RefusalLayer::new(tx).with_filter(crate::refusals::refusal_filter());
    if tracing_subscriber::registry()
        .with(fmt)
        .with(refusals)
        .try_init()
        .is_ok()
    {
        let _ = std::thread::Builder::new()
            .name("mesh-refusals".into())
            .spawn(move || crate::refusals::log_refusals(rx));
    }
}

/// A free TCP endpoint on 127.0.0.1 (the port is released before returning; tests and the demo
/// use it to give each mesh its own listener).
pub fn free_loopback_endpoint() -> Result<String, NodeError> {
    let listener = std::net::TcpListener::bind("127.0.0.1:0")
        .map_err(|e| NodeError::Config(format!("cannot bind a loopback port: {e}")))?;
    let port = listener
        .local_addr()
        .map_err(|e| NodeError::Config(e.to_string()))?
        .port();
    Ok(format!("tcp/127.0.0.1:{port}"))
}
