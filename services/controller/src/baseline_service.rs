//! A baseline controller (SAC, Krivic et al.) as a Zenoh service in the controller's place, as a
//! core without I/O ([`BaselineLoop`]) and a thin driver ([`run`]).
//!
//! It keeps the MPPI service's contract, so that a lab compares methods on the same mesh and the
//! bridge drives the robot with either: the same keys (state, goal and corridor in; `cmd_vel`,
//! diagnostics and episode events out), the same liveliness token and identity (`mppi`: the
//! controller's place, which the bridge follows and the secure mesh's policy allows to command),
//! the same episode rules (goal tolerance, stall, time limit), one command per new state at the
//! 10 Hz period, the robot stopped on stale state, on an input outside the envelope and, among
//! obstacles, until the planner's corridor for this goal has come.

use crate::controller::Controller;
use crate::episode::EpisodeRules;
use crate::gate::{EpisodeGate, Gate, GateClient};
use crate::service::{CorridorCache, LoopInputs};
use push_models::corridor::CorridorField;
use push_models::envelope::Envelope;
use push_models::kinematics::RobotLimits;
use push_models::UnicycleCommand;
use push_node::convert::command_to_msg;
use push_node::{now_ns, Latest, Node, NodeError, Qos, Received, Sequencer, TypedPublisher};
use push_proto::keys::Stream;
use push_proto::msg;
use std::future::Future;
use std::sync::Arc;
use std::time::{Duration, Instant};

/// Settings of a baseline service.
#[derive(Debug, Clone, Copy)]
pub struct BaselineConfig {
    /// Episode rules (the MPPI service's).
    pub rules: EpisodeRules,
    /// Initial goal (also settable on `push/<robot>/goal`).
    pub goal: Option<[f64; 2]>,
    /// State older than this stops the robot, s.
    pub state_timeout: f64,
    /// Control period, s.
    pub dt: f64,
    /// Robot limits.
    pub limits: RobotLimits,
    /// What states, goals and commands may be.
    pub envelope: Envelope,
}

/// Counters of a baseline service.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct BaselineStats {
    /// Commands computed.
    pub commands: u64,
    /// Cycles that stopped the robot for stale or missing state.
    pub stale_stops: u64,
    /// Cycles that stopped the robot for a state or goal outside the envelope.
    pub refused_inputs: u64,
    /// Commands withheld (outside the limits; the robot was stopped instead).
    pub withheld_commands: u64,
    /// Cycles that took longer than the period.
    pub missed_deadlines: u64,
}

/// What the core asks the driver to do this cycle.
#[derive(Debug, Clone, PartialEq)]
pub enum BaselineStep {
    /// Nothing to send.
    Idle,
    /// Send a stop, after the event when there is one.
    Stop {
        /// Event to publish first.
        event: Option<msg::EpisodeEvent>,
    },
    /// Send this command.
    Command {
        /// The command, within the limits.
        command: UnicycleCommand,
        /// The goal it pushes to.
        goal: [f64; 2],
    },
}

/// The core: the shared episode gate around any [`Controller`].
pub struct BaselineLoop<C: Controller> {
    cfg: BaselineConfig,
    controller: C,
    gate: EpisodeGate,
    stats: BaselineStats,
}

/// The gate's hooks into a [`Controller`].
struct Hooks<'a, C>(&'a mut C);

impl<C: Controller> GateClient for Hooks<'_, C> {
    fn restart(&mut self) {
        self.0.reset();
    }
    fn set_corridor(&mut self, corridor: Option<Arc<CorridorField>>) {
        self.0.set_corridor(corridor);
    }
}

impl<C: Controller> BaselineLoop<C> {
    /// A core around `controller`.
    pub fn new(cfg: BaselineConfig, controller: C) -> Self {
        BaselineLoop {
            cfg,
            controller,
            gate: EpisodeGate::new(cfg.rules, cfg.state_timeout, cfg.envelope),
            stats: BaselineStats::default(),
        }
    }

    /// The controller's method name.
    pub fn name(&self) -> &'static str {
        self.controller.name()
    }

    /// Counters so far.
    pub fn stats(&self) -> BaselineStats {
        BaselineStats {
            stale_stops: self.gate.stale_stops(),
            refused_inputs: self.gate.refused_inputs(),
            ..self.stats
        }
    }

    /// Counts a cycle that overran its period.
    pub fn missed_deadline(&mut self) {
        self.stats.missed_deadlines += 1;
    }

    /// One cycle on the latest inputs.
    pub fn step(&mut self, inputs: LoopInputs) -> BaselineStep {
        let (robot, object, goal) = match self.gate.admit(&inputs, &mut Hooks(&mut self.controller))
        {
            Gate::Idle => return BaselineStep::Idle,
            Gate::Stop(event) => return BaselineStep::Stop { event },
            Gate::Go {
                robot,
                object,
                goal,
            } => (robot, object, goal),
        };
        let command = self.controller.command(&robot, &object, goal);
        self.stats.commands += 1;
        if let Err(e) = self.cfg.envelope.check_command(&command, &self.cfg.limits) {
            self.stats.withheld_commands += 1;
            self.controller.reset();
            return BaselineStep::Stop {
                event: self.gate.refused("command", &e),
            };
        }
        self.gate.accepted();
        BaselineStep::Command { command, goal }
    }
}

/// The driver: the inputs on [`Latest`] slots, a tick at the control period, the core's steps,
/// the outputs on their publishers. Runs until `shutdown` resolves.
pub async fn run<C: Controller>(
    node: &Node,
    core: BaselineLoop<C>,
    shutdown: impl Future<Output = ()>,
) -> Result<BaselineStats, NodeError> {
    let mut core = core;
    let states = Latest::subscribe(
        node.session(),
        node.key(Stream::State),
        None,
        |r: Received<msg::PushState>| Some(r),
    )
    .await?;
    let goals = Latest::subscribe(
        node.session(),
        node.key(Stream::Goal),
        core.cfg.goal,
        |g: Received<msg::Goal>| Some([g.msg.x, g.msg.y]),
    )
    .await?;
    let corridors = Latest::subscribe(node.session(), node.key(Stream::Corridor), None, {
        let cache = CorridorCache::default();
        move |c: Received<msg::Corridor>| cache.update(c.msg)
    })
    .await?;
    let planner = push_node::AliveWatch::declare(node.session(), node.robot(), "planner").await?;
    let cmd_pub: TypedPublisher<msg::VelocityCommand> =
        TypedPublisher::declare(node.session(), node.key(Stream::CmdVel), Qos::Control).await?;
    let diag_pub: TypedPublisher<msg::ControllerDiagnostics> =
        TypedPublisher::declare(node.session(), node.key(Stream::MppiDiag), Qos::Bulk).await?;
    let event_pub: TypedPublisher<msg::EpisodeEvent> =
        TypedPublisher::declare(node.session(), node.key(Stream::Events), Qos::Reliable).await?;
    let (mut cmd_seq, mut diag_seq, mut ev_seq) = (
        Sequencer::default(),
        Sequencer::default(),
        Sequencer::default(),
    );
    let stop =
        |seq: &mut Sequencer| command_to_msg(&UnicycleCommand::STOP, seq.header(now_ns(), "robot"));
    let period = Duration::from_secs_f64(core.cfg.dt);
    let mut ticker = tokio::time::interval(period);
    ticker.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    tracing::info!(
        method = core.name(),
        "baseline controller in the controller's place"
    );
    tokio::pin!(shutdown);
    loop {
        tokio::select! {
            _ = &mut shutdown => {
                let _ = cmd_pub.put(&stop(&mut cmd_seq)).await;
                return Ok(core.stats());
            }
            _ = ticker.tick() => {}
        }
        let start = Instant::now();
        let inputs = LoopInputs {
            now_ns: now_ns(),
            state: states.get(),
            goal: goals.get(),
            corridor: corridors.versioned(),
            server_alive: false,
            planner_alive: planner.alive(),
        };
        match core.step(inputs) {
            BaselineStep::Idle => {}
            BaselineStep::Stop { event } => {
                if let Some(mut ev) = event {
                    ev.header = Some(ev_seq.header(now_ns(), "world"));
                    event_pub.put(&ev).await?;
                }
                cmd_pub.put(&stop(&mut cmd_seq)).await?;
            }
            BaselineStep::Command { command, goal } => {
                cmd_pub
                    .put(&command_to_msg(&command, cmd_seq.header(now_ns(), "robot")))
                    .await?;
                let elapsed = start.elapsed();
                if elapsed > period {
                    core.missed_deadline();
                }
                let header = diag_seq.header(now_ns(), "world");
                diag_pub
                    .put(&msg::ControllerDiagnostics {
                        header: Some(header.clone()),
                        controller: core.name().into(),
                        cycle_ms: elapsed.as_secs_f64() * 1e3,
                        missed_deadlines: core.stats().missed_deadlines,
                        command: Some(command_to_msg(&command, header.clone())),
                        rollout_source: "local".into(),
                        goal: Some(msg::Goal {
                            header: Some(header),
                            x: goal[0],
                            y: goal[1],
                            tolerance: core.cfg.rules.goal_tolerance,
                        }),
                        ..Default::default()
                    })
                    .await?;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::krivic::{Krivic, KrivicConfig};

    const S: u64 = 1_000_000_000;

    fn core() -> BaselineLoop<Krivic> {
        let cfg = BaselineConfig {
            rules: EpisodeRules::default(),
            goal: None,
            state_timeout: 0.25,
            dt: 0.1,
            limits: RobotLimits::default(),
            envelope: Envelope::default(),
        };
        BaselineLoop::new(cfg, Krivic::new(KrivicConfig::default(), cfg.limits))
    }

    fn state(x: f64, stamp_s: f64, received_ns: u64) -> Received<msg::PushState> {
        crate::service::tests::state(x, stamp_s, received_ns, 1)
    }

    fn inputs(
        now_ns: u64,
        s: Option<Received<msg::PushState>>,
        goal: Option<[f64; 2]>,
    ) -> LoopInputs {
        LoopInputs {
            now_ns,
            state: s,
            goal,
            corridor: (0, None),
            server_alive: false,
            planner_alive: false,
        }
    }

    #[test]
    fn one_command_per_new_state_stop_on_stale_and_the_episode_ends_at_the_goal() {
        let mut c = core();
        // No goal: quiet.
        assert_eq!(
            c.step(inputs(S, Some(state(0.0, 0.0, S)), None)),
            BaselineStep::Idle
        );
        let goal = Some([2.0, 0.0]);
        let BaselineStep::Command { command, .. } =
            c.step(inputs(S, Some(state(0.0, 0.0, S)), goal))
        else {
            panic!("expected a command");
        };
        assert!(command.v > 0.0 && command.v <= 0.5);
        // The same state again: nothing new.
        assert_eq!(
            c.step(inputs(S + S / 10, Some(state(0.0, 0.0, S)), goal)),
            BaselineStep::Idle
        );
        // Stale: stop.
        assert_eq!(
            c.step(inputs(2 * S, Some(state(0.0, 0.0, S)), goal)),
            BaselineStep::Stop { event: None }
        );
        assert_eq!(c.stats().stale_stops, 1);
        // At the goal: the end event, then quiet.
        let BaselineStep::Stop { event: Some(e) } =
            c.step(inputs(3 * S, Some(state(1.99, 1.0, 3 * S)), goal))
        else {
            panic!("expected the end event");
        };
        assert_eq!(e.kind, msg::EventKind::GoalReached as i32);
        assert_eq!(
            c.step(inputs(3 * S + 1, Some(state(1.99, 1.1, 3 * S + 1)), goal)),
            BaselineStep::Idle
        );
    }

    #[test]
    fn a_state_outside_the_envelope_stops_the_robot_once_with_an_event() {
        let mut c = core();
        let goal = Some([2.0, 0.0]);
        let mut bad = state(0.0, 0.0, S);
        if let Some(o) = bad.msg.object.as_mut() {
            o.x = f64::NAN;
        }
        let BaselineStep::Stop { event: Some(e) } = c.step(inputs(S, Some(bad.clone()), goal))
        else {
            panic!("expected a refusal");
        };
        assert_eq!(e.kind, msg::EventKind::Refused as i32);
        bad.received_ns += 1;
        // The same cause again: a stop without a second event.
        assert_eq!(
            c.step(inputs(S + 1, Some(bad), goal)),
            BaselineStep::Stop { event: None }
        );
        assert_eq!(c.stats().refused_inputs, 2);
    }

    #[test]
    fn with_the_planner_on_the_mesh_it_waits_for_the_corridor() {
        let mut c = core();
        let mut i = inputs(S, Some(state(0.0, 0.0, S)), Some([2.0, 0.0]));
        i.planner_alive = true;
        assert_eq!(c.step(i), BaselineStep::Stop { event: None });
    }
}
