//! The Husky A200 stand-in's core, without I/O: the platform's velocity loop between `cmd_vel`
//! and the wheels (a command-to-motion delay, a first-order response, the controller's
//! acceleration limits, its `cmd_vel` watchdog, the e-stop), and wheel odometry that drifts
//! ([`BaseConfig`] says where each number comes from). The simulator is the wheels: the loop's
//! output is the velocity it drives the robot at.

use super::config::BaseConfig;
use push_models::{Pose2, UnicycleCommand};
use std::collections::VecDeque;

/// The platform's velocity loop.
#[derive(Debug, Clone)]
pub struct VelocityLoop {
    cfg: BaseConfig,
    /// Commands on their way to the wheels: (time they act, v, ω).
    pending: VecDeque<(f64, f64, f64)>,
    /// The command the loop tracks and when it arrived.
    target: Option<(f64, f64, f64)>,
    /// The wheels' velocity now.
    output: UnicycleCommand,
    estop: bool,
    /// What happened so far.
    pub stats: BaseStats,
}

/// What the base did.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct BaseStats {
    /// Commands received.
    pub commands: u64,
    /// Commands refused as not finite.
    pub refused: u64,
    /// Ticks on which the watchdog held the wheels at zero.
    pub watchdog_ticks: u64,
    /// Ticks under the e-stop.
    pub estop_ticks: u64,
}

/// Moves `from` towards `to` by at most `step`.
fn step_towards(from: f64, to: f64, step: f64) -> f64 {
    from + (to - from).clamp(-step, step)
}

impl VelocityLoop {
    /// A loop at rest.
    pub fn new(cfg: BaseConfig) -> Self {
        VelocityLoop {
            cfg,
            pending: VecDeque::new(),
            target: None,
            output: UnicycleCommand::STOP,
            estop: false,
            stats: BaseStats::default(),
        }
    }

    /// A `cmd_vel` arrived at `now` (s): it acts after the delay. A command that is not finite is
    /// refused (the wheels go on with what they had, and the watchdog runs on).
    pub fn command(&mut self, now: f64, v: f64, omega: f64) {
        if !(v.is_finite() && omega.is_finite()) {
            self.stats.refused += 1;
            return;
        }
        self.stats.commands += 1;
        self.pending.push_back((now + self.cfg.delay_s, v, omega));
    }

    /// Sets the e-stop (true: pressed).
    pub fn set_estop(&mut self, pressed: bool) {
        self.estop = pressed;
    }

    /// Whether the e-stop is pressed.
    pub fn estop(&self) -> bool {
        self.estop
    }

    /// One period of the loop ending at `now`, `dt` long: the wheels' velocity after it.
    pub fn tick(&mut self, now: f64, dt: f64) -> UnicycleCommand {
        while let Some(&(at, v, w)) = self.pending.front() {
            if at > now {
                break;
            }
            self.pending.pop_front();
            self.target = Some((at, v, w));
        }
        let fresh = self
            .target
            .filter(|(at, _, _)| now - at <= self.cfg.watchdog_s + 1e-9);
        // The wheels follow a command from the instant it acts, not from the period's start.
        let acting = self
            .target
            .map_or(dt, |(at, _, _)| (now - at).clamp(0.0, dt));
        let (v, w) = if self.estop {
            self.stats.estop_ticks += 1;
            (0.0, 0.0)
        } else {
            match fresh {
                Some((_, v, w)) => (v, w),
                None => {
                    if self.target.is_some() {
                        self.stats.watchdog_ticks += 1;
                    }
                    (0.0, 0.0)
                }
            }
        };
        // First-order response, exactly discretised, then the controller's acceleration limits.
        let follow = if self.cfg.time_constant_s > 0.0 {
            1.0 - (-acting / self.cfg.time_constant_s).exp()
        } else {
            1.0
        };
        let o = self.output;
        let lagged_v = o.v + (v - o.v) * follow;
        let lagged_w = o.omega + (w - o.omega) * follow;
        self.output = UnicycleCommand {
            v: step_towards(o.v, lagged_v, self.cfg.accel_max * dt),
            omega: step_towards(o.omega, lagged_w, self.cfg.alpha_max * dt),
        };
        // Stopped means stopped: no creeping tail of the exponential.
        if v == 0.0 && self.output.v.abs() < 1e-4 {
            self.output.v = 0.0;
        }
        if w == 0.0 && self.output.omega.abs() < 1e-4 {
            self.output.omega = 0.0;
        }
        self.output
    }
}

/// Wheel odometry: the robot's true speeds as its encoders see them (a scale error on the
/// distance, a bias on the yaw rate) integrated from where it started, in the `odom` frame.
#[derive(Debug, Clone)]
pub struct WheelOdometry {
    scale: f64,
    yaw_bias: f64,
    /// The odometry's pose.
    pub pose: Pose2,
    /// Its forward speed and yaw rate, as measured.
    pub twist: UnicycleCommand,
    last_t: Option<f64>,
}

impl WheelOdometry {
    /// Odometry at the origin of its frame.
    pub fn new(cfg: &BaseConfig) -> Self {
        WheelOdometry {
            scale: 1.0 + cfg.odom_scale_error,
            yaw_bias: cfg.odom_yaw_bias,
            pose: Pose2::new(0.0, 0.0, 0.0),
            twist: UnicycleCommand::STOP,
            last_t: None,
        }
    }

    /// The robot moved at (v, ω) up to time `t` (s); non-finite input is skipped.
    pub fn observe(&mut self, t: f64, v: f64, omega: f64) {
        if !(t.is_finite() && v.is_finite() && omega.is_finite()) {
            return;
        }
        let moving = v != 0.0 || omega != 0.0;
        self.twist = UnicycleCommand {
            v: v * self.scale,
            omega: if moving { omega + self.yaw_bias } else { 0.0 },
        };
        if let Some(t0) = self.last_t {
            let dt = (t - t0).clamp(0.0, 0.5);
            self.pose = push_models::geometry::integrate_body_twist(
                &self.pose,
                self.twist.v,
                0.0,
                self.twist.omega,
                dt,
            );
        }
        self.last_t = Some(t);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn run(lp: &mut VelocityLoop, from: f64, to: f64) -> Vec<(f64, UnicycleCommand)> {
        let dt = 1.0 / lp.cfg.rate_hz;
        let mut out = Vec::new();
        let mut t = from;
        while t < to - 1e-9 {
            t += dt;
            out.push((t, lp.tick(t, dt)));
        }
        out
    }

    #[test]
    fn a_step_acts_after_the_delay_and_settles_with_the_time_constant() {
        let cfg = BaseConfig::default();
        let mut lp = VelocityLoop::new(cfg.clone());
        lp.command(0.0, 0.3, 0.0);
        let out = run(&mut lp, 0.0, 0.2);
        // Nothing before the delay.
        assert!(out
            .iter()
            .filter(|(t, _)| *t < cfg.delay_s - 1e-9)
            .all(|(_, c)| c.v == 0.0));
        // One time constant after the delay: 63 % of the step.
        let at = |t: f64| {
            out.iter()
                .find(|(s, _)| (*s - t).abs() < 1e-6)
                .map(|(_, c)| c.v)
                .unwrap()
        };
        let v = at(cfg.delay_s + cfg.time_constant_s);
        assert!((v - 0.3 * (1.0 - (-1.0f64).exp())).abs() < 0.01, "{v}");
    }

    #[test]
    fn the_watchdog_stops_the_wheels_when_commands_stop() {
        let mut lp = VelocityLoop::new(BaseConfig::default());
        for i in 0..10 {
            lp.command(i as f64 * 0.1, 0.3, 0.2);
        }
        let out = run(&mut lp, 0.0, 2.0);
        let at = |t: f64| {
            out.iter()
                .rev()
                .find(|(s, _)| *s <= t + 1e-9)
                .map(|(_, c)| *c)
                .unwrap()
        };
        assert!(at(0.9).v > 0.25);
        // The last command acts at 0.94 s; 0.25 s later the target is zero; then the lag.
        assert_eq!(at(2.0), UnicycleCommand::STOP);
        assert!(lp.stats.watchdog_ticks > 0);
    }

    #[test]
    fn the_estop_holds_the_wheels_and_bad_commands_are_refused() {
        let mut lp = VelocityLoop::new(BaseConfig::default());
        lp.set_estop(true);
        lp.command(0.0, 0.3, 0.0);
        lp.command(0.0, f64::NAN, 0.0);
        let out = run(&mut lp, 0.0, 0.5);
        assert!(out.iter().all(|(_, c)| *c == UnicycleCommand::STOP));
        assert_eq!(lp.stats.refused, 1);
    }

    #[test]
    fn acceleration_stays_within_the_limits() {
        let cfg = BaseConfig {
            time_constant_s: 0.0,
            delay_s: 0.0,
            ..BaseConfig::default()
        };
        let mut lp = VelocityLoop::new(cfg.clone());
        lp.command(0.0, 1.0, 2.0);
        let dt = 1.0 / cfg.rate_hz;
        let c = lp.tick(dt, dt);
        assert!((c.v - cfg.accel_max * dt).abs() < 1e-12);
        assert!((c.omega - cfg.alpha_max * dt).abs() < 1e-12);
    }

    #[test]
    fn odometry_drifts_by_its_scale_and_bias() {
        let cfg = BaseConfig::default();
        let mut odo = WheelOdometry::new(&cfg);
        for i in 0..=100 {
            odo.observe(i as f64 * 0.1, 0.5, 0.0);
        }
        // 5 m driven, read as 5.1 m along an arc turning at the bias (radius 0.51 / 0.01 m):
        // the chord 2 R sin(θ / 2).
        let chord = 2.0 * 51.0 * (0.05f64).sin();
        assert!((odo.pose.position().norm() - chord).abs() < 1e-6);
        assert!((odo.pose.theta - 0.1).abs() < 1e-9);
    }
}
