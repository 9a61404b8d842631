//! The SAC baseline (Sec 4.2.2) behind the [`Controller`] trait: the trained actor's action on
//! Table 4.1's observation, integrated into a velocity command within the robot's limits.
//! The action is the actor's mean (deterministic, the default) or a draw from its Gaussian
//! ([`SacAction::Sampled`], seeded, as SB3's `predict` acts unless told `deterministic=True`).
//! Within the goal radius its training episodes ended at (Eq 4.32, the card's
//! `reward.goal_radius`) the policy has never acted, so there the controller brakes
//! ([`braking_action`]) instead of asking it.
//! Training is `pushctl sac train` (the harness).

use crate::controller::Controller;
use push_models::corridor::CorridorField;
use push_models::kinematics::RobotLimits;
use push_models::policy::{
    command_from_acceleration, sac_observation, Policy, PolicyCard, RewardConfig, ACT_DIM,
};
use push_models::{ObjectState, RobotState, UnicycleCommand};
use rand::SeedableRng;
use rand_distr::{Distribution, StandardNormal};
use rand_pcg::Pcg64Mcg;
use std::sync::Arc;

/// Which of the actor's actions the controller takes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, clap::ValueEnum)]
pub enum SacAction {
    /// The squashed mean: the same action for the same observation.
    #[default]
    Mean,
    /// A draw from the squashed Gaussian, from a seeded generator.
    Sampled,
}

/// A trained SAC policy as a controller.
#[derive(Debug, Clone)]
pub struct SacController {
    policy: Arc<Policy>,
    limits: RobotLimits,
    dt: f64,
    /// The object's distance to the goal at the episode's first command (Eq 4.32's scale), and
    /// the goal it was measured for.
    start: Option<([f64; 2], f64)>,
    previous: UnicycleCommand,
    /// For sampled actions: the generator and the log-std bounds the policy was trained with.
    sampling: Option<(Pcg64Mcg, [f64; 2])>,
    /// The goal radius its training episodes ended at, m.
    goal_radius: f64,
}

/// The action that brings the previous command to rest as fast as the action space allows
/// (Sec 4.2.2: accelerations in [−1, 1] m/s², rad/s², integrated over `dt`), without
/// overshooting zero: the stop the policy's own actions could make.
pub fn braking_action(previous: UnicycleCommand, dt: f64) -> [f64; ACT_DIM] {
    [previous.v, previous.omega].map(|x| {
        let a = -x / dt;
        if a.is_finite() {
            a.clamp(-1.0, 1.0)
        } else {
            0.0
        }
    })
}

impl SacController {
    /// The policy acting every `dt` seconds (its card's control period) within `limits`.
    pub fn new(policy: Arc<Policy>, limits: RobotLimits, dt: f64) -> Self {
        SacController {
            policy,
            limits,
            dt,
            start: None,
            previous: UnicycleCommand::STOP,
            sampling: None,
            goal_radius: RewardConfig::default().goal_radius,
        }
    }

    /// The policy of `card` within `limits`: acting every card's `dt`, braking within the card's
    /// `reward.goal_radius`.
    pub fn from_card(policy: Arc<Policy>, card: &PolicyCard, limits: RobotLimits) -> Self {
        Self::new(policy, limits, card.dt).with_goal_radius(card.reward.goal_radius)
    }

    /// The same controller braking within `radius` of the goal: the goal radius the policy was
    /// trained with (its card's `reward.goal_radius`; the thesis's 0.1 m unless told).
    pub fn with_goal_radius(mut self, radius: f64) -> Self {
        self.goal_radius = radius;
        self
    }

    /// The same controller taking `action`: for [`SacAction::Sampled`], draws from a generator
    /// seeded with `seed` and log σ clamped to `log_std_bounds` (the card's,
    /// `PolicyCard::log_std_bounds`).
    pub fn with_action(mut self, action: SacAction, seed: u64, log_std_bounds: [f64; 2]) -> Self {
        self.sampling = match action {
            SacAction::Mean => None,
            SacAction::Sampled => Some((Pcg64Mcg::seed_from_u64(seed), log_std_bounds)),
        };
        self
    }
}

impl Controller for SacController {
    fn name(&self) -> &'static str {
        "sac"
    }

    fn reset(&mut self) {
        self.start = None;
        self.previous = UnicycleCommand::STOP;
    }

    /// SAC was trained in open space (as in the thesis, which did not run it among obstacles):
    /// it ignores the corridor.
    fn set_corridor(&mut self, _corridor: Option<Arc<CorridorField>>) {}

    fn command(
        &mut self,
        robot: &RobotState,
        object: &ObjectState,
        goal: [f64; 2],
    ) -> UnicycleCommand {
        let d = (object.pose.x - goal[0]).hypot(object.pose.y - goal[1]);
        let start = match self.start {
            Some((g, d0)) if g == goal => d0,
            _ => {
                // A new goal starts a new normalisation (and the command from rest).
                self.start = Some((goal, d));
                d
            }
        };
        let obs = sac_observation(robot, object, goal, start, self.previous);
        let action = if d < self.goal_radius {
            // Inside the training episodes' end (Eq 4.32): stop there.
            braking_action(self.previous, self.dt)
        } else {
            match &mut self.sampling {
                None => self.policy.action(&obs),
                Some((rng, bounds)) => {
                    let eps = [0, 1].map(|_| StandardNormal.sample(&mut *rng));
                    self.policy.sampled_action(&obs, eps, *bounds)
                }
            }
        };
        let cmd = command_from_acceleration(self.previous, action, self.dt, &self.limits);
        self.previous = cmd;
        cmd
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use push_models::network::Dense;
    use push_models::policy::{ACT_DIM, OBS_DIM};
    use push_models::Pose2;

    /// A policy whose mean head always says "accelerate forward, turn left" (weights 0, bias).
    fn constant_policy(bias: [f32; ACT_DIM]) -> Policy {
        let zero = |i, o| Dense {
            inputs: i,
            outputs: o,
            weight: vec![0.0; i * o],
            bias: vec![0.0; o],
        };
        Policy {
            hidden: vec![zero(OBS_DIM, 4)],
            mean: Dense {
                bias: bias.to_vec(),
                ..zero(4, ACT_DIM)
            },
            log_std: zero(4, ACT_DIM),
        }
    }

    #[test]
    fn the_command_integrates_the_policy_acceleration_within_the_limits() {
        let mut c = SacController::new(
            Arc::new(constant_policy([10.0, 10.0])),
            RobotLimits::default(),
            0.1,
        );
        let robot = RobotState::at_rest(Pose2::new(-0.655, 0.0, 0.0));
        let object = ObjectState::default();
        // tanh(10) ≈ 1: +0.1 m/s and +0.1 rad/s per period, up to 0.5 each.
        let cmds: Vec<UnicycleCommand> = (0..8)
            .map(|_| c.command(&robot, &object, [3.0, 0.0]))
            .collect();
        assert!((cmds[0].v - 0.1).abs() < 1e-6 && (cmds[0].omega - 0.1).abs() < 1e-6);
        assert!((cmds[7].v - 0.5).abs() < 1e-12 && (cmds[7].omega - 0.5).abs() < 1e-12);
        // A reset starts from rest again.
        c.reset();
        assert!((c.command(&robot, &object, [3.0, 0.0]).v - 0.1).abs() < 1e-6);
        // Braking never reverses.
        let mut b = SacController::new(
            Arc::new(constant_policy([-10.0, 0.0])),
            RobotLimits::default(),
            0.1,
        );
        assert_eq!(b.command(&robot, &object, [3.0, 0.0]).v, 0.0);
    }

    #[test]
    fn within_the_training_goal_radius_it_brakes_to_rest_and_outside_it_asks_the_policy() {
        // The policy always says "full speed ahead, turn left".
        let mut c = SacController::new(
            Arc::new(constant_policy([10.0, 10.0])),
            RobotLimits::default(),
            0.1,
        )
        .with_goal_radius(0.1);
        let robot = RobotState::at_rest(Pose2::new(-0.655, 0.0, 0.0));
        let far = ObjectState::default();
        for _ in 0..8 {
            c.command(&robot, &far, [3.0, 0.0]);
        }
        assert!((c.previous.v - 0.5).abs() < 1e-12);
        // The box 0.09 m from the goal: down by the action space's 1 m/s², 1 rad/s² a period
        // (a tenth of each per period), to rest, and no further.
        let near = [0.09, 0.0];
        let brake: Vec<UnicycleCommand> = (0..7).map(|_| c.command(&robot, &far, near)).collect();
        for (i, cmd) in brake.iter().enumerate().take(5) {
            let left = 0.4 - 0.1 * i as f64;
            assert!(
                (cmd.v - left).abs() < 1e-9 && (cmd.omega - left).abs() < 1e-9,
                "{i}: {cmd:?}"
            );
        }
        assert_eq!(brake[5], UnicycleCommand::STOP);
        assert_eq!(brake[6], UnicycleCommand::STOP);
        // Outside the radius again (the box moved away): the policy acts.
        assert!(c.command(&robot, &far, [0.2, 0.0]).v > 0.0);
        // A smaller radius lets the policy push on at 0.09 m.
        let mut small = SacController::new(
            Arc::new(constant_policy([10.0, 10.0])),
            RobotLimits::default(),
            0.1,
        )
        .with_goal_radius(0.05);
        assert!(small.command(&robot, &far, near).v > 0.0);
    }

    #[test]
    fn braking_stops_without_reversing_and_ignores_non_finite_commands() {
        let b = |v, omega| braking_action(UnicycleCommand { v, omega }, 0.1);
        assert_eq!(b(0.5, -0.5), [-1.0, 1.0]);
        let [a, xi] = b(0.03, -0.02);
        assert!((a + 0.3).abs() < 1e-12 && (xi - 0.2).abs() < 1e-12);
        assert_eq!(b(0.0, 0.0), [0.0, 0.0]);
        assert_eq!(b(f64::NAN, f64::INFINITY), [0.0, 0.0]);
    }

    #[test]
    fn sampled_actions_are_seeded_spread_about_the_mean_and_within_the_limits() {
        // Mean 0 (bias 0), σ = e^0 = 1 before the tanh (log-std head's bias 0).
        let policy = Arc::new(constant_policy([0.0, 0.0]));
        let robot = RobotState::at_rest(Pose2::new(-0.655, 0.0, 0.0));
        let object = ObjectState::default();
        let run = |seed: u64| -> Vec<UnicycleCommand> {
            let mut c = SacController::new(policy.clone(), RobotLimits::default(), 0.1)
                .with_action(SacAction::Sampled, seed, [-20.0, 2.0]);
            (0..50)
                .map(|_| c.command(&robot, &object, [3.0, 0.0]))
                .collect()
        };
        let (a, b, other) = (run(7), run(7), run(8));
        assert_eq!(a, b, "the same seed draws the same actions");
        assert_ne!(a, other);
        let limits = RobotLimits::default();
        assert!(a
            .iter()
            .all(|c| (0.0..=limits.v_max).contains(&c.v) && c.omega.abs() <= limits.omega_max));
        // The mean policy stands still; the sampled one moves, both ways in ω.
        let mut mean = SacController::new(policy.clone(), limits, 0.1);
        assert_eq!(
            mean.command(&robot, &object, [3.0, 0.0]),
            UnicycleCommand::STOP
        );
        assert!(a.iter().any(|c| c.v > 0.0));
        assert!(a.iter().any(|c| c.omega > 0.0) && a.iter().any(|c| c.omega < 0.0));
    }
}
