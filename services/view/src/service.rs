//! The view as a Zenoh service and a Foxglove WebSocket server.
//!
//! One Zenoh callback subscriber on `push/<robot>/**` copies each sample into a bounded queue
//! (counted when full, never blocking Zenoh); one task decodes and validates it, passes it through
//! under its key with our schema, and hands it to the [`SceneBuilder`], whose output it logs on the
//! scene topics. The SDK sends a topic only to the clients subscribed to it, and queues at most
//! `--backlog` messages per client (the oldest go first), so a client that reads nothing costs a
//! bounded amount of memory and slows nobody else.

use crate::scene::{decode_stream, stream_of_key, SceneBuilder, SceneConfig};
use anyhow::{anyhow, Context as _};
use foxglove::{Context, RawChannel, Schema, WebSocketServer};
use push_models::world::WorldConfig;
use push_node::{now_ns, Node};
use push_proto::keys::Stream;
use std::collections::HashMap;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::Duration;

/// Samples queued between the Zenoh callback and the view's task.
const QUEUE: usize = 4096;

/// Flags of `pushctl view`.
#[derive(clap::Args, Debug, Clone)]
pub struct ViewArgs {
    /// Where the Foxglove WebSocket server listens, HOST:PORT. 127.0.0.1 is this machine only;
    /// 0.0.0.0:8765 opens it to the lab network (port 0: any free port, printed at start).
    /// (`--listen` is the mesh's own flag, the Zenoh endpoint, on every command.)
    #[arg(long, default_value = "127.0.0.1:8765")]
    pub ws_listen: String,
    /// World file or built-in name (default, obstacles-1, obstacles-2): the robot's and the box's
    /// geometry and the obstacles drawn.
    #[arg(long)]
    pub world: Option<std::path::PathBuf>,
    /// Scene updates of the robot and the box per second (the state itself is passed through at
    /// its full rate).
    #[arg(long, default_value_t = 30.0)]
    pub rate: f64,
    /// Messages queued per client before the oldest are dropped.
    #[arg(long, default_value_t = 256)]
    pub backlog: usize,
}

/// Splits `HOST:PORT`.
pub fn parse_listen(listen: &str) -> anyhow::Result<(String, u16)> {
    let (host, port) = listen.rsplit_once(':').ok_or_else(|| {
        anyhow!("--ws-listen {listen:?}: expected HOST:PORT, e.g. 127.0.0.1:8765")
    })?;
    let port = port
        .parse::<u16>()
        .map_err(|_| anyhow!("--ws-listen {listen:?}: {port:?} is not a port number"))?;
    let host = host.trim_start_matches('[').trim_end_matches(']');
    if host.is_empty() {
        return Err(anyhow!("--ws-listen {listen:?}: the host is empty"));
    }
    Ok((host.to_string(), port))
}

/// The channels of the server, made on first use of a topic.
struct Channels {
    ctx: Arc<Context>,
    by_topic: HashMap<String, Arc<RawChannel>>,
}

impl Channels {
    fn log(&mut self, topic: &str, schema: Option<Schema>, data: &[u8], log_time: u64) {
        let channel = match self.by_topic.get(topic) {
            Some(c) => c.clone(),
            None => {
                let built = self
                    .ctx
                    .channel_builder(topic)
                    .message_encoding("protobuf")
                    .schema(schema)
                    .build_raw();
                match built {
                    Ok(c) => {
                        self.by_topic.insert(topic.to_string(), c.clone());
                        c
                    }
                    Err(e) => {
                        push_node::warn_every_second!(%topic, error = %e, "cannot open a Foxglove channel");
                        return;
                    }
                }
            }
        };
        channel.log_with_meta(data, foxglove::PartialMetadata::with_log_time(log_time));
    }
}

/// Our schema for a pass-through stream: the message's name in our FileDescriptorSet.
fn our_schema(stream: Stream) -> Schema {
    Schema::new(
        stream.message_type(),
        "protobuf",
        push_proto::descriptor::FILE_DESCRIPTOR_SET,
    )
}

/// Checks that a pass-through payload decodes and validates as its stream's type, so that the
/// view forwards nothing malformed or non-finite; returns the message when the scene draws its
/// stream (decoded once, for both).
fn checked_passthrough(
    stream: Stream,
    payload: &[u8],
) -> Result<Option<crate::scene::StreamMessage>, push_proto::WireError> {
    use push_proto::decode_checked as d;
    use push_proto::msg;
    match stream {
        Stream::MocapPose => d::<msg::BodyPose>(payload).map(|_| None),
        Stream::MocapState => d::<msg::PushState>(payload).map(|_| None),
        Stream::Odom => d::<msg::RobotState>(payload).map(|_| None),
        Stream::SimReset => d::<msg::ResetRequest>(payload).map(|_| None),
        other => decode_stream(other, payload),
    }
}

/// Counters of the running view.
#[derive(Debug, Default)]
pub struct ViewCounters {
    /// Samples that arrived.
    pub received: AtomicU64,
    /// Samples lost because the queue was full.
    pub queue_drops: AtomicU64,
    /// Samples that did not decode or validate.
    pub invalid: AtomicU64,
}

/// The world of these arguments, loaded and checked (before joining the mesh, so that a bad
/// world is reported before the service says it started).
pub fn load_world(args: &ViewArgs) -> anyhow::Result<WorldConfig> {
    WorldConfig::load_or_default(args.world.as_deref()).map_err(|e| anyhow!("view: {e}"))
}

/// Runs the view in `world` ([`load_world`]) until Ctrl-C or SIGTERM.
pub async fn run_service(node: &Node, args: &ViewArgs, world: WorldConfig) -> anyhow::Result<()> {
    run_until(node, args, world, push_node::shutdown_signal()).await
}

/// Runs the view until `stop` completes.
pub async fn run_until(
    node: &Node,
    args: &ViewArgs,
    world: WorldConfig,
    stop: impl std::future::Future<Output = ()>,
) -> anyhow::Result<()> {
    if !(args.rate.is_finite() && args.rate > 0.0) {
        return Err(anyhow!("--rate {}: must be a positive number", args.rate));
    }
    if args.backlog == 0 {
        return Err(anyhow!("--backlog must be at least 1"));
    }
    let (host, port) = parse_listen(&args.ws_listen)?;
    let robot = node.robot().to_string();
    let ctx = Context::new();
    let server = WebSocketServer::new()
        .name(format!("push-view {robot}"))
        .bind(host.clone(), port)
        .context(&ctx)
        .message_backlog_size(args.backlog)
        .start()
        .await
        .with_context(|| {
            format!(
                "view: starting the Foxglove WebSocket server on {}",
                args.ws_listen
            )
        })?;
    println!(
        "view: ws://{host}:{} (in Foxglove: Open connection > Foxglove WebSocket)",
        server.port()
    );

    let counters = Arc::new(ViewCounters::default());
    let (tx, mut rx) = tokio::sync::mpsc::channel::<(String, Vec<u8>, u64)>(QUEUE);
    let c = counters.clone();
    let _sub = node
        .session()
        .declare_subscriber(push_proto::keys::robot_all(&robot))
        .callback(move |sample| {
            if sample.kind() != push_node::zenoh::sample::SampleKind::Put {
                return;
            }
            c.received.fetch_add(1, Ordering::Relaxed);
            let item = (
                sample.key_expr().as_str().to_string(),
                sample.payload().to_bytes().into_owned(),
                now_ns(),
            );
            if tx.try_send(item).is_err() {
                c.queue_drops.fetch_add(1, Ordering::Relaxed);
            }
        })
        .await
        .map_err(|e| anyhow!("view: subscribing to push/{robot}/**: {e}"))?;

    let mut cfg = SceneConfig::for_robot(&robot);
    cfg.state_period_ns = (1e9 / args.rate) as u64;
    let mut builder = SceneBuilder::new(cfg, world);
    let mut channels = Channels {
        ctx: ctx.clone(),
        by_topic: HashMap::new(),
    };
    // The static scene and the latest goal again every second, for clients that join late.
    let mut every_second = tokio::time::interval(Duration::from_secs(1));
    let mut last_goal: Option<crate::scene::Output> = None;
    tokio::pin!(stop);
    loop {
        tokio::select! {
            _ = &mut stop => break,
            _ = every_second.tick() => {
                let now = now_ns();
                let w = builder.world_scene(now);
                for o in std::iter::once(w).chain(last_goal.clone()) {
                    channels.log(&o.topic, o.message.schema(), &o.message.encode(), now);
                }
            }
            item = rx.recv() => {
                let Some((key, payload, log_time)) = item else { break };
                let Some(stream) = stream_of_key(&robot, &key) else { continue };
                let drawn = match checked_passthrough(stream, &payload) {
                    Ok(drawn) => drawn,
                    Err(e) => {
                        counters.invalid.fetch_add(1, Ordering::Relaxed);
                        push_node::warn_every_second!(%key, error = %e, "view: dropped a message that does not decode or validate");
                        continue;
                    }
                };
                channels.log(&key, Some(our_schema(stream)), &payload, log_time);
                let Some(decoded) = drawn else { continue };
                for o in builder.convert(&decoded) {
                    if o.topic.ends_with("/scene/goal") {
                        last_goal = Some(o.clone());
                    }
                    channels.log(&o.topic, o.message.schema(), &o.message.encode(), log_time);
                }
            }
        }
    }
    let stats = builder.stats();
    tracing::info!(
        received = counters.received.load(Ordering::Relaxed),
        queue_drops = counters.queue_drops.load(Ordering::Relaxed),
        invalid = counters.invalid.load(Ordering::Relaxed),
        converted = stats.converted,
        skipped = stats.skipped,
        "view stopped"
    );
    let _ = server.stop();
    Ok(())
}
