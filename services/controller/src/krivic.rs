//! The adaptive pushing controller of Krivic et al. (Sec 4.2.1, Eq 4.19–4.29) for the
//! non-holonomic base, with ψ_relocate = 0 as in the thesis.
//!
//! Interpretation of the thesis's compact notation (documented because the equations mix vectors
//! and angles): α is the angle from the pushing direction (robot → object) to the object's goal
//! direction; γ (Eq 4.19) the angle from the object's actual motion to its goal direction. The
//! pushing activation ψ_push(α) is the von Mises density of successful α (Eq 4.23, 4.25),
//! normalised to 1 at its mode; its μ and κ are MAP estimates from the α of pushes that brought the
//! object closer to the goal, with a conjugate prior of a round object (μ₀ = 0). The feedback terms
//! of Eq 4.27 rotate the pushing direction by K_μ (α − μ) + K_γ γ, and Eq 4.28–4.29 turn the
//! resulting vector into (v, ω) for the base.

use crate::controller::Controller;
use push_models::kinematics::RobotLimits;
use push_models::{wrap_angle, ObjectState, RobotState, UnicycleCommand};
use serde::{Deserialize, Serialize};

/// Gains and prior.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct KrivicConfig {
    /// Pushing speed at full activation, m/s.
    pub speed: f64,
    /// K_μ: gain on α − μ.
    pub k_mu: f64,
    /// K_γ: gain on γ.
    pub k_gamma: f64,
    /// Heading gain of the non-holonomic conversion (Eq 4.29), 1/s.
    pub k_heading: f64,
    /// Prior mean direction μ₀ (round object: 0).
    pub prior_mu: f64,
    /// Prior resultant length R₀ (strength of the prior direction).
    pub prior_resultant: f64,
    /// Prior pseudo-count c.
    pub prior_count: f64,
    /// Most recent successful α kept.
    pub window: usize,
    /// In clutter: arc length from the object's nearest corridor point to the intermediate goal
    /// it pushes towards, m (Krivic et al.'s intermediate goals along the corridor).
    pub corridor_lookahead: f64,
}

impl Default for KrivicConfig {
    fn default() -> Self {
        KrivicConfig {
            speed: 0.35,
            k_mu: 1.0,
            k_gamma: 0.6,
            k_heading: 1.5,
            prior_mu: 0.0,
            prior_resultant: 4.0,
            prior_count: 5.0,
            window: 300,
            corridor_lookahead: 1.0,
        }
    }
}

/// A(κ) = I₁(κ) / I₀(κ), the mean resultant length of a von Mises distribution.
pub fn bessel_ratio(kappa: f64) -> f64 {
    // Series for I0 and I1 (converge for the κ ≤ 500 range used here; above, the asymptote).
    if kappa > 50.0 {
        return 1.0 - 1.0 / (2.0 * kappa) - 1.0 / (8.0 * kappa * kappa);
    }
    let (mut i0, mut i1) = (0.0, 0.0);
    let (mut term0, mut term1) = (1.0, kappa / 2.0);
    let q = kappa * kappa / 4.0;
    for k in 0..200 {
        i0 += term0;
        i1 += term1;
        let kf = k as f64;
        term0 *= q / ((kf + 1.0) * (kf + 1.0));
        term1 *= q / ((kf + 1.0) * (kf + 2.0));
        if term0 < 1e-16 * i0 && term1 < 1e-16 * i1 {
            break;
        }
    }
    i1 / i0
}

/// κ with A(κ) = r (bisection; A is increasing), clamped to [0, 500].
pub fn inverse_bessel_ratio(r: f64) -> f64 {
    if r <= 0.0 {
        return 0.0;
    }
    let (mut lo, mut hi) = (0.0, 500.0);
    if bessel_ratio(hi) <= r {
        return hi;
    }
    for _ in 0..100 {
        let mid = 0.5 * (lo + hi);
        if bessel_ratio(mid) < r {
            lo = mid
        } else {
            hi = mid
        }
    }
    0.5 * (lo + hi)
}

/// MAP estimate of (μ, κ) of a von Mises distribution from angles `samples` under the conjugate
/// prior (μ₀, R₀, c) (Eq 4.24): μ is the direction of R₀e^{iμ₀} + Σ e^{iα}, κ solves
/// A(κ) = |R₀e^{iμ₀} + Σ e^{iα}| / (c + n).
pub fn von_mises_map(
    samples: &[f64],
    prior_mu: f64,
    prior_resultant: f64,
    prior_count: f64,
) -> (f64, f64) {
    let (mut s, mut c) = (
        prior_resultant * prior_mu.sin(),
        prior_resultant * prior_mu.cos(),
    );
    for a in samples {
        s += a.sin();
        c += a.cos();
    }
    let mu = s.atan2(c);
    let r = (s * s + c * c).sqrt() / (prior_count + samples.len() as f64);
    (mu, inverse_bessel_ratio(r.min(0.999_999)))
}

/// ψ_push(α) (Eq 4.25): the von Mises density normalised to 1 at its mode.
pub fn push_activation(alpha: f64, mu: f64, kappa: f64) -> f64 {
    (kappa * ((alpha - mu).cos() - 1.0)).exp()
}

/// Eq 4.19: angle from the object's motion (p_{t−1} → p_t) to its goal direction; 0 when it did not move.
pub fn motion_deviation(prev: [f64; 2], now: [f64; 2], goal: [f64; 2]) -> f64 {
    let moved = (now[0] - prev[0]).hypot(now[1] - prev[1]);
    if moved < 1e-4 {
        return 0.0;
    }
    wrap_angle(
        (goal[1] - prev[1]).atan2(goal[0] - prev[0]) - (now[1] - prev[1]).atan2(now[0] - prev[0]),
    )
}

/// The controller.
#[derive(Debug, Clone)]
pub struct Krivic {
    config: KrivicConfig,
    limits: RobotLimits,
    successes: Vec<f64>,
    prev: Option<([f64; 2], f64, f64)>,
    mu: f64,
    kappa: f64,
    corridor: Option<std::sync::Arc<push_models::corridor::CorridorField>>,
}

impl Krivic {
    /// A controller with the prior only.
    pub fn new(config: KrivicConfig, limits: RobotLimits) -> Self {
        let (mu, kappa) = von_mises_map(
            &[],
            config.prior_mu,
            config.prior_resultant,
            config.prior_count,
        );
        Krivic {
            config,
            limits,
            successes: Vec::new(),
            prev: None,
            mu,
            kappa,
            corridor: None,
        }
    }

    /// Current MAP estimates (μ, κ).
    pub fn estimate(&self) -> (f64, f64) {
        (self.mu, self.kappa)
    }
}

impl Controller for Krivic {
    fn name(&self) -> &'static str {
        "krivic"
    }

    fn reset(&mut self) {
        *self = Krivic::new(self.config, self.limits);
    }

    fn set_corridor(
        &mut self,
        corridor: Option<std::sync::Arc<push_models::corridor::CorridorField>>,
    ) {
        self.corridor = corridor;
    }

    fn command(
        &mut self,
        robot: &RobotState,
        object: &ObjectState,
        goal: [f64; 2],
    ) -> UnicycleCommand {
        let p = [object.pose.x, object.pose.y];
        // In clutter the object is pushed towards the intermediate goal along the corridor.
        let goal = match &self.corridor {
            Some(f) if (goal[0] - p[0]).hypot(goal[1] - p[1]) > self.config.corridor_lookahead => {
                f.intermediate_goal(p[0], p[1], self.config.corridor_lookahead)
            }
            _ => goal,
        };
        let push_dir = (p[1] - robot.pose.y).atan2(p[0] - robot.pose.x);
        let goal_dir = (goal[1] - p[1]).atan2(goal[0] - p[0]);
        let alpha = wrap_angle(goal_dir - push_dir);
        let distance = (goal[0] - p[0]).hypot(goal[1] - p[1]);
        let mut gamma = 0.0;
        if let Some((prev, prev_alpha, prev_distance)) = self.prev {
            gamma = motion_deviation(prev, p, goal);
            if distance < prev_distance - 1e-4 {
                // The last push (made at prev_alpha) advanced the object: a successful direction.
                self.successes.push(prev_alpha);
                if self.successes.len() > self.config.window {
                    self.successes.remove(0);
                }
                let (mu, kappa) = von_mises_map(
                    &self.successes,
                    self.config.prior_mu,
                    self.config.prior_resultant,
                    self.config.prior_count,
                );
                self.mu = mu;
                self.kappa = kappa;
            }
        }
        self.prev = Some((p, alpha, distance));
        // Eq 4.20 with ψ_relocate = 0, Eq 4.25, Eq 4.27 (feedback as a rotation of d̂_push).
        let activation = push_activation(alpha, self.mu, self.kappa);
        let beta =
            push_dir + self.config.k_mu * wrap_angle(alpha - self.mu) + self.config.k_gamma * gamma;
        let speed = self.config.speed * activation.max(0.2) * (distance / 0.5).min(1.0);
        let (vx, vy) = (speed * beta.cos(), speed * beta.sin());
        // Eq 4.28–4.29 for the non-holonomic base.
        let (s, c) = robot.pose.theta.sin_cos();
        let v = c * vx + s * vy;
        let omega = self.config.k_heading * wrap_angle(vy.atan2(vx) - robot.pose.theta);
        self.limits.clamp_command(UnicycleCommand::new(v, omega))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Von Mises samples by Best and Fisher's rejection algorithm (deterministic LCG-free stream).
    fn von_mises_samples(mu: f64, kappa: f64, n: usize) -> Vec<f64> {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(42);
        let tau = 1.0 + (1.0 + 4.0 * kappa * kappa).sqrt();
        let rho = (tau - (2.0 * tau).sqrt()) / (2.0 * kappa);
        let r = (1.0 + rho * rho) / (2.0 * rho);
        let mut out = Vec::new();
        while out.len() < n {
            let (u1, u2, u3): (f64, f64, f64) = (rng.random(), rng.random(), rng.random());
            let z = (std::f64::consts::PI * u1).cos();
            let f = (1.0 + r * z) / (r + z);
            let c = kappa * (r - f);
            if c * (2.0 - c) - u2 > 0.0 || (c / u2).ln() + 1.0 - c >= 0.0 {
                let theta = if u3 > 0.5 { f.acos() } else { -f.acos() };
                out.push(wrap_angle(mu + theta));
            }
        }
        out
    }

    #[test]
    fn map_update_recovers_mu_and_kappa() {
        let samples = von_mises_samples(0.3, 4.0, 5000);
        let (mu, kappa) = von_mises_map(&samples, 0.0, 1.0, 1.0);
        assert!((mu - 0.3).abs() < 0.03, "μ = {mu}");
        assert!((kappa - 4.0).abs() < 0.3, "κ = {kappa}");
    }

    #[test]
    fn bessel_ratio_inverts() {
        for k in [0.1, 1.0, 3.0, 10.0, 40.0] {
            assert!(
                (inverse_bessel_ratio(bessel_ratio(k)) - k).abs() < 1e-6 * k.max(1.0),
                "κ {k}"
            );
        }
        assert!(
            (bessel_ratio(1.0) - 0.446_390_6).abs() < 1e-6,
            "I1(1)/I0(1)"
        );
    }

    #[test]
    fn pushes_forward_when_aligned_and_steers_towards_the_goal() {
        let mut k = Krivic::new(KrivicConfig::default(), RobotLimits::default());
        let object = ObjectState::at_rest(push_models::Pose2::new(0.0, 0.0, 0.0));
        let robot = RobotState::at_rest(push_models::Pose2::new(-0.655, 0.0, 0.0));
        let c = k.command(&robot, &object, [3.0, 0.0]);
        assert!(c.v > 0.3 && c.omega.abs() < 1e-9, "{c:?}");
        let c = k.command(&robot, &object, [3.0, 1.5]);
        assert!(c.omega > 0.0, "goal to the left: turn left, {c:?}");
    }
}
