//! Unscented Kalman filter for one rigid body on the floor: planar state [x, y, θ, vx, vy, ω]
//! (world-frame velocity) plus the accelerations [ax, ay, α] for the constant-acceleration model,
//! measurement [x, y, θ] from the mocap, optionally with the robot's non-holonomic constraint as a
//! pseudo-measurement (body-frame lateral velocity = 0).
//!
//! Van der Merwe's scaled sigma points (α, β, κ), angle residuals wrapped to (−π, π] and angle means
//! taken on the circle (atan2 of the weighted sines and cosines), so nothing jumps across ±π.
//! Process models: constant velocity and the coordinated turn (velocity vector turning with the yaw
//! rate: how a robot, and a box pushed by one, moves), both with the discrete white-noise
//! acceleration Q; constant acceleration with the discrete white-noise jerk Q (Bar-Shalom's
//! Wiener-process acceleration). The models without accelerations keep those three states pinned
//! at zero with a fixed, uncoupled variance, so one filter type serves all three. Written by hand on nalgebra: the Rust UKF crates are unmaintained or do not
//! handle angles in the state.

use nalgebra::{SMatrix, SVector};
use push_models::wrap_angle;
use serde::{Deserialize, Serialize};
use thiserror::Error;

/// State dimension: [x, y, θ, vx, vy, ω, ax, ay, α].
pub const N: usize = 9;
/// The planar part [x, y, θ, vx, vy, ω] the service publishes.
pub const PLANAR: usize = 6;
/// Number of sigma points, 2n + 1.
pub const SIGMA: usize = 2 * N + 1;
/// Index of θ in the state and in the measurement.
pub const THETA: usize = 2;

/// [x, y, θ, vx, vy, ω, ax, ay, α]
pub type State = SVector<f64, N>;
/// Its covariance.
pub type Cov = SMatrix<f64, N, N>;
/// [x, y, θ, vx, vy, ω]
pub type Planar = SVector<f64, PLANAR>;

/// Why a filter step failed (the caller re-initialises the filter).
#[derive(Debug, Error, Clone, PartialEq)]
pub enum UkfError {
    /// The covariance lost positive definiteness even after regularisation.
    #[error("covariance is not positive definite")]
    NotPositiveDefinite,
    /// The innovation covariance cannot be inverted.
    #[error("innovation covariance is singular")]
    Singular,
    /// A time step that is negative or not finite.
    #[error("bad time step {0}")]
    TimeStep(f64),
}

/// How the body moves between frames.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ProcessModel {
    /// Constant world-frame velocity and yaw rate.
    ConstantVelocity,
    /// Constant speed and yaw rate: the velocity vector turns with ω (CTRV in Cartesian form).
    CoordinatedTurn,
    /// Constant world-frame acceleration and angular acceleration.
    ConstantAcceleration,
}

/// Weights of van der Merwe's scaled sigma points.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MerweWeights {
    /// λ = α²(n + κ) − n
    pub lambda: f64,
    /// Mean weights.
    pub wm: [f64; SIGMA],
    /// Covariance weights.
    pub wc: [f64; SIGMA],
}

/// Van der Merwe's weights for an `N`-dimensional state: W₀ᵐ = λ/(n+λ), W₀ᶜ = W₀ᵐ + 1 − α² + β,
/// Wᵢ = 1/(2(n+λ)).
pub fn merwe_weights(alpha: f64, beta: f64, kappa: f64) -> MerweWeights {
    let n = N as f64;
    let lambda = alpha * alpha * (n + kappa) - n;
    let w = 1.0 / (2.0 * (n + lambda));
    let mut wm = [w; SIGMA];
    let mut wc = [w; SIGMA];
    wm[0] = lambda / (n + lambda);
    wc[0] = wm[0] + 1.0 - alpha * alpha + beta;
    MerweWeights { lambda, wm, wc }
}

/// The sigma points χ₀ = x, χᵢ = x ± column i of √((n+λ)P) (Cholesky), θ wrapped.
pub fn merwe_sigma_points(x: &State, p: &Cov, lambda: f64) -> Result<[State; SIGMA], UkfError> {
    let scaled = *p * (N as f64 + lambda);
    let l = scaled
        .cholesky()
        .or_else(|| (scaled + Cov::identity() * 1e-12).cholesky())
        .ok_or(UkfError::NotPositiveDefinite)?
        .l();
    let mut pts = [*x; SIGMA];
    for i in 0..N {
        let col = l.column(i).into_owned();
        pts[1 + i] = x + col;
        pts[1 + N + i] = x - col;
        pts[1 + i][THETA] = wrap_angle(pts[1 + i][THETA]);
        pts[1 + N + i][THETA] = wrap_angle(pts[1 + N + i][THETA]);
    }
    Ok(pts)
}

/// Weighted mean of vectors whose component `angle` (if any) is an angle, taken on the circle.
pub fn weighted_mean<const D: usize>(
    pts: &[SVector<f64, D>; SIGMA],
    wm: &[f64; SIGMA],
    angle: Option<usize>,
) -> SVector<f64, D> {
    let mut m = SVector::<f64, D>::zeros();
    for (p, w) in pts.iter().zip(wm) {
        m += p * *w;
    }
    if let Some(a) = angle {
        let (s, c) = pts.iter().zip(wm).fold((0.0, 0.0), |(s, c), (p, w)| {
            (s + w * p[a].sin(), c + w * p[a].cos())
        });
        m[a] = s.atan2(c);
    }
    m
}

/// `a − b` with the angle component wrapped.
pub fn residual<const D: usize>(
    a: &SVector<f64, D>,
    b: &SVector<f64, D>,
    angle: Option<usize>,
) -> SVector<f64, D> {
    let mut r = a - b;
    if let Some(i) = angle {
        r[i] = wrap_angle(r[i]);
    }
    r
}

/// Constant-velocity step: x ← x + v·dt, θ ← θ + ω·dt.
pub fn constant_velocity_step(s: &State, dt: f64) -> State {
    let mut n = *s;
    n[0] += s[3] * dt;
    n[1] += s[4] * dt;
    n[THETA] = wrap_angle(s[THETA] + s[5] * dt);
    n
}

/// Coordinated-turn step: the velocity turns by ω·dt and the position follows the arc,
/// p ← p + [sin(ωdt), −(1−cos(ωdt)); 1−cos(ωdt), sin(ωdt)] v / ω (the straight line as ω → 0).
pub fn coordinated_turn_step(s: &State, dt: f64) -> State {
    let (vx, vy, w) = (s[3], s[4], s[5]);
    let a = w * dt;
    // sin(a)/ω and (1 − cos a)/ω, by series near ω = 0.
    let (sw, cw) = if a.abs() < 1e-6 {
        (dt * (1.0 - a * a / 6.0), dt * a / 2.0)
    } else {
        (a.sin() / w, (1.0 - a.cos()) / w)
    };
    let (sa, ca) = a.sin_cos();
    let mut n = *s;
    n[0] += sw * vx - cw * vy;
    n[1] += cw * vx + sw * vy;
    n[THETA] = wrap_angle(s[THETA] + a);
    n[3] = ca * vx - sa * vy;
    n[4] = sa * vx + ca * vy;
    n
}

/// Constant-acceleration step: p ← p + v dt + a dt²/2, v ← v + a dt (and the same for θ, ω, α).
pub fn constant_acceleration_step(s: &State, dt: f64) -> State {
    let mut n = *s;
    for i in 0..3 {
        n[i] += s[i + 3] * dt + 0.5 * s[i + 6] * dt * dt;
        n[i + 3] += s[i + 6] * dt;
    }
    n[THETA] = wrap_angle(n[THETA]);
    n
}

/// Per axis (x, y with `sigma_lin`, θ with `sigma_ang`) the block σ² g gᵀ over the axis's
/// states (position, velocity, acceleration, as many as `g` has): the discrete white-noise Q.
fn discrete_white_noise(g: &[f64], sigma_lin: f64, sigma_ang: f64) -> Cov {
    let mut q = Cov::zeros();
    for (i, s) in [(0, sigma_lin), (1, sigma_lin), (2, sigma_ang)] {
        for (a, ga) in g.iter().enumerate() {
            for (b, gb) in g.iter().enumerate() {
                q[(i + 3 * a, i + 3 * b)] = s * s * ga * gb;
            }
        }
    }
    q
}

/// Discrete white-noise acceleration Q: per axis (position, velocity) pair
/// σ² [[dt⁴/4, dt³/2], [dt³/2, dt²]], with σ_a for x and y and σ_α for θ.
pub fn discrete_white_noise_acceleration(dt: f64, sigma_a: f64, sigma_alpha: f64) -> Cov {
    discrete_white_noise(&[dt * dt / 2.0, dt], sigma_a, sigma_alpha)
}

/// Discrete white-noise jerk Q (constant-acceleration model): per axis (position, velocity,
/// acceleration) σ² g gᵀ with g = [dt³/6, dt²/2, dt], σ_j for x and y and σ_ζ for θ.
pub fn discrete_white_noise_jerk(dt: f64, sigma_j: f64, sigma_zeta: f64) -> Cov {
    discrete_white_noise(&[dt.powi(3) / 6.0, dt * dt / 2.0, dt], sigma_j, sigma_zeta)
}

/// Variance the pinned acceleration states keep in the models without accelerations.
const PINNED_VARIANCE: f64 = 1.0;

/// Sets the acceleration states to zero with a fixed variance, uncoupled from the rest.
fn pin_accelerations(x: &mut State, p: &mut Cov) {
    for i in PLANAR..N {
        x[i] = 0.0;
        for j in 0..N {
            p[(i, j)] = 0.0;
            p[(j, i)] = 0.0;
        }
        p[(i, i)] = PINNED_VARIANCE;
    }
}

/// Result of a measurement update.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct UpdateOutcome {
    /// Normalised innovation squared of the pose part [x, y, θ].
    pub nis: f64,
    /// Whether the measurement passed the gate and was applied.
    pub accepted: bool,
}

/// The filter: mean, covariance and the sigma-point weights.
#[derive(Debug, Clone)]
pub struct Ukf {
    /// State mean.
    pub x: State,
    /// State covariance.
    pub p: Cov,
    weights: MerweWeights,
    process: ProcessModel,
}

impl Ukf {
    /// A filter at `x` with covariance `p`.
    pub fn new(mut x: State, mut p: Cov, weights: MerweWeights, process: ProcessModel) -> Self {
        if process != ProcessModel::ConstantAcceleration {
            pin_accelerations(&mut x, &mut p);
        }
        Ukf {
            x,
            p,
            weights,
            process,
        }
    }

    /// The planar part of the mean.
    pub fn planar(&self) -> Planar {
        self.x.fixed_rows::<PLANAR>(0).into_owned()
    }

    /// The planar part of the covariance.
    pub fn planar_covariance(&self) -> SMatrix<f64, PLANAR, PLANAR> {
        self.p.fixed_view::<PLANAR, PLANAR>(0, 0).into_owned()
    }

    /// The process model's step.
    pub fn step(&self, s: &State, dt: f64) -> State {
        match self.process {
            ProcessModel::ConstantVelocity => constant_velocity_step(s, dt),
            ProcessModel::CoordinatedTurn => coordinated_turn_step(s, dt),
            ProcessModel::ConstantAcceleration => constant_acceleration_step(s, dt),
        }
    }

    /// Predict by `dt` seconds with process noise `q`.
    pub fn predict(&mut self, dt: f64, q: &Cov) -> Result<(), UkfError> {
        if !(dt.is_finite() && dt >= 0.0) {
            return Err(UkfError::TimeStep(dt));
        }
        if dt == 0.0 {
            return Ok(());
        }
        let pts = merwe_sigma_points(&self.x, &self.p, self.weights.lambda)?;
        let moved: [State; SIGMA] = pts.map(|s| self.step(&s, dt));
        let mean = weighted_mean(&moved, &self.weights.wm, Some(THETA));
        let mut p = *q;
        for (s, w) in moved.iter().zip(&self.weights.wc) {
            let d = residual(s, &mean, Some(THETA));
            p += d * d.transpose() * *w;
        }
        self.x = mean;
        self.p = (p + p.transpose()) * 0.5;
        if self.process != ProcessModel::ConstantAcceleration {
            pin_accelerations(&mut self.x, &mut self.p);
        }
        Ok(())
    }

    /// Update with measurement `z` of model `h` and noise `r`; `z`'s component 2 is θ and rows
    /// 0..3 are the pose, which is gated: a pose innovation with NIS above `gate` is rejected.
    pub fn update<const M: usize>(
        &mut self,
        z: &SVector<f64, M>,
        r: &SMatrix<f64, M, M>,
        h: impl Fn(&State) -> SVector<f64, M>,
        gate: f64,
    ) -> Result<UpdateOutcome, UkfError> {
        let pts = merwe_sigma_points(&self.x, &self.p, self.weights.lambda)?;
        let zs: [SVector<f64, M>; SIGMA] = pts.map(|s| h(&s));
        let z_mean = weighted_mean(&zs, &self.weights.wm, Some(THETA));
        let mut s = *r;
        let mut pxz = SMatrix::<f64, N, M>::zeros();
        for ((zi, xi), w) in zs.iter().zip(&pts).zip(&self.weights.wc) {
            let dz = residual(zi, &z_mean, Some(THETA));
            let dx = residual(xi, &self.x, Some(THETA));
            s += dz * dz.transpose() * *w;
            pxz += dx * dz.transpose() * *w;
        }
        let y = residual(z, &z_mean, Some(THETA));
        let pose_s = s.fixed_view::<3, 3>(0, 0).into_owned();
        let pose_y = y.fixed_rows::<3>(0).into_owned();
        let nis = pose_s
            .try_inverse()
            .map(|si| (pose_y.transpose() * si * pose_y)[(0, 0)])
            .ok_or(UkfError::Singular)?;
        if nis.is_nan() || nis > gate {
            return Ok(UpdateOutcome {
                nis,
                accepted: false,
            });
        }
        let s_inv = s.try_inverse().ok_or(UkfError::Singular)?;
        let k = pxz * s_inv;
        self.x += k * y;
        self.x[THETA] = wrap_angle(self.x[THETA]);
        let p = self.p - k * s * k.transpose();
        self.p = (p + p.transpose()) * 0.5;
        Ok(UpdateOutcome {
            nis,
            accepted: true,
        })
    }
}

/// Measurement model [x, y, θ].
pub fn measure_pose(s: &State) -> SVector<f64, 3> {
    SVector::<f64, 3>::new(s[0], s[1], s[THETA])
}

/// Measurement model [x, y, θ, v_lateral] with v_lateral = −sin θ·vx + cos θ·vy, the body-frame
/// sideways speed a non-holonomic robot does not have.
pub fn measure_pose_nonholonomic(s: &State) -> SVector<f64, 4> {
    let (sn, cs) = s[THETA].sin_cos();
    SVector::<f64, 4>::new(s[0], s[1], s[THETA], -sn * s[3] + cs * s[4])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn merwe_weights_sum_to_one() {
        for (a, b, k) in [
            (1.0, 2.0, 0.0),
            (0.5, 2.0, 0.0),
            (1e-3, 2.0, 0.0),
            (1.0, 0.0, 3.0),
        ] {
            let w = merwe_weights(a, b, k);
            let s: f64 = w.wm.iter().sum();
            assert!((s - 1.0).abs() < 1e-9, "{a} {b} {k}: {s}");
        }
    }

    #[test]
    fn sigma_points_reproduce_mean_and_covariance() {
        let w = merwe_weights(0.5, 2.0, 0.0);
        let x = State::from_column_slice(&[1.0, 2.0, 0.3, 0.1, -0.2, 0.05, 0.0, 0.0, 0.0]);
        let mut p = Cov::identity() * 0.01;
        p[(0, 3)] = 0.002;
        p[(3, 0)] = 0.002;
        let pts = merwe_sigma_points(&x, &p, w.lambda).expect("pd");
        let m = weighted_mean(&pts, &w.wm, Some(THETA));
        assert!((m - x).norm() < 1e-9);
        let mut c = Cov::zeros();
        for (s, wc) in pts.iter().zip(&w.wc) {
            let d = residual(s, &m, Some(THETA));
            c += d * d.transpose() * *wc;
        }
        // W₀ᶜ carries the extra (1 − α² + β) on a zero residual, so C = P exactly.
        assert!((c - p).norm() < 1e-9, "{c}");
    }

    #[test]
    fn angle_mean_is_taken_on_the_circle() {
        let w = merwe_weights(1.0, 2.0, 0.0);
        let x = State::from_column_slice(&[
            0.0,
            0.0,
            std::f64::consts::PI - 0.01,
            0.0,
            0.0,
            0.0,
            0.0,
            0.0,
            0.0,
        ]);
        let p = Cov::identity() * 1e-3;
        let pts = merwe_sigma_points(&x, &p, w.lambda).expect("pd");
        assert!(
            pts.iter().any(|s| s[THETA] < 0.0),
            "some points wrap past π"
        );
        let m = weighted_mean(&pts, &w.wm, Some(THETA));
        assert!(wrap_angle(m[THETA] - x[THETA]).abs() < 1e-9, "{}", m[THETA]);
    }

    #[test]
    fn coordinated_turn_follows_a_circle() {
        // Speed 1 m/s, ω = 0.5 rad/s: after a full turn (4π s) the body is back where it started.
        let mut s = State::from_column_slice(&[0.0, 0.0, 0.0, 1.0, 0.0, 0.5, 0.0, 0.0, 0.0]);
        let steps = 1000;
        let dt = 4.0 * std::f64::consts::PI / steps as f64;
        for _ in 0..steps {
            s = coordinated_turn_step(&s, dt);
        }
        assert!(s[0].abs() < 1e-9 && s[1].abs() < 1e-9, "{s}");
        assert!((s[3] - 1.0).abs() < 1e-9 && s[4].abs() < 1e-9);
        // Straight-line limit.
        let s = coordinated_turn_step(
            &State::from_column_slice(&[0.0, 0.0, 0.0, 1.0, 2.0, 0.0, 0.0, 0.0, 0.0]),
            0.5,
        );
        assert!((s[0] - 0.5).abs() < 1e-12 && (s[1] - 1.0).abs() < 1e-12);
    }
}
