//! One rigid body's filter over time: initialisation on the first pose, predict-only through
//! dropouts, a staleness limit after which the state is invalid (and the next pose starts afresh),
//! the innovation gate against outliers (the thesis removed velocity spikes of up to 20 rad/s from
//! its estimator's output, Sec 3.3.2), and re-initialisation when the gate keeps rejecting (the
//! body really moved, e.g. it was carried back to the start).

use crate::ukf::{self, Cov, MerweWeights, Planar, ProcessModel, State, Ukf, UkfError};
use nalgebra::{SMatrix, SVector};
use push_models::Pose2;
use serde::{Deserialize, Serialize};

/// Settings of one body's filter (the same for the service, `pushctl mocap filter` and the bench).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FilterConfig {
    /// Process model.
    pub process: ProcessModel,
    /// Merwe α.
    pub alpha: f64,
    /// Merwe β (2 is optimal for Gaussians).
    pub beta: f64,
    /// Merwe κ.
    pub kappa: f64,
    /// Process noise: linear acceleration σ, m/s², per step (discrete white-noise acceleration).
    pub accel_sigma: f64,
    /// Process noise: angular acceleration σ, rad/s².
    pub yaw_accel_sigma: f64,
    /// Process noise of the constant-acceleration model: jerk σ, m/s³.
    pub jerk_sigma: f64,
    /// Process noise of the constant-acceleration model: angular jerk σ, rad/s³.
    pub yaw_jerk_sigma: f64,
    /// Measurement noise of x and y, m.
    pub position_sigma: f64,
    /// Measurement noise of θ, rad.
    pub yaw_sigma: f64,
    /// σ of the body-frame lateral speed, m/s, for a non-holonomic body (the robot); `None` for a
    /// body that can slide sideways (the box).
    pub lateral_speed_sigma: Option<f64>,
    /// Gate on the pose innovation's NIS (χ², 3 dof; 21.1 ≈ probability 1e-4 of a true pose).
    pub gate_chi2: f64,
    /// Consecutive gated poses after which the filter starts again at the measurement.
    pub reinit_after: u32,
    /// Seconds without an accepted pose after which the state is invalid.
    pub stale_after: f64,
    /// Initial velocity σ, m/s.
    pub init_speed_sigma: f64,
    /// Initial yaw-rate σ, rad/s.
    pub init_yaw_rate_sigma: f64,
}

impl Default for FilterConfig {
    fn default() -> Self {
        FilterConfig {
            process: ProcessModel::ConstantAcceleration,
            alpha: 1.0,
            beta: 2.0,
            kappa: 0.0,
            // Tuned on the figure-eight of `synth` (10 seeds): CV/CT best at 0.7 / 2, CA at 1.5 / 3.
            accel_sigma: 0.7,
            yaw_accel_sigma: 2.0,
            jerk_sigma: 1.5,
            yaw_jerk_sigma: 3.0,
            position_sigma: 0.0005,
            yaw_sigma: 0.2f64.to_radians(),
            lateral_speed_sigma: None,
            gate_chi2: 21.1,
            reinit_after: 12,
            stale_after: 0.5,
            init_speed_sigma: 1.0,
            init_yaw_rate_sigma: 1.0,
        }
    }
}

impl FilterConfig {
    /// The robot's default: the box's filter plus the non-holonomic constraint.
    pub fn robot() -> Self {
        FilterConfig {
            lateral_speed_sigma: Some(0.01),
            ..FilterConfig::default()
        }
    }

    /// Checks the numbers.
    pub fn validate(&self) -> Result<(), String> {
        let pos = [
            ("accel_sigma", self.accel_sigma),
            ("yaw_accel_sigma", self.yaw_accel_sigma),
            ("jerk_sigma", self.jerk_sigma),
            ("yaw_jerk_sigma", self.yaw_jerk_sigma),
            ("position_sigma", self.position_sigma),
            ("yaw_sigma", self.yaw_sigma),
            ("gate_chi2", self.gate_chi2),
            ("stale_after", self.stale_after),
            ("init_speed_sigma", self.init_speed_sigma),
            ("init_yaw_rate_sigma", self.init_yaw_rate_sigma),
            ("alpha", self.alpha),
        ];
        for (name, v) in pos {
            if !(v.is_finite() && v > 0.0) {
                return Err(format!("filter.{name} must be a positive number, got {v}"));
            }
        }
        if let Some(s) = self.lateral_speed_sigma {
            if !(s.is_finite() && s > 0.0) {
                return Err(format!(
                    "filter.lateral_speed_sigma must be positive, got {s}"
                ));
            }
        }
        if !(self.beta.is_finite() && self.kappa.is_finite())
            || ukf::N as f64 + self.weights().lambda <= 0.0
        {
            return Err("filter.alpha/kappa give n + λ ≤ 0 (no valid sigma points)".into());
        }
        Ok(())
    }

    fn weights(&self) -> MerweWeights {
        ukf::merwe_weights(self.alpha, self.beta, self.kappa)
    }
}

/// A body's filtered planar state.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Estimate {
    /// [x, y, θ, vx, vy, ω], world frame.
    pub x: Planar,
    /// Its covariance.
    pub p: SMatrix<f64, 6, 6>,
    /// False once no pose was accepted for longer than the staleness limit.
    pub valid: bool,
    /// Seconds since the last accepted pose.
    pub age: f64,
}

impl Estimate {
    /// The pose part.
    pub fn pose(&self) -> Pose2 {
        Pose2::new(self.x[0], self.x[1], self.x[2])
    }

    /// Forward speed along the heading, m/s.
    pub fn forward_speed(&self) -> f64 {
        let (s, c) = self.x[2].sin_cos();
        c * self.x[3] + s * self.x[4]
    }

    /// Jacobian of [x, y, θ, v, ω] (v = forward speed) by the planar state: J P Jᵀ is the robot
    /// message's covariance (first-order transform).
    pub fn unicycle_jacobian(&self) -> SMatrix<f64, 5, 6> {
        let (s, c) = self.x[2].sin_cos();
        let mut j = SMatrix::<f64, 5, 6>::zeros();
        j[(0, 0)] = 1.0;
        j[(1, 1)] = 1.0;
        j[(2, 2)] = 1.0;
        j[(3, 2)] = -s * self.x[3] + c * self.x[4];
        j[(3, 3)] = c;
        j[(3, 4)] = s;
        j[(4, 5)] = 1.0;
        j
    }
}

/// Counters of one body.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct TrackerStats {
    /// Poses applied.
    pub accepted: u64,
    /// Poses rejected by the gate.
    pub outliers: u64,
    /// Frames with no (valid) pose.
    pub missing: u64,
    /// Times the filter started (again).
    pub inits: u64,
    /// Poses older than the filter's time, dropped.
    pub out_of_order: u64,
    /// Numerical failures (the filter restarted).
    pub failures: u64,
}

/// One rigid body's filter over time.
#[derive(Debug, Clone)]
pub struct BodyTracker {
    cfg: FilterConfig,
    ukf: Option<Ukf>,
    time: f64,
    last_accept: f64,
    rejected_in_row: u32,
    /// Counters.
    pub stats: TrackerStats,
}

impl BodyTracker {
    /// A tracker with no state yet.
    pub fn new(cfg: FilterConfig) -> Self {
        BodyTracker {
            cfg,
            ukf: None,
            time: f64::NEG_INFINITY,
            last_accept: f64::NEG_INFINITY,
            rejected_in_row: 0,
            stats: TrackerStats::default(),
        }
    }

    /// Its settings.
    pub fn config(&self) -> &FilterConfig {
        &self.cfg
    }

    fn start(&mut self, t: f64, z: &Pose2) {
        let c = &self.cfg;
        let x = State::from_column_slice(&[z.x, z.y, z.theta, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]);
        let p = Cov::from_diagonal(&SVector::<f64, { ukf::N }>::from_column_slice(&[
            c.position_sigma.powi(2),
            c.position_sigma.powi(2),
            c.yaw_sigma.powi(2),
            c.init_speed_sigma.powi(2),
            c.init_speed_sigma.powi(2),
            c.init_yaw_rate_sigma.powi(2),
            1.0,
            1.0,
            4.0,
        ]));
        self.ukf = Some(Ukf::new(x, p, c.weights(), c.process));
        self.time = t;
        self.last_accept = t;
        self.rejected_in_row = 0;
        self.stats.inits += 1;
        self.stats.accepted += 1;
    }

    fn correct(ukf: &mut Ukf, c: &FilterConfig, z: &Pose2) -> Result<ukf::UpdateOutcome, UkfError> {
        let (ps, ys) = (c.position_sigma.powi(2), c.yaw_sigma.powi(2));
        match c.lateral_speed_sigma {
            None => {
                let r = SMatrix::<f64, 3, 3>::from_diagonal(&SVector::<f64, 3>::new(ps, ps, ys));
                ukf.update(
                    &SVector::<f64, 3>::new(z.x, z.y, z.theta),
                    &r,
                    ukf::measure_pose,
                    c.gate_chi2,
                )
            }
            Some(lat) => {
                let r = SMatrix::<f64, 4, 4>::from_diagonal(&SVector::<f64, 4>::new(
                    ps,
                    ps,
                    ys,
                    lat * lat,
                ));
                ukf.update(
                    &SVector::<f64, 4>::new(z.x, z.y, z.theta, 0.0),
                    &r,
                    ukf::measure_pose_nonholonomic,
                    c.gate_chi2,
                )
            }
        }
    }

    /// Advances the filter to time `t` (seconds, any epoch, increasing) and applies the pose `z`
    /// if the body was seen. Returns the estimate, or `None` while the body has never been seen.
    pub fn step(&mut self, t: f64, z: Option<Pose2>) -> Option<Estimate> {
        // A pose off the physical envelope (non-finite, or farther than a kilometre: a camera
        // glitch, a corrupt frame) is no measurement: such a value squared in the filter's
        // covariance would overflow to infinity.
        let z = z.filter(|p| {
            push_models::envelope::Envelope::default()
                .check_pose(["x", "y", "theta"], p.x, p.y, p.theta)
                .is_ok()
        });
        if !t.is_finite() {
            self.stats.out_of_order += 1;
            return self.estimate();
        }
        if self.ukf.is_some() && t < self.time {
            self.stats.out_of_order += 1;
            return self.estimate();
        }
        // Stale when the previous frame was already past the limit: a dropout of exactly
        // `stale_after` is bridged by the pose that ends it.
        let stale =
            self.ukf.is_some() && self.time - self.last_accept > self.cfg.stale_after + 1e-9;
        match (z, self.ukf.is_some() && !stale) {
            (Some(z), false) => self.start(t, &z),
            (None, false) => {
                self.stats.missing += 1;
                if self.ukf.is_some() {
                    self.time = t;
                }
            }
            (z, true) => {
                let dt = t - self.time;
                let q = match self.cfg.process {
                    ProcessModel::ConstantAcceleration => ukf::discrete_white_noise_jerk(
                        dt,
                        self.cfg.jerk_sigma,
                        self.cfg.yaw_jerk_sigma,
                    ),
                    _ => ukf::discrete_white_noise_acceleration(
                        dt,
                        self.cfg.accel_sigma,
                        self.cfg.yaw_accel_sigma,
                    ),
                };
                let cfg = self.cfg;
                let result =
                    self.ukf
                        .as_mut()
                        .map(|u| -> Result<Option<ukf::UpdateOutcome>, UkfError> {
                            u.predict(dt, &q)?;
                            z.map(|z| Self::correct(u, &cfg, &z)).transpose()
                        });
                self.time = t;
                match result {
                    Some(Ok(Some(o))) if o.accepted => {
                        self.stats.accepted += 1;
                        self.last_accept = t;
                        self.rejected_in_row = 0;
                    }
                    Some(Ok(Some(_))) => {
                        self.stats.outliers += 1;
                        self.rejected_in_row += 1;
                        if self.rejected_in_row >= self.cfg.reinit_after {
                            if let Some(z) = z {
                                self.start(t, &z);
                            }
                        }
                    }
                    Some(Ok(None)) | None => self.stats.missing += 1,
                    Some(Err(e)) => {
                        push_node::warn_every_second!(error = %e, "filter failed; starting again");
                        self.stats.failures += 1;
                        self.ukf = None;
                        if let Some(z) = z {
                            self.start(t, &z);
                        }
                    }
                }
            }
        }
        self.estimate()
    }

    /// The current estimate (without advancing time).
    pub fn estimate(&self) -> Option<Estimate> {
        let u = self.ukf.as_ref()?;
        let age = (self.time - self.last_accept).max(0.0);
        Some(Estimate {
            x: u.planar(),
            p: u.planar_covariance(),
            valid: age <= self.cfg.stale_after + 1e-9,
            age,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn first_pose_starts_the_filter_and_missing_frames_age_it() {
        let mut t = BodyTracker::new(FilterConfig::default());
        assert!(t.step(0.0, None).is_none());
        let e = t
            .step(0.01, Some(Pose2::new(1.0, 2.0, 0.5)))
            .expect("started");
        assert!(e.valid && e.age == 0.0);
        let e = t.step(0.41, None).expect("estimate");
        assert!(e.valid && (e.age - 0.4).abs() < 1e-9);
        let e = t.step(0.61, None).expect("estimate");
        assert!(!e.valid);
        // The next pose starts afresh.
        let e = t
            .step(0.62, Some(Pose2::new(3.0, 2.0, 0.5)))
            .expect("restarted");
        assert!(e.valid && (e.x[0] - 3.0).abs() < 1e-12);
        assert_eq!(t.stats.inits, 2);
    }

    #[test]
    fn a_jump_is_gated_then_accepted_when_it_persists() {
        let cfg = FilterConfig::default();
        let mut t = BodyTracker::new(cfg);
        for i in 0..120 {
            t.step(i as f64 / 120.0, Some(Pose2::new(0.0, 0.0, 0.0)));
        }
        let e = t
            .step(1.0, Some(Pose2::new(0.5, 0.0, 0.0)))
            .expect("estimate");
        assert!(e.x[0].abs() < 1e-3, "a 0.5 m jump is an outlier");
        assert_eq!(t.stats.outliers, 1);
        for i in 1..cfg.reinit_after {
            t.step(1.0 + i as f64 / 120.0, Some(Pose2::new(0.5, 0.0, 0.0)));
        }
        let e = t.estimate().expect("estimate");
        assert!(
            (e.x[0] - 0.5).abs() < 1e-9,
            "the filter restarts at the persistent pose: {}",
            e.x[0]
        );
    }

    fn any_coordinate() -> impl proptest::strategy::Strategy<Value = f64> {
        use proptest::prelude::*;
        prop_oneof![
            12 => -3.0..3.0f64,
            1 => proptest::num::f64::ANY,
            1 => Just(f64::NAN),
            1 => Just(1e300),
        ]
    }

    proptest::proptest! {
        #![proptest_config(proptest::prelude::ProptestConfig {
            rng_seed: proptest::test_runner::RngSeed::Fixed(20261225),
            ..proptest::prelude::ProptestConfig::with_cases(128)
        })]
        /// Whatever poses arrive (jumps, absurd or non-finite values, dropouts, repeated or
        /// backwards times), every estimate the tracker gives is finite, its covariance too.
        #[test]
        fn estimates_stay_finite_whatever_the_camera_sends(
            frames in proptest::collection::vec(
                (-0.01..0.05f64, proptest::option::weighted(0.8, (any_coordinate(), any_coordinate(), any_coordinate()))),
                1..80,
            ),
        ) {
            for cfg in [FilterConfig::default(), FilterConfig::robot()] {
                let mut tracker = BodyTracker::new(cfg);
                let mut t = 0.0;
                for (dt, pose) in &frames {
                    t += dt;
                    let z = pose.map(|(x, y, th)| Pose2::new(x, y, th));
                    if let Some(e) = tracker.step(t, z) {
                        proptest::prop_assert!(e.x.iter().all(|v| v.is_finite()), "{:?}", e.x);
                        proptest::prop_assert!(e.p.iter().all(|v| v.is_finite()));
                        proptest::prop_assert!(e.age.is_finite());
                    }
                }
            }
        }
    }
}
