//! Safety at the last hop before the wheels: every command is clamped to the velocity bounds and
//! ramped within the acceleration bounds; commands go out at a steady rate while the controller is
//! alive; zero velocity goes out at once, then for a short while, then silence, when no valid
//! command came for the timeout, when the e-stop is set, or when the controller's liveliness token
//! is gone. Pure logic on a clock the caller passes in, so tests drive it without waiting.

use serde::{Deserialize, Serialize};

/// Velocity and acceleration bounds.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Limits {
    /// Lowest forward speed, m/s (0: the pushing robot never reverses).
    pub v_min: f64,
    /// Highest forward speed, m/s.
    pub v_max: f64,
    /// Largest |yaw rate|, rad/s.
    pub omega_max: f64,
    /// Largest |linear acceleration|, m/s².
    pub accel: f64,
    /// Largest |angular acceleration|, rad/s².
    pub yaw_accel: f64,
}

impl Default for Limits {
    /// The thesis's real-robot bounds (v ∈ [0, 0.3] m/s, |ω| ≤ 0.3 rad/s); the accelerations are
    /// well inside the Husky's (about 3 m/s²) so the ramp is felt only on a jump.
    fn default() -> Self {
        Limits {
            v_min: 0.0,
            v_max: 0.3,
            omega_max: 0.3,
            accel: 1.0,
            yaw_accel: 2.0,
        }
    }
}

impl Limits {
    /// Checks the numbers.
    pub fn validate(&self) -> Result<(), String> {
        let all = [
            self.v_min,
            self.v_max,
            self.omega_max,
            self.accel,
            self.yaw_accel,
        ];
        if all.iter().any(|v| !v.is_finite())
            || self.v_min > self.v_max
            || self.omega_max < 0.0
            || self.accel <= 0.0
            || self.yaw_accel <= 0.0
        {
            return Err(format!("limits: need v_min ≤ v_max, omega_max ≥ 0 and positive accelerations, got {self:?}"));
        }
        Ok(())
    }

    /// The command within the velocity bounds.
    pub fn clamp(&self, v: f64, omega: f64) -> (f64, f64) {
        (
            v.clamp(self.v_min, self.v_max),
            omega.clamp(-self.omega_max, self.omega_max),
        )
    }
}

/// Timing of the gate.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Timing {
    /// Steady publication rate while commanding, Hz.
    pub rate_hz: f64,
    /// No valid command for this long stops the robot, s.
    pub timeout_s: f64,
    /// Zero commands sent after a stop (at the steady rate) before going quiet.
    pub stop_repeat: u32,
    /// Period the service checks the gate at, s: the timeout fires at the first check after
    /// `timeout_s − 2·tick_s`, so with a tick's worth of scheduling jitter the zero still goes out
    /// by `timeout_s` after the last command.
    pub tick_s: f64,
}

impl Default for Timing {
    fn default() -> Self {
        Timing {
            rate_hz: 20.0,
            timeout_s: 0.25,
            stop_repeat: 10,
            tick_s: 0.005,
        }
    }
}

/// Why the robot is stopped.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StopReason {
    /// No command yet.
    Idle,
    /// No valid command within the timeout.
    Timeout,
    /// The e-stop is set.
    EStop,
    /// The controller's liveliness token is gone (or never came).
    ControllerGone,
}

/// What to send now.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Action {
    /// Publish this (v, ω).
    Publish(f64, f64),
    /// Nothing to send.
    Silent,
}

/// The gate.
#[derive(Debug, Clone)]
pub struct Gate {
    limits: Limits,
    timing: Timing,
    target: (f64, f64),
    output: (f64, f64),
    last_command: f64,
    last_output: f64,
    estop: bool,
    controller_alive: bool,
    stopped: Option<StopReason>,
    zeros_left: u32,
    /// Commands rejected (stopped for e-stop or a gone controller, or not finite).
    pub rejected: u64,
}

impl Gate {
    /// A gate with the robot stopped.
    pub fn new(limits: Limits, timing: Timing) -> Self {
        Gate {
            limits,
            timing,
            target: (0.0, 0.0),
            output: (0.0, 0.0),
            last_command: f64::NEG_INFINITY,
            last_output: f64::NEG_INFINITY,
            estop: false,
            controller_alive: false,
            stopped: Some(StopReason::Idle),
            zeros_left: 0,
            rejected: 0,
        }
    }

    /// Why the robot is stopped, `None` while commanding.
    pub fn stopped(&self) -> Option<StopReason> {
        self.stopped
    }

    /// The last (v, ω) sent.
    pub fn output(&self) -> (f64, f64) {
        self.output
    }

    fn period(&self) -> f64 {
        1.0 / self.timing.rate_hz.max(1e-3)
    }

    fn stop(&mut self, now: f64, reason: StopReason) -> Action {
        let was_moving = self.stopped.is_none() || self.output != (0.0, 0.0);
        self.stopped = Some(reason);
        self.target = (0.0, 0.0);
        if was_moving || self.zeros_left > 0 {
            self.output = (0.0, 0.0);
            self.last_output = now;
            self.zeros_left = self.timing.stop_repeat;
            Action::Publish(0.0, 0.0)
        } else {
            Action::Silent
        }
    }

    /// The next output towards the target, within the acceleration bounds over `dt`.
    fn ramp(&mut self, now: f64) -> Action {
        let dt = (now - self.last_output).clamp(0.0, self.period());
        let step = |from: f64, to: f64, rate: f64| from + (to - from).clamp(-rate * dt, rate * dt);
        self.output = (
            step(self.output.0, self.target.0, self.limits.accel),
            step(self.output.1, self.target.1, self.limits.yaw_accel),
        );
        self.last_output = now;
        Action::Publish(self.output.0, self.output.1)
    }

    /// A command from the controller at time `now` (s).
    pub fn command(&mut self, now: f64, v: f64, omega: f64) -> Action {
        if !(v.is_finite() && omega.is_finite()) || self.estop || !self.controller_alive {
            self.rejected += 1;
            return Action::Silent;
        }
        self.target = self.limits.clamp(v, omega);
        self.last_command = now;
        if (v, omega) == (0.0, 0.0) && self.stopped.is_none() {
            // A stop (the controller's own, not a command clamped to zero) passes at once, as the gate's own stops do: braking is always allowed, and
            // the base brakes within its own limits (the A200's controller: 3 m/s²). Ramped, a
            // stop from 0.3 m/s reached the robot 0.3 s later (the twin's stream-stop fault).
            self.output = (0.0, 0.0);
            self.last_output = now;
            return Action::Publish(0.0, 0.0);
        }
        if self.stopped.is_some() {
            // Start the ramp from rest, one period ago, so the first step is a full period's worth.
            self.stopped = None;
            self.zeros_left = 0;
            self.last_output = self.last_output.max(now - self.period());
        }
        self.ramp(now)
    }

    /// The e-stop's state.
    pub fn set_estop(&mut self, now: f64, on: bool) -> Action {
        self.estop = on;
        if on {
            self.stop(now, StopReason::EStop)
        } else {
            Action::Silent
        }
    }

    /// Whether the controller's liveliness token is there.
    pub fn set_controller_alive(&mut self, now: f64, alive: bool) -> Action {
        self.controller_alive = alive;
        if alive {
            Action::Silent
        } else {
            self.stop(now, StopReason::ControllerGone)
        }
    }

    /// Called often (every few ms): the timeout, the steady rate and the trailing zeros.
    pub fn tick(&mut self, now: f64) -> Action {
        let due = now - self.last_output >= self.period() - 1e-6;
        match self.stopped {
            None if now - self.last_command > self.timing.timeout_s - 2.0 * self.timing.tick_s => {
                self.stop(now, StopReason::Timeout)
            }
            None if due => self.ramp(now),
            Some(_) if due && self.zeros_left > 0 => {
                self.zeros_left -= 1;
                self.last_output = now;
                Action::Publish(0.0, 0.0)
            }
            _ => Action::Silent,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn gate() -> Gate {
        let mut g = Gate::new(Limits::default(), Timing::default());
        g.set_controller_alive(0.0, true);
        g
    }

    #[test]
    fn commands_are_clamped_and_ramped() {
        let mut g = gate();
        // 1 m/s², 20 Hz: 0.05 m/s per step; the bound is 0.3.
        assert_eq!(g.command(0.0, 5.0, -5.0), Action::Publish(0.05, -0.1));
        let mut t = 0.0;
        for _ in 0..20 {
            t += 0.05;
            g.command(t, 5.0, -5.0);
        }
        assert_eq!(g.output(), (0.3, -0.3));
        g.command(t + 0.05, -1.0, 0.0);
        assert!(
            (g.output().0 - 0.25).abs() < 1e-12,
            "no reversing, ramped down: {:?}",
            g.output()
        );
    }

    #[test]
    fn a_stop_command_passes_at_once() {
        let mut g = gate();
        let mut t = 0.0;
        for _ in 0..10 {
            t += 0.05;
            g.command(t, 0.3, 0.2);
        }
        assert!(g.output().0 > 0.2);
        assert_eq!(g.command(t + 0.05, 0.0, 0.0), Action::Publish(0.0, 0.0));
        assert_eq!(g.output(), (0.0, 0.0));
        // From there the next command ramps up again, one period's worth.
        assert_eq!(g.command(t + 0.1, 0.3, 0.0), Action::Publish(0.05, 0.0));
    }

    #[test]
    fn steady_rate_then_zero_after_the_timeout() {
        let mut g = gate();
        g.command(0.0, 0.2, 0.0);
        let mut published = Vec::new();
        let mut t = 0.0;
        while t < 1.0 {
            t += 0.005;
            if let Action::Publish(v, _) = g.tick(t) {
                published.push((t, v));
            }
        }
        let first_zero = published.iter().find(|(_, v)| *v == 0.0).map(|p| p.0);
        assert!(
            first_zero.is_some_and(|z| z > 0.24 && z <= 0.245 + 1e-9),
            "{published:?}"
        );
        assert_eq!(g.stopped(), Some(StopReason::Timeout));
        let steady: Vec<f64> = published
            .iter()
            .filter(|(_, v)| *v > 0.0)
            .map(|p| p.0)
            .collect();
        assert!(
            steady
                .windows(2)
                .all(|w| (w[1] - w[0] - 0.05).abs() < 0.006),
            "20 Hz: {steady:?}"
        );
        // Zeros for a while, then silence.
        let zeros = published.iter().filter(|(_, v)| *v == 0.0).count();
        assert_eq!(zeros, 1 + Timing::default().stop_repeat as usize);
    }

    #[test]
    fn estop_and_a_gone_controller_stop_at_once_and_reject_commands() {
        let mut g = gate();
        g.command(0.0, 0.2, 0.1);
        assert_eq!(g.set_estop(0.01, true), Action::Publish(0.0, 0.0));
        assert_eq!(g.command(0.02, 0.2, 0.1), Action::Silent);
        g.set_estop(0.03, false);
        assert!(matches!(g.command(0.04, 0.2, 0.1), Action::Publish(v, _) if v > 0.0));
        assert_eq!(
            g.set_controller_alive(0.05, false),
            Action::Publish(0.0, 0.0)
        );
        assert_eq!(g.stopped(), Some(StopReason::ControllerGone));
        assert_eq!(g.command(0.06, 0.2, 0.1), Action::Silent);
        assert_eq!(g.rejected, 2);
        assert_eq!(g.command(0.07, f64::NAN, 0.0), Action::Silent);
    }

    /// Any value at all (finite, huge, NaN, infinite) for the property tests.
    fn any_value() -> impl proptest::strategy::Strategy<Value = f64> {
        use proptest::prelude::*;
        prop_oneof![
            -2.0..2.0f64,
            proptest::num::f64::ANY,
            Just(f64::NAN),
            Just(f64::INFINITY),
            Just(-1e300),
        ]
    }

    proptest::proptest! {
        #![proptest_config(proptest::prelude::ProptestConfig {
            rng_seed: proptest::test_runner::RngSeed::Fixed(20261225),
            ..proptest::prelude::ProptestConfig::default()
        })]
        /// Whatever arrives in whatever order (commands of any value, ticks, the e-stop, the
        /// controller coming and going): every output is finite and within the limits, nothing
        /// but zero goes out while the e-stop is set or the controller is gone, and the output
        /// never changes faster than the acceleration bounds allow.
        #[test]
        fn the_gate_never_sends_what_the_robot_must_not_do(
            events in proptest::collection::vec((0u8..5, any_value(), any_value(), 0.0..0.2f64), 1..300),
        ) {
            let limits = Limits::default();
            let mut g = Gate::new(limits, Timing::default());
            let (mut now, mut estop, mut alive) = (0.0f64, false, false);
            let mut last = (0.0f64, 0.0f64, f64::NEG_INFINITY);
            for (kind, v, w, dt) in events {
                now += dt;
                let action = match kind {
                    0 | 1 => g.command(now, v, w),
                    2 => g.tick(now),
                    3 => { estop = v > 0.0; g.set_estop(now, estop) }
                    _ => { alive = w > 0.0; g.set_controller_alive(now, alive) }
                };
                if let Action::Publish(v, w) = action {
                    proptest::prop_assert!(v.is_finite() && w.is_finite());
                    proptest::prop_assert!(v >= limits.v_min - 1e-12 && v <= limits.v_max + 1e-12, "v {}", v);
                    proptest::prop_assert!(w.abs() <= limits.omega_max + 1e-12, "omega {}", w);
                    if estop || !alive {
                        proptest::prop_assert_eq!((v, w), (0.0, 0.0));
                    }
                    // A step towards a target is bounded by the acceleration; stops go to zero
                    // at once.
                    if (v, w) != (0.0, 0.0) && last.2.is_finite() {
                        let dt = (now - last.2).clamp(0.0, 1.0 / Timing::default().rate_hz.max(1e-3));
                        proptest::prop_assert!((v - last.0).abs() <= limits.accel * dt + 1e-9);
                        proptest::prop_assert!((w - last.1).abs() <= limits.yaw_accel * dt + 1e-9);
                    }
                    last = (v, w, now);
                }
            }
        }
    }
}
