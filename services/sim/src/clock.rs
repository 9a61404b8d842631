//! The two clocks of the simulator, as pure state machines (the service feeds them wall-clock
//! ticks and arriving commands; tests feed them a scripted timeline).
//!
//! - Lockstep: one control step per command, as fast as compute allows.
//! - Real time: 120 Hz ticks, one substep each, under the latest command: a command takes effect
//!   from the tick after it arrives, as on the real base, which does not wait for a control-step
//!   boundary. Every `substeps` ticks close a control step (its events, and the LiDAR when due).
//!   A command older than `command_timeout` stops the robot, as the real base does.
//!
//! A command sequence whose commands arrive at the control-step boundaries gives the same
//! trajectory under either clock, to the bit, for a fixed seed. (Before, the real-time clock
//! latched the latest command at each boundary: a controller out of phase with the simulator
//! then saw its command applied one or two periods late, and skipped now and then; 3 of 6 runs
//! of Table 5.3 in real time lost the box.)

use crate::physics::{SimEvent, Simulator, Snapshot};
use push_models::UnicycleCommand;

/// Which clock drives the simulator.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum ClockKind {
    /// Wall-clock pacing, states at the substep rate (120 Hz).
    Realtime,
    /// One control step per received command.
    Lockstep,
}

/// The latest command and when (simulated time) it arrived.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CommandLatch {
    latest: Option<(UnicycleCommand, f64)>,
    timeout: f64,
}

impl CommandLatch {
    /// A latch whose commands go stale after `timeout` seconds.
    pub fn new(timeout: f64) -> Self {
        CommandLatch {
            latest: None,
            timeout,
        }
    }

    /// Records a command received at simulated time `at`.
    pub fn receive(&mut self, cmd: UnicycleCommand, at: f64) {
        self.latest = Some((cmd, at));
    }

    /// The command to apply at simulated time `now`: the latest one, or stop when there is none
    /// or it is older than the timeout. The flag says whether it was stale.
    pub fn command_at(&self, now: f64) -> (UnicycleCommand, bool) {
        match self.latest {
            Some((cmd, at)) if now - at <= self.timeout + 1e-9 => (cmd, false),
            Some(_) => (UnicycleCommand::STOP, true),
            None => (UnicycleCommand::STOP, false),
        }
    }
}

/// What one real-time tick produced.
#[derive(Debug, Clone, PartialEq)]
pub struct Tick {
    /// The state to publish this tick.
    pub snapshot: Snapshot,
    /// Set on the tick that completes a control step: that step's events.
    pub step_events: Option<Vec<SimEvent>>,
    /// Whether this tick started a control step.
    pub starts_step: bool,
    /// On a tick that starts a step: whether the latched command had gone stale.
    pub stale_command: bool,
}

/// Real-time driver: call [`tick`](Self::tick) at the substep rate and
/// [`receive`](Self::receive) when a command arrives.
#[derive(Debug, Clone)]
pub struct RealtimeDriver {
    sim: Simulator,
    latch: CommandLatch,
    ticks: u64,
    /// Substeps of the current control step done.
    in_step: u32,
}

impl RealtimeDriver {
    /// Wraps a simulator.
    pub fn new(sim: Simulator) -> Self {
        let timeout = sim.world().physics.command_timeout;
        RealtimeDriver {
            sim,
            latch: CommandLatch::new(timeout),
            ticks: 0,
            in_step: 0,
        }
    }

    /// Simulated time of the last released state.
    pub fn released_time(&self) -> f64 {
        self.ticks as f64 * self.sim.world().physics.substep_dt()
    }

    /// A command arrived now.
    pub fn receive(&mut self, cmd: UnicycleCommand) {
        let now = self.released_time();
        self.latch.receive(cmd, now);
    }

    /// The simulator (its state is that of the last tick).
    pub fn sim(&self) -> &Simulator {
        &self.sim
    }

    /// Mutable simulator access (for scans between steps).
    pub fn sim_mut(&mut self) -> &mut Simulator {
        &mut self.sim
    }

    /// Starts a new episode (see [`Simulator::reset`]); a control step under way is dropped.
    pub fn reset(&mut self, seed: u64, start: Option<(push_models::Pose2, push_models::Pose2)>) {
        self.sim.reset(seed, start);
        self.ticks = 0;
        self.in_step = 0;
        self.latch = CommandLatch::new(self.sim.world().physics.command_timeout);
    }

    /// Advances one substep of wall-clock time under the latest command.
    pub fn tick(&mut self) -> Tick {
        let starts_step = self.in_step == 0;
        let (cmd, stale) = self.latch.command_at(self.released_time());
        let snapshot = self.sim.advance_substep(cmd, self.in_step);
        self.in_step += 1;
        self.ticks += 1;
        let step_events = (self.in_step >= self.sim.world().physics.substeps).then(|| {
            self.in_step = 0;
            self.sim.end_step()
        });
        let stale_command = starts_step && stale;
        Tick {
            snapshot,
            step_events,
            starts_step,
            stale_command,
        }
    }
}
