//! The UKF on synthetic truth: converges within (looser) bounds of the benchmark's goals, no jump
//! across ±π, a 0.5 s dropout is bridged and a longer one marks the state invalid, spikes are gated.

use push_mocap::synth::{self, TruthConfig};
use push_mocap::tracker::{BodyTracker, FilterConfig};
use push_mocap::MocapConfig;
use push_models::{wrap_angle, Pose2};

fn robot_filter() -> FilterConfig {
    MocapConfig::default().robot_filter()
}

#[test]
fn converges_on_the_figure_eight() {
    let (acc, nees) = synth::monte_carlo(&robot_filter(), &TruthConfig::default(), 4, 1.0);
    for a in &acc {
        assert!(a.velocity_rmse_mm_s < 8.0, "velocity RMSE {} mm/s", a.velocity_rmse_mm_s);
        assert!(a.yaw_rate_rmse_rad_s < 0.04, "yaw-rate RMSE {} rad/s", a.yaw_rate_rmse_rad_s);
        assert!(a.lag_frames <= 2.0, "lag {} frames", a.lag_frames);
        assert!(a.position_rmse_mm < 0.5, "position RMSE {} mm (noise 0.5 mm per axis)", a.position_rmse_mm);
    }
    assert!(nees.mean > 3.0 && nees.mean < 10.0, "mean NEES {} (6 for a consistent filter)", nees.mean);
    // The box's filter (no non-holonomic constraint) on a box that turns on its own.
    let sliding = TruthConfig { heading_along_path: false, ..TruthConfig::default() };
    let (acc, _) = synth::monte_carlo(&MocapConfig::default().object_filter(), &sliding, 2, 1.0);
    assert!(acc.iter().all(|a| a.velocity_rmse_mm_s < 8.0 && a.yaw_rate_rmse_rad_s < 0.04), "{acc:?}");
}

#[test]
fn the_constant_velocity_model_is_worse_on_the_same_data() {
    let cv = FilterConfig { process: push_mocap::ukf::ProcessModel::ConstantVelocity, lateral_speed_sigma: None, ..FilterConfig::default() };
    let (acc_cv, _) = synth::monte_carlo(&cv, &TruthConfig::default(), 2, 1.0);
    let (acc, _) = synth::monte_carlo(&robot_filter(), &TruthConfig::default(), 2, 1.0);
    assert!(acc_cv[0].velocity_rmse_mm_s > 2.0 * acc[0].velocity_rmse_mm_s, "{} vs {}", acc_cv[0].velocity_rmse_mm_s, acc[0].velocity_rmse_mm_s);
}

#[test]
fn no_jump_across_pi() {
    // Spinning in place at 1 rad/s through ±π many times.
    let cfg = robot_filter();
    let mut t = BodyTracker::new(cfg);
    let mut worst = 0.0f64;
    for i in 0..1200 {
        let time = i as f64 / 120.0;
        let th = wrap_angle(3.0 + time);
        let e = t.step(time, Some(Pose2::new(1.0, 1.0, th))).expect("estimate");
        if time > 1.0 {
            worst = worst.max((e.x[5] - 1.0).abs()).max(wrap_angle(e.x[2] - th).abs() * 100.0);
        }
        assert!(e.x[2].abs() <= std::f64::consts::PI + 1e-12);
    }
    assert!(worst < 0.02, "yaw-rate error (or 100 × heading error) reached {worst}");
}

fn run_with_dropout(len: f64) -> (BodyTracker, Vec<(f64, Option<push_mocap::tracker::Estimate>)>) {
    let truth = TruthConfig { dropout: Some((5.0, len)), ..TruthConfig::default() };
    let frames = synth::generate(&truth, 3);
    let mut tracker = BodyTracker::new(robot_filter());
    let out = frames.iter().take(8 * 120).map(|f| (f.t, tracker.step(f.t, f.measured))).collect();
    (tracker, out)
}

#[test]
fn a_half_second_dropout_is_bridged() {
    let (tracker, out) = run_with_dropout(0.5);
    let truth = TruthConfig::default();
    for (t, e) in &out {
        let e = e.expect("estimate");
        assert!(e.valid, "invalid at {t}");
        if (5.0..5.5).contains(t) {
            let tr = synth::figure_eight(&truth, *t);
            let err = (e.x[0] - tr[0]).hypot(e.x[1] - tr[1]);
            assert!(err < 0.02, "position drift {err} m at {t}");
        }
    }
    assert_eq!(tracker.stats.inits, 1, "bridged, not restarted");
    assert_eq!(tracker.stats.outliers, 0, "the first pose after the dropout is not an outlier");
}

#[test]
fn a_longer_dropout_marks_the_state_invalid_then_restarts() {
    let (tracker, out) = run_with_dropout(0.7);
    let invalid: Vec<f64> = out.iter().filter(|(_, e)| e.is_some_and(|e| !e.valid)).map(|(t, _)| *t).collect();
    assert!(!invalid.is_empty(), "never invalid");
    assert!(invalid.iter().all(|t| (5.5..5.71).contains(t)), "invalid only after 0.5 s without a pose: {invalid:?}");
    assert_eq!(tracker.stats.inits, 2, "restarted at the first pose after the dropout");
    assert!(out.last().is_some_and(|(_, e)| e.is_some_and(|e| e.valid)));
}

#[test]
fn velocity_spikes_are_gated() {
    let truth = TruthConfig { dropout: None, ..TruthConfig::default() };
    let clean = synth::generate(&truth, 5);
    let mut baseline = BodyTracker::new(robot_filter());
    clean.iter().for_each(|f| {
        baseline.step(f.t, f.measured);
    });
    let mut frames = clean.clone();
    // Mislabelled markers: a 5 cm, 20° jump on single frames (finite-differenced, 6 m/s and 42 rad/s).
    for i in [400usize, 900, 1500] {
        if let Some(p) = frames[i].measured.as_mut() {
            *p = Pose2::new(p.x + 0.05, p.y, p.theta + 0.35);
        }
    }
    let mut tracker = BodyTracker::new(robot_filter());
    let est: Vec<_> = frames.iter().map(|f| tracker.step(f.t, f.measured)).collect();
    // Exactly the three spikes on top of the clean run's gated poses (a 1e-4 gate rejects about
    // one true pose in 10 000).
    assert_eq!(tracker.stats.outliers, baseline.stats.outliers + 3);
    let acc = synth::score(&frames, &est, 1.0, None);
    assert!(acc.velocity_rmse_mm_s < 8.0 && acc.yaw_rate_rmse_rad_s < 0.04, "{acc:?}");
}

