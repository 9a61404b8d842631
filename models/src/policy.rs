//! The SAC pushing policy as data (Sec 4.2.2): Table 4.1's observation, the acceleration action
//! and how it becomes a velocity command, Eq 4.32–4.34's reward, the actor network's forward
//! pass, and the policy directory (`weights.safetensors` + `policy.json`). Training is in the
//! harness (`push_harness::sac`, candle); a test there checks that its actor and this forward
//! pass give the same action.
//!
//! Where Table 4.1 leaves the layout open, this is what we chose (the thesis names the
//! quantities and their sizes only):
//! - `Oxr,t` (6): the robot's position, heading and velocity in the object frame, Eq 3.10
//!   ([`robot_in_object_frame`]).
//! - `Ovo,t` (3): the object's velocity in its own frame, Eq 3.11.
//! - `Our,t−1` (3): the previous velocity command as a twist in the object frame,
//!   (v cos(θr − θo), v sin(θr − θo), ω): the robot's own action is the acceleration (2 values),
//!   so the three values are read as the commanded twist it produced.
//! - `Odg,t` (2): the goal's offset from the object in the object frame, divided by the start
//!   distance (the distance's two components; its norm is Eq 4.32's normalised distance).
//! - `θg,t` (1): atan2(yg − yo, xg − xo), in the world frame as the thesis defines it.
//! - `θg,t − θo,t` (1): wrapped to (−π, π].

use crate::ensemble::{f32_tensor, resolve_dir_with, ModelError};
use crate::frames::{object_velocity_in_object_frame, robot_in_object_frame, Heading};
use crate::kinematics::RobotLimits;
use crate::network::Dense;
use crate::{wrap_angle, ObjectState, RobotState, UnicycleCommand};
use nalgebra::Vector2;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// Observation size (Table 4.1).
pub const OBS_DIM: usize = 16;
/// Action size: linear and angular acceleration (Sec 4.2.2).
pub const ACT_DIM: usize = 2;
/// Name of the observation layout in policy cards.
pub const OBSERVATION_LAYOUT: &str = "table-4.1-v1: robot_in_object(x, y, theta, vx, vy, w_rel), object_velocity(vx, vy, w), previous_command_in_object(v cos, v sin, w), goal_offset_in_object / start_distance (x, y), theta_goal (world), wrap(theta_goal - theta_object)";
/// Name of the action layout in policy cards.
pub const ACTION_LAYOUT: &str =
    "accel-v1: tanh-squashed (a [m/s^2], xi [rad/s^2]) in [-1, 1], integrated over one control period and clipped to the speed limits";
/// Policy directory format version.
pub const POLICY_FORMAT_VERSION: u32 = 1;
/// The card's file name in a policy directory.
pub const POLICY_CARD: &str = "policy.json";

/// Table 4.1: the 16-value observation of the SAC policy, in the object frame (see the module
/// documentation for the layout). `start_distance` is the object's distance to the goal when the
/// episode began (never below 1 cm, so that a start at the goal stays finite).
pub fn sac_observation(
    robot: &RobotState,
    object: &ObjectState,
    goal: [f64; 2],
    start_distance: f64,
    previous: UnicycleCommand,
) -> [f32; OBS_DIM] {
    let r = robot_in_object_frame(robot, object);
    let (ovx, ovy, ow) = object_velocity_in_object_frame(object);
    let heading = Heading::of(object.pose.theta);
    let to_goal = Vector2::new(goal[0] - object.pose.x, goal[1] - object.pose.y);
    let g = heading.world_to_frame(to_goal) / start_distance.max(0.01);
    let theta_g = to_goal.y.atan2(to_goal.x);
    let (s, c) = r.theta.sin_cos();
    let values = [
        r.x,
        r.y,
        r.theta,
        r.vx,
        r.vy,
        r.omega,
        ovx,
        ovy,
        ow,
        previous.v * c,
        previous.v * s,
        previous.omega,
        g.x,
        g.y,
        theta_g,
        wrap_angle(theta_g - object.pose.theta),
    ];
    values.map(|v| if v.is_finite() { v as f32 } else { 0.0 })
}

/// Sec 4.2.2: the action is the linear and angular acceleration in [−1, 1] (m/s², rad/s²); it is
/// integrated over one control period `dt` from the previous command and clipped so that the
/// robot's speed limits are not exceeded. A non-finite action component counts as 0.
pub fn command_from_acceleration(
    previous: UnicycleCommand,
    action: [f64; ACT_DIM],
    dt: f64,
    limits: &RobotLimits,
) -> UnicycleCommand {
    let a = |x: f64| {
        if x.is_finite() {
            x.clamp(-1.0, 1.0)
        } else {
            0.0
        }
    };
    limits.clamp_command(UnicycleCommand {
        v: previous.v + a(action[0]) * dt,
        omega: previous.omega + a(action[1]) * dt,
    })
}

/// What ended a training episode (Eq 4.32–4.33), or `None` while it runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SacEnd {
    /// The object within the goal radius (0.1 m).
    Reached,
    /// Object or robot left the workspace.
    OutsideWorkspace,
    /// Object and robot lost contact.
    ContactLost,
    /// More steps than the episode may take (120).
    StepLimit,
}

impl SacEnd {
    /// The end as a word (learning-curve CSV, logs).
    pub fn as_str(self) -> &'static str {
        match self {
            SacEnd::Reached => "reached",
            SacEnd::OutsideWorkspace => "outside_workspace",
            SacEnd::ContactLost => "contact_lost",
            SacEnd::StepLimit => "step_limit",
        }
    }
}

/// The reward's constants (Eq 4.32–4.33), as the thesis set them.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RewardConfig {
    /// Goal radius, m (0.1).
    pub goal_radius: f64,
    /// Reward on reaching the goal (500).
    pub goal_reward: f64,
    /// Penalty for leaving the workspace (50).
    pub workspace_penalty: f64,
    /// Penalty for losing contact (150).
    pub contact_penalty: f64,
    /// Penalty for running out of steps (150).
    pub step_limit_penalty: f64,
    /// Steps an episode may take (120).
    pub max_steps: usize,
}

impl Default for RewardConfig {
    fn default() -> Self {
        RewardConfig {
            goal_radius: 0.1,
            goal_reward: 500.0,
            workspace_penalty: 50.0,
            contact_penalty: 150.0,
            step_limit_penalty: 150.0,
            max_steps: 120,
        }
    }
}

/// Eq 4.32's distance term: the object's distance to the goal divided by the start distance,
/// clipped to [0, 1] ("scaling it between 0 and 1", so that every start gets the same scale).
pub fn normalised_goal_distance(distance: f64, start_distance: f64) -> f64 {
    (distance / start_distance.max(0.01)).clamp(0.0, 1.0)
}

/// Eq 4.32–4.34: the reward of one step, and whether (and why) the episode ends with it.
/// `distance` is the object's distance to the goal after the step, `steps` the steps taken so
/// far including this one. The goal's reward replaces the distance term; the penalties add to it
/// (Eq 4.34). Reaching the goal wins over the step limit on the same step.
pub fn sac_reward(
    cfg: &RewardConfig,
    distance: f64,
    start_distance: f64,
    contact_lost: bool,
    outside_workspace: bool,
    steps: usize,
) -> (f64, Option<SacEnd>) {
    if distance < cfg.goal_radius {
        return (cfg.goal_reward, Some(SacEnd::Reached));
    }
    let r_goal = -normalised_goal_distance(distance, start_distance);
    if outside_workspace {
        (
            r_goal - cfg.workspace_penalty,
            Some(SacEnd::OutsideWorkspace),
        )
    } else if contact_lost {
        (r_goal - cfg.contact_penalty, Some(SacEnd::ContactLost))
    } else if steps >= cfg.max_steps {
        (r_goal - cfg.step_limit_penalty, Some(SacEnd::StepLimit))
    } else {
        (r_goal, None)
    }
}

/// SAC's actor: its hidden layers (ReLU), then a mean and a log-standard-deviation head of the
/// Gaussian that tanh squashes into the action (Eq 4.30's policy). [`Policy::action`] is its
/// deterministic action (the squashed mean, as SB3's `predict(deterministic=True)`);
/// [`Policy::sampled_action`] draws from it, as SAC acts while it learns and as SB3's `predict`
/// does by default.
#[derive(Debug, Clone, PartialEq)]
pub struct Policy {
    /// Hidden layers, ReLU after each.
    pub hidden: Vec<Dense>,
    /// Mean of the Gaussian before the tanh, `ACT_DIM` outputs.
    pub mean: Dense,
    /// Log standard deviation of the Gaussian before the tanh, `ACT_DIM` outputs.
    pub log_std: Dense,
}

/// Stable-Baselines3's bounds of the actor's log standard deviation (`LOG_STD_MIN`,
/// `LOG_STD_MAX`), which training clamps to.
pub const LOG_STD_BOUNDS: [f64; 2] = [-20.0, 2.0];

impl Policy {
    /// The last hidden layer's output for one observation.
    fn features(&self, obs: &[f32; OBS_DIM]) -> Vec<f32> {
        let mut x: Vec<f32> = obs.to_vec();
        for layer in &self.hidden {
            x = dense_forward(layer, &x);
            x.iter_mut().for_each(|v| *v = v.max(0.0));
        }
        x
    }

    /// The squashed mean action for one observation, in [−1, 1].
    pub fn action(&self, obs: &[f32; OBS_DIM]) -> [f64; ACT_DIM] {
        let mu = dense_forward(&self.mean, &self.features(obs));
        [0, 1].map(|i| (mu.get(i).copied().unwrap_or(0.0) as f64).tanh())
    }

    /// A drawn action, tanh(μ + σ ε) in [−1, 1], with ε the caller's standard-normal draw and
    /// log σ clamped to `log_std_bounds` as in training. A non-finite ε counts as 0 (the mean).
    pub fn sampled_action(
        &self,
        obs: &[f32; OBS_DIM],
        eps: [f64; ACT_DIM],
        log_std_bounds: [f64; 2],
    ) -> [f64; ACT_DIM] {
        let x = self.features(obs);
        let (mu, log_std) = (
            dense_forward(&self.mean, &x),
            dense_forward(&self.log_std, &x),
        );
        [0, 1].map(|i| {
            let m = mu.get(i).copied().unwrap_or(0.0) as f64;
            let ls = (log_std.get(i).copied().unwrap_or(0.0) as f64)
                .clamp(log_std_bounds[0], log_std_bounds[1]);
            let e = if eps[i].is_finite() { eps[i] } else { 0.0 };
            (m + ls.exp() * e).tanh()
        })
    }

    /// Hidden widths.
    pub fn widths(&self) -> Vec<usize> {
        self.hidden.iter().map(|l| l.outputs).collect()
    }

    /// Checks that the layers chain from `OBS_DIM` to `ACT_DIM` and every weight is finite.
    pub fn validate(&self) -> Result<(), String> {
        let mut inputs = OBS_DIM;
        for (i, l) in self.hidden.iter().enumerate() {
            check_dense(l, inputs, None, &format!("hidden layer {i}"))?;
            inputs = l.outputs;
        }
        check_dense(&self.mean, inputs, Some(ACT_DIM), "mean head")?;
        check_dense(&self.log_std, inputs, Some(ACT_DIM), "log_std head")
    }
}

fn check_dense(l: &Dense, inputs: usize, outputs: Option<usize>, what: &str) -> Result<(), String> {
    if l.inputs != inputs || outputs.is_some_and(|o| o != l.outputs) {
        return Err(format!(
            "{what} is {}×{}, expected {inputs}×{}",
            l.inputs,
            l.outputs,
            outputs.map_or("n".to_string(), |o| o.to_string())
        ));
    }
    if l.weight.len() != l.inputs * l.outputs || l.bias.len() != l.outputs {
        return Err(format!(
            "{what}: weight or bias length does not match its shape"
        ));
    }
    if !l.weight.iter().chain(&l.bias).all(|v| v.is_finite()) {
        return Err(format!("{what} holds a non-finite weight"));
    }
    Ok(())
}

/// y = x · W + b for one row (W row-major inputs × outputs).
fn dense_forward(layer: &Dense, x: &[f32]) -> Vec<f32> {
    let mut y = layer.bias.clone();
    for (xi, row) in x.iter().zip(layer.weight.chunks_exact(layer.outputs)) {
        for (yj, w) in y.iter_mut().zip(row) {
            *yj += xi * w;
        }
    }
    y
}

/// `policy.json`: what a policy is and how it was made.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PolicyCard {
    /// Policy name.
    pub name: String,
    /// Layout version ([`POLICY_FORMAT_VERSION`]).
    pub format_version: u32,
    /// Algorithm ("sac").
    pub algorithm: String,
    /// Observation layout ([`OBSERVATION_LAYOUT`]).
    pub observation: String,
    /// Action layout ([`ACTION_LAYOUT`]).
    pub action: String,
    /// Hidden widths of the actor.
    pub hidden: Vec<usize>,
    /// Activation of the hidden layers.
    pub activation: String,
    /// Control period the policy acts at, s.
    pub dt: f64,
    /// The reward it was trained on.
    pub reward: RewardConfig,
    /// Training hyperparameters.
    pub hyperparameters: BTreeMap<String, serde_json::Value>,
    /// Steps, wall time, steps per second, where the best policy was found.
    pub training: BTreeMap<String, serde_json::Value>,
    /// Evaluation of the kept policy.
    pub metrics: BTreeMap<String, serde_json::Value>,
}

impl PolicyCard {
    /// The log-standard-deviation bounds the policy was trained with (its hyperparameters'
    /// `log_std_bounds`), else SB3's [`LOG_STD_BOUNDS`]; bounds that are not two finite,
    /// ordered numbers also fall back to SB3's.
    pub fn log_std_bounds(&self) -> [f64; 2] {
        let read = self
            .hyperparameters
            .get("log_std_bounds")
            .and_then(|v| serde_json::from_value::<[f64; 2]>(v.clone()).ok());
        match read {
            Some([lo, hi]) if lo.is_finite() && hi.is_finite() && lo <= hi => [lo, hi],
            _ => LOG_STD_BOUNDS,
        }
    }
}

fn dense_tensors(name: &str, l: &Dense, out: &mut Vec<(String, Vec<usize>, Vec<u8>)>) {
    let bytes = |v: &[f32]| v.iter().flat_map(|x| x.to_le_bytes()).collect::<Vec<u8>>();
    out.push((
        format!("{name}.weight"),
        vec![l.inputs, l.outputs],
        bytes(&l.weight),
    ));
    out.push((format!("{name}.bias"), vec![l.outputs], bytes(&l.bias)));
}

fn io_error(path: &Path) -> impl FnOnce(std::io::Error) -> ModelError + '_ {
    move |source| ModelError::Io {
        path: path.display().to_string(),
        source,
    }
}

/// Writes `dir/weights.safetensors` (`actor.hidden<i>`, `actor.mean`, `actor.log_std`, weights
/// row-major inputs × outputs) and `dir/policy.json`.
pub fn save_policy(dir: &Path, policy: &Policy, card: &PolicyCard) -> Result<(), ModelError> {
    let mismatch = |detail: String| ModelError::Mismatch {
        path: dir.display().to_string(),
        detail,
    };
    policy.validate().map_err(mismatch)?;
    std::fs::create_dir_all(dir).map_err(io_error(dir))?;
    let mut tensors = Vec::new();
    for (i, l) in policy.hidden.iter().enumerate() {
        dense_tensors(&format!("actor.hidden{i}"), l, &mut tensors);
    }
    dense_tensors("actor.mean", &policy.mean, &mut tensors);
    dense_tensors("actor.log_std", &policy.log_std, &mut tensors);
    let views = tensors
        .iter()
        .map(|(name, shape, data)| {
            safetensors::tensor::TensorView::new(safetensors::Dtype::F32, shape.clone(), data)
                .map(|v| (name.clone(), v))
                .map_err(|e| mismatch(e.to_string()))
        })
        .collect::<Result<Vec<_>, _>>()?;
    let data = safetensors::tensor::serialize(views, None).map_err(|e| mismatch(e.to_string()))?;
    let weights = dir.join("weights.safetensors");
    std::fs::write(&weights, data).map_err(io_error(&weights))?;
    let json = serde_json::to_string_pretty(card).map_err(|e| mismatch(e.to_string()))?;
    let card_path = dir.join(POLICY_CARD);
    std::fs::write(&card_path, json).map_err(io_error(&card_path))
}

/// The policy directory `dir` names: itself, or a shipped policy of that name (as
/// [`crate::ensemble::resolve_model_dir`] finds shipped models).
pub fn resolve_policy_dir(dir: &Path) -> PathBuf {
    resolve_dir_with(dir, POLICY_CARD)
}

/// Loads a policy directory, checking the card's layouts and every tensor's type and shape.
pub fn load_policy(dir: &Path) -> Result<(Policy, PolicyCard), ModelError> {
    let dir = &resolve_policy_dir(dir);
    let card_path = dir.join(POLICY_CARD);
    let cp = card_path.display().to_string();
    let text = std::fs::read_to_string(&card_path).map_err(io_error(&card_path))?;
    let card: PolicyCard = serde_json::from_str(&text).map_err(|e| ModelError::Json {
        path: cp.clone(),
        detail: e.to_string(),
    })?;
    let mismatch = |path: &str, detail: String| ModelError::Mismatch {
        path: path.to_string(),
        detail,
    };
    if card.format_version != POLICY_FORMAT_VERSION {
        return Err(mismatch(
            &cp,
            format!(
                "format_version {} (this build reads {POLICY_FORMAT_VERSION})",
                card.format_version
            ),
        ));
    }
    if card.observation != OBSERVATION_LAYOUT || card.action != ACTION_LAYOUT {
        return Err(mismatch(
            &cp,
            format!(
                "observation or action layout differs from this build's ({:?}, {:?})",
                OBSERVATION_LAYOUT, ACTION_LAYOUT
            ),
        ));
    }
    if !(card.dt.is_finite() && card.dt > 0.0) {
        return Err(mismatch(&cp, format!("dt {} must be > 0", card.dt)));
    }
    // The SAC controller brakes within it (the end of the training episodes).
    let r = card.reward.goal_radius;
    if !(r.is_finite() && r >= 0.0) {
        return Err(mismatch(
            &cp,
            format!("reward.goal_radius {r} must be a distance ≥ 0 m"),
        ));
    }
    let wp = dir.join("weights.safetensors");
    let wps = wp.display().to_string();
    let bytes = std::fs::read(&wp).map_err(io_error(&wp))?;
    let st = safetensors::SafeTensors::deserialize(&bytes)
        .map_err(|e| mismatch(&wps, format!("not a safetensors file: {e}")))?;
    let get = |name: &str, shape: &[usize]| f32_tensor(&st, name, shape, &wps, POLICY_CARD);
    let dense = |name: &str, inputs: usize, outputs: usize| -> Result<Dense, ModelError> {
        Ok(Dense {
            inputs,
            outputs,
            weight: get(&format!("{name}.weight"), &[inputs, outputs])?,
            bias: get(&format!("{name}.bias"), &[outputs])?,
        })
    };
    let mut hidden = Vec::new();
    let mut inputs = OBS_DIM;
    for (i, &w) in card.hidden.iter().enumerate() {
        hidden.push(dense(&format!("actor.hidden{i}"), inputs, w)?);
        inputs = w;
    }
    let policy = Policy {
        hidden,
        mean: dense("actor.mean", inputs, ACT_DIM)?,
        log_std: dense("actor.log_std", inputs, ACT_DIM)?,
    };
    policy.validate().map_err(|e| mismatch(&wps, e))?;
    Ok((policy, card))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Pose2;

    fn dense(inputs: usize, outputs: usize, scale: f32) -> Dense {
        Dense {
            inputs,
            outputs,
            weight: (0..inputs * outputs)
                .map(|i| ((i * 37 % 101) as f32 / 101.0 - 0.5) * scale)
                .collect(),
            bias: (0..outputs).map(|i| i as f32 * 0.01).collect(),
        }
    }

    /// A card of this module's layouts for an actor of `hidden` widths, with nothing measured.
    fn card(hidden: Vec<usize>) -> PolicyCard {
        PolicyCard {
            name: "test".into(),
            format_version: POLICY_FORMAT_VERSION,
            algorithm: "sac".into(),
            observation: OBSERVATION_LAYOUT.into(),
            action: ACTION_LAYOUT.into(),
            hidden,
            activation: "relu".into(),
            dt: 0.1,
            reward: RewardConfig::default(),
            hyperparameters: BTreeMap::new(),
            training: BTreeMap::new(),
            metrics: BTreeMap::new(),
        }
    }

    fn policy() -> Policy {
        Policy {
            hidden: vec![dense(OBS_DIM, 8, 0.5), dense(8, 8, 0.5)],
            mean: dense(8, ACT_DIM, 0.5),
            log_std: dense(8, ACT_DIM, 0.5),
        }
    }

    #[test]
    fn a_sampled_action_is_the_mean_at_zero_noise_and_spreads_with_the_std_head() {
        let p = policy();
        let obs = [0.3f32; OBS_DIM];
        let mean = p.action(&obs);
        let at_zero = p.sampled_action(&obs, [0.0, 0.0], LOG_STD_BOUNDS);
        assert!((0..ACT_DIM).all(|i| (mean[i] - at_zero[i]).abs() < 1e-12));
        // A non-finite draw is the mean too.
        let nan = p.sampled_action(&obs, [f64::NAN, f64::INFINITY], LOG_STD_BOUNDS);
        assert!((0..ACT_DIM).all(|i| (mean[i] - nan[i]).abs() < 1e-12));
        // ε = +1 moves each component by exactly σ before the tanh, σ from the log-std head.
        let x = p.features(&obs);
        let (mu, ls) = (dense_forward(&p.mean, &x), dense_forward(&p.log_std, &x));
        let up = p.sampled_action(&obs, [1.0, -1.0], LOG_STD_BOUNDS);
        assert!((up[0] - (mu[0] as f64 + (ls[0] as f64).exp()).tanh()).abs() < 1e-6);
        assert!((up[1] - (mu[1] as f64 - (ls[1] as f64).exp()).tanh()).abs() < 1e-6);
        // Clamped bounds: σ = e^-20 leaves the mean; a huge draw saturates inside [−1, 1].
        let tight = p.sampled_action(&obs, [1.0, 1.0], [-20.0, -20.0]);
        assert!((0..ACT_DIM).all(|i| (mean[i] - tight[i]).abs() < 1e-6));
        let big = p.sampled_action(&obs, [1e6, -1e6], LOG_STD_BOUNDS);
        assert!(big[0] <= 1.0 && big[0] > 0.99 && big[1] >= -1.0 && big[1] < -0.99);
    }

    #[test]
    fn a_card_without_log_std_bounds_uses_sb3s() {
        let mut card = card(vec![8, 8]);
        assert_eq!(card.log_std_bounds(), LOG_STD_BOUNDS);
        card.hyperparameters
            .insert("log_std_bounds".into(), serde_json::json!([-5.0, 1.0]));
        assert_eq!(card.log_std_bounds(), [-5.0, 1.0]);
        card.hyperparameters
            .insert("log_std_bounds".into(), serde_json::json!([1.0, -5.0]));
        assert_eq!(card.log_std_bounds(), LOG_STD_BOUNDS);
    }

    #[test]
    fn the_observation_is_in_the_object_frame_and_rotates_with_the_scene() {
        // Box at (1, 0) heading 0, robot behind it, goal straight ahead 3 m further.
        let object = ObjectState {
            pose: Pose2::new(1.0, 0.0, 0.0),
            vx: 0.2,
            ..ObjectState::default()
        };
        let robot = RobotState {
            pose: Pose2::new(0.4, 0.1, 0.0),
            v: 0.2,
            omega: 0.1,
        };
        let prev = UnicycleCommand::new(0.3, -0.2);
        let o = sac_observation(&robot, &object, [4.0, 0.0], 3.0, prev);
        assert!((o[0] + 0.6).abs() < 1e-6 && (o[1] - 0.1).abs() < 1e-6);
        assert!((o[3] - 0.2).abs() < 1e-6 && (o[5] - 0.1).abs() < 1e-6);
        assert!((o[6] - 0.2).abs() < 1e-6);
        assert!((o[9] - 0.3).abs() < 1e-6 && (o[11] + 0.2).abs() < 1e-6);
        assert!((o[12] - 1.0).abs() < 1e-6 && o[13].abs() < 1e-6);
        assert!(o[14].abs() < 1e-6 && o[15].abs() < 1e-6);

        // The same scene turned by 90° about the origin: every object-frame value is the same;
        // only the world angle to the goal turns with it.
        let turn = |p: Pose2| Pose2::new(-p.y, p.x, p.theta + std::f64::consts::FRAC_PI_2);
        let object2 = ObjectState {
            pose: turn(object.pose),
            vx: 0.0,
            vy: 0.2,
            ..object
        };
        let robot2 = RobotState {
            pose: turn(robot.pose),
            ..robot
        };
        let o2 = sac_observation(&robot2, &object2, [0.0, 4.0], 3.0, prev);
        for i in (0..14).chain([15]) {
            assert!(
                (o[i] - o2[i]).abs() < 1e-5,
                "value {i}: {} vs {}",
                o[i],
                o2[i]
            );
        }
        assert!((o2[14] - std::f32::consts::FRAC_PI_2).abs() < 1e-6);
    }

    #[test]
    fn a_non_finite_state_gives_a_finite_observation() {
        let object = ObjectState {
            pose: Pose2::new(f64::NAN, 0.0, 0.0),
            ..ObjectState::default()
        };
        let robot = RobotState::at_rest(Pose2::new(0.0, 0.0, f64::INFINITY));
        let o = sac_observation(&robot, &object, [1.0, 0.0], 0.0, UnicycleCommand::STOP);
        assert!(o.iter().all(|v| v.is_finite()));
    }

    #[test]
    fn accelerations_integrate_and_clip_to_the_speed_limits() {
        let l = RobotLimits::default();
        let c = command_from_acceleration(UnicycleCommand::new(0.2, 0.0), [1.0, -1.0], 0.1, &l);
        assert!((c.v - 0.3).abs() < 1e-12 && (c.omega + 0.1).abs() < 1e-12);
        // Out-of-range actions count as ±1; the speed stays within [0, 0.5] and |ω| ≤ 0.5.
        let c = command_from_acceleration(UnicycleCommand::new(0.48, 0.45), [5.0, 9.0], 0.1, &l);
        assert_eq!((c.v, c.omega), (0.5, 0.5));
        let c = command_from_acceleration(UnicycleCommand::new(0.05, 0.0), [-1.0, 0.0], 0.1, &l);
        assert_eq!(c.v, 0.0);
        let c = command_from_acceleration(
            UnicycleCommand::new(0.2, 0.1),
            [f64::NAN, f64::INFINITY],
            0.1,
            &l,
        );
        assert!((c.v - 0.2).abs() < 1e-12 && (c.omega - 0.1).abs() < 1e-12);
    }

    #[test]
    fn the_reward_follows_eq_4_32_to_4_34() {
        let cfg = RewardConfig::default();
        assert_eq!(
            sac_reward(&cfg, 0.05, 3.0, false, false, 10),
            (500.0, Some(SacEnd::Reached))
        );
        // Reaching wins over the step limit on the same step.
        assert_eq!(
            sac_reward(&cfg, 0.05, 3.0, true, false, 120).1,
            Some(SacEnd::Reached)
        );
        let (r, end) = sac_reward(&cfg, 1.5, 3.0, false, false, 10);
        assert!((r + 0.5).abs() < 1e-12 && end.is_none());
        // Farther than the start: the distance term stays at −1.
        assert_eq!(sac_reward(&cfg, 9.0, 3.0, false, false, 10).0, -1.0);
        let (r, end) = sac_reward(&cfg, 1.5, 3.0, false, true, 10);
        assert!((r + 50.5).abs() < 1e-12 && end == Some(SacEnd::OutsideWorkspace));
        let (r, end) = sac_reward(&cfg, 1.5, 3.0, true, false, 10);
        assert!((r + 150.5).abs() < 1e-12 && end == Some(SacEnd::ContactLost));
        let (r, end) = sac_reward(&cfg, 1.5, 3.0, false, false, 120);
        assert!((r + 150.5).abs() < 1e-12 && end == Some(SacEnd::StepLimit));
    }

    #[test]
    fn a_saved_policy_loads_with_the_same_actions_and_bad_files_are_errors() {
        let dir = std::env::temp_dir().join(format!("push-policy-{}", std::process::id()));
        let p = policy();
        let card = card(p.widths());
        save_policy(&dir, &p, &card).unwrap();
        let (q, c) = load_policy(&dir).unwrap();
        assert_eq!(q, p);
        assert_eq!(c, card);
        let obs = [0.3f32; OBS_DIM];
        let a = q.action(&obs);
        assert!(a.iter().all(|v| v.abs() <= 1.0));
        assert_eq!(a, p.action(&obs));

        // A card that claims another width: a shape error naming the tensor.
        let wrong = PolicyCard {
            hidden: vec![8, 9],
            ..card.clone()
        };
        std::fs::write(
            dir.join(POLICY_CARD),
            serde_json::to_string(&wrong).unwrap(),
        )
        .unwrap();
        let e = load_policy(&dir).unwrap_err().to_string();
        assert!(e.contains("actor.hidden1.weight"), "{e}");
        // A negative goal radius (where the controller brakes): refused, naming the field.
        let mut negative = card.clone();
        negative.reward.goal_radius = -0.1;
        std::fs::write(
            dir.join(POLICY_CARD),
            serde_json::to_string(&negative).unwrap(),
        )
        .unwrap();
        let e = load_policy(&dir).unwrap_err().to_string();
        assert!(e.contains("reward.goal_radius"), "{e}");
        // Another observation layout: refused.
        let other = PolicyCard {
            observation: "other".into(),
            ..card
        };
        std::fs::write(
            dir.join(POLICY_CARD),
            serde_json::to_string(&other).unwrap(),
        )
        .unwrap();
        assert!(load_policy(&dir)
            .unwrap_err()
            .to_string()
            .contains("layout"));
        std::fs::write(dir.join("weights.safetensors"), b"garbage").unwrap();
        std::fs::remove_file(dir.join(POLICY_CARD)).unwrap();
        assert!(load_policy(&dir).is_err());
        std::fs::remove_dir_all(&dir).ok();
    }
}
