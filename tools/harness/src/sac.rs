//! `pushctl sac train`: Soft Actor-Critic (Sec 4.2.2, Eq 4.30–4.34) trained on our simulator,
//! with candle for the networks and their gradients.
//!
//! The algorithm is Stable-Baselines3's SAC with its defaults, which the thesis trained with:
//! - an actor (two hidden layers of 256, ReLU) with a tanh-squashed Gaussian, log-std in [−20, 2];
//! - twin Q-networks (obs ‖ action → 256 → 256 → 1) with Polyak-averaged targets (τ 0.005);
//! - automatic entropy tuning: log α from 0 (α = 1), target entropy −|A|;
//! - Adam at 3·10⁻⁴ for all three, batch 256, γ 0.99, a replay buffer of 10⁶, 100 random steps
//!   before learning, one gradient step per environment step.
//!
//! Many simulators run at once (`--envs`): one gradient step follows each step of all of them,
//! as SB3 does with a vectorised environment (`train_freq` 1, `gradient_steps` 1). Every
//! `--eval-every` steps the deterministic policy runs a fixed set of episodes; the policy with the
//! highest mean return is kept, as the thesis kept "the model with the highest reward".
//!
//! The environment ([`PushEnv`]) is the simulator of every other method, stepped at its control
//! period with Table 4.1's observation and Eq 4.32–4.34's reward. The thesis gives neither its
//! training goals nor its workspace: goals are drawn around the object's start, 1.5–5 m away
//! and within ±35° of its heading's zero (Table 5.2's goals lie 2.2–5.9 m away within ±27°),
//! starts from Table 4.2's ranges, and the workspace is a 9 × 5 m rectangle about the start
//! (the thesis's lab is 9 × 4 m).

use crate::eval::{initial_poses, load_suite, Initial};
use crate::plot::{line_plot, Labels, Series, BLUE, GREEN, GREY, RED};
use anyhow::{bail, Context, Result};
use candle_core::{Device, Tensor, Var};
use candle_nn::{AdamW, Optimizer, ParamsAdamW};
use push_models::network::Dense;
use push_models::policy::{
    command_from_acceleration, sac_observation, sac_reward, save_policy, Policy, PolicyCard,
    RewardConfig, SacEnd, ACTION_LAYOUT, ACT_DIM, OBSERVATION_LAYOUT, OBS_DIM,
    POLICY_FORMAT_VERSION,
};
use push_models::world::WorldConfig;
use push_models::UnicycleCommand;
use push_sim::physics::SimEvent;
use push_sim::Simulator;
use rand::{Rng, SeedableRng};
use rand_distr::StandardNormal;
use rand_pcg::Pcg64Mcg;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// SAC's hyperparameters: Stable-Baselines3's defaults, and how goals and starts are drawn.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SacConfig {
    /// Adam's learning rate for actor, critics and α.
    pub learning_rate: f64,
    /// Replay buffer capacity, transitions.
    pub buffer_size: usize,
    /// Random-action steps before the first gradient step.
    pub learning_starts: usize,
    /// Minibatch size.
    pub batch_size: usize,
    /// Polyak coefficient τ of the target networks.
    pub tau: f64,
    /// Discount γ.
    pub gamma: f64,
    /// Gradient steps after each step of all environments.
    pub gradient_steps: usize,
    /// Initial entropy coefficient α (tuned automatically from there).
    pub ent_coef_init: f64,
    /// Target entropy (SB3: −|A|).
    pub target_entropy: f64,
    /// Hidden widths of actor and critics.
    pub hidden: Vec<usize>,
    /// Bounds of the actor's log standard deviation.
    pub log_std_bounds: [f64; 2],
    /// Workspace [x_min, x_max, y_min, y_max], m: the object or robot outside ends an episode
    /// with Eq 4.33's penalty.
    pub workspace: [f64; 4],
    /// Training goals: distance from the object's start, m.
    pub goal_distance: [f64; 2],
    /// Training goals: bearing from the start, degrees.
    pub goal_bearing_deg: [f64; 2],
}

impl Default for SacConfig {
    fn default() -> Self {
        SacConfig {
            learning_rate: 3e-4,
            buffer_size: 1_000_000,
            learning_starts: 100,
            batch_size: 256,
            tau: 0.005,
            gamma: 0.99,
            gradient_steps: 1,
            ent_coef_init: 1.0,
            target_entropy: -(ACT_DIM as f64),
            hidden: vec![256, 256],
            log_std_bounds: push_models::policy::LOG_STD_BOUNDS,
            workspace: [-1.5, 7.5, -2.5, 2.5],
            goal_distance: [1.5, 5.0],
            goal_bearing_deg: [-35.0, 35.0],
        }
    }
}

impl SacConfig {
    /// Checks the settings a user may have written.
    pub fn validate(&self) -> Result<()> {
        let w = self.workspace;
        if !(self.learning_rate > 0.0 && self.learning_rate.is_finite()) {
            bail!("learning_rate must be > 0");
        }
        if self.batch_size == 0 || self.buffer_size < self.batch_size {
            bail!("batch_size must be > 0 and at most buffer_size");
        }
        if !(0.0..=1.0).contains(&self.tau) || !(0.0..1.0).contains(&self.gamma) {
            bail!("tau must be in [0, 1] and gamma in [0, 1)");
        }
        if self.hidden.is_empty() || self.hidden.contains(&0) {
            bail!("hidden needs at least one layer, none of width 0");
        }
        if !(w[0] < w[1] && w[2] < w[3] && self.ent_coef_init > 0.0) {
            bail!(
                "workspace must be [x_min, x_max, y_min, y_max] with min < max, ent_coef_init > 0"
            );
        }
        if !(self.goal_distance[0] > 0.0 && self.goal_distance[0] <= self.goal_distance[1]) {
            bail!("goal_distance must be [lo, hi] with 0 < lo ≤ hi");
        }
        Ok(())
    }
}

/// One step of an environment.
#[derive(Debug, Clone, Copy)]
pub struct Transition {
    /// Observation after the step (of the new episode's start when it ended and reset).
    pub obs: [f32; OBS_DIM],
    /// The observation the step ended in (what the critics bootstrap from).
    pub final_obs: [f32; OBS_DIM],
    /// Eq 4.34.
    pub reward: f64,
    /// Why the episode ended with this step, if it did.
    pub end: Option<SacEnd>,
}

/// The pushing task as an RL environment: the simulator at its control period, Table 4.1's
/// observation, Eq 4.32–4.34's reward; each episode a drawn goal and a Table 4.2 start.
pub struct PushEnv {
    sim: Simulator,
    cfg: SacConfig,
    reward: RewardConfig,
    initial: Initial,
    rng: Pcg64Mcg,
    goal: [f64; 2],
    start_distance: f64,
    previous: UnicycleCommand,
    steps: usize,
}

impl PushEnv {
    /// An environment on `world` whose episodes are drawn from `seed`.
    pub fn new(world: &WorldConfig, cfg: &SacConfig, reward: RewardConfig, seed: u64) -> Self {
        let initial = load_suite("table-5.2")
            .map(|s| s.initial)
            .unwrap_or(Initial {
                object: [0.0, 0.0],
                theta_o_deg: [-30.0, 30.0],
                theta_r_deg: [-5.0, 5.0],
                y_r: [-0.24, 0.24],
            });
        PushEnv {
            sim: Simulator::new(world.clone(), seed),
            cfg: cfg.clone(),
            reward,
            initial,
            rng: Pcg64Mcg::seed_from_u64(seed ^ 0x5ac0_5ac0),
            goal: [0.0, 0.0],
            start_distance: 1.0,
            previous: UnicycleCommand::STOP,
            steps: 0,
        }
    }

    /// Starts an episode with a drawn goal and start; returns its first observation.
    pub fn reset(&mut self) -> [f32; OBS_DIM] {
        let seed: u64 = self.rng.random();
        let (r, b) = (self.cfg.goal_distance, self.cfg.goal_bearing_deg);
        let d = self.rng.random_range(r[0]..=r[1]);
        let phi = self.rng.random_range(b[0]..=b[1]).to_radians();
        let o = self.initial.object;
        self.reset_to([o[0] + d * phi.cos(), o[1] + d * phi.sin()], seed)
    }

    /// Starts the episode of `seed` (Table 4.2 start) towards `goal`.
    pub fn reset_to(&mut self, goal: [f64; 2], seed: u64) -> [f32; OBS_DIM] {
        let (robot, object) = initial_poses(self.sim.world(), &self.initial, seed);
        self.sim.reset(seed, Some((robot, object)));
        self.goal = goal;
        self.start_distance = (object.x - goal[0]).hypot(object.y - goal[1]);
        self.previous = UnicycleCommand::STOP;
        self.steps = 0;
        self.observe()
    }

    fn observe(&self) -> [f32; OBS_DIM] {
        let s = self.sim.snapshot();
        sac_observation(
            &s.robot,
            &s.object,
            self.goal,
            self.start_distance,
            self.previous,
        )
    }

    fn outside(&self, x: f64, y: f64) -> bool {
        let w = self.cfg.workspace;
        !(w[0]..=w[1]).contains(&x) || !(w[2]..=w[3]).contains(&y)
    }

    /// One control period with `action` (accelerations in [−1, 1]); the episode is not reset.
    pub fn step(&mut self, action: [f64; ACT_DIM]) -> (f64, Option<SacEnd>) {
        let world = self.sim.world();
        let cmd = command_from_acceleration(
            self.previous,
            action,
            world.physics.control_dt,
            &world.robot.limits,
        );
        self.previous = cmd;
        let events = self.sim.step(cmd);
        self.steps += 1;
        let s = self.sim.snapshot();
        let lost = events
            .iter()
            .any(|e| matches!(e, SimEvent::ContactLost { .. } | SimEvent::Collision { .. }));
        let outside = self.outside(s.object.pose.x, s.object.pose.y)
            || self.outside(s.robot.pose.x, s.robot.pose.y);
        let distance = (s.object.pose.x - self.goal[0]).hypot(s.object.pose.y - self.goal[1]);
        sac_reward(
            &self.reward,
            distance,
            self.start_distance,
            lost,
            outside,
            self.steps,
        )
    }

    /// [`step`](Self::step), then a new episode when this one ended.
    pub fn step_autoreset(&mut self, action: [f64; ACT_DIM]) -> Transition {
        let (reward, end) = self.step(action);
        let final_obs = self.observe();
        let obs = if end.is_some() {
            self.reset()
        } else {
            final_obs
        };
        Transition {
            obs,
            final_obs,
            reward,
            end,
        }
    }
}

/// The replay buffer: a ring of transitions.
pub struct ReplayBuffer {
    capacity: usize,
    len: usize,
    next: usize,
    obs: Vec<f32>,
    act: Vec<f32>,
    rew: Vec<f32>,
    next_obs: Vec<f32>,
    done: Vec<f32>,
}

/// A sampled minibatch as tensors.
struct Batch {
    obs: Tensor,
    act: Tensor,
    rew: Tensor,
    next_obs: Tensor,
    done: Tensor,
}

impl ReplayBuffer {
    /// An empty buffer of `capacity` transitions (memory is taken as it fills).
    pub fn new(capacity: usize) -> Self {
        ReplayBuffer {
            capacity,
            len: 0,
            next: 0,
            obs: Vec::new(),
            act: Vec::new(),
            rew: Vec::new(),
            next_obs: Vec::new(),
            done: Vec::new(),
        }
    }

    /// Stored transitions.
    pub fn len(&self) -> usize {
        self.len
    }

    /// Whether nothing is stored.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Stores one transition, replacing the oldest when full.
    pub fn push(
        &mut self,
        obs: &[f32; OBS_DIM],
        act: [f64; ACT_DIM],
        rew: f64,
        next_obs: &[f32; OBS_DIM],
        done: bool,
    ) {
        let act = act.map(|a| a as f32);
        if self.len < self.capacity {
            self.obs.extend_from_slice(obs);
            self.act.extend_from_slice(&act);
            self.rew.push(rew as f32);
            self.next_obs.extend_from_slice(next_obs);
            self.done.push(done as u8 as f32);
            self.len += 1;
        } else {
            let i = self.next;
            self.obs[i * OBS_DIM..(i + 1) * OBS_DIM].copy_from_slice(obs);
            self.act[i * ACT_DIM..(i + 1) * ACT_DIM].copy_from_slice(&act);
            self.rew[i] = rew as f32;
            self.next_obs[i * OBS_DIM..(i + 1) * OBS_DIM].copy_from_slice(next_obs);
            self.done[i] = done as u8 as f32;
        }
        self.next = (self.next + 1) % self.capacity;
    }

    fn sample(&self, n: usize, rng: &mut Pcg64Mcg, dev: &Device) -> Result<Batch> {
        let idx: Vec<usize> = (0..n).map(|_| rng.random_range(0..self.len)).collect();
        let rows = |src: &[f32], d: usize| -> Vec<f32> {
            idx.iter()
                .flat_map(|&i| src[i * d..(i + 1) * d].iter().copied())
                .collect()
        };
        Ok(Batch {
            obs: Tensor::from_vec(rows(&self.obs, OBS_DIM), (n, OBS_DIM), dev)?,
            act: Tensor::from_vec(rows(&self.act, ACT_DIM), (n, ACT_DIM), dev)?,
            rew: Tensor::from_vec(rows(&self.rew, 1), (n, 1), dev)?,
            next_obs: Tensor::from_vec(rows(&self.next_obs, OBS_DIM), (n, OBS_DIM), dev)?,
            done: Tensor::from_vec(rows(&self.done, 1), (n, 1), dev)?,
        })
    }
}

/// A dense layer as candle variables, weight [inputs × outputs] (x · W + b, as [`Dense`]).
struct Layer {
    w: Var,
    b: Var,
}

impl Layer {
    /// PyTorch's default `nn.Linear` initialisation (what SB3's networks start from): weights
    /// and biases uniform in ±1/√inputs.
    fn new(inputs: usize, outputs: usize, rng: &mut Pcg64Mcg, dev: &Device) -> Result<Self> {
        let bound = 1.0 / (inputs as f64).sqrt();
        let mut u = |n: usize| -> Vec<f32> {
            (0..n)
                .map(|_| rng.random_range(-bound..bound) as f32)
                .collect()
        };
        Ok(Layer {
            w: Var::from_tensor(&Tensor::from_vec(
                u(inputs * outputs),
                (inputs, outputs),
                dev,
            )?)?,
            b: Var::from_tensor(&Tensor::from_vec(u(outputs), outputs, dev)?)?,
        })
    }

    fn forward(&self, x: &Tensor) -> Result<Tensor> {
        Ok(x.matmul(self.w.as_tensor())?
            .broadcast_add(self.b.as_tensor())?)
    }

    fn export(&self) -> Result<Dense> {
        let (inputs, outputs) = self.w.as_tensor().dims2()?;
        Ok(Dense {
            inputs,
            outputs,
            weight: self.w.as_tensor().flatten_all()?.to_vec1()?,
            bias: self.b.as_tensor().to_vec1()?,
        })
    }
}

/// Layers with ReLU between (and after the last when `relu_last`).
struct Mlp {
    layers: Vec<Layer>,
    relu_last: bool,
}

impl Mlp {
    fn new(dims: &[usize], relu_last: bool, rng: &mut Pcg64Mcg, dev: &Device) -> Result<Self> {
        let layers = dims
            .windows(2)
            .map(|w| Layer::new(w[0], w[1], rng, dev))
            .collect::<Result<_>>()?;
        Ok(Mlp { layers, relu_last })
    }

    fn forward(&self, x: &Tensor) -> Result<Tensor> {
        let mut h = x.clone();
        let last = self.layers.len() - 1;
        for (i, l) in self.layers.iter().enumerate() {
            h = l.forward(&h)?;
            if i != last || self.relu_last {
                h = h.relu()?;
            }
        }
        Ok(h)
    }

    fn vars(&self) -> Vec<Var> {
        self.layers
            .iter()
            .flat_map(|l| [l.w.clone(), l.b.clone()])
            .collect()
    }
}

/// The actor: trunk, mean and log-std heads.
struct Actor {
    trunk: Mlp,
    mean: Layer,
    log_std: Layer,
    log_std_bounds: [f64; 2],
}

const LN_SQRT_2PI: f64 = 0.918_938_533_204_672_8;

impl Actor {
    fn new(cfg: &SacConfig, rng: &mut Pcg64Mcg, dev: &Device) -> Result<Self> {
        let mut dims = vec![OBS_DIM];
        dims.extend(&cfg.hidden);
        let width = *dims.last().unwrap_or(&OBS_DIM);
        Ok(Actor {
            trunk: Mlp::new(&dims, true, rng, dev)?,
            mean: Layer::new(width, ACT_DIM, rng, dev)?,
            log_std: Layer::new(width, ACT_DIM, rng, dev)?,
            log_std_bounds: cfg.log_std_bounds,
        })
    }

    /// Squashed sample a = tanh(μ + σ ε) and its log-density (with the tanh correction, Eq 4.30's
    /// −log π), for standard-normal noise `eps` [n × ACT_DIM].
    fn sample(&self, obs: &Tensor, eps: &Tensor) -> Result<(Tensor, Tensor)> {
        let h = self.trunk.forward(obs)?;
        let mu = self.mean.forward(&h)?;
        let log_std = self
            .log_std
            .forward(&h)?
            .clamp(self.log_std_bounds[0], self.log_std_bounds[1])?;
        let u = (mu + (log_std.exp()? * eps)?)?;
        let a = u.tanh()?;
        let gauss = ((eps.sqr()? * -0.5)? - log_std)?.affine(1.0, -LN_SQRT_2PI)?;
        let squash = ((a.sqr()?.neg()? + 1.0)? + 1e-6)?.log()?;
        let logp = (gauss - squash)?.sum_keepdim(1)?;
        Ok((a, logp))
    }

    /// The deterministic action tanh(μ).
    fn mean_action(&self, obs: &Tensor) -> Result<Tensor> {
        Ok(self.mean.forward(&self.trunk.forward(obs)?)?.tanh()?)
    }

    fn vars(&self) -> Vec<Var> {
        let mut v = self.trunk.vars();
        v.extend([
            self.mean.w.clone(),
            self.mean.b.clone(),
            self.log_std.w.clone(),
            self.log_std.b.clone(),
        ]);
        v
    }

    fn export(&self) -> Result<Policy> {
        Ok(Policy {
            hidden: self
                .trunk
                .layers
                .iter()
                .map(Layer::export)
                .collect::<Result<_>>()?,
            mean: self.mean.export()?,
            log_std: self.log_std.export()?,
        })
    }
}

/// Twin Q-networks.
struct Critics {
    q: [Mlp; 2],
}

impl Critics {
    fn new(cfg: &SacConfig, rng: &mut Pcg64Mcg, dev: &Device) -> Result<Self> {
        let mut dims = vec![OBS_DIM + ACT_DIM];
        dims.extend(&cfg.hidden);
        dims.push(1);
        Ok(Critics {
            q: [
                Mlp::new(&dims, false, rng, dev)?,
                Mlp::new(&dims, false, rng, dev)?,
            ],
        })
    }

    fn forward(&self, obs: &Tensor, act: &Tensor) -> Result<[Tensor; 2]> {
        let x = Tensor::cat(&[obs, act], 1)?;
        Ok([self.q[0].forward(&x)?, self.q[1].forward(&x)?])
    }

    fn vars(&self) -> Vec<Var> {
        self.q.iter().flat_map(Mlp::vars).collect()
    }

    /// A detached copy (the target networks' start).
    fn copy(&self) -> Result<Critics> {
        let copy = |m: &Mlp| -> Result<Mlp> {
            Ok(Mlp {
                layers: m
                    .layers
                    .iter()
                    .map(|l| {
                        Ok(Layer {
                            w: Var::from_tensor(&l.w.as_tensor().copy()?)?,
                            b: Var::from_tensor(&l.b.as_tensor().copy()?)?,
                        })
                    })
                    .collect::<Result<_>>()?,
                relu_last: m.relu_last,
            })
        };
        Ok(Critics {
            q: [copy(&self.q[0])?, copy(&self.q[1])?],
        })
    }

    /// θ' ← (1 − τ) θ' + τ θ.
    fn polyak_from(&self, source: &Critics, tau: f64) -> Result<()> {
        for (t, s) in self.vars().iter().zip(source.vars()) {
            t.set(&((t.as_tensor() * (1.0 - tau))? + (s.as_tensor() * tau)?)?)?;
        }
        Ok(())
    }
}

/// What one gradient step reports.
#[derive(Debug, Clone, Copy, Default, Serialize)]
pub struct UpdateStats {
    /// Critic loss.
    pub critic_loss: f64,
    /// Actor loss.
    pub actor_loss: f64,
    /// Entropy coefficient α.
    pub alpha: f64,
}

/// SAC's learner: networks, optimisers, α.
pub struct Learner {
    cfg: SacConfig,
    dev: Device,
    actor: Actor,
    critics: Critics,
    targets: Critics,
    log_alpha: Var,
    actor_opt: AdamW,
    critic_opt: AdamW,
    alpha_opt: AdamW,
    rng: Pcg64Mcg,
}

fn adam(vars: Vec<Var>, lr: f64) -> Result<AdamW> {
    Ok(AdamW::new(
        vars,
        ParamsAdamW {
            lr,
            beta1: 0.9,
            beta2: 0.999,
            eps: 1e-8,
            weight_decay: 0.0,
        },
    )?)
}

impl Learner {
    /// Fresh networks from `seed`.
    pub fn new(cfg: &SacConfig, seed: u64) -> Result<Self> {
        let dev = Device::Cpu;
        let mut rng = Pcg64Mcg::seed_from_u64(seed ^ 0x5ac1_ea4e);
        let actor = Actor::new(cfg, &mut rng, &dev)?;
        let critics = Critics::new(cfg, &mut rng, &dev)?;
        let targets = critics.copy()?;
        let log_alpha =
            Var::from_tensor(&Tensor::full(cfg.ent_coef_init.ln() as f32, (1, 1), &dev)?)?;
        Ok(Learner {
            actor_opt: adam(actor.vars(), cfg.learning_rate)?,
            critic_opt: adam(critics.vars(), cfg.learning_rate)?,
            alpha_opt: adam(vec![log_alpha.clone()], cfg.learning_rate)?,
            cfg: cfg.clone(),
            dev,
            actor,
            critics,
            targets,
            log_alpha,
            rng,
        })
    }

    fn noise(&mut self, n: usize) -> Result<Tensor> {
        let v: Vec<f32> = (0..n * ACT_DIM)
            .map(|_| self.rng.sample(StandardNormal))
            .collect();
        Ok(Tensor::from_vec(v, (n, ACT_DIM), &self.dev)?)
    }

    fn obs_tensor(&self, obs: &[[f32; OBS_DIM]]) -> Result<Tensor> {
        let flat: Vec<f32> = obs.iter().flatten().copied().collect();
        Ok(Tensor::from_vec(flat, (obs.len(), OBS_DIM), &self.dev)?)
    }

    fn rows(t: &Tensor) -> Result<Vec<[f64; ACT_DIM]>> {
        Ok(t.to_vec2::<f32>()?
            .into_iter()
            .map(|r| [r[0] as f64, r[1] as f64])
            .collect())
    }

    /// Stochastic actions for exploration.
    pub fn explore(&mut self, obs: &[[f32; OBS_DIM]]) -> Result<Vec<[f64; ACT_DIM]>> {
        let eps = self.noise(obs.len())?;
        let (a, _) = self.actor.sample(&self.obs_tensor(obs)?, &eps)?;
        Self::rows(&a)
    }

    /// Deterministic actions (evaluation).
    pub fn act(&self, obs: &[[f32; OBS_DIM]]) -> Result<Vec<[f64; ACT_DIM]>> {
        Self::rows(&self.actor.mean_action(&self.obs_tensor(obs)?)?)
    }

    /// One gradient step on a minibatch of `buffer` (SB3's `SAC.train` order: α, critics, actor,
    /// targets).
    pub fn update(&mut self, buffer: &ReplayBuffer) -> Result<UpdateStats> {
        let n = self.cfg.batch_size;
        let b = buffer.sample(n, &mut self.rng, &self.dev)?;
        let eps = self.noise(n)?;
        let (a_pi, logp_pi) = self.actor.sample(&b.obs, &eps)?;
        // Entropy coefficient: −log α · (log π + H̄), with log π held fixed.
        let alpha_loss = (self
            .log_alpha
            .as_tensor()
            .broadcast_mul(&(logp_pi.detach() + self.cfg.target_entropy)?)?
            .neg()?)
        .mean_all()?;
        self.alpha_opt.backward_step(&alpha_loss)?;
        let alpha = self.log_alpha.as_tensor().exp()?.detach();
        // Soft Bellman target with the twin minimum.
        let eps_next = self.noise(n)?;
        let (a_next, logp_next) = self.actor.sample(&b.next_obs, &eps_next)?;
        let [t1, t2] = self.targets.forward(&b.next_obs, &a_next)?;
        let soft = (t1.minimum(&t2)? - logp_next.broadcast_mul(&alpha)?)?;
        let not_done = (b.done.neg()? + 1.0)?;
        let y = (b.rew + ((not_done * soft)? * self.cfg.gamma)?)?.detach();
        let [q1, q2] = self.critics.forward(&b.obs, &b.act)?;
        let critic_loss =
            ((((q1 - &y)?.sqr()?.mean_all()? + (q2 - &y)?.sqr()?.mean_all()?)?) * 0.5)?;
        self.critic_opt.backward_step(&critic_loss)?;
        // Actor: α log π − min Q, through the (just updated) critics.
        let [p1, p2] = self.critics.forward(&b.obs, &a_pi)?;
        let actor_loss = (logp_pi.broadcast_mul(&alpha)? - p1.minimum(&p2)?)?.mean_all()?;
        self.actor_opt.backward_step(&actor_loss)?;
        self.targets.polyak_from(&self.critics, self.cfg.tau)?;
        Ok(UpdateStats {
            critic_loss: critic_loss.to_scalar::<f32>()? as f64,
            actor_loss: actor_loss.to_scalar::<f32>()? as f64,
            alpha: alpha.flatten_all()?.to_vec1::<f32>()?[0] as f64,
        })
    }

    /// The actor as a [`Policy`].
    pub fn policy(&self) -> Result<Policy> {
        self.actor.export()
    }
}

/// Arguments of `pushctl sac train`.
#[derive(Debug, clap::Args)]
pub struct SacTrainArgs {
    /// Output policy directory (the best policy; `final/`, `checkpoints/` and the learning curve
    /// beside it).
    #[arg(long, default_value = "out/policies/sac-box")]
    pub out: PathBuf,
    /// Policy name (in its card).
    #[arg(long, default_value = "sac-box")]
    pub name: String,
    /// Environment steps in all (the thesis: 10⁶).
    #[arg(long, default_value_t = 1_000_000)]
    pub steps: u64,
    /// Simulators stepped at once; one gradient step follows each step of all of them.
    #[arg(long, default_value_t = 8)]
    pub envs: usize,
    /// Stop after this many minutes of wall time even if `--steps` is not done (the policy,
    /// the curve and the card say what was reached).
    #[arg(long)]
    pub max_minutes: Option<f64>,
    /// Evaluate the deterministic policy every this many environment steps.
    #[arg(long, default_value_t = 10_000)]
    pub eval_every: u64,
    /// Keep a checkpoint every this many environment steps.
    #[arg(long, default_value_t = 100_000)]
    pub checkpoint_every: u64,
    /// SAC settings as a TOML file (fields of SacConfig; SB3's defaults for what is missing).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// World (default world when absent).
    #[arg(long)]
    pub world: Option<PathBuf>,
    /// Seed of networks, noise and episodes.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// At the end, pick the run's policy among the kept one, the checkpoints and the final one
    /// on Table 5.2's goals with this many validation starts per goal (seeds from 100, never the
    /// suite's); 0 keeps the policy of the best training-evaluation return.
    #[arg(long, default_value_t = 30)]
    pub validation_runs: usize,
}

/// One row of the learning curve.
#[derive(Debug, Clone, Serialize)]
pub struct CurvePoint {
    /// Environment steps so far.
    pub steps: u64,
    /// Wall time so far, s.
    pub wall_s: f64,
    /// Mean return of the training episodes that ended since the last row.
    pub train_return: f64,
    /// Share of those that reached the goal.
    pub train_success: f64,
    /// Mean return of the evaluation episodes (deterministic policy).
    pub eval_return: f64,
    /// Share of the evaluation episodes that reached the goal (within 0.1 m).
    pub eval_success: f64,
    /// The last gradient step's figures.
    pub update: UpdateStats,
}

/// The evaluation episodes used to pick the best policy: Table 5.2's six goals, two Table 4.2
/// starts each (seeds 1000 + i, never the suite's own seeds 0–29).
fn eval_episodes() -> Vec<([f64; 2], u64)> {
    let goals = load_suite("table-5.2")
        .map(|s| s.goals)
        .unwrap_or_else(|_| vec![[3.0, 0.0]]);
    goals
        .iter()
        .flat_map(|g| (0..2).map(move |i| (*g, 1000 + i)))
        .collect()
}

/// Runs the deterministic policy on the evaluation episodes: (mean return, success share).
fn evaluate(
    learner: &Learner,
    envs: &mut [PushEnv],
    episodes: &[([f64; 2], u64)],
) -> Result<(f64, f64)> {
    let mut returns = Vec::new();
    let mut reached = 0usize;
    for chunk in episodes.chunks(envs.len()) {
        let mut obs: Vec<[f32; OBS_DIM]> = chunk
            .iter()
            .zip(envs.iter_mut())
            .map(|((g, s), e)| e.reset_to(*g, *s))
            .collect();
        let mut ret = vec![0.0; chunk.len()];
        let mut done = vec![false; chunk.len()];
        while done.iter().any(|d| !d) {
            let actions = learner.act(&obs)?;
            for (i, e) in envs.iter_mut().enumerate().take(chunk.len()) {
                if done[i] {
                    continue;
                }
                let (r, end) = e.step(actions[i]);
                ret[i] += r;
                obs[i] = e.observe();
                if let Some(end) = end {
                    done[i] = true;
                    reached += (end == SacEnd::Reached) as usize;
                }
            }
        }
        returns.extend(ret);
    }
    let n = returns.len().max(1) as f64;
    Ok((returns.iter().sum::<f64>() / n, reached as f64 / n))
}

fn card(
    args: &SacTrainArgs,
    cfg: &SacConfig,
    world: &WorldConfig,
    policy: &Policy,
    training: BTreeMap<String, serde_json::Value>,
    metrics: BTreeMap<String, serde_json::Value>,
) -> Result<PolicyCard> {
    let hyper = serde_json::to_value(cfg)?;
    let mut hyperparameters: BTreeMap<String, serde_json::Value> = serde_json::from_value(hyper)?;
    hyperparameters.insert("envs".into(), args.envs.into());
    hyperparameters.insert("seed".into(), args.seed.into());
    Ok(PolicyCard {
        name: args.name.clone(),
        format_version: POLICY_FORMAT_VERSION,
        algorithm: "sac".into(),
        observation: OBSERVATION_LAYOUT.into(),
        action: ACTION_LAYOUT.into(),
        hidden: policy.widths(),
        activation: "relu".into(),
        dt: world.physics.control_dt,
        reward: RewardConfig::default(),
        hyperparameters,
        training,
        metrics,
    })
}

/// `pushctl sac train`
pub fn run_train(args: &SacTrainArgs) -> Result<()> {
    crate::allocator::keep_freed_memory();
    let cfg: SacConfig = push_controller::read_settings(args.config.as_deref(), "SAC settings")?;
    cfg.validate().context("SAC settings")?;
    if args.envs == 0 || args.steps == 0 || args.eval_every == 0 || args.checkpoint_every == 0 {
        bail!("--envs, --steps, --eval-every and --checkpoint-every must be > 0");
    }
    let world = WorldConfig::load_or_default(args.world.as_deref())?;
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    let mut learner = Learner::new(&cfg, args.seed)?;
    let reward = RewardConfig::default();
    let mut envs: Vec<PushEnv> = (0..args.envs)
        .map(|i| PushEnv::new(&world, &cfg, reward, args.seed * 1000 + i as u64))
        .collect();
    let mut eval_envs: Vec<PushEnv> = (0..args.envs.min(12))
        .map(|i| PushEnv::new(&world, &cfg, reward, 7_000_000 + i as u64))
        .collect();
    let mut obs: Vec<[f32; OBS_DIM]> = envs.iter_mut().map(PushEnv::reset).collect();
    let episodes = eval_episodes();
    let mut buffer = ReplayBuffer::new(cfg.buffer_size);
    let mut rng = Pcg64Mcg::seed_from_u64(args.seed ^ 0x7a2d);
    let mut ep_return = vec![0.0; args.envs];
    let (mut window_returns, mut window_reached) = (Vec::<f64>::new(), 0usize);
    let mut curve: Vec<CurvePoint> = Vec::new();
    let mut best: Option<(f64, u64)> = None;
    let mut last_update = UpdateStats::default();
    let mut updates = 0u64;
    let start = Instant::now();
    let bar = crate::progress::bar_with(
        args.steps,
        "SAC environment steps",
        "{msg} [{bar:40}] {pos}/{len} ({per_sec}, ETA {eta})",
    );
    let mut steps = 0u64;
    let mut next_eval = args.eval_every;
    let mut next_checkpoint = args.checkpoint_every;
    let mut stopped_early = false;
    while steps < args.steps {
        if args
            .max_minutes
            .is_some_and(|m| start.elapsed().as_secs_f64() > m * 60.0)
        {
            stopped_early = true;
            break;
        }
        let actions: Vec<[f64; ACT_DIM]> = if (steps as usize) < cfg.learning_starts {
            (0..args.envs)
                .map(|_| [rng.random_range(-1.0..=1.0), rng.random_range(-1.0..=1.0)])
                .collect()
        } else {
            learner.explore(&obs)?
        };
        let transitions: Vec<Transition> = envs
            .par_iter_mut()
            .zip(actions.par_iter())
            .map(|(e, a)| e.step_autoreset(*a))
            .collect();
        for (i, t) in transitions.iter().enumerate() {
            buffer.push(&obs[i], actions[i], t.reward, &t.final_obs, t.end.is_some());
            ep_return[i] += t.reward;
            if let Some(end) = t.end {
                window_returns.push(ep_return[i]);
                window_reached += (end == SacEnd::Reached) as usize;
                ep_return[i] = 0.0;
            }
            obs[i] = t.obs;
        }
        steps += args.envs as u64;
        bar.inc(args.envs as u64);
        if steps as usize >= cfg.learning_starts && buffer.len() >= cfg.batch_size {
            for _ in 0..cfg.gradient_steps {
                last_update = learner.update(&buffer)?;
                updates += 1;
            }
        }
        if steps >= next_eval || steps >= args.steps {
            next_eval += args.eval_every;
            let (eval_return, eval_success) = evaluate(&learner, &mut eval_envs, &episodes)?;
            let n = window_returns.len();
            curve.push(CurvePoint {
                steps,
                wall_s: start.elapsed().as_secs_f64(),
                train_return: if n > 0 {
                    window_returns.iter().sum::<f64>() / n as f64
                } else {
                    f64::NAN
                },
                train_success: if n > 0 {
                    window_reached as f64 / n as f64
                } else {
                    f64::NAN
                },
                eval_return,
                eval_success,
                update: last_update,
            });
            window_returns.clear();
            window_reached = 0;
            bar.set_message(format!(
                "SAC steps (eval return {eval_return:.0}, reached {:.0} %)",
                eval_success * 100.0
            ));
            if best.is_none_or(|(r, _)| eval_return > r) {
                best = Some((eval_return, steps));
                let policy = learner.policy()?;
                let mut metrics = BTreeMap::new();
                metrics.insert("eval_return".into(), eval_return.into());
                metrics.insert("eval_success".into(), eval_success.into());
                metrics.insert("eval_episodes".into(), episodes.len().into());
                let training = training_facts(steps, updates, start, args, false);
                save_policy(
                    &args.out,
                    &policy,
                    &card(args, &cfg, &world, &policy, training, metrics)?,
                )?;
            }
            write_curve(&args.out, &curve)?;
        }
        if steps >= next_checkpoint {
            next_checkpoint += args.checkpoint_every;
            let policy = learner.policy()?;
            let training = training_facts(steps, updates, start, args, false);
            save_policy(
                &args
                    .out
                    .join("checkpoints")
                    .join(format!("step_{steps:08}")),
                &policy,
                &card(args, &cfg, &world, &policy, training, BTreeMap::new())?,
            )?;
        }
    }
    bar.finish_and_clear();
    let policy = learner.policy()?;
    let training = training_facts(steps, updates, start, args, stopped_early);
    save_policy(
        &args.out.join("final"),
        &policy,
        &card(
            args,
            &cfg,
            &world,
            &policy,
            training.clone(),
            BTreeMap::new(),
        )?,
    )?;
    // The kept policy's card gets the whole run's facts and where the best was found.
    let best_card = args.out.join(push_models::policy::POLICY_CARD);
    if let Some((ret, at)) = best {
        let text = std::fs::read_to_string(&best_card)
            .with_context(|| format!("reading {}", best_card.display()))?;
        let mut c: PolicyCard = serde_json::from_str(&text)?;
        c.training = training;
        c.training.insert("best_at_step".into(), at.into());
        c.training.insert("best_eval_return".into(), ret.into());
        std::fs::write(&best_card, serde_json::to_string_pretty(&c)?)
            .with_context(|| format!("writing {}", best_card.display()))?;
    }
    write_curve(&args.out, &curve)?;
    let selected = if args.validation_runs > 0 {
        Some(select_on_validation(
            &args.out,
            args.validation_runs,
            args.world.as_deref(),
        )?)
    } else {
        None
    };
    let wall = start.elapsed().as_secs_f64();
    println!(
        "{}",
        serde_json::to_string_pretty(&serde_json::json!({
            "policy": args.out,
            "steps": steps,
            "gradient_steps": updates,
            "wall_s": wall,
            "steps_per_s": steps as f64 / wall.max(1e-9),
            "stopped_at_time_limit": stopped_early,
            "best_at_step": best.map(|b| b.1),
            "best_eval_return": best.map(|b| b.0),
            "last_eval": curve.last().map(|c| serde_json::json!({"return": c.eval_return, "success": c.eval_success})),
            "selected": selected,
        }))?
    );
    Ok(())
}

/// First seed of the validation episodes: Table 5.2's goals and starts, on seeds the suite
/// (0–29) never uses.
pub const VALIDATION_SEED: u64 = 100;

/// What [`select_on_validation`] chose.
#[derive(Debug, Clone, Serialize)]
pub struct Selection {
    /// The candidate kept (`best`, `final` or `checkpoints/step_N`).
    pub candidate: String,
    /// Its success at 1.0 m over the validation episodes.
    pub success: f64,
    /// Every candidate's success.
    pub candidates: BTreeMap<String, f64>,
}

/// Picks the run's policy on a validation set: the kept policy (best training-evaluation
/// return), every checkpoint and the final one each run Table 5.2's goals with `runs` starts of
/// seeds [`VALIDATION_SEED`]… (never the suite's), under the evaluation's episode rules; the one
/// with the highest success (the latest on a tie) becomes the run's policy in `dir`, its card
/// saying so. The training evaluation's 12 episodes move in steps of 8 %, too coarse to choose by.
pub fn select_on_validation(dir: &Path, runs: usize, world: Option<&Path>) -> Result<Selection> {
    use push_models::policy::load_policy;
    let mut suite = load_suite("table-5.2")?;
    suite.seed = VALIDATION_SEED;
    suite.runs = runs;
    let world = WorldConfig::load_or_default(world)?;
    let mut candidates: Vec<(String, PathBuf)> = vec![("best".into(), dir.to_path_buf())];
    let ckpt = dir.join("checkpoints");
    if let Ok(entries) = std::fs::read_dir(&ckpt) {
        let mut names: Vec<String> = entries
            .filter_map(|e| e.ok())
            .map(|e| e.file_name().to_string_lossy().into_owned())
            .filter(|n| n.starts_with("step_"))
            .collect();
        names.sort();
        candidates.extend(
            names
                .into_iter()
                .map(|n| (format!("checkpoints/{n}"), ckpt.join(n))),
        );
    }
    if dir
        .join("final")
        .join(push_models::policy::POLICY_CARD)
        .is_file()
    {
        candidates.push(("final".into(), dir.join("final")));
    }
    let bar = crate::progress::bar(
        candidates.len() as u64,
        "SAC policies on the validation episodes",
    );
    let mut scores = BTreeMap::new();
    let mut chosen: Option<(String, PathBuf, f64)> = None;
    for (name, path) in &candidates {
        let (policy, card) = load_policy(path)
            .with_context(|| format!("loading the candidate {}", path.display()))?;
        let policy = std::sync::Arc::new(policy);
        let jobs: Vec<(usize, usize)> = (0..suite.goals.len())
            .flat_map(|g| (0..suite.runs).map(move |r| (g, r)))
            .collect();
        let reached = jobs
            .par_iter()
            .filter(|(g, r)| {
                let mut c = push_controller::sac::SacController::from_card(
                    policy.clone(),
                    &card,
                    world.robot.limits,
                );
                crate::eval::run_episode(&world, &suite, suite.goals[*g], *r, &mut c, None).success
            })
            .count();
        let success = reached as f64 / jobs.len().max(1) as f64;
        scores.insert(name.clone(), success);
        if chosen.as_ref().is_none_or(|c| success >= c.2) {
            chosen = Some((name.clone(), path.clone(), success));
        }
        bar.inc(1);
    }
    bar.finish_and_clear();
    let (name, path, success) = chosen.context("no candidate policy in the run")?;
    let (policy, mut card) = load_policy(&path)?;
    // The run's facts stay those of the kept policy's card (the whole run).
    if let Ok((_, kept)) = load_policy(dir) {
        let at = card.training.get("env_steps").cloned();
        card.training = kept.training;
        if let Some(at) = at {
            card.training.insert("selected_at_step".into(), at);
        }
    }
    card.metrics.insert("selected".into(), name.clone().into());
    card.metrics
        .insert("validation_success".into(), success.into());
    card.metrics.insert(
        "validation".into(),
        serde_json::json!({
            "suite": "table-5.2",
            "first_seed": VALIDATION_SEED,
            "runs_per_goal": runs,
            "candidates": scores,
        }),
    );
    save_policy(dir, &policy, &card)?;
    Ok(Selection {
        candidate: name,
        success,
        candidates: scores,
    })
}

/// Arguments of `pushctl sac select`.
#[derive(Debug, clap::Args)]
pub struct SacSelectArgs {
    /// A training run's output folder (`pushctl sac train --out`).
    pub dir: PathBuf,
    /// Validation starts per goal.
    #[arg(long, default_value_t = 30)]
    pub runs: usize,
    /// World (default world when absent).
    #[arg(long)]
    pub world: Option<PathBuf>,
}

/// `pushctl sac select`
pub fn run_select(args: &SacSelectArgs) -> Result<()> {
    if args.runs == 0 {
        bail!("--runs must be > 0");
    }
    let s = select_on_validation(&args.dir, args.runs, args.world.as_deref())?;
    println!("{}", serde_json::to_string_pretty(&s)?);
    Ok(())
}

fn training_facts(
    steps: u64,
    updates: u64,
    start: Instant,
    args: &SacTrainArgs,
    stopped_early: bool,
) -> BTreeMap<String, serde_json::Value> {
    let wall = start.elapsed().as_secs_f64();
    let mut t = BTreeMap::new();
    t.insert("env_steps".into(), steps.into());
    t.insert("gradient_steps".into(), updates.into());
    t.insert("wall_time_s".into(), wall.into());
    t.insert("steps_per_s".into(), (steps as f64 / wall.max(1e-9)).into());
    t.insert("steps_asked".into(), args.steps.into());
    t.insert("stopped_at_time_limit".into(), stopped_early.into());
    t.insert(
        "machine_threads".into(),
        rayon::current_num_threads().into(),
    );
    t
}

/// Reads a run's `learning_curve.csv` back (what [`write_curve`] wrote).
pub fn read_curve(dir: &Path) -> Result<Vec<CurvePoint>> {
    let p = dir.join("learning_curve.csv");
    let text = std::fs::read_to_string(&p).with_context(|| format!("reading {}", p.display()))?;
    let mut curve = Vec::new();
    for (i, line) in text.lines().enumerate().skip(1) {
        let f: Vec<f64> = line
            .split(',')
            .map(|x| x.trim().parse::<f64>())
            .collect::<Result<_, _>>()
            .with_context(|| format!("{} line {}: not numbers", p.display(), i + 1))?;
        let [steps, wall_s, train_return, train_success, eval_return, eval_success, critic_loss, actor_loss, alpha] =
            f[..]
        else {
            bail!(
                "{} line {}: expected 9 columns, found {}",
                p.display(),
                i + 1,
                f.len()
            );
        };
        curve.push(CurvePoint {
            steps: steps as u64,
            wall_s,
            train_return,
            train_success,
            eval_return,
            eval_success,
            update: UpdateStats {
                critic_loss,
                actor_loss,
                alpha,
            },
        });
    }
    Ok(curve)
}

/// `pushctl sac curve DIR`: draws a run's learning curves again from its CSV.
pub fn run_curve(dir: &Path) -> Result<()> {
    let curve = read_curve(dir)?;
    write_curve(dir, &curve)?;
    println!("{} points drawn into {}", curve.len(), dir.display());
    Ok(())
}

/// Writes `learning_curve.csv` and the return and success plots (PNG and SVG).
fn write_curve(dir: &Path, curve: &[CurvePoint]) -> Result<()> {
    let mut csv = String::from(
        "steps,wall_s,train_return,train_success,eval_return,eval_success,critic_loss,actor_loss,alpha\n",
    );
    for c in curve {
        csv.push_str(&format!(
            "{},{:.1},{:.2},{:.3},{:.2},{:.3},{:.4},{:.4},{:.5}\n",
            c.steps,
            c.wall_s,
            c.train_return,
            c.train_success,
            c.eval_return,
            c.eval_success,
            c.update.critic_loss,
            c.update.actor_loss,
            c.update.alpha
        ));
    }
    let p = dir.join("learning_curve.csv");
    std::fs::write(&p, csv).with_context(|| format!("writing {}", p.display()))?;
    if curve.len() < 2 {
        return Ok(());
    }
    let x1 = curve.last().map_or(1.0, |c| c.steps as f64);
    let pts = |f: fn(&CurvePoint) -> f64| -> Vec<(f64, f64)> {
        curve
            .iter()
            .map(|c| (c.steps as f64, f(c)))
            .filter(|p| p.1.is_finite())
            .collect()
    };
    let returns = [
        Series {
            points: pts(|c| c.eval_return),
            color: BLUE,
            name: "evaluation (deterministic policy, 12 episodes)",
        },
        Series {
            points: pts(|c| c.train_return),
            color: GREY,
            name: "training episodes (stochastic policy)",
        },
    ];
    let all: Vec<f64> = returns
        .iter()
        .flat_map(|s| s.points.iter().map(|p| p.1))
        .collect();
    let lo = all.iter().copied().fold(f64::INFINITY, f64::min);
    let hi = all.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let pad = ((hi - lo) * 0.08).max(1.0);
    line_plot(
        &dir.join("learning_curve_return.png"),
        &returns,
        (0.0, x1),
        (lo - pad, hi + pad),
        &Labels {
            title: "SAC learning curve: episode return (Eq 4.34)",
            x: "environment steps",
            y: "return per episode",
        },
    )?;
    let success = [
        Series {
            points: pts(|c| c.eval_success * 100.0),
            color: GREEN,
            name: "evaluation: goal reached within 0.1 m",
        },
        Series {
            points: pts(|c| c.train_success * 100.0),
            color: RED,
            name: "training episodes: goal reached",
        },
    ];
    line_plot(
        &dir.join("learning_curve_success.png"),
        &success,
        (0.0, x1),
        (0.0, 105.0),
        &Labels {
            title: "SAC learning curve: episodes that reach the goal",
            x: "environment steps",
            y: "episodes reaching the goal [%]",
        },
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    fn small() -> SacConfig {
        SacConfig {
            hidden: vec![32, 32],
            batch_size: 32,
            buffer_size: 1000,
            learning_starts: 10,
            ..SacConfig::default()
        }
    }

    #[test]
    fn the_trained_actor_and_the_exported_policy_give_the_same_action() {
        let learner = Learner::new(&small(), 3).unwrap();
        let policy = learner.policy().unwrap();
        let world = WorldConfig::default_world();
        let mut env = PushEnv::new(&world, &small(), RewardConfig::default(), 5);
        let obs = env.reset();
        let a = learner.act(&[obs]).unwrap()[0];
        let b = policy.action(&obs);
        for i in 0..ACT_DIM {
            assert!((a[i] - b[i]).abs() < 1e-5, "{a:?} vs {b:?}");
        }
    }

    #[test]
    fn the_log_density_matches_the_squashed_gaussian_formula() {
        let learner = Learner::new(&small(), 1).unwrap();
        let dev = Device::Cpu;
        let obs = Tensor::from_vec(vec![0.1f32; OBS_DIM], (1, OBS_DIM), &dev).unwrap();
        let eps = Tensor::from_vec(vec![0.3f32, -1.2], (1, ACT_DIM), &dev).unwrap();
        let (a, logp) = learner.actor.sample(&obs, &eps).unwrap();
        let h = learner.actor.trunk.forward(&obs).unwrap();
        let mu = learner
            .actor
            .mean
            .forward(&h)
            .unwrap()
            .to_vec2::<f32>()
            .unwrap()[0]
            .clone();
        let ls = learner
            .actor
            .log_std
            .forward(&h)
            .unwrap()
            .to_vec2::<f32>()
            .unwrap()[0]
            .clone();
        let e = [0.3f64, -1.2];
        let mut expect = 0.0;
        for i in 0..2 {
            let ls = (ls[i] as f64).clamp(-20.0, 2.0);
            let u = mu[i] as f64 + ls.exp() * e[i];
            expect += -0.5 * e[i] * e[i] - ls - LN_SQRT_2PI - (1.0 - u.tanh().powi(2) + 1e-6).ln();
            let got = a.to_vec2::<f32>().unwrap()[0][i] as f64;
            assert!((got - u.tanh()).abs() < 1e-5);
        }
        let got = logp.to_vec2::<f32>().unwrap()[0][0] as f64;
        assert!((got - expect).abs() < 1e-4, "{got} vs {expect}");
    }

    #[test]
    fn an_environment_episode_ends_with_a_reason_and_resets() {
        let world = WorldConfig::default_world();
        let mut env = PushEnv::new(&world, &SacConfig::default(), RewardConfig::default(), 2);
        env.reset_to([3.0, 0.0], 0);
        // Full throttle straight: the box goes towards (3, 0); the episode ends within 120 steps.
        let mut end = None;
        let mut total = 0.0;
        for _ in 0..RewardConfig::default().max_steps {
            let t = env.step_autoreset([1.0, 0.0]);
            total += t.reward;
            if t.end.is_some() {
                end = t.end;
                assert_eq!(env.steps, 0, "a new episode has begun");
                break;
            }
        }
        let end = end.expect("the episode ended");
        assert!(total.is_finite());
        // Full reverse at once: the robot stops (v ≥ 0) and the box stays put; never reached.
        let mut env = PushEnv::new(&world, &SacConfig::default(), RewardConfig::default(), 2);
        env.reset_to([3.0, 0.0], 0);
        let mut last = None;
        for _ in 0..200 {
            let (_, e) = env.step([-1.0, 0.0]);
            if e.is_some() {
                last = e;
                break;
            }
        }
        assert_eq!(last, Some(SacEnd::StepLimit));
        assert!(matches!(
            end,
            SacEnd::Reached | SacEnd::ContactLost | SacEnd::StepLimit
        ));
    }

    #[test]
    fn a_learning_curve_reads_back_as_written() {
        let dir = std::env::temp_dir().join(format!("push-sac-curve-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let point = |steps: u64| CurvePoint {
            steps,
            wall_s: steps as f64 / 100.0,
            train_return: -12.5,
            train_success: 0.25,
            eval_return: 300.0,
            eval_success: 0.75,
            update: UpdateStats {
                critic_loss: 1.5,
                actor_loss: -2.0,
                alpha: 0.125,
            },
        };
        write_curve(&dir, &[point(1000), point(2000)]).unwrap();
        let back = read_curve(&dir).unwrap();
        assert_eq!(back.len(), 2);
        assert_eq!(back[1].steps, 2000);
        assert_eq!(back[0].eval_success, 0.75);
        assert!(dir.join("learning_curve_success.png").is_file());
        std::fs::write(dir.join("learning_curve.csv"), "h\n1,2,3\n").unwrap();
        assert!(read_curve(&dir)
            .unwrap_err()
            .to_string()
            .contains("9 columns"));
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn the_replay_buffer_wraps_around_at_capacity() {
        let mut b = ReplayBuffer::new(3);
        for i in 0..5 {
            b.push(
                &[i as f32; OBS_DIM],
                [0.0, 0.0],
                i as f64,
                &[0.0; OBS_DIM],
                false,
            );
        }
        assert_eq!(b.len(), 3);
        let mut r = b.rew.clone();
        r.sort_by(|x, y| x.total_cmp(y));
        assert_eq!(r, vec![2.0, 3.0, 4.0]);
    }

    #[test]
    fn a_short_training_run_learns_and_lowers_the_critic_loss() {
        // A few hundred gradient steps on a small network: the critic fits the rewards it has
        // seen (its loss falls), α moves, and every figure stays finite.
        let cfg = small();
        let world = WorldConfig::default_world();
        let mut learner = Learner::new(&cfg, 0).unwrap();
        let mut env = PushEnv::new(&world, &cfg, RewardConfig::default(), 0);
        let mut buffer = ReplayBuffer::new(cfg.buffer_size);
        let mut obs = env.reset();
        for _ in 0..400 {
            let a = learner.explore(&[obs]).unwrap()[0];
            let t = env.step_autoreset(a);
            buffer.push(&obs, a, t.reward, &t.final_obs, t.end.is_some());
            obs = t.obs;
        }
        let first = learner.update(&buffer).unwrap();
        let mut last = first;
        for _ in 0..300 {
            last = learner.update(&buffer).unwrap();
        }
        assert!(last.critic_loss.is_finite() && last.actor_loss.is_finite());
        assert!(last.critic_loss < first.critic_loss, "{first:?} → {last:?}");
        assert!(last.alpha != first.alpha && last.alpha > 0.0);
    }
}
