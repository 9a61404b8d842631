//! The bridge on the mesh. Mesh → robot: `push/<robot>/cmd_vel` from the configured controller,
//! through the safety gate, out as Twist or TwistStamped CDR on the robot's `cmd_vel`. Robot →
//! mesh: odometry as `RobotState` on `push/<robot>/odom`, LiDAR scans as `LaserScan` on
//! `push/<robot>/scan` (sensor pose from the mocap state, else odometry, plus the mount), pose
//! topics as `BodyPose` on `push/<robot>/mocap/pose`, the e-stop into the gate. In rmw_zenoh the
//! bridge is a node in the ROS graph (liveliness tokens), and every sample it sends carries the
//! attachment.

use crate::config::BridgeConfig;
use crate::ros::{self, Header, Odometry, Time, TwistStamped, Vector3};
use crate::ros_zenoh::{gid, qualify, Attachment, Convention, EntityKind, NodeIdentity};
use crate::safety::{Action, Gate, StopReason};
use nalgebra::Vector2;
use push_models::stats::SampleWindow;
use push_models::Pose2;
use push_node::zenoh;
use push_node::{
    now_ns, CallbackSubscriber, Latest, Node, NodeError, Qos, Received, TypedPublisher,
};
use push_proto::keys::{self, Stream};
use push_proto::msg;
use push_proto::Validate;
use std::future::Future;
use std::sync::Arc;
use std::time::{Duration, Instant};
use thiserror::Error;
use zenoh::bytes::Encoding;
use zenoh::qos::{CongestionControl, Priority};
use zenoh::sample::SampleKind;
use zenoh::Session;

/// Why the bridge stopped.
#[derive(Debug, Error)]
pub enum BridgeError {
    /// The mesh failed.
    #[error(transparent)]
    Node(#[from] NodeError),
    /// A name does not fit the convention.
    #[error(transparent)]
    Wire(#[from] crate::ros_zenoh::WireError),
    /// A message could not be encoded.
    #[error(transparent)]
    Cdr(#[from] ros::CdrError),
    /// Zenoh refused an operation.
    #[error("zenoh {op}: {detail}")]
    Zenoh {
        /// Operation.
        op: &'static str,
        /// Detail.
        detail: String,
    },
}

fn zerr(op: &'static str) -> impl FnOnce(zenoh::Error) -> BridgeError {
    move |e| BridgeError::Zenoh {
        op,
        detail: e.to_string(),
    }
}

/// What the bridge did.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct BridgeStats {
    /// Commands received from the controller.
    pub commands: u64,
    /// Commands the gate rejected (e-stop, controller gone, not finite).
    pub rejected: u64,
    /// Frames sent on the robot's `cmd_vel`.
    pub sent: u64,
    /// Zero commands among them.
    pub zeros: u64,
    /// Stops by reason: timeout, e-stop, controller gone.
    pub stops_timeout: u64,
    /// E-stops.
    pub stops_estop: u64,
    /// Controller losses.
    pub stops_controller: u64,
    /// Commands dropped because another session than the followed controller sent them.
    pub foreign_commands: u64,
    /// Liveliness tokens of the controller's name from a session not followed.
    pub duplicate_tokens: u64,
    /// Odometry messages forwarded.
    pub odom: u64,
    /// Scans forwarded.
    pub scans: u64,
    /// Poses forwarded.
    pub poses: u64,
    /// ROS payloads that did not decode.
    pub bad_payloads: u64,
    /// Receipt of a controller command to the CDR publication, µs, median.
    pub cmd_latency_us_p50: f64,
    /// The same, 99th percentile.
    pub cmd_latency_us_p99: f64,
}

/// An input from the ROS side.
enum RosInput {
    Odom(Vec<u8>),
    Scan(Vec<u8>),
    EStop(Vec<u8>),
    Pose(String, Vec<u8>),
}

/// An input from the mesh.
enum MeshInput {
    Command(Received<msg::VelocityCommand>),
    /// A controller token of this session appeared (`true`) or went away.
    Token(String, bool),
}

struct CmdOut {
    publisher: Option<zenoh::pubsub::Publisher<'static>>,
    key: String,
    stamped: bool,
    frame_id: String,
    gid: [u8; 16],
    seq: i64,
    attach: bool,
}

impl CmdOut {
    async fn send(
        &mut self,
        v: f64,
        omega: f64,
        stats: &mut BridgeStats,
    ) -> Result<(), BridgeError> {
        let now = now_ns();
        let twist = ros::Twist {
            linear: Vector3 {
                x: v,
                y: 0.0,
                z: 0.0,
            },
            angular: Vector3 {
                x: 0.0,
                y: 0.0,
                z: omega,
            },
        };
        let bytes = if self.stamped {
            ros::to_cdr(&TwistStamped {
                header: Header {
                    stamp: Time::from_ns(now),
                    frame_id: self.frame_id.clone(),
                },
                twist,
            })?
        } else {
            ros::to_cdr(&twist)?
        };
        self.seq += 1;
        let attachment = Attachment {
            sequence_number: self.seq,
            source_timestamp: now as i64,
            gid: self.gid,
        };
        match &self.publisher {
            Some(p) => {
                let put = p.put(bytes);
                let put = if self.attach {
                    put.attachment(attachment.encode().to_vec())
                } else {
                    put
                };
                put.await.map_err(zerr("put cmd_vel"))?;
            }
            None => {
                // Dry run: the frame that would go out.
                let att = if self.attach {
                    format!(" attachment={}", ros::to_hex(&attachment.encode()))
                } else {
                    String::new()
                };
                println!("{} {}{att}", self.key, ros::to_hex(&bytes));
            }
        }
        stats.sent += 1;
        if v == 0.0 && omega == 0.0 {
            stats.zeros += 1;
        }
        Ok(())
    }
}

/// The robot state of an Odometry: pose in its frame, forward speed and yaw rate from the twist
/// (child frame = the robot), covariance of [x, y, θ, v, ω] from the two 6 × 6 blocks.
pub fn robot_state_from_odometry(o: &Odometry) -> msg::RobotState {
    let p = &o.pose.pose;
    let pc = &o.pose.covariance.0;
    let tc = &o.twist.covariance.0;
    let mut cov = vec![0.0; 25];
    let pose_idx = [0usize, 1, 5];
    for (i, a) in pose_idx.iter().enumerate() {
        for (j, b) in pose_idx.iter().enumerate() {
            cov[i * 5 + j] = pc[a * 6 + b];
        }
    }
    let twist_idx = [0usize, 5];
    for (i, a) in twist_idx.iter().enumerate() {
        for (j, b) in twist_idx.iter().enumerate() {
            cov[(3 + i) * 5 + 3 + j] = tc[a * 6 + b];
        }
    }
    let stamp = o.header.stamp.to_ns();
    msg::RobotState {
        header: Some(msg::Header {
            stamp_ns: if stamp > 0 { stamp } else { now_ns() },
            seq: 0,
            frame_id: "odom".into(),
        }),
        x: p.position.x,
        y: p.position.y,
        theta: p.orientation.yaw(),
        v: o.twist.twist.linear.x,
        omega: o.twist.twist.angular.z,
        covariance: cov,
    }
}

/// Our scan from a ROS one: the sensor's world pose is the robot's (x, y, θ) composed with the
/// mount; ranges outside [range_min, range_max] or not finite become +inf (no return).
pub fn scan_from_ros(s: &ros::LaserScan, robot: [f64; 3], mount: [f64; 3]) -> msg::LaserScan {
    let at =
        Pose2::new(robot[0], robot[1], robot[2]).transform_point(Vector2::new(mount[0], mount[1]));
    let pose = msg::Pose2D {
        x: at.x,
        y: at.y,
        theta: push_models::wrap_angle(robot[2] + mount[2]),
    };
    let ranges = s
        .ranges
        .iter()
        .map(|&r| {
            if r.is_finite() && r >= s.range_min && r <= s.range_max {
                r
            } else {
                f32::INFINITY
            }
        })
        .collect();
    let stamp = s.header.stamp.to_ns();
    msg::LaserScan {
        header: Some(msg::Header {
            stamp_ns: if stamp > 0 { stamp } else { now_ns() },
            seq: 0,
            frame_id: "world".into(),
        }),
        sensor_pose: Some(pose),
        angle_min: s.angle_min,
        angle_max: s.angle_max,
        angle_increment: s.angle_increment,
        range_min: s.range_min,
        range_max: s.range_max,
        ranges,
    }
}

/// A mocap pose for the generic source from a ROS PoseStamped of rigid body `body`.
pub fn body_pose_from_ros(p: &ros::PoseStamped, body: String) -> msg::BodyPose {
    let stamp = p.header.stamp.to_ns();
    let (pos, q) = (p.pose.position, p.pose.orientation);
    msg::BodyPose {
        header: Some(msg::Header {
            stamp_ns: if stamp > 0 { stamp } else { now_ns() },
            seq: 0,
            frame_id: p.header.frame_id.clone(),
        }),
        name: body,
        x: pos.x,
        y: pos.y,
        z: pos.z,
        qx: q.x,
        qy: q.y,
        qz: q.z,
        qw: q.w,
        tracking_valid: true,
    }
}

/// A ROS payload decoded, or counted and logged as bad.
fn decode_ros<M: for<'de> serde::Deserialize<'de>>(
    bytes: &[u8],
    what: &'static str,
    stats: &mut BridgeStats,
) -> Option<M> {
    match ros::from_cdr::<M>(bytes) {
        Ok(m) => Some(m),
        Err(e) => {
            stats.bad_payloads += 1;
            push_node::warn_every_second!(error = %e, what, "bad ROS payload dropped");
            None
        }
    }
}

/// Numbers a header from a per-stream counter.
fn set_seq(header: &mut Option<msg::Header>, seq: &mut u64) {
    if let Some(h) = header.as_mut() {
        h.seq = *seq;
    }
    *seq += 1;
}

/// Publishes a message that validates (1), or counts it as bad (0).
async fn put_valid<M: prost::Message + push_proto::descriptor::Named + Validate>(
    p: &TypedPublisher<M>,
    m: &M,
    bad: &mut u64,
) -> Result<u64, BridgeError> {
    if m.validate().is_ok() {
        p.put(m).await?;
        Ok(1)
    } else {
        *bad += 1;
        Ok(0)
    }
}

/// Runs the bridge until `shutdown` resolves. `dry_run` prints the CDR frames instead of
/// publishing them on the ROS side.
pub async fn run(
    node: &Node,
    cfg: BridgeConfig,
    dry_run: bool,
    shutdown: impl Future<Output = ()>,
) -> Result<BridgeStats, BridgeError> {
    cfg.validate().map_err(|e| BridgeError::Zenoh {
        op: "settings",
        detail: e.to_string(),
    })?;
    let robot = node.robot().to_string();
    let own_ros_session = if cfg.ros_connect.is_empty() {
        None
    } else {
        // The robot's own ROS 2 Zenoh router: a plain client of it (the ROS side has its own
        // security, SROS 2 or rmw_zenoh's; the stack's secure mesh is the other session).
        let m = push_node::MeshArgs::loopback(&robot, "client", &[], &cfg.ros_connect);
        Some(m.open_with_retry(Duration::from_secs(10)).await?)
    };
    let ros: &Session = own_ros_session.as_ref().unwrap_or(node.session());
    let naming = cfg.naming();
    let stamped = cfg.stamped_commands();
    let cmd_type = if stamped {
        "geometry_msgs/msg/TwistStamped"
    } else {
        "geometry_msgs/msg/Twist"
    };
    let cmd_key = naming.topic_key(&cfg.topics.cmd_vel, cmd_type)?;
    let zid = ros.zid().to_string();
    let rmw = cfg.convention == Convention::RmwZenoh;

    // The ROS graph: the node and its endpoints (rmw_zenoh only).
    let identity = NodeIdentity {
        domain: cfg.domain,
        zid: zid.clone(),
        node_id: 0,
        namespace: cfg.namespace.clone(),
        name: cfg.node_name.clone(),
    };
    let mut tokens = Vec::new();
    let mut endpoints: Vec<(EntityKind, String, &str)> = vec![
        (
            EntityKind::Publisher,
            qualify(&cfg.namespace, &cfg.topics.cmd_vel)?,
            cmd_type,
        ),
        (
            EntityKind::Subscription,
            qualify(&cfg.namespace, &cfg.topics.odom)?,
            "nav_msgs/msg/Odometry",
        ),
        (
            EntityKind::Subscription,
            qualify(&cfg.namespace, &cfg.topics.scan)?,
            "sensor_msgs/msg/LaserScan",
        ),
        (
            EntityKind::Subscription,
            qualify(&cfg.namespace, &cfg.topics.estop)?,
            "std_msgs/msg/Bool",
        ),
    ];
    for p in &cfg.poses {
        endpoints.push((
            EntityKind::Subscription,
            qualify(&cfg.namespace, &p.topic)?,
            "geometry_msgs/msg/PoseStamped",
        ));
    }
    if rmw && !dry_run {
        tokens.push(
            ros.liveliness()
                .declare_token(identity.node_token())
                .await
                .map_err(zerr("declare node token"))?,
        );
        for (i, (kind, topic, ty)) in endpoints.iter().enumerate() {
            let t = identity.entity_token(*kind, i as u32 + 1, topic, ty, cfg.distro)?;
            tokens.push(
                ros.liveliness()
                    .declare_token(t)
                    .await
                    .map_err(zerr("declare endpoint token"))?,
            );
        }
    }

    let publisher = if dry_run {
        None
    } else {
        Some(
            ros.declare_publisher(cmd_key.clone())
                .encoding(Encoding::APPLICATION_CDR)
                .priority(Priority::RealTime)
                .congestion_control(CongestionControl::Drop)
                .express(true)
                .await
                .map_err(zerr("declare cmd_vel publisher"))?,
        )
    };
    let mut out = CmdOut {
        publisher,
        key: cmd_key.clone(),
        stamped,
        frame_id: cfg.cmd_frame_id.clone(),
        gid: gid(&zid, 1),
        seq: 0,
        attach: rmw,
    };

    // ROS inputs, through one channel.
    let (ros_tx, mut ros_rx) = tokio::sync::mpsc::channel::<RosInput>(1024);
    let mut ros_subs = Vec::new();
    let subscribe = |key: String, make: Arc<dyn Fn(Vec<u8>) -> RosInput + Send + Sync>| {
        let tx = ros_tx.clone();
        async move {
            ros.declare_subscriber(key)
                .callback(move |sample| {
                    if sample.kind() == SampleKind::Put {
                        let _ = tx.try_send(make(sample.payload().to_bytes().to_vec()));
                    }
                })
                .await
                .map_err(zerr("declare ROS subscriber"))
        }
    };
    ros_subs.push(
        subscribe(
            naming.subscribe_key(&cfg.topics.odom, "nav_msgs/msg/Odometry")?,
            Arc::new(RosInput::Odom),
        )
        .await?,
    );
    ros_subs.push(
        subscribe(
            naming.subscribe_key(&cfg.topics.scan, "sensor_msgs/msg/LaserScan")?,
            Arc::new(RosInput::Scan),
        )
        .await?,
    );
    ros_subs.push(
        subscribe(
            naming.subscribe_key(&cfg.topics.estop, "std_msgs/msg/Bool")?,
            Arc::new(RosInput::EStop),
        )
        .await?,
    );
    for p in &cfg.poses {
        let body = p.body.clone();
        ros_subs.push(
            subscribe(
                naming.subscribe_key(&p.topic, "geometry_msgs/msg/PoseStamped")?,
                Arc::new(move |b| RosInput::Pose(body.clone(), b)),
            )
            .await?,
        );
    }

    // Mesh inputs: only the controller's command key, and its liveliness token.
    let (mesh_tx, mut mesh_rx) = tokio::sync::mpsc::channel::<MeshInput>(1024);
    let tx = mesh_tx.clone();
    let _cmds = CallbackSubscriber::declare(
        node.session(),
        keys::stream(&robot, Stream::CmdVel),
        move |c: Received<msg::VelocityCommand>| {
            let _ = tx.try_send(MeshInput::Command(c));
        },
    )
    .await?;
    let tx = mesh_tx.clone();
    let _alive = node
        .session()
        .liveliness()
        .declare_subscriber(keys::alive(&robot, &cfg.controller))
        .history(true)
        .callback(move |s| {
            let key = s.key_expr().as_str();
            if let Some((_, _, Some(session))) = keys::parse_alive_token(key) {
                let _ = tx.try_send(MeshInput::Token(
                    session.to_string(),
                    s.kind() == SampleKind::Put,
                ));
            }
        })
        .await
        .map_err(zerr("declare liveliness subscriber"))?;
    let latest_state = Latest::subscribe(
        node.session(),
        keys::stream(&robot, Stream::State),
        None,
        |s: Received<msg::PushState>| s.msg.robot.as_ref().map(|r| [r.x, r.y, r.theta]),
    )
    .await?;
    let odom_pub: TypedPublisher<msg::RobotState> = TypedPublisher::declare(
        node.session(),
        keys::stream(&robot, Stream::Odom),
        Qos::State,
    )
    .await?;
    let scan_pub: TypedPublisher<msg::LaserScan> = TypedPublisher::declare(
        node.session(),
        keys::stream(&robot, Stream::Scan),
        Qos::Bulk,
    )
    .await?;
    let pose_pub: TypedPublisher<msg::BodyPose> = TypedPublisher::declare(
        node.session(),
        keys::stream(&robot, Stream::MocapPose),
        Qos::State,
    )
    .await?;
    tracing::info!(cmd_key = %cmd_key, convention = ?cfg.convention, distro = ?cfg.distro, controller = %cfg.controller, dry_run, "bridge up");

    let mut gate = Gate::new(cfg.limits, cfg.timing);
    let mut follow = crate::follow::Follow::default();
    let warn = push_node::RateLimited::default();
    let started = Instant::now();
    let clock = |t: Instant| t.duration_since(started).as_secs_f64();
    let mut stats = BridgeStats::default();
    // The latest 100 000 commands (hours at 10 Hz): a service that runs for days keeps its memory.
    let mut latencies = SampleWindow::new(100_000);
    let mut last_odom_pose: Option<[f64; 3]> = None;
    let (mut odom_seq, mut scan_seq, mut pose_seq) = (0u64, 0u64, 0u64);
    let mut ticker = tokio::time::interval(Duration::from_secs_f64(cfg.timing.tick_s));
    ticker.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    tokio::pin!(shutdown);
    loop {
        tokio::select! {
            _ = &mut shutdown => break,
            _ = ticker.tick() => {
                let was = gate.stopped();
                if let Action::Publish(v, w) = gate.tick(clock(Instant::now())) {
                    out.send(v, w, &mut stats).await?;
                }
                if was.is_none() && gate.stopped() == Some(StopReason::Timeout) {
                    stats.stops_timeout += 1;
                    tracing::warn!("no command for {} s: stopped", cfg.timing.timeout_s);
                }
            }
            m = mesh_rx.recv() => {
                let Some(m) = m else { break };
                match m {
                    MeshInput::Command(c) if !follow.accepts(c.source.as_deref()) => {
                        stats.foreign_commands += 1;
                        if let Some(n) = warn.due("foreign command") {
                            tracing::warn!(from = ?c.source, controller = ?follow.followed(), dropped = n, total = stats.foreign_commands, "commands from a session that is not the followed controller dropped");
                        }
                    }
                    MeshInput::Command(c) => {
                        stats.commands += 1;
                        if let Action::Publish(v, w) = gate.command(clock(Instant::now()), c.msg.v, c.msg.omega) {
                            out.send(v, w, &mut stats).await?;
                            latencies.push(now_ns().saturating_sub(c.received_ns) as f64 / 1e3);
                        }
                    }
                    MeshInput::Token(session, put) => {
                        use crate::follow::TokenEvent;
                        let event = if put { follow.token_put(&session) } else { follow.token_gone(&session) };
                        let alive = match &event {
                            TokenEvent::Followed(_) => Some(true),
                            TokenEvent::Lost(_) => Some(false),
                            TokenEvent::Duplicate(_) | TokenEvent::OtherGone(_) => None,
                        };
                        match &event {
                            TokenEvent::Followed(z) => match node.secure_identity() {
                                Some(_) => tracing::info!(controller = %cfg.controller, session = %z, "controller alive: following its session; on the secure mesh only the controller's certificate may declare its token and put cmd_vel (the router's policy)"),
                                None => tracing::info!(controller = %cfg.controller, session = %z, "controller alive: following its session"),
                            },
                            TokenEvent::Lost(z) => {
                                stats.stops_controller += 1;
                                tracing::warn!(controller = %cfg.controller, session = %z, "controller gone: stopped");
                            }
                            TokenEvent::Duplicate(z) => {
                                stats.duplicate_tokens += 1;
                                tracing::warn!(controller = %cfg.controller, session = %z, followed = ?follow.followed(), "a second session declares the controller's name: ignored");
                            }
                            TokenEvent::OtherGone(z) => tracing::info!(session = %z, "a session not followed is gone"),
                        }
                        if let Some(alive) = alive {
                            if let Action::Publish(v, w) = gate.set_controller_alive(clock(Instant::now()), alive) {
                                out.send(v, w, &mut stats).await?;
                            }
                        }
                    }
                }
            }
            r = ros_rx.recv() => {
                let Some(r) = r else { break };
                match r {
                    RosInput::EStop(b) => {
                        if let Some(e) = decode_ros::<ros::Bool>(&b, "e-stop", &mut stats) {
                            let was = gate.stopped();
                            if let Action::Publish(v, w) = gate.set_estop(clock(Instant::now()), e.data) {
                                out.send(v, w, &mut stats).await?;
                            }
                            if e.data && was != Some(StopReason::EStop) {
                                stats.stops_estop += 1;
                                tracing::warn!("e-stop set: stopped");
                            }
                        }
                    }
                    RosInput::Odom(b) => {
                        if let Some(o) = decode_ros::<Odometry>(&b, "odometry", &mut stats) {
                            let mut m = robot_state_from_odometry(&o);
                            set_seq(&mut m.header, &mut odom_seq);
                            last_odom_pose = Some([m.x, m.y, m.theta]);
                            stats.odom += put_valid(&odom_pub, &m, &mut stats.bad_payloads).await?;
                        }
                    }
                    RosInput::Scan(b) => {
                        if let Some(s) = decode_ros::<ros::LaserScan>(&b, "scan", &mut stats) {
                            match latest_state.get().or(last_odom_pose) {
                                Some(pose) => {
                                    let mut m = scan_from_ros(&s, pose, cfg.lidar_mount);
                                    set_seq(&mut m.header, &mut scan_seq);
                                    stats.scans += put_valid(&scan_pub, &m, &mut stats.bad_payloads).await?;
                                }
                                None => tracing::debug!("scan before any robot pose: dropped"),
                            }
                        }
                    }
                    RosInput::Pose(body, b) => {
                        if let Some(p) = decode_ros::<ros::PoseStamped>(&b, "pose", &mut stats) {
                            let mut m = body_pose_from_ros(&p, body);
                            set_seq(&mut m.header, &mut pose_seq);
                            stats.poses += put_valid(&pose_pub, &m, &mut stats.bad_payloads).await?;
                        }
                    }
                }
            }
        }
    }
    // Leaving: the robot gets a zero command on the way out.
    if gate.output() != (0.0, 0.0) {
        out.send(0.0, 0.0, &mut stats).await?;
    }
    stats.rejected = gate.rejected;
    stats.cmd_latency_us_p50 = latencies.percentile(0.5).unwrap_or(0.0);
    stats.cmd_latency_us_p99 = latencies.percentile(0.99).unwrap_or(0.0);
    drop(tokens);
    if let Some(s) = own_ros_session {
        let _ = s.close().await;
    }
    Ok(stats)
}
