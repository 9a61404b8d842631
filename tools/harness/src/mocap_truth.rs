//! Synthetic mocap truth and the filter's accuracy on it: a robot driving a figure-eight (heading
//! along the path, speeds 0.71–1.0 m/s), poses at 120 Hz with Gaussian noise, a dropout; velocity
//! and yaw-rate RMSE, lag and NEES consistency. Used by the tests and `pushctl bench mocap`.

use nalgebra::SVector;
use push_mocap::tracker::{BodyTracker, Estimate, FilterConfig};
use push_mocap::ukf::Planar as State;
use push_models::{wrap_angle, Pose2};
use rand::SeedableRng;
use rand_distr::{Distribution, Normal};
use rand_pcg::Pcg64;
use serde::Serialize;

/// The synthetic trajectory and its measurements.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TruthConfig {
    /// Frame rate, Hz.
    pub rate: f64,
    /// Duration, s.
    pub duration: f64,
    /// Half-width of the figure-eight along x, m.
    pub a: f64,
    /// Half-height of each loop along y, m.
    pub b: f64,
    /// Peak speed, m/s (at the crossing).
    pub peak_speed: f64,
    /// Position noise σ, m.
    pub position_sigma: f64,
    /// Yaw noise σ, rad.
    pub yaw_sigma: f64,
    /// Dropout (start, length) in seconds; no pose in between.
    pub dropout: Option<(f64, f64)>,
    /// Whether the heading follows the path (a robot) or turns on its own (a sliding box).
    pub heading_along_path: bool,
}

impl Default for TruthConfig {
    /// The benchmark: figure-eight up to 1 m/s, 120 Hz, σ 0.5 mm and 0.2°, a 0.3 s dropout.
    fn default() -> Self {
        TruthConfig {
            rate: 120.0,
            duration: 30.0,
            a: 2.0,
            b: 1.0,
            peak_speed: 1.0,
            position_sigma: 0.0005,
            yaw_sigma: 0.2f64.to_radians(),
            dropout: Some((12.0, 0.3)),
            heading_along_path: true,
        }
    }
}

/// One frame of truth and what the mocap reported.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TruthFrame {
    /// Time, s.
    pub t: f64,
    /// True state [x, y, θ, vx, vy, ω].
    pub truth: State,
    /// Measured pose (`None` in the dropout).
    pub measured: Option<Pose2>,
}

/// The figure-eight x = a sin(wt), y = b sin(2wt) at time `t`, with w set by the peak speed
/// (speed at the crossing is w·√(a² + 4b²)).
pub fn figure_eight(c: &TruthConfig, t: f64) -> State {
    let w = c.peak_speed / (c.a * c.a + 4.0 * c.b * c.b).sqrt();
    let (s1, c1) = (w * t).sin_cos();
    let (s2, c2) = (2.0 * w * t).sin_cos();
    let (x, y) = (c.a * s1, c.b * s2);
    let (vx, vy) = (c.a * w * c1, 2.0 * c.b * w * c2);
    let (ax, ay) = (-c.a * w * w * s1, -4.0 * c.b * w * w * s2);
    let (theta, omega) = if c.heading_along_path {
        (vy.atan2(vx), (vx * ay - vy * ax) / (vx * vx + vy * vy))
    } else {
        // A box turning back and forth by ±0.6 rad while it slides along the path.
        (0.6 * (0.7 * t).sin(), 0.42 * (0.7 * t).cos())
    };
    State::from_column_slice(&[x, y, wrap_angle(theta), vx, vy, omega])
}

/// The truth and noisy poses, seeded.
pub fn generate(c: &TruthConfig, seed: u64) -> Vec<TruthFrame> {
    let mut rng = Pcg64::seed_from_u64(seed);
    let pos = Normal::new(0.0, c.position_sigma).ok();
    let yaw = Normal::new(0.0, c.yaw_sigma).ok();
    let n = (c.duration * c.rate).round() as usize;
    (0..n)
        .map(|i| {
            let t = i as f64 / c.rate;
            let truth = figure_eight(c, t);
            let mut draw = |d: Option<Normal<f64>>| d.map_or(0.0, |d| d.sample(&mut rng));
            let (nx, ny, nt) = (draw(pos), draw(pos), draw(yaw));
            let out = c.dropout.is_some_and(|(s, l)| t >= s && t < s + l);
            let measured =
                (!out).then(|| Pose2::new(truth[0] + nx, truth[1] + ny, wrap_angle(truth[2] + nt)));
            TruthFrame { t, truth, measured }
        })
        .collect()
}

/// The filter's estimate at every frame (`None` before the first pose).
pub fn run_filter(cfg: &FilterConfig, frames: &[TruthFrame]) -> Vec<Option<Estimate>> {
    let mut tracker = BodyTracker::new(*cfg);
    frames
        .iter()
        .map(|f| tracker.step(f.t, f.measured))
        .collect()
}

/// Accuracy of one run.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Accuracy {
    /// RMSE of the velocity vector, mm/s.
    pub velocity_rmse_mm_s: f64,
    /// RMSE of the yaw rate, rad/s.
    pub yaw_rate_rmse_rad_s: f64,
    /// RMSE of the position, mm.
    pub position_rmse_mm: f64,
    /// Delay of the velocity estimate behind the truth, frames (the shift that minimises the
    /// velocity RMSE, refined by a parabola through its neighbours).
    pub lag_frames: f64,
    /// Mean NEES (6 dof: 6 for a consistent filter).
    pub mean_nees: f64,
    /// Largest velocity error in the dropout, mm/s.
    pub dropout_max_velocity_error_mm_s: f64,
    /// Frames scored.
    pub frames: usize,
}

/// NEES eᵀP⁻¹e of an estimate against the truth, θ error wrapped.
pub fn nees(e: &Estimate, truth: &State) -> Option<f64> {
    let mut d: SVector<f64, 6> = e.x - truth;
    d[2] = wrap_angle(d[2]);
    let pi = e.p.try_inverse()?;
    Some((d.transpose() * pi * d)[(0, 0)])
}

/// Scores estimates against the truth, skipping the first `warmup` seconds (convergence).
pub fn score(
    frames: &[TruthFrame],
    est: &[Option<Estimate>],
    warmup: f64,
    dropout: Option<(f64, f64)>,
) -> Accuracy {
    let idx: Vec<usize> = (0..frames.len())
        .filter(|&i| frames[i].t >= warmup && est[i].is_some())
        .collect();
    let vel_err = |i: usize, shift: usize| -> Option<f64> {
        let e = est[i]?;
        let tr = frames.get(i.checked_sub(shift)?)?.truth;
        Some((e.x[3] - tr[3]).powi(2) + (e.x[4] - tr[4]).powi(2))
    };
    let rmse = |f: &dyn Fn(usize) -> Option<f64>| -> f64 {
        let v: Vec<f64> = idx.iter().filter_map(|&i| f(i)).collect();
        (v.iter().sum::<f64>() / v.len().max(1) as f64).sqrt()
    };
    let velocity = rmse(&|i| vel_err(i, 0));
    let yaw_rate = rmse(&|i| est[i].map(|e| (e.x[5] - frames[i].truth[5]).powi(2)));
    let position = rmse(&|i| {
        est[i]
            .map(|e| (e.x[0] - frames[i].truth[0]).powi(2) + (e.x[1] - frames[i].truth[1]).powi(2))
    });
    let by_shift: Vec<f64> = (0..=12).map(|k| rmse(&|i| vel_err(i, k))).collect();
    let best = by_shift
        .iter()
        .enumerate()
        .min_by(|a, b| a.1.total_cmp(b.1))
        .map_or(0, |(k, _)| k);
    let lag = if best > 0 && best + 1 < by_shift.len() {
        let (l, m, r) = (by_shift[best - 1], by_shift[best], by_shift[best + 1]);
        let den = l - 2.0 * m + r;
        best as f64
            + if den.abs() > 1e-15 {
                0.5 * (l - r) / den
            } else {
                0.0
            }
    } else {
        best as f64
    };
    let ne: Vec<f64> = idx
        .iter()
        .filter_map(|&i| nees(&est[i]?, &frames[i].truth))
        .collect();
    let in_dropout = |t: f64| dropout.is_some_and(|(s, l)| t >= s && t < s + l + 0.05);
    let dmax = idx
        .iter()
        .filter(|&&i| in_dropout(frames[i].t))
        .filter_map(|&i| vel_err(i, 0))
        .fold(0.0f64, |a, b| a.max(b.sqrt()));
    Accuracy {
        velocity_rmse_mm_s: velocity * 1e3,
        yaw_rate_rmse_rad_s: yaw_rate,
        position_rmse_mm: position * 1e3,
        lag_frames: lag,
        mean_nees: ne.iter().sum::<f64>() / ne.len().max(1) as f64,
        dropout_max_velocity_error_mm_s: dmax * 1e3,
        frames: idx.len(),
    }
}

/// χ² quantile by the Wilson–Hilferty approximation (good to ~1% from 6 dof on, better above).
pub fn chi2_quantile(dof: f64, z: f64) -> f64 {
    let h = 2.0 / (9.0 * dof);
    dof * (1.0 - h + z * h.sqrt()).powi(3)
}

/// NEES consistency over Monte-Carlo runs (Bar-Shalom): the per-frame NEES averaged over `runs`
/// runs is χ²(6·runs)/runs for a consistent filter; the share of frames inside its two-sided 95%
/// interval should be about 0.95.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct NeesConsistency {
    /// Monte-Carlo runs.
    pub runs: usize,
    /// Time-averaged mean NEES (6 when consistent).
    pub mean: f64,
    /// Lower bound of the 95% interval of the run-averaged NEES.
    pub lower: f64,
    /// Upper bound.
    pub upper: f64,
    /// Share of frames whose run-averaged NEES lies inside the interval.
    pub inside: f64,
}

/// Runs the filter on `runs` seeds and checks NEES consistency; also returns each run's accuracy.
pub fn monte_carlo(
    cfg: &FilterConfig,
    truth: &TruthConfig,
    runs: usize,
    warmup: f64,
) -> (Vec<Accuracy>, NeesConsistency) {
    let mut sums: Vec<f64> = Vec::new();
    let mut counts: Vec<usize> = Vec::new();
    let mut acc = Vec::with_capacity(runs);
    for seed in 0..runs as u64 {
        let frames = generate(truth, seed);
        let est = run_filter(cfg, &frames);
        acc.push(score(&frames, &est, warmup, truth.dropout));
        sums.resize(frames.len(), 0.0);
        counts.resize(frames.len(), 0);
        for (i, (f, e)) in frames.iter().zip(&est).enumerate() {
            if f.t < warmup {
                continue;
            }
            if let Some(v) = e.as_ref().and_then(|e| nees(e, &f.truth)) {
                sums[i] += v;
                counts[i] += 1;
            }
        }
    }
    let dof = 6.0 * runs as f64;
    let (lower, upper) = (
        chi2_quantile(dof, -1.959964) / runs as f64,
        chi2_quantile(dof, 1.959964) / runs as f64,
    );
    let avg: Vec<f64> = sums
        .iter()
        .zip(&counts)
        .filter(|(_, &c)| c == runs)
        .map(|(s, _)| s / runs as f64)
        .collect();
    let inside =
        avg.iter().filter(|&&v| v >= lower && v <= upper).count() as f64 / avg.len().max(1) as f64;
    let mean = avg.iter().sum::<f64>() / avg.len().max(1) as f64;
    (
        acc,
        NeesConsistency {
            runs,
            mean,
            lower,
            upper,
            inside,
        },
    )
}
