//! The MPPI controller as a Zenoh service: at 10 Hz on the latest state, one rollout query per
//! cycle to the model server (or in-process when none is configured, and as the fallback when the
//! server does not answer within the cycle), the command at real-time priority and diagnostics
//! beside it. Stale state (older than `state_timeout`) stops the robot; missed deadlines are counted.
//!
//! A cycle plans only on a state it has not planned on before, and sends nothing while it has no
//! goal or after the episode ended (one stop command on the way out; the base's own command timeout
//! does the rest). That keeps a lockstep simulator, which steps once per command, in step with the
//! controller: one command per state, the same sequence as the in-process evaluation.
//!
//! In clutter the planner's corridor (`push/<robot>/corridor`) switches on the corridor terms
//! (Eq 4.16–4.18) for the goal it was planned for; while the planner reports no path the robot
//! stands still rather than push blind.

use crate::controller::{CycleReport, Mppi};
use crate::episode::{EpisodeEnd, EpisodeRules, EpisodeTracker};
use crate::MppiConfig;
use push_models::corridor::CorridorConfig;
use push_models::corridor::CorridorField;
use push_models::ensemble::Ensemble;
use push_models::kinematics::RobotLimits;
use push_models::rollout::{rollout, RolloutOutput};
use push_models::{ObjectState, RobotState, UnicycleCommand};
use push_node::convert::{
    command_to_msg, push_state_from_msg, rollout_output_from_msg, rollout_request_to_msg,
};
use push_node::{
    now_ns, query, CallbackSubscriber, Node, NodeError, Qos, Received, Sequencer, TypedPublisher,
};
use push_proto::keys::{self, Stream};
use push_proto::msg;
use std::future::Future;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// Settings of the service.
#[derive(Debug, Clone)]
pub struct ServiceConfig {
    /// Controller.
    pub mppi: MppiConfig,
    /// Episode rules.
    pub rules: EpisodeRules,
    /// Model name on the mesh (`push/model/<name>/rollout`); `None`: in-process only.
    pub remote_model: Option<String>,
    /// Initial goal (also settable on `push/<robot>/goal`).
    pub goal: Option<[f64; 2]>,
    /// State older than this stops the robot, s.
    pub state_timeout: f64,
    /// Kinematic substeps per step.
    pub substeps: usize,
    /// Robot limits.
    pub limits: RobotLimits,
    /// Robot and box geometry (the world's).
    pub geometry: push_models::world::PushGeometry,
}

/// The latest corridor from the planner.
#[derive(Debug, Default)]
struct CorridorSlot {
    version: u64,
    field: Option<Arc<CorridorField>>,
    blocked: bool,
    goal: Option<[f64; 2]>,
}

/// Where this cycle's rollouts came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RolloutSource {
    /// The model server.
    Remote,
    /// In-process.
    Local,
}

/// Counters the service keeps.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct ServiceStats {
    /// Control cycles run.
    pub cycles: u64,
    /// Cycles that took longer than the control period.
    pub missed_deadlines: u64,
    /// Cycles served by the in-process fallback after a remote failure.
    pub fallbacks: u64,
    /// Cycles that stopped the robot because the state was stale or missing.
    pub stale_stops: u64,
}

async fn remote_rollout(
    node: &Node,
    model: &str,
    mppi: &Mppi,
    robot: &RobotState,
    object: &ObjectState,
    substeps: usize,
    timeout: Duration,
) -> Result<RolloutOutput, NodeError> {
    let h = msg::Header {
        stamp_ns: now_ns(),
        seq: 0,
        frame_id: "world".into(),
    };
    let req = rollout_request_to_msg(
        h,
        model,
        robot,
        object,
        &mppi.spec(substeps),
        mppi.sampled().to_vec(),
    );
    let reply: msg::RolloutReply =
        query(node.session(), &keys::model_rollout(model), &req, timeout).await?;
    Ok(rollout_output_from_msg(reply))
}

fn diagnostics(
    report: &CycleReport,
    out: &RolloutOutput,
    mppi: &Mppi,
    header: msg::Header,
    cycle_ms: f64,
    stats: &ServiceStats,
    source: RolloutSource,
) -> msg::ControllerDiagnostics {
    let (k, t) = (mppi.config().samples, mppi.config().horizon);
    let traj = |i: usize| msg::Trajectory2D {
        robot: (0..t)
            .map(|j| {
                let o = (i * t + j) * 3;
                msg::Pose2D {
                    x: out.robot[o] as f64,
                    y: out.robot[o + 1] as f64,
                    theta: out.robot[o + 2] as f64,
                }
            })
            .collect(),
        object: (0..t)
            .map(|j| {
                let o = (i * t + j) * 3;
                msg::Pose2D {
                    x: out.object_mean[o] as f64,
                    y: out.object_mean[o + 1] as f64,
                    theta: out.object_mean[o + 2] as f64,
                }
            })
            .collect(),
        cost: 0.0,
        weight: 0.0,
    };
    let w = mppi.config().weights;
    msg::ControllerDiagnostics {
        header: Some(header.clone()),
        controller: "mppi".into(),
        chosen: Some(traj(report.best_sample)),
        samples: (0..k).step_by((k / 8).max(1)).map(traj).collect(),
        costs: report
            .terms
            .iter()
            .map(|s| msg::CostTermStats {
                name: s.name.into(),
                weight: w.weight_of(s.name),
                mean: s.mean,
                min: s.min,
                max: s.max,
                chosen: s.best,
            })
            .collect(),
        cycle_ms,
        missed_deadlines: stats.missed_deadlines,
        min_cost: report.min_cost,
        effective_samples: report.effective_samples,
        v_max: report.v_max,
        command: Some(command_to_msg(&report.command, header)),
        rollout_source: match source {
            RolloutSource::Remote => "remote",
            RolloutSource::Local => "local",
        }
        .into(),
    }
}

/// Runs the controller until `shutdown` resolves. `ensemble` is the in-process model (required
/// when `remote_model` is `None`; the fallback otherwise).
pub async fn run(
    node: &Node,
    cfg: ServiceConfig,
    ensemble: Option<Ensemble>,
    shutdown: impl Future<Output = ()>,
) -> Result<ServiceStats, NodeError> {
    let latest: Arc<Mutex<Option<Received<msg::PushState>>>> = Arc::new(Mutex::new(None));
    let sink = latest.clone();
    let _states = CallbackSubscriber::declare(
        node.session(),
        node.key(Stream::State),
        move |r: Received<msg::PushState>| {
            if let Ok(mut l) = sink.lock() {
                *l = Some(r);
            }
        },
    )
    .await?;
    let goal_slot: Arc<Mutex<Option<[f64; 2]>>> = Arc::new(Mutex::new(cfg.goal));
    let goal_sink = goal_slot.clone();
    let _goals = CallbackSubscriber::declare(
        node.session(),
        node.key(Stream::Goal),
        move |g: Received<msg::Goal>| {
            if let Ok(mut s) = goal_sink.lock() {
                *s = Some([g.msg.x, g.msg.y]);
            }
        },
    )
    .await?;
    let corridor_slot: Arc<Mutex<CorridorSlot>> = Arc::new(Mutex::new(CorridorSlot::default()));
    let corridor_sink = corridor_slot.clone();
    let _corridors = CallbackSubscriber::declare(
        node.session(),
        node.key(Stream::Corridor),
        move |c: Received<msg::Corridor>| {
            let goal = c.msg.goal.as_ref().map(|g| [g.x, g.y]);
            let update = match msg::CorridorStatus::try_from(c.msg.status) {
                Ok(msg::CorridorStatus::Ok) => {
                    match push_node::convert::corridor_from_msg(
                        &c.msg,
                        CorridorConfig::default().cap,
                    ) {
                        Ok(f) => Some((Some(Arc::new(f)), false)),
                        Err(e) => {
                            tracing::warn!(error = %e, "corridor dropped");
                            None
                        }
                    }
                }
                Ok(msg::CorridorStatus::NoPath) => Some((None, true)),
                _ => None,
            };
            if let (Some((field, blocked)), Ok(mut s)) = (update, corridor_sink.lock()) {
                s.version += 1;
                s.field = field;
                s.blocked = blocked;
                s.goal = goal;
            }
        },
    )
    .await?;
    let mut corridor_version = 0u64;
    let mut corridor_goal: Option<[f64; 2]> = None;
    let mut blocked = false;
    let cmd_pub: TypedPublisher<msg::VelocityCommand> =
        TypedPublisher::declare(node.session(), node.key(Stream::CmdVel), Qos::Control).await?;
    let diag_pub: TypedPublisher<msg::ControllerDiagnostics> =
        TypedPublisher::declare(node.session(), node.key(Stream::MppiDiag), Qos::Bulk).await?;
    let event_pub: TypedPublisher<msg::EpisodeEvent> =
        TypedPublisher::declare(node.session(), node.key(Stream::Events), Qos::Reliable).await?;
    let mut mppi = Mppi::new(cfg.mppi, cfg.limits, cfg.geometry);
    let mut tracker = EpisodeTracker::new(cfg.rules);
    let mut stats = ServiceStats::default();
    let (mut cmd_seq, mut diag_seq, mut ev_seq) = (
        Sequencer::default(),
        Sequencer::default(),
        Sequencer::default(),
    );
    let period = Duration::from_secs_f64(cfg.mppi.dt);
    let mut ticker = tokio::time::interval(period);
    ticker.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    let mut episode: Option<u64> = None;
    let mut goal_seen: Option<[f64; 2]> = None;
    let mut ended: Option<EpisodeEnd> = None;
    let mut episode_t0 = 0.0;
    let mut remote_down_until = 0u64;
    let mut last_planned: Option<(u64, u64)> = None;
    tokio::pin!(shutdown);
    loop {
        tokio::select! {
            _ = &mut shutdown => {
                let _ = cmd_pub.put(&command_to_msg(&UnicycleCommand::STOP, cmd_seq.header(now_ns(), "robot"))).await;
                return Ok(stats);
            }
            _ = ticker.tick() => {}
        }
        let start = Instant::now();
        stats.cycles += 1;
        let state = latest.lock().ok().and_then(|l| l.clone());
        let goal = goal_slot.lock().ok().and_then(|g| *g);
        let fresh = state
            .as_ref()
            .filter(|s| now_ns().saturating_sub(s.received_ns) as f64 * 1e-9 <= cfg.state_timeout);
        let Some(goal) = goal else { continue };
        let Some(s) = fresh else {
            if state.is_some() {
                stats.stale_stops += 1;
            }
            cmd_pub
                .put(&command_to_msg(
                    &UnicycleCommand::STOP,
                    cmd_seq.header(now_ns(), "robot"),
                ))
                .await?;
            continue;
        };
        let id = (s.msg.episode, s.received_ns);
        if last_planned == Some(id) {
            continue;
        }
        last_planned = Some(id);
        let Some((robot, object)) = push_state_from_msg(&s.msg) else {
            continue;
        };
        if episode != Some(s.msg.episode) || goal_seen != Some(goal) {
            episode = Some(s.msg.episode);
            goal_seen = Some(goal);
            mppi.reset();
            tracker = EpisodeTracker::new(cfg.rules);
            ended = None;
            episode_t0 = s.msg.header.as_ref().map_or(0, |h| h.stamp_ns) as f64 * 1e-9;
        }
        let t = s.msg.header.as_ref().map_or(0, |h| h.stamp_ns) as f64 * 1e-9;
        let distance = (object.pose.x - goal[0]).hypot(object.pose.y - goal[1]);
        if ended.is_none() {
            if let Some(end) = tracker.observe(distance, t - episode_t0) {
                ended = Some(end);
                let kind = if end == EpisodeEnd::Timeout {
                    msg::EventKind::Timeout
                } else {
                    msg::EventKind::GoalReached
                };
                let ev = msg::EpisodeEvent {
                    header: Some(ev_seq.header(now_ns(), "world")),
                    kind: kind as i32,
                    episode: s.msg.episode,
                    reason: end.as_str().to_string(),
                    detail: format!(
                        "object {distance:.3} m from the goal ({:.2}, {:.2})",
                        goal[0], goal[1]
                    ),
                    robot: Some(msg::Pose2D {
                        x: robot.pose.x,
                        y: robot.pose.y,
                        theta: robot.pose.theta,
                    }),
                    object: Some(msg::Pose2D {
                        x: object.pose.x,
                        y: object.pose.y,
                        theta: object.pose.theta,
                    }),
                };
                event_pub.put(&ev).await?;
                cmd_pub
                    .put(&command_to_msg(
                        &UnicycleCommand::STOP,
                        cmd_seq.header(now_ns(), "robot"),
                    ))
                    .await?;
            }
        }
        if ended.is_some() {
            continue;
        }
        if let Ok(c) = corridor_slot.lock() {
            // A corridor counts for the goal it was planned for only: on a new corridor, and when
            // the goal moves before the planner has answered it.
            if c.version != corridor_version || goal_seen != corridor_goal {
                corridor_version = c.version;
                corridor_goal = goal_seen;
                let for_this_goal = c
                    .goal
                    .is_some_and(|g| (g[0] - goal[0]).hypot(g[1] - goal[1]) < 0.01);
                blocked = c.blocked && for_this_goal;
                mppi.set_corridor(c.field.clone().filter(|_| for_this_goal));
            }
        }
        if blocked {
            cmd_pub
                .put(&command_to_msg(
                    &UnicycleCommand::STOP,
                    cmd_seq.header(now_ns(), "robot"),
                ))
                .await?;
            continue;
        }
        mppi.sample(&object);
        let budget = period.mul_f64(0.7).saturating_sub(start.elapsed());
        let mut source = RolloutSource::Local;
        let mut out = None;
        if let Some(model) = &cfg.remote_model {
            if stats.cycles >= remote_down_until {
                match remote_rollout(node, model, &mppi, &robot, &object, cfg.substeps, budget)
                    .await
                {
                    Ok(o) => {
                        out = Some(o);
                        source = RolloutSource::Remote;
                    }
                    Err(e) => {
                        tracing::warn!(error = %e, "model server did not answer; in-process rollouts for this cycle");
                        stats.fallbacks += 1;
                        remote_down_until = stats.cycles + 10;
                    }
                }
            }
        }
        let out = match (out, &ensemble) {
            (Some(o), _) => o,
            (None, Some(e)) => {
                let spec = mppi.spec(cfg.substeps);
                tokio::task::block_in_place(|| rollout(e, &robot, &object, mppi.sampled(), &spec))
            }
            (None, None) => {
                // No model at all this cycle: stop safely and try again next cycle.
                cmd_pub
                    .put(&command_to_msg(
                        &UnicycleCommand::STOP,
                        cmd_seq.header(now_ns(), "robot"),
                    ))
                    .await?;
                continue;
            }
        };
        let report = mppi.update(&object, &out, goal);
        cmd_pub
            .put(&command_to_msg(
                &report.command,
                cmd_seq.header(now_ns(), "robot"),
            ))
            .await?;
        let cycle_ms = start.elapsed().as_secs_f64() * 1e3;
        if start.elapsed() > period {
            stats.missed_deadlines += 1;
        }
        let d = diagnostics(
            &report,
            &out,
            &mppi,
            diag_seq.header(now_ns(), "world"),
            cycle_ms,
            &stats,
            source,
        );
        diag_pub.put(&d).await?;
    }
}
