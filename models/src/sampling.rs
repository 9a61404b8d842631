//! MPPI's sampled control sequences (Eq 4.4): the nominal sequence plus time-correlated Gaussian
//! noise, clamped to the velocity limits. The noise comes from one generator (PCG64, the
//! controller's seeded stream), sample after sample; a cycle's draw is fixed by the generator's
//! state when it begins ([`NoiseSpec`]), so a model server given that state draws exactly the
//! controls the controller drew (and the controller sends 16 bytes, not K × T × 2 values).

use crate::kinematics::RobotLimits;
use crate::types::UnicycleCommand;
use rand_distr::{Distribution, StandardNormal};
use rand_pcg::Pcg64Mcg;

/// The noise of one cycle: what, with the nominal sequence and the limits, fixes every sample.
#[derive(Debug, Clone, PartialEq)]
pub struct NoiseSpec {
    /// Standard deviations of the (v, ω) noise (√Σ of Eq 4.4).
    pub std: [f64; 2],
    /// Correlation ρ of a sample's noise from one step to the next (0: white noise).
    pub correlation: f64,
    /// The noise generator as the cycle's draw begins.
    pub generator: Pcg64Mcg,
}

/// The state of a noise generator (128 bits), to send to another machine, where
/// `Pcg64Mcg::new(state)` restarts it. rand_pcg exposes the state only through its serde
/// support, so it is read from there.
pub fn generator_state(g: &Pcg64Mcg) -> Option<u128> {
    #[derive(serde::Deserialize)]
    struct State {
        state: u128,
    }
    let text = serde_json::to_string(g).ok()?;
    serde_json::from_str::<State>(&text).ok().map(|s| s.state)
}

/// Draws the first `k` samples of a cycle (Eq 4.4) into `controls` (K × T × 2 [k][t][v, ω],
/// clamped to `limits`) and, where given, `noise` (the clamped perturbation u − ū that the
/// update of Eq 4.7 weights; the model server, which only rolls out, passes `None`), and returns
/// the generator after the draw. Sample 0 is the nominal sequence itself
/// (no noise, nothing drawn), so a good plan is never lost; each other sample draws its T × 2
/// normals in step order, so the first `k` samples of a larger draw are the same.
/// [`draw_noise`] then [`clamped_controls`] is the same in two steps.
pub fn perturbed_controls(
    nominal: &[[f64; 2]],
    spec: &NoiseSpec,
    limits: &RobotLimits,
    k: usize,
    controls: &mut Vec<f32>,
    noise: Option<&mut Vec<f64>>,
) -> Pcg64Mcg {
    perturbed_controls_with(None, nominal, spec, limits, k, controls, noise)
}

/// [`perturbed_controls`] with noise that may have been drawn ahead: `ahead` is used when it is
/// the draw of exactly this cycle ([`DrawnNoise::is_for`]: the same noise, K and T), so only
/// the nominal sequence is added and the result clamped; otherwise the cycle draws now. Either
/// way the controls, the noise and the returned generator are the same.
pub fn perturbed_controls_with(
    ahead: Option<DrawnNoise>,
    nominal: &[[f64; 2]],
    spec: &NoiseSpec,
    limits: &RobotLimits,
    k: usize,
    controls: &mut Vec<f32>,
    noise: Option<&mut Vec<f64>>,
) -> Pcg64Mcg {
    let t = nominal.len();
    let drawn = match ahead {
        Some(a) if a.is_for(spec, k, t) => a,
        _ => draw_noise(spec, k, t),
    };
    clamped_controls(nominal, &drawn, limits, controls, noise);
    drawn.generator_after
}

/// A cycle's noise drawn ahead of its nominal sequence and limits ([`draw_noise`]): everything
/// in Eq 4.4 that needs the generator, so that it can be drawn in the idle time before the cycle
/// and only added and clamped within it ([`clamped_controls`]).
#[derive(Debug, Clone, PartialEq)]
pub struct DrawnNoise {
    /// The noise it was drawn for (its generator as the draw began).
    pub spec: NoiseSpec,
    /// Samples K drawn.
    pub samples: usize,
    /// Steps T a sample.
    pub horizon: usize,
    /// The perturbations Σ^½ ε before any clamping (K × T × 2 [k][t][v, ω]; sample 0 zero).
    perturbations: Vec<f64>,
    /// The generator after the draw.
    pub generator_after: Pcg64Mcg,
}

impl DrawnNoise {
    /// Whether this is the draw of `k` samples of `t` steps from `spec` (the same standard
    /// deviations, correlation and generator state).
    pub fn is_for(&self, spec: &NoiseSpec, k: usize, t: usize) -> bool {
        self.samples == k && self.horizon == t && self.spec == *spec
    }
}

/// Draws the perturbations of `k` samples of `t` steps (Eq 4.4 before the nominal sequence and
/// the limits): per sample, step by step, `ε_t = ρ ε_{t-1} + sqrt(1 − ρ²) n_t` with n_t standard
/// normal (ε_0 = n_0), scaled by the standard deviations; sample 0 is zero and draws nothing.
pub fn draw_noise(spec: &NoiseSpec, k: usize, t: usize) -> DrawnNoise {
    let rho = spec.correlation.clamp(0.0, 0.999);
    let fresh = (1.0 - rho * rho).sqrt();
    let std = [spec.std[0].max(0.0), spec.std[1].max(0.0)];
    let mut rng = spec.generator.clone();
    let mut perturbations = vec![0.0; k * t * 2];
    for sample in perturbations.chunks_exact_mut(t * 2).skip(1) {
        let mut eps = [0.0f64; 2];
        for (j, d) in sample.chunks_exact_mut(2).enumerate() {
            let a: f64 = StandardNormal.sample(&mut rng);
            let b: f64 = StandardNormal.sample(&mut rng);
            eps = if j == 0 {
                [a, b]
            } else {
                [rho * eps[0] + fresh * a, rho * eps[1] + fresh * b]
            };
            d[0] = std[0] * eps[0];
            d[1] = std[1] * eps[1];
        }
    }
    DrawnNoise {
        spec: spec.clone(),
        samples: k,
        horizon: t,
        perturbations,
        generator_after: rng,
    }
}

/// The sampled controls of Eq 4.4 from noise drawn ahead: `nominal` (T × [v, ω]) plus each of
/// `drawn`'s perturbations, clamped to `limits`, into `controls` (K × T × 2, f32) and, where
/// given, `noise` (the clamped perturbation u − ū, f64), as [`perturbed_controls`] writes them.
/// `drawn` must be a draw of `nominal.len()` steps ([`DrawnNoise::is_for`]).
pub fn clamped_controls(
    nominal: &[[f64; 2]],
    drawn: &DrawnNoise,
    limits: &RobotLimits,
    controls: &mut Vec<f32>,
    mut noise: Option<&mut Vec<f64>>,
) {
    let t = nominal.len();
    let n = drawn.samples * t * 2;
    controls.resize(n, 0.0);
    if let Some(v) = noise.as_deref_mut() {
        v.resize(n, 0.0);
    }
    debug_assert_eq!(t, drawn.horizon, "noise drawn for another horizon");
    for (o, (d, u0)) in drawn
        .perturbations
        .chunks_exact(2)
        .zip(nominal.iter().cycle())
        .enumerate()
    {
        let u = limits.clamp_command(UnicycleCommand::new(u0[0] + d[0], u0[1] + d[1]));
        if let Some(v) = noise.as_deref_mut() {
            v[2 * o] = u.v - u0[0];
            v[2 * o + 1] = u.omega - u0[1];
        }
        controls[2 * o] = u.v as f32;
        controls[2 * o + 1] = u.omega as f32;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    use rand::SeedableRng;

    fn spec() -> NoiseSpec {
        NoiseSpec {
            std: [0.3, 1.4],
            correlation: 0.8,
            generator: Pcg64Mcg::seed_from_u64(42),
        }
    }

    #[test]
    fn a_generator_restarts_from_its_state() {
        let mut g = Pcg64Mcg::seed_from_u64(7);
        let _: f64 = StandardNormal.sample(&mut g);
        let state = generator_state(&g).expect("state");
        let mut h = Pcg64Mcg::new(state);
        let (a, b): (f64, f64) = (StandardNormal.sample(&mut g), StandardNormal.sample(&mut h));
        assert_eq!(a.to_bits(), b.to_bits());
        assert_eq!(g, h);
    }

    #[test]
    fn a_sample_is_the_same_whatever_k_it_is_drawn_with() {
        let nominal = vec![[0.2, 0.1]; 10];
        let limits = RobotLimits::default();
        let (mut c1, mut n1, mut c2, mut n2) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
        perturbed_controls(&nominal, &spec(), &limits, 50, &mut c1, Some(&mut n1));
        perturbed_controls(&nominal, &spec(), &limits, 7, &mut c2, Some(&mut n2));
        assert_eq!(&c1[..7 * 20], &c2[..]);
        assert_eq!(&n1[..7 * 20], &n2[..]);
        // Sample 0 is the nominal sequence; the others are not, and differ from each other.
        assert!(n1[..20].iter().all(|e| *e == 0.0));
        assert!(c1[20..40] != c1[40..60]);
        let mut other = spec();
        other.generator = Pcg64Mcg::seed_from_u64(43);
        perturbed_controls(&nominal, &other, &limits, 50, &mut c2, Some(&mut n2));
        assert!(c1[20..] != c2[20..]);
        // Without the noise buffer (the model server's draw) the controls are the same, and the
        // generator ends in the same state.
        let mut c3 = Vec::new();
        let g1 = perturbed_controls(&nominal, &spec(), &limits, 50, &mut c3, None);
        let g2 = perturbed_controls(&nominal, &spec(), &limits, 50, &mut c2, Some(&mut n2));
        assert_eq!(c1, c3);
        assert_eq!(g1, g2);
    }

    #[test]
    fn noise_drawn_ahead_serves_any_nominal_and_limits() {
        // The draw needs only the generator: drawn once, before the cycle's nominal sequence
        // and limits are known, it gives each the samples drawn with them at once.
        let drawn = draw_noise(&spec(), 30, 10);
        assert!(drawn.is_for(&spec(), 30, 10));
        assert!(!drawn.is_for(&spec(), 29, 10) && !drawn.is_for(&spec(), 30, 11));
        let mut moved = spec();
        moved.generator = drawn.generator_after.clone();
        assert!(!drawn.is_for(&moved, 30, 10));
        let tight = RobotLimits {
            v_max: 0.3,
            omega_max: 0.5,
            ..RobotLimits::default()
        };
        for (nominal, limits) in [
            (vec![[0.2, 0.1]; 10], RobotLimits::default()),
            ((0..10).map(|j| [0.05 * j as f64, -0.2]).collect(), tight),
        ] {
            let (mut c1, mut n1, mut c2, mut n2) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
            let g = perturbed_controls(&nominal, &spec(), &limits, 30, &mut c1, Some(&mut n1));
            clamped_controls(&nominal, &drawn, &limits, &mut c2, Some(&mut n2));
            assert_eq!(c1, c2);
            assert_eq!(n1, n2);
            assert_eq!(g, drawn.generator_after);
        }
    }

    #[test]
    fn samples_stay_within_the_limits_and_the_noise_is_what_was_added() {
        let nominal = vec![[0.4, 0.0]; 20];
        let limits = RobotLimits {
            omega_max: 10.0,
            ..RobotLimits::default()
        };
        let (mut c, mut n) = (Vec::new(), Vec::new());
        perturbed_controls(&nominal, &spec(), &limits, 200, &mut c, Some(&mut n));
        for (u, e) in c.chunks(2).zip(n.chunks(2)) {
            assert!(u[0] as f64 >= limits.v_min - 1e-6 && u[0] as f64 <= limits.v_max + 1e-6);
            assert!((u[1] as f64).abs() <= limits.omega_max + 1e-6);
            assert!((u[0] as f64 - (0.4 + e[0])).abs() < 1e-6);
            assert!((u[1] as f64 - e[1]).abs() < 1e-6);
        }
        // The noise has the requested spread where the limits do not cut it (ω).
        let w: Vec<f64> = n.chunks(2).skip(20).map(|e| e[1]).collect();
        let sd = (w.iter().map(|x| x * x).sum::<f64>() / w.len() as f64).sqrt();
        assert!((sd - 1.4).abs() < 0.1, "ω noise sd {sd}");
        // v is cut at v_max = 0.5: 0.1 above the nominal 0.4.
        assert!(n.chunks(2).any(|e| (e[0] - 0.1).abs() < 1e-9));
    }
}
