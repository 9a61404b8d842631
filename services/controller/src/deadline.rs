//! Anytime MPPI: the samples K a live cycle can afford. A cycle that overran its compute budget
//! shrinks K for the next ones in proportion (the cycle's time is close to linear in K); after a
//! run of cycles with room K grows back, never beyond what the measured time per sample
//! predicts fits, nor beyond the configured K. A late remote reply's fallback gets the K that fits
//! the time left instead of repeating the whole cycle's work. (Extension: the thesis runs a fixed
//! K.)
//!
//! [`PhaseYield`]: controllers that share one model server and tick in phase (one clock, one
//! launch script) queue behind each other every period, however the server batches them: their
//! work is the same on the same cores. A reply that waited behind other clients' queries delays
//! this controller's next cycle by that wait, once, so the controllers spread themselves over the
//! period and each is served as if alone. (Extension.)

use serde::{Deserialize, Serialize};

/// Settings of the deadline.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DeadlineConfig {
    /// Adapt K to the budget (off: every cycle draws the configured K, as in lockstep where the
    /// controller's time is free).
    pub adaptive: bool,
    /// A cycle's compute budget, as a share of the control period (0.6: 60 ms of 100 ms).
    pub budget_share: f64,
    /// Fewest samples K.
    pub min_samples: usize,
    /// K is a multiple of this (the rollout's thread split and the AMX blocks of 32 rows).
    pub granularity: usize,
    /// Cycles in a row within 75 % of the budget before K grows.
    pub grow_after: u32,
    /// Factor K grows by.
    pub grow_factor: f64,
    /// Move the cycle out of the way of other clients of the model server ([`PhaseYield`]).
    pub yield_phase: bool,
}

impl Default for DeadlineConfig {
    fn default() -> Self {
        DeadlineConfig {
            adaptive: true,
            budget_share: 0.6,
            min_samples: 64,
            granularity: 32,
            grow_after: 5,
            grow_factor: 1.25,
            yield_phase: true,
        }
    }
}

impl DeadlineConfig {
    /// Checks what a file or a flag can get wrong.
    pub fn validate(&self) -> Result<(), String> {
        if !(self.budget_share > 0.0 && self.budget_share <= 1.0) {
            return Err(format!(
                "budget_share ({}) must be in (0, 1]",
                self.budget_share
            ));
        }
        if self.min_samples == 0 || self.granularity == 0 {
            return Err("min_samples and granularity must be > 0".into());
        }
        if !(self.grow_factor.is_finite() && self.grow_factor > 1.0) {
            return Err(format!("grow_factor ({}) must be > 1", self.grow_factor));
        }
        Ok(())
    }
}

/// The K of the next cycle, from the times of the last ones.
#[derive(Debug, Clone)]
pub struct SampleBudget {
    cfg: DeadlineConfig,
    max: usize,
    k: usize,
    /// Smoothed cycle time per sample, ms.
    per_sample_ms: Option<f64>,
    /// Smoothed in-process rollout time per sample, ms (the fallback's estimate).
    local_per_sample_ms: Option<f64>,
    calm: u32,
    shrinks: u64,
}

/// Weight of the newest measurement in the smoothed times.
const SMOOTHING: f64 = 0.3;

fn smooth(old: Option<f64>, new: f64) -> Option<f64> {
    Some(old.map_or(new, |o| (1.0 - SMOOTHING) * o + SMOOTHING * new))
}

impl SampleBudget {
    /// Starts at the configured K (`max`).
    pub fn new(cfg: DeadlineConfig, max: usize) -> Self {
        SampleBudget {
            cfg,
            max: max.max(1),
            k: max.max(1),
            per_sample_ms: None,
            local_per_sample_ms: None,
            calm: 0,
            shrinks: 0,
        }
    }

    /// K for the next cycle.
    pub fn samples(&self) -> usize {
        self.k
    }

    /// Times K was cut so far.
    pub fn shrinks(&self) -> u64 {
        self.shrinks
    }

    /// The fewest samples allowed (the configured K when that is smaller).
    fn floor(&self) -> usize {
        self.cfg.min_samples.min(self.max)
    }

    /// `k` rounded down to the granularity, within [floor, max].
    fn fit(&self, k: f64) -> usize {
        let g = self.cfg.granularity;
        let k = if k.is_finite() {
            k.max(0.0) as usize
        } else {
            0
        };
        (k / g * g).clamp(self.floor(), self.max)
    }

    /// A cycle of `k` samples took `cycle_ms` against a budget of `budget_ms`: sets the next K.
    pub fn observe(&mut self, k: usize, cycle_ms: f64, budget_ms: f64) {
        if !self.cfg.adaptive || k == 0 || !cycle_ms.is_finite() || cycle_ms < 0.0 {
            return;
        }
        let per = cycle_ms / k as f64;
        self.per_sample_ms = smooth(self.per_sample_ms, per);
        if cycle_ms > budget_ms {
            // Shrink at once, to what this cycle's own rate says fits with 10 % to spare.
            let next = self.fit(0.9 * budget_ms / per).min(k);
            if next < self.k {
                self.shrinks += 1;
            }
            self.k = next;
            self.calm = 0;
        } else if cycle_ms < 0.75 * budget_ms {
            self.calm += 1;
            if self.calm >= self.cfg.grow_after && self.k < self.max {
                let per = self.per_sample_ms.unwrap_or(per);
                // At least one granule more (1.25 · 64 would round back down to 64).
                let step = (self.k as f64 * self.cfg.grow_factor)
                    .max((self.k + self.cfg.granularity) as f64);
                self.k = self.fit(step.min(0.9 * budget_ms / per)).max(self.k);
                self.calm = 0;
            }
        } else {
            self.calm = 0;
        }
    }

    /// The model server did not answer a cycle of `k` samples within the wait: K is too large
    /// for it now (it is busy, or shares its cores), so the next cycles draw a step fewer
    /// (K / `grow_factor`), and grow back when there is room.
    pub fn late(&mut self, k: usize) {
        if !self.cfg.adaptive || k == 0 {
            return;
        }
        let next = self.fit(k as f64 / self.cfg.grow_factor.max(1.0)).min(k);
        if next < self.k {
            self.shrinks += 1;
        }
        self.k = next;
        self.calm = 0;
    }

    /// An in-process rollout of `k` samples took `rollout_ms` (the fallback's estimate).
    pub fn observe_local(&mut self, k: usize, rollout_ms: f64) {
        if k > 0 && rollout_ms.is_finite() && rollout_ms >= 0.0 {
            self.local_per_sample_ms = smooth(self.local_per_sample_ms, rollout_ms / k as f64);
        }
    }

    /// The samples an in-process fallback may roll out in `remaining_ms`, of the `k` drawn:
    /// all of them when adaptation is off, the floor while nothing is measured yet (the first
    /// cycle), otherwise what the measured in-process rate (or the cycle rate) says fits, at
    /// least the floor.
    pub fn fallback_samples(&self, k: usize, remaining_ms: f64) -> usize {
        if !self.cfg.adaptive {
            return k;
        }
        let Some(per) = self.local_per_sample_ms.or(self.per_sample_ms) else {
            return self.floor().min(k);
        };
        self.fit(0.8 * remaining_ms / per)
            .min(k)
            .max(self.floor().min(k))
    }
}

/// A reply that waited less than this behind other queries does not move the cycle, ms (the
/// jitter of clients already spread).
pub const YIELD_MIN_WAIT_MS: f64 = 1.0;

/// Nor one that waited less than this share of its own computation.
pub const YIELD_MIN_SHARE: f64 = 0.2;

/// A shift is at most this share of the control period (one period of at most 1.5 times its
/// length).
pub const YIELD_MAX_SHIFT_SHARE: f64 = 0.5;

/// Cycles after a shift before the next may shift (the spread takes one period; more clients
/// than the period holds keep rotating, but not every cycle).
pub const YIELD_COOLDOWN: u32 = 5;

/// Moves a controller's cycle out of other clients' way on a shared model server: see the
/// module's doc.
#[derive(Debug, Clone, Default)]
pub struct PhaseYield {
    enabled: bool,
    cooldown: u32,
    shifts: u64,
}

impl PhaseYield {
    /// Yields when `enabled` (off: never moves the cycle).
    pub fn new(enabled: bool) -> Self {
        PhaseYield {
            enabled,
            ..PhaseYield::default()
        }
    }

    /// Times the cycle was moved so far.
    pub fn shifts(&self) -> u64 {
        self.shifts
    }

    /// A served reply waited `behind_ms` in the server's queue while the server computed other
    /// queries (its `queued_behind_ms`; the time the server took to pick it up, a busy machine
    /// rather than another client, is not in it) and took `compute_ms` to compute (both as the
    /// server reports them: anything not finite or negative counts as 0): how much later than
    /// its period says the next cycle should start, if at all.
    pub fn after_reply(
        &mut self,
        behind_ms: f64,
        compute_ms: f64,
        period: std::time::Duration,
    ) -> Option<std::time::Duration> {
        let sane = |ms: f64| if ms.is_finite() && ms > 0.0 { ms } else { 0.0 };
        let (behind_ms, compute_ms) = (sane(behind_ms), sane(compute_ms));
        if self.cooldown > 0 {
            self.cooldown -= 1;
            return None;
        }
        if !self.enabled || behind_ms < YIELD_MIN_WAIT_MS.max(YIELD_MIN_SHARE * compute_ms) {
            return None;
        }
        let max_ms = period.as_secs_f64() * 1e3 * YIELD_MAX_SHIFT_SHARE;
        self.cooldown = YIELD_COOLDOWN;
        self.shifts += 1;
        Some(std::time::Duration::from_secs_f64(
            behind_ms.min(max_ms) * 1e-3,
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_overrun_shrinks_k_in_proportion_and_room_grows_it_back_to_the_configured_k() {
        let mut b = SampleBudget::new(DeadlineConfig::default(), 512);
        assert_eq!(b.samples(), 512);
        // 512 samples in 120 ms against 60 ms: 0.9 · 60 / (120 / 512) = 230 → 224.
        b.observe(512, 120.0, 60.0);
        assert_eq!(b.samples(), 224);
        assert_eq!(b.shrinks(), 1);
        // Four calm cycles: not yet.
        for _ in 0..4 {
            b.observe(224, 20.0, 60.0);
        }
        assert_eq!(b.samples(), 224);
        b.observe(224, 20.0, 60.0);
        assert_eq!(b.samples(), 256, "224 · 1.25 = 280 → 256 (granularity 32)");
        for _ in 0..40 {
            let k = b.samples();
            b.observe(k, k as f64 * 20.0 / 224.0, 60.0);
        }
        assert_eq!(b.samples(), 512, "back to the configured K, never above");
    }

    #[test]
    fn k_grows_back_from_the_floor() {
        let mut b = SampleBudget::new(DeadlineConfig::default(), 512);
        // 1.05 ms a sample: 0.9 · 60 / 1.05 = 51 samples fit, the floor is 64.
        b.observe(512, 540.0, 60.0);
        assert_eq!(b.samples(), 64);
        for _ in 0..5 {
            b.observe(64, 5.0, 60.0);
        }
        assert_eq!(
            b.samples(),
            96,
            "1.25 · 64 = 80 rounds to 64: one granule more"
        );
    }

    #[test]
    fn growth_stops_where_the_measured_rate_says_the_budget_ends() {
        let mut b = SampleBudget::new(DeadlineConfig::default(), 2048);
        b.observe(2048, 400.0, 60.0);
        let k = b.samples();
        assert!((64..2048).contains(&k));
        // 0.2 ms per sample: 0.9 · 60 / 0.2 = 270 samples fit.
        for _ in 0..100 {
            let k = b.samples();
            b.observe(k, 0.2 * k as f64, 60.0);
            assert!(0.2 * b.samples() as f64 <= 60.0, "{}", b.samples());
        }
    }

    #[test]
    fn k_never_falls_below_the_floor_and_bad_times_are_ignored() {
        let mut b = SampleBudget::new(DeadlineConfig::default(), 512);
        b.observe(512, 10_000.0, 60.0);
        assert_eq!(b.samples(), 64);
        b.observe(64, f64::NAN, 60.0);
        b.observe(64, -1.0, 60.0);
        assert_eq!(b.samples(), 64);
        // A configured K below the floor stays as it is.
        let mut small = SampleBudget::new(DeadlineConfig::default(), 16);
        small.observe(16, 500.0, 60.0);
        assert_eq!(small.samples(), 16);
    }

    #[test]
    fn off_it_keeps_the_configured_k() {
        let cfg = DeadlineConfig {
            adaptive: false,
            ..DeadlineConfig::default()
        };
        let mut b = SampleBudget::new(cfg, 512);
        b.observe(512, 500.0, 60.0);
        assert_eq!(b.samples(), 512);
        assert_eq!(b.fallback_samples(512, 5.0), 512);
    }

    #[test]
    fn a_fallback_rolls_out_what_fits_the_time_left() {
        let mut b = SampleBudget::new(DeadlineConfig::default(), 512);
        assert_eq!(
            b.fallback_samples(512, 30.0),
            64,
            "nothing measured yet: the floor"
        );
        b.observe_local(512, 51.2);
        // 0.1 ms per sample, 30 ms left: 0.8 · 30 / 0.1 = 240 → 224.
        assert_eq!(b.fallback_samples(512, 30.0), 224);
        assert_eq!(b.fallback_samples(512, 0.0), 64, "the floor");
        assert_eq!(
            b.fallback_samples(100, 1000.0),
            100,
            "never more than drawn"
        );
    }

    #[test]
    fn settings_are_checked() {
        assert!(DeadlineConfig::default().validate().is_ok());
        for bad in [
            DeadlineConfig {
                budget_share: 0.0,
                ..DeadlineConfig::default()
            },
            DeadlineConfig {
                min_samples: 0,
                ..DeadlineConfig::default()
            },
            DeadlineConfig {
                grow_factor: 1.0,
                ..DeadlineConfig::default()
            },
        ] {
            assert!(bad.validate().is_err(), "{bad:?}");
        }
    }

    #[test]
    fn a_late_remote_reply_cuts_k_a_step_and_calm_cycles_grow_it_back() {
        let mut b = SampleBudget::new(DeadlineConfig::default(), 512);
        b.late(512);
        assert_eq!(b.samples(), 384, "512 / 1.25 = 409.6 → 384");
        assert_eq!(b.shrinks(), 1);
        for _ in 0..5 {
            b.observe(384, 20.0, 60.0);
        }
        assert!(b.samples() > 384, "{}", b.samples());
        let mut fixed = SampleBudget::new(
            DeadlineConfig {
                adaptive: false,
                ..DeadlineConfig::default()
            },
            512,
        );
        fixed.late(512);
        assert_eq!(fixed.samples(), 512);
    }

    const PERIOD: std::time::Duration = std::time::Duration::from_millis(100);

    #[test]
    fn a_reply_that_queued_behind_others_delays_the_next_cycle_by_its_wait_once() {
        let mut y = PhaseYield::new(true);
        // Third in line behind two 15 ms queries: 30 ms later next time, then it is alone.
        assert_eq!(
            y.after_reply(30.0, 15.0, PERIOD),
            Some(std::time::Duration::from_millis(30))
        );
        assert_eq!(y.shifts(), 1);
        // Within the cooldown nothing moves, even a long wait.
        for _ in 0..YIELD_COOLDOWN {
            assert_eq!(y.after_reply(30.0, 15.0, PERIOD), None);
        }
        assert_eq!(
            y.after_reply(30.0, 15.0, PERIOD),
            Some(std::time::Duration::from_millis(30))
        );
        assert_eq!(y.shifts(), 2);
    }

    #[test]
    fn short_waits_bad_numbers_and_a_disabled_yield_never_move_the_cycle() {
        let mut y = PhaseYield::new(true);
        // Under 1 ms, or under a fifth of its own compute (jitter of spread clients).
        assert_eq!(y.after_reply(0.8, 0.5, PERIOD), None);
        assert_eq!(y.after_reply(2.5, 15.0, PERIOD), None);
        for bad in [f64::NAN, f64::INFINITY, -5.0] {
            assert_eq!(y.after_reply(bad, 15.0, PERIOD), None);
        }
        assert_eq!(y.shifts(), 0);
        // A non-finite compute time counts as 0: the wait alone decides.
        assert!(y.after_reply(5.0, f64::NAN, PERIOD).is_some());
        let mut off = PhaseYield::new(false);
        assert_eq!(off.after_reply(40.0, 15.0, PERIOD), None);
        assert_eq!(off.shifts(), 0);
    }

    #[test]
    fn a_shift_is_at_most_half_the_period() {
        let mut y = PhaseYield::new(true);
        assert_eq!(
            y.after_reply(500.0, 15.0, PERIOD),
            Some(std::time::Duration::from_millis(50))
        );
    }
}
