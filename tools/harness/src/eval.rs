//! `pushctl eval`: the benchmark suites (Table 5.2) run in lockstep, in-process, all cores; the same
//! seeds for every method. Writes results.json, results.md and one trajectory plot per goal and
//! method (and per-step CSV traces with `--traces`). `--mesh` drives the same episodes through the
//! services instead (`eval_mesh.rs`).

use crate::clutter::EpisodePlanner;
use crate::cycles::CycleStats;
use crate::plot::{trajectory_plot, TrajectoryPlot};
use anyhow::{bail, Context, Result};
use push_controller::collision_guard::GuardVerdict;
use push_controller::controller::{Controller, MppiController};
use push_controller::costs::TERMS;
use push_controller::episode::{EpisodeRules, EpisodeTracker};
use push_controller::krivic::{Krivic, KrivicConfig};
use push_controller::sac::{SacAction, SacController};
use push_controller::{Mppi, MppiConfig};
use push_models::ensemble::load;
use push_models::geometry::closest_approach_along_heading;
use push_models::inference::{Precision, Predictor};
use push_models::policy::load_policy;
use push_models::world::WorldConfig;
use push_models::{wrap_angle, Pose2, UnicycleCommand};
use push_planner::PlannerConfig;
use push_sim::physics::{robot_pose_in_contact, ContactStatus, SimEvent};
use push_sim::Simulator;
use rand::SeedableRng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// Built-in suites.
const BUILTIN: &[(&str, &str)] = &[
    ("table-5.2", include_str!("../suites/table-5.2.toml")),
    ("table-5.3", include_str!("../suites/table-5.3.toml")),
    ("smoke", include_str!("../suites/smoke.toml")),
    ("clutter", include_str!("../suites/clutter.toml")),
    ("appendix-b1", include_str!("../suites/appendix-b1.toml")),
    (
        "appendix-b1-side",
        include_str!("../suites/appendix-b1-side.toml"),
    ),
    ("appendix-b2", include_str!("../suites/appendix-b2.toml")),
    ("turns", include_str!("../suites/turns.toml")),
    (
        "turns-heldout",
        include_str!("../suites/turns-heldout.toml"),
    ),
    ("passages", include_str!("../suites/passages.toml")),
    ("table-5.5", include_str!("../suites/table-5.5.toml")),
    ("table-5.6", include_str!("../suites/table-5.6.toml")),
    (
        "passages-heldout",
        include_str!("../suites/passages-heldout.toml"),
    ),
];

/// A suite file.
#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct Suite {
    /// Name.
    pub name: String,
    /// Runs per goal.
    pub runs: usize,
    /// First seed; run i uses seed + i for every goal and method.
    pub seed: u64,
    /// Time limit, s.
    pub time_limit: f64,
    /// Success thresholds, m; the first is the headline.
    pub thresholds: Vec<f64>,
    /// Goals of the object.
    pub goals: Vec<[f64; 2]>,
    /// Initial-condition ranges.
    pub initial: Initial,
    /// World file (default world when absent).
    #[serde(default)]
    pub world: Option<PathBuf>,
    /// A world per goal (built-in names or files), overriding `world`; as many as goals.
    #[serde(default)]
    pub goal_worlds: Vec<PathBuf>,
    /// Planner settings file for worlds with obstacles (defaults when absent).
    #[serde(default)]
    pub planner: Option<PathBuf>,
    /// MPPI's model (a shipped name or a directory): the suite's object's own model
    /// (`sim-box` when absent). `--model` overrides it.
    #[serde(default)]
    pub model: Option<PathBuf>,
    /// Radius within which an object that stops coming closer ends the run as "stalled", m
    /// (0.15 when absent: a box can still be pushed closer, so the run goes on until it is
    /// within it or the time is up).
    #[serde(default = "default_stall_radius")]
    pub stall_radius: f64,
}

fn default_stall_radius() -> f64 {
    EpisodeRules::default().stall_radius
}

impl Suite {
    /// The episode rules of its runs: its time limit and stall radius ([`load_suite`] checks
    /// them).
    pub fn rules(&self) -> EpisodeRules {
        EpisodeRules {
            time_limit: self.time_limit,
            stall_radius: self.stall_radius,
            ..EpisodeRules::default()
        }
    }

    /// The model its MPPI runs use: the suite's, else the shipped box model.
    pub fn model_dir(&self) -> PathBuf {
        self.model
            .clone()
            .unwrap_or_else(|| PathBuf::from("models/trained/sim-box"))
    }

    /// The world of goal `i`.
    pub fn world_of(&self, i: usize) -> Option<&Path> {
        self.goal_worlds
            .get(i)
            .or(self.world.as_ref())
            .map(|p| p.as_path())
    }
}

/// Table 4.2 ranges.
#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct Initial {
    /// Object position.
    pub object: [f64; 2],
    /// Object heading range, degrees.
    pub theta_o_deg: [f64; 2],
    /// Robot heading relative to the object, degrees.
    pub theta_r_deg: [f64; 2],
    /// Robot offset along the pushed face, m.
    pub y_r: [f64; 2],
}

/// Arguments of `pushctl eval`.
#[derive(Debug, clap::Args)]
pub struct EvalArgs {
    /// A built-in suite (table-5.2: six goals in the default world; table-5.3: the two obstacle
    /// worlds; clutter: four more obstacle worlds; appendix-b1: the cylinder pushed at its end
    /// with its model; appendix-b1-side: the cylinder lying across the push, rolled ahead;
    /// appendix-b2: the box model pushing a box it never saw; turns and turns-heldout: goals
    /// 90-150° off the start heading; passages and passages-heldout: a slalom, a door and offset
    /// gaps (tune on the first of each pair, judge by the held-out one); smoke: one short goal)
    /// or a suite file (TOML).
    #[arg(long, default_value = "table-5.2")]
    pub suite: String,
    /// Methods, comma separated (mppi, krivic, sac).
    #[arg(long, value_delimiter = ',', default_value = "mppi")]
    pub methods: Vec<String>,
    /// Runs per goal (overrides the suite's).
    #[arg(long)]
    pub runs: Option<usize>,
    /// Model directory for MPPI (default: the suite's model, else models/trained/sim-box).
    #[arg(long)]
    pub model: Option<PathBuf>,
    /// MPPI settings as a TOML file (fields of MppiConfig with a [weights] table; defaults for
    /// what is missing). Without it, the model's own settings (`mppi.toml` in its directory)
    /// where it has them: the settings belong to the object. The flags below override it.
    #[arg(long)]
    pub mppi_config: Option<PathBuf>,
    /// MPPI samples K.
    #[arg(long)]
    pub samples: Option<usize>,
    /// MPPI horizon T.
    #[arg(long)]
    pub horizon: Option<usize>,
    /// MPPI temperature λ.
    #[arg(long)]
    pub lambda: Option<f64>,
    /// MPPI sampling variances Σv,Σω.
    #[arg(long, value_delimiter = ',')]
    pub sigma: Option<Vec<f64>>,
    /// Correlation of MPPI's sampling noise between steps (0: white, Eq 4.4).
    #[arg(long)]
    pub correlation: Option<f64>,
    /// MPPI cost weights as a TOML file (fields of CostWeights; defaults for missing ones);
    /// replaces the config's [weights].
    #[arg(long)]
    pub weights: Option<PathBuf>,
    /// Krivic et al. settings as a TOML file (fields of KrivicConfig; defaults for what is missing).
    #[arg(long)]
    pub krivic_config: Option<PathBuf>,
    /// A world for every goal in place of the suite's (a world file, TOML over the default
    /// world): an experiment, e.g. a wider bumper arc or another contact friction.
    #[arg(long)]
    pub world: Option<PathBuf>,
    /// The SAC policy directory (`pushctl sac train`; the shipped one by default).
    #[arg(long, default_value = "models/trained/sac-box")]
    pub policy: PathBuf,
    /// SAC's action: the actor's mean (deterministic) or a draw from its Gaussian, seeded with
    /// the run's seed (as SB3's `predict` acts unless told `deterministic=True`).
    #[arg(long, value_enum, default_value_t = SacAction::Mean)]
    pub sac_action: SacAction,
    /// Output folder.
    #[arg(long, default_value = "out/eval-suite")]
    pub out: PathBuf,
    /// Drive MPPI runs through the services over a loopback Zenoh mesh (simulator in lockstep,
    /// MPPI service) instead of in-process; one run at a time, at the controller's 10 Hz.
    #[arg(long)]
    pub mesh: bool,
    /// Run every MPPI episode in real time, as on the robot: each service its own process (the
    /// simulator on its real-time clock, the model server, the controller with its deadline, the
    /// planner among obstacles), one run at a time. The same episodes also run in lockstep
    /// in-process, and results.md sets the two side by side.
    #[arg(long, conflicts_with = "mesh")]
    pub realtime: bool,
    /// Run every MPPI episode through the lab's loop in the twin, in real time: the world's
    /// simulator, an OptiTrack Motive stand-in and a Husky A200 stand-in on one side, the lab's
    /// mocap service (NatNet + UKF), bridge, planner, model server and controller on the other;
    /// scored on the simulator's truth. The same episodes also run in lockstep, side by side.
    #[arg(long, conflicts_with_all = ["mesh", "realtime"])]
    pub twin: bool,
    /// The twin file of `--twin` (the stand-ins' imperfections; their defaults when absent).
    #[arg(long, requires = "twin")]
    pub twin_config: Option<PathBuf>,
    /// Precision of the network's products: f32, or bf16 where the CPU has AVX512-BF16.
    #[arg(long, default_value = "f32")]
    pub precision: Precision,
    /// Also write every run's per-step trace (poses, command, contact offset) as CSV under
    /// OUT/traces/.
    #[arg(long)]
    pub traces: bool,
    /// Probe one MPPI run instead of running the suite: "GOAL,RUN,T" (goal index, run, episode
    /// time in s). At T the run's state is held and MPPI's warm-start sequence and constant
    /// commands from standing still to the top speed, straight and turning, are scored term by
    /// term with the run's model and costs: what each push MPPI turned down would have cost.
    /// Writes OUT/probe.md and OUT/probe.json.
    #[arg(long, value_name = "GOAL,RUN,T")]
    pub probe: Option<crate::probe::ProbeAt>,
}

/// One run's record.
#[derive(Debug, Clone, Serialize)]
pub struct RunRecord {
    /// Goal.
    pub goal: [f64; 2],
    /// Method.
    pub method: String,
    /// Run index.
    pub run: usize,
    /// Seed (world parameters, initial conditions, controller noise).
    pub seed: u64,
    /// Success at the headline threshold.
    pub success: bool,
    /// Success at each threshold.
    pub success_at: Vec<bool>,
    /// How it ended: reached, stalled, timeout, contact_lost, collision.
    pub outcome: String,
    /// Whether robot or box touched an obstacle.
    pub collision: bool,
    /// Corridors planned (0 in open space).
    pub plans: usize,
    /// Control cycles whose command the collision guard replaced (by the best sample's or a
    /// stop); left out of the results when 0.
    #[serde(skip_serializing_if = "is_zero")]
    pub guarded_cycles: usize,
    /// Final distance of the object to the goal, m.
    pub accuracy_m: f64,
    /// Time to the end, s.
    pub time_s: f64,
    /// Object path length, m.
    pub path_object_m: f64,
    /// Robot path length, m.
    pub path_robot_m: f64,
    #[serde(skip)]
    robot_path: Vec<Pose2>,
    #[serde(skip)]
    object_path: Vec<Pose2>,
    #[serde(skip)]
    commands: Vec<UnicycleCommand>,
    /// Time of each pose of the paths since the episode's start, s, where the poses are not one
    /// per control step (a run over the mesh records the state stream, 120 Hz in real time);
    /// empty in lockstep, where pose i is at i · dt.
    #[serde(skip)]
    pub(crate) path_t_s: Vec<f64>,
    /// Per control step: the cycle's top sampled speed and the cost terms ([`TERMS`], the last
    /// their total) of its lowest-cost sample (empty for controllers without cost terms).
    #[serde(skip)]
    costs: Vec<(f64, Vec<f64>)>,
    /// The first corridor's circles (x, y, r), for the plot.
    #[serde(skip)]
    pub(crate) corridor: Vec<[f64; 3]>,
    /// Where and how the box left the bumper, when the run ended with contact lost.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub contact_loss: Option<ContactLoss>,
    /// The controller's control cycles, in a real-time run (`--realtime`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub cycles: Option<CycleStats>,
    /// For an object that rolls (a cylinder): how near the goal the line it rolls along from
    /// its start passes, m ([`closest_approach_along_heading`]); a push that only rolls it ends
    /// no nearer.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub rolling_line_m: Option<f64>,
}

fn is_zero(n: &usize) -> bool {
    *n == 0
}

/// [`RunRecord::rolling_line_m`] of a run in `world`: for a cylinder, how near the goal its
/// start's rolling line passes; `None` for a box, which turns as it is pushed.
pub fn rolling_line_of(world: &WorldConfig, run: &RunRecord) -> Option<f64> {
    let start = run.object_path.first()?;
    world
        .object
        .rolls_ahead()
        .then(|| closest_approach_along_heading(start, run.goal))
}

/// How a run lost contact: the simulator's reason and the robot's pose relative to the box at
/// that moment (what ends the baselines' runs).
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct ContactLoss {
    /// The simulator's reason: `off_bumper` (the contact left the bumper arc) or `separated`.
    pub reason: String,
    /// Time into the run, s.
    pub at_s: f64,
    /// The robot's heading relative to the box's, degrees.
    pub relative_heading_deg: f64,
    /// The robot's offset along the pushed face (object frame y), m.
    pub offset_m: f64,
}

impl ContactLoss {
    /// The loss with the robot and box at `robot` and `object`.
    pub fn at(reason: &str, at_s: f64, robot: &Pose2, object: &Pose2) -> Self {
        let (s, c) = object.theta.sin_cos();
        ContactLoss {
            reason: reason.to_string(),
            at_s,
            relative_heading_deg: wrap_angle(robot.theta - object.theta).to_degrees(),
            offset_m: -(robot.x - object.x) * s + (robot.y - object.y) * c,
        }
    }
}

/// Mean and standard deviation.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct Stat {
    /// Mean.
    pub mean: f64,
    /// Standard deviation.
    pub std: f64,
}

fn stat(v: &[f64]) -> Stat {
    let n = v.len().max(1) as f64;
    let mean = v.iter().sum::<f64>() / n;
    Stat {
        mean,
        std: (v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n).sqrt(),
    }
}

/// Aggregate per goal and method.
#[derive(Debug, Clone, Serialize)]
pub struct Aggregate {
    /// Goal.
    pub goal: [f64; 2],
    /// Method.
    pub method: String,
    /// Runs.
    pub runs: usize,
    /// Success rate at the headline threshold.
    pub success_rate: f64,
    /// Success rate at every threshold.
    pub success_rate_at: Vec<f64>,
    /// Final distance.
    pub accuracy_m: Stat,
    /// Time.
    pub time_s: Stat,
    /// Object path length.
    pub path_object_m: Stat,
    /// Robot path length.
    pub path_robot_m: Stat,
    /// Runs in which robot or box touched an obstacle.
    pub collisions: usize,
    /// For an object that rolls: the share of runs whose start's rolling line passes within
    /// each threshold ([`RunRecord::rolling_line_m`]).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub rolling_line_within_at: Option<Vec<f64>>,
}

#[derive(Debug, Serialize)]
struct Results {
    suite: String,
    /// How the episodes ran: "lockstep" (in-process), "mesh" (services in lockstep) or
    /// "realtime" (services as processes on the real-time clock).
    mode: &'static str,
    threshold_m: f64,
    thresholds_m: Vec<f64>,
    world: String,
    /// World per goal, where the suite names them.
    goal_worlds: Vec<String>,
    /// Planner settings used in worlds with obstacles.
    planner: Option<PlannerConfig>,
    /// The MPPI settings every MPPI run used (seed aside: run i uses suite seed + i).
    mppi: Option<MppiConfig>,
    /// The Krivic et al. settings.
    krivic: Option<KrivicConfig>,
    /// The SAC policy: its directory, name and how it was trained.
    #[serde(skip_serializing_if = "Option::is_none")]
    sac: Option<serde_json::Value>,
    results: Vec<Aggregate>,
    /// With `--realtime`: the same episodes in lockstep, in-process, per goal.
    #[serde(skip_serializing_if = "Option::is_none")]
    lockstep: Option<Vec<Aggregate>>,
    runs: Vec<RunRecord>,
}

/// Loads a built-in suite by name or a suite file by path.
pub fn load_suite(name: &str) -> Result<Suite> {
    let text = match BUILTIN.iter().find(|(n, _)| *n == name) {
        Some((_, t)) => t.to_string(),
        None => std::fs::read_to_string(name).with_context(|| {
            format!(
                "suite {name:?} is neither built in ({}) nor a readable file",
                BUILTIN.iter().map(|b| b.0).collect::<Vec<_>>().join(", ")
            )
        })?,
    };
    let suite: Suite = toml::from_str(&text).with_context(|| format!("suite {name}"))?;
    if suite.goals.is_empty() || suite.thresholds.is_empty() || suite.runs == 0 {
        bail!("suite {name}: needs goals, thresholds and runs > 0");
    }
    suite
        .rules()
        .validate()
        .map_err(|e| anyhow::anyhow!("suite {name}: {e}"))?;
    if !suite.goal_worlds.is_empty() && suite.goal_worlds.len() != suite.goals.len() {
        bail!(
            "suite {name}: {} goal_worlds for {} goals",
            suite.goal_worlds.len(),
            suite.goals.len()
        );
    }
    Ok(suite)
}

/// Initial poses of run `seed` (Table 4.2): object at the suite's position with a random heading,
/// robot in contact behind it at a random offset and relative heading.
pub fn initial_poses(world: &WorldConfig, init: &Initial, seed: u64) -> (Pose2, Pose2) {
    let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(seed ^ 0x1a17_1a1c);
    let mut u = |r: [f64; 2]| push_sim::physics::uniform(&mut rng, r);
    let theta_o = u(init.theta_o_deg).to_radians();
    let theta_r = wrap_angle(theta_o + u(init.theta_r_deg).to_radians());
    let y_r = u(init.y_r);
    let object = Pose2::new(init.object[0], init.object[1], theta_o);
    (robot_pose_in_contact(world, object, y_r, theta_r), object)
}

/// One closed-loop episode in lockstep with any controller (the services' controller code,
/// in-process). Ends when the episode rules say so, contact is lost or, in a world with obstacles,
/// robot or box touches one. With `planner` settings the planner runs on every scan (Sec 4.1.3)
/// and hands its corridor to the controller.
pub fn run_episode(
    world: &WorldConfig,
    suite: &Suite,
    goal: [f64; 2],
    run: usize,
    controller: &mut dyn Controller,
    planner: Option<PlannerConfig>,
) -> RunRecord {
    let seed = suite.seed + run as u64;
    let (robot0, object0) = initial_poses(world, &suite.initial, seed);
    let mut sim = Simulator::new(world.clone(), seed);
    sim.reset(seed, Some((robot0, object0)));
    controller.reset();
    controller.set_corridor(None);
    let mut clutter = planner.map(|cfg| EpisodePlanner::new(cfg, goal));
    let mut first_corridor: Vec<[f64; 3]> = Vec::new();
    let mut collision = false;
    let mut tracker = EpisodeTracker::new(suite.rules());
    let (mut robot_path, mut object_path) = (vec![robot0], vec![object0]);
    let mut commands = Vec::new();
    let mut costs = Vec::new();
    let mut contact_loss = None;
    let mut guarded_cycles = 0;
    let outcome;
    loop {
        let s = sim.snapshot();
        let d = (s.object.pose.x - goal[0]).hypot(s.object.pose.y - goal[1]);
        if let Some(end) = tracker.observe(d, s.time) {
            outcome = end.as_str().to_string();
            break;
        }
        if let Some(p) = clutter.as_mut() {
            if sim.scan_due() && p.on_scan(&mut sim) {
                if first_corridor.is_empty() {
                    first_corridor = p
                        .corridor()
                        .map(|f| f.points.iter().map(|q| [q.x, q.y, q.radius]).collect())
                        .unwrap_or_default();
                }
                controller.set_corridor(p.corridor().cloned());
            }
        }
        let command = controller.command(&s.robot, &s.object, goal);
        commands.push(command);
        if let Some(r) = controller.last_report() {
            guarded_cycles += usize::from(r.guard != GuardVerdict::Clear);
            // The lowest sample cost is the best sample's total.
            costs.push((
                r.v_max,
                r.terms.iter().map(|t| t.best).chain([r.min_cost]).collect(),
            ));
        }
        let events = sim.step(command);
        let after = sim.snapshot();
        robot_path.push(after.robot.pose);
        object_path.push(after.object.pose);
        if events
            .iter()
            .any(|e| matches!(e, SimEvent::Collision { .. }))
        {
            collision = true;
            outcome = "collision".to_string();
            break;
        }
        if let Some(reason) = events.iter().find_map(|e| match e {
            SimEvent::ContactLost { reason } => Some(*reason),
            _ => None,
        }) {
            contact_loss = Some(ContactLoss::at(
                reason,
                after.time,
                &after.robot.pose,
                &after.object.pose,
            ));
            outcome = "contact_lost".to_string();
            break;
        }
    }
    let mut rec = finish(
        suite,
        goal,
        controller.name(),
        run,
        seed,
        outcome,
        sim.snapshot().status,
        robot_path,
        object_path,
        commands,
        sim.time(),
    );
    rec.collision = collision;
    rec.plans = clutter.as_ref().map_or(0, |p| p.replanner.plans);
    rec.guarded_cycles = guarded_cycles;
    rec.corridor = first_corridor;
    rec.costs = costs;
    rec.contact_loss = contact_loss;
    rec
}

#[allow(clippy::too_many_arguments)]
pub(crate) fn finish(
    suite: &Suite,
    goal: [f64; 2],
    method: &str,
    run: usize,
    seed: u64,
    outcome: String,
    status: ContactStatus,
    robot_path: Vec<Pose2>,
    object_path: Vec<Pose2>,
    commands: Vec<UnicycleCommand>,
    time: f64,
) -> RunRecord {
    let last = object_path.last().copied().unwrap_or_default();
    let accuracy = (last.x - goal[0]).hypot(last.y - goal[1]);
    let ok = !matches!(outcome.as_str(), "contact_lost" | "timeout" | "collision")
        && status == ContactStatus::OnBumper;
    let success_at: Vec<bool> = suite
        .thresholds
        .iter()
        .map(|t| ok && accuracy < *t)
        .collect();
    RunRecord {
        goal,
        method: method.into(),
        run,
        seed,
        success: success_at[0],
        success_at,
        outcome,
        collision: false,
        plans: 0,
        guarded_cycles: 0,
        accuracy_m: accuracy,
        time_s: time,
        path_object_m: push_models::path_length(&object_path),
        path_robot_m: push_models::path_length(&robot_path),
        robot_path,
        object_path,
        commands,
        path_t_s: Vec::new(),
        costs: Vec::new(),
        corridor: Vec::new(),
        contact_loss: None,
        cycles: None,
        rolling_line_m: None,
    }
}

/// Per-step CSV of one run: time, robot and object poses, the command that followed, the robot's
/// offset along the pushed face and its heading relative to the object; for MPPI also the cycle's
/// top sampled speed and the cost terms of its lowest-cost sample (`cost_<term>`), which show
/// what holds a controller still.
fn write_trace(path: &Path, run: &RunRecord, dt: f64) -> Result<()> {
    let mut out = String::from(
        "t,robot_x,robot_y,robot_theta,object_x,object_y,object_theta,v,omega,y_r,theta_r_rel",
    );
    if !run.costs.is_empty() {
        out.push_str(",v_max");
        TERMS
            .iter()
            .for_each(|t| out.push_str(&format!(",cost_{t}")));
    }
    out.push('\n');
    for (i, (r, o)) in run.robot_path.iter().zip(&run.object_path).enumerate() {
        let c = run.commands.get(i).copied().unwrap_or_default();
        let t = run.path_t_s.get(i).copied().unwrap_or(i as f64 * dt);
        let (s, co) = o.theta.sin_cos();
        let y_r = -(r.x - o.x) * s + (r.y - o.y) * co;
        let rel = wrap_angle(r.theta - o.theta);
        out.push_str(&format!(
            "{:.3},{:.4},{:.4},{:.4},{:.4},{:.4},{:.4},{:.3},{:.3},{:.4},{:.4}",
            t, r.x, r.y, r.theta, o.x, o.y, o.theta, c.v, c.omega, y_r, rel
        ));
        if !run.costs.is_empty() {
            // The last pose has no cycle after it: empty cells.
            match run.costs.get(i) {
                Some((v_max, terms)) => {
                    out.push_str(&format!(",{v_max:.3}"));
                    terms.iter().for_each(|x| out.push_str(&format!(",{x:.4}")));
                }
                None => out.push_str(&",".repeat(TERMS.len() + 1)),
            }
        }
        out.push('\n');
    }
    std::fs::write(path, out).with_context(|| format!("writing {}", path.display()))
}

fn aggregate(suite: &Suite, goal: [f64; 2], method: &str, runs: &[&RunRecord]) -> Aggregate {
    let n = runs.len().max(1) as f64;
    let f = |g: fn(&RunRecord) -> f64| stat(&runs.iter().map(|r| g(r)).collect::<Vec<_>>());
    Aggregate {
        goal,
        method: method.into(),
        runs: runs.len(),
        success_rate: runs.iter().filter(|r| r.success).count() as f64 / n,
        success_rate_at: (0..suite.thresholds.len())
            .map(|i| runs.iter().filter(|r| r.success_at[i]).count() as f64 / n)
            .collect(),
        accuracy_m: f(|r| r.accuracy_m),
        time_s: f(|r| r.time_s),
        path_object_m: f(|r| r.path_object_m),
        path_robot_m: f(|r| r.path_robot_m),
        collisions: runs.iter().filter(|r| r.collision).count(),
        rolling_line_within_at: runs
            .iter()
            .map(|r| r.rolling_line_m)
            .collect::<Option<Vec<f64>>>()
            .filter(|v| !v.is_empty())
            .map(|lines| {
                suite
                    .thresholds
                    .iter()
                    .map(|t| lines.iter().filter(|d| *d < t).count() as f64 / n)
                    .collect()
            }),
    }
}

/// The model an evaluation's MPPI runs use: `--model`, else the suite's, else `sim-box`.
pub fn model_of(args: &EvalArgs, suite: &Suite) -> PathBuf {
    args.model.clone().unwrap_or_else(|| suite.model_dir())
}

/// The MPPI settings of an evaluation: the file (or the model's own `mppi.toml`, or the
/// defaults), then the flags.
fn mppi_settings(args: &EvalArgs, model: &Path) -> Result<MppiConfig> {
    let file = args
        .mppi_config
        .clone()
        .or_else(|| push_controller::model_mppi_settings(model));
    let mut cfg: MppiConfig = push_controller::read_settings(file.as_deref(), "MPPI settings")?;
    if let Some(p) = &args.weights {
        cfg.weights = push_controller::read_settings(Some(p), "weights")?;
    }
    cfg.samples = args.samples.unwrap_or(cfg.samples);
    cfg.horizon = args.horizon.unwrap_or(cfg.horizon);
    cfg.lambda = args.lambda.unwrap_or(cfg.lambda);
    cfg.noise_correlation = args.correlation.unwrap_or(cfg.noise_correlation);
    if let Some(s) = &args.sigma {
        let [sv, sw] = s[..] else {
            bail!("--sigma takes two values: Σv,Σω")
        };
        cfg.sigma = [sv, sw];
    }
    cfg.validate()
        .map_err(|e| anyhow::anyhow!("MPPI settings: {e}"))?;
    Ok(cfg)
}

/// The in-process MPPI controller of one run: the evaluation's settings with the run's seed, the
/// world's robot and push geometry and its kinematic substeps.
fn mppi_controller<'a>(
    base: MppiConfig,
    seed: u64,
    world: &WorldConfig,
    predictor: &'a Predictor,
) -> MppiController<'a> {
    MppiController {
        mppi: Mppi::new(
            MppiConfig { seed, ..base },
            world.robot.limits,
            world.push_geometry(),
        ),
        predictor,
        substeps: world.physics.substeps as usize,
        last: None,
    }
}

/// `pushctl eval`
pub fn run(args: &EvalArgs) -> Result<()> {
    let mut suite = load_suite(&args.suite)?;
    if let Some(r) = args.runs {
        suite.runs = r;
    }
    if let Some(w) = &args.world {
        suite.world = Some(w.clone());
        suite.goal_worlds.clear();
    }
    let worlds: Vec<WorldConfig> = (0..suite.goals.len())
        .map(|i| {
            WorldConfig::load_or_default(suite.world_of(i))
                .with_context(|| format!("world of goal {i}"))
        })
        .collect::<Result<_>>()?;
    let world = &worlds[0];
    let planner_cfg = push_planner::read_config(suite.planner.as_deref())?;
    // The planner runs in worlds with obstacles.
    let planner_of = |i: usize| (!worlds[i].obstacles.is_empty()).then_some(planner_cfg);
    // The predictor, and the model's name (which `--realtime` asks the model server for).
    let model = model_of(args, &suite);
    let (predictor, model_name) = if args.methods.iter().any(|m| m == "mppi") {
        let (e, card) = load(&model).with_context(|| format!("loading {}", model.display()))?;
        (Some(Predictor::new(&e, args.precision)), card.name)
    } else {
        (None, String::new())
    };
    for m in &args.methods {
        if !matches!(m.as_str(), "mppi" | "krivic" | "sac") {
            bail!("unknown method {m:?}: expected mppi, krivic or sac");
        }
    }
    let sac = if args.methods.iter().any(|m| m == "sac") {
        let (p, card) = load_policy(&args.policy)
            .with_context(|| format!("loading the SAC policy {}", args.policy.display()))?;
        // The card's log-std bounds, read once for every run's sampled actions.
        let bounds = card.log_std_bounds();
        Some((std::sync::Arc::new(p), card, bounds))
    } else {
        None
    };
    let base = mppi_settings(args, &model)?;
    if let Some(at) = args.probe {
        let Some(p) = predictor.as_ref() else {
            bail!("--probe probes an MPPI run: add mppi to --methods");
        };
        let Some(world) = worlds.get(at.goal) else {
            bail!(
                "--probe: goal index {} is not in the suite ({} goals)",
                at.goal,
                suite.goals.len()
            );
        };
        let controller = mppi_controller(base, suite.seed + at.run as u64, world, p);
        let report = crate::probe::probe_run(world, &suite, at, controller, planner_of(at.goal))?;
        let md = crate::probe::probe_markdown(&report);
        std::fs::create_dir_all(&args.out)
            .with_context(|| format!("creating {}", args.out.display()))?;
        std::fs::write(args.out.join("probe.md"), &md)?;
        std::fs::write(
            args.out.join("probe.json"),
            serde_json::to_string_pretty(&report)?,
        )?;
        println!("{md}\nwritten to {}", args.out.display());
        return Ok(());
    }
    let krivic: KrivicConfig =
        push_controller::read_settings(args.krivic_config.as_deref(), "Krivic settings")?;
    let jobs: Vec<(String, usize, usize)> = args
        .methods
        .iter()
        .flat_map(|m| {
            (0..suite.goals.len())
                .flat_map(move |g| (0..suite.runs).map(move |r| (m.clone(), g, r)))
        })
        .collect();
    if args.mesh || args.realtime || args.twin {
        if let Some(m) = args.methods.iter().find(|m| *m != "mppi") {
            bail!("--mesh, --realtime and --twin drive the MPPI service only, not {m:?}");
        }
    }
    if args.mesh && worlds.iter().any(|w| !w.obstacles.is_empty()) {
        bail!("--mesh runs obstacle-free suites only (the planner service is not in its mesh)");
    }
    let in_process = |jobs: &[(String, usize, usize)], label: &'static str| -> Vec<RunRecord> {
        let bar = crate::progress::bar(jobs.len() as u64, label);
        let runs = jobs
            .par_iter()
            .map(|(m, gi, r)| {
                let seed = suite.seed + *r as u64;
                let (world, g) = (&worlds[*gi], suite.goals[*gi]);
                let rec = match (m.as_str(), predictor.as_ref(), sac.as_ref()) {
                    ("mppi", Some(p), _) => run_episode(
                        world,
                        &suite,
                        g,
                        *r,
                        &mut mppi_controller(base, seed, world, p),
                        planner_of(*gi),
                    ),
                    ("sac", _, Some((p, card, bounds))) => run_episode(
                        world,
                        &suite,
                        g,
                        *r,
                        &mut SacController::from_card(p.clone(), card, world.robot.limits)
                            .with_action(args.sac_action, seed, *bounds),
                        planner_of(*gi),
                    ),
                    _ => run_episode(
                        world,
                        &suite,
                        g,
                        *r,
                        &mut Krivic::new(krivic, world.robot.limits),
                        planner_of(*gi),
                    ),
                };
                bar.inc(1);
                rec
            })
            .collect();
        bar.finish_and_clear();
        runs
    };
    let (mode, mut runs, lockstep_runs) = if args.mesh {
        let predictor = predictor.as_ref().context("no model loaded")?;
        let bar = crate::progress::bar(jobs.len() as u64, "episodes over the mesh");
        let mut runs = Vec::new();
        for (_, gi, r) in &jobs {
            let g = &suite.goals[*gi];
            let rec = tokio::task::block_in_place(|| {
                tokio::runtime::Handle::current().block_on(crate::eval_mesh::run_episode_mesh(
                    &worlds[*gi],
                    &suite,
                    *g,
                    *r,
                    base,
                    predictor,
                ))
            })
            .with_context(|| format!("run {r} to ({}, {}) over the mesh", g[0], g[1]))?;
            bar.inc(1);
            runs.push(rec);
        }
        bar.finish_and_clear();
        ("mesh", runs, None)
    } else if args.realtime || args.twin {
        let runs = realtime_runs(args, &suite, &worlds, &jobs, &base, &model_name)?;
        (
            if args.twin { "twin" } else { "realtime" },
            runs,
            Some(in_process(&jobs, "the same episodes in lockstep")),
        )
    } else {
        ("lockstep", in_process(&jobs, "episodes"), None)
    };
    for r in &mut runs {
        let gi = suite.goals.iter().position(|g| *g == r.goal).unwrap_or(0);
        r.rolling_line_m = rolling_line_of(&worlds[gi], r);
    }
    let mut results = Vec::new();
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    for m in &args.methods {
        for (gi, g) in suite.goals.iter().enumerate() {
            let these: Vec<&RunRecord> = runs
                .iter()
                .filter(|r| &r.method == m && r.goal == *g)
                .collect();
            results.push(aggregate(&suite, *g, m, &these));
            plot_goal(
                &args.out.join(format!("{}_{}_{}.png", m, g[0], g[1])),
                &these,
                &worlds[gi],
                *g,
                &suite
                    .world_of(gi)
                    .map_or("default".to_string(), |p| p.display().to_string()),
                suite.thresholds[0],
            )?;
        }
    }
    if args.traces {
        let dir = args.out.join("traces");
        std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
        for r in &runs {
            write_trace(
                &dir.join(format!(
                    "{}_{}_{}_{}.csv",
                    r.method, r.goal[0], r.goal[1], r.run
                )),
                r,
                world.physics.control_dt,
            )?;
        }
    }
    let lockstep = lockstep_runs.as_ref().map(|l| {
        let mut aggregates = Vec::new();
        for m in &args.methods {
            for g in &suite.goals {
                let these: Vec<&RunRecord> = l
                    .iter()
                    .filter(|r| &r.method == m && r.goal == *g)
                    .collect();
                aggregates.push(aggregate(&suite, *g, m, &these));
            }
        }
        aggregates
    });
    let report = Results {
        suite: suite.name.clone(),
        mode,
        threshold_m: suite.thresholds[0],
        thresholds_m: suite.thresholds.clone(),
        world: suite
            .world
            .as_ref()
            .map_or("default".into(), |p| p.display().to_string()),
        goal_worlds: suite
            .goal_worlds
            .iter()
            .map(|p| p.display().to_string())
            .collect(),
        planner: worlds
            .iter()
            .any(|w| !w.obstacles.is_empty())
            .then_some(planner_cfg),
        mppi: args.methods.iter().any(|m| m == "mppi").then_some(base),
        krivic: args.methods.iter().any(|m| m == "krivic").then_some(krivic),
        sac: sac.as_ref().map(|(_, c, _)| {
            serde_json::json!({
                "policy": args.policy,
                "name": c.name,
                "training": c.training,
                "metrics": c.metrics,
            })
        }),
        results: results.clone(),
        lockstep: lockstep.clone(),
        runs,
    };
    std::fs::write(
        args.out.join("results.json"),
        serde_json::to_string_pretty(&report)?,
    )?;
    let mut md = markdown(&suite, &results);
    md += &endings_markdown(&args.methods, &suite.goals, &report.runs);
    md += &rolling_line_markdown(&suite, &results, &report.runs);
    if let Some(l) = &lockstep {
        md += &realtime_markdown(&results, l, &report.runs);
        md += &latency_markdown(&results, &report.runs, args.twin);
    }
    std::fs::write(args.out.join("results.md"), &md)?;
    println!("{md}");
    println!("written to {}", args.out.display());
    Ok(())
}

/// `--realtime` and `--twin`: every MPPI episode of `jobs` with the services as processes on the
/// real-time clock (in the twin, through the lab's loop), one at a time. Each finished run is
/// appended to `OUT/<mode>/runs.jsonl` at once, so an evaluation stopped part-way keeps what it
/// measured.
fn realtime_runs(
    args: &EvalArgs,
    suite: &Suite,
    worlds: &[WorldConfig],
    jobs: &[(String, usize, usize)],
    base: &MppiConfig,
    model_name: &str,
) -> Result<Vec<RunRecord>> {
    use std::io::Write;
    let dir = args.out.join(if args.twin { "twin" } else { "realtime" });
    std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
    let mppi_config = dir.join("mppi.toml");
    std::fs::write(&mppi_config, toml::to_string(base)?)
        .with_context(|| format!("writing {}", mppi_config.display()))?;
    let stack = crate::eval_mesh::RealtimeStack {
        // `eval` is a `pushctl` command: the services are this binary's own subcommands.
        exe: std::env::current_exe().context("locating pushctl")?,
        model: model_of(args, suite),
        model_name: model_name.to_string(),
        mppi_config,
        planner_config: suite.planner.clone(),
        precision: args.precision,
        logs: dir.join("logs"),
    };
    let jsonl_path = dir.join("runs.jsonl");
    let mut jsonl = std::fs::File::create(&jsonl_path)
        .with_context(|| format!("creating {}", jsonl_path.display()))?;
    let twin = crate::eval_twin::TwinStack {
        realtime: stack.clone(),
        twin_config: args.twin_config.clone(),
    };
    let label = if args.twin {
        "episodes in the twin"
    } else {
        "episodes in real time"
    };
    let bar = crate::progress::bar(jobs.len() as u64, label);
    let mut runs = Vec::new();
    for (_, gi, r) in jobs {
        let g = suite.goals[*gi];
        let (world_arg, world) = (suite.world_of(*gi), &worlds[*gi]);
        let rec = tokio::task::block_in_place(|| {
            tokio::runtime::Handle::current().block_on(async {
                if args.twin {
                    crate::eval_twin::run_episode_twin(&twin, world_arg, world, suite, g, *r).await
                } else {
                    crate::eval_mesh::run_episode_realtime(&stack, world_arg, world, suite, g, *r)
                        .await
                }
            })
        })
        .with_context(|| format!("run {r} to ({}, {}) ({label})", g[0], g[1]))?;
        writeln!(jsonl, "{}", serde_json::to_string(&rec)?)
            .with_context(|| format!("writing {}", jsonl_path.display()))?;
        bar.inc(1);
        runs.push(rec);
    }
    bar.finish_and_clear();
    Ok(runs)
}

/// `--realtime`'s side-by-side table: per goal, lockstep against real time, and the real-time
/// runs' control cycles.
fn realtime_markdown(realtime: &[Aggregate], lockstep: &[Aggregate], runs: &[RunRecord]) -> String {
    let mut md = String::from(
        "\n## Real time against lockstep (the same seeds)\n\nReal time: every service its own process, the simulator on its real-time clock (10 Hz), the controller's rollouts on the model server with its in-process fallback and anytime K. Lockstep: the same episodes in-process, where the controller's time is free.\n\n| goal | success lockstep | success real time | accuracy lockstep [m] | accuracy real time [m] | time lockstep [s] | time real time [s] | cycles | missed periods | remote | fallbacks | cycle p50 / p99 [ms] | K min / median |\n|---|---|---|---|---|---|---|---|---|---|---|---|---|\n",
    );
    for rt in realtime {
        let Some(ls) = lockstep
            .iter()
            .find(|l| l.goal == rt.goal && l.method == rt.method)
        else {
            continue;
        };
        let cycles: Vec<&crate::cycles::CycleStats> = runs
            .iter()
            .filter(|r| r.goal == rt.goal && r.method == rt.method)
            .filter_map(|r| r.cycles.as_ref())
            .collect();
        let sum =
            |f: fn(&crate::cycles::CycleStats) -> u64| cycles.iter().map(|c| f(c)).sum::<u64>();
        let n = sum(|c| c.cycles);
        let p50 = cycles.iter().map(|c| c.cycle_ms_p50).fold(0.0, f64::max);
        let p99 = cycles.iter().map(|c| c.cycle_ms_p99).fold(0.0, f64::max);
        let k_min = cycles.iter().map(|c| c.samples_min).min().unwrap_or(0);
        let mut k_med: Vec<u32> = cycles.iter().map(|c| c.samples_p50).collect();
        k_med.sort_unstable();
        md += &format!(
            "| ({}, {}) | {:.2} | {:.2} | {:.3} ± {:.3} | {:.3} ± {:.3} | {:.1} ± {:.1} | {:.1} ± {:.1} | {} | {} | {:.1} % | {} | ≤ {:.1} / ≤ {:.1} | {} / {} |\n",
            rt.goal[0],
            rt.goal[1],
            ls.success_rate,
            rt.success_rate,
            ls.accuracy_m.mean,
            ls.accuracy_m.std,
            rt.accuracy_m.mean,
            rt.accuracy_m.std,
            ls.time_s.mean,
            ls.time_s.std,
            rt.time_s.mean,
            rt.time_s.std,
            n,
            sum(|c| c.missed_periods),
            100.0 * sum(|c| c.remote) as f64 / n.max(1) as f64,
            sum(|c| c.fallbacks),
            p50,
            p99,
            k_min,
            k_med.get(k_med.len() / 2).copied().unwrap_or(0),
        );
    }
    md += "\nCycle p50 / p99: the largest of the runs' own percentiles. Remote: the share of cycles the model server served within the deadline.\n";
    md
}

/// The latency chain per goal: the age of the state each cycle planned on, the cycle's time,
/// and (in the twin) the time from the cycle's start to its command on the robot's ROS side;
/// each the largest of the runs' own percentiles.
fn latency_markdown(results: &[Aggregate], runs: &[RunRecord], twin: bool) -> String {
    let mut md = format!(
        "\n## The latency chain{}\n\n| goal | state age p50 / p99 [ms] | cycle p50 / p99 [ms] | cycle start to command on ROS p50 / p99 [ms] |\n|---|---|---|---|\n",
        if twin {
            " (state: from the mocap frame's mid-exposure; ROS: the A200's cmd_vel)"
        } else {
            ""
        }
    );
    let worst = |v: &mut dyn Iterator<Item = Option<f64>>| {
        v.flatten()
            .fold(None, |m: Option<f64>, x| Some(m.map_or(x, |m| m.max(x))))
    };
    let pair = |a: Option<f64>, b: Option<f64>| match (a, b) {
        (Some(a), Some(b)) => format!("{a:.1} / {b:.1}"),
        _ => "–".to_string(),
    };
    for r in results {
        let cycles: Vec<&crate::cycles::CycleStats> = runs
            .iter()
            .filter(|x| x.goal == r.goal && x.method == r.method)
            .filter_map(|x| x.cycles.as_ref())
            .collect();
        let get = |f: fn(&crate::cycles::CycleStats) -> Option<f64>| {
            worst(&mut cycles.iter().map(|c| f(c)))
        };
        md += &format!(
            "| ({}, {}) | {} | {} | {} |\n",
            r.goal[0],
            r.goal[1],
            pair(get(|c| c.state_age_ms_p50), get(|c| c.state_age_ms_p99)),
            pair(get(|c| Some(c.cycle_ms_p50)), get(|c| Some(c.cycle_ms_p99))),
            pair(get(|c| c.to_ros_ms_p50), get(|c| c.to_ros_ms_p99)),
        );
    }
    md
}

fn plot_goal(
    path: &Path,
    runs: &[&RunRecord],
    world: &WorldConfig,
    goal: [f64; 2],
    world_name: &str,
    threshold: f64,
) -> Result<()> {
    // Every run's box path (red) and robot path (blue); box outlines of the first run (grey).
    let first = runs.first();
    let method = first.map_or("", |r| r.method.as_str());
    let reached = runs.iter().filter(|r| r.success).count();
    let title = format!(
        "{method} to ({}, {}) in the {world_name} world: {reached} of {} runs within {threshold} m",
        goal[0],
        goal[1],
        runs.len()
    );
    let others: Vec<Vec<Pose2>> = runs.iter().skip(1).map(|r| r.object_path.clone()).collect();
    let other_robots: Vec<Vec<Pose2>> = runs.iter().skip(1).map(|r| r.robot_path.clone()).collect();
    trajectory_plot(
        path,
        &TrajectoryPlot {
            title: &title,
            robot: first.map_or(&[][..], |r| &r.robot_path[..]),
            object: first.map_or(&[][..], |r| &r.object_path[..]),
            object_name: world.object.shape.as_str(),
            goal,
            box_half: [world.object.half_x(), world.object.half_y()],
            outline_every: 10,
            obstacles: &crate::clutter::obstacle_rects(world),
            corridor: first.map_or(&[][..], |r| &r.corridor[..]),
            extra_objects: &others,
            extra_robots: &other_robots,
        },
    )
}

fn markdown(suite: &Suite, results: &[Aggregate]) -> String {
    let mut md = format!(
        "# {} ({} runs per goal, default world unless stated)\n\n",
        suite.name, suite.runs
    );
    md += &format!(
        "| goal | method | success @{} m | success @{} m | accuracy [m] | time [s] | object path [m] | robot path [m] | collisions |\n|---|---|---|---|---|---|---|---|---|\n",
        suite.thresholds[0],
        suite.thresholds.get(1).copied().unwrap_or(suite.thresholds[0])
    );
    for a in results {
        md += &format!(
            "| ({}, {}) | {} | {:.2} | {:.2} | {:.3} ± {:.3} | {:.1} ± {:.1} | {:.2} ± {:.2} | {:.2} ± {:.2} | {} |\n",
            a.goal[0],
            a.goal[1],
            a.method,
            a.success_rate_at[0],
            a.success_rate_at.get(1).copied().unwrap_or(a.success_rate_at[0]),
            a.accuracy_m.mean,
            a.accuracy_m.std,
            a.time_s.mean,
            a.time_s.std,
            a.path_object_m.mean,
            a.path_object_m.std,
            a.path_robot_m.mean,
            a.path_robot_m.std,
            a.collisions
        );
    }
    md += "\nPlots: `<method>_<gx>_<gy>.png`, box paths of every run (red), robot paths (blue), box outlines of the first run (grey), goal (green), obstacles (black), the first run's first corridor (green circles).\n";
    md
}

/// "Within reach of the rolling line" (an object that rolls): per goal and method, the share of
/// runs whose start's rolling line passes within each threshold beside the success at it, and the
/// runs that differ (within reach and failed: the controller's; beyond it and succeeded: the
/// object was turned). Empty for a box.
fn rolling_line_markdown(suite: &Suite, results: &[Aggregate], runs: &[RunRecord]) -> String {
    if results.iter().all(|a| a.rolling_line_within_at.is_none()) {
        return String::new();
    }
    let t = &suite.thresholds;
    let mut md = String::from(
        "\n## Within reach of the rolling line\n\nA cylinder pushed from behind rolls along its own x axis; turning it on its line contact costs the floor's friction, many times the rolling resistance a push meets. Per goal: the share of runs whose start's rolling line (forward) passes within each threshold of the goal, beside the success at that threshold; the runs (seed) that were within reach at the first threshold and failed, and those beyond it that succeeded.\n\n",
    );
    md += "| goal | method |";
    for x in t {
        md += &format!(" line within {x} m | success @{x} m |");
    }
    md += " within reach, failed | beyond, succeeded |\n|---|---|";
    md += &"---|---|".repeat(t.len());
    md += "---|---|\n";
    for a in results {
        let Some(within) = &a.rolling_line_within_at else {
            continue;
        };
        md += &format!("| ({}, {}) | {} |", a.goal[0], a.goal[1], a.method);
        for (w, s) in within.iter().zip(&a.success_rate_at) {
            md += &format!(" {w:.2} | {s:.2} |");
        }
        let these = runs
            .iter()
            .filter(|r| r.goal == a.goal && r.method == a.method);
        let list = |pick: &dyn Fn(&RunRecord) -> bool| {
            let v: Vec<String> = these
                .clone()
                .filter(|r| pick(r))
                .map(|r| r.seed.to_string())
                .collect();
            if v.is_empty() {
                "none".to_string()
            } else {
                v.join(", ")
            }
        };
        let reach = |r: &RunRecord| r.rolling_line_m.is_some_and(|d| d < t[0]);
        md += &format!(
            " {} | {} |\n",
            list(&|r| reach(r) && !r.success),
            list(&|r| !reach(r) && r.success)
        );
    }
    md
}

/// "How the runs ended": per goal and method, the count of each outcome, and for the runs that
/// lost contact the simulator's reason, when, and the robot's median |heading| relative to the
/// box and |offset| along its face at that moment.
fn endings_markdown(methods: &[String], goals: &[[f64; 2]], runs: &[RunRecord]) -> String {
    let mut md = String::from(
        "\n## How the runs ended\n\n| goal | method | reached | stalled | timeout | contact lost (off bumper / separated) | collision | at [s] | relative heading at loss, median abs. [deg] | offset at loss, median abs. [m] |\n|---|---|---|---|---|---|---|---|---|---|\n",
    );
    let median = |mut v: Vec<f64>| -> String {
        if v.is_empty() {
            return "–".into();
        }
        v.sort_by(f64::total_cmp);
        format!("{:.2}", v[v.len() / 2])
    };
    for m in methods {
        for g in goals {
            let these: Vec<&RunRecord> = runs
                .iter()
                .filter(|r| &r.method == m && r.goal == *g)
                .collect();
            let count = |o: &str| these.iter().filter(|r| r.outcome == o).count();
            let losses: Vec<&ContactLoss> = these
                .iter()
                .filter_map(|r| r.contact_loss.as_ref())
                .collect();
            let off = losses.iter().filter(|l| l.reason == "off_bumper").count();
            md += &format!(
                "| ({}, {}) | {m} | {} | {} | {} | {} ({off} / {}) | {} | {} | {} | {} |\n",
                g[0],
                g[1],
                count("reached"),
                count("stalled"),
                count("timeout"),
                count("contact_lost"),
                losses.len() - off,
                count("collision"),
                median(losses.iter().map(|l| l.at_s).collect()),
                median(
                    losses
                        .iter()
                        .map(|l| l.relative_heading_deg.abs())
                        .collect()
                ),
                median(losses.iter().map(|l| l.offset_m.abs()).collect()),
            );
        }
    }
    md
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_contact_loss_records_the_robots_pose_relative_to_the_box() {
        // Box turned by 90°, robot behind it 0.1 m to its left and turned 35° further.
        let object = Pose2::new(1.0, 2.0, std::f64::consts::FRAC_PI_2);
        let robot = Pose2::new(
            0.9,
            2.0 - 0.655,
            std::f64::consts::FRAC_PI_2 + 35f64.to_radians(),
        );
        let l = ContactLoss::at("off_bumper", 3.2, &robot, &object);
        assert!((l.relative_heading_deg - 35.0).abs() < 1e-9);
        assert!((l.offset_m - 0.1).abs() < 1e-9, "{l:?}");
        assert_eq!(l.reason, "off_bumper");
    }

    #[test]
    fn a_trace_gives_each_pose_its_own_time_and_command() {
        let suite = load_suite("table-5.2").unwrap();
        let poses = vec![Pose2::new(0.0, 0.0, 0.0), Pose2::new(0.01, 0.0, 0.0)];
        let objects = vec![Pose2::new(0.6, 0.0, 0.0), Pose2::new(0.61, 0.0, 0.0)];
        let commands = vec![
            UnicycleCommand::default(),
            UnicycleCommand {
                v: 0.25,
                omega: -0.5,
            },
        ];
        let mut run = finish(
            &suite,
            [3.0, 0.0],
            "mppi",
            0,
            0,
            "timeout".into(),
            ContactStatus::OnBumper,
            poses,
            objects,
            commands,
            0.1,
        );
        let dir = std::env::temp_dir().join(format!("push-trace-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("t.csv");
        let rows = |path: &Path| -> Vec<Vec<String>> {
            std::fs::read_to_string(path)
                .unwrap()
                .lines()
                .skip(1)
                .map(|l| l.split(',').map(str::to_string).collect())
                .collect()
        };
        // Lockstep: one pose per control step.
        write_trace(&path, &run, 0.1).unwrap();
        let lockstep = rows(&path);
        assert_eq!(lockstep[1][0], "0.100");
        // Over the mesh: the state stream's own times (here 120 Hz), and the command heard.
        run.path_t_s = vec![0.0, 1.0 / 120.0];
        write_trace(&path, &run, 0.1).unwrap();
        let mesh = rows(&path);
        assert_eq!(mesh[0][0], "0.000");
        assert_eq!(mesh[1][0], "0.008");
        assert_eq!(
            (mesh[1][7].as_str(), mesh[1][8].as_str()),
            ("0.250", "-0.500")
        );
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn the_built_in_suites_are_the_thesis_benchmark() {
        let t52 = load_suite("table-5.2").unwrap();
        assert_eq!(t52.runs, 30);
        assert_eq!(
            t52.goals,
            vec![
                [3.0, 0.0],
                [2.0, 1.0],
                [4.0, 2.0],
                [5.5, 2.0],
                [3.0, -1.0],
                [3.0, -1.5]
            ]
        );
        assert_eq!(t52.time_limit, 30.0);
        assert!(t52.world_of(0).is_none(), "the default world");
        let t53 = load_suite("table-5.3").unwrap();
        assert_eq!(t53.goals, vec![[7.5, 3.5], [5.5, 0.0]]);
        assert_eq!(t53.world_of(1), Some(Path::new("obstacles-2")));
        assert_eq!(t53.time_limit, 90.0);
        // The suites of objects that stop with the robot end a run only near the goal; the
        // cylinder rolled ahead wherever it comes to rest within the headline threshold.
        for name in [
            "table-5.2",
            "table-5.3",
            "appendix-b1",
            "appendix-b2",
            "clutter",
        ] {
            assert_eq!(load_suite(name).unwrap().stall_radius, 0.15, "{name}");
        }
        let side = load_suite("appendix-b1-side").unwrap();
        assert_eq!(side.stall_radius, side.thresholds[0]);
    }

    #[test]
    fn every_built_in_suites_starts_and_goals_are_free_and_its_model_loads() {
        for (name, _) in BUILTIN {
            let suite = load_suite(name).unwrap();
            let model = suite.model_dir();
            assert!(load(&model).is_ok(), "{name}: model {}", model.display());
            for (g, goal) in suite.goals.iter().enumerate() {
                let world = WorldConfig::load_or_default(suite.world_of(g)).unwrap();
                let sim = Simulator::new(world.clone(), 0);
                // The goal leaves room for the box: its footprint there, at any heading,
                // touches no obstacle.
                for theta in crate::clutter::goal_headings() {
                    assert!(
                        !crate::clutter::object_touches_obstacle(&world, *goal, theta),
                        "{name}: the box at the goal {goal:?} (heading {theta:.2}) touches an obstacle"
                    );
                }
                for run in 0..suite.runs {
                    let (robot, object) =
                        initial_poses(&world, &suite.initial, suite.seed + run as u64);
                    if let Err(e) = sim.check_start(robot, object) {
                        panic!("{name}: goal {goal:?} run {run}: {e}");
                    }
                }
            }
        }
    }

    #[test]
    fn a_suites_mppi_settings_keep_up_with_its_object() {
        for (name, _) in BUILTIN {
            let suite = load_suite(name).unwrap();
            let file = push_controller::model_mppi_settings(&suite.model_dir());
            let cfg: MppiConfig =
                push_controller::read_settings(file.as_deref(), "MPPI settings").unwrap();
            for g in 0..suite.goals.len() {
                let world = WorldConfig::load_or_default(suite.world_of(g)).unwrap();
                if world.object.rolls_ahead() {
                    // The robot may not slow faster than the slowest-rolling cylinder does.
                    let slowest = push_sim::physics::rolling_deceleration(
                        world.variability.rolling_resistance[0],
                        world.object.inertia_ratio,
                    );
                    let a = cfg.approach_deceleration;
                    assert!(a > 0.0 && a <= slowest, "{name}: {a} against {slowest}");
                } else {
                    // A box, or a cylinder pushed at its end, stops with the robot: no approach
                    // limit.
                    assert_eq!(cfg.approach_deceleration, 0.0, "{name}");
                }
            }
        }
    }

    #[test]
    fn bad_suites_are_refused_with_the_reason() {
        let err = load_suite("no-such-suite").unwrap_err().to_string();
        assert!(
            err.contains("table-5.2"),
            "names the built-in suites: {err}"
        );
        let dir = std::env::temp_dir().join(format!("push-harness-suite-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("bad.toml");
        let text = include_str!("../suites/smoke.toml").replace(
            "goals = [[1.5, 0.0]]",
            "goals = [[1.5, 0.0]]\ngoal_worlds = [\"a\", \"b\"]",
        );
        std::fs::write(&path, text).unwrap();
        let err = load_suite(path.to_str().unwrap()).unwrap_err().to_string();
        assert!(err.contains("2 goal_worlds for 1 goals"), "{err}");
        let text = format!(
            "stall_radius = -1.0\n{}",
            include_str!("../suites/smoke.toml")
        );
        std::fs::write(&path, text).unwrap();
        let err = load_suite(path.to_str().unwrap()).unwrap_err().to_string();
        assert!(err.contains("stall_radius"), "{err}");
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn initial_poses_follow_table_4_2_and_the_seed() {
        let world = WorldConfig::default_world();
        let init = load_suite("table-5.2").unwrap().initial;
        let (robot, object) = initial_poses(&world, &init, 7);
        assert_eq!(
            initial_poses(&world, &init, 7),
            (robot, object),
            "same seed, same start"
        );
        assert_ne!(
            initial_poses(&world, &init, 8).0,
            robot,
            "another seed, another start"
        );
        for seed in 0..50 {
            let (r, o) = initial_poses(&world, &init, seed);
            let th_o = o.theta.to_degrees();
            assert!(
                (init.theta_o_deg[0]..=init.theta_o_deg[1]).contains(&th_o),
                "{th_o}"
            );
            let rel = wrap_angle(r.theta - o.theta).to_degrees();
            assert!((init.theta_r_deg[0] - 1e-9..=init.theta_r_deg[1] + 1e-9).contains(&rel));
            // The bumper touches the pushed face: the robot centre is L/2 behind the face.
            let local = o.inverse_transform_point(r.position());
            let behind = -local.x - world.object.half_x();
            assert!(
                behind > world.robot.bumper_radius() - 0.05,
                "seed {seed}: {behind}"
            );
        }
    }

    #[test]
    fn an_episode_is_recorded_and_aggregated() {
        let world = WorldConfig::default_world();
        let suite = load_suite("smoke").unwrap();
        let mut krivic = Krivic::new(KrivicConfig::default(), world.robot.limits);
        let rec = run_episode(&world, &suite, suite.goals[0], 0, &mut krivic, None);
        assert_eq!((rec.method.as_str(), rec.run, rec.seed), ("krivic", 0, 0));
        assert!(rec.time_s > 0.0 && rec.time_s <= suite.time_limit + 1e-9);
        assert!(rec.path_robot_m > 0.0, "the robot moved");
        assert_eq!(rec.success_at.len(), suite.thresholds.len());
        assert_eq!(rec.success, rec.success_at[0]);
        // The same seed gives the same run.
        let mut again = Krivic::new(KrivicConfig::default(), world.robot.limits);
        let rec2 = run_episode(&world, &suite, suite.goals[0], 0, &mut again, None);
        assert_eq!(rec.accuracy_m, rec2.accuracy_m);
        assert_eq!(rec.outcome, rec2.outcome);
        let mut failed = rec.clone();
        failed.success = false;
        failed.success_at = vec![false; suite.thresholds.len()];
        failed.accuracy_m = rec.accuracy_m + 1.0;
        let agg = aggregate(&suite, suite.goals[0], "krivic", &[&rec, &failed]);
        assert_eq!(agg.runs, 2);
        assert_eq!(agg.success_rate, if rec.success { 0.5 } else { 0.0 });
        assert!((agg.accuracy_m.mean - (rec.accuracy_m + 0.5)).abs() < 1e-12);
        assert!((agg.accuracy_m.std - 0.5).abs() < 1e-12);
        let md = markdown(&suite, &[agg]);
        assert!(md.contains("| (1.5, 0) | krivic |"), "{md}");
    }

    #[test]
    fn a_cylinders_runs_are_set_beside_their_rolling_line() {
        let suite = load_suite("appendix-b1-side").unwrap();
        let cylinder = WorldConfig::load_or_default(suite.world_of(0)).unwrap();
        let goal = [3.0, 0.0];
        // A start pointing at the goal, one 30° off (its line passes 1.5 m away) and one 10° off.
        let run = |i: usize, theta_deg: f64, success: bool| {
            let start = Pose2::new(0.0, 0.0, theta_deg.to_radians());
            let mut r = finish(
                &suite,
                goal,
                "mppi",
                i,
                i as u64,
                if success { "stalled" } else { "timeout" }.into(),
                ContactStatus::OnBumper,
                vec![Pose2::default(); 2],
                vec![start, Pose2::new(if success { 2.9 } else { 0.5 }, 0.0, 0.0)],
                Vec::new(),
                10.0,
            );
            r.rolling_line_m = rolling_line_of(&cylinder, &r);
            r
        };
        let runs = [run(0, 0.0, true), run(1, 30.0, false), run(2, 10.0, false)];
        let line = runs[1].rolling_line_m.unwrap();
        assert!((line - 1.5).abs() < 1e-9, "{line}");
        assert!(runs[0].rolling_line_m.unwrap() < 1e-12);
        // A box turns as it is pushed: no line.
        assert_eq!(
            rolling_line_of(&WorldConfig::default_world(), &runs[0]),
            None
        );
        let refs: Vec<&RunRecord> = runs.iter().collect();
        let agg = aggregate(&suite, goal, "mppi", &refs);
        // 3 sin 10° = 0.52 m: within 1 m, not within 0.2 m.
        assert_eq!(agg.rolling_line_within_at, Some(vec![2.0 / 3.0, 1.0 / 3.0]));
        let md = rolling_line_markdown(&suite, &[agg], &runs);
        assert!(
            md.contains("| (3, 0) | mppi | 0.67 | 0.33 | 0.33 | 0.33 | 2 | none |"),
            "{md}"
        );
        let mut a_box = run(3, 0.0, true);
        a_box.rolling_line_m = rolling_line_of(&WorldConfig::default_world(), &a_box);
        let boxes = aggregate(&suite, goal, "mppi", &[&a_box]);
        assert_eq!(boxes.rolling_line_within_at, None);
        assert!(rolling_line_markdown(&suite, &[boxes], &[]).is_empty());
    }
}
