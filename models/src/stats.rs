//! Timing statistics the services and benchmarks report: percentiles (nearest rank on the sorted
//! values) and a bounded window of the latest samples, so a service that runs for days keeps a
//! fixed amount of memory for its p50/p99.

use std::collections::VecDeque;

/// The `q`-quantile (0..=1) of `values` by nearest rank; sorts `values` in place. `None` when empty.
pub fn percentile(values: &mut [f64], q: f64) -> Option<f64> {
    if values.is_empty() {
        return None;
    }
    values.sort_by(f64::total_cmp);
    let idx = ((values.len() - 1) as f64 * q.clamp(0.0, 1.0)).round() as usize;
    Some(values[idx.min(values.len() - 1)])
}

/// The latest `capacity` samples.
#[derive(Debug, Clone)]
pub struct SampleWindow {
    samples: VecDeque<f64>,
    capacity: usize,
}

impl SampleWindow {
    /// A window of at most `capacity` samples (at least 1).
    pub fn new(capacity: usize) -> Self {
        SampleWindow {
            samples: VecDeque::with_capacity(capacity.clamp(1, 4096)),
            capacity: capacity.max(1),
        }
    }

    /// Adds a sample, dropping the oldest when full.
    pub fn push(&mut self, v: f64) {
        if self.samples.len() == self.capacity {
            self.samples.pop_front();
        }
        self.samples.push_back(v);
    }

    /// Samples held.
    pub fn len(&self) -> usize {
        self.samples.len()
    }

    /// Whether none are held.
    pub fn is_empty(&self) -> bool {
        self.samples.is_empty()
    }

    /// The `q`-quantile of the samples held.
    pub fn percentile(&self, q: f64) -> Option<f64> {
        let mut v: Vec<f64> = self.samples.iter().copied().collect();
        percentile(&mut v, q)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nearest_rank_percentiles_and_a_bounded_window() {
        let mut v = vec![5.0, 1.0, 4.0, 2.0, 3.0];
        assert_eq!(percentile(&mut v, 0.5), Some(3.0));
        assert_eq!(percentile(&mut v, 1.0), Some(5.0));
        assert_eq!(percentile(&mut [], 0.5), None);
        let mut w = SampleWindow::new(3);
        for x in [10.0, 1.0, 2.0, 3.0] {
            w.push(x);
        }
        assert_eq!(w.len(), 3);
        assert_eq!(
            w.percentile(1.0),
            Some(3.0),
            "the oldest sample left the window"
        );
    }
}
