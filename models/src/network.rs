//! The probabilistic ensemble as data: M members, each an MLP that predicts the mean and the
//! log-variance of the normalised state difference (Eq 3.3), soft-bounded between learned
//! min/max log-variances (PETS). Inference is hand-written over `matrixmultiply::sgemm` (the
//! benchmark shows it pays for the small batched matrices of a rollout); training is in
//! [`crate::ensemble`] with candle, and a test proves both give the same outputs.

use serde::{Deserialize, Serialize};

/// One dense layer, weights row-major [inputs × outputs] (so a batch is X · W).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Dense {
    /// Inputs.
    pub inputs: usize,
    /// Outputs.
    pub outputs: usize,
    /// inputs × outputs, row-major.
    pub weight: Vec<f32>,
    /// outputs.
    pub bias: Vec<f32>,
}

/// One ensemble member.
#[derive(Debug, Clone, PartialEq)]
pub struct Member {
    /// Hidden layers (ReLU) then the output layer (2 × output_dim: mean, raw log-variance).
    pub layers: Vec<Dense>,
    /// Learned upper bound of the log-variance, per output.
    pub max_logvar: Vec<f32>,
    /// Learned lower bound of the log-variance, per output.
    pub min_logvar: Vec<f32>,
}

/// Below this spread a network input is left unscaled ([`Normalizer::fit_inputs`]).
pub const INPUT_SPREAD_FLOOR: f32 = 1e-3;

/// Per-feature affine normaliser x' = (x − mean) / std (std guarded against zero).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Normalizer {
    /// Means.
    pub mean: Vec<f32>,
    /// Standard deviations (never below 1e-6).
    pub std: Vec<f32>,
}

impl Normalizer {
    /// Fits mean and std of the rows; a feature with (near) zero spread gets std 1.
    pub fn fit(rows: &[&[f32]], dim: usize) -> Self {
        Self::fit_with_floor(rows, dim, 1e-6)
    }

    /// [`Normalizer::fit`] for a network's inputs: a feature that barely varies in the data
    /// (std below [`INPUT_SPREAD_FLOOR`], 1 mm, 1 mrad or 1 mm/s in its own units) is left
    /// unscaled (std 1) as one with no spread is. Such a feature carries nothing the network can
    /// learn from, and scaled up to unit variance it makes the network's response to it
    /// arbitrary: a rollout's own drift in it then drives the prediction off. (The robot's x in
    /// the frame of a flat face its round bumper touches is one: 0.18 mm of spread over the 48 k
    /// samples of the cylinder pushed at its end, which took that model's 20-step error to
    /// 3·10¹¹ mm; left unscaled, 4 mm.)
    pub fn fit_inputs(rows: &[&[f32]], dim: usize) -> Self {
        Self::fit_with_floor(rows, dim, INPUT_SPREAD_FLOOR as f64)
    }

    /// Mean and std of the rows; a feature whose std is below `floor` gets std 1 (unscaled).
    fn fit_with_floor(rows: &[&[f32]], dim: usize, floor: f64) -> Self {
        let n = rows.len().max(1) as f64;
        let mut mean = vec![0.0f64; dim];
        for r in rows {
            for (m, v) in mean.iter_mut().zip(r.iter()) {
                *m += *v as f64 / n;
            }
        }
        let mut var = vec![0.0f64; dim];
        for r in rows {
            for ((s, v), m) in var.iter_mut().zip(r.iter()).zip(&mean) {
                *s += (*v as f64 - m).powi(2) / n;
            }
        }
        let std = var
            .iter()
            .map(|v| {
                if v.sqrt() < floor {
                    1.0
                } else {
                    v.sqrt() as f32
                }
            })
            .collect();
        Normalizer {
            mean: mean.into_iter().map(|m| m as f32).collect(),
            std,
        }
    }

    /// Normalises in place.
    pub fn apply(&self, x: &mut [f32]) {
        for ((v, m), s) in x.iter_mut().zip(&self.mean).zip(&self.std) {
            *v = (*v - m) / s;
        }
    }
}

/// Soft clamp of PETS: logvar = max − softplus(max − raw); logvar = min + softplus(logvar − min).
pub fn soft_bound_logvar(raw: f32, min: f32, max: f32) -> f32 {
    let lv = max - softplus(max - raw);
    min + softplus(lv - min)
}

/// softplus(x) = ln(1 + eˣ), computed stably.
pub fn softplus(x: f32) -> f32 {
    x.max(0.0) + (-x.abs()).exp().ln_1p()
}

/// Batched output of one member for N inputs: normalised mean and log-variance, N × D each.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct MemberOutput {
    /// Normalised means.
    pub mean: Vec<f32>,
    /// Log-variances (normalised units).
    pub logvar: Vec<f32>,
}

/// Scratch buffers for [`Member::forward`], reused across calls (no allocation per rollout step).
#[derive(Debug, Default, Clone)]
pub struct Scratch {
    a: Vec<f32>,
    b: Vec<f32>,
}

impl Member {
    /// Output dimension D.
    pub fn output_dim(&self) -> usize {
        self.max_logvar.len()
    }

    /// Forward pass of `n` normalised inputs (row-major n × input_dim) into `out`.
    pub fn forward(&self, x: &[f32], n: usize, scratch: &mut Scratch, out: &mut MemberOutput) {
        let d = self.output_dim();
        let last = self.layers.len() - 1;
        let Scratch { a, b } = scratch;
        for (i, layer) in self.layers.iter().enumerate() {
            // Ping-pong between the two buffers: layer i writes a (even) or b (odd).
            let (src, dst): (&[f32], &mut Vec<f32>) = match (i, i % 2) {
                (0, _) => (x, &mut *a),
                (_, 0) => (b.as_slice(), &mut *a),
                _ => (a.as_slice(), &mut *b),
            };
            dst.clear();
            dst.resize(n * layer.outputs, 0.0);
            for row in dst.chunks_exact_mut(layer.outputs) {
                row.copy_from_slice(&layer.bias);
            }
            // dst = src · W + bias, row-major, with matrixmultiply's sgemm.
            sgemm_checked(n, layer.inputs, layer.outputs, src, &layer.weight, dst);
            if i != last {
                for v in dst.iter_mut() {
                    *v = v.max(0.0);
                }
            }
        }
        let input: &[f32] = if last.is_multiple_of(2) { a } else { b };
        out.mean.clear();
        out.logvar.clear();
        for row in input.chunks_exact(2 * d) {
            out.mean.extend_from_slice(&row[..d]);
            for j in 0..d {
                out.logvar.push(soft_bound_logvar(
                    row[d + j],
                    self.min_logvar[j],
                    self.max_logvar[j],
                ));
            }
        }
    }
}

/// C = A · B + C for row-major A (m × k), B (k × n), C (m × n), lengths checked.
pub fn sgemm_checked(m: usize, k: usize, n: usize, a: &[f32], b: &[f32], c: &mut [f32]) {
    assert!(
        a.len() >= m * k && b.len() >= k * n && c.len() >= m * n,
        "sgemm: slice shorter than its shape"
    );
    matmul_rows(m, k, n, a, b, c);
}

#[allow(unsafe_code)]
fn matmul_rows(m: usize, k: usize, n: usize, a: &[f32], b: &[f32], c: &mut [f32]) {
    // SAFETY: matrixmultiply takes raw pointers with strides; the caller checked that every
    // slice holds at least its m × k, k × n and m × n elements, row-major with unit column stride.
    unsafe {
        matrixmultiply::sgemm(
            m,
            k,
            n,
            1.0,
            a.as_ptr(),
            k as isize,
            1,
            b.as_ptr(),
            n as isize,
            1,
            1.0,
            c.as_mut_ptr(),
            n as isize,
            1,
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_input_that_barely_varies_is_left_unscaled_and_the_rest_are_standardised() {
        // A contact distance constant to 0.1 mm, and a velocity that varies.
        let rows: Vec<[f32; 2]> = (0..100)
            .map(|i| {
                let s = if i % 2 == 0 { 1.0 } else { -1.0 };
                [-0.72 + 1e-4 * s, 0.3 * s]
            })
            .collect();
        let refs: Vec<&[f32]> = rows.iter().map(|r| r.as_slice()).collect();
        let fitted = Normalizer::fit(&refs, 2);
        assert!((fitted.std[0] - 1e-4).abs() < 1e-6, "{fitted:?}");
        let inputs = Normalizer::fit_inputs(&refs, 2);
        assert_eq!(inputs.std[0], 1.0);
        assert!((inputs.std[1] - 0.3).abs() < 1e-6, "{inputs:?}");
        assert_eq!(inputs.mean, fitted.mean);
        // Its drift then stays the size it is, where the fitted scale blows it up 10⁴ times.
        let mut drifted = [-0.72 + 0.01, 0.0];
        inputs.apply(&mut drifted);
        assert!(drifted[0].abs() < 0.02, "{drifted:?}");
    }
}
