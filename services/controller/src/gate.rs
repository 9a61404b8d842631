//! What every controller service does with a cycle's inputs before its controller acts: the
//! episode bookkeeping the MPPI service and the baseline service share, as a core without I/O.
//!
//! A cycle goes on only with a goal and a fresh state it has not acted on before, inside the
//! physical envelope; a new episode or goal restarts the controller and the episode rules
//! ([`EpisodeTracker`]); the end of the episode is reported once; a corridor counts for the goal
//! it was planned for only; the robot stands still while the planner reports no path, and while
//! the planner is on the mesh but its corridor to this goal has not come.

use crate::episode::{EpisodeEnd, EpisodeRules, EpisodeTracker};
use crate::service::{episode_event, refusal_event, LoopInputs};
use push_models::corridor::CorridorField;
use push_models::envelope::{Envelope, EnvelopeError};
use push_models::{ObjectState, RobotState};
use push_node::convert::push_state_from_msg;
use push_proto::msg;
use std::sync::Arc;

/// What the gate tells the controller it guards.
pub trait GateClient {
    /// Start over: a new episode or goal, or an input that was refused.
    fn restart(&mut self);
    /// The corridor to push in for this goal (`None`: open space, or none planned for it).
    fn set_corridor(&mut self, corridor: Option<Arc<CorridorField>>);
}

/// The cycle's verdict.
#[derive(Debug, Clone, PartialEq)]
pub enum Gate {
    /// Nothing to send: no goal, no new state, or the episode is over.
    Idle,
    /// Stop the robot, with the event when there is one: stale state, a state or goal outside
    /// the envelope (the event once per cause; the client has restarted), the episode's end, no
    /// path, waiting for the planner.
    Stop(Option<msg::EpisodeEvent>),
    /// Act on this state.
    Go {
        /// The robot.
        robot: RobotState,
        /// The box.
        object: ObjectState,
        /// The goal.
        goal: [f64; 2],
    },
}

/// The episode bookkeeping of a controller service.
#[derive(Debug, Clone)]
pub struct EpisodeGate {
    rules: EpisodeRules,
    state_timeout: f64,
    envelope: Envelope,
    tracker: EpisodeTracker,
    episode: Option<u64>,
    goal_seen: Option<[f64; 2]>,
    ended: Option<EpisodeEnd>,
    episode_t0: f64,
    last_planned: Option<(u64, u64)>,
    corridor_version: u64,
    corridor_goal: Option<[f64; 2]>,
    blocked: bool,
    has_corridor: bool,
    /// The last refusal's reason (its event goes out once, until a good cycle).
    refusal: Option<String>,
    stale_stops: u64,
    refused_inputs: u64,
}

impl EpisodeGate {
    /// A gate with these rules, state timeout (s) and envelope.
    pub fn new(rules: EpisodeRules, state_timeout: f64, envelope: Envelope) -> Self {
        EpisodeGate {
            rules,
            state_timeout,
            envelope,
            tracker: EpisodeTracker::new(rules),
            episode: None,
            goal_seen: None,
            ended: None,
            episode_t0: 0.0,
            last_planned: None,
            corridor_version: 0,
            corridor_goal: None,
            blocked: false,
            has_corridor: false,
            refusal: None,
            stale_stops: 0,
            refused_inputs: 0,
        }
    }

    /// Cycles that stopped the robot because the state was stale.
    pub fn stale_stops(&self) -> u64 {
        self.stale_stops
    }

    /// Cycles that stopped the robot for a state or goal outside the envelope.
    pub fn refused_inputs(&self) -> u64 {
        self.refused_inputs
    }

    /// The event of a refusal of `what` (`None` when this cause was already reported since the
    /// last good cycle).
    pub fn refused(&mut self, what: &str, e: &EnvelopeError) -> Option<msg::EpisodeEvent> {
        refusal_event(&mut self.refusal, self.episode.unwrap_or(0), what, e)
    }

    /// A good cycle: the next refusal is reported again.
    pub fn accepted(&mut self) {
        self.refusal = None;
    }

    /// Runs the cycle's inputs through the gate, restarting `client` and handing it the corridor
    /// as they change.
    pub fn admit(&mut self, inputs: &LoopInputs, client: &mut impl GateClient) -> Gate {
        let Some(goal) = inputs.goal else {
            return Gate::Idle;
        };
        let fresh = inputs.state.as_ref().filter(|s| {
            inputs.now_ns.saturating_sub(s.received_ns) as f64 * 1e-9 <= self.state_timeout
        });
        let Some(s) = fresh else {
            if inputs.state.is_some() {
                self.stale_stops += 1;
            }
            return Gate::Stop(None);
        };
        let id = (s.msg.episode, s.received_ns);
        if self.last_planned == Some(id) {
            return Gate::Idle;
        }
        self.last_planned = Some(id);
        let Some((robot, object)) = push_state_from_msg(&s.msg) else {
            return Gate::Idle;
        };
        let envelope = self.envelope;
        if let Err(e) = envelope
            .check_state(&robot, &object)
            .and_then(|()| envelope.check_goal(goal))
        {
            // A new start after the refusal: the controller may hold what the bad input made.
            client.restart();
            self.refused_inputs += 1;
            return Gate::Stop(refusal_event(&mut self.refusal, s.msg.episode, "input", &e));
        }
        let stamp = s.msg.header.as_ref().map_or(0, |h| h.stamp_ns) as f64 * 1e-9;
        if self.episode != Some(s.msg.episode) || self.goal_seen != Some(goal) {
            self.episode = Some(s.msg.episode);
            self.goal_seen = Some(goal);
            client.restart();
            self.tracker = EpisodeTracker::new(self.rules);
            self.ended = None;
            self.episode_t0 = stamp;
        }
        let distance = (object.pose.x - goal[0]).hypot(object.pose.y - goal[1]);
        if self.ended.is_none() {
            if let Some(end) = self.tracker.observe(distance, stamp - self.episode_t0) {
                self.ended = Some(end);
                return Gate::Stop(Some(episode_event(
                    end,
                    s.msg.episode,
                    distance,
                    goal,
                    &robot,
                    &object,
                )));
            }
        }
        if self.ended.is_some() {
            return Gate::Idle;
        }
        let (version, corridor) = &inputs.corridor;
        // A corridor counts for the goal it was planned for only: on a new corridor, and when the
        // goal moves before the planner has answered it.
        if *version != self.corridor_version || self.goal_seen != self.corridor_goal {
            self.corridor_version = *version;
            self.corridor_goal = self.goal_seen;
            let c = corridor.clone().unwrap_or_default();
            let for_this_goal = planned_for(c.goal, goal);
            self.blocked = c.blocked && for_this_goal;
            let field = c.field.filter(|_| for_this_goal);
            self.has_corridor = field.is_some();
            client.set_corridor(field);
        }
        if self.blocked {
            return Gate::Stop(None);
        }
        if inputs.planner_alive && !self.has_corridor {
            push_node::warn_every_second!(
                goal = ?goal,
                "the planner is on the mesh: waiting for its corridor to this goal"
            );
            return Gate::Stop(None);
        }
        Gate::Go {
            robot,
            object,
            goal,
        }
    }
}

/// A corridor planned for `planned` counts for `goal`: the same goal, to a centimetre.
pub(crate) fn planned_for(planned: Option<[f64; 2]>, goal: [f64; 2]) -> bool {
    planned.is_some_and(|g| (g[0] - goal[0]).hypot(g[1] - goal[1]) < 0.01)
}
