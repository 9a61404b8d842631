//! Typed publish, subscribe and query over prost messages, with the stack's QoS classes.

use crate::codec::encoding_of;
use crate::error::zerr;
use crate::error::NodeError;
use crate::runtime::now_ns;
use push_proto::decode_checked;
use push_proto::descriptor::Named;
use push_proto::validate::Validate;
use std::marker::PhantomData;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::Duration;
use zenoh::qos::{CongestionControl, Priority};
use zenoh::sample::SampleKind;
use zenoh::Session;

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

/// Publishes prost messages of one type on one key. Every sample carries the publishing
/// session's Zenoh id as its attachment, so that a consumer can follow one sender (the bridge
/// obeys only the controller session whose liveliness token it follows). The id is what the
/// sender says: the secure mesh's authentication is what makes it trustworthy.
pub struct TypedPublisher<M> {
    inner: zenoh::pubsub::Publisher<'static>,
    /// The session's id, refcounted: each put clones a pointer, not the bytes.
    source: zenoh::bytes::ZBytes,
    _m: PhantomData<fn(M)>,
}

/// Longest sender id a received attachment may carry (a Zenoh id is 32 hex digits).
const MAX_SOURCE_LEN: usize = 64;

/// The sender id a sample's attachment carries, if it carries a plausible one.
fn source_of(sample: &zenoh::sample::Sample) -> Option<String> {
    let bytes = sample.attachment()?.to_bytes();
    if bytes.is_empty() || bytes.len() > MAX_SOURCE_LEN {
        return None;
    }
    String::from_utf8(bytes.into_owned())
        .ok()
        .filter(|s| s.chars().all(|c| c.is_ascii_alphanumeric()))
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
            source: zenoh::bytes::ZBytes::from(session.zid().to_string()),
            _m: PhantomData,
        })
    }

    /// Encodes and publishes one message.
    pub async fn put(&self, msg: &M) -> Result<(), NodeError> {
        self.inner
            .put(msg.encode_to_vec())
            .attachment(self.source.clone())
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
    /// The Zenoh id of the session that published it, as its sample says (`None`: not said).
    pub source: Option<String>,
}

/// Subscribes to prost messages of one type. Bad payloads are logged, counted and dropped.
pub struct TypedSubscriber<M> {
    inner: zenoh::pubsub::Subscriber<zenoh::handlers::FifoChannelHandler<zenoh::sample::Sample>>,
    dropped: Arc<AtomicU64>,
    warn: crate::RateLimited,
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
            warn: crate::RateLimited::default(),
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
                source: source_of(&sample),
            }),
            Err(e) => {
                let total = self.dropped.fetch_add(1, Ordering::Relaxed) + 1;
                if let Some(n) = self.warn.due("dropped") {
                    tracing::warn!(%key, error = %e, dropped = n, total, "dropped messages that do not decode or validate");
                }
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
        let warn = crate::RateLimited::default();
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
                        source: source_of(&sample),
                    }),
                    Err(e) => {
                        let total = counter.fetch_add(1, Ordering::Relaxed) + 1;
                        if let Some(n) = warn.due("dropped") {
                            tracing::warn!(%key, error = %e, dropped = n, total, "dropped messages that do not decode or validate");
                        }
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

/// The latest value of a subscription, kept for a service loop that reads it once per cycle:
/// Zenoh's receive thread writes, the loop reads. Every service's inputs sit on this one slot
/// (instead of an `Arc<Mutex<Option<…>>>` and a callback written out in each service). Each write
/// bumps a version, so a loop can tell a new value from the one it already used.
pub struct Latest<T> {
    slot: Arc<std::sync::Mutex<(u64, Option<T>)>>,
    _subscriber: CallbackSubscriber,
}

impl<T: Clone + Send + 'static> Latest<T> {
    /// Subscribes to messages of type `M` on `key`, starting from `initial` (version 0); each
    /// message that `extract` maps to `Some` becomes the latest value (`None` keeps what was
    /// there). Bad payloads are dropped and counted as by [`CallbackSubscriber`].
    pub async fn subscribe<M, F>(
        session: &Session,
        key: String,
        initial: Option<T>,
        extract: F,
    ) -> Result<Self, NodeError>
    where
        M: prost::Message + Default + Validate + Named,
        F: Fn(Received<M>) -> Option<T> + Send + Sync + 'static,
    {
        let slot = Arc::new(std::sync::Mutex::new((0, initial)));
        let sink = slot.clone();
        let subscriber = CallbackSubscriber::declare(session, key, move |r: Received<M>| {
            if let Some(v) = extract(r) {
                if let Ok(mut s) = sink.lock() {
                    s.0 += 1;
                    s.1 = Some(v);
                }
            }
        })
        .await?;
        Ok(Latest {
            slot,
            _subscriber: subscriber,
        })
    }

    /// The latest value (a clone).
    pub fn get(&self) -> Option<T> {
        self.slot.lock().ok().and_then(|s| s.1.clone())
    }

    /// The latest value with its version (0 until the first message).
    pub fn versioned(&self) -> (u64, Option<T>) {
        self.slot
            .lock()
            .map(|s| (s.0, s.1.clone()))
            .unwrap_or((0, None))
    }
}

/// A query that arrived at a [`TypedQueryable`], with its decoded request.
pub struct TypedQuery<Req> {
    query: zenoh::query::Query,
    /// The decoded, validated request.
    pub request: Req,
}

impl<Req> TypedQuery<Req> {
    /// The reply's builder: the encoded message, sent at once (express), not batched.
    fn reply_put<Rep: prost::Message + Named>(
        &self,
        reply: &Rep,
    ) -> zenoh::query::ReplyBuilder<'_, 'static, zenoh::query::ReplyBuilderPut> {
        self.query
            .reply(self.query.key_expr().clone(), reply.encode_to_vec())
            .encoding(encoding_of::<Rep>())
            .express(true)
    }

    /// Sends the reply.
    pub async fn reply<Rep: prost::Message + Named>(&self, reply: &Rep) -> Result<(), NodeError> {
        self.reply_put(reply).await.map_err(zerr("reply"))
    }

    /// Sends the reply from a thread outside the async runtime (one that computed it in
    /// `spawn_blocking`, say), without a hop back to the runtime first.
    pub fn reply_blocking<Rep: prost::Message + Named>(
        &self,
        reply: &Rep,
    ) -> Result<(), NodeError> {
        zenoh::Wait::wait(self.reply_put(reply)).map_err(zerr("reply"))
    }

    /// [`reply_error`](Self::reply_error) from a thread outside the async runtime.
    pub fn reply_error_blocking(&self, detail: &str) -> Result<(), NodeError> {
        zenoh::Wait::wait(self.query.reply_err(detail.to_string())).map_err(zerr("reply_err"))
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
    warn: crate::RateLimited,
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
            warn: crate::RateLimited::default(),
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
                let total = self.rejected.fetch_add(1, Ordering::Relaxed) + 1;
                if let Some(n) = self.warn.due("rejected") {
                    tracing::warn!(key = %query.key_expr(), error = %e, rejected = n, total, "rejected queries that do not decode or validate");
                }
                if let Err(e) = zenoh::Wait::wait(query.reply_err(e.to_string())) {
                    if let Some(n) = self.warn.due("error reply") {
                        tracing::warn!(error = %e, failed = n, "could not send error replies");
                    }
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
    send_query(session, key, request, timeout)
        .await?
        .reply()
        .await
}

/// A query sent and not answered yet ([`send_query`]): the caller can work while the answer is
/// computed and then wait for it with [`reply`](Self::reply).
pub struct PendingReply<Rep> {
    replies: zenoh::handlers::FifoChannelHandler<zenoh::query::Reply>,
    key: String,
    timeout: Duration,
    reply: std::marker::PhantomData<Rep>,
}

impl<Rep> PendingReply<Rep>
where
    Rep: prost::Message + Default + Validate + Named,
{
    /// Waits for the first reply (until the query's timeout, counted from when it was sent) and
    /// decodes it.
    pub async fn reply(self) -> Result<Rep, NodeError> {
        let no_reply = || NodeError::NoReply {
            key: self.key.clone(),
            timeout_ms: self.timeout.as_millis() as u64,
        };
        let reply = self.replies.recv_async().await.map_err(|_| no_reply())?;
        match reply.result() {
            Ok(sample) => Ok(decode_checked::<Rep>(&sample.payload().to_bytes())?),
            Err(err) => Err(NodeError::ReplyError {
                key: self.key.clone(),
                detail: String::from_utf8_lossy(&err.payload().to_bytes()).into_owned(),
            }),
        }
    }
}

/// Sends one query; its first reply comes with [`PendingReply::reply`].
pub async fn send_query<Req, Rep>(
    session: &Session,
    key: &str,
    request: &Req,
    timeout: Duration,
) -> Result<PendingReply<Rep>, NodeError>
where
    Req: prost::Message + Named,
    Rep: prost::Message + Default + Validate + Named,
{
    let replies = session
        .get(key)
        .payload(request.encode_to_vec())
        .encoding(encoding_of::<Req>())
        .express(true)
        .timeout(timeout)
        .await
        .map_err(zerr("get"))?;
    Ok(PendingReply {
        replies,
        key: key.to_string(),
        timeout,
        reply: std::marker::PhantomData,
    })
}
