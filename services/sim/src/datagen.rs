//! Data collection in the simulator (Sec 3.3.1): the box at a random pose (Table 3.1), the robot
//! in contact behind it, driven towards (0, 0) by a go-to-point controller until contact is lost;
//! robot state, object state and command every 0.1 s.
//!
//! Deviation from the thesis, on purpose: the thesis drove the robot with an MPPI navigator, whose
//! noisy samples vary speed and turn rate; a plain go-to-point controller never stops or turns in
//! place, and a model trained on it extrapolates badly exactly where a pushing controller needs it
//! (re-aligning behind the box before pushing on). So the command is a sequence of short segments,
//! each either the go-to-point controller at a random fraction of its cruise speed, a turn in place,
//! or a random constant (v, ω) ([`DatagenConfig::segment_modes`]).
//!
//! Deviation from the thesis's protocol, on purpose (the defaults; `pushctl datagen --trajectories
//! 422 --max-steps 20 --relative-heading-deg 5` is the thesis's size and Table 3.1's start): 1500
//! trajectories of up to 4 s with the robot's initial heading within ±30° of the box's, not ±5°.
//! Pushing among obstacles turns the box through S-bends, where θ_r − θ_o reaches 0.4–0.6 rad; a
//! model trained on ±5° starts and 2 s pushes has seen almost none of that (its input normaliser:
//! σ of sin(θ_r − θ_o) 0.22), and MPPI steered it into the block of obstacle world 2 or off the
//! bumper. On the wider data's test split the thesis-protocol model is 7.7 mm / 1.16° off after 20
//! steps, the model trained on it 4.0 mm / 0.63° (floor 3.9 mm / 0.68°).
//!
//! Deviation from Table 3.1, on purpose: the box's push direction is drawn around the direction
//! *towards* the goal (atan2(−y_o, −x_o) ± 30°), not atan2(y_o, x_o); with the robot behind the box
//! and driving to (0, 0), the table's angle would point the push away from the goal and contact
//! would be lost at once.

use crate::physics::{robot_pose_in_contact, uniform, ContactStatus, SimEvent};
use crate::Simulator;
use push_models::dataset::{Sample, Trajectory};
use push_models::world::WorldConfig;
use push_models::{wrap_angle, Pose2, UnicycleCommand};
use rand::SeedableRng;
use rand_pcg::Pcg64Mcg;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// Settings of the collection protocol.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct DatagenConfig {
    /// Trajectories to collect (thesis: 422).
    pub trajectories: usize,
    /// Master seed: trajectory i uses seed + i for its world parameters and initial conditions.
    pub seed: u64,
    /// Workspace half extents ws (Table 3.1), m.
    pub workspace: [f64; 2],
    /// Boxes closer than this to the goal are redrawn, m.
    pub min_goal_distance: f64,
    /// Goal of the go-to-point controller (the robot's, not the box's).
    pub goal: [f64; 2],
    /// Range of the controller's cruise speed, m/s.
    pub speed: [f64; 2],
    /// Range of the controller's heading gain, 1/s.
    pub heading_gain: [f64; 2],
    /// Bound on the per-step random yaw-rate perturbation, rad/s (excites the dynamics).
    pub omega_noise: f64,
    /// Longest trajectory, control steps.
    pub max_steps: usize,
    /// Length range of a command segment, control steps.
    pub segment_steps: [usize; 2],
    /// Relative weights of the segment modes: go-to-point, turn in place, random constant (v, ω).
    pub segment_modes: [f64; 3],
    /// Range of the robot's initial heading relative to the box, ± degrees (Table 3.1: 5°; 30 here,
    /// see the module notes).
    pub relative_heading_deg: f64,
}

/// How one command segment drives the robot.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Segment {
    /// The go-to-point controller at this fraction of the cruise speed.
    GoToPoint(f64),
    /// Turn in place at this rate.
    Turn(f64),
    /// A constant command.
    Constant(UnicycleCommand),
}

fn draw_segment(rng: &mut Pcg64Mcg, cfg: &DatagenConfig, world: &WorldConfig) -> (Segment, usize) {
    let lim = world.robot.limits;
    let total: f64 = cfg.segment_modes.iter().map(|w| w.max(0.0)).sum();
    let pick = uniform(rng, [0.0, total.max(1e-12)]);
    let steps = uniform(
        rng,
        [
            cfg.segment_steps[0] as f64,
            cfg.segment_steps[1] as f64 + 1.0,
        ],
    )
    .floor()
    .max(1.0) as usize;
    let seg = if pick < cfg.segment_modes[0].max(0.0) {
        Segment::GoToPoint(uniform(rng, [0.3, 1.0]))
    } else if pick < cfg.segment_modes[0].max(0.0) + cfg.segment_modes[1].max(0.0) {
        Segment::Turn(uniform(rng, [-lim.omega_max, lim.omega_max]))
    } else {
        Segment::Constant(UnicycleCommand::new(
            uniform(rng, [lim.v_min, lim.v_max]),
            uniform(rng, [-lim.omega_max, lim.omega_max]),
        ))
    };
    (seg, steps)
}

impl Default for DatagenConfig {
    fn default() -> Self {
        DatagenConfig {
            trajectories: 1500,
            seed: 0,
            workspace: [1.5, 1.5],
            min_goal_distance: 0.8,
            goal: [0.0, 0.0],
            speed: [0.15, 0.5],
            heading_gain: [0.8, 2.5],
            omega_noise: 0.1,
            max_steps: 40,
            segment_steps: [3, 8],
            segment_modes: [0.6, 0.2, 0.2],
            relative_heading_deg: 30.0,
        }
    }
}

impl DatagenConfig {
    /// Checks the settings a flag can get wrong.
    pub fn validate(&self) -> Result<(), String> {
        if self.max_steps == 0 {
            return Err("max_steps must be > 0".into());
        }
        if !self.relative_heading_deg.is_finite() || self.relative_heading_deg.abs() >= 90.0 {
            return Err(format!(
                "relative_heading_deg ({}) must be within ±90",
                self.relative_heading_deg
            ));
        }
        Ok(())
    }
}

/// Why a trajectory ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize)]
pub enum EndReason {
    /// The box left the bumper (separated).
    Separated,
    /// The box slid outside the bumper's arc.
    OffBumper,
    /// The robot reached the goal.
    GoalReached,
    /// `max_steps` passed.
    MaxSteps,
}

impl EndReason {
    /// The reason in words, as reports print it ("off the bumper").
    pub fn words(self) -> &'static str {
        match self {
            EndReason::Separated => "separated",
            EndReason::OffBumper => "off the bumper",
            EndReason::GoalReached => "goal reached",
            EndReason::MaxSteps => "step limit",
        }
    }
}

/// What a collection run produced.
#[derive(Debug, Clone, Default, Serialize)]
pub struct DatagenSummary {
    /// Trajectories.
    pub trajectories: usize,
    /// Samples (all of them, including each trajectory's last, out-of-contact one).
    pub samples: usize,
    /// Trajectories per end reason, in words ([`EndReason::words`]).
    pub end_reasons: BTreeMap<String, usize>,
}

/// The go-to-point controller: turn towards the goal, slow down while the heading error is large.
pub fn go_to_point(
    robot: &Pose2,
    goal: [f64; 2],
    speed: f64,
    heading_gain: f64,
) -> UnicycleCommand {
    let error = wrap_angle((goal[1] - robot.y).atan2(goal[0] - robot.x) - robot.theta);
    UnicycleCommand::new(speed * error.cos().max(0.0), heading_gain * error)
}

/// Collects trajectory `index` of a run.
pub fn collect_trajectory(
    world: &WorldConfig,
    cfg: &DatagenConfig,
    index: usize,
) -> (Trajectory, EndReason) {
    let seed = cfg.seed.wrapping_add(index as u64);
    let mut rng = Pcg64Mcg::seed_from_u64(seed ^ 0xda7a_9e4e_0000_0001);
    let (x, y) = loop {
        let x = uniform(&mut rng, [-cfg.workspace[0], cfg.workspace[0]]);
        let y = uniform(&mut rng, [-cfg.workspace[1], cfg.workspace[1]]);
        if (x - cfg.goal[0]).hypot(y - cfg.goal[1]) >= cfg.min_goal_distance {
            break (x, y);
        }
    };
    let towards_goal = (cfg.goal[1] - y).atan2(cfg.goal[0] - x);
    let theta_o =
        wrap_angle(towards_goal + uniform(&mut rng, [-30f64.to_radians(), 30f64.to_radians()]));
    let rel = cfg.relative_heading_deg.abs().to_radians();
    let theta_r = wrap_angle(theta_o + uniform(&mut rng, [-rel, rel]));
    let half_face = world.object.half_y();
    let y_r = uniform(&mut rng, [-half_face, half_face]);
    let object = Pose2::new(x, y, theta_o);
    let robot = robot_pose_in_contact(world, object, y_r, theta_r);
    let speed = uniform(&mut rng, cfg.speed);
    let gain = uniform(&mut rng, cfg.heading_gain);
    let mut sim = Simulator::new(world.clone(), seed);
    sim.reset(seed, Some((robot, object)));
    let dt = world.physics.control_dt;
    let mut samples = Vec::new();
    let mut reason = EndReason::MaxSteps;
    let (mut segment, mut left) = draw_segment(&mut rng, cfg, world);
    for k in 0..cfg.max_steps {
        if left == 0 {
            (segment, left) = draw_segment(&mut rng, cfg, world);
        }
        left -= 1;
        let s = sim.snapshot();
        let mut cmd = match segment {
            Segment::GoToPoint(f) => go_to_point(&s.robot.pose, cfg.goal, speed * f, gain),
            Segment::Turn(w) => UnicycleCommand::new(0.0, w),
            Segment::Constant(c) => c,
        };
        cmd.omega += uniform(&mut rng, [-cfg.omega_noise, cfg.omega_noise]);
        let cmd = world.robot.limits.clamp_command(cmd);
        samples.push(Sample {
            t: k as f64 * dt,
            robot: s.robot,
            object: s.object,
            command: cmd,
        });
        let events = sim.step(cmd);
        let after = sim.snapshot();
        let lost = events.iter().find_map(|e| match e {
            SimEvent::ContactLost { reason } => Some(*reason),
            _ => None,
        });
        let done = if let Some(r) = lost {
            reason = if r == "off_bumper" {
                EndReason::OffBumper
            } else {
                EndReason::Separated
            };
            true
        } else if after.status != ContactStatus::OnBumper {
            reason = EndReason::Separated;
            true
        } else if (after.robot.pose.x - cfg.goal[0]).hypot(after.robot.pose.y - cfg.goal[1]) < 0.1 {
            reason = EndReason::GoalReached;
            true
        } else {
            false
        };
        if done || k + 1 == cfg.max_steps {
            samples.push(Sample {
                t: (k + 1) as f64 * dt,
                robot: after.robot,
                object: after.object,
                command: UnicycleCommand::STOP,
            });
            break;
        }
    }
    (
        Trajectory {
            id: index as u64,
            samples,
        },
        reason,
    )
}

/// Collects a whole run; `progress` is called after each trajectory.
pub fn collect(
    world: &WorldConfig,
    cfg: &DatagenConfig,
    mut progress: impl FnMut(usize),
) -> (Vec<Trajectory>, DatagenSummary) {
    let mut summary = DatagenSummary::default();
    let mut out = Vec::with_capacity(cfg.trajectories);
    for i in 0..cfg.trajectories {
        let (t, reason) = collect_trajectory(world, cfg, i);
        summary.samples += t.samples.len();
        *summary
            .end_reasons
            .entry(reason.words().to_string())
            .or_default() += 1;
        out.push(t);
        progress(i + 1);
    }
    summary.trajectories = out.len();
    (out, summary)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// |θ_r − θ_o| at the start and the number of samples of each trajectory of a run.
    fn starts_and_lengths(cfg: &DatagenConfig) -> (Vec<f64>, Vec<usize>) {
        let world = WorldConfig::default_world();
        (0..cfg.trajectories)
            .map(|i| {
                let samples = collect_trajectory(&world, cfg, i).0.samples;
                (
                    wrap_angle(samples[0].robot.pose.theta - samples[0].object.pose.theta).abs(),
                    samples.len(),
                )
            })
            .unzip()
    }

    #[test]
    fn initial_relative_heading_follows_its_range_and_trajectories_their_length() {
        let (narrow, _) = starts_and_lengths(&DatagenConfig {
            trajectories: 40,
            relative_heading_deg: 5.0,
            ..DatagenConfig::default()
        });
        assert!(
            narrow.iter().all(|a| *a <= 5f64.to_radians() + 1e-9),
            "Table 3.1: within ±5°"
        );
        let (wide, lengths) = starts_and_lengths(&DatagenConfig {
            trajectories: 40,
            max_steps: 35,
            ..DatagenConfig::default()
        });
        assert!(wide.iter().all(|a| *a <= 30f64.to_radians() + 1e-9));
        assert!(
            wide.iter().filter(|a| **a > 10f64.to_radians()).count() >= 20,
            "about two thirds beyond 10°: {wide:?}"
        );
        assert!(
            lengths.iter().all(|n| *n <= 36) && lengths.iter().any(|n| *n > 21),
            "at most max_steps + 1 samples, some beyond the default 20: {lengths:?}"
        );
    }
}
