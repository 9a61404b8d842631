//! The logger service: subscribes to key expressions (default: the robot's whole prefix) and writes
//! MCAP with `push_node::record` — one channel per key expression, the protobuf schema of each
//! message type named by its Zenoh encoding, `log_time` at receipt, `publish_time` from the
//! message header, a sequence per channel, zstd chunks, a metadata record with the software version
//! and the configuration.
//!
//! Crash safety: the current chunk is ended and flushed to the file every `flush_interval`
//! (default 1 s), so a `kill -9` loses at most that much; `pushctl log recover` reads the rest.
//! Files rotate by size or duration. A message whose type the logger cannot name is recorded as
//! raw bytes on a channel without schema and counted, never dropped. The Zenoh callback only copies
//! the sample into a queue; one writer thread owns the file.

#![cfg_attr(test, allow(clippy::unwrap_used, clippy::expect_used))]

use push_node::record::{McapRecorder, RecordError};
use push_node::{message_type_of, now_ns, Node, NodeError};
use std::collections::BTreeMap;
use std::fs::File;
use std::future::Future;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc;
use std::sync::Arc;
use std::time::{Duration, Instant};
use thiserror::Error;

/// Logger errors.
#[derive(Debug, Error)]
pub enum LoggerError {
    /// Joining the mesh or subscribing failed.
    #[error(transparent)]
    Node(#[from] NodeError),
    /// Writing the file failed.
    #[error(transparent)]
    Record(#[from] RecordError),
    /// A setting is unusable.
    #[error("logger settings: {0}")]
    Config(String),
    /// The writer thread died.
    #[error("logger writer thread: {0}")]
    Writer(String),
}

/// Settings.
#[derive(Debug, Clone)]
pub struct LoggerConfig {
    /// Key expressions to record.
    pub keys: Vec<String>,
    /// The first file; rotated files get `_001`, `_002`, ... before the extension.
    pub out: PathBuf,
    /// How often the current chunk is flushed to the file.
    pub flush_interval: Duration,
    /// Start a new file after this many payload bytes.
    pub rotate_bytes: Option<u64>,
    /// Start a new file after this long.
    pub rotate_after: Option<Duration>,
    /// Entries of the metadata record (`push.logger`) written at the start of every file.
    pub metadata: BTreeMap<String, String>,
    /// Messages the queue between the Zenoh callback and the writer holds before it counts drops.
    pub queue: usize,
}

impl LoggerConfig {
    /// Defaults for `robot`: its whole prefix, 1 s flushes, no rotation.
    pub fn for_robot(robot: &str, out: PathBuf) -> Self {
        LoggerConfig {
            keys: vec![push_proto::keys::robot_all(robot)],
            out,
            flush_interval: Duration::from_secs(1),
            rotate_bytes: None,
            rotate_after: None,
            metadata: BTreeMap::new(),
            queue: 1 << 20,
        }
    }
}

/// What the logger did.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct LoggerStats {
    /// Samples the subscribers delivered.
    pub received: u64,
    /// Messages written.
    pub recorded: u64,
    /// Of those, written as raw bytes (type unknown).
    pub raw: u64,
    /// Samples lost because the writer's queue was full (counted and reported, never silent).
    pub queue_drops: u64,
    /// Files written, in order.
    pub files: Vec<PathBuf>,
}

/// One sample on its way to the file.
struct Incoming {
    key: String,
    schema: Option<String>,
    data: Vec<u8>,
    log_time: u64,
}

/// Only the header of any of our messages (every `push.v1` message carries it as field 1); the
/// rest of the payload is skipped by prost as unknown fields.
#[derive(Clone, PartialEq, prost::Message)]
struct HeaderOnly {
    #[prost(message, optional, tag = "1")]
    header: Option<push_proto::msg::Header>,
}

/// `publish_time` of a recorded message: the header stamp, or the receipt time when the payload
/// has none (raw bytes, other encodings).
pub fn publish_time(data: &[u8], schema: Option<&str>, log_time: u64) -> u64 {
    use prost::Message;
    if schema.is_none() {
        return log_time;
    }
    HeaderOnly::decode(data)
        .ok()
        .and_then(|h| h.header)
        .map(|h| h.stamp_ns)
        .filter(|s| *s > 0)
        .unwrap_or(log_time)
}

/// The path of file `index` of a recording that starts at `first` (`run.mcap`, `run_001.mcap`, ...).
pub fn rotated_path(first: &Path, index: usize) -> PathBuf {
    if index == 0 {
        return first.to_path_buf();
    }
    let stem = first
        .file_stem()
        .map(|s| s.to_string_lossy().to_string())
        .unwrap_or_else(|| "recording".into());
    let ext = first
        .extension()
        .map(|e| e.to_string_lossy().to_string())
        .unwrap_or_else(|| "mcap".into());
    first.with_file_name(format!("{stem}_{index:03}.{ext}"))
}

/// The writer side: owns the open file, flushes and rotates it.
struct Writer {
    cfg: LoggerConfig,
    recorder: Option<McapRecorder<BufWriter<File>>>,
    index: usize,
    opened: Instant,
    bytes: u64,
    last_flush: Instant,
    stats: LoggerStats,
}

impl Writer {
    fn new(cfg: LoggerConfig) -> Result<Self, LoggerError> {
        let mut w = Writer {
            cfg,
            recorder: None,
            index: 0,
            opened: Instant::now(),
            bytes: 0,
            last_flush: Instant::now(),
            stats: LoggerStats::default(),
        };
        w.open()?;
        Ok(w)
    }

    fn open(&mut self) -> Result<(), LoggerError> {
        let path = rotated_path(&self.cfg.out, self.index);
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir)
                .map_err(|e| LoggerError::Config(format!("creating {}: {e}", dir.display())))?;
        }
        let mut rec = McapRecorder::create(&path)?;
        let mut meta = self.cfg.metadata.clone();
        meta.insert(
            "software".into(),
            format!("push-logger {}", env!("CARGO_PKG_VERSION")),
        );
        meta.insert("keys".into(), self.cfg.keys.join(","));
        meta.insert("file_index".into(), self.index.to_string());
        rec.metadata("push.logger", meta)?;
        rec.flush()?;
        self.recorder = Some(rec);
        self.stats.files.push(path);
        self.opened = Instant::now();
        self.bytes = 0;
        self.last_flush = Instant::now();
        Ok(())
    }

    fn write(&mut self, m: Incoming) -> Result<(), LoggerError> {
        let Some(rec) = self.recorder.as_mut() else {
            return Err(LoggerError::Writer("no open file".into()));
        };
        let publish = publish_time(&m.data, m.schema.as_deref(), m.log_time);
        rec.write_raw(&m.key, m.schema.as_deref(), &m.data, m.log_time, publish)?;
        self.stats.recorded += 1;
        if m.schema.is_none() {
            self.stats.raw += 1;
        }
        self.bytes += m.data.len() as u64;
        let by_size = self.cfg.rotate_bytes.is_some_and(|b| self.bytes >= b);
        let by_time = self
            .cfg
            .rotate_after
            .is_some_and(|d| self.opened.elapsed() >= d);
        if by_size || by_time {
            self.close()?;
            self.index += 1;
            self.open()?;
        }
        Ok(())
    }

    fn tick(&mut self) -> Result<(), LoggerError> {
        if self.last_flush.elapsed() >= self.cfg.flush_interval {
            if let Some(rec) = self.recorder.as_mut() {
                rec.flush()?;
            }
            self.last_flush = Instant::now();
        }
        Ok(())
    }

    fn close(&mut self) -> Result<(), LoggerError> {
        if let Some(rec) = self.recorder.take() {
            rec.finish()?;
        }
        Ok(())
    }
}

fn writer_loop(
    cfg: LoggerConfig,
    rx: mpsc::Receiver<Incoming>,
) -> Result<LoggerStats, LoggerError> {
    let interval = cfg.flush_interval.max(Duration::from_millis(10));
    let mut w = Writer::new(cfg)?;
    loop {
        match rx.recv_timeout(interval) {
            Ok(m) => w.write(m)?,
            Err(mpsc::RecvTimeoutError::Timeout) => {}
            Err(mpsc::RecvTimeoutError::Disconnected) => break,
        }
        w.tick()?;
    }
    w.close()?;
    Ok(w.stats)
}

/// Records until `shutdown` resolves, then drains the queue, writes the summary and returns what
/// it did. Once the subscribers are declared the node's liveliness token goes up (a node started
/// with [`Node::start_unannounced`] counts as up only from then on) and `ready` is called.
pub async fn run(
    node: &Node,
    cfg: LoggerConfig,
    shutdown: impl Future<Output = ()>,
    ready: impl FnOnce(),
) -> Result<LoggerStats, LoggerError> {
    if cfg.keys.is_empty() {
        return Err(LoggerError::Config("no key expressions to record".into()));
    }
    if cfg.flush_interval.is_zero() {
        return Err(LoggerError::Config("flush interval must be > 0".into()));
    }
    let (tx, rx) = mpsc::sync_channel::<Incoming>(cfg.queue.max(1));
    let writer_cfg = cfg.clone();
    let writer = std::thread::Builder::new()
        .name("logger-writer".into())
        .spawn(move || writer_loop(writer_cfg, rx))
        .map_err(|e| LoggerError::Writer(e.to_string()))?;
    let received = Arc::new(AtomicU64::new(0));
    let drops = Arc::new(AtomicU64::new(0));
    let mut subscribers = Vec::new();
    for key in &cfg.keys {
        let (tx, received, drops) = (tx.clone(), received.clone(), drops.clone());
        let sub = node
            .session()
            .declare_subscriber(key.clone())
            .callback(move |sample| {
                if sample.kind() != push_node::zenoh::sample::SampleKind::Put {
                    return;
                }
                received.fetch_add(1, Ordering::Relaxed);
                let m = Incoming {
                    key: sample.key_expr().as_str().to_string(),
                    schema: message_type_of(sample.encoding()),
                    data: sample.payload().to_bytes().into_owned(),
                    log_time: now_ns(),
                };
                if tx.try_send(m).is_err() {
                    let n = drops.fetch_add(1, Ordering::Relaxed) + 1;
                    if n.is_power_of_two() {
                        tracing::warn!(dropped = n, "logger queue full: messages dropped");
                    }
                }
            })
            .await
            .map_err(|e| NodeError::Zenoh {
                op: "declare subscriber",
                detail: e.to_string(),
            })?;
        subscribers.push(sub);
    }
    drop(tx);
    node.announce().await?;
    ready();
    shutdown.await;
    // Undeclaring drops the callbacks and with them the last senders: the writer drains and ends.
    for s in subscribers {
        let _ = s.undeclare().await;
    }
    let mut stats = tokio::task::spawn_blocking(move || writer.join())
        .await
        .map_err(|e| LoggerError::Writer(e.to_string()))?
        .map_err(|_| LoggerError::Writer("panicked".into()))??;
    stats.received = received.load(Ordering::Relaxed);
    stats.queue_drops = drops.load(Ordering::Relaxed);
    Ok(stats)
}

/// Arguments of the logger service (`pushctl log record`, `push-logger`).
#[derive(Debug, Clone, clap::Args)]
pub struct LoggerArgs {
    /// Output file (rotated files get _001, _002, ...).
    #[arg(long, default_value = "out/logs/recording.mcap")]
    pub out: PathBuf,
    /// Key expression to record (repeatable); default: push/<robot>/**.
    #[arg(long = "key")]
    pub keys: Vec<String>,
    /// Flush interval, s: at most this much is lost on a crash.
    #[arg(long, default_value_t = 1.0)]
    pub flush: f64,
    /// Rotate after this many MB of payload.
    #[arg(long)]
    pub rotate_mb: Option<f64>,
    /// Rotate after this many seconds.
    #[arg(long)]
    pub rotate_seconds: Option<f64>,
}

impl LoggerArgs {
    /// The settings for `robot`.
    pub fn config(&self, robot: &str) -> Result<LoggerConfig, LoggerError> {
        let mut cfg = LoggerConfig::for_robot(robot, self.out.clone());
        if !self.keys.is_empty() {
            cfg.keys = self.keys.clone();
        }
        let secs = |what: &str, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(Duration::from_secs_f64(v))
            } else {
                Err(LoggerError::Config(format!("{what} must be > 0, got {v}")))
            }
        };
        cfg.flush_interval = secs("--flush", self.flush)?;
        cfg.rotate_after = self
            .rotate_seconds
            .map(|s| secs("--rotate-seconds", s))
            .transpose()?;
        cfg.rotate_bytes = match self.rotate_mb {
            Some(mb) if mb.is_finite() && mb > 0.0 => Some((mb * 1e6) as u64),
            Some(mb) => {
                return Err(LoggerError::Config(format!(
                    "--rotate-mb must be > 0, got {mb}"
                )))
            }
            None => None,
        };
        cfg.metadata
            .insert("flush_s".into(), self.flush.to_string());
        cfg.metadata.insert(
            "rotate_mb".into(),
            self.rotate_mb.map_or("none".into(), |v| v.to_string()),
        );
        cfg.metadata.insert(
            "rotate_seconds".into(),
            self.rotate_seconds.map_or("none".into(), |v| v.to_string()),
        );
        Ok(cfg)
    }
}

/// Runs the logger service until Ctrl-C or SIGTERM and reports what it recorded.
pub async fn run_service(
    mesh: &push_node::MeshArgs,
    args: &LoggerArgs,
) -> anyhow::Result<LoggerStats> {
    // Up (its token on the mesh) only once it subscribes: what the demo waits for before it
    // starts the episode.
    let node = Node::start_unannounced(mesh, "logger").await?;
    let cfg = args.config(node.robot())?;
    let stats = run(
        &node,
        cfg,
        push_node::shutdown_signal(),
        || tracing::info!(out = %args.out.display(), "recording"),
    )
    .await?;
    tracing::info!(received = stats.received, recorded = stats.recorded, raw = stats.raw, queue_drops = stats.queue_drops, files = ?stats.files, "logger stopped");
    let _ = node.close().await;
    Ok(stats)
}
