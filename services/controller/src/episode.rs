//! When an episode ends. "Reached" means the object's centre is within `goal_tolerance` of the
//! goal; "stalled" means it is within `stall_radius` and has not come closer for `stall_steps`
//! control steps (the controller stops there rather than dither); otherwise the time limit ends it.

use serde::{Deserialize, Serialize};

/// Episode end rules.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EpisodeRules {
    /// Distance that counts as reached, m.
    pub goal_tolerance: f64,
    /// Radius within which a stall ends the episode, m.
    pub stall_radius: f64,
    /// Steps without improvement that count as a stall.
    pub stall_steps: usize,
    /// Time limit, s (Sec 5.1.2: 30 s).
    pub time_limit: f64,
}

impl Default for EpisodeRules {
    fn default() -> Self {
        EpisodeRules {
            goal_tolerance: 0.03,
            stall_radius: 0.15,
            stall_steps: 10,
            time_limit: 30.0,
        }
    }
}

/// Why an episode ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum EpisodeEnd {
    /// Within the goal tolerance.
    Reached,
    /// Near the goal and no longer approaching.
    Stalled,
    /// Time limit.
    Timeout,
}

impl EpisodeRules {
    /// The default rules with the episode time limit `time_limit` (s), checked.
    pub fn with_time_limit(time_limit: f64) -> Result<Self, String> {
        Self::with_limits(time_limit, EpisodeRules::default().stall_radius)
    }

    /// The default rules with the time limit `time_limit` (s) and the stall radius
    /// `stall_radius` (m), checked.
    pub fn with_limits(time_limit: f64, stall_radius: f64) -> Result<Self, String> {
        let rules = EpisodeRules {
            time_limit,
            stall_radius,
            ..EpisodeRules::default()
        };
        rules.validate().map(|()| rules)
    }

    /// Checks that the rules can end an episode: a positive goal tolerance and time limit,
    /// a stall radius of at least 0 (all finite).
    pub fn validate(&self) -> Result<(), String> {
        if !(self.time_limit.is_finite() && self.time_limit > 0.0) {
            return Err(format!(
                "time_limit ({} s) must be a positive number of seconds",
                self.time_limit
            ));
        }
        if !(self.goal_tolerance.is_finite() && self.goal_tolerance > 0.0) {
            return Err(format!(
                "goal_tolerance ({} m) must be finite and > 0",
                self.goal_tolerance
            ));
        }
        if !(self.stall_radius.is_finite() && self.stall_radius >= 0.0) {
            return Err(format!(
                "stall_radius ({} m) must be finite and >= 0",
                self.stall_radius
            ));
        }
        Ok(())
    }
}

impl EpisodeEnd {
    /// The name results and events use: "reached", "stalled", "timeout".
    pub fn as_str(self) -> &'static str {
        match self {
            EpisodeEnd::Reached => "reached",
            EpisodeEnd::Stalled => "stalled",
            EpisodeEnd::Timeout => "timeout",
        }
    }
}

/// Tracks one episode's progress.
#[derive(Debug, Clone, PartialEq)]
pub struct EpisodeTracker {
    rules: EpisodeRules,
    best: f64,
    since_best: usize,
}

impl EpisodeTracker {
    /// A new episode.
    pub fn new(rules: EpisodeRules) -> Self {
        EpisodeTracker {
            rules,
            best: f64::INFINITY,
            since_best: 0,
        }
    }

    /// Feeds the object's distance to the goal at time `t`; `Some` when the episode is over.
    pub fn observe(&mut self, distance: f64, t: f64) -> Option<EpisodeEnd> {
        if distance < self.rules.goal_tolerance {
            return Some(EpisodeEnd::Reached);
        }
        if distance < self.best - 1e-3 {
            self.best = distance;
            self.since_best = 0;
        } else {
            self.since_best += 1;
        }
        if distance < self.rules.stall_radius && self.since_best >= self.rules.stall_steps {
            return Some(EpisodeEnd::Stalled);
        }
        (t >= self.rules.time_limit).then_some(EpisodeEnd::Timeout)
    }
}
