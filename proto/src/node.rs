//! The node runtime every service and every `pushctl` command that joins the mesh uses: a Zenoh
//! session from a json5 file with CLI/env overrides, typed publish/subscribe/query over prost
//! messages (a payload that does not decode or validate is logged, counted and dropped, never a
//! panic), a liveliness token per service, graceful shutdown and tracing logs.

use crate::descriptor::Named;
use crate::keys;
use crate::validate::{Validate, ValidationError};
use std::marker::PhantomData;
use std::path::PathBuf;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::Duration;
use thiserror::Error;
use zenoh::bytes::Encoding;
use zenoh::qos::{CongestionControl, Priority};
use zenoh::sample::SampleKind;
use zenoh::Session;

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

fn zerr(op: &'static str) -> impl FnOnce(zenoh::Error) -> NodeError {
    move |e| NodeError::Zenoh {
        op,
        detail: e.to_string(),
    }
}

/// A payload that could not be used.
#[derive(Debug, Error)]
pub enum WireError {
    /// Not a valid protobuf encoding of the expected type.
    #[error("payload does not decode as {type_name}: {source}")]
    Decode {
        /// Expected type.
        type_name: &'static str,
        /// prost's error.
        source: prost::DecodeError,
    },
    /// Decodes, but the content is not usable.
    #[error("invalid {type_name}: {source}")]
    Invalid {
        /// Type name.
        type_name: &'static str,
        /// What is wrong.
        source: ValidationError,
    },
}

/// Decodes a payload and validates it. Pure: the typed subscriber and queryable call it, tests too.
pub fn decode_checked<M>(bytes: &[u8]) -> Result<M, WireError>
where
    M: prost::Message + Default + Validate + Named,
{
    let msg = M::decode(bytes).map_err(|source| WireError::Decode {
        type_name: M::FULL_NAME,
        source,
    })?;
    msg.validate().map_err(|source| WireError::Invalid {
        type_name: M::FULL_NAME,
        source,
    })?;
    Ok(msg)
}

/// The Zenoh encoding our messages carry: `application/protobuf` with the message name as schema,
/// so a logger can name the type of what it records.
pub fn encoding_of<M: Named>() -> Encoding {
    Encoding::APPLICATION_PROTOBUF.with_schema(M::FULL_NAME)
}

/// The message type named by an encoding made with [`encoding_of`] (`None` for other encodings).
pub fn message_type_of(encoding: &Encoding) -> Option<String> {
    let text = encoding.to_string();
    let (mime, schema) = text.split_once(';')?;
    (mime == "application/protobuf" && !schema.is_empty()).then(|| schema.to_string())
}

/// How the mesh is joined. Flattened into every service's and `pushctl`'s arguments.
#[derive(Debug, Clone, Default, clap::Args)]
pub struct MeshArgs {
    /// Robot name: the `<robot>` in `push/<robot>/...`.
    #[arg(long, env = "PUSH_ROBOT", default_value = keys::DEFAULT_ROBOT, global = true)]
    pub robot: String,
    /// Zenoh json5 configuration file (CLI flags below override it).
    #[arg(long, env = "PUSH_ZENOH_CONFIG", global = true)]
    pub zenoh_config: Option<PathBuf>,
    /// Zenoh mode: peer, client or router.
    #[arg(long, env = "PUSH_ZENOH_MODE", global = true)]
    pub mode: Option<String>,
    /// Endpoint to connect to, e.g. tcp/192.168.1.10:7447 (repeatable).
    #[arg(
        long = "connect",
        env = "PUSH_ZENOH_CONNECT",
        value_delimiter = ',',
        global = true
    )]
    pub connect: Vec<String>,
    /// Endpoint to listen on, e.g. tcp/0.0.0.0:7447 (repeatable).
    #[arg(
        long = "listen",
        env = "PUSH_ZENOH_LISTEN",
        value_delimiter = ',',
        global = true
    )]
    pub listen: Vec<String>,
    /// Multicast scouting. Default: off when endpoints are given on the command line, otherwise
    /// whatever the config file (or Zenoh's default, on) says.
    #[arg(long, env = "PUSH_ZENOH_MULTICAST", global = true)]
    pub multicast: Option<bool>,
}

impl MeshArgs {
    /// Loopback-only arguments for tests and `pushctl launch`: explicit endpoints, no scouting.
    pub fn loopback(robot: &str, mode: &str, listen: &[String], connect: &[String]) -> Self {
        MeshArgs {
            robot: robot.to_string(),
            zenoh_config: None,
            mode: Some(mode.to_string()),
            connect: connect.to_vec(),
            listen: listen.to_vec(),
            multicast: Some(false),
        }
    }

    /// The same arguments as command-line flags, to hand to a child process.
    pub fn to_flags(&self) -> Vec<String> {
        let mut flags = vec!["--robot".to_string(), self.robot.clone()];
        if let Some(p) = &self.zenoh_config {
            flags.extend(["--zenoh-config".to_string(), p.display().to_string()]);
        }
        if let Some(m) = &self.mode {
            flags.extend(["--mode".to_string(), m.clone()]);
        }
        for c in &self.connect {
            flags.extend(["--connect".to_string(), c.clone()]);
        }
        for l in &self.listen {
            flags.extend(["--listen".to_string(), l.clone()]);
        }
        if let Some(m) = self.multicast {
            flags.extend(["--multicast".to_string(), m.to_string()]);
        }
        flags
    }

    /// Builds the Zenoh configuration: the file (if any), then the overrides.
    pub fn zenoh_config(&self) -> Result<zenoh::Config, NodeError> {
        let mut config = match &self.zenoh_config {
            Some(path) => zenoh::Config::from_file(path)
                .map_err(|e| NodeError::Config(format!("{}: {e}", path.display())))?,
            None => zenoh::Config::default(),
        };
        let set = |config: &mut zenoh::Config, key: &str, value: String| {
            config
                .insert_json5(key, &value)
                .map_err(|e| NodeError::Config(format!("{key} = {value}: {e}")))
        };
        if let Some(mode) = &self.mode {
            if !matches!(mode.as_str(), "peer" | "client" | "router") {
                return Err(NodeError::Config(format!(
                    "mode {mode:?}: expected peer, client or router"
                )));
            }
            set(&mut config, "mode", format!("{mode:?}"))?;
        }
        let list = |v: &[String]| serde_json::to_string(v).unwrap_or_else(|_| "[]".into());
        if !self.connect.is_empty() {
            set(&mut config, "connect/endpoints", list(&self.connect))?;
        }
        if !self.listen.is_empty() {
            set(&mut config, "listen/endpoints", list(&self.listen))?;
        }
        let explicit = !self.connect.is_empty() || !self.listen.is_empty();
        let multicast = self.multicast.or(if explicit { Some(false) } else { None });
        if let Some(on) = multicast {
            set(&mut config, "scouting/multicast/enabled", on.to_string())?;
        }
        Ok(config)
    }

    /// Opens a Zenoh session with this configuration.
    pub async fn open(&self) -> Result<Session, NodeError> {
        keys::check_name("robot", &self.robot)?;
        let config = self.zenoh_config()?;
        zenoh::open(config).await.map_err(zerr("open"))
    }
}

impl MeshArgs {
    /// Opens a session, retrying while the endpoints it connects to are not up yet (a client
    /// started together with the service it talks to), for at most `timeout`.
    pub async fn open_with_retry(&self, timeout: Duration) -> Result<Session, NodeError> {
        let start = std::time::Instant::now();
        // Wait for TCP endpoints to accept first, so Zenoh does not log a failed connect per try.
        for ep in &self.connect {
            let Some(addr) = ep.strip_prefix("tcp/") else {
                continue;
            };
            while start.elapsed() < timeout && tokio::net::TcpStream::connect(addr).await.is_err() {
                tokio::time::sleep(Duration::from_millis(50)).await;
            }
        }
        loop {
            match self.open().await {
                Ok(s) => return Ok(s),
                Err(e @ (NodeError::Config(_) | NodeError::Name(_))) => return Err(e),
                Err(e) if start.elapsed() >= timeout => return Err(e),
                Err(_) => tokio::time::sleep(Duration::from_millis(100)).await,
            }
        }
    }
}

/// Quality of service classes of the stack (DESIGN.md, wire conventions).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Qos {
    /// cmd_vel: real-time priority, drop on congestion, express.
    Control,
    /// State at 120 Hz: interactive priority, drop on congestion, express (latency matters).
    State,
    /// Scans, corridors, diagnostics: data priority, drop on congestion.
    Bulk,
    /// Events and anything that must not be dropped: data priority, block on congestion.
    Reliable,
}

impl Qos {
    fn priority(self) -> Priority {
        match self {
            Qos::Control => Priority::RealTime,
            Qos::State => Priority::InteractiveHigh,
            Qos::Bulk | Qos::Reliable => Priority::Data,
        }
    }
    fn congestion(self) -> CongestionControl {
        match self {
            Qos::Reliable => CongestionControl::Block,
            _ => CongestionControl::Drop,
        }
    }
    fn express(self) -> bool {
        matches!(self, Qos::Control | Qos::State)
    }
}

/// A running service on the mesh: its session, its name and its liveliness token.
pub struct Node {
    session: Session,
    robot: String,
    service: String,
    _token: zenoh::liveliness::LivelinessToken,
}

impl Node {
    /// Opens the session and declares `push/<robot>/alive/<service>`.
    pub async fn start(mesh: &MeshArgs, service: &str) -> Result<Node, NodeError> {
        keys::check_name("service", service)?;
        let session = mesh.open().await?;
        let token = session
            .liveliness()
            .declare_token(keys::alive(&mesh.robot, service))
            .await
            .map_err(zerr("declare liveliness token"))?;
        tracing::info!(robot = %mesh.robot, service, zid = %session.zid(), "node started");
        Ok(Node {
            session,
            robot: mesh.robot.clone(),
            service: service.to_string(),
            _token: token,
        })
    }

    /// The Zenoh session.
    pub fn session(&self) -> &Session {
        &self.session
    }

    /// The robot this node serves.
    pub fn robot(&self) -> &str {
        &self.robot
    }

    /// The service name of this node.
    pub fn service(&self) -> &str {
        &self.service
    }

    /// Key of one of this robot's streams.
    pub fn key(&self, stream: keys::Stream) -> String {
        keys::stream(&self.robot, stream)
    }

    /// Closes the session (the liveliness token goes with it).
    pub async fn close(self) -> Result<(), NodeError> {
        self.session.close().await.map_err(zerr("close"))
    }
}

/// Publishes prost messages of one type on one key.
pub struct TypedPublisher<M> {
    inner: zenoh::pubsub::Publisher<'static>,
    _m: PhantomData<fn(M)>,
}

impl<M: prost::Message + Named> TypedPublisher<M> {
    /// Declares a publisher on `key` with the given quality of service.
    pub async fn declare(session: &Session, key: String, qos: Qos) -> Result<Self, NodeError> {
        let inner = session
            .declare_publisher(key)
            .encoding(encoding_of::<M>())
            .priority(qos.priority())
            .congestion_control(qos.congestion())
            .express(qos.express())
            .await
            .map_err(zerr("declare publisher"))?;
        Ok(TypedPublisher {
            inner,
            _m: PhantomData,
        })
    }

    /// Encodes and publishes one message.
    pub async fn put(&self, msg: &M) -> Result<(), NodeError> {
        self.inner
            .put(msg.encode_to_vec())
            .await
            .map_err(zerr("put"))
    }

    /// The key this publisher writes.
    pub fn key(&self) -> &str {
        self.inner.key_expr().as_str()
    }
}

/// A decoded, validated message with where and when it arrived.
#[derive(Debug, Clone)]
pub struct Received<M> {
    /// Key expression it was published on.
    pub key: String,
    /// The message.
    pub msg: M,
    /// Local receive time, Unix ns.
    pub received_ns: u64,
}

/// Subscribes to prost messages of one type. Bad payloads are logged, counted and dropped.
pub struct TypedSubscriber<M> {
    inner: zenoh::pubsub::Subscriber<zenoh::handlers::FifoChannelHandler<zenoh::sample::Sample>>,
    dropped: Arc<AtomicU64>,
    _m: PhantomData<fn() -> M>,
}

impl<M: prost::Message + Default + Validate + Named> TypedSubscriber<M> {
    /// Declares a subscriber on `key` (may contain wildcards).
    pub async fn declare(session: &Session, key: String) -> Result<Self, NodeError> {
        let inner = session
            .declare_subscriber(key)
            .await
            .map_err(zerr("declare subscriber"))?;
        Ok(TypedSubscriber {
            inner,
            dropped: Arc::new(AtomicU64::new(0)),
            _m: PhantomData,
        })
    }

    /// Next valid message; `None` when the subscriber is closed.
    pub async fn recv(&self) -> Option<Received<M>> {
        loop {
            let sample = self.inner.recv_async().await.ok()?;
            if let Some(r) = self.accept(sample) {
                return Some(r);
            }
        }
    }

    /// The next valid message already queued, without waiting; `None` when the queue is empty.
    pub fn try_recv(&self) -> Option<Received<M>> {
        while let Ok(Some(sample)) = self.inner.try_recv() {
            if let Some(r) = self.accept(sample) {
                return Some(r);
            }
        }
        None
    }

    fn accept(&self, sample: zenoh::sample::Sample) -> Option<Received<M>> {
        if sample.kind() != SampleKind::Put {
            return None;
        }
        let received_ns = now_ns();
        let key = sample.key_expr().as_str().to_string();
        match decode_checked::<M>(&sample.payload().to_bytes()) {
            Ok(msg) => Some(Received {
                key,
                msg,
                received_ns,
            }),
            Err(e) => {
                let n = self.dropped.fetch_add(1, Ordering::Relaxed) + 1;
                tracing::warn!(%key, error = %e, dropped = n, "dropped message");
                None
            }
        }
    }

    /// Like [`recv`](Self::recv) with a deadline; `None` on timeout or close.
    pub async fn recv_timeout(&self, timeout: Duration) -> Option<Received<M>> {
        tokio::time::timeout(timeout, self.recv())
            .await
            .ok()
            .flatten()
    }

    /// Messages dropped so far because they did not decode or validate.
    pub fn dropped(&self) -> u64 {
        self.dropped.load(Ordering::Relaxed)
    }
}

/// A subscriber that hands each valid message to a callback on Zenoh's receive thread (no
/// channel hop: the lowest latency, for "keep the latest value" consumers and measurements).
/// The callback must be quick; bad payloads are logged, counted and dropped as in
/// [`TypedSubscriber`].
pub struct CallbackSubscriber {
    _inner: zenoh::pubsub::Subscriber<()>,
    dropped: Arc<AtomicU64>,
}

impl CallbackSubscriber {
    /// Declares a callback subscriber on `key`.
    pub async fn declare<M, F>(
        session: &Session,
        key: String,
        on_message: F,
    ) -> Result<Self, NodeError>
    where
        M: prost::Message + Default + Validate + Named,
        F: Fn(Received<M>) + Send + Sync + 'static,
    {
        let dropped = Arc::new(AtomicU64::new(0));
        let counter = dropped.clone();
        let inner = session
            .declare_subscriber(key)
            .callback(move |sample| {
                if sample.kind() != SampleKind::Put {
                    return;
                }
                let received_ns = now_ns();
                let key = sample.key_expr().as_str().to_string();
                match decode_checked::<M>(&sample.payload().to_bytes()) {
                    Ok(msg) => on_message(Received {
                        key,
                        msg,
                        received_ns,
                    }),
                    Err(e) => {
                        let n = counter.fetch_add(1, Ordering::Relaxed) + 1;
                        tracing::warn!(%key, error = %e, dropped = n, "dropped message");
                    }
                }
            })
            .await
            .map_err(zerr("declare subscriber"))?;
        Ok(CallbackSubscriber {
            _inner: inner,
            dropped,
        })
    }

    /// Messages dropped so far because they did not decode or validate.
    pub fn dropped(&self) -> u64 {
        self.dropped.load(Ordering::Relaxed)
    }
}

/// A query that arrived at a [`TypedQueryable`], with its decoded request.
pub struct TypedQuery<Req> {
    query: zenoh::query::Query,
    /// The decoded, validated request.
    pub request: Req,
}

impl<Req> TypedQuery<Req> {
    /// Sends the reply.
    pub async fn reply<Rep: prost::Message + Named>(&self, reply: &Rep) -> Result<(), NodeError> {
        self.query
            .reply(self.query.key_expr().clone(), reply.encode_to_vec())
            .encoding(encoding_of::<Rep>())
            .await
            .map_err(zerr("reply"))
    }

    /// Replies with an error text.
    pub async fn reply_error(&self, detail: &str) -> Result<(), NodeError> {
        self.query
            .reply_err(detail.to_string())
            .await
            .map_err(zerr("reply_err"))
    }
}

/// Serves queries whose payload is a `Req`. Bad requests get an error reply, never a panic.
pub struct TypedQueryable<Req> {
    inner: zenoh::query::Queryable<zenoh::handlers::FifoChannelHandler<zenoh::query::Query>>,
    rejected: AtomicU64,
    _m: PhantomData<fn() -> Req>,
}

impl<Req: prost::Message + Default + Validate + Named> TypedQueryable<Req> {
    /// Declares a queryable on `key`.
    pub async fn declare(session: &Session, key: String) -> Result<Self, NodeError> {
        let inner = session
            .declare_queryable(key)
            .await
            .map_err(zerr("declare queryable"))?;
        Ok(TypedQueryable {
            inner,
            rejected: AtomicU64::new(0),
            _m: PhantomData,
        })
    }

    /// Next query with a valid request; `None` when closed. Invalid requests are answered with
    /// an error reply and counted.
    pub async fn recv(&self) -> Option<TypedQuery<Req>> {
        loop {
            let query = self.inner.recv_async().await.ok()?;
            if let Some(q) = self.accept(query) {
                return Some(q);
            }
        }
    }

    /// The next query with a valid request already waiting, without blocking (for batching).
    pub fn try_recv(&self) -> Option<TypedQuery<Req>> {
        while let Ok(Some(query)) = self.inner.try_recv() {
            if let Some(q) = self.accept(query) {
                return Some(q);
            }
        }
        None
    }

    /// Decodes and validates a query's payload; a bad one gets an error reply (sent at once) and
    /// is counted.
    fn accept(&self, query: zenoh::query::Query) -> Option<TypedQuery<Req>> {
        let bytes = query
            .payload()
            .map(|p| p.to_bytes().into_owned())
            .unwrap_or_default();
        match decode_checked::<Req>(&bytes) {
            Ok(request) => Some(TypedQuery { query, request }),
            Err(e) => {
                let n = self.rejected.fetch_add(1, Ordering::Relaxed) + 1;
                tracing::warn!(key = %query.key_expr(), error = %e, rejected = n, "rejected query");
                if let Err(e) = zenoh::Wait::wait(query.reply_err(e.to_string())) {
                    tracing::warn!(error = %e, "could not send error reply");
                }
                None
            }
        }
    }

    /// Queries rejected so far.
    pub fn rejected(&self) -> u64 {
        self.rejected.load(Ordering::Relaxed)
    }
}

/// Sends one query and decodes the first reply.
pub async fn query<Req, Rep>(
    session: &Session,
    key: &str,
    request: &Req,
    timeout: Duration,
) -> Result<Rep, NodeError>
where
    Req: prost::Message + Named,
    Rep: prost::Message + Default + Validate + Named,
{
    let replies = session
        .get(key)
        .payload(request.encode_to_vec())
        .encoding(encoding_of::<Req>())
        .timeout(timeout)
        .await
        .map_err(zerr("get"))?;
    let no_reply = || NodeError::NoReply {
        key: key.to_string(),
        timeout_ms: timeout.as_millis() as u64,
    };
    let reply = replies.recv_async().await.map_err(|_| no_reply())?;
    match reply.result() {
        Ok(sample) => Ok(decode_checked::<Rep>(&sample.payload().to_bytes())?),
        Err(err) => Err(NodeError::ReplyError {
            key: key.to_string(),
            detail: String::from_utf8_lossy(&err.payload().to_bytes()).into_owned(),
        }),
    }
}

/// A live service seen through its liveliness token.
#[derive(Debug, Clone, PartialEq, Eq, PartialOrd, Ord)]
pub struct AliveService {
    /// Robot name.
    pub robot: String,
    /// Service name.
    pub service: String,
}

/// Lists the services whose liveliness tokens are on the mesh.
pub async fn list_alive(
    session: &Session,
    timeout: Duration,
) -> Result<Vec<AliveService>, NodeError> {
    let replies = session
        .liveliness()
        .get(keys::alive_all())
        .timeout(timeout)
        .await
        .map_err(zerr("liveliness get"))?;
    let mut out = Vec::new();
    while let Ok(reply) = replies.recv_async().await {
        if let Ok(sample) = reply.result() {
            if let Some((robot, service)) = keys::parse_alive(sample.key_expr().as_str()) {
                out.push(AliveService {
                    robot: robot.to_string(),
                    service: service.to_string(),
                });
            }
        }
    }
    out.sort();
    out.dedup();
    Ok(out)
}

/// Hands out headers with a per-publisher sequence number.
#[derive(Debug, Default)]
pub struct Sequencer {
    next: u64,
}

impl Sequencer {
    /// Next header for a message stamped `stamp_ns` in `frame`.
    pub fn header(&mut self, stamp_ns: u64, frame: &str) -> crate::msg::Header {
        let seq = self.next;
        self.next += 1;
        crate::msg::Header {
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

/// Installs the tracing subscriber (RUST_LOG, default `info`), logging to stderr.
pub fn init_tracing() {
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info,zenoh=warn"));
    let _ = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .try_init();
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

/// Waits until `push/<robot>/alive/<service>` is on the mesh; `false` after `timeout`.
pub async fn wait_for_service(
    session: &Session,
    robot: &str,
    service: &str,
    timeout: Duration,
) -> bool {
    let start = std::time::Instant::now();
    while start.elapsed() < timeout {
        if let Ok(alive) = list_alive(session, Duration::from_millis(300)).await {
            if alive
                .iter()
                .any(|a| a.robot == robot && a.service == service)
            {
                return true;
            }
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    false
}
