//! The MPPI controller (Sec 4.1): K sampled control sequences over horizon T with Gaussian noise
//! (Eq 4.4), rollouts through a dynamics backend, importance weights with temperature λ (Eq 4.7,
//! minimum cost subtracted before exponentiating), warm start by shifting, clamping to the limits
//! with the clamped noise used in the update. Deterministic for a seed.

use crate::collision_guard::{CollisionGuard, GuardVerdict};
use crate::costs::{CostWeights, PushGeometry};
use push_models::corridor::CorridorField;
use push_models::kinematics::RobotLimits;
use push_models::rollout::{RolloutOutput, RolloutSpec};
use push_models::sampling::{draw_noise, perturbed_controls_with, DrawnNoise, NoiseSpec};
pub use push_models::scoring::TermStats;
use push_models::scoring::{score_rollouts, SampleTrajectory, Scores, ScoringContext};
use push_models::{ObjectState, RobotState, UnicycleCommand};
use rand::SeedableRng;
use rand_pcg::Pcg64Mcg;
use serde::{Deserialize, Serialize};
use std::sync::Arc;

/// MPPI settings. The thesis's simulation settings (Sec 5.1.2: λ 2, Σ (0.1, 2.0)) with three
/// changes that our simulator needs (see the cost weights too): horizon 40 instead of 20 (a 2 s
/// horizon does not see that a box pushed on a wide arc misses the goal in Table 5.2; among
/// obstacles a 3 s horizon left the box standing where it had to turn a long way round to the
/// corridor, obstacle world 2 seed 26, which 4 s pushes to the goal), K = 512 instead
/// of 150 (sharp turns to a close goal need the denser sampling; the cycle still takes well under
/// the 100 ms period here), and time-correlated sampling noise (ρ = 0.8: white noise clamped to the
/// velocity bounds never samples the sustained turn in place that re-aligns the robot behind the
/// box).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MppiConfig {
    /// Samples K.
    pub samples: usize,
    /// Horizon T.
    pub horizon: usize,
    /// Temperature λ.
    pub lambda: f64,
    /// Sampling variances Σ = (Σv, Σω) (Eq 4.4).
    pub sigma: [f64; 2],
    /// Correlation of the sampling noise between consecutive steps, in [0, 1): each step's noise
    /// is `ρ δ_{t-1} + sqrt(1 − ρ²) ε_t`, so the marginal variance stays Σ. 0 is the white noise
    /// of Eq 4.4.
    pub noise_correlation: f64,
    /// Control period, s.
    pub dt: f64,
    /// Cost weights.
    pub weights: CostWeights,
    /// Seed of the sampling noise.
    pub seed: u64,
    /// Highest forward speed sampled while a corridor is set and it is narrow near the box (or
    /// turns ahead of it), m/s (the robot limit when larger): in a passage a slower push keeps
    /// the box on the bumper through the turns. (One speed everywhere in clutter, with the
    /// earlier collision check against the corridor circles, obstacle world 2, seeds 0–11: 10 of
    /// 12 at 0.3, 4 of 12 at 0.5; world 1: 9 of 12 at 0.3, 11 of 12 at 0.5.)
    pub corridor_v_max: f64,
    /// Highest forward speed sampled where the corridor is roomy, m/s: with room to turn a slow
    /// push only loses time. Between the two radii below the limit runs linearly from
    /// `corridor_v_max` to this ([`corridor_speed_limit`]). Equal to `corridor_v_max`: one speed
    /// everywhere in clutter.
    pub corridor_v_max_open: f64,
    /// Corridor radii (m) at and below which the corridor is narrow, and at and above which it
    /// is roomy; the radius is the narrowest circle of the path from `corridor_speed_window[0]`
    /// metres behind the box to `corridor_speed_window[1]` ahead of it.
    pub corridor_radius_narrow_open: [f64; 2],
    /// The stretch of path whose narrowest circle sets the speed, metres of arc behind and ahead
    /// of the box's nearest path point (behind: the robot follows the box through a passage).
    pub corridor_speed_window: [f64; 2],
    /// The rate at which a pushed box can follow the corridor's turns, rad/s: where the box has
    /// to turn by Δθ over the path ahead (`corridor_speed_window[1]` metres: its heading against
    /// the path's, then the path's turns), the top speed is at most this × the window / Δθ (not
    /// below `corridor_v_max`), so the box is not carried past a corner
    /// ([`corridor_turn_speed_limit`]). 0: no turn limit.
    pub corridor_turn_rate: f64,
    /// Extension for objects that roll on by themselves: the deceleration, m/s², the object keeps
    /// up with when the robot slows (its slowest rolling deceleration, μ_roll,min g / (1 + k) for
    /// a cylinder). The top forward speed sampled is then √(2 a s), s the distance still to go
    /// along the object's rolling direction to the point nearest the goal
    /// ([`approach_speed_limit`]), so that the robot can bring the object to rest there in
    /// contact; faster, it rolls off the bumper when the robot slows, or the robot pushes it past
    /// the goal rather than let it go. 0: off (a box stops when the robot does).
    pub approach_deceleration: f64,
    /// Extension, open space: the rate at which a pushed box can turn on the bumper, rad/s. The
    /// top speed sampled is then at most what lets the box curve onto the goal at that rate
    /// ([`open_turn_speed_limit`]), never below `open_turn_v_min`: a box pushed fast while the
    /// goal is well off its heading travels past the goal before it has turned, and forward-only
    /// pushing cannot bring it back (App. B.2's slicker box at (2, 1), seeds 4 and 9: it passed
    /// 0.21–0.37 m beside the goal at 0.5 m/s and stood there). 0: off (the thesis samples up
    /// to the robot's limit), the default: with C7's margin it made large turns fail (issue 51:
    /// a goal 90–150° off the start heading got a top speed of 0.3–0.375 m/s from the start, at
    /// which no 4 s horizon shows a turn that pays, so the robot stood still, or it passed
    /// beside the goal at 0.3 m/s all the same; suite `turns` 29 of 32 with it at 0.3 rad/s, 32
    /// of 32 off), while App. B.2's (2, 1) reads 29 of 30 either way since the exact-heading
    /// kinematics and the margin.
    pub open_turn_rate: f64,
    /// The slowest top speed the open-space turn limit sets, m/s.
    pub open_turn_v_min: f64,
    /// Extension: check every command against the planner's map before it goes out
    /// ([`crate::collision_guard`]): the command's own path (one period held, then braking) must
    /// keep `guard_clearance` from every obstacle, robot and box, else the best sample's first
    /// control goes out, or a stop. Applies only with a corridor that carries its clearance
    /// grid. `false`: MPPI's command goes out as it is (the thesis).
    pub collision_guard: bool,
    /// The least clearance the guard keeps, m: one cell of the planner's 5 cm map.
    pub guard_clearance: f64,
}

/// The top speed from which an object that rolls on by itself, slowing at `deceleration` (m/s²),
/// comes to rest within `distance` (m) with the robot slowing behind it: √(2 a s), 0 at or past
/// the point, infinite with no deceleration given (off). (Extension.)
pub fn approach_speed_limit(distance: f64, deceleration: f64) -> f64 {
    if deceleration <= 0.0 {
        return f64::INFINITY;
    }
    (2.0 * deceleration * distance.max(0.0)).sqrt()
}

/// How far an object at `pose` that rolls along its x axis (pushed from behind its −x face, as
/// every start puts the robot) still goes before it is nearest `goal`: the goal's offset along
/// that axis, m (negative once past).
pub fn distance_to_go_along_heading(pose: &push_models::Pose2, goal: [f64; 2]) -> f64 {
    let (s, c) = pose.theta.sin_cos();
    (goal[0] - pose.x) * c + (goal[1] - pose.y) * s
}

/// The top speed at which a box pushed at `turn_rate` (rad/s) turns by `turning` (rad) within
/// `length` metres of path: `turn_rate · length / turning` (infinite on a straight path or without
/// a turn rate). (Extension.)
pub fn corridor_turn_speed_limit(turning: f64, length: f64, turn_rate: f64) -> f64 {
    if turn_rate <= 0.0 || turning <= 1e-9 {
        return f64::INFINITY;
    }
    turn_rate * length / turning
}

/// The top speed at which a box at `pose`, turning at `turn_rate` (rad/s), still curves onto
/// `goal`: on the circular arc that leaves along the box's heading and ends at the goal, the box
/// turns by 2φ (φ the goal's bearing off its heading) over an arc of c φ / sin φ (c the distance
/// to the goal), which takes 2φ / r, so v ≤ r c / (2 sin φ). With the goal at or behind the
/// box's side (|φ| ≥ 90°), r c / 2. Infinite with no turn rate, or with the goal straight ahead.
/// (Extension.)
pub fn open_turn_speed_limit(pose: &push_models::Pose2, goal: [f64; 2], turn_rate: f64) -> f64 {
    let (dx, dy) = (goal[0] - pose.x, goal[1] - pose.y);
    let chord = dx.hypot(dy);
    let phi = push_models::wrap_angle(dy.atan2(dx) - pose.theta).abs();
    if turn_rate <= 0.0 || !chord.is_finite() || !phi.is_finite() {
        return f64::INFINITY;
    }
    // At or behind the box's side the arc is a half circle at most: sin φ taken as 1.
    let sin = phi.min(std::f64::consts::FRAC_PI_2).sin();
    if sin <= 1e-9 {
        return f64::INFINITY;
    }
    turn_rate * chord / (2.0 * sin)
}

/// `limits` with the top forward speed lowered to `v`, never below the lowest speed.
fn with_top_speed(limits: RobotLimits, v: f64) -> RobotLimits {
    RobotLimits {
        v_max: limits.v_max.min(v.max(limits.v_min)),
        ..limits
    }
}

/// The top speed sampled in a corridor whose narrowest circle near the box has radius `radius`:
/// `v_narrow` at and below `radii[0]`, `v_open` at and above `radii[1]`, linear in between.
/// (Extension; the thesis runs one speed limit throughout.)
pub fn corridor_speed_limit(radius: f64, radii: [f64; 2], v_narrow: f64, v_open: f64) -> f64 {
    if radius <= radii[0] || radii[1] <= radii[0] {
        return if radius >= radii[1] { v_open } else { v_narrow };
    }
    let f = ((radius - radii[0]) / (radii[1] - radii[0])).min(1.0);
    v_narrow + f * (v_open - v_narrow)
}

impl Default for MppiConfig {
    fn default() -> Self {
        MppiConfig {
            samples: 512,
            horizon: 40,
            lambda: 2.0,
            sigma: [0.1, 2.0],
            noise_correlation: 0.8,
            dt: 0.1,
            weights: CostWeights::default(),
            seed: 0,
            corridor_v_max: 0.3,
            corridor_v_max_open: 0.5,
            corridor_radius_narrow_open: [0.8, 1.0],
            corridor_speed_window: [1.0, 1.5],
            corridor_turn_rate: 0.3,
            approach_deceleration: 0.0,
            open_turn_rate: 0.0,
            open_turn_v_min: 0.3,
            collision_guard: true,
            guard_clearance: 0.05,
        }
    }
}

impl MppiConfig {
    /// Checks the settings a file or a flag can get wrong.
    pub fn validate(&self) -> Result<(), String> {
        if self.samples == 0 || self.horizon == 0 {
            return Err(format!(
                "samples ({}) and horizon ({}) must be > 0",
                self.samples, self.horizon
            ));
        }
        if self.lambda.is_nan() || self.lambda <= 0.0 {
            return Err(format!("lambda ({}) must be > 0", self.lambda));
        }
        if !self.sigma.iter().all(|s| s.is_finite() && *s >= 0.0) {
            return Err(format!("sigma {:?} must be finite and >= 0", self.sigma));
        }
        if !(0.0..1.0).contains(&self.noise_correlation) {
            return Err(format!(
                "noise_correlation ({}) must be in [0, 1)",
                self.noise_correlation
            ));
        }
        if self.dt.is_nan() || self.dt <= 0.0 {
            return Err(format!("dt ({}) must be > 0", self.dt));
        }
        if !(self.corridor_v_max >= 0.0 && self.corridor_v_max_open >= 0.0) {
            return Err(format!(
                "corridor_v_max ({}) and corridor_v_max_open ({}) must be >= 0",
                self.corridor_v_max, self.corridor_v_max_open
            ));
        }
        let [narrow, open] = self.corridor_radius_narrow_open;
        if !(narrow >= 0.0 && open >= narrow && open.is_finite()) {
            return Err(format!(
                "corridor_radius_narrow_open {:?} must be finite with 0 <= narrow <= open",
                self.corridor_radius_narrow_open
            ));
        }
        if !(self.guard_clearance.is_finite() && self.guard_clearance >= 0.0) {
            return Err(format!(
                "guard_clearance ({}) must be finite and >= 0",
                self.guard_clearance
            ));
        }
        if !(self.corridor_turn_rate.is_finite() && self.corridor_turn_rate >= 0.0) {
            return Err(format!(
                "corridor_turn_rate ({}) must be finite and >= 0",
                self.corridor_turn_rate
            ));
        }
        if !(self.approach_deceleration.is_finite() && self.approach_deceleration >= 0.0) {
            return Err(format!(
                "approach_deceleration ({} m/s²) must be finite and >= 0",
                self.approach_deceleration
            ));
        }
        if !(self.open_turn_rate.is_finite()
            && self.open_turn_rate >= 0.0
            && self.open_turn_v_min.is_finite()
            && self.open_turn_v_min >= 0.0)
        {
            return Err(format!(
                "open_turn_rate ({}) and open_turn_v_min ({}) must be finite and >= 0",
                self.open_turn_rate, self.open_turn_v_min
            ));
        }
        let margin = self.weights.bumper_angle_margin_deg;
        if !(0.0..=90.0).contains(&margin) {
            return Err(format!(
                "weights.bumper_angle_margin_deg ({margin}) must be in [0, 90]"
            ));
        }
        if !self
            .corridor_speed_window
            .iter()
            .all(|w| w.is_finite() && *w >= 0.0)
        {
            return Err(format!(
                "corridor_speed_window {:?} must be finite and >= 0",
                self.corridor_speed_window
            ));
        }
        Ok(())
    }
}

/// What one cycle decided, for the command and the diagnostics.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct CycleReport {
    /// The command to execute.
    pub command: UnicycleCommand,
    /// Lowest sample cost.
    pub min_cost: f64,
    /// Effective sample size 1 / Σ w².
    pub effective_samples: f64,
    /// Per-term statistics, [`TERMS`] order.
    pub terms: Vec<TermStats>,
    /// Index of the lowest-cost sample.
    pub best_sample: usize,
    /// The top forward speed the cycle sampled, m/s (lower in a narrow corridor).
    pub v_max: f64,
    /// The trajectories the diagnostics show: every K/8-th sample, the lowest-cost one last.
    pub trajectories: Vec<SampleTrajectory>,
    /// Whether the collision guard let the sequence's command through or replaced it.
    pub guard: GuardVerdict,
}

/// The controller state between cycles.
#[derive(Debug, Clone)]
pub struct Mppi {
    config: MppiConfig,
    limits: RobotLimits,
    geometry: PushGeometry,
    nominal: Vec<[f64; 2]>,
    rng: Pcg64Mcg,
    noise: Vec<f64>,
    controls: Vec<f32>,
    /// The noise of the last [`sample`](Self::sample) (its seed drawn from `rng`).
    cycle_noise: NoiseSpec,
    corridor: Option<Arc<CorridorField>>,
    /// The limits of the last [`sample`](Self::sample), which its update clamps to as well.
    cycle_limits: RobotLimits,
    /// Samples the cycles draw now (at most `config.samples`; fewer when a deadline asks).
    samples: usize,
    /// The cycle fixed by the last [`plan_sample`](Self::plan_sample) has been drawn.
    drawn: bool,
    /// Samples the last planned cycle draws.
    planned: usize,
    /// The next cycle's noise, drawn ahead in idle time ([`draw_ahead`](Self::draw_ahead)).
    ahead: Option<DrawnNoise>,
    /// The robot and the box the last planned cycle starts from (what the collision guard
    /// checks the command from).
    cycle_start: Option<(RobotState, ObjectState)>,
}

impl Mppi {
    /// A controller at rest (zero nominal sequence) for a robot with these limits pushing a box,
    /// both of this geometry (the world's: [`push_models::world::WorldConfig::push_geometry`]).
    pub fn new(config: MppiConfig, limits: RobotLimits, geometry: PushGeometry) -> Self {
        let n = config.samples * config.horizon;
        Mppi {
            config,
            limits,
            geometry,
            nominal: vec![[0.0, 0.0]; config.horizon],
            rng: Pcg64Mcg::seed_from_u64(config.seed ^ 0x6d70_7069),
            noise: vec![0.0; n * 2],
            controls: vec![0.0; n * 2],
            cycle_noise: NoiseSpec {
                std: [0.0, 0.0],
                correlation: 0.0,
                generator: Pcg64Mcg::seed_from_u64(config.seed ^ 0x6d70_7069),
            },
            corridor: None,
            cycle_limits: limits,
            samples: config.samples,
            drawn: true,
            planned: config.samples,
            ahead: None,
            cycle_start: None,
        }
    }

    /// Samples K the next cycles draw: at most the configured K, at least 1 (anytime MPPI: a
    /// cycle that would overrun its deadline draws fewer).
    pub fn set_samples(&mut self, k: usize) {
        self.samples = k.clamp(1, self.config.samples);
    }

    /// Samples K the cycles draw now.
    pub fn samples(&self) -> usize {
        self.samples
    }

    /// Keeps only the first `k` of the samples just drawn for this cycle's rollout and update
    /// (a late cycle's fallback rolls out fewer; sample 0, the nominal sequence, always stays).
    pub fn truncate_cycle(&mut self, k: usize) {
        self.draw_planned();
        self.samples = k.clamp(1, self.samples);
    }

    /// The pushing corridor the clutter terms use (Eq 4.16–4.18); `None`: open space.
    pub fn set_corridor(&mut self, corridor: Option<Arc<CorridorField>>) {
        self.corridor = corridor;
    }

    /// The corridor in use.
    pub fn corridor(&self) -> Option<&Arc<CorridorField>> {
        self.corridor.as_ref()
    }

    /// Settings.
    pub fn config(&self) -> &MppiConfig {
        &self.config
    }

    /// The limits samples are clamped to when the robot at `robot` pushes the box at `object`
    /// towards `goal`: the robot's, slower while a corridor is set, the slowest where the corridor
    /// is narrow near the box or turns ahead of it; in open space no faster than lets the box
    /// curve onto the goal ([`open_turn_speed_limit`]). For an object that rolls
    /// (`approach_deceleration` > 0), no faster than it can be brought to rest nearest the goal
    /// ([`approach_speed_limit`]), and no slower than the robot's speed less what the object
    /// loses by itself in a period, so that it does not roll off ahead.
    pub fn sampling_limits(
        &self,
        robot: &RobotState,
        object: &ObjectState,
        goal: [f64; 2],
    ) -> RobotLimits {
        let c = &self.config;
        let top = match self.corridor.as_deref() {
            Some(f) => self.corridor_top_speed(f, object),
            None => {
                open_turn_speed_limit(&object.pose, goal, c.open_turn_rate).max(c.open_turn_v_min)
            }
        };
        let mut limits = with_top_speed(self.limits, top);
        let a = c.approach_deceleration;
        if a > 0.0 {
            let approach =
                approach_speed_limit(distance_to_go_along_heading(&object.pose, goal), a);
            limits = with_top_speed(limits, approach);
            let keep_up = robot.v - a * c.dt;
            limits.v_min = limits.v_min.max(keep_up.min(limits.v_max));
        }
        limits
    }

    /// The top speed in the corridor `f` near the box at `object`: slower where it is narrow or
    /// turns ahead.
    fn corridor_top_speed(&self, f: &CorridorField, object: &ObjectState) -> f64 {
        let c = &self.config;
        let (x, y) = (object.pose.x, object.pose.y);
        let [behind, ahead] = c.corridor_speed_window;
        let roomy = corridor_speed_limit(
            f.narrowest_radius(x, y, behind, ahead),
            c.corridor_radius_narrow_open,
            c.corridor_v_max,
            c.corridor_v_max_open,
        );
        // The turn still to make: the box's heading against the path's at its nearest point (a box
        // that lags behind a corner still has to turn) and the path's turns ahead.
        let turning = f.heading_error(x, y, object.pose.theta) + f.turning_ahead(x, y, ahead);
        let turn = corridor_turn_speed_limit(turning, ahead, c.corridor_turn_rate);
        roomy.min(turn.max(c.corridor_v_max))
    }

    /// Rollout shape for a backend.
    pub fn spec(&self, substeps: usize) -> RolloutSpec {
        RolloutSpec {
            samples: self.samples,
            horizon: self.config.horizon,
            dt: self.config.dt,
            substeps,
            limits: self.limits,
        }
    }

    /// Clears the warm start and restarts the noise stream from the seed (new episode), so an
    /// episode's commands depend on its seed and states only, not on what ran before it.
    pub fn reset(&mut self) {
        self.nominal.iter_mut().for_each(|u| *u = [0.0, 0.0]);
        self.rng = Pcg64Mcg::seed_from_u64(self.config.seed ^ 0x6d70_7069);
    }

    /// Draws the K × T perturbed, clamped control sequences (Eq 4.4) for a cycle that starts with
    /// the robot at `robot` and the box at `object` on its way to `goal` and returns them
    /// (K × T × 2, [v, ω]); the clamped noise and the limits are kept for
    /// [`update`](Self::update). The cycle's noise is fixed by the state of the
    /// controller's generator as the draw begins ([`noise`](Self::noise)), so a model server given
    /// that state draws the same controls. [`plan_sample`](Self::plan_sample) then
    /// [`draw`](Self::draw) is the same in two steps.
    pub fn sample(&mut self, robot: &RobotState, object: &ObjectState, goal: [f64; 2]) -> &[f32] {
        self.plan_sample(robot, object, goal);
        self.draw()
    }

    /// Fixes the next cycle's noise and sampling limits ([`noise`](Self::noise),
    /// [`nominal`](Self::nominal), [`cycle_limits`](Self::cycle_limits): all a model server needs
    /// to draw the cycle's samples itself) without drawing them yet, so that a controller can
    /// send its query first and draw while the server computes. The draw comes with the next
    /// [`draw`](Self::draw), [`update`](Self::update), [`apply`](Self::apply) or
    /// [`truncate_cycle`](Self::truncate_cycle) (a cycle planned and never drawn is drawn before
    /// the next is planned, so the noise stream is the same either way).
    pub fn plan_sample(&mut self, robot: &RobotState, object: &ObjectState, goal: [f64; 2]) {
        self.draw_planned();
        self.cycle_limits = self.sampling_limits(robot, object, goal);
        self.cycle_start = Some((*robot, *object));
        self.cycle_noise = self.next_noise();
        self.planned = self.samples;
        self.drawn = false;
    }

    /// The noise the next planned cycle will draw from (the generator as it is now).
    fn next_noise(&self) -> NoiseSpec {
        NoiseSpec {
            std: [
                self.config.sigma[0].max(0.0).sqrt(),
                self.config.sigma[1].max(0.0).sqrt(),
            ],
            correlation: self.config.noise_correlation,
            generator: self.rng.clone(),
        }
    }

    /// Draws the next cycle's noise now, for K samples as [`samples`](Self::samples) says
    /// (the generator's work of Eq 4.4, without the nominal sequence and the limits, which the
    /// cycle's own state fixes), so that the cycle's draw only adds and clamps. Meant for the
    /// idle time after a cycle's command is out: the samples are the same with or without it.
    /// A draw ahead that no longer fits the next cycle (K changed, the noise restarted) is
    /// dropped and that cycle draws as usual. Nothing happens while a planned cycle is not drawn.
    pub fn draw_ahead(&mut self) {
        if !self.drawn {
            return;
        }
        let spec = self.next_noise();
        let (k, t) = (self.samples, self.config.horizon);
        if !self.ahead.as_ref().is_some_and(|a| a.is_for(&spec, k, t)) {
            self.ahead = Some(draw_noise(&spec, k, t));
        }
    }

    /// Draws the samples of the cycle fixed by [`plan_sample`](Self::plan_sample) (nothing when
    /// they are drawn already) and returns them (K × T × 2).
    pub fn draw(&mut self) -> &[f32] {
        self.draw_planned();
        self.sampled()
    }

    /// Draws the planned cycle's samples if they are not drawn yet, as many as it was planned
    /// with.
    fn draw_planned(&mut self) {
        if self.drawn {
            return;
        }
        self.rng = perturbed_controls_with(
            self.ahead.take(),
            &self.nominal,
            &self.cycle_noise,
            &self.cycle_limits,
            self.planned,
            &mut self.controls,
            Some(&mut self.noise),
        );
        self.drawn = true;
    }

    /// The noise of the last [`sample`](Self::sample).
    pub fn noise(&self) -> &NoiseSpec {
        &self.cycle_noise
    }

    /// The nominal sequence ū the samples perturb (T × [v, ω]).
    pub fn nominal(&self) -> &[[f64; 2]] {
        &self.nominal
    }

    /// The limits the last [`sample`](Self::sample) clamped to.
    pub fn cycle_limits(&self) -> RobotLimits {
        self.cycle_limits
    }

    /// What this controller's costs measure against for `goal`.
    pub fn scoring_context(&self, goal: [f64; 2]) -> ScoringContext {
        self.scoring_context_with(goal, self.corridor.clone())
    }

    /// The scoring context of `goal` with `corridor` in place of the current one (one that is
    /// about to be used: sent to the model server ahead of the cycles).
    pub fn scoring_context_with(
        &self,
        goal: [f64; 2],
        corridor: Option<Arc<CorridorField>>,
    ) -> ScoringContext {
        ScoringContext {
            weights: self.config.weights,
            geometry: self.geometry,
            goal,
            corridor,
        }
    }

    /// Every how many samples the diagnostics show a trajectory (K / 8).
    pub fn shown_stride(&self) -> usize {
        (self.samples / 8).max(1)
    }

    /// The controls of the last [`sample`](Self::sample) or [`draw`](Self::draw) (K × T × 2).
    pub fn sampled(&self) -> &[f32] {
        debug_assert!(
            self.drawn,
            "a planned cycle's samples are read before its draw"
        );
        &self.controls[..self.samples * self.config.horizon * 2]
    }

    /// Scores the rollouts of the sampled controls (Eq 4.8–4.15), updates the sequence (Eq 4.7),
    /// shifts it for the next cycle and returns the command to execute now.
    pub fn update(
        &mut self,
        start_object: &ObjectState,
        rollout: &RolloutOutput,
        goal: [f64; 2],
    ) -> CycleReport {
        self.draw_planned();
        let scores = self.score(start_object, rollout, goal);
        self.apply(scores)
    }

    /// Scores the rollouts of this cycle's samples (what a model server does for a controller
    /// that asks it to).
    pub fn score(
        &self,
        start_object: &ObjectState,
        rollout: &RolloutOutput,
        goal: [f64; 2],
    ) -> Scores {
        score_rollouts(
            &self.scoring_context(goal),
            start_object,
            self.sampled(),
            rollout,
            self.samples,
            self.config.horizon,
            self.shown_stride(),
        )
    }

    /// Updates the sequence from this cycle's scores (Eq 4.7: importance weights with the minimum
    /// cost subtracted), shifts it for the next cycle and returns the command to execute now.
    /// `scores` holds one cost per sample of this cycle.
    pub fn apply(&mut self, scores: Scores) -> CycleReport {
        self.draw_planned();
        let (k, t) = (self.samples.min(scores.costs.len()), self.config.horizon);
        let min_cost = scores.min_cost();
        let lambda = self.config.lambda.max(1e-9);
        let mut weights: Vec<f64> = scores.costs[..k]
            .iter()
            .map(|c| (-(c - min_cost) / lambda).exp())
            .collect();
        let total: f64 = weights.iter().sum();
        weights.iter_mut().for_each(|x| *x /= total);
        let effective_samples = 1.0 / weights.iter().map(|x| x * x).sum::<f64>();
        let limits = self.cycle_limits;
        for j in 0..t {
            let (mut dv, mut dw) = (0.0, 0.0);
            for (i, wi) in weights.iter().enumerate() {
                dv += wi * self.noise[(i * t + j) * 2];
                dw += wi * self.noise[(i * t + j) * 2 + 1];
            }
            let u = limits.clamp_command(UnicycleCommand::new(
                self.nominal[j][0] + dv,
                self.nominal[j][1] + dw,
            ));
            self.nominal[j] = [u.v, u.omega];
        }
        let sequence_command = UnicycleCommand::new(self.nominal[0][0], self.nominal[0][1]);
        let (command, guard) = self.guarded(sequence_command, scores.best);
        // Warm start: shift by one step, repeat the last control.
        self.nominal.rotate_left(1);
        if let Some(last) = self.nominal.len().checked_sub(2).map(|i| self.nominal[i]) {
            if let Some(end) = self.nominal.last_mut() {
                *end = last;
            }
        }
        CycleReport {
            command,
            min_cost,
            effective_samples,
            terms: scores.terms,
            best_sample: scores.best,
            v_max: limits.v_max,
            trajectories: scores.trajectories,
            guard,
        }
    }

    /// `command` as the collision guard lets it out from the cycle's start
    /// ([`crate::collision_guard`]), with the first control of sample `best` as the fallback; as
    /// it is where there is no corridor with a clearance grid.
    fn guarded(&self, command: UnicycleCommand, best: usize) -> (UnicycleCommand, GuardVerdict) {
        let (Some(field), Some((robot, object))) = (self.corridor.as_deref(), self.cycle_start)
        else {
            return (command, GuardVerdict::Clear);
        };
        if !self.config.collision_guard || field.clearance.is_empty() {
            return (command, GuardVerdict::Clear);
        }
        let i = best * self.config.horizon * 2;
        let fallback = match self.controls.get(i..i + 2) {
            Some(u) => UnicycleCommand::new(u[0] as f64, u[1] as f64),
            None => UnicycleCommand::STOP,
        };
        let guard = CollisionGuard {
            field,
            geometry: &self.geometry,
            limits: &self.limits,
            dt: self.config.dt,
            clearance: self.config.guard_clearance,
        };
        guard.choose(&robot, &object, command, fallback)
    }
}

/// What every pushing controller offers, so the evaluation harness and the services swap them
/// without special cases.
pub trait Controller: Send {
    /// Method name, as in results.
    fn name(&self) -> &'static str;
    /// Forget everything episode-specific.
    fn reset(&mut self);
    /// The command for this control step.
    fn command(
        &mut self,
        robot: &RobotState,
        object: &ObjectState,
        goal: [f64; 2],
    ) -> UnicycleCommand;
    /// The pushing corridor to stay in (`None`: open space).
    fn set_corridor(&mut self, corridor: Option<Arc<CorridorField>>);
    /// What the last [`command`](Self::command) decided, for traces (controllers without cost
    /// terms: `None`).
    fn last_report(&self) -> Option<&CycleReport> {
        None
    }
}

/// MPPI with an in-process ensemble as a [`Controller`].
pub struct MppiController<'a> {
    /// The controller.
    pub mppi: Mppi,
    /// The model, packed for inference.
    pub predictor: &'a push_models::inference::Predictor,
    /// Kinematic substeps.
    pub substeps: usize,
    /// The last cycle's report.
    pub last: Option<CycleReport>,
}

impl Controller for MppiController<'_> {
    fn name(&self) -> &'static str {
        "mppi"
    }
    fn reset(&mut self) {
        self.mppi.reset();
    }
    fn set_corridor(&mut self, corridor: Option<Arc<CorridorField>>) {
        self.mppi.set_corridor(corridor);
    }
    fn command(
        &mut self,
        robot: &RobotState,
        object: &ObjectState,
        goal: [f64; 2],
    ) -> UnicycleCommand {
        let report = plan_in_process(
            &mut self.mppi,
            self.predictor,
            robot,
            object,
            goal,
            self.substeps,
        )
        .0;
        // As the service after its command: the next cycle's noise in the idle time.
        self.mppi.draw_ahead();
        let command = report.command;
        self.last = Some(report);
        command
    }
    fn last_report(&self) -> Option<&CycleReport> {
        self.last.as_ref()
    }
}

/// Runs `sample → rollout → update` with an in-process backend.
pub fn plan_in_process(
    mppi: &mut Mppi,
    predictor: &push_models::inference::Predictor,
    robot: &RobotState,
    object: &ObjectState,
    goal: [f64; 2],
    substeps: usize,
) -> (CycleReport, RolloutOutput) {
    let spec = mppi.spec(substeps);
    let controls = mppi.sample(robot, object, goal).to_vec();
    let out = push_models::rollout::rollout(predictor, robot, object, &controls, &spec);
    let report = mppi.update(object, &out, goal);
    (report, out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use push_models::Pose2;

    /// MPPI with `config`, the default robot's limits and the default push geometry.
    fn mppi_with(config: MppiConfig) -> Mppi {
        Mppi::new(config, RobotLimits::default(), PushGeometry::default())
    }

    #[test]
    fn corridor_speed_limit_runs_from_the_narrow_to_the_open_speed() {
        let radii = [0.8, 1.0];
        assert_eq!(corridor_speed_limit(0.5, radii, 0.3, 0.5), 0.3);
        assert_eq!(corridor_speed_limit(0.8, radii, 0.3, 0.5), 0.3);
        assert!((corridor_speed_limit(0.9, radii, 0.3, 0.5) - 0.4).abs() < 1e-12);
        assert_eq!(corridor_speed_limit(1.0, radii, 0.3, 0.5), 0.5);
        assert_eq!(corridor_speed_limit(f64::INFINITY, radii, 0.3, 0.5), 0.5);
        // One radius for both: a step.
        assert_eq!(corridor_speed_limit(0.79, [0.8, 0.8], 0.3, 0.5), 0.3);
        assert_eq!(corridor_speed_limit(0.8, [0.8, 0.8], 0.3, 0.5), 0.5);
    }

    #[test]
    fn the_turn_speed_limit_falls_with_the_turn_ahead() {
        assert_eq!(
            corridor_turn_speed_limit(0.0, 1.5, 0.3),
            f64::INFINITY,
            "straight"
        );
        assert_eq!(
            corridor_turn_speed_limit(1.0, 1.5, 0.0),
            f64::INFINITY,
            "no turn rate"
        );
        assert!(
            (corridor_turn_speed_limit(1.5, 1.5, 0.3) - 0.3).abs() < 1e-12,
            "1.5 rad in 1.5 m at 0.3 rad/s"
        );
        assert!((corridor_turn_speed_limit(0.75, 1.5, 0.3) - 0.6).abs() < 1e-12);
    }

    #[test]
    fn samples_are_slower_before_a_corner_and_while_the_box_lags_behind_it() {
        let g = push_models::grid::GridGeometry {
            resolution: 0.05,
            width: 160,
            height: 160,
            origin: [-1.0, -1.0],
        };
        let mut points =
            push_models::corridor::resample_path(&[[0.0, 0.0], [3.0, 0.0], [3.0, 3.0]], 0.1);
        points.iter_mut().for_each(|p| p.radius = 2.0);
        let config = MppiConfig {
            samples: 64,
            corridor_turn_rate: 0.3,
            ..MppiConfig::default()
        };
        let mut mppi = Mppi::new(
            config,
            RobotLimits {
                v_max: 1.0,
                ..RobotLimits::default()
            },
            PushGeometry::default(),
        );
        mppi.set_corridor(Some(Arc::new(CorridorField::new(g, points, 2.0))));
        let at = |x: f64, y: f64, theta: f64| ObjectState {
            pose: Pose2::new(x, y, theta),
            ..ObjectState::default()
        };
        let v_max = |mppi: &Mppi, o: ObjectState| {
            mppi.sampling_limits(&RobotState::default(), &o, [6.0, 0.0])
                .v_max
        };
        assert!(
            (v_max(&mppi, at(0.5, 0.0, 0.0)) - 0.5).abs() < 1e-9,
            "straight and roomy: the open speed"
        );
        let corner = v_max(&mppi, at(2.5, 0.0, 0.0));
        assert!(corner < 0.32, "a 90° corner 0.5 m ahead: {corner}");
        assert!(
            (v_max(&mppi, at(3.0, 1.5, std::f64::consts::FRAC_PI_2)) - 0.5).abs() < 1e-9,
            "past the corner, turned"
        );
        let lagging = v_max(&mppi, at(3.0, 1.5, 0.3));
        assert!(
            lagging < 0.4,
            "past the corner but not turned yet: {lagging}"
        );
        // The sampled speeds keep to the limit.
        assert!(fastest_sample(&mut mppi, 2.5) <= corner + 1e-6);
    }

    #[test]
    fn the_open_turn_limit_is_the_speed_that_curves_the_box_onto_the_goal() {
        let rate = 0.3;
        let at = |theta: f64| Pose2::new(0.0, 0.0, theta);
        assert_eq!(
            open_turn_speed_limit(&at(0.0), [2.0, 0.0], rate),
            f64::INFINITY,
            "straight ahead"
        );
        assert_eq!(
            open_turn_speed_limit(&at(0.5), [2.0, 0.0], 0.0),
            f64::INFINITY,
            "off"
        );
        // 30° off over 2 m: the arc turns by 60° over 2 m × (π/6) / sin(π/6) = 2.094 m, which at
        // 0.3 rad/s takes 3.49 s: 0.6 m/s.
        let v = open_turn_speed_limit(&at(std::f64::consts::FRAC_PI_6), [2.0, 0.0], rate);
        assert!((v - 0.6).abs() < 1e-12, "{v}");
        // Either side alike; nearer, slower.
        let left = open_turn_speed_limit(&at(-0.4), [1.0, 0.0], rate);
        let right = open_turn_speed_limit(&at(0.4), [1.0, 0.0], rate);
        assert!((left - right).abs() < 1e-12 && left < v);
        // Beside or behind the box: r c / 2.
        let beside = open_turn_speed_limit(&at(0.0), [0.0, 1.0], rate);
        let behind = open_turn_speed_limit(&at(0.0), [-1.0, 0.01], rate);
        assert!((beside - 0.15).abs() < 1e-12, "{beside}");
        assert!(
            (behind - 0.3 * 1.0f64.hypot(0.01) / 2.0).abs() < 1e-12,
            "{behind}"
        );
    }

    #[test]
    fn open_space_samples_slow_down_while_the_goal_is_off_the_box_heading() {
        let mut mppi = mppi_with(MppiConfig {
            samples: 64,
            open_turn_rate: 0.3,
            ..MppiConfig::default()
        });
        let box_at = |theta: f64| ObjectState {
            pose: Pose2::new(0.0, 0.0, theta),
            ..ObjectState::default()
        };
        let v_max = |mppi: &Mppi, theta: f64, goal: [f64; 2]| {
            mppi.sampling_limits(&RobotState::default(), &box_at(theta), goal)
                .v_max
        };
        let full = RobotLimits::default().v_max;
        assert_eq!(v_max(&mppi, 0.0, [3.0, 0.0]), full, "lined up");
        assert_eq!(v_max(&mppi, 0.5, [3.0, 0.0]), full, "far: time to turn");
        // (2, 1) from a box turned 15° the other way, 0.8 m short: 0.3 · 0.8 / (2 sin 49°).
        let near = v_max(&mppi, -0.26, [0.5, 0.6]);
        assert!((0.3..0.4).contains(&near), "{near}");
        assert_eq!(v_max(&mppi, 0.0, [0.0, 0.3]), 0.3, "never below the floor");
        // The samples keep to it.
        let fastest = mppi
            .sample(&RobotState::default(), &box_at(-0.26), [0.5, 0.6])
            .chunks(2)
            .map(|u| u[0] as f64)
            .fold(f64::NEG_INFINITY, f64::max);
        assert!(fastest <= near + 1e-6, "{fastest} against {near}");
        // 0 turns it off.
        let off = mppi_with(MppiConfig {
            samples: 64,
            open_turn_rate: 0.0,
            ..MppiConfig::default()
        });
        assert_eq!(v_max(&off, 0.0, [0.0, 0.3]), full);
        assert!(MppiConfig {
            open_turn_rate: f64::NAN,
            ..MppiConfig::default()
        }
        .validate()
        .is_err());
    }

    #[test]
    fn a_bumper_margin_outside_0_to_90_degrees_is_refused() {
        let with = |m: f64| MppiConfig {
            weights: CostWeights {
                bumper_angle_margin_deg: m,
                ..CostWeights::default()
            },
            ..MppiConfig::default()
        };
        assert!(with(0.0).validate().is_ok());
        assert!(with(4.0).validate().is_ok());
        for bad in [-1.0, 91.0, f64::NAN, f64::INFINITY] {
            assert!(with(bad).validate().is_err(), "{bad}");
        }
    }

    #[test]
    fn the_approach_limit_is_the_speed_an_object_that_rolls_can_stop_from() {
        assert_eq!(approach_speed_limit(2.0, 0.0), f64::INFINITY, "off");
        assert!((approach_speed_limit(0.5, 0.09) - 0.3).abs() < 1e-12);
        assert_eq!(approach_speed_limit(-0.2, 0.09), 0.0, "past the point");
        // Along the heading: a goal 1 m ahead and 1 m to the side is 1 m to go; behind, negative.
        let p = Pose2::new(1.0, 1.0, std::f64::consts::FRAC_PI_2);
        assert!((distance_to_go_along_heading(&p, [0.0, 2.0]) - 1.0).abs() < 1e-12);
        assert!((distance_to_go_along_heading(&p, [1.0, 0.5]) + 0.5).abs() < 1e-12);
    }

    #[test]
    fn samples_slow_down_so_that_an_object_that_rolls_stops_at_the_goal() {
        let at = |x: f64| ObjectState {
            pose: Pose2::new(x, 0.0, 0.0),
            ..ObjectState::default()
        };
        let moving = |v: f64| RobotState {
            v,
            ..RobotState::default()
        };
        let goal = [3.0, 0.5];
        let rolling = MppiConfig {
            samples: 64,
            approach_deceleration: 0.08,
            ..MppiConfig::default()
        };
        let mut mppi = mppi_with(rolling);
        let rest = RobotState::default();
        // Far from the goal: the robot's limit; 0.4 m to go: √(2 · 0.08 · 0.4) = 0.253 m/s.
        let far = mppi.sampling_limits(&rest, &at(0.0), goal);
        assert_eq!((far.v_min, far.v_max), (0.0, 0.5));
        let near = mppi.sampling_limits(&rest, &at(2.6), goal).v_max;
        assert!((near - 0.064f64.sqrt()).abs() < 1e-12, "{near}");
        // Past the point nearest the goal: stand still.
        assert_eq!(mppi.sampling_limits(&rest, &at(3.1), goal).v_max, 0.0);
        // At speed the robot slows no faster than the object does by itself (0.008 m/s a period),
        // and never above the approach limit.
        let cruising = mppi.sampling_limits(&moving(0.4), &at(0.0), goal);
        assert!((cruising.v_min - 0.392).abs() < 1e-12, "{cruising:?}");
        let late = mppi.sampling_limits(&moving(0.4), &at(2.6), goal);
        assert_eq!(late.v_min, late.v_max);
        let samples: Vec<f64> = mppi
            .sample(&moving(0.25), &at(2.6), goal)
            .chunks(2)
            .map(|u| u[0] as f64)
            .collect();
        assert!(samples
            .iter()
            .all(|v| *v <= near + 1e-6 && *v >= 0.242 - 1e-6));
        assert_eq!(mppi.cycle_limits().v_max, near, "what the update clamps to");
        // A box (off; and without the open-space turn limit, which a box past its goal meets):
        // the robot's limit wherever it is and however fast it goes.
        let mut boxed = mppi_with(MppiConfig {
            open_turn_rate: 0.0,
            ..MppiConfig::default()
        });
        assert_eq!(
            boxed.sampling_limits(&moving(0.4), &at(3.1), goal),
            RobotLimits::default()
        );
        boxed.sample(&moving(0.4), &at(3.1), goal);
        assert_eq!(boxed.cycle_limits(), RobotLimits::default());
    }

    /// A straight corridor along y = 0 from x = 0 to x = 6 whose circles have radius 2 m up to
    /// x = 3 and `passage` m beyond.
    fn corridor(passage: f64) -> Arc<CorridorField> {
        let g = push_models::grid::GridGeometry {
            resolution: 0.05,
            width: 200,
            height: 120,
            origin: [-1.0, -3.0],
        };
        let mut points = push_models::corridor::resample_path(&[[0.0, 0.0], [6.0, 0.0]], 0.1);
        points
            .iter_mut()
            .for_each(|p| p.radius = if p.x < 3.0 { 2.0 } else { passage });
        Arc::new(CorridorField::new(g, points, 2.0))
    }

    fn fastest_sample(mppi: &mut Mppi, x: f64) -> f64 {
        let object = ObjectState {
            pose: Pose2::new(x, 0.0, 0.0),
            ..ObjectState::default()
        };
        mppi.sample(&RobotState::default(), &object, [6.0, 0.0])
            .chunks(2)
            .map(|u| u[0] as f64)
            .fold(f64::NEG_INFINITY, f64::max)
    }

    #[test]
    fn samples_are_slower_where_the_corridor_ahead_of_the_box_is_narrow() {
        let limits = RobotLimits {
            v_max: 1.0,
            ..RobotLimits::default()
        };
        let mut mppi = Mppi::new(
            MppiConfig {
                samples: 64,
                ..MppiConfig::default()
            },
            limits,
            PushGeometry::default(),
        );
        let open_space = fastest_sample(&mut mppi, 0.5);
        assert!(
            open_space > 0.5,
            "no corridor: the robot's limit ({open_space})"
        );
        mppi.set_corridor(Some(corridor(0.6)));
        let roomy = fastest_sample(&mut mppi, 0.5);
        assert!(
            roomy > 0.45 && roomy <= 0.5 + 1e-6,
            "2 m circles 2.5 m ahead and beyond: {roomy}"
        );
        let before_the_passage = fastest_sample(&mut mppi, 2.0);
        assert!(
            before_the_passage <= 0.3 + 1e-6,
            "a 0.6 m passage 1 m ahead: {before_the_passage}"
        );
        let in_the_passage = fastest_sample(&mut mppi, 4.0);
        assert!(
            in_the_passage <= 0.3 + 1e-6,
            "in the passage: {in_the_passage}"
        );
        mppi.set_corridor(Some(corridor(0.9)));
        let half_way = fastest_sample(&mut mppi, 4.0);
        assert!(
            half_way > 0.35 && half_way <= 0.4 + 1e-6,
            "0.9 m: half way between the speeds ({half_way})"
        );
    }

    #[test]
    fn a_cycle_planned_then_drawn_is_the_cycle_sampled_at_once() {
        let config = MppiConfig {
            samples: 64,
            horizon: 10,
            ..MppiConfig::default()
        };
        let robot = RobotState::default();
        let object = ObjectState {
            pose: Pose2::new(0.3, 0.05, 0.1),
            ..ObjectState::default()
        };
        let goal = [3.0, 1.0];
        let scores = |m: &Mppi| Scores {
            costs: (0..m.samples()).map(|i| (i % 7) as f64).collect(),
            ..Scores::default()
        };
        let (mut at_once, mut planned, mut skipped) =
            (mppi_with(config), mppi_with(config), mppi_with(config));
        // K changes between cycles, as the deadline makes it (growing back is what a live
        // controller does after a slow cycle).
        for (cycle, k) in [64, 16, 48, 64].into_iter().enumerate() {
            at_once.set_samples(k);
            planned.set_samples(k);
            let drawn = at_once.sample(&robot, &object, goal).to_vec();
            planned.plan_sample(&robot, &object, goal);
            // What the query carries is fixed before the draw.
            assert_eq!(planned.noise().generator, at_once.noise().generator);
            assert_eq!(planned.cycle_limits(), at_once.cycle_limits());
            assert_eq!(planned.nominal(), at_once.nominal());
            assert_eq!(planned.draw(), &drawn[..], "cycle {cycle}");
            let (a, b) = (
                at_once.apply(scores(&at_once)),
                planned.apply(scores(&planned)),
            );
            assert_eq!(a.command, b.command);
        }
        // A cycle planned and never drawn is drawn before the next is planned, and one that is
        // applied without an explicit draw draws on the way: the noise stream is the same.
        skipped.plan_sample(&robot, &object, goal);
        skipped.plan_sample(&robot, &object, goal);
        let mut reference = mppi_with(config);
        reference.sample(&robot, &object, goal);
        let second = reference.sample(&robot, &object, goal).to_vec();
        let applied = skipped.apply(scores(&skipped));
        assert_eq!(skipped.sampled(), &second[..]);
        assert_eq!(applied.command, reference.apply(scores(&reference)).command);
    }

    #[test]
    fn noise_drawn_ahead_gives_the_samples_drawn_in_the_cycle() {
        let config = MppiConfig {
            samples: 64,
            horizon: 12,
            noise_correlation: 0.6,
            ..MppiConfig::default()
        };
        let robot = RobotState {
            v: 0.3,
            ..RobotState::default()
        };
        let goal = [3.0, 1.0];
        let scores = |m: &Mppi| Scores {
            costs: (0..m.samples()).map(|i| ((i * 5) % 11) as f64).collect(),
            ..Scores::default()
        };
        let (mut plain, mut ahead) = (mppi_with(config), mppi_with(config));
        // The box moves, so the limits and the nominal change between cycles; K changes after
        // a draw ahead (cycles 2, 4 and 7: drawn for the K before, the draw ahead is dropped);
        // the episode restarts (cycle 6) after a draw ahead.
        let ks = [64, 64, 20, 20, 40, 40, 40, 64];
        for (cycle, &k) in ks.iter().enumerate() {
            let object = ObjectState {
                pose: Pose2::new(0.3 + 0.05 * cycle as f64, 0.02, 0.1),
                ..ObjectState::default()
            };
            if cycle == 6 {
                plain.reset();
                ahead.reset();
            }
            plain.set_samples(k);
            ahead.set_samples(k);
            let drawn = plain.sample(&robot, &object, goal).to_vec();
            let samples = ahead.sample(&robot, &object, goal).to_vec();
            assert_eq!(samples, drawn, "cycle {cycle}");
            let (a, b) = (plain.apply(scores(&plain)), ahead.apply(scores(&ahead)));
            assert_eq!(a.command, b.command, "cycle {cycle}");
            assert_eq!(plain.nominal(), ahead.nominal(), "cycle {cycle}");
            // The controller's idle time: the next cycle's noise, for the K it draws now (cycle
            // 3 draws ahead for 20 and cycle 4 then plans with 40).
            ahead.draw_ahead();
            let next = ahead.ahead.as_ref().expect("drawn ahead");
            assert!(next.is_for(&ahead.next_noise(), k, 12));
        }
        // A draw ahead is used, not redrawn: drawing ahead twice keeps the first draw, and a
        // planned cycle that is not drawn yet draws nothing ahead.
        ahead.draw_ahead();
        let first = ahead.ahead.clone();
        ahead.draw_ahead();
        assert_eq!(ahead.ahead, first);
        ahead.plan_sample(&robot, &ObjectState::default(), goal);
        ahead.draw_ahead();
        assert!(ahead
            .ahead
            .as_ref()
            .is_some_and(|a| a.is_for(ahead.noise(), 64, 12)));
    }
}
