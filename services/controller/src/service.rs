//! The MPPI controller as a Zenoh service, as a core without I/O ([`ControlLoop`]) and a thin
//! driver ([`run`]): at 10 Hz on the latest state, one rollout query per
//! cycle to the model server (or in-process when none is configured, and as the fallback when the
//! server does not answer within the cycle). The query carries the cycle's noise, not its K × T
//! controls, and asks for the rollouts scored on the server, which holds the cycle's scoring
//! context (weights, bodies, goal, corridor) by id: a few hundred bytes out, K costs back; the command at real-time priority and diagnostics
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
use crate::deadline::{DeadlineConfig, PhaseYield, SampleBudget};
use crate::episode::{EpisodeEnd, EpisodeRules};
use crate::gate::{EpisodeGate, Gate, GateClient};
use crate::MppiConfig;
use push_models::corridor::CorridorConfig;
use push_models::corridor::CorridorField;
use push_models::costs::RUNNING;
use push_models::envelope::{Envelope, EnvelopeError};
use push_models::inference::Predictor;
use push_models::kinematics::RobotLimits;
use push_models::rollout::{rollout, RolloutOutput};
use push_models::scoring::Scores;
use push_models::{ObjectState, RobotState, UnicycleCommand};
use push_node::convert::{
    command_to_msg, pose_to_msg, rollout_request_to_msg, sampling_to_msg, scores_from_reply,
    scoring_context_to_msg, trajectory_to_msg,
};
use push_node::{
    now_ns, query, send_query, Latest, Node, NodeError, Qos, Received, Sequencer, TypedPublisher,
};
use push_proto::keys::{self, Stream};
use push_proto::msg;
use std::future::Future;
use std::sync::Arc;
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
    /// The cycle's compute budget and how K adapts to it (anytime MPPI).
    pub deadline: DeadlineConfig,
    /// What states, goals and commands may be (outside it the robot is stopped).
    pub envelope: Envelope,
    /// The precision the model server is asked to run the network in (the in-process model's,
    /// so that a fallback cycle computes what the server would); `None`: the server's default.
    pub precision: Option<push_models::inference::Precision>,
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
    /// Times the deadline cut K.
    pub samples_cut: u64,
    /// Remote replies refused for their shape or values (then served in-process).
    pub bad_replies: u64,
    /// Cycles that stopped the robot for a state or goal outside the envelope.
    pub refused_inputs: u64,
    /// Commands withheld (non-finite or over the limits; the robot was stopped instead).
    pub withheld_commands: u64,
    /// Scoring contexts sent to the model server ahead of the cycles that use them (a changed
    /// corridor, between cycles).
    pub contexts_ahead: u64,
    /// Rollout queries that carried their scoring context (the server had not confirmed it yet:
    /// the first cycle in open space, or a context sent ahead and not yet acknowledged).
    pub contexts_in_queries: u64,
    /// Times a cycle was moved later because its query had queued behind other clients' on the
    /// model server ([`PhaseYield`]).
    pub phase_shifts: u64,
}

/// The diagnostics of a cycle as they go on the wire (`push/<robot>/mppi/diag`): the shown
/// trajectories (every K/8-th sample and the chosen one), the cost terms, the cycle's timing and
/// K. Public for the benchmark that measures what they cost.
pub fn diagnostics(
    report: &CycleReport,
    mppi: &Mppi,
    header: msg::Header,
    cycle_ms: f64,
    stats: &ServiceStats,
    source: RolloutSource,
) -> msg::ControllerDiagnostics {
    let (k, t) = (mppi.samples(), mppi.config().horizon);
    // The report's trajectories: every K/8-th sample, then the lowest-cost one.
    let (chosen, samples) = match report.trajectories.split_last() {
        Some((c, rest)) => (
            Some(trajectory_to_msg(c)),
            rest.iter().map(trajectory_to_msg).collect(),
        ),
        None => (None, Vec::new()),
    };
    let w = mppi.config().weights;
    msg::ControllerDiagnostics {
        header: Some(header.clone()),
        controller: "mppi".into(),
        chosen,
        samples,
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
        fallbacks: stats.fallbacks,
        phase_shifts: stats.phase_shifts,
        min_cost: report.min_cost,
        effective_samples: report.effective_samples,
        v_max: report.v_max,
        sample_count: k as u32,
        horizon: t as u32,
        command: Some(command_to_msg(&report.command, header)),
        // Set by the driver, which knows when the cycle started and on what state.
        state_age_ms: 0.0,
        cycle_start_ns: 0,
        // Set by the driver, which knows the cycle's goal.
        goal: None,
        rollout_source: match source {
            RolloutSource::Remote => "remote",
            RolloutSource::Local => "local",
        }
        .into(),
    }
}

/// What the planner's corridor message means to the controller: a field to push through, or
/// "no path" (stand still), for the goal it was planned for. `None` for a corridor that cannot be
/// used (logged) or an unknown status.
pub fn corridor_update(c: &msg::Corridor) -> Option<CorridorUpdate> {
    let goal = c.goal.as_ref().map(|g| [g.x, g.y]);
    let (field, blocked) = match msg::CorridorStatus::try_from(c.status) {
        Ok(msg::CorridorStatus::Ok) => {
            match push_node::convert::corridor_from_msg(c, CorridorConfig::default().cap) {
                Ok(f) => (Some(Arc::new(f)), false),
                Err(e) => {
                    push_node::warn_every_second!(error = %e, "corridor dropped");
                    return None;
                }
            }
        }
        Ok(msg::CorridorStatus::NoPath) => (None, true),
        _ => return None,
    };
    Some(CorridorUpdate {
        field,
        blocked,
        goal,
    })
}

/// [`corridor_update`] for a stream of corridor messages: the planner sends its corridor again
/// every second for late joiners, unchanged, and building its field costs a core about 5 ms
/// (the nearest path point of every cell of a 400 × 400 grid; comparing a message with the last
/// one, 0.1 ms). A message with the same content as the last one built (status, goal, message,
/// path and grids; the headers aside) gets the same field again.
#[derive(Debug, Default)]
pub struct CorridorCache {
    last: std::sync::Mutex<Option<(msg::Corridor, CorridorUpdate)>>,
}

impl CorridorCache {
    /// The update `c` means, reusing the last field where `c` has its content.
    pub fn update(&self, mut c: msg::Corridor) -> Option<CorridorUpdate> {
        c.header = None;
        if let Some(g) = c.goal.as_mut() {
            g.header = None;
        }
        if let Ok(last) = self.last.lock() {
            if let Some((_, u)) = last.as_ref().filter(|(m, _)| *m == c) {
                return Some(u.clone());
            }
        }
        let u = corridor_update(&c)?;
        if let Ok(mut last) = self.last.lock() {
            *last = Some((c, u.clone()));
        }
        Some(u)
    }
}

/// The latest corridor from the planner.
#[derive(Debug, Clone, Default)]
pub struct CorridorUpdate {
    /// The field (`None` with `blocked`).
    pub field: Option<Arc<CorridorField>>,
    /// The planner found no path.
    pub blocked: bool,
    /// The goal it was planned for.
    pub goal: Option<[f64; 2]>,
}

/// What one cycle of the core sees.
#[derive(Debug, Clone)]
pub struct LoopInputs {
    /// Now, Unix ns (the state's age is measured against it).
    pub now_ns: u64,
    /// The latest state.
    pub state: Option<Received<msg::PushState>>,
    /// The goal.
    pub goal: Option<[f64; 2]>,
    /// The latest corridor with its version (0: none yet).
    pub corridor: (u64, Option<CorridorUpdate>),
    /// A model server's liveliness token is on the mesh (without one the cycle does not wait
    /// for a reply that cannot come).
    pub server_alive: bool,
    /// This robot's planner is on the mesh: the robot pushes only once the planner's corridor
    /// for the goal has come (among obstacles, a push started in open-space mode before the first
    /// corridor drives where the corridor would not have gone).
    pub planner_alive: bool,
}

/// What the core asks the driver to do this cycle.
#[derive(Debug, Clone)]
pub enum CycleStep {
    /// Nothing to send.
    Idle,
    /// Stop the robot; publish the event first when there is one (the episode just ended; its
    /// header is the driver's).
    Stop {
        /// The episode's end.
        event: Option<msg::EpisodeEvent>,
    },
    /// The samples are drawn: roll them out (through the model server when `remote`) and hand
    /// the rollouts to [`ControlLoop::update`].
    Rollout(RolloutJob),
}

/// A cycle's rollout to do.
#[derive(Debug, Clone)]
pub struct RolloutJob {
    /// Robot at the cycle's start.
    pub robot: RobotState,
    /// Box at the cycle's start.
    pub object: ObjectState,
    /// The goal.
    pub goal: [f64; 2],
    /// Ask the model server (configured and not down).
    pub remote: bool,
}

/// The MPPI service's core, without I/O: states, goals and corridors in; stop commands, episode
/// events, rollout jobs, commands and diagnostics out. Unit-tested without a mesh; the driver
/// ([`run`]) only moves messages.
///
/// A cycle plans only on a state it has not planned on before, and sends nothing while it has no
/// goal or after the episode ended (one stop command on the way out).
pub struct ControlLoop {
    cfg: ServiceConfig,
    mppi: Mppi,
    /// The episode bookkeeping every controller service shares.
    gate: EpisodeGate,
    stats: ServiceStats,
    remote_down_until: u64,
    /// Remote cycles failed in a row (three leave the server alone for ten cycles).
    remote_failures: u32,
    /// Fingerprint of the corridor in use.
    corridor_fingerprint: Option<u64>,
    budget: SampleBudget,
    /// This cycle fell back to in-process rollouts (its time, mostly the wait for the late
    /// reply, says nothing about what K costs).
    fell_back: bool,
    /// The scoring context the model server scores against.
    scoring: ScoringSession,
    /// Moves the cycles out of other clients' way on the model server.
    phase: PhaseYield,
    /// How much later the next cycle should start (taken by the driver).
    phase_shift: Option<Duration>,
}

/// What the gate does to MPPI: a restart drops the warm start, a corridor switches the corridor
/// terms on (and its fingerprint names the scoring context).
struct MppiHooks<'a> {
    mppi: &'a mut Mppi,
    fingerprint: &'a mut Option<u64>,
}

impl GateClient for MppiHooks<'_> {
    fn restart(&mut self) {
        self.mppi.reset();
    }
    fn set_corridor(&mut self, corridor: Option<Arc<CorridorField>>) {
        *self.fingerprint = corridor.as_deref().map(CorridorField::fingerprint);
        self.mppi.set_corridor(corridor);
    }
}

/// What a scoring context is made of: the corridor's fingerprint and the goal's bits.
type ContextKey = (Option<u64>, [u64; 2]);

/// A scoring context made by this controller: what it was made of, its id, and whether the
/// server has confirmed holding it.
#[derive(Debug, Clone, Copy, PartialEq)]
struct KnownContext {
    key: ContextKey,
    id: u64,
    confirmed: bool,
}

/// Contexts a session remembers (the current one, one sent ahead, and a few before them).
const KNOWN_CONTEXTS: usize = 4;

/// The scoring contexts as the model server knows them: the current one (until the server has
/// confirmed holding it, every query carries it) and any sent ahead of the cycles that will use
/// them.
#[derive(Debug, Clone)]
struct ScoringSession {
    /// This controller's ids start here (distinct from other controllers on the same server).
    base: u64,
    /// Contexts made so far.
    generation: u64,
    /// The most recently used or made first (at most [`KNOWN_CONTEXTS`]).
    known: std::collections::VecDeque<KnownContext>,
    /// The current context's id (0: none yet).
    current: u64,
}

impl ScoringSession {
    fn new() -> Self {
        // Distinct per process and start: the pid and the clock, mixed.
        let seed = (std::process::id() as u64) << 32 ^ now_ns();
        ScoringSession {
            base: seed,
            generation: 0,
            known: std::collections::VecDeque::new(),
            current: 0,
        }
    }

    fn key(corridor: Option<u64>, goal: [f64; 2]) -> ContextKey {
        (corridor, [goal[0].to_bits(), goal[1].to_bits()])
    }

    /// The current context's id.
    fn id(&self) -> u64 {
        self.current
    }

    /// The server confirmed holding the current context.
    fn confirmed(&self) -> bool {
        self.known
            .iter()
            .any(|k| k.id == self.current && k.confirmed)
    }

    /// Moves the context at `i` to the front.
    fn bring_forward(&mut self, i: usize) {
        if let Some(k) = self.known.remove(i) {
            self.known.push_front(k);
        }
    }

    /// A new context of `key`, at the front (the oldest goes past [`KNOWN_CONTEXTS`]): its id.
    fn make(&mut self, key: ContextKey) -> u64 {
        self.generation += 1;
        let id = self.base.wrapping_add(self.generation);
        self.known.push_front(KnownContext {
            key,
            id,
            confirmed: false,
        });
        self.known.truncate(KNOWN_CONTEXTS);
        id
    }

    /// The cycle's context: a new one when the corridor or the goal changed (a corridor the
    /// planner sends again unchanged, as it does every second, is the same context; one sent
    /// ahead is used under the id it was sent with).
    fn track(&mut self, corridor: Option<u64>, goal: [f64; 2]) {
        let key = Self::key(corridor, goal);
        self.current = match self.known.iter().position(|k| k.key == key) {
            Some(i) => {
                self.bring_forward(i);
                self.known.front().map_or(0, |k| k.id)
            }
            None => self.make(key),
        };
    }

    /// A context to send ahead for `corridor` and `goal`: its new id, or `None` when it is known
    /// already (held, or on its way, or current).
    fn ahead(&mut self, corridor: Option<u64>, goal: [f64; 2]) -> Option<u64> {
        let key = Self::key(corridor, goal);
        if self.known.iter().any(|k| k.key == key) {
            return None;
        }
        Some(self.make(key))
    }

    /// The server holds context `id` (`true`), or does not (restarted, or evicted it).
    fn set_held(&mut self, id: u64, held: bool) {
        if let Some(k) = self.known.iter_mut().find(|k| k.id == id) {
            k.confirmed = held;
        }
    }
}

/// The rollout query of a cycle `mppi` has just sampled from `robot` and `object`: the start
/// state, the physics, the cycle's noise (the server draws the same samples, not sent) and the
/// scoring against the context `context.0`, which the query carries when `context.1` (the server
/// has not confirmed holding it yet).
#[allow(clippy::too_many_arguments)]
pub fn scored_rollout_request(
    mppi: &mut Mppi,
    robot: &RobotState,
    object: &ObjectState,
    goal: [f64; 2],
    substeps: usize,
    model: &str,
    header: msg::Header,
    context: (u64, bool),
) -> msg::RolloutRequest {
    let mut req = rollout_request_to_msg(
        header,
        model,
        robot,
        object,
        &mppi.spec(substeps),
        Vec::new(),
    );
    match sampling_to_msg(mppi.nominal(), mppi.noise(), &mppi.cycle_limits()) {
        Some(s) => req.sampling = Some(s),
        None => req.controls = mppi.draw().to_vec(),
    }
    req.scoring = Some(msg::ScoringRequest {
        context_id: context.0,
        context: context
            .1
            .then(|| scoring_context_to_msg(&mppi.scoring_context(goal))),
        trajectory_stride: mppi.shown_stride() as u32,
    });
    req
}

/// What to do with a cycle's command.
#[derive(Debug, Clone, PartialEq)]
pub enum CommandCheck {
    /// It is within the robot's limits: send it.
    Send,
    /// Stop the robot instead; publish the event first when there is one.
    Withhold(Option<msg::EpisodeEvent>),
}

/// Remote cycles that may fail in a row before the model server is left alone for ten cycles (each
/// late reply cuts K a step: after five, K is a third of what it was).
pub const MAX_REMOTE_FAILURES: u32 = 5;

/// Share of the control period a cycle waits for the model server's reply.
pub const REMOTE_WAIT_SHARE: f64 = 0.75;

/// Why a remote reply is not used.
#[derive(Debug, Clone, PartialEq)]
pub enum ReplyProblem {
    /// The server does not hold this cycle's scoring context (restarted, or evicted it): sent
    /// again with the next query; the server is not left alone for it.
    ContextUnknown,
    /// No reply within the wait (late, or the server is gone).
    Late(String),
    /// The reply is of the wrong shape or carries non-finite values.
    Bad(String),
}

impl std::fmt::Display for ReplyProblem {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            ReplyProblem::ContextUnknown => {
                write!(f, "the server does not hold the scoring context")
            }
            ReplyProblem::Late(e) => write!(f, "no answer: {e}"),
            ReplyProblem::Bad(e) => write!(f, "{e}"),
        }
    }
}

impl ControlLoop {
    /// A core at rest.
    pub fn new(cfg: &ServiceConfig) -> Self {
        ControlLoop {
            cfg: cfg.clone(),
            mppi: Mppi::new(cfg.mppi, cfg.limits, cfg.geometry),
            gate: EpisodeGate::new(cfg.rules, cfg.state_timeout, cfg.envelope),
            stats: ServiceStats::default(),
            remote_down_until: 0,
            remote_failures: 0,
            corridor_fingerprint: None,
            budget: SampleBudget::new(cfg.deadline, cfg.mppi.samples),
            fell_back: false,
            scoring: ScoringSession::new(),
            phase: PhaseYield::new(cfg.deadline.yield_phase),
            phase_shift: None,
        }
    }

    /// Checks this cycle's command against the robot's limits before it goes out: `Ok` to send
    /// it, or the robot is to be stopped instead (with the event to publish first, once per
    /// cause). A withheld command also restarts the warm start, so that what made it does not
    /// carry into the next cycles.
    pub fn check_command(&mut self, report: &CycleReport) -> CommandCheck {
        match self
            .cfg
            .envelope
            .check_command(&report.command, &self.cfg.limits)
        {
            Ok(()) => {
                self.gate.accepted();
                CommandCheck::Send
            }
            Err(e) => {
                self.stats.withheld_commands += 1;
                self.mppi.reset();
                CommandCheck::Withhold(self.gate.refused("command", &e))
            }
        }
    }

    /// The compute budget of a cycle (the deadline K adapts to).
    pub fn budget(&self) -> Duration {
        self.period().mul_f64(self.cfg.deadline.budget_share)
    }

    /// How much later than its period the next cycle should start, once: this cycle's query
    /// queued behind other clients' on the model server ([`PhaseYield`]).
    pub fn take_phase_shift(&mut self) -> Option<Duration> {
        self.phase_shift.take()
    }

    /// The control period.
    pub fn period(&self) -> Duration {
        Duration::from_secs_f64(self.cfg.mppi.dt)
    }

    /// Counters so far.
    pub fn stats(&self) -> ServiceStats {
        ServiceStats {
            samples_cut: self.budget.shrinks(),
            phase_shifts: self.phase.shifts(),
            stale_stops: self.gate.stale_stops(),
            refused_inputs: self.gate.refused_inputs(),
            ..self.stats
        }
    }

    /// The controller.
    pub fn mppi(&self) -> &Mppi {
        &self.mppi
    }

    /// Starts a cycle: decides from the inputs whether to stay quiet, stop, or plan (then the
    /// samples are drawn).
    pub fn begin(&mut self, inputs: LoopInputs) -> CycleStep {
        self.stats.cycles += 1;
        self.fell_back = false;
        let mut hooks = MppiHooks {
            mppi: &mut self.mppi,
            fingerprint: &mut self.corridor_fingerprint,
        };
        let (robot, object, goal) = match self.gate.admit(&inputs, &mut hooks) {
            Gate::Idle => return CycleStep::Idle,
            Gate::Stop(event) => return CycleStep::Stop { event },
            Gate::Go {
                robot,
                object,
                goal,
            } => (robot, object, goal),
        };
        self.scoring.track(self.corridor_fingerprint, goal);
        self.mppi.set_samples(self.budget.samples());
        let remote = self.cfg.remote_model.is_some()
            && inputs.server_alive
            && self.stats.cycles >= self.remote_down_until;
        // A remote cycle's query needs only the noise and limits: the samples are drawn while
        // the server computes ([`draw`](Self::draw)), off the cycle's critical path.
        self.mppi.plan_sample(&robot, &object, goal);
        if !remote {
            self.mppi.draw();
        }
        CycleStep::Rollout(RolloutJob {
            robot,
            object,
            goal,
            remote,
        })
    }

    /// Draws this cycle's samples (a remote cycle's after its query is sent; nothing when they
    /// are drawn already).
    pub fn draw(&mut self) {
        self.mppi.draw();
    }

    /// Draws the next cycle's noise ahead, for the K the deadline allows it
    /// ([`Mppi::draw_ahead`]): for the idle time after a cycle's command is out, so that the next
    /// cycle (and, remote, the controller's side of it while the server computes) only adds and
    /// clamps.
    pub fn draw_ahead(&mut self) {
        self.mppi.set_samples(self.budget.samples());
        self.mppi.draw_ahead();
    }

    /// The rollout query of this cycle: the start state, the physics, the cycle's noise (the
    /// server draws the same samples) and the scoring (the context itself until the server has
    /// confirmed it).
    pub fn rollout_request(
        &mut self,
        job: &RolloutJob,
        model: &str,
        header: msg::Header,
    ) -> msg::RolloutRequest {
        let carry = !self.scoring.confirmed();
        if carry {
            self.stats.contexts_in_queries += 1;
        }
        let mut req = scored_rollout_request(
            &mut self.mppi,
            &job.robot,
            &job.object,
            job.goal,
            self.cfg.substeps,
            model,
            header,
            (self.scoring.id(), carry),
        );
        if let Some(p) = self.cfg.precision {
            req.precision = push_node::convert::precision_to_msg(p).into();
        }
        req
    }

    /// A scoring context to send to the model server ahead of the cycles that will use it
    /// (`push/model/<name>/context`), so that a changed corridor's 1.4 MB go and its field is
    /// built on the server between cycles instead of inside the next one: when `update`, a
    /// corridor just received, is a field for `goal` that makes a context this controller has
    /// not made yet, its id and message. The cycles refer to it by id alone once
    /// [`context_held`](Self::context_held) says the server holds it (until then a query carries
    /// it, as without). `None` without a model server, a goal, or a field planned for this goal.
    pub fn context_ahead(
        &mut self,
        goal: Option<[f64; 2]>,
        update: &CorridorUpdate,
    ) -> Option<(u64, msg::ScoringContext)> {
        self.cfg.remote_model.as_ref()?;
        let goal = goal?;
        let field = update
            .field
            .clone()
            .filter(|_| crate::gate::planned_for(update.goal, goal))?;
        let id = self.scoring.ahead(Some(field.fingerprint()), goal)?;
        self.stats.contexts_ahead += 1;
        let context = self.mppi.scoring_context_with(goal, Some(field));
        Some((id, scoring_context_to_msg(&context)))
    }

    /// The model server acknowledged holding context `id` (sent ahead).
    pub fn context_held(&mut self, id: u64) {
        self.scoring.set_held(id, true);
    }

    /// The model server did not answer in time (or answered what cannot be used) and `remaining`
    /// is left of the cycle: in-process rollouts for this cycle, of as many of the drawn samples
    /// as fit the time left. A late reply also cuts K for the next cycles (anytime MPPI for the
    /// server's time). The [`MAX_REMOTE_FAILURES`]th failure in a row (a server that did not
    /// answer or answered garbage, not one that only asked for the scoring context again) leaves
    /// the server alone for the next ten cycles: a late reply costs its own cycle only. (A server
    /// that is gone is not asked at all: its liveliness token is gone.)
    pub fn remote_failed(&mut self, remaining: Duration, problem: &ReplyProblem) {
        self.stats.fallbacks += 1;
        self.fell_back = true;
        if let ReplyProblem::Late(_) = problem {
            self.budget.late(self.mppi.samples());
        }
        if *problem != ReplyProblem::ContextUnknown {
            self.remote_failures += 1;
            if self.remote_failures >= MAX_REMOTE_FAILURES {
                self.remote_failures = 0;
                self.remote_down_until = self.stats.cycles + 10;
            }
        }
        let k = self
            .budget
            .fallback_samples(self.mppi.samples(), remaining.as_secs_f64() * 1e3);
        self.mppi.truncate_cycle(k);
    }

    /// Checks a scored remote reply against this cycle: one finite cost per sample drawn, every
    /// term's statistics, trajectories of this horizon (a reply of another shape would index out
    /// of bounds, a non-finite one would reach the command). A reply that says the server lacks
    /// the scoring context makes the next query carry it.
    pub fn check_reply(&mut self, reply: msg::RolloutReply) -> Result<Scores, ReplyProblem> {
        if reply.context_unknown {
            let id = self.scoring.id();
            self.scoring.set_held(id, false);
            return Err(ReplyProblem::ContextUnknown);
        }
        let k = self.mppi.samples();
        let bad = |e: String| ReplyProblem::Bad(e);
        let problem = if reply.costs.len() != k {
            Some(format!("{} costs, expected {k}", reply.costs.len()))
        } else if let Some(i) = reply.costs.iter().position(|c| !c.is_finite()) {
            Some(format!("costs[{i}] is not finite"))
        } else if reply.best_sample as usize >= k {
            Some(format!("best sample {} of {k}", reply.best_sample))
        } else if reply.terms.len() != RUNNING + 1 {
            Some(format!(
                "{} cost terms, expected {}",
                reply.terms.len(),
                RUNNING + 1
            ))
        } else {
            None
        };
        let (behind_ms, compute_ms) = (reply.queued_behind_ms, reply.compute_ms);
        let checked = match problem {
            Some(e) => Err(bad(e)),
            None => scores_from_reply(reply, self.cfg.mppi.horizon).map_err(|e| bad(e.to_string())),
        };
        match checked {
            Ok(scores) => {
                let id = self.scoring.id();
                self.scoring.set_held(id, true);
                self.remote_failures = 0;
                self.phase_shift = self.phase.after_reply(behind_ms, compute_ms, self.period());
                Ok(scores)
            }
            Err(e) => {
                self.stats.bad_replies += 1;
                Err(e)
            }
        }
    }

    /// This cycle's rollouts in-process (timed: the fallback's estimate of what fits).
    pub fn rollout_in_process(&mut self, predictor: &Predictor, job: &RolloutJob) -> RolloutOutput {
        let spec = self.mppi.spec(self.cfg.substeps);
        let start = Instant::now();
        let out = rollout(
            predictor,
            &job.robot,
            &job.object,
            self.mppi.sampled(),
            &spec,
        );
        self.budget
            .observe_local(spec.samples, start.elapsed().as_secs_f64() * 1e3);
        out
    }

    /// Scores the rollouts and updates the sequence: the report holds the command to send now.
    pub fn update(&mut self, job: &RolloutJob, out: &RolloutOutput) -> CycleReport {
        self.mppi.update(&job.object, out, job.goal)
    }

    /// Updates the sequence from scores the model server computed.
    pub fn apply(&mut self, scores: Scores) -> CycleReport {
        self.mppi.apply(scores)
    }

    /// Ends the cycle after its command went out `elapsed` after the cycle started: counts a
    /// missed deadline and returns the diagnostics.
    pub fn finish(
        &mut self,
        report: &CycleReport,
        source: RolloutSource,
        elapsed: Duration,
        header: msg::Header,
    ) -> msg::ControllerDiagnostics {
        let cycle_ms = elapsed.as_secs_f64() * 1e3;
        if elapsed > self.period() {
            self.stats.missed_deadlines += 1;
        }
        if !self.fell_back {
            self.budget.observe(
                self.mppi.samples(),
                cycle_ms,
                self.budget().as_secs_f64() * 1e3,
            );
        }
        let stats = self.stats();
        diagnostics(report, &self.mppi, header, cycle_ms, &stats, source)
    }
}

/// Age of a state stamped `stamp_ns` at `now_ns`, ms; 0 when the stamp is not on this machine's
/// clock (ahead of it, or more than a minute behind: the lockstep simulator's time from 0).
pub fn state_age_ms(now_ns: u64, stamp_ns: u64) -> f64 {
    match now_ns.checked_sub(stamp_ns) {
        Some(age) if stamp_ns > 0 && age < 60_000_000_000 => age as f64 * 1e-6,
        _ => 0.0,
    }
}

/// The event that stops the robot for `what` (an input, a command) outside the envelope: once
/// per cause until a good cycle clears `last`, with a rate-limited warning.
pub(crate) fn refusal_event(
    last: &mut Option<String>,
    episode: u64,
    what: &str,
    e: &EnvelopeError,
) -> Option<msg::EpisodeEvent> {
    let reason = format!("{what}: {e}");
    if last.as_deref() == Some(reason.as_str()) {
        return None;
    }
    push_node::warn_every_second!(%reason, "robot stopped");
    *last = Some(reason.clone());
    Some(msg::EpisodeEvent {
        header: None,
        kind: msg::EventKind::Refused as i32,
        episode,
        reason: format!("{what}_refused"),
        detail: reason,
        robot: None,
        object: None,
    })
}

/// The event that ends an episode (goal reached, stalled, timeout).
pub(crate) fn episode_event(
    end: EpisodeEnd,
    episode: u64,
    distance: f64,
    goal: [f64; 2],
    robot: &RobotState,
    object: &ObjectState,
) -> msg::EpisodeEvent {
    let kind = if end == EpisodeEnd::Timeout {
        msg::EventKind::Timeout
    } else {
        msg::EventKind::GoalReached
    };
    msg::EpisodeEvent {
        header: None,
        kind: kind as i32,
        episode,
        reason: end.as_str().to_string(),
        detail: format!(
            "object {distance:.3} m from the goal ({:.2}, {:.2})",
            goal[0], goal[1]
        ),
        robot: Some(pose_to_msg(&robot.pose)),
        object: Some(pose_to_msg(&object.pose)),
    }
}

/// The driver: the inputs on [`Latest`] slots, a 10 Hz tick, the core's steps, the outputs on
/// their publishers. Runs until `shutdown` resolves. `predictor` is the in-process model (required
/// when `remote_model` is `None`; the fallback otherwise).
pub async fn run(
    node: &Node,
    cfg: ServiceConfig,
    predictor: Option<Predictor>,
    shutdown: impl Future<Output = ()>,
) -> Result<ServiceStats, NodeError> {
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
        cfg.goal,
        |g: Received<msg::Goal>| Some([g.msg.x, g.msg.y]),
    )
    .await?;
    // Each corridor also reaches the loop at once, between cycles: a new one's scoring context
    // goes to the model server ahead of the cycles that will use it.
    let (corridor_tx, mut corridor_rx) = tokio::sync::watch::channel(None::<CorridorUpdate>);
    let corridors = Latest::subscribe(node.session(), node.key(Stream::Corridor), None, {
        let cache = CorridorCache::default();
        move |c: Received<msg::Corridor>| {
            let update = cache.update(c.msg);
            if let Some(u) = &update {
                corridor_tx.send_replace(Some(u.clone()));
            }
            update
        }
    })
    .await?;
    // The ids of the contexts the server acknowledged holding.
    let (held_tx, mut held_rx) = tokio::sync::mpsc::unbounded_channel::<u64>();
    // Any model server on the mesh (one may serve several robots' controllers).
    let server = push_node::AliveWatch::declare(node.session(), "*", "model-server").await?;
    let planner = push_node::AliveWatch::declare(node.session(), node.robot(), "planner").await?;
    let cmd_pub: TypedPublisher<msg::VelocityCommand> =
        TypedPublisher::declare(node.session(), node.key(Stream::CmdVel), Qos::Control).await?;
    let diag_pub: TypedPublisher<msg::ControllerDiagnostics> =
        TypedPublisher::declare(node.session(), node.key(Stream::MppiDiag), Qos::Bulk).await?;
    let event_pub: TypedPublisher<msg::EpisodeEvent> =
        TypedPublisher::declare(node.session(), node.key(Stream::Events), Qos::Reliable).await?;
    let mut core = ControlLoop::new(&cfg);
    // The fallback's first rollout would otherwise touch its buffers inside a late cycle.
    if let Some(p) = &predictor {
        let spec = core.mppi().spec(cfg.substeps);
        tokio::task::block_in_place(|| push_models::rollout::warm_up(p, &spec));
    }
    let client = node.session().zid().to_string();
    let (mut cmd_seq, mut diag_seq, mut ev_seq) = (
        Sequencer::default(),
        Sequencer::default(),
        Sequencer::default(),
    );
    let stop =
        |seq: &mut Sequencer| command_to_msg(&UnicycleCommand::STOP, seq.header(now_ns(), "robot"));
    let period = core.period();
    let mut ticker = tokio::time::interval(period);
    ticker.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    tokio::pin!(shutdown);
    loop {
        tokio::select! {
            _ = &mut shutdown => {
                let _ = cmd_pub.put(&stop(&mut cmd_seq)).await;
                return Ok(core.stats());
            }
            _ = ticker.tick() => {}
            Ok(()) = corridor_rx.changed() => {
                let update = corridor_rx.borrow_and_update().clone();
                if let (Some(model), Some(update), true) = (&cfg.remote_model, update, server.alive()) {
                    if let Some((id, context)) = core.context_ahead(goals.get(), &update) {
                        let upload = msg::ContextUpload {
                            header: Some(msg::Header {
                                stamp_ns: now_ns(),
                                seq: 0,
                                frame_id: "world".into(),
                            }),
                            context_id: id,
                            context: Some(context),
                            client: client.clone(),
                        };
                        tokio::spawn(send_context_ahead(
                            node.session().clone(),
                            keys::model_context(model),
                            upload,
                            held_tx.clone(),
                        ));
                    }
                }
                continue;
            }
        }
        while let Ok(id) = held_rx.try_recv() {
            core.context_held(id);
        }
        let start = Instant::now();
        let ticked = tokio::time::Instant::now();
        let cycle_start_ns = now_ns();
        let state = states.get();
        let state_age_ms = state
            .as_ref()
            .and_then(|s| s.msg.header.as_ref())
            .map_or(0.0, |h| state_age_ms(cycle_start_ns, h.stamp_ns));
        let inputs = LoopInputs {
            now_ns: cycle_start_ns,
            state,
            goal: goals.get(),
            corridor: corridors.versioned(),
            server_alive: server.alive(),
            planner_alive: planner.alive(),
        };
        let job = match core.begin(inputs) {
            CycleStep::Idle => continue,
            CycleStep::Stop { event } => {
                if let Some(mut ev) = event {
                    ev.header = Some(ev_seq.header(now_ns(), "world"));
                    event_pub.put(&ev).await?;
                }
                cmd_pub.put(&stop(&mut cmd_seq)).await?;
                continue;
            }
            CycleStep::Rollout(job) => job,
        };
        // The remote reply (rollouts and scores) is waited for up to REMOTE_WAIT_SHARE of the
        // period, at least 95 % of the compute budget: waiting costs this process no CPU, a
        // reply slowed by a busy moment on the server is still used (and the cycle's time
        // shrinks K for the next ones), and a later one leaves the fallback the rest of the
        // period for the K that fits it.
        let wait = period
            .mul_f64(REMOTE_WAIT_SHARE)
            .max(core.budget().mul_f64(0.95));
        let budget = wait.saturating_sub(start.elapsed());
        let mut remote = None;
        if let (Some(model), true) = (&cfg.remote_model, job.remote) {
            let header = msg::Header {
                stamp_ns: now_ns(),
                seq: 0,
                frame_id: "world".into(),
            };
            let mut req = core.rollout_request(&job, model, header);
            // The server admits queries per client and drops one still queued when this cycle
            // has stopped waiting for it.
            req.client = client.clone();
            req.budget_ms = budget.as_secs_f64() * 1e3;
            let pending = send_query::<_, msg::RolloutReply>(
                node.session(),
                &keys::model_rollout(model),
                &req,
                budget,
            )
            .await;
            // The server draws the same samples and rolls them out; this cycle's update needs
            // them here too, and drawing them now costs the cycle nothing.
            tokio::task::block_in_place(|| core.draw());
            let reply = match pending {
                Ok(pending) => pending.reply().await,
                Err(e) => Err(e),
            };
            let checked = match reply {
                Ok(reply) => core.check_reply(reply),
                Err(e) => Err(ReplyProblem::Late(e.to_string())),
            };
            match checked {
                Ok(scores) => remote = Some(scores),
                Err(e) => {
                    push_node::warn_every_second!(error = %e, "model server: in-process rollouts for this cycle");
                    core.remote_failed(period.mul_f64(0.9).saturating_sub(start.elapsed()), &e);
                }
            }
        }
        let (report, source) = match (remote, &predictor) {
            (Some(scores), _) => (core.apply(scores), RolloutSource::Remote),
            (None, Some(e)) => {
                let out = tokio::task::block_in_place(|| core.rollout_in_process(e, &job));
                (core.update(&job, &out), RolloutSource::Local)
            }
            (None, None) => {
                // No model at all this cycle: stop safely and try again next cycle.
                cmd_pub.put(&stop(&mut cmd_seq)).await?;
                continue;
            }
        };
        if let CommandCheck::Withhold(event) = core.check_command(&report) {
            if let Some(mut ev) = event {
                ev.header = Some(ev_seq.header(now_ns(), "world"));
                event_pub.put(&ev).await?;
            }
            cmd_pub.put(&stop(&mut cmd_seq)).await?;
            continue;
        }
        cmd_pub
            .put(&command_to_msg(
                &report.command,
                cmd_seq.header(now_ns(), "robot"),
            ))
            .await?;
        let mut diagnostics = core.finish(
            &report,
            source,
            start.elapsed(),
            diag_seq.header(now_ns(), "world"),
        );
        diagnostics.state_age_ms = state_age_ms;
        diagnostics.cycle_start_ns = cycle_start_ns;
        diagnostics.goal = Some(msg::Goal {
            header: diagnostics.header.clone(),
            x: job.goal[0],
            y: job.goal[1],
            tolerance: core.cfg.rules.goal_tolerance,
        });
        diag_pub.put(&diagnostics).await?;
        // Queued behind another client on the model server: the next cycles start that much
        // later, out of its way.
        if let Some(shift) = core.take_phase_shift() {
            tracing::debug!(shift_ms = shift.as_secs_f64() * 1e3, "cycle moved later");
            ticker.reset_at(ticked + period + shift);
        }
        // The command is out: the rest of the period is idle, and the next cycle's noise is
        // drawn now rather than on its way to the command.
        tokio::task::block_in_place(|| core.draw_ahead());
    }
}

/// How long a context sent ahead waits for the server's acknowledgement (until it comes, the
/// cycles carry the context in their queries, as they would without).
const CONTEXT_AHEAD_WAIT: Duration = Duration::from_secs(2);

/// Sends `upload` to the model server and, once the server says it holds it, its id to `held`.
/// A server that refuses it or does not answer (an older one without the queryable) changes
/// nothing: the cycles carry the context in their queries.
async fn send_context_ahead(
    session: push_node::zenoh::Session,
    key: String,
    upload: msg::ContextUpload,
    held: tokio::sync::mpsc::UnboundedSender<u64>,
) {
    let id = upload.context_id;
    match query::<_, msg::ContextAck>(&session, &key, &upload, CONTEXT_AHEAD_WAIT).await {
        Ok(ack) if ack.error.is_empty() && ack.context_id == id => {
            let _ = held.send(id);
        }
        Ok(ack) => {
            push_node::warn_every_second!(error = %ack.error, "model server refused a scoring context sent ahead")
        }
        Err(e) => tracing::debug!(error = %e, "scoring context sent ahead: no acknowledgement"),
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use push_models::Pose2;
    use push_node::convert::{object_to_msg, robot_to_msg};

    fn config(remote: bool) -> ServiceConfig {
        ServiceConfig {
            mppi: MppiConfig {
                samples: 16,
                horizon: 5,
                ..MppiConfig::default()
            },
            rules: EpisodeRules::default(),
            remote_model: remote.then(|| "sim-box".to_string()),
            goal: None,
            state_timeout: 0.25,
            substeps: 12,
            limits: RobotLimits::default(),
            geometry: push_models::world::PushGeometry::default(),
            deadline: DeadlineConfig::default(),
            envelope: Envelope::default(),
            precision: None,
        }
    }

    /// The box at (x, 0) with the robot behind it, received at `received_ns`.
    pub(crate) fn state(
        x: f64,
        stamp_s: f64,
        received_ns: u64,
        episode: u64,
    ) -> Received<msg::PushState> {
        let header = msg::Header {
            stamp_ns: (stamp_s * 1e9) as u64,
            seq: 0,
            frame_id: "world".into(),
        };
        let robot = RobotState::at_rest(Pose2::new(x - 0.655, 0.0, 0.0));
        let object = ObjectState {
            pose: Pose2::new(x, 0.0, 0.0),
            ..ObjectState::default()
        };
        Received {
            key: "push/husky0/state".into(),
            msg: msg::PushState {
                header: Some(header.clone()),
                robot: Some(robot_to_msg(&robot, header.clone())),
                object: Some(object_to_msg(&object, header)),
                contact: None,
                episode,
            },
            received_ns,
            source: None,
        }
    }

    fn inputs(
        now_ns: u64,
        state: Option<Received<msg::PushState>>,
        goal: Option<[f64; 2]>,
    ) -> LoopInputs {
        LoopInputs {
            now_ns,
            state,
            goal,
            corridor: (0, None),
            server_alive: true,
            planner_alive: false,
        }
    }

    const S: u64 = 1_000_000_000;

    #[test]
    fn quiet_without_a_goal_stops_on_stale_state_and_plans_each_state_once() {
        let mut core = ControlLoop::new(&config(false));
        let s = state(0.0, 0.0, 10 * S, 0);
        assert!(matches!(
            core.begin(inputs(10 * S, Some(s.clone()), None)),
            CycleStep::Idle
        ));
        // 0.3 s old: stale, stop and count it.
        assert!(matches!(
            core.begin(inputs(
                10 * S + 300_000_000,
                Some(s.clone()),
                Some([3.0, 0.0])
            )),
            CycleStep::Stop { event: None }
        ));
        assert_eq!(core.stats().stale_stops, 1);
        // No state at all: stop, not counted as stale.
        assert!(matches!(
            core.begin(inputs(10 * S, None, Some([3.0, 0.0]))),
            CycleStep::Stop { event: None }
        ));
        assert_eq!(core.stats().stale_stops, 1);
        let fresh = state(0.0, 0.0, 20 * S, 0);
        match core.begin(inputs(20 * S, Some(fresh.clone()), Some([3.0, 0.0]))) {
            CycleStep::Rollout(job) => {
                assert_eq!(job.goal, [3.0, 0.0]);
                assert!(!job.remote, "no model server configured");
                assert_eq!(core.mppi().sampled().len(), 16 * 5 * 2);
            }
            other => panic!("expected a rollout, got {other:?}"),
        }
        // The same state again: nothing new to plan on.
        assert!(matches!(
            core.begin(inputs(20 * S, Some(fresh), Some([3.0, 0.0]))),
            CycleStep::Idle
        ));
        assert_eq!(core.stats().cycles, 5);
    }

    #[test]
    fn the_episode_ends_once_with_an_event_at_the_goal() {
        let mut core = ControlLoop::new(&config(false));
        match core.begin(inputs(S, Some(state(2.99, 1.0, S, 3)), Some([3.0, 0.0]))) {
            CycleStep::Stop { event: Some(ev) } => {
                assert_eq!(ev.kind, msg::EventKind::GoalReached as i32);
                assert_eq!(ev.episode, 3);
                assert!(ev.header.is_none(), "the driver stamps it");
            }
            other => panic!("expected the end of the episode, got {other:?}"),
        }
        // After the end: quiet, until a new episode starts.
        assert!(matches!(
            core.begin(inputs(
                2 * S,
                Some(state(2.99, 1.1, 2 * S, 3)),
                Some([3.0, 0.0])
            )),
            CycleStep::Idle
        ));
        assert!(matches!(
            core.begin(inputs(
                3 * S,
                Some(state(0.0, 0.0, 3 * S, 4)),
                Some([3.0, 0.0])
            )),
            CycleStep::Rollout(_)
        ));
    }

    #[test]
    fn a_no_path_corridor_stops_the_robot_only_for_its_own_goal() {
        let no_path = |goal: [f64; 2]| msg::Corridor {
            goal: Some(msg::Goal {
                header: None,
                x: goal[0],
                y: goal[1],
                tolerance: 0.0,
            }),
            status: msg::CorridorStatus::NoPath as i32,
            ..msg::Corridor::default()
        };
        let update = corridor_update(&no_path([3.0, 0.0]));
        assert!(update
            .as_ref()
            .is_some_and(|u| u.blocked && u.field.is_none()));
        let mut core = ControlLoop::new(&config(false));
        let mut i = inputs(S, Some(state(0.0, 0.0, S, 0)), Some([3.0, 0.0]));
        i.corridor = (1, update);
        assert!(matches!(core.begin(i), CycleStep::Stop { event: None }));
        // The same blocked corridor, but the goal moved: it no longer counts.
        let mut i = inputs(2 * S, Some(state(0.0, 0.1, 2 * S, 0)), Some([4.0, 0.0]));
        i.corridor = (1, corridor_update(&no_path([3.0, 0.0])));
        assert!(matches!(core.begin(i), CycleStep::Rollout(_)));
    }

    /// A straight corridor of `radius` from (0, 0) to (4, 0) on a 6 × 4 m grid, M capped at `cap`.
    fn straight_field(radius: f64, cap: f64) -> CorridorField {
        let g = push_models::grid::GridGeometry {
            resolution: 0.05,
            width: 120,
            height: 80,
            origin: [-1.0, -2.0],
        };
        let mut points = push_models::corridor::resample_path(&[[0.0, 0.0], [4.0, 0.0]], 0.1);
        points.iter_mut().for_each(|p| p.radius = radius);
        CorridorField::new(g, points, cap)
    }

    #[test]
    fn with_a_planner_on_the_mesh_the_robot_waits_for_the_corridor_to_its_goal() {
        let field = straight_field(1.0, 1.0);
        let planned_for = |goal: [f64; 2]| {
            corridor_update(&push_node::convert::corridor_to_msg(
                &field,
                msg::Header::default(),
                goal,
            ))
        };
        assert!(planned_for([3.0, 0.0]).is_some_and(|u| u.field.is_some()));
        let mut core = ControlLoop::new(&config(false));
        let cycle = |core: &mut ControlLoop, n: u64, corridor, planner_alive| {
            let mut i = inputs(
                n * S,
                Some(state(0.0, 0.01 * n as f64, n * S, 0)),
                Some([3.0, 0.0]),
            );
            i.corridor = corridor;
            i.planner_alive = planner_alive;
            core.begin(i)
        };
        // The planner is alive but has not answered: stand still.
        assert!(matches!(
            cycle(&mut core, 1, (0, None), true),
            CycleStep::Stop { event: None }
        ));
        // Its corridor is for another goal: still waiting.
        assert!(matches!(
            cycle(&mut core, 2, (1, planned_for([5.0, 1.0])), true),
            CycleStep::Stop { event: None }
        ));
        // The corridor to this goal: push.
        assert!(matches!(
            cycle(&mut core, 3, (2, planned_for([3.0, 0.0])), true),
            CycleStep::Rollout(_)
        ));
        // Without a planner (open space) nothing is waited for.
        let mut open = ControlLoop::new(&config(false));
        assert!(matches!(
            cycle(&mut open, 4, (0, None), false),
            CycleStep::Rollout(_)
        ));
    }

    #[test]
    fn a_corridor_sent_again_unchanged_keeps_its_field_and_a_changed_one_gets_a_new_one() {
        let field = |radius: f64| straight_field(radius, 2.0);
        let header = |stamp: u64| msg::Header {
            stamp_ns: stamp,
            ..Default::default()
        };
        let to_msg = |f: &CorridorField, stamp: u64, goal: [f64; 2]| {
            push_node::convert::corridor_to_msg(f, header(stamp), goal)
        };
        let built = |u: Option<CorridorUpdate>| u.and_then(|u| u.field).expect("a field");
        let cache = CorridorCache::default();
        let (one, two) = (field(1.0), field(0.8));
        let first = built(cache.update(to_msg(&one, 1, [3.0, 0.0])));
        assert_eq!(first.fingerprint(), one.fingerprint());
        // Sent again a second later: the same field, not built again.
        let again = built(cache.update(to_msg(&one, 2, [3.0, 0.0])));
        assert!(Arc::ptr_eq(&first, &again));
        // Another corridor, or the same one for another goal: built anew.
        let other = built(cache.update(to_msg(&two, 3, [3.0, 0.0])));
        assert!(!Arc::ptr_eq(&first, &other));
        assert_eq!(other.fingerprint(), two.fingerprint());
        let moved = cache
            .update(to_msg(&two, 4, [3.5, 0.0]))
            .expect("an update");
        assert_eq!(moved.goal, Some([3.5, 0.0]));
        assert!(!Arc::ptr_eq(&other, moved.field.as_ref().expect("a field")));
        // A corridor that cannot be used changes nothing and is not kept.
        let mut bad = to_msg(&one, 5, [3.0, 0.0]);
        bad.path.clear();
        assert!(cache.update(bad).is_none());
        let kept = cache
            .update(to_msg(&two, 6, [3.5, 0.0]))
            .expect("an update");
        assert!(Arc::ptr_eq(
            moved.field.as_ref().expect("a field"),
            kept.field.as_ref().expect("a field")
        ));
    }

    #[test]
    fn a_model_server_that_fails_five_cycles_in_a_row_is_left_alone_for_ten_and_a_gone_one_is_not_asked(
    ) {
        let mut core = ControlLoop::new(&config(true));
        let job = rollout_job;
        // One late reply, then an answer: the next cycle asks again.
        assert!(job(&mut core, 1).remote);
        core.remote_failed(Duration::from_millis(50), &late());
        assert!(job(&mut core, 2).remote);
        assert!(core.check_reply(scored(&core)).is_ok());
        // Five in a row: ten cycles in-process.
        for n in 3..8 {
            assert!(job(&mut core, n).remote, "cycle {n}");
            core.remote_failed(Duration::from_millis(50), &late());
        }
        assert_eq!(core.stats().fallbacks, 6);
        for n in 8..17 {
            assert!(!job(&mut core, n).remote, "cycle {n}");
        }
        assert!(job(&mut core, 17).remote);
        // Without a model server's token on the mesh: not asked.
        let mut i = inputs(18 * S, Some(state(0.0, 0.18, 18 * S, 0)), Some([3.0, 0.0]));
        i.server_alive = false;
        assert!(matches!(
            core.begin(i),
            CycleStep::Rollout(RolloutJob { remote: false, .. })
        ));
        let last = job(&mut core, 19);
        let request = core.rollout_request(&last, "sim-box", msg::Header::default());
        assert_eq!(
            (request.samples, request.horizon, request.substeps),
            (16, 5, 12)
        );
        // The noise, not the controls; the scoring context by id (confirmed in cycle 2).
        assert!(request.controls.is_empty());
        assert_eq!(request.sampling.as_ref().map(|s| s.nominal.len()), Some(10));
        assert!(request
            .scoring
            .as_ref()
            .is_some_and(|s| s.context.is_none()));
        assert!(push_proto::Validate::validate(&request).is_ok());
    }

    fn late() -> ReplyProblem {
        ReplyProblem::Late("timeout".into())
    }

    /// A scored reply to this cycle: every cost zero.
    fn scored(core: &ControlLoop) -> msg::RolloutReply {
        let mut reply = msg::RolloutReply {
            samples: core.mppi().samples() as u32,
            horizon: core.mppi().config().horizon as u32,
            ..Default::default()
        };
        let scores = core
            .mppi()
            .score(&ObjectState::default(), &zeros(core), [3.0, 0.0]);
        push_node::convert::scores_to_reply(&mut reply, &scores, &core.mppi().config().weights);
        reply
    }

    #[test]
    fn the_scoring_context_is_sent_until_the_server_confirms_it_and_again_when_it_changes() {
        let mut core = ControlLoop::new(&config(true));
        let carries = |core: &mut ControlLoop, job: &RolloutJob| {
            let r = core.rollout_request(job, "sim-box", msg::Header::default());
            let s = r.scoring.expect("scored");
            (s.context_id, s.context.is_some())
        };
        let job = rollout_job(&mut core, 1);
        let (id, sent) = carries(&mut core, &job);
        assert!(sent);
        // No answer: the next query carries it again.
        core.remote_failed(Duration::from_millis(50), &late());
        let job = rollout_job(&mut core, 12);
        assert_eq!(carries(&mut core, &job), (id, true));
        assert!(core.check_reply(scored(&core)).is_ok());
        let job = rollout_job(&mut core, 13);
        assert_eq!(
            carries(&mut core, &job),
            (id, false),
            "confirmed: the id only"
        );
        // The server lost it: sent again, and the server is not left alone for that.
        let lost = msg::RolloutReply {
            context_unknown: true,
            ..Default::default()
        };
        assert_eq!(core.check_reply(lost), Err(ReplyProblem::ContextUnknown));
        core.remote_failed(Duration::from_millis(50), &ReplyProblem::ContextUnknown);
        let job = rollout_job(&mut core, 14);
        assert!(job.remote);
        assert_eq!(carries(&mut core, &job), (id, true));
        assert!(core.check_reply(scored(&core)).is_ok());
        // A new goal is a new context.
        let job = match core.begin(inputs(
            15 * S,
            Some(state(0.0, 0.15, 15 * S, 0)),
            Some([4.0, 1.0]),
        )) {
            CycleStep::Rollout(job) => job,
            other => panic!("expected a rollout, got {other:?}"),
        };
        let (new_id, sent) = carries(&mut core, &job);
        assert!(sent && new_id != id);
    }

    #[test]
    fn a_reply_that_queued_behind_other_clients_moves_the_next_cycle_later_once() {
        let queued = |core: &ControlLoop, behind_ms: f64| msg::RolloutReply {
            queue_ms: behind_ms + 0.2,
            queued_behind_ms: behind_ms,
            compute_ms: 12.0,
            ..scored(core)
        };
        let mut core = ControlLoop::new(&config(true));
        rollout_job(&mut core, 1);
        // Served at once: the cycle stays where it is.
        assert!(core.check_reply(queued(&core, 0.3)).is_ok());
        assert_eq!(core.take_phase_shift(), None);
        // Picked up late by a busy server, but behind no other query: the machine's wait, and
        // moving the phase would not help.
        rollout_job(&mut core, 2);
        let late = msg::RolloutReply {
            queue_ms: 24.0,
            ..queued(&core, 0.0)
        };
        assert!(core.check_reply(late).is_ok());
        assert_eq!(core.take_phase_shift(), None);
        // Third in line behind two 12 ms queries: the next cycle 24 ms later, once.
        rollout_job(&mut core, 3);
        assert!(core.check_reply(queued(&core, 24.0)).is_ok());
        assert_eq!(core.take_phase_shift(), Some(Duration::from_millis(24)));
        assert_eq!(core.take_phase_shift(), None, "taken once");
        assert_eq!(core.stats().phase_shifts, 1);
        let job = rollout_job(&mut core, 4);
        let (_, d) = end_cycle(&mut core, &job, RolloutSource::Remote, 20);
        assert_eq!(d.phase_shifts, 1);
        // A reply the cycle cannot use moves nothing, however long it waited.
        let mut core = ControlLoop::new(&config(true));
        rollout_job(&mut core, 1);
        let mut bad = queued(&core, 40.0);
        bad.costs.pop();
        assert!(core.check_reply(bad).is_err());
        assert_eq!(core.take_phase_shift(), None);
        // Nor with yielding off.
        let mut cfg = config(true);
        cfg.deadline.yield_phase = false;
        let mut core = ControlLoop::new(&cfg);
        rollout_job(&mut core, 1);
        assert!(core.check_reply(queued(&core, 40.0)).is_ok());
        assert_eq!(core.take_phase_shift(), None);
        assert_eq!(core.stats().phase_shifts, 0);
    }

    #[test]
    fn a_new_corridors_context_goes_ahead_of_the_cycles_which_then_refer_to_it_by_id() {
        let goal = [3.0, 0.0];
        let field = Arc::new(straight_field(1.0, 2.0));
        let update = |planned: [f64; 2]| CorridorUpdate {
            field: Some(field.clone()),
            blocked: false,
            goal: Some(planned),
        };
        // Without a model server there is nothing to send ahead.
        let mut local = ControlLoop::new(&config(false));
        assert!(local.context_ahead(Some(goal), &update(goal)).is_none());

        let mut core = ControlLoop::new(&config(true));
        // Planned for another goal, or no goal yet: it would not be used.
        assert!(core
            .context_ahead(Some(goal), &update([3.5, 0.0]))
            .is_none());
        assert!(core.context_ahead(None, &update(goal)).is_none());
        let (id, context) = core
            .context_ahead(Some(goal), &update(goal))
            .expect("a context to send ahead");
        assert_eq!([context.goal_x, context.goal_y], goal);
        let sent = push_node::convert::scoring_context_from_msg(&context, 2.0).expect("valid");
        assert_eq!(
            sent.corridor.as_deref().map(CorridorField::fingerprint),
            Some(field.fingerprint())
        );
        // The planner's resend a second later is the same context: not sent again.
        assert!(core.context_ahead(Some(goal), &update(goal)).is_none());
        // Acknowledged before the cycle: the cycle that switches to the corridor refers to it by
        // id alone.
        core.context_held(id);
        let cycle = |core: &mut ControlLoop, n: u64| {
            let mut i = inputs(
                n * S,
                Some(state(0.0, n as f64 * 0.01, n * S, 0)),
                Some(goal),
            );
            i.corridor = (1, Some(update(goal)));
            match core.begin(i) {
                CycleStep::Rollout(job) => {
                    let r = core.rollout_request(&job, "sim-box", msg::Header::default());
                    let s = r.scoring.expect("scored");
                    (s.context_id, s.context.is_some())
                }
                other => panic!("expected a rollout, got {other:?}"),
            }
        };
        assert_eq!(cycle(&mut core, 1), (id, false));
        assert_eq!(
            (
                core.stats().contexts_ahead,
                core.stats().contexts_in_queries
            ),
            (1, 0)
        );

        // Not acknowledged (yet) when the cycle comes: the query carries it, under the same id.
        let mut core = ControlLoop::new(&config(true));
        let (id, _) = core
            .context_ahead(Some(goal), &update(goal))
            .expect("ahead");
        assert_eq!(cycle(&mut core, 1), (id, true));
        // The acknowledgement comes late: the next cycle refers to it by id.
        core.context_held(id);
        assert_eq!(cycle(&mut core, 2), (id, false));
        assert_eq!(core.stats().contexts_in_queries, 1);
        // The server lost it: carried again.
        let lost = msg::RolloutReply {
            context_unknown: true,
            ..Default::default()
        };
        assert_eq!(core.check_reply(lost), Err(ReplyProblem::ContextUnknown));
        assert_eq!(cycle(&mut core, 3), (id, true));
    }

    fn zeros(core: &ControlLoop) -> RolloutOutput {
        let n = core.mppi().samples() * core.mppi().config().horizon * 3;
        RolloutOutput {
            object_mean: vec![0.0; n],
            object_var: vec![0.0; n],
            robot: vec![0.0; n],
        }
    }

    fn big(remote: bool) -> ServiceConfig {
        let mut cfg = config(remote);
        cfg.mppi.samples = 512;
        cfg
    }

    fn rollout_job(core: &mut ControlLoop, n: u64) -> RolloutJob {
        match core.begin(inputs(
            n * S,
            Some(state(0.0, n as f64 * 0.01, n * S, 0)),
            Some([3.0, 0.0]),
        )) {
            CycleStep::Rollout(job) => job,
            other => panic!("expected a rollout, got {other:?}"),
        }
    }

    /// Ends the cycle of `job` on zero rollouts after `ms`: its report and diagnostics.
    fn end_cycle(
        core: &mut ControlLoop,
        job: &RolloutJob,
        source: RolloutSource,
        ms: u64,
    ) -> (CycleReport, msg::ControllerDiagnostics) {
        let out = zeros(core);
        let report = core.update(job, &out);
        let d = core.finish(
            &report,
            source,
            Duration::from_millis(ms),
            msg::Header::default(),
        );
        (report, d)
    }

    #[test]
    fn a_cycle_over_its_budget_draws_fewer_samples_next_and_says_so() {
        let mut core = ControlLoop::new(&big(false));
        assert_eq!(core.budget(), Duration::from_millis(60));
        let job = rollout_job(&mut core, 1);
        assert_eq!(core.mppi().sampled().len(), 512 * 5 * 2);
        let (_, d) = end_cycle(&mut core, &job, RolloutSource::Local, 120);
        assert_eq!(d.sample_count, 512, "this cycle's K");
        assert_eq!(core.stats().missed_deadlines, 1);
        assert_eq!(core.stats().samples_cut, 1);
        // 512 samples in 120 ms against 60 ms: 0.9 · 60 / (120 / 512) = 230 → 224.
        let job = rollout_job(&mut core, 2);
        assert_eq!(core.mppi().samples(), 224);
        assert_eq!(core.mppi().sampled().len(), 224 * 5 * 2);
        let (_, d) = end_cycle(&mut core, &job, RolloutSource::Local, 10);
        assert_eq!(d.sample_count, 224);
        assert_eq!(core.stats().missed_deadlines, 1);
    }

    #[test]
    fn fixed_samples_ignore_the_budget() {
        let mut cfg = big(false);
        cfg.deadline.adaptive = false;
        let mut core = ControlLoop::new(&cfg);
        let job = rollout_job(&mut core, 1);
        end_cycle(&mut core, &job, RolloutSource::Local, 500);
        rollout_job(&mut core, 2);
        assert_eq!(core.mppi().samples(), 512);
    }

    #[test]
    fn a_late_remote_cycle_falls_back_to_the_samples_that_fit_the_time_left() {
        let mut core = ControlLoop::new(&big(true));
        let job = rollout_job(&mut core, 1);
        // A slow cycle: 120 ms for 512 samples, 0.23 ms a sample.
        end_cycle(&mut core, &job, RolloutSource::Remote, 120);
        let job = rollout_job(&mut core, 2);
        assert!(job.remote);
        assert_eq!(core.mppi().samples(), 224);
        // 20 ms left: 0.8 · 20 / 0.23 = 68 → 64 samples, not the 224 drawn.
        core.remote_failed(Duration::from_millis(20), &late());
        assert_eq!(core.mppi().samples(), 64);
        assert_eq!(core.mppi().sampled().len(), 64 * 5 * 2);
        // The late reply cuts K one step (224 / 1.25 = 179 → 160); the fallback cycle's time
        // (mostly the wait) does not cut it further.
        let (report, d) = end_cycle(&mut core, &job, RolloutSource::Local, 95);
        assert!(report.best_sample < 64);
        assert_eq!(core.stats().fallbacks, 1);
        assert_eq!(d.sample_count, 64);
        rollout_job(&mut core, 3);
        assert_eq!(core.mppi().samples(), 160);
    }

    #[test]
    fn a_reply_of_the_wrong_shape_or_with_non_finite_values_is_refused() {
        let mut core = ControlLoop::new(&config(true));
        rollout_job(&mut core, 1);
        let good = scored(&core);
        assert!(core.check_reply(good.clone()).is_ok());
        let refused = |core: &mut ControlLoop, r: msg::RolloutReply| match core.check_reply(r) {
            Err(ReplyProblem::Bad(e)) => e,
            other => panic!("expected a refusal, got {other:?}"),
        };
        let mut short = good.clone();
        short.costs.pop();
        assert!(refused(&mut core, short).contains("15 costs, expected 16"));
        let mut nan = good.clone();
        nan.costs[7] = f64::NAN;
        assert!(refused(&mut core, nan).contains("costs[7]"));
        let mut best = good.clone();
        best.best_sample = 16;
        assert!(refused(&mut core, best).contains("best sample"));
        let mut term = good.clone();
        term.terms[2].name = "telepathy".into();
        assert!(refused(&mut core, term).contains("telepathy"));
        let mut traj = good;
        traj.trajectories[0].object.pop();
        assert!(refused(&mut core, traj).contains("trajectory"));
        assert_eq!(core.stats().bad_replies, 5);
    }

    #[test]
    fn the_diagnostics_show_the_reports_trajectories_with_the_best_as_chosen() {
        let mut core = ControlLoop::new(&big(false));
        let job = rollout_job(&mut core, 1);
        let (report, d) = end_cycle(&mut core, &job, RolloutSource::Local, 10);
        assert_eq!(d.samples.len(), 8, "every K/8-th of 512");
        let chosen = d.chosen.expect("chosen");
        assert_eq!(chosen.sample as usize, report.best_sample);
        assert_eq!(chosen.object.len(), 5);
        assert_eq!(d.samples[1].sample, 64);
    }

    #[test]
    fn absurd_states_and_goals_stop_the_robot_with_one_event_per_cause_and_good_ones_plan_again() {
        let mut core = ControlLoop::new(&config(false));
        let mut far = state(0.0, 0.0, S, 0);
        if let Some(r) = far.msg.robot.as_mut() {
            r.x = 1e30;
        }
        let refused = |step: CycleStep| match step {
            CycleStep::Stop { event } => event,
            other => panic!("expected a stop, got {other:?}"),
        };
        let ev = refused(core.begin(inputs(S, Some(far.clone()), Some([3.0, 0.0]))))
            .expect("an event the first time");
        assert_eq!(ev.kind, msg::EventKind::Refused as i32);
        assert!(ev.detail.contains("robot.x"), "{}", ev.detail);
        far.received_ns = 2 * S;
        assert!(refused(core.begin(inputs(2 * S, Some(far), Some([3.0, 0.0])))).is_none());
        // A goal at 1e308: another cause, another event.
        let ev = refused(core.begin(inputs(
            3 * S,
            Some(state(0.0, 0.3, 3 * S, 0)),
            Some([1e308, 0.0]),
        )))
        .expect("event");
        assert!(ev.detail.contains("goal.x"), "{}", ev.detail);
        assert_eq!(core.stats().refused_inputs, 3);
        // The next good state plans at once.
        assert!(matches!(
            core.begin(inputs(
                4 * S,
                Some(state(0.0, 0.4, 4 * S, 0)),
                Some([3.0, 0.0])
            )),
            CycleStep::Rollout(_)
        ));
    }

    #[test]
    fn a_non_finite_or_over_the_limit_command_is_withheld_and_the_warm_start_restarts() {
        let mut core = ControlLoop::new(&config(false));
        let job = rollout_job(&mut core, 1);
        let report = core.update(&job, &zeros(&core));
        assert_eq!(core.check_command(&report), CommandCheck::Send);
        for bad in [
            UnicycleCommand::new(f64::NAN, 0.0),
            UnicycleCommand::new(0.1, f64::INFINITY),
            UnicycleCommand::new(0.9, 0.0),
        ] {
            let r = CycleReport {
                command: bad,
                ..report.clone()
            };
            assert!(
                matches!(core.check_command(&r), CommandCheck::Withhold(_)),
                "{bad:?}"
            );
        }
        assert_eq!(core.stats().withheld_commands, 3);
        assert!(core.mppi().nominal().iter().all(|u| *u == [0.0, 0.0]));
    }

    /// Random, extreme and non-finite states and goals through the core: every cycle stops,
    /// stays quiet, or plans on a state and goal inside the envelope, and what it would send
    /// passes the command check or is withheld.
    #[test]
    fn whatever_arrives_the_core_never_lets_a_bad_command_out() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(18);
        let extremes = [
            0.0,
            1.0,
            -3.5,
            1e30,
            -1e300,
            f64::NAN,
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::MIN_POSITIVE,
            f64::MAX,
        ];
        let pick = |rng: &mut rand_pcg::Pcg64Mcg| {
            if rng.random_bool(0.5) {
                extremes[rng.random_range(0..extremes.len())]
            } else {
                rng.random_range(-10.0..10.0)
            }
        };
        let mut core = ControlLoop::new(&config(false));
        let envelope = Envelope::default();
        let (mut planned, mut stopped) = (0, 0);
        for n in 1..400u64 {
            let mut s = state(0.0, n as f64 * 0.01, n * S, 0);
            if let (Some(r), Some(o)) = (s.msg.robot.as_mut(), s.msg.object.as_mut()) {
                for v in [
                    &mut r.x,
                    &mut r.y,
                    &mut r.theta,
                    &mut r.v,
                    &mut o.x,
                    &mut o.vx,
                ] {
                    if rng.random_bool(0.3) {
                        *v = pick(&mut rng);
                    }
                }
            }
            let goal = if rng.random_bool(0.2) {
                [pick(&mut rng), pick(&mut rng)]
            } else {
                [3.0, 0.0]
            };
            match core.begin(inputs(n * S, Some(s.clone()), Some(goal))) {
                CycleStep::Rollout(job) => {
                    planned += 1;
                    assert!(envelope.check_state(&job.robot, &job.object).is_ok());
                    assert!(envelope.check_goal(job.goal).is_ok());
                    let report = core.update(&job, &zeros(&core));
                    if core.check_command(&report) == CommandCheck::Send {
                        let c = report.command;
                        assert!(c.v.is_finite() && c.omega.is_finite());
                        assert!(c.v >= 0.0 && c.v <= 0.5 + 1e-9 && c.omega.abs() <= 0.5 + 1e-9);
                    }
                }
                CycleStep::Stop { .. } => stopped += 1,
                CycleStep::Idle => {}
            }
        }
        assert!(
            planned > 50 && stopped > 50,
            "planned {planned}, stopped {stopped}"
        );
    }

    /// The shipped model, loaded once for the property test.
    fn shipped_predictor() -> &'static Predictor {
        static P: std::sync::OnceLock<Predictor> = std::sync::OnceLock::new();
        P.get_or_init(|| {
            let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
                .join("../../models/trained/sim-box");
            let (e, _) = push_models::ensemble::load(&dir).unwrap();
            Predictor::new(&e, push_models::inference::Precision::F32)
        })
    }

    /// Any coordinate: ordinary, absurd or not a number.
    fn any_coordinate() -> impl proptest::strategy::Strategy<Value = f64> {
        use proptest::prelude::*;
        prop_oneof![
            // Mostly ordinary (a cycle with every value ordinary rolls out), now and then not.
            24 => -5.0..5.0f64,
            1 => proptest::num::f64::ANY,
            1 => Just(f64::NAN),
            1 => Just(1e30),
        ]
    }

    proptest::proptest! {
        #![proptest_config(proptest::prelude::ProptestConfig {
            rng_seed: proptest::test_runner::RngSeed::Fixed(20261225),
            ..proptest::prelude::ProptestConfig::with_cases(48)
        })]
        /// Whatever state and goal arrive (robot and box anywhere, absurd or non-finite, moving
        /// or not), a cycle either stops the robot or yields a command that is finite and within
        /// the robot's limits: nothing else is ever sent.
        #[test]
        fn a_cycle_sends_only_finite_commands_within_the_limits(
            cycles in proptest::collection::vec(
                (any_coordinate(), any_coordinate(), any_coordinate(), any_coordinate(),
                 any_coordinate(), any_coordinate(), any_coordinate()),
                1..6,
            ),
        ) {
            let cfg = config(false);
            let mut core = ControlLoop::new(&cfg);
            for (n, (rx, ry, rt, v, ox, oy, gx)) in cycles.into_iter().enumerate() {
                let now = (n as u64 + 1) * S / 10;
                let header = msg::Header { stamp_ns: now, seq: n as u64, frame_id: "world".into() };
                let robot = RobotState { pose: Pose2::new(rx, ry, rt), v, omega: 0.0 };
                let object = ObjectState { pose: Pose2::new(ox, oy, 0.0), ..ObjectState::default() };
                let st = Received {
                    key: "push/husky0/state".into(),
                    msg: msg::PushState {
                        header: Some(header.clone()),
                        robot: Some(robot_to_msg(&robot, header.clone())),
                        object: Some(object_to_msg(&object, header)),
                        contact: None,
                        episode: 1,
                    },
                    received_ns: now,
                    source: None,
                };
                let step = core.begin(inputs(now, Some(st), Some([gx, 0.0])));
                let CycleStep::Rollout(job) = step else { continue };
                let out = core.rollout_in_process(shipped_predictor(), &job);
                let report = core.update(&job, &out);
                if core.check_command(&report) == CommandCheck::Send {
                    let c = report.command;
                    proptest::prop_assert!(c.v.is_finite() && c.omega.is_finite(), "{:?}", c);
                    proptest::prop_assert!(c.v >= cfg.limits.v_min - 1e-9 && c.v <= cfg.limits.v_max + 1e-9, "{:?}", c);
                    proptest::prop_assert!(c.omega.abs() <= cfg.limits.omega_max + 1e-9, "{:?}", c);
                }
            }
        }
    }
}
