//! Progress of long work: a bar on a terminal, a plain line every few seconds elsewhere.
//!
//! Labs run evaluations from scripts, under `nohup`, into log files and in CI, where indicatif
//! draws nothing. There a watcher thread prints `what: done/total (percent), rate/s, ETA` to
//! stderr every [`PLAIN_EVERY`] while the bar lives, and a last line when it finishes.

use indicatif::{ProgressBar, ProgressStyle};
use std::io::IsTerminal;
use std::time::{Duration, Instant};

/// How often the plain progress line is printed off a terminal.
pub const PLAIN_EVERY: Duration = Duration::from_secs(5);

/// A progress bar for `n` items.
pub fn bar(n: u64, what: &str) -> ProgressBar {
    bar_with(n, what, "{msg} [{bar:40}] {pos}/{len} ({eta})")
}

/// A progress bar for `n` items drawn with an indicatif `template` on a terminal.
pub fn bar_with(n: u64, what: &str, template: &str) -> ProgressBar {
    let b = ProgressBar::new(n);
    b.set_style(
        ProgressStyle::with_template(template)
            .unwrap_or_else(|_| ProgressStyle::default_bar())
            .progress_chars("=> "),
    );
    b.set_message(what.to_string());
    if !std::io::stderr().is_terminal() {
        watch_plain(&b, what.to_string(), PLAIN_EVERY);
    }
    b
}

/// One plain progress line: `what: 12/30 (40 %), 0.52/s, ETA 35 s`.
pub fn plain_line(what: &str, done: u64, total: u64, elapsed: Duration) -> String {
    let secs = elapsed.as_secs_f64();
    let rate = if secs > 0.0 { done as f64 / secs } else { 0.0 };
    let share = if total > 0 {
        100.0 * done as f64 / total as f64
    } else {
        0.0
    };
    let eta = if rate > 0.0 && total >= done {
        format!("ETA {}", human_duration((total - done) as f64 / rate))
    } else {
        "ETA unknown".to_string()
    };
    format!("{what}: {done}/{total} ({share:.0} %), {rate:.2}/s, {eta}")
}

/// `42 s`, `3 min 20 s`, `1 h 05 min`.
pub fn human_duration(secs: f64) -> String {
    let s = secs.max(0.0).round() as u64;
    match s {
        0..=59 => format!("{s} s"),
        60..=3599 => format!("{} min {:02} s", s / 60, s % 60),
        _ => format!("{} h {:02} min", s / 3600, (s % 3600) / 60),
    }
}

/// Prints [`plain_line`] every `every` until the bar is finished or dropped.
fn watch_plain(b: &ProgressBar, what: String, every: Duration) {
    let weak = b.downgrade();
    let start = Instant::now();
    let spawned = std::thread::Builder::new()
        .name("progress".into())
        .spawn(move || {
            let mut last_print = Instant::now();
            loop {
                std::thread::sleep(Duration::from_millis(200));
                let Some(bar) = weak.upgrade() else { return };
                let (done, total) = (bar.position(), bar.length().unwrap_or(0));
                if bar.is_finished() {
                    eprintln!("{}", plain_line(&what, done, total, start.elapsed()));
                    return;
                }
                if last_print.elapsed() >= every {
                    eprintln!("{}", plain_line(&what, done, total, start.elapsed()));
                    last_print = Instant::now();
                }
            }
        });
    if let Err(e) = spawned {
        tracing::warn!(error = %e, "no progress lines: cannot start their thread");
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_plain_line_says_done_of_total_the_rate_and_what_is_left() {
        let l = plain_line("episodes", 12, 30, Duration::from_secs(24));
        assert_eq!(l, "episodes: 12/30 (40 %), 0.50/s, ETA 36 s");
        assert_eq!(
            plain_line("x", 0, 10, Duration::from_secs(3)),
            "x: 0/10 (0 %), 0.00/s, ETA unknown"
        );
        assert_eq!(human_duration(200.0), "3 min 20 s");
        assert_eq!(human_duration(3900.0), "1 h 05 min");
    }
}
