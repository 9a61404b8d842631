//! Rate-limited warnings: one log line per cause per interval, with the count of what it folds.
//! A service that drops a burst of bad messages says so once a second, not once a message.

use std::collections::HashMap;
use std::sync::Mutex;
use std::time::{Duration, Instant};

/// Interval between two lines of one cause.
pub const WARN_INTERVAL: Duration = Duration::from_secs(1);

/// Counts occurrences per cause and says when a line is due.
///
/// ```
/// let warn = push_node::RateLimited::default();
/// for _ in 0..1000 {
///     if let Some(n) = warn.due("bad payload") {
///         tracing::warn!(dropped = n, "payloads dropped");
///     }
/// }
/// ```
#[derive(Debug)]
pub struct RateLimited {
    interval: Duration,
    causes: Mutex<HashMap<&'static str, Cause>>,
}

#[derive(Debug)]
struct Cause {
    /// When the last line was due (`None`: never).
    last: Option<Instant>,
    /// Occurrences since that line.
    folded: u64,
}

impl Default for RateLimited {
    fn default() -> Self {
        RateLimited::every(WARN_INTERVAL)
    }
}

impl RateLimited {
    /// At most one line per cause per `interval`.
    pub fn every(interval: Duration) -> Self {
        RateLimited {
            interval,
            causes: Mutex::new(HashMap::new()),
        }
    }

    /// Counts one occurrence of `cause` now; `Some(n)` when a line is due, `n` the occurrences it
    /// stands for (this one and those folded since the last line).
    pub fn due(&self, cause: &'static str) -> Option<u64> {
        self.due_at(cause, Instant::now())
    }

    /// [`RateLimited::due`] at a given time.
    pub fn due_at(&self, cause: &'static str, now: Instant) -> Option<u64> {
        // A poisoned lock only means a panic elsewhere mid-count: the counts are still numbers.
        let mut causes = self.causes.lock().unwrap_or_else(|p| p.into_inner());
        let c = causes.entry(cause).or_insert(Cause {
            last: None,
            folded: 0,
        });
        c.folded += 1;
        let due = c
            .last
            .is_none_or(|t| now.saturating_duration_since(t) >= self.interval);
        if due {
            c.last = Some(now);
            Some(std::mem::take(&mut c.folded))
        } else {
            None
        }
    }
}

/// `tracing::warn!` at most once a second for this call site, with `repeats` the occurrences the
/// line stands for (this one and those folded since the last line):
/// `push_node::warn_every_second!(error = %e, "corridor dropped")`.
#[macro_export]
macro_rules! warn_every_second {
    ($($arg:tt)+) => {{
        static LIMIT: ::std::sync::OnceLock<$crate::RateLimited> = ::std::sync::OnceLock::new();
        if let Some(repeats) = LIMIT.get_or_init(::std::default::Default::default).due("site") {
            $crate::tracing::warn!(repeats, $($arg)+);
        }
    }};
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn one_line_per_cause_per_interval_with_the_count_it_folds() {
        let w = RateLimited::every(Duration::from_secs(1));
        let t = Instant::now();
        assert_eq!(w.due_at("a", t), Some(1));
        let mut lines = 0;
        for i in 1..=500 {
            if w.due_at("a", t + Duration::from_millis(i)).is_some() {
                lines += 1;
            }
        }
        assert_eq!(lines, 0, "nothing more within the interval");
        // Another cause has its own line.
        assert_eq!(w.due_at("b", t), Some(1));
        // After the interval: one line standing for the 500 folded and this one.
        assert_eq!(w.due_at("a", t + Duration::from_millis(1000)), Some(501));
        assert_eq!(w.due_at("a", t + Duration::from_millis(1001)), None);
    }
}
