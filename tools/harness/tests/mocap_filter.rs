//! The UKF on synthetic truth: converges within (looser) bounds of the benchmark's goals, no jump
//! across ±π, a 0.5 s dropout is bridged and a longer one marks the state invalid, spikes are gated.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use push_harness::mocap_truth::{self as synth, TruthConfig};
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
        assert!(
            a.velocity_rmse_mm_s < 8.0,
            "velocity RMSE {} mm/s",
            a.velocity_rmse_mm_s
        );
        assert!(
            a.yaw_rate_rmse_rad_s < 0.04,
            "yaw-rate RMSE {} rad/s",
            a.yaw_rate_rmse_rad_s
        );
        assert!(a.lag_frames <= 2.0, "lag {} frames", a.lag_frames);
        assert!(
            a.position_rmse_mm < 0.5,
            "position RMSE {} mm (noise 0.5 mm per axis)",
            a.position_rmse_mm
        );
    }
    assert!(
        nees.mean > 3.0 && nees.mean < 10.0,
        "mean NEES {} (6 for a consistent filter)",
        nees.mean
    );
    // The box's filter (no non-holonomic constraint) on a box that turns on its own.
    let sliding = TruthConfig {
        heading_along_path: false,
        ..TruthConfig::default()
    };
    let (acc, _) = synth::monte_carlo(&MocapConfig::default().object_filter(), &sliding, 2, 1.0);
    assert!(
        acc.iter()
            .all(|a| a.velocity_rmse_mm_s < 8.0 && a.yaw_rate_rmse_rad_s < 0.04),
        "{acc:?}"
    );
}

#[test]
fn the_constant_velocity_model_is_worse_on_the_same_data() {
    let cv = FilterConfig {
        process: push_mocap::ukf::ProcessModel::ConstantVelocity,
        lateral_speed_sigma: None,
        ..FilterConfig::default()
    };
    let (acc_cv, _) = synth::monte_carlo(&cv, &TruthConfig::default(), 2, 1.0);
    let (acc, _) = synth::monte_carlo(&robot_filter(), &TruthConfig::default(), 2, 1.0);
    assert!(
        acc_cv[0].velocity_rmse_mm_s > 2.0 * acc[0].velocity_rmse_mm_s,
        "{} vs {}",
        acc_cv[0].velocity_rmse_mm_s,
        acc[0].velocity_rmse_mm_s
    );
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
        let e = t
            .step(time, Some(Pose2::new(1.0, 1.0, th)))
            .expect("estimate");
        if time > 1.0 {
            worst = worst
                .max((e.x[5] - 1.0).abs())
                .max(wrap_angle(e.x[2] - th).abs() * 100.0);
        }
        assert!(e.x[2].abs() <= std::f64::consts::PI + 1e-12);
    }
    assert!(
        worst < 0.02,
        "yaw-rate error (or 100 × heading error) reached {worst}"
    );
}

fn run_with_dropout(
    len: f64,
) -> (
    BodyTracker,
    Vec<(f64, Option<push_mocap::tracker::Estimate>)>,
) {
    let truth = TruthConfig {
        dropout: Some((5.0, len)),
        ..TruthConfig::default()
    };
    let frames = synth::generate(&truth, 3);
    let mut tracker = BodyTracker::new(robot_filter());
    let out = frames
        .iter()
        .take(8 * 120)
        .map(|f| (f.t, tracker.step(f.t, f.measured)))
        .collect();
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
    assert_eq!(
        tracker.stats.outliers, 0,
        "the first pose after the dropout is not an outlier"
    );
}

#[test]
fn a_longer_dropout_marks_the_state_invalid_then_restarts() {
    let (tracker, out) = run_with_dropout(0.7);
    let invalid: Vec<f64> = out
        .iter()
        .filter(|(_, e)| e.is_some_and(|e| !e.valid))
        .map(|(t, _)| *t)
        .collect();
    assert!(!invalid.is_empty(), "never invalid");
    assert!(
        invalid.iter().all(|t| (5.5..5.71).contains(t)),
        "invalid only after 0.5 s without a pose: {invalid:?}"
    );
    assert_eq!(
        tracker.stats.inits, 2,
        "restarted at the first pose after the dropout"
    );
    assert!(out.last().is_some_and(|(_, e)| e.is_some_and(|e| e.valid)));
}

#[test]
fn velocity_spikes_are_gated() {
    let truth = TruthConfig {
        dropout: None,
        ..TruthConfig::default()
    };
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
    let est: Vec<_> = frames
        .iter()
        .map(|f| tracker.step(f.t, f.measured))
        .collect();
    // Exactly the three spikes on top of the clean run's gated poses (a 1e-4 gate rejects about
    // one true pose in 10 000).
    assert_eq!(tracker.stats.outliers, baseline.stats.outliers + 3);
    let acc = synth::score(&frames, &est, 1.0, None);
    assert!(
        acc.velocity_rmse_mm_s < 8.0 && acc.yaw_rate_rmse_rad_s < 0.04,
        "{acc:?}"
    );
}

#[test]
fn the_offline_csv_filter_uses_the_service_filter() {
    let dir = std::env::temp_dir().join(format!("push-mocap-csv-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    let truth = TruthConfig {
        duration: 4.0,
        dropout: Some((2.0, 0.3)),
        ..TruthConfig::default()
    };
    let frames = synth::generate(&truth, 1);
    let mut text = String::from("t,x,y,theta,extra\n");
    for f in &frames {
        match f.measured {
            Some(p) => text.push_str(&format!("{},{},{},{},1\n", f.t, p.x, p.y, p.theta)),
            None => text.push_str(&format!("{},,,,1\n", f.t)),
        }
    }
    std::fs::write(dir.join("poses.csv"), text).expect("write");
    let args = push_mocap::FilterArgs {
        input: dir.join("poses.csv"),
        out: dir.join("states.csv"),
        config: None,
        body: "robot".into(),
    };
    let (rows, _) = push_mocap::filter_csv(&args).expect("filters");
    assert_eq!(rows, frames.len());
    let out = std::fs::read_to_string(dir.join("states.csv")).expect("read");
    let mut lines = out.lines();
    assert_eq!(lines.next(), Some("t,x,y,theta,vx,vy,omega,valid"));
    let mut tracker = BodyTracker::new(robot_filter());
    for (line, f) in lines.zip(&frames) {
        let v: Vec<f64> = line
            .split(',')
            .map(|s| s.parse().expect("number"))
            .collect();
        let e = tracker.step(f.t, f.measured).expect("estimate");
        assert!((v[4] - e.x[3]).abs() < 1e-5 && v[7] == 1.0, "{line}");
    }
    std::fs::write(dir.join("bad.csv"), "t,x,y\n0,1,2\n").expect("write");
    let bad = push_mocap::FilterArgs {
        input: dir.join("bad.csv"),
        ..args.clone()
    };
    let err = push_mocap::filter_csv(&bad).expect_err("no theta column");
    assert!(err.to_string().contains("theta"), "{err}");
    std::fs::write(dir.join("bad.csv"), "t,x,y,theta\n0,1,zwei,0\n").expect("write");
    let err = push_mocap::filter_csv(&bad).expect_err("not a number");
    assert!(err.to_string().contains("line 2"), "{err}");
    let _ = std::fs::remove_dir_all(&dir);
}
