//! The controller's cycle statistics of a live run, gathered from its diagnostics
//! (`push/<robot>/mppi/diag`): what a demo or a real-time run reports beside its result.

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
}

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
        }
    }
}

impl CycleStats {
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
        )
    }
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
        }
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
    }
}
