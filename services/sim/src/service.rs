//! The simulator as a Zenoh service: publishes ground-truth state (`push/<robot>/state`), scans
//! and events, takes velocity commands and serves resets. Wiring only; the physics and the clocks
//! are in [`crate::physics`] and [`crate::clock`].

use crate::clock::{ClockKind, RealtimeDriver};
use crate::physics::{ContactStatus, Scan, SimEvent, Simulator, Snapshot};
use push_node::convert::{
    command_from_msg, object_to_msg, pose_from_msg, pose_to_msg, robot_to_msg,
};
use push_node::{
    now_ns, Node, NodeError, Qos, Sequencer, TypedPublisher, TypedQueryable, TypedSubscriber,
};
use push_proto::keys::Stream;
use push_proto::msg;
use std::future::Future;
use std::time::Duration;

/// Publishers and headers of the service.
struct Outputs {
    state: TypedPublisher<msg::PushState>,
    scan: TypedPublisher<msg::LaserScan>,
    events: TypedPublisher<msg::EpisodeEvent>,
    state_seq: Sequencer,
    scan_seq: Sequencer,
    event_seq: Sequencer,
    /// Added to simulated time to make stamps: wall-clock episode start (real time) or 0 (lockstep).
    epoch_ns: u64,
}

fn ns(t: f64) -> u64 {
    (t.max(0.0) * 1e9).round() as u64
}

/// The wire form of a snapshot.
pub fn push_state_msg(s: &Snapshot, episode: u64, header: msg::Header) -> msg::PushState {
    let in_contact = s.status != ContactStatus::Separated;
    let rel = s.robot.pose.inverse_transform_point(s.contact.point);
    msg::PushState {
        robot: Some(robot_to_msg(&s.robot, header.clone())),
        object: Some(object_to_msg(&s.object, header.clone())),
        contact: Some(msg::ContactInfo {
            in_contact,
            point_x: if in_contact { rel.x } else { 0.0 },
            point_y: if in_contact { rel.y } else { 0.0 },
            bumper_angle: if in_contact {
                s.contact.bumper_angle
            } else {
                0.0
            },
            mode: if in_contact {
                s.contact.mode.as_str().to_string()
            } else {
                String::new()
            },
            gap: if s.contact.gap.is_finite() {
                s.contact.gap
            } else {
                0.0
            },
        }),
        episode,
        header: Some(header),
    }
}

/// The wire form of a scan.
pub fn scan_msg(s: &Scan, range_min: f64, range_max: f64, header: msg::Header) -> msg::LaserScan {
    let n = s.ranges.len().max(1) as f64;
    msg::LaserScan {
        header: Some(header),
        sensor_pose: Some(pose_to_msg(&s.pose)),
        angle_min: s.angle_min as f32,
        angle_max: (s.angle_min + (n - 1.0) * s.angle_increment) as f32,
        angle_increment: s.angle_increment as f32,
        range_min: range_min as f32,
        range_max: range_max as f32,
        ranges: s.ranges.clone(),
    }
}

impl Outputs {
    async fn declare(node: &Node, epoch_ns: u64) -> Result<Self, NodeError> {
        let s = node.session();
        Ok(Outputs {
            state: TypedPublisher::declare(s, node.key(Stream::State), Qos::State).await?,
            scan: TypedPublisher::declare(s, node.key(Stream::Scan), Qos::Bulk).await?,
            events: TypedPublisher::declare(s, node.key(Stream::Events), Qos::Reliable).await?,
            state_seq: Sequencer::default(),
            scan_seq: Sequencer::default(),
            event_seq: Sequencer::default(),
            epoch_ns,
        })
    }

    async fn state(&mut self, sim: &mut Simulator, s: &Snapshot) -> Result<(), NodeError> {
        let observed = sim.observe(s);
        let header = self.state_seq.header(self.epoch_ns + ns(s.time), "world");
        self.state
            .put(&push_state_msg(&observed, sim.episode(), header))
            .await
    }

    async fn scan(&mut self, sim: &mut Simulator) -> Result<(), NodeError> {
        let scan = sim.scan();
        let header = self.scan_seq.header(self.epoch_ns + ns(scan.time), "world");
        let l = &sim.world().lidar;
        self.scan
            .put(&scan_msg(&scan, l.range_min, l.range_max, header))
            .await
    }

    async fn event(
        &mut self,
        sim: &Simulator,
        kind: msg::EventKind,
        reason: &str,
        detail: String,
    ) -> Result<(), NodeError> {
        let s = sim.snapshot();
        let header = self.event_seq.header(self.epoch_ns + ns(s.time), "world");
        let ev = msg::EpisodeEvent {
            header: Some(header),
            kind: kind as i32,
            episode: sim.episode(),
            reason: reason.to_string(),
            detail,
            robot: Some(pose_to_msg(&s.robot.pose)),
            object: Some(pose_to_msg(&s.object.pose)),
        };
        self.events.put(&ev).await
    }

    async fn sim_events(&mut self, sim: &Simulator, events: &[SimEvent]) -> Result<(), NodeError> {
        for e in events {
            match e {
                SimEvent::ContactMade => {
                    self.event(sim, msg::EventKind::ContactMade, "", String::new())
                        .await?
                }
                SimEvent::ContactLost { reason } => {
                    self.event(
                        sim,
                        msg::EventKind::ContactLost,
                        reason,
                        contact_loss_detail(reason).to_string(),
                    )
                    .await?
                }
                SimEvent::Collision { body, obstacle } => {
                    let reason = format!("{body}:obstacle:{obstacle}");
                    self.event(
                        sim,
                        msg::EventKind::Collision,
                        &reason,
                        format!("{body} hit obstacle {obstacle}"),
                    )
                    .await?
                }
            }
        }
        Ok(())
    }

    async fn episode_start(&mut self, sim: &mut Simulator) -> Result<(), NodeError> {
        let p = *sim.params();
        let detail = format!(
            "seed {} mu_c {:.4} cof ({:.4}, {:.4}) c {:.4} mu_floor {:.4}",
            sim.seed(),
            p.contact_friction,
            p.centre_of_friction.x,
            p.centre_of_friction.y,
            p.c,
            p.floor_friction
        );
        self.event(sim, msg::EventKind::EpisodeStart, "", detail)
            .await?;
        let s = sim.snapshot();
        self.state(sim, &s).await?;
        self.scan(sim).await
    }
}

fn reset_start(req: &msg::ResetRequest) -> Option<(push_models::Pose2, push_models::Pose2)> {
    if !req.has_start {
        return None;
    }
    Some((
        pose_from_msg(req.robot.as_ref()?),
        pose_from_msg(req.object.as_ref()?),
    ))
}

/// The reply refusing a reset to an impossible start (`None`: the start is fine, or it is the
/// world's own). The episode goes on as it was.
fn refused_start(
    sim: &Simulator,
    start: Option<(push_models::Pose2, push_models::Pose2)>,
) -> Option<msg::ResetReply> {
    let (robot, object) = start?;
    let error = sim.check_start(robot, object).err()?;
    push_node::warn_every_second!(%error, "reset refused");
    Some(msg::ResetReply {
        header: Some(msg::Header {
            stamp_ns: 0,
            seq: sim.episode(),
            frame_id: "world".into(),
        }),
        episode: sim.episode(),
        state: None,
        error,
    })
}

fn reset_reply(sim: &Simulator, epoch_ns: u64) -> msg::ResetReply {
    let s = sim.snapshot();
    let header = msg::Header {
        stamp_ns: epoch_ns + ns(s.time),
        seq: sim.episode(),
        frame_id: "world".into(),
    };
    msg::ResetReply {
        header: Some(header.clone()),
        episode: sim.episode(),
        state: Some(push_state_msg(&s, sim.episode(), header)),
        error: String::new(),
    }
}

/// Runs the simulator service until `shutdown` resolves.
pub async fn run(
    node: &Node,
    sim: Simulator,
    clock: ClockKind,
    shutdown: impl Future<Output = ()>,
) -> Result<(), NodeError> {
    let commands: TypedSubscriber<msg::VelocityCommand> =
        TypedSubscriber::declare(node.session(), node.key(Stream::CmdVel)).await?;
    let resets: TypedQueryable<msg::ResetRequest> =
        TypedQueryable::declare(node.session(), node.key(Stream::SimReset)).await?;
    tracing::info!(?clock, seed = sim.seed(), "simulator running");
    match clock {
        ClockKind::Lockstep => run_lockstep(node, sim, &commands, &resets, shutdown).await,
        ClockKind::Realtime => run_realtime(node, sim, &commands, &resets, shutdown).await,
    }
}

async fn run_lockstep(
    node: &Node,
    mut sim: Simulator,
    commands: &TypedSubscriber<msg::VelocityCommand>,
    resets: &TypedQueryable<msg::ResetRequest>,
    shutdown: impl Future<Output = ()>,
) -> Result<(), NodeError> {
    let mut out = Outputs::declare(node, 0).await?;
    // Let subscribers that connect with us see the initial state.
    tokio::time::sleep(Duration::from_millis(200)).await;
    out.episode_start(&mut sim).await?;
    tokio::pin!(shutdown);
    loop {
        tokio::select! {
            _ = &mut shutdown => return Ok(()),
            cmd = commands.recv() => {
                let Some(cmd) = cmd else { return Ok(()) };
                let events = sim.step(command_from_msg(&cmd.msg));
                let s = sim.snapshot();
                out.state(&mut sim, &s).await?;
                if sim.scan_due() {
                    out.scan(&mut sim).await?;
                }
                out.sim_events(&sim, &events).await?;
            }
            q = resets.recv() => {
                let Some(q) = q else { return Ok(()) };
                let start = reset_start(&q.request);
                if let Some(refused) = refused_start(&sim, start) {
                    q.reply(&refused).await?;
                    continue;
                }
                sim.reset(q.request.seed, start);
                q.reply(&reset_reply(&sim, 0)).await?;
                out.episode_start(&mut sim).await?;
            }
        }
    }
}

async fn run_realtime(
    node: &Node,
    sim: Simulator,
    commands: &TypedSubscriber<msg::VelocityCommand>,
    resets: &TypedQueryable<msg::ResetRequest>,
    shutdown: impl Future<Output = ()>,
) -> Result<(), NodeError> {
    let dt = sim.world().physics.substep_dt();
    let mut out = Outputs::declare(node, now_ns()).await?;
    let mut driver = RealtimeDriver::new(sim);
    out.episode_start(driver.sim_mut()).await?;
    let mut ticker = tokio::time::interval(Duration::from_secs_f64(dt));
    ticker.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Burst);
    let mut was_stale = false;
    tokio::pin!(shutdown);
    loop {
        tokio::select! {
            _ = &mut shutdown => return Ok(()),
            _ = ticker.tick() => {
                let tick = driver.tick();
                if tick.starts_step {
                    if tick.stale_command && !was_stale {
                        out.event(driver.sim(), msg::EventKind::CommandStale, "timeout", "command older than the timeout: robot stopped".into()).await?;
                    }
                    was_stale = tick.stale_command;
                }
                out.state(driver.sim_mut(), &tick.snapshot).await?;
                if let Some(events) = tick.step_events {
                    if driver.sim().scan_due() {
                        out.scan(driver.sim_mut()).await?;
                    }
                    out.sim_events(driver.sim(), &events).await?;
                }
            }
            cmd = commands.recv() => {
                let Some(cmd) = cmd else { return Ok(()) };
                driver.receive(command_from_msg(&cmd.msg));
            }
            q = resets.recv() => {
                let Some(q) = q else { return Ok(()) };
                let start = reset_start(&q.request);
                if let Some(refused) = refused_start(driver.sim(), start) {
                    q.reply(&refused).await?;
                    continue;
                }
                driver.reset(q.request.seed, start);
                out.epoch_ns = now_ns();
                q.reply(&reset_reply(driver.sim(), out.epoch_ns)).await?;
                out.episode_start(driver.sim_mut()).await?;
                ticker.reset();
            }
        }
    }
}

/// What a contact-loss reason of the simulator means, in words (the event's detail).
fn contact_loss_detail(reason: &str) -> &'static str {
    match reason {
        "off_bumper" => "the box touches the robot outside the bumper's arc",
        "separated" => "the box is no longer touching the robot",
        _ => "the box left the bumper",
    }
}
