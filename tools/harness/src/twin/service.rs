//! The twin's two stand-ins on the mesh, each a thin driver around its core:
//!
//! - [`run_motive`]: the world's true poses (`push/<world>/state`) in, NatNet frames out over
//!   UDP to every client that connected (unicast, as Motive sends to a client that asked), each
//!   after its latency; CONNECT and REQUEST_MODELDEF answered as Motive answers them.
//! - [`run_base`]: the Husky A200 on the ROS side over rmw_zenoh: `cmd_vel` (TwistStamped on
//!   Jazzy) into the velocity loop, the loop's wheel velocity out to the simulator
//!   (`push/<world>/cmd_vel`), wheel odometry, the LiDAR scan and the e-stop back as ROS
//!   messages with rmw_zenoh's attachment, and the node and its endpoints in the ROS graph.

use super::base::{BaseStats, VelocityLoop, WheelOdometry};
use super::config::{BaseConfig, MotiveConfig};
use super::motive::{model_def, MotiveStandIn, MotiveStats, CLOCK_HZ};
use crate::natnet_server::TestServer;
use anyhow::{Context, Result};
use push_husky_bridge::ros::{
    self, Bool, Header, Odometry, Quaternion, Time, Twist, TwistStamped, Vector3,
};
use push_husky_bridge::ros_zenoh::{
    gid, qualify, Attachment, Convention, EntityKind, NodeIdentity,
};
use push_husky_bridge::BridgeConfig;
use push_mocap::natnet::FrameOfData;
use push_node::convert::push_state_from_msg;
use push_node::zenoh::bytes::Encoding;
use push_node::zenoh::sample::SampleKind;
use push_node::zenoh::Session;
use push_node::{now_ns, Node, Qos, Sequencer, TypedPublisher, TypedSubscriber};
use push_proto::keys::Stream;
use push_proto::msg;
use std::future::Future;
use std::net::SocketAddr;
use std::time::Duration;
use tokio::time::Instant;

/// Runs the Motive stand-in until `shutdown`: its command socket on `command`, frames to each
/// connected client's `client_data_port`. The node's liveliness token goes up once the socket is
/// bound (`Node::announce`): a client that saw it can connect. `object_name` and `object_height` are the box's rigid
/// body name (`box`) and height, m.
pub async fn run_motive(
    node: &Node,
    cfg: MotiveConfig,
    command: SocketAddr,
    client_data_port: u16,
    object_name: &str,
    object_height: f64,
    shutdown: impl Future<Output = ()>,
) -> Result<MotiveStats> {
    let mut standin = MotiveStandIn::new(cfg, object_height);
    let server = TestServer::start_as(
        "Motive (push twin)",
        command,
        standin.version(),
        model_def(object_name),
        client_data_port,
        CLOCK_HZ,
    )
    .await
    .with_context(|| format!("binding the NatNet command socket {command}"))?;
    let truth: TypedSubscriber<msg::PushState> =
        TypedSubscriber::declare(node.session(), node.key(Stream::State)).await?;
    let faults = FaultEvents::declare(node).await?;
    // Frames wait out their latency in order on their own task.
    let (tx, mut rx) = tokio::sync::mpsc::channel::<(Instant, FrameOfData)>(1024);
    let sender = tokio::spawn({
        let server = server.clone();
        async move {
            while let Some((due, frame)) = rx.recv().await {
                tokio::time::sleep_until(due).await;
                server.send_frame(&frame).await;
            }
        }
    });
    node.announce().await?;
    tracing::info!(%command, client_data_port, "Motive stand-in streaming");
    tokio::pin!(shutdown);
    loop {
        tokio::select! {
            _ = &mut shutdown => break,
            s = truth.recv() => {
                let Some(s) = s else { break };
                let Some((robot, object)) = push_state_from_msg(&s.msg) else { continue };
                let t = s.msg.header.as_ref().map_or(0, |h| h.stamp_ns) as f64 * 1e-9;
                let host = now_ns() as f64 * 1e-9;
                let frame = standin.frame(t, s.msg.episode, robot.pose, object.pose, host);
                for change in standin.take_changes() {
                    tracing::info!(fault = change.reason(), "twin fault");
                    faults.put(change.reason(), &s.msg).await?;
                }
                if let Some(out) = frame {
                    let due = Instant::now() + Duration::from_secs_f64(out.latency_s);
                    if tx.try_send((due, out.frame)).is_err() {
                        push_node::warn_every_second!("NatNet send queue full: frame lost");
                    }
                }
            }
        }
    }
    drop(tx);
    let _ = sender.await;
    tracing::info!(stats = ?standin.stats, "Motive stand-in stopped");
    Ok(standin.stats)
}

/// The stand-ins' fault events on the world's event stream (`EVENT_KIND_FAULT`).
struct FaultEvents {
    publisher: TypedPublisher<msg::EpisodeEvent>,
    seq: std::sync::Mutex<Sequencer>,
}

impl FaultEvents {
    async fn declare(node: &Node) -> Result<FaultEvents> {
        Ok(FaultEvents {
            publisher: TypedPublisher::declare(
                node.session(),
                node.key(Stream::Events),
                Qos::Reliable,
            )
            .await?,
            seq: std::sync::Mutex::new(Sequencer::default()),
        })
    }

    /// Publishes fault `reason` at the world's state `at` (its episode and poses).
    async fn put(&self, reason: &str, at: &msg::PushState) -> Result<()> {
        let header = self
            .seq
            .lock()
            .map(|mut s| s.header(now_ns(), "world"))
            .map_err(|_| anyhow::anyhow!("fault sequence poisoned"))?;
        let pose = |p: Option<&msg::RobotState>| {
            p.map(|r| msg::Pose2D {
                x: r.x,
                y: r.y,
                theta: r.theta,
            })
        };
        let object = at.object.as_ref().map(|o| msg::Pose2D {
            x: o.x,
            y: o.y,
            theta: o.theta,
        });
        self.publisher
            .put(&msg::EpisodeEvent {
                header: Some(header),
                kind: msg::EventKind::Fault as i32,
                episode: at.episode,
                reason: reason.into(),
                detail: format!("the twin's hardware: {}", reason.replace('_', " ")),
                robot: pose(at.robot.as_ref()),
                object,
            })
            .await?;
        Ok(())
    }
}

/// One ROS publisher of the base: its key, rmw_zenoh's GID and sequence.
struct RosOut {
    publisher: push_node::zenoh::pubsub::Publisher<'static>,
    gid: [u8; 16],
    seq: i64,
    attach: bool,
}

impl RosOut {
    async fn declare(ros: &Session, key: String, gid: [u8; 16], attach: bool) -> Result<RosOut> {
        let publisher = ros
            .declare_publisher(key.clone())
            .encoding(Encoding::APPLICATION_CDR)
            .await
            .map_err(|e| anyhow::anyhow!("declaring the ROS publisher {key}: {e}"))?;
        Ok(RosOut {
            publisher,
            gid,
            seq: 0,
            attach,
        })
    }

    async fn put<M: serde::Serialize>(&mut self, m: &M) -> Result<()> {
        let bytes = ros::to_cdr(m)?;
        self.seq += 1;
        let put = self.publisher.put(bytes);
        let put = if self.attach {
            put.attachment(
                Attachment {
                    sequence_number: self.seq,
                    source_timestamp: now_ns() as i64,
                    gid: self.gid,
                }
                .encode()
                .to_vec(),
            )
        } else {
            put
        };
        put.await.map_err(|e| anyhow::anyhow!("ROS put: {e}"))
    }
}

/// The ROS odometry of the wheel odometry at `stamp_ns`.
fn odometry_msg(odo: &WheelOdometry, stamp_ns: u64) -> Odometry {
    let mut m = Odometry {
        header: Header {
            stamp: Time::from_ns(stamp_ns),
            frame_id: "odom".into(),
        },
        child_frame_id: "base_link".into(),
        ..Odometry::default()
    };
    m.pose.pose.position = Vector3 {
        x: odo.pose.x,
        y: odo.pose.y,
        z: 0.0,
    };
    m.pose.pose.orientation = Quaternion::from_yaw(odo.pose.theta);
    m.twist.twist = Twist {
        linear: Vector3 {
            x: odo.twist.v,
            ..Vector3::default()
        },
        angular: Vector3 {
            z: odo.twist.omega,
            ..Vector3::default()
        },
    };
    // Diagonals as husky_control's control.yaml states them.
    for (i, v) in [0.001, 0.001, 0.001, 0.001, 0.001, 0.03].iter().enumerate() {
        m.pose.covariance.0[i * 7] = *v;
        m.twist.covariance.0[i * 7] = *v;
    }
    m
}

/// The ROS scan (the sensor's frame) of the simulator's: the same beams and ranges.
pub fn ros_scan(s: &msg::LaserScan, frame_id: &str) -> ros::LaserScan {
    ros::LaserScan {
        header: Header {
            stamp: Time::from_ns(s.header.as_ref().map_or(0, |h| h.stamp_ns)),
            frame_id: frame_id.into(),
        },
        angle_min: s.angle_min,
        angle_max: s.angle_max,
        angle_increment: s.angle_increment,
        time_increment: 0.0,
        scan_time: 0.1,
        range_min: s.range_min,
        range_max: s.range_max,
        ranges: s.ranges.clone(),
        intensities: Vec::new(),
    }
}

/// Runs the Husky A200 stand-in until `shutdown`: the ROS side named as the bridge's settings
/// `ros` name it (namespace, distribution, topics), the simulator's keys under the node's robot.
pub async fn run_base(
    node: &Node,
    cfg: BaseConfig,
    ros_side: &BridgeConfig,
    shutdown: impl Future<Output = ()>,
) -> Result<BaseStats> {
    let ros = node.session();
    let naming = ros_side.naming();
    let stamped = ros_side.stamped_commands();
    let cmd_type = if stamped {
        "geometry_msgs/msg/TwistStamped"
    } else {
        "geometry_msgs/msg/Twist"
    };
    let rmw = ros_side.convention == Convention::RmwZenoh;
    let topics = &ros_side.topics;
    let zid = ros.zid().to_string();
    let identity = NodeIdentity {
        domain: ros_side.domain,
        zid: zid.clone(),
        node_id: 0,
        namespace: ros_side.namespace.clone(),
        name: "a200_platform".into(),
    };
    let endpoints = [
        (EntityKind::Subscription, &topics.cmd_vel, cmd_type),
        (EntityKind::Publisher, &topics.odom, "nav_msgs/msg/Odometry"),
        (
            EntityKind::Publisher,
            &topics.scan,
            "sensor_msgs/msg/LaserScan",
        ),
        (EntityKind::Publisher, &topics.estop, "std_msgs/msg/Bool"),
    ];
    let mut tokens = Vec::new();
    if rmw {
        tokens.push(
            ros.liveliness()
                .declare_token(identity.node_token())
                .await
                .map_err(|e| anyhow::anyhow!("ROS node token: {e}"))?,
        );
        for (i, (kind, topic, ty)) in endpoints.iter().enumerate() {
            let fq = qualify(&ros_side.namespace, topic)?;
            let t = identity.entity_token(*kind, i as u32 + 1, &fq, ty, ros_side.distro)?;
            tokens.push(
                ros.liveliness()
                    .declare_token(t)
                    .await
                    .map_err(|e| anyhow::anyhow!("ROS endpoint token: {e}"))?,
            );
        }
    }
    let mut odom_out = RosOut::declare(
        ros,
        naming.topic_key(&topics.odom, "nav_msgs/msg/Odometry")?,
        gid(&zid, 2),
        rmw,
    )
    .await?;
    let mut scan_out = RosOut::declare(
        ros,
        naming.topic_key(&topics.scan, "sensor_msgs/msg/LaserScan")?,
        gid(&zid, 3),
        rmw,
    )
    .await?;
    let mut estop_out = RosOut::declare(
        ros,
        naming.topic_key(&topics.estop, "std_msgs/msg/Bool")?,
        gid(&zid, 4),
        rmw,
    )
    .await?;
    let (cmd_tx, mut cmd_rx) = tokio::sync::mpsc::channel::<Vec<u8>>(256);
    let _cmd_sub = ros
        .declare_subscriber(naming.subscribe_key(&topics.cmd_vel, cmd_type)?)
        .callback(move |s| {
            if s.kind() == SampleKind::Put {
                let _ = cmd_tx.try_send(s.payload().to_bytes().to_vec());
            }
        })
        .await
        .map_err(|e| anyhow::anyhow!("ROS cmd_vel subscriber: {e}"))?;
    let wheels: TypedPublisher<msg::VelocityCommand> =
        TypedPublisher::declare(ros, node.key(Stream::CmdVel), Qos::Control).await?;
    let truth: TypedSubscriber<msg::PushState> =
        TypedSubscriber::declare(ros, node.key(Stream::State)).await?;
    let faults = FaultEvents::declare(node).await?;
    let mut last_truth = msg::PushState::default();
    let scans: TypedSubscriber<msg::LaserScan> =
        TypedSubscriber::declare(ros, node.key(Stream::Scan)).await?;

    let mut lp = VelocityLoop::new(cfg.clone());
    let mut odo = WheelOdometry::new(&cfg);
    let mut seq = Sequencer::default();
    let t0 = Instant::now();
    let since = |t0: Instant| t0.elapsed().as_secs_f64();
    let dt = 1.0 / cfg.rate_hz;
    let mut ticker = tokio::time::interval(Duration::from_secs_f64(dt));
    ticker.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    let mut ticks: u64 = 0;
    let mut bad_payloads: u64 = 0;
    node.announce().await?;
    tracing::info!(namespace = %ros_side.namespace, "A200 stand-in up");
    tokio::pin!(shutdown);
    loop {
        tokio::select! {
            _ = &mut shutdown => break,
            _ = ticker.tick() => {
                let now = since(t0);
                if cfg.estop_after_s.is_some_and(|s| now >= s) && !lp.estop() {
                    tracing::warn!("e-stop pressed");
                    lp.set_estop(true);
                    faults.put("estop_pressed", &last_truth).await?;
                }
                let wheel = lp.tick(now, dt);
                let stamp = now_ns();
                wheels.put(&msg::VelocityCommand {
                    header: Some(seq.header(stamp, "base_link")),
                    v: wheel.v,
                    omega: wheel.omega,
                }).await?;
                odom_out.put(&odometry_msg(&odo, stamp)).await?;
                // The e-stop state at 10 Hz, as the A200's MCU reports it.
                if ticks.is_multiple_of(5) {
                    estop_out.put(&Bool { data: lp.estop() }).await?;
                }
                ticks += 1;
            }
            c = cmd_rx.recv() => {
                let Some(bytes) = c else { break };
                let twist = if stamped {
                    ros::from_cdr::<TwistStamped>(&bytes).map(|t| t.twist)
                } else {
                    ros::from_cdr::<Twist>(&bytes)
                };
                match twist {
                    Ok(t) => lp.command(since(t0), t.linear.x, t.angular.z),
                    Err(e) => {
                        bad_payloads += 1;
                        push_node::warn_every_second!(error = %e, "bad cmd_vel payload dropped");
                    }
                }
            }
            s = truth.recv() => {
                let Some(s) = s else { break };
                if let Some((robot, _)) = push_state_from_msg(&s.msg) {
                    let t = s.msg.header.as_ref().map_or(0, |h| h.stamp_ns) as f64 * 1e-9;
                    odo.observe(t, robot.v, robot.omega);
                }
                last_truth = s.msg;
            }
            s = scans.recv() => {
                let Some(s) = s else { break };
                scan_out.put(&ros_scan(&s.msg, "lidar2d_0_laser")).await?;
            }
        }
    }
    drop(tokens);
    let stats = lp.stats;
    tracing::info!(?stats, bad_payloads, "A200 stand-in stopped");
    Ok(stats)
}
