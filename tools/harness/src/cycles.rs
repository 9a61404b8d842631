//! The controller's cycle statistics of a live run, gathered from its diagnostics
//! (`push/<robot>/mppi/diag`): what a demo or a real-time run reports beside its result. With the
//! commands heard on the mesh and on the robot's ROS side, the latency chain of each cycle: the
//! age of the state it planned on, its time, and the time until its command is on the ROS side.

use push_models::stats::SampleWindow;
use push_proto::msg;
use serde::Serialize;

/// Cycles seen so far (times of the latest 100 000, a run of almost three hours at 10 Hz).
#[derive(Debug, Clone)]
pub struct CycleLog {
    cycle_ms: SampleWindow,
    cycles: u64,
    local: u64,
    remote: u64,
    missed: u64,
    fallbacks: u64,
    phase_shifts: u64,
    samples: SampleWindow,
    horizon: u32,
    state_age_ms: SampleWindow,
    /// Cycle starts, commands on the mesh and on the ROS side, ns (each at most [`KEPT`]).
    cycle_starts: Vec<u64>,
    mesh_commands: Vec<u64>,
    ros_commands: Vec<u64>,
}

/// Times kept of each link of the chain.
const KEPT: usize = 100_000;

/// The summary of a run's control cycles.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct CycleStats {
    /// Cycles that planned (one diagnostics message each).
    pub cycles: u64,
    /// Cycles longer than the control period, as the controller counted them.
    pub missed_periods: u64,
    /// Cycles rolled out through the model server.
    pub remote: u64,
    /// Cycles rolled out in-process (the fallback, when a model server is configured).
    pub local: u64,
    /// Cycle time, ms, median.
    pub cycle_ms_p50: f64,
    /// Cycle time, ms, 99th percentile.
    pub cycle_ms_p99: f64,
    /// Cycles served in-process because the model server was late or its reply refused, as
    /// the controller counted them.
    pub fallbacks: u64,
    /// Cycles moved later because their query had queued behind other clients' on the model
    /// server, as the controller counted them.
    pub phase_shifts: u64,
    /// Samples K the cycles used (the deadline may cut it): fewest, median, most.
    pub samples_min: u32,
    /// Median K.
    pub samples_p50: u32,
    /// Most K.
    pub samples_max: u32,
    /// Horizon T of the last cycle.
    pub horizon: u32,
    /// Age of the state a cycle planned on when it started, ms, median (`None`: no state on this
    /// machine's clock).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub state_age_ms_p50: Option<f64>,
    /// The same, 99th percentile.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub state_age_ms_p99: Option<f64>,
    /// Cycle start to the cycle's command on the robot's ROS side, ms, median (`None`: the ROS
    /// side was not observed).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub to_ros_ms_p50: Option<f64>,
    /// The same, 99th percentile.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub to_ros_ms_p99: Option<f64>,
}

impl Default for CycleLog {
    fn default() -> Self {
        CycleLog {
            cycle_ms: SampleWindow::new(100_000),
            cycles: 0,
            local: 0,
            remote: 0,
            missed: 0,
            fallbacks: 0,
            phase_shifts: 0,
            samples: SampleWindow::new(100_000),
            horizon: 0,
            state_age_ms: SampleWindow::new(KEPT),
            cycle_starts: Vec::new(),
            mesh_commands: Vec::new(),
            ros_commands: Vec::new(),
        }
    }
}

impl CycleStats {
    /// With the percentiles of the cycles' times to the ROS side.
    fn with_chain(mut self, to_ros: &[f64]) -> Self {
        let mut v = to_ros.to_vec();
        self.to_ros_ms_p50 = push_models::stats::percentile(&mut v, 0.5);
        self.to_ros_ms_p99 = push_models::stats::percentile(&mut v, 0.99);
        self
    }

    /// The summary as one line.
    pub fn line(&self) -> String {
        format!(
            "{} cycles at K = {}..{} (median {}), T = {}: {} missed the period, {} remote / {} in-process ({} fallbacks), {} phase shifts, cycle {:.1} ms p50 / {:.1} ms p99",
            self.cycles,
            self.samples_min,
            self.samples_max,
            self.samples_p50,
            self.horizon,
            self.missed_periods,
            self.remote,
            self.local,
            self.fallbacks,
            self.phase_shifts,
            self.cycle_ms_p50,
            self.cycle_ms_p99
        ) + &self.chain_line()
    }

    /// The latency chain as a clause of [`CycleStats::line`] (empty where it was not measured).
    fn chain_line(&self) -> String {
        let mut out = String::new();
        if let (Some(a), Some(b)) = (self.state_age_ms_p50, self.state_age_ms_p99) {
            out += &format!(", state age {a:.1} / {b:.1} ms");
        }
        if let (Some(a), Some(b)) = (self.to_ros_ms_p50, self.to_ros_ms_p99) {
            out += &format!(", cycle start to ROS {a:.1} / {b:.1} ms");
        }
        out
    }
}

/// Pushes `v` unless `list` holds [`KEPT`] already.
fn keep(list: &mut Vec<u64>, v: u64) {
    if list.len() < KEPT {
        list.push(v);
    }
}

/// The first of the sorted `list` at or after `t`.
fn first_at_or_after(list: &[u64], t: u64) -> Option<u64> {
    list.get(list.partition_point(|&x| x < t)).copied()
}

/// Each cycle's time from its start to its command on the ROS side, ms: its command is the first
/// one on the mesh at or after its start, and that one is on the ROS side with the first ROS
/// command heard at or after it. A cycle without both within a second has none.
pub fn to_ros_ms(cycle_starts: &[u64], mesh: &[u64], ros: &[u64]) -> Vec<f64> {
    let (mut mesh, mut ros) = (mesh.to_vec(), ros.to_vec());
    mesh.sort_unstable();
    ros.sort_unstable();
    cycle_starts
        .iter()
        .filter_map(|&s| {
            let c = first_at_or_after(&mesh, s)?;
            let r = first_at_or_after(&ros, c)?;
            let ms = (r - s) as f64 * 1e-6;
            (ms < 1000.0).then_some(ms)
        })
        .collect()
}

impl CycleLog {
    /// Takes one cycle's diagnostics.
    pub fn observe(&mut self, d: &msg::ControllerDiagnostics) {
        self.cycles += 1;
        self.cycle_ms.push(d.cycle_ms);
        match d.rollout_source.as_str() {
            "remote" => self.remote += 1,
            _ => self.local += 1,
        }
        self.missed = self.missed.max(d.missed_deadlines);
        self.fallbacks = self.fallbacks.max(d.fallbacks);
        self.phase_shifts = self.phase_shifts.max(d.phase_shifts);
        self.samples.push(d.sample_count as f64);
        self.horizon = d.horizon;
        if d.state_age_ms > 0.0 {
            self.state_age_ms.push(d.state_age_ms);
        }
        if d.cycle_start_ns > 0 {
            keep(&mut self.cycle_starts, d.cycle_start_ns);
        }
    }

    /// A controller command was on the mesh, stamped `stamp_ns` (its publisher's clock).
    pub fn observe_mesh_command(&mut self, stamp_ns: u64) {
        keep(&mut self.mesh_commands, stamp_ns);
    }

    /// A command arrived on the robot's ROS side at `at_ns` (this machine's clock).
    pub fn observe_ros_command(&mut self, at_ns: u64) {
        keep(&mut self.ros_commands, at_ns);
    }

    /// The summary so far (zeros before the first cycle).
    pub fn stats(&self) -> CycleStats {
        CycleStats {
            cycles: self.cycles,
            missed_periods: self.missed,
            remote: self.remote,
            local: self.local,
            cycle_ms_p50: self.cycle_ms.percentile(0.5).unwrap_or(0.0),
            cycle_ms_p99: self.cycle_ms.percentile(0.99).unwrap_or(0.0),
            fallbacks: self.fallbacks,
            phase_shifts: self.phase_shifts,
            samples_min: self.samples.percentile(0.0).unwrap_or(0.0) as u32,
            samples_p50: self.samples.percentile(0.5).unwrap_or(0.0) as u32,
            samples_max: self.samples.percentile(1.0).unwrap_or(0.0) as u32,
            horizon: self.horizon,
            state_age_ms_p50: self.state_age_ms.percentile(0.5),
            state_age_ms_p99: self.state_age_ms.percentile(0.99),
            to_ros_ms_p50: None,
            to_ros_ms_p99: None,
        }
        .with_chain(&to_ros_ms(
            &self.cycle_starts,
            &self.mesh_commands,
            &self.ros_commands,
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn diag(ms: f64, missed: u64, source: &str) -> msg::ControllerDiagnostics {
        msg::ControllerDiagnostics {
            cycle_ms: ms,
            missed_deadlines: missed,
            fallbacks: missed,
            phase_shifts: 2 * missed,
            rollout_source: source.into(),
            sample_count: if source == "local" { 256 } else { 512 },
            horizon: 40,
            ..msg::ControllerDiagnostics::default()
        }
    }

    #[test]
    fn a_run_of_cycles_is_summarised() {
        let mut log = CycleLog::default();
        assert_eq!(log.stats().cycles, 0);
        for i in 0..99 {
            log.observe(&diag(40.0 + i as f64 * 0.1, 0, "remote"));
        }
        log.observe(&diag(130.0, 1, "local"));
        let s = log.stats();
        assert_eq!(
            (s.cycles, s.missed_periods, s.remote, s.local),
            (100, 1, 99, 1)
        );
        assert_eq!(
            (s.samples_min, s.samples_p50, s.samples_max, s.horizon),
            (256, 512, 512, 40)
        );
        assert_eq!((s.fallbacks, s.phase_shifts), (1, 2));
        assert!(
            s.cycle_ms_p50 > 44.0 && s.cycle_ms_p50 < 46.0,
            "{}",
            s.cycle_ms_p50
        );
        assert!(s.cycle_ms_p99 >= 49.0, "{}", s.cycle_ms_p99);
        assert_eq!((s.state_age_ms_p50, s.to_ros_ms_p50), (None, None));
    }

    #[test]
    fn each_cycle_is_timed_to_its_command_on_the_ros_side() {
        let ms = 1_000_000u64;
        // Cycles at 0, 100, 200 ms; their commands 40 ms later; the bridge's steady 20 Hz resends
        // in between arrive too; the last cycle's command never reaches ROS.
        let starts = [1000 * ms, 1100 * ms, 1200 * ms];
        let mesh = [1040 * ms, 1145 * ms, 1240 * ms];
        let ros = [1020 * ms, 1041 * ms, 1091 * ms, 1146 * ms];
        let t = to_ros_ms(&starts, &mesh, &ros);
        assert_eq!(t.len(), 2);
        assert!(
            (t[0] - 41.0).abs() < 1e-9 && (t[1] - 46.0).abs() < 1e-9,
            "{t:?}"
        );
        let mut log = CycleLog::default();
        let mut d = diag(40.0, 0, "remote");
        d.state_age_ms = 7.5;
        d.cycle_start_ns = starts[0];
        log.observe(&d);
        log.observe_mesh_command(mesh[0]);
        log.observe_ros_command(ros[1]);
        let s = log.stats();
        assert_eq!(s.state_age_ms_p50, Some(7.5));
        assert_eq!(s.to_ros_ms_p99, Some(41.0));
        assert!(
            s.line().contains("cycle start to ROS 41.0 / 41.0 ms"),
            "{}",
            s.line()
        );
    }
}
