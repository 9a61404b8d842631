//! The mocap service on the mesh: NatNet (or a replayed capture or log) in, filtered states out on
//! the simulator's keys, so the controller runs unchanged on the real robot:
//!
//! - `push/<robot>/state` (`PushState`), decimated to the controller rate (10 Hz by default);
//! - `push/<robot>/mocap/state` (`PushState`) at the mocap rate;
//! - `push/<robot>/mocap/bodies` (`MocapFrame`): every tracked rigid body at the mocap rate.
//!
//! Poses from any other source arrive on `push/<robot>/mocap/pose` (`BodyPose`, e.g. a ROS 2
//! PoseStamped through the bridge) and go through the same frame mapping and filters.

use crate::client::{Channel, NatNetClient};
use crate::config::MocapConfig;
use crate::ingest::{Handled, Ingest, Output};
use crate::natnet;
use push_models::stats::SampleWindow;
use push_node::convert::push_state_from_msg;
use push_node::record::{read_recording, McapRecorder};
use push_node::{now_ns, CallbackSubscriber, Node, NodeError, Qos, Received, TypedPublisher};
use push_proto::keys::{self, Stream};
use push_proto::msg;
use std::collections::BTreeMap;
use std::future::Future;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};
use thiserror::Error;

/// Why the service stopped.
#[derive(Debug, Error)]
pub enum ServiceError {
    /// The mesh failed.
    #[error(transparent)]
    Node(#[from] NodeError),
    /// A socket failed.
    #[error(transparent)]
    Client(#[from] crate::client::ClientError),
    /// Bad settings.
    #[error(transparent)]
    Config(#[from] crate::config::ConfigError),
    /// A capture, log or CSV could not be read or written.
    #[error("{path}: {detail}")]
    File {
        /// File.
        path: String,
        /// What failed.
        detail: String,
    },
}

/// Where poses come from.
#[derive(Debug, Clone, PartialEq)]
pub enum Source {
    /// A NatNet server (the `[natnet]` settings).
    NatNet,
    /// A recorded NatNet capture or an MCAP log of the stack, played at `speed` × real time
    /// (0 = as fast as possible).
    Replay {
        /// File.
        path: PathBuf,
        /// Speed factor.
        speed: f64,
    },
    /// Only the generic pose source on the mesh.
    PosesOnly,
}

/// Extra outputs.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Outputs {
    /// Record every NatNet datagram to this MCAP file (replayable with `--replay`).
    pub capture: Option<PathBuf>,
    /// Write every body's filtered state to this CSV.
    pub csv: Option<PathBuf>,
}

/// What the service did.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ServiceStats {
    /// Frames processed.
    pub frames: u64,
    /// Datagrams dropped as malformed.
    pub parse_errors: u64,
    /// Measurements rejected by the gates.
    pub outliers: u64,
    /// `PushState`s published on `push/<robot>/state`.
    pub states: u64,
    /// Frames published on `push/<robot>/mocap/bodies`.
    pub body_frames: u64,
    /// Parse + filter + publish time per frame, ms, 99th percentile.
    pub ms_per_frame_p99: f64,
    /// The same, median.
    pub ms_per_frame_p50: f64,
    /// Keep-alives sent.
    pub keepalives: u64,
}

/// The topic of raw NatNet datagrams in a capture.
pub const CAPTURE_TOPIC: &str = "natnet/datagrams";

struct Publishers {
    state: TypedPublisher<msg::PushState>,
    full: TypedPublisher<msg::PushState>,
    bodies: TypedPublisher<msg::MocapFrame>,
    period: f64,
    next_state_t: f64,
    durations: SampleWindow,
    csv: Option<std::io::BufWriter<std::fs::File>>,
    csv_path: String,
}

impl Publishers {
    async fn publish(
        &mut self,
        cfg: &MocapConfig,
        out: &Output,
        started: Instant,
        stats: &mut ServiceStats,
    ) -> Result<(), ServiceError> {
        if cfg.publish.bodies {
            self.bodies.put(&out.bodies).await?;
            stats.body_frames += 1;
        }
        if let Some(s) = &out.state {
            if cfg.publish.full_rate_state {
                self.full.put(s).await?;
            }
            // Decimate on the mocap clock, half a frame early so 120/10 Hz gives every 12th frame.
            if out.t + 0.5 / 120.0 >= self.next_state_t || self.period == 0.0 {
                self.state.put(s).await?;
                stats.states += 1;
                self.next_state_t = if out.t > self.next_state_t + self.period {
                    out.t + self.period
                } else {
                    self.next_state_t + self.period
                };
            }
        }
        self.durations.push(started.elapsed().as_secs_f64() * 1e3);
        if let Some(w) = self.csv.as_mut() {
            for b in &out.bodies.bodies {
                writeln!(
                    w,
                    "{:.6},{},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{}",
                    out.t, b.name, b.x, b.y, b.theta, b.vx, b.vy, b.omega, b.valid as u8
                )
                .map_err(|e| ServiceError::File {
                    path: self.csv_path.clone(),
                    detail: e.to_string(),
                })?;
            }
        }
        Ok(())
    }
}

fn file_err(path: &Path) -> impl Fn(String) -> ServiceError + '_ {
    move |detail| ServiceError::File {
        path: path.display().to_string(),
        detail,
    }
}

/// Runs the service until `shutdown` resolves (or a replay ends).
pub async fn run(
    node: &Node,
    cfg: MocapConfig,
    source: Source,
    outputs: Outputs,
    shutdown: impl Future<Output = ()>,
) -> Result<ServiceStats, ServiceError> {
    let mut ingest = Ingest::new(cfg.clone())?;
    let period = if cfg.publish.state_rate > 0.0 {
        1.0 / cfg.publish.state_rate
    } else {
        0.0
    };
    let csv = match &outputs.csv {
        Some(p) => {
            let mut w = std::io::BufWriter::new(
                std::fs::File::create(p).map_err(|e| file_err(p)(e.to_string()))?,
            );
            writeln!(w, "t,body,x,y,theta,vx,vy,omega,valid")
                .map_err(|e| file_err(p)(e.to_string()))?;
            Some(w)
        }
        None => None,
    };
    let mut pubs = Publishers {
        state: TypedPublisher::declare(node.session(), node.key(Stream::State), Qos::State).await?,
        full: TypedPublisher::declare(node.session(), node.key(Stream::MocapState), Qos::State)
            .await?,
        bodies: TypedPublisher::declare(node.session(), node.key(Stream::MocapBodies), Qos::State)
            .await?,
        period,
        next_state_t: f64::NEG_INFINITY,
        // The latest 1 000 000 frames (2.3 h at 120 Hz) for the timing percentiles.
        durations: SampleWindow::new(1_000_000),
        csv,
        csv_path: outputs
            .csv
            .as_ref()
            .map(|p| p.display().to_string())
            .unwrap_or_default(),
    };
    let (pose_tx, mut pose_rx) = tokio::sync::mpsc::channel::<Received<msg::BodyPose>>(4096);
    let _poses = CallbackSubscriber::declare(
        node.session(),
        node.key(Stream::MocapPose),
        move |p: Received<msg::BodyPose>| {
            if pose_tx.try_send(p).is_err() {
                push_node::warn_every_second!("pose queue full; pose dropped");
            }
        },
    )
    .await?;
    let mut capture = match &outputs.capture {
        Some(p) => Some(McapRecorder::create(p).map_err(|e| file_err(p)(e.to_string()))?),
        None => None,
    };
    let capture_path = outputs.capture.clone().unwrap_or_default();
    let capture_err = file_err(&capture_path);
    let mut stats = ServiceStats::default();
    tokio::pin!(shutdown);
    match source {
        Source::NatNet => {
            let client = NatNetClient::open(&cfg.natnet).await?;
            tracing::info!(server = %cfg.natnet.server, multicast = cfg.natnet.multicast, data = ?client.data_addr().ok(), "NatNet client up");
            client.connect().await?;
            client.request_model_def().await?;
            let (mut buf, mut cmd_buf) = (
                vec![0u8; natnet::MAX_PACKET + 1],
                vec![0u8; natnet::MAX_PACKET + 1],
            );
            let keepalive = Duration::from_secs_f64(cfg.natnet.keepalive_s);
            let mut last_keepalive = Instant::now();
            let mut connected = false;
            let mut last_connect = Instant::now();
            let mut last_model_request = Instant::now();
            let mut last_error_log = Instant::now() - Duration::from_secs(10);
            loop {
                let got = tokio::select! {
                    _ = &mut shutdown => break,
                    p = pose_rx.recv() => {
                        if let Some(p) = p {
                            let started = Instant::now();
                            let out = ingest.on_pose(&p.msg, p.received_ns);
                            pubs.publish(&cfg, &out, started, &mut stats).await?;
                        }
                        continue;
                    }
                    r = client.recv(&mut buf, &mut cmd_buf, keepalive.min(Duration::from_millis(500))) => match r {
                        Ok(got) => got,
                        Err(e) => {
                            // A socket error (an ICMP refusal reported on the next receive) is not
                            // the end: log it, wait a little, go on.
                            if last_error_log.elapsed() > Duration::from_secs(1) {
                                tracing::warn!(error = %e, "NatNet socket error");
                                last_error_log = Instant::now();
                            }
                            tokio::time::sleep(Duration::from_millis(100)).await;
                            None
                        }
                    },
                };
                if client.unicast() && last_keepalive.elapsed() >= keepalive {
                    client.keep_alive().await?;
                    stats.keepalives += 1;
                    last_keepalive = Instant::now();
                }
                if !connected
                    && last_connect.elapsed()
                        >= Duration::from_secs_f64(cfg.natnet.connect_timeout_s.max(0.5))
                {
                    tracing::warn!(server = %cfg.natnet.server, "no server description yet; asking again");
                    client.connect().await?;
                    client.request_model_def().await?;
                    last_connect = Instant::now();
                }
                let Some((n, channel)) = got else { continue };
                let bytes = if channel == Channel::Data {
                    &buf[..n]
                } else {
                    &cmd_buf[..n]
                };
                let started = Instant::now();
                let recv_ns = now_ns();
                if let Some(c) = capture.as_mut() {
                    c.write_raw(CAPTURE_TOPIC, None, bytes, recv_ns, recv_ns)
                        .map_err(|e| capture_err(e.to_string()))?;
                }
                match ingest.on_datagram(bytes, recv_ns) {
                    Ok(Handled::Frame(out)) => {
                        pubs.publish(&cfg, &out, started, &mut stats).await?;
                        if out.models_changed
                            && last_model_request.elapsed() > Duration::from_secs(1)
                        {
                            client.request_model_def().await?;
                            last_model_request = Instant::now();
                        }
                    }
                    Ok(Handled::ServerInfo) => {
                        connected = true;
                        tracing::info!(version = %ingest.version(), "NatNet server description received");
                    }
                    Ok(Handled::ModelDef | Handled::Other) => {}
                    Err(e) => {
                        if last_error_log.elapsed() > Duration::from_secs(1) {
                            tracing::warn!(error = %e, dropped = ingest.stats.parse_errors, "malformed NatNet datagram dropped");
                            last_error_log = Instant::now();
                        }
                    }
                }
            }
        }
        Source::Replay { path, speed } => {
            let rec = read_recording(&path).map_err(|e| file_err(&path)(e.to_string()))?;
            for problem in rec.problems() {
                tracing::warn!(file = %path.display(), %problem, "damaged recording: replaying what is readable");
            }
            let messages = rec.messages;
            let start_wall = Instant::now();
            let first = messages.first().map_or(0, |m| m.log_time);
            for m in messages {
                if speed > 0.0 {
                    let due = Duration::from_secs_f64(
                        m.log_time.saturating_sub(first) as f64 * 1e-9 / speed,
                    );
                    if let Some(wait) = due.checked_sub(start_wall.elapsed()) {
                        tokio::select! {
                            _ = &mut shutdown => break,
                            _ = tokio::time::sleep(wait) => {}
                        }
                    }
                }
                let started = Instant::now();
                let out = if m.topic == CAPTURE_TOPIC {
                    ingest
                        .on_datagram(&m.data, m.log_time)
                        .ok()
                        .and_then(Handled::into_output)
                } else if m.schema == "push.v1.PushState"
                    && keys::parse_stream(&m.topic).is_some_and(|(_, s)| s == Stream::State)
                {
                    push_node::decode_checked::<msg::PushState>(&m.data)
                        .ok()
                        .and_then(|s| {
                            let (r, o) = push_state_from_msg(&s)?;
                            let stamp = s.header.as_ref().map_or(m.log_time, |h| h.stamp_ns);
                            Some(ingest.on_planar(
                                stamp as f64 * 1e-9,
                                Some(r.pose),
                                Some(o.pose),
                                stamp,
                            ))
                        })
                } else if m.schema == "push.v1.BodyPose" {
                    push_node::decode_checked::<msg::BodyPose>(&m.data)
                        .ok()
                        .map(|p| ingest.on_pose(&p, m.log_time))
                } else {
                    None
                };
                if let Some(out) = out {
                    pubs.publish(&cfg, &out, started, &mut stats).await?;
                }
            }
        }
        Source::PosesOnly => loop {
            tokio::select! {
                _ = &mut shutdown => break,
                p = pose_rx.recv() => {
                    let Some(p) = p else { break };
                    let started = Instant::now();
                    let out = ingest.on_pose(&p.msg, p.received_ns);
                    pubs.publish(&cfg, &out, started, &mut stats).await?;
                }
            }
        },
    }
    if let Some(c) = capture {
        let mut meta = BTreeMap::new();
        meta.insert("natnet_version".to_string(), ingest.version().to_string());
        let mut c = c;
        c.metadata("natnet", meta)
            .map_err(|e| capture_err(e.to_string()))?;
        c.finish().map_err(|e| capture_err(e.to_string()))?;
    }
    if let Some(mut w) = pubs.csv.take() {
        w.flush().map_err(|e| ServiceError::File {
            path: pubs.csv_path.clone(),
            detail: e.to_string(),
        })?;
    }
    stats.frames = ingest.stats.frames;
    stats.parse_errors = ingest.stats.parse_errors;
    stats.outliers = ingest.outliers();
    stats.ms_per_frame_p50 = pubs.durations.percentile(0.5).unwrap_or(0.0);
    stats.ms_per_frame_p99 = pubs.durations.percentile(0.99).unwrap_or(0.0);
    Ok(stats)
}
