//! The ensemble compiled for batched inference, the rollouts' hot path: [`Predictor`] computes
//! what [`Ensemble::predict_batch`] computes (Eq 3.4–3.5 over the members' soft-bounded
//! outputs), with the weights packed once for AVX-512 kernels that fuse bias and ReLU, in f32 or
//! with the hidden-to-hidden layers in bf16 ([`Precision`]). On a CPU without AVX-512 but with
//! AVX2 and FMA it runs the same packed layers in 8-lane registers (f32; the same bits as the
//! AVX-512 f32 kernels), and elsewhere the portable matrixmultiply path of
//! [`Ensemble::predict_batch`] itself.
//!
//! In bf16 the first layer (the raw features: robot offsets of millimetres matter) and the output
//! layer stay f32; the hidden layers (94 % of the multiply-adds of the 4 × 128 network) multiply
//! bf16 weights and activations with f32 accumulation (`vdpbf16ps`).

use crate::dataset::{INPUT_DIM, OUTPUT_DIM};
use crate::ensemble::{Ensemble, PredictScratch};
use serde::{Deserialize, Serialize};
use std::fmt;
use std::str::FromStr;

#[cfg(target_arch = "x86_64")]
mod amx;
#[cfg(target_arch = "x86_64")]
mod avx2;
#[cfg(target_arch = "x86_64")]
mod avx512;
#[cfg(target_arch = "x86_64")]
mod combine;

/// Number format of the network's products.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Precision {
    /// f32 throughout.
    #[default]
    F32,
    /// Hidden-to-hidden layers in bf16 with f32 accumulation, where the CPU has AVX512-BF16
    /// (f32 elsewhere).
    Bf16,
}

impl fmt::Display for Precision {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Precision::F32 => "f32",
            Precision::Bf16 => "bf16",
        })
    }
}

impl FromStr for Precision {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "f32" => Ok(Precision::F32),
            "bf16" => Ok(Precision::Bf16),
            other => Err(format!("precision {other:?}: expected f32 or bf16")),
        }
    }
}

/// Which kernels a [`Predictor`] runs.
#[derive(Debug, Clone, PartialEq)]
enum Kernel {
    /// matrixmultiply through [`Ensemble::predict_batch`].
    Portable,
    /// Packed AVX-512 layers per member.
    #[cfg(target_arch = "x86_64")]
    Avx512 {
        members: Vec<Vec<avx512::PackedLayer>>,
        /// The hidden layers are bf16.
        bf16: bool,
        /// Some of them run on AMX (then the rows are padded to whole AMX blocks).
        amx: bool,
        /// Eq 3.4–3.5's per-lane constants (boxed: three 64-byte arrays).
        combine: Box<combine::Combine>,
    },
    /// Packed AVX2 + FMA layers per member (f32).
    #[cfg(target_arch = "x86_64")]
    Avx2 {
        members: Vec<Vec<avx2::PackedLayer>>,
        combine: Box<combine::Combine>,
    },
}

/// The ensemble prepared for batched prediction.
#[derive(Debug, Clone, PartialEq)]
pub struct Predictor {
    ensemble: Ensemble,
    kernel: Kernel,
}

/// Reusable buffers of [`Predictor::predict_batch`] (one per thread).
#[derive(Debug, Default, Clone)]
pub struct PredictorScratch {
    x: Vec<f32>,
    f32_act: [Vec<f32>; 2],
    bf16_act: [Vec<u16>; 2],
    outs: Vec<Vec<f32>>,
    portable: PredictScratch,
    full_mean: Vec<f32>,
    full_var: Vec<f32>,
}

/// Stride of the packed network's input rows (INPUT_DIM padded to 16 lanes).
const X_STRIDE: usize = INPUT_DIM.div_ceil(16) * 16;

impl Predictor {
    /// The fastest kernels this CPU has for `precision` (bf16 falls back to f32 without
    /// AVX512-BF16; without AVX-512, f32 on AVX2 + FMA, else the portable path).
    pub fn new(ensemble: &Ensemble, precision: Precision) -> Self {
        Self::build(ensemble, precision, true)
    }

    /// [`new`](Self::new), with AMX allowed or not (the tests compare both bf16 kernels).
    fn build(ensemble: &Ensemble, precision: Precision, allow_amx: bool) -> Self {
        #[cfg(target_arch = "x86_64")]
        {
            if avx512::has_f32() {
                let bf16 = precision == Precision::Bf16 && avx512::has_bf16();
                let members = pack_members(ensemble, |l, i, last| {
                    let mut p = avx512::PackedLayer::pack(
                        l.inputs,
                        l.outputs,
                        &l.weight,
                        &l.bias,
                        i != last,
                        bf16 && i > 0 && i < last,
                    );
                    p.amx &= allow_amx;
                    p
                });
                return Predictor {
                    kernel: Kernel::Avx512 {
                        amx: members.iter().flatten().any(|l| l.amx),
                        members,
                        bf16,
                        combine: Box::new(combine::Combine::new(ensemble)),
                    },
                    ensemble: ensemble.clone(),
                };
            }
            if let Some(p) = Self::avx2(ensemble) {
                return p;
            }
        }
        let _ = (precision, allow_amx);
        Self::portable(ensemble)
    }

    /// The AVX2 + FMA f32 kernels, where this CPU has them (also on a CPU with AVX-512: the
    /// tests compare the two).
    #[cfg(target_arch = "x86_64")]
    fn avx2(ensemble: &Ensemble) -> Option<Self> {
        if !avx2::has_f32() {
            return None;
        }
        let members = pack_members(ensemble, |l, i, last| {
            avx2::PackedLayer::pack(l.inputs, l.outputs, &l.weight, &l.bias, i != last)
        });
        Some(Predictor {
            kernel: Kernel::Avx2 {
                members,
                combine: Box::new(combine::Combine::new(ensemble)),
            },
            ensemble: ensemble.clone(),
        })
    }

    /// The portable f32 path on any CPU (the reference the packed kernels are tested against).
    pub fn portable(ensemble: &Ensemble) -> Self {
        Predictor {
            ensemble: ensemble.clone(),
            kernel: Kernel::Portable,
        }
    }

    /// The precision actually used.
    pub fn precision(&self) -> Precision {
        match &self.kernel {
            #[cfg(target_arch = "x86_64")]
            Kernel::Avx512 { bf16: true, .. } => Precision::Bf16,
            _ => Precision::F32,
        }
    }

    /// The kernels in use, for reports: `avx512-f32`, `amx-bf16` (the hidden layers on AMX
    /// tiles), `avx512-bf16`, `avx2-f32` or `portable-f32`.
    pub fn kernel_name(&self) -> &'static str {
        match &self.kernel {
            Kernel::Portable => "portable-f32",
            #[cfg(target_arch = "x86_64")]
            Kernel::Avx2 { .. } => "avx2-f32",
            #[cfg(target_arch = "x86_64")]
            Kernel::Avx512 { bf16: false, .. } => "avx512-f32",
            #[cfg(target_arch = "x86_64")]
            Kernel::Avx512 { amx: true, .. } => "amx-bf16",
            #[cfg(target_arch = "x86_64")]
            Kernel::Avx512 { .. } => "avx512-bf16",
        }
    }

    /// The ensemble it was built from.
    pub fn ensemble(&self) -> &Ensemble {
        &self.ensemble
    }

    /// Predicts for `n` raw inputs (row-major n × INPUT_DIM): means (n × OUTPUT_DIM) and the
    /// variances of the first `var_dims` outputs (n × var_dims), physical units, as
    /// [`Ensemble::predict_batch`] (Eq 3.4, Eq 3.5).
    pub fn predict_batch(
        &self,
        inputs: &[f32],
        n: usize,
        var_dims: usize,
        buf: &mut PredictorScratch,
        mean: &mut Vec<f32>,
        variance: &mut Vec<f32>,
    ) {
        let vd = var_dims.min(OUTPUT_DIM);
        match &self.kernel {
            Kernel::Portable => {
                self.ensemble.predict_batch(
                    inputs,
                    n,
                    &mut buf.portable,
                    &mut buf.full_mean,
                    &mut buf.full_var,
                );
                mean.clear();
                mean.extend_from_slice(&buf.full_mean);
                variance.clear();
                for row in buf.full_var.chunks_exact(OUTPUT_DIM) {
                    variance.extend_from_slice(&row[..vd]);
                }
            }
            #[cfg(target_arch = "x86_64")]
            Kernel::Avx512 {
                members,
                amx,
                combine,
                ..
            } => {
                // AMX layers run whole blocks of rows: pad with zero rows (their outputs are
                // not read).
                let rows = if *amx {
                    n.div_ceil(amx::BLOCK) * amx::BLOCK
                } else {
                    n
                };
                self.forward_members(members, inputs, n, rows, buf);
                // The output layer has 2 · OUTPUT_DIM = 12 outputs: one 16-lane row per sample.
                combine.run(&buf.outs, n, vd, mean, variance);
            }
            #[cfg(target_arch = "x86_64")]
            Kernel::Avx2 { members, combine } => {
                self.normalised_inputs(inputs, n, n, &mut buf.x);
                buf.outs.resize(members.len(), Vec::new());
                for (layers, out) in members.iter().zip(buf.outs.iter_mut()) {
                    forward_avx2(layers, &buf.x, n, &mut buf.f32_act, out);
                }
                combine.run(&buf.outs, n, vd, mean, variance);
            }
        }
    }

    /// The raw inputs (n × INPUT_DIM) normalised into `x`: `rows` ≥ n rows of [`X_STRIDE`],
    /// zero-padded.
    #[cfg(target_arch = "x86_64")]
    fn normalised_inputs(&self, inputs: &[f32], n: usize, rows: usize, x: &mut Vec<f32>) {
        x.clear();
        x.resize(rows * X_STRIDE, 0.0);
        for (row, raw) in x
            .chunks_exact_mut(X_STRIDE)
            .zip(inputs[..n * INPUT_DIM].chunks_exact(INPUT_DIM))
        {
            row[..INPUT_DIM].copy_from_slice(raw);
            self.ensemble.input_norm.apply(&mut row[..INPUT_DIM]);
        }
    }

    /// The normalised inputs (`rows` ≥ n, zero-padded) through every member's packed layers
    /// into `buf.outs`.
    #[cfg(target_arch = "x86_64")]
    fn forward_members(
        &self,
        members: &[Vec<avx512::PackedLayer>],
        inputs: &[f32],
        n: usize,
        rows: usize,
        buf: &mut PredictorScratch,
    ) {
        self.normalised_inputs(inputs, n, rows, &mut buf.x);
        buf.outs.resize(members.len(), Vec::new());
        for (layers, out) in members.iter().zip(buf.outs.iter_mut()) {
            forward_packed(
                layers,
                &buf.x,
                rows,
                &mut buf.f32_act,
                &mut buf.bf16_act,
                out,
            );
        }
    }
}

/// eˣ in f32 without a library call (so that loops over it vectorise): x = n ln 2 + r with
/// |r| ≤ ln 2 / 2 (Cody–Waite), e^r by its Taylor series to r⁷, times 2ⁿ; relative error
/// below 3e-7, 0 below e⁻⁸⁷ and +∞ above e⁸⁸.
#[inline]
pub(crate) fn exp_f32(x: f32) -> f32 {
    const LN2_HI: f32 = 0.693_145_75;
    const LN2_LO: f32 = 1.428_606_8e-6;
    let x = x.clamp(-87.0, 88.0);
    // Round to nearest by the 1.5 · 2²³ trick: no call to `floorf` on baseline x86-64, so the
    // loops over it vectorise.
    const MAGIC: f32 = 12_582_912.0;
    let n = (x * std::f32::consts::LOG2_E + MAGIC) - MAGIC;
    let r = (x - n * LN2_HI) - n * LN2_LO;
    let p = 1.0
        + r * (1.0
            + r * (0.5
                + r * (1.0 / 6.0
                    + r * (1.0 / 24.0 + r * (1.0 / 120.0 + r * (1.0 / 720.0 + r / 5040.0))))));
    p * f32::from_bits(((n as i32 + 127) as u32) << 23)
}

/// ln(1 + t) for t in [0, 1] in f32 without a library call: 2 atanh(z), z = t / (2 + t) ≤ 1/3,
/// by its series to z¹⁷ (error below 1e-9 absolute).
#[inline]
fn ln_1p_unit_f32(t: f32) -> f32 {
    let z = t / (2.0 + t);
    let z2 = z * z;
    let series = 1.0
        + z2 * (1.0 / 3.0
            + z2 * (1.0 / 5.0
                + z2 * (1.0 / 7.0
                    + z2 * (1.0 / 9.0
                        + z2 * (1.0 / 11.0 + z2 * (1.0 / 13.0 + z2 * (1.0 / 15.0 + z2 / 17.0)))))));
    2.0 * z * series
}

/// softplus(x) = ln(1 + eˣ) = max(x, 0) + ln(1 + e^−|x|), vectorisable.
#[inline]
fn softplus_f32(x: f32) -> f32 {
    x.max(0.0) + ln_1p_unit_f32(exp_f32(-x.abs()))
}

/// The PETS soft bounds of [`crate::network::soft_bound_logvar`] with the vectorisable
/// softplus.
#[inline]
pub(crate) fn soft_bound_logvar_f32(raw: f32, min: f32, max: f32) -> f32 {
    let lv = max - softplus_f32(max - raw);
    min + softplus_f32(lv - min)
}

/// A row-major `inputs × outputs` weight matrix in panels of `panel` columns (the last one
/// narrower where `n_pad` leaves less): panel q is `inputs × width` row-major, columns past
/// `outputs` zero. The f32 layout of both packed kernels.
#[cfg(target_arch = "x86_64")]
fn f32_panels(
    inputs: usize,
    outputs: usize,
    weight: &[f32],
    n_pad: usize,
    panel: usize,
) -> Vec<f32> {
    let mut f = Vec::with_capacity(inputs * n_pad);
    for col0 in (0..n_pad).step_by(panel) {
        let w = panel.min(n_pad - col0);
        for p in 0..inputs {
            for j in col0..col0 + w {
                f.push(if j < outputs {
                    weight[p * outputs + j]
                } else {
                    0.0
                });
            }
        }
    }
    f
}

/// Every member's layers packed by `pack(layer, index, index of the output layer)`.
#[cfg(target_arch = "x86_64")]
fn pack_members<P>(
    ensemble: &Ensemble,
    pack: impl Fn(&crate::network::Dense, usize, usize) -> P,
) -> Vec<Vec<P>> {
    ensemble
        .members
        .iter()
        .map(|m| {
            let last = m.layers.len().saturating_sub(1);
            m.layers
                .iter()
                .enumerate()
                .map(|(i, l)| pack(l, i, last))
                .collect()
        })
        .collect()
}

/// The bias padded with zeros to `n_pad`.
#[cfg(target_arch = "x86_64")]
fn padded_bias(bias: &[f32], outputs: usize, n_pad: usize) -> Vec<f32> {
    let mut padded = vec![0.0f32; n_pad];
    padded[..outputs].copy_from_slice(&bias[..outputs]);
    padded
}

/// Rows a member's AVX2 layers take at a time. A block's activations (48 × 128 f32, 24 KiB a
/// layer) stay in the core's L1 and L2 caches from one layer to the next, where a whole chunk
/// (1024 rows at K = 2048: 512 KiB a layer, re-read once per weight panel) went out to the
/// shared L3. A multiple of the tile's 6 rows, so only the batch's last block has a short tile.
#[cfg(target_arch = "x86_64")]
const AVX2_ROW_BLOCK: usize = 48;

/// One member's forward pass through its AVX2 layers into `out` (n × 16: normalised mean, raw
/// log-variance, zero padding), [`AVX2_ROW_BLOCK`] rows at a time through all the layers, the
/// hidden activations in two buffers taken in turn. Every row is computed as in a batch of its
/// own, so the blocking changes no bit.
#[cfg(target_arch = "x86_64")]
fn forward_avx2(
    layers: &[avx2::PackedLayer],
    x: &[f32],
    n: usize,
    act: &mut [Vec<f32>; 2],
    out: &mut Vec<f32>,
) {
    let Some(last) = layers.last() else {
        out.clear();
        return;
    };
    out.resize(n * last.n_pad, 0.0);
    let widest = layers.iter().map(|l| l.n_pad).max().unwrap_or(0);
    for a in act.iter_mut() {
        if a.len() < AVX2_ROW_BLOCK * widest {
            a.resize(AVX2_ROW_BLOCK * widest, 0.0);
        }
    }
    let [act0, act1] = act;
    for r0 in (0..n).step_by(AVX2_ROW_BLOCK) {
        let rows = AVX2_ROW_BLOCK.min(n - r0);
        let block_in = &x[r0 * X_STRIDE..];
        // Which buffer holds the previous layer's output (None: the block's inputs).
        let mut cur: Option<usize> = None;
        let mut lda = X_STRIDE;
        for (i, l) in layers.iter().enumerate() {
            let (input, next): (&[f32], &mut [f32]) = match cur {
                None => (block_in, act0),
                Some(0) => (act0, act1),
                Some(_) => (act1, act0),
            };
            let output = if i + 1 == layers.len() {
                &mut out[r0 * l.n_pad..]
            } else {
                next
            };
            avx2::layer(l, rows, input, lda, output);
            cur = Some(cur.map_or(0, |j| 1 - j));
            lda = l.n_pad;
        }
    }
}

/// Where a layer's activations are.
#[cfg(target_arch = "x86_64")]
#[derive(Clone, Copy)]
enum Act {
    /// The normalised inputs.
    Input,
    F32(usize),
    Bf16(usize),
    /// The member's output (the last layer's).
    Output,
}

/// One member's forward pass through its packed layers into `out` (n × the last layer's padded
/// width: normalised mean, raw log-variance, zero padding).
#[cfg(target_arch = "x86_64")]
fn forward_packed(
    layers: &[avx512::PackedLayer],
    x: &[f32],
    n: usize,
    f32_act: &mut [Vec<f32>; 2],
    bf16_act: &mut [Vec<u16>; 2],
    out: &mut Vec<f32>,
) {
    use avx512::{Input, Output, Weights};
    let run = |l: &avx512::PackedLayer, input: Input<'_>, lda: usize, output: Output<'_>| match (
        l.amx, input,
    ) {
        (true, Input::Bf16(a)) => amx::layer(l, n, a, lda, output),
        _ => avx512::layer(l, n, input, lda, output),
    };
    let mut cur = Act::Input;
    let mut lda = X_STRIDE;
    for (i, l) in layers.iter().enumerate() {
        let next_bf16 = layers
            .get(i + 1)
            .is_some_and(|next| matches!(next.weights, Weights::Bf16(_)));
        // The input buffer is taken out of the scratch while the layer writes another one.
        let mut taken_f32 = Vec::new();
        let mut taken_bf16 = Vec::new();
        let input = match cur {
            Act::Input | Act::Output => Input::F32(x),
            Act::F32(j) => {
                taken_f32 = std::mem::take(&mut f32_act[j]);
                Input::F32(&taken_f32)
            }
            Act::Bf16(j) => {
                taken_bf16 = std::mem::take(&mut bf16_act[j]);
                Input::Bf16(&taken_bf16)
            }
        };
        let len = n * l.n_pad;
        let next = if i + 1 == layers.len() {
            out.resize(len, 0.0);
            run(l, input, lda, Output::F32(out));
            Act::Output
        } else if next_bf16 {
            let j = match cur {
                Act::Bf16(j) => 1 - j,
                _ => 0,
            };
            bf16_act[j].resize(len, 0);
            run(l, input, lda, Output::Bf16(&mut bf16_act[j]));
            Act::Bf16(j)
        } else {
            let j = match cur {
                Act::F32(j) => 1 - j,
                _ => 0,
            };
            f32_act[j].resize(len, 0.0);
            run(l, input, lda, Output::F32(&mut f32_act[j]));
            Act::F32(j)
        };
        match cur {
            Act::F32(j) => f32_act[j] = taken_f32,
            Act::Bf16(j) => bf16_act[j] = taken_bf16,
            Act::Input | Act::Output => {}
        }
        cur = next;
        lda = l.n_pad;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::network::{Dense, Member, Normalizer};
    use rand::{Rng, SeedableRng};
    use rand_pcg::Pcg64Mcg;

    /// An ensemble of `members` random MLPs INPUT_DIM → hidden… → 2 · OUTPUT_DIM.
    fn random_ensemble(members: usize, hidden: &[usize], seed: u64) -> Ensemble {
        let mut rng = Pcg64Mcg::seed_from_u64(seed);
        let mut dims = vec![INPUT_DIM];
        dims.extend_from_slice(hidden);
        dims.push(2 * OUTPUT_DIM);
        let members = (0..members)
            .map(|_| Member {
                layers: dims
                    .windows(2)
                    .map(|w| {
                        let bound = (3.0 / w[0] as f32).sqrt();
                        Dense {
                            inputs: w[0],
                            outputs: w[1],
                            weight: (0..w[0] * w[1])
                                .map(|_| rng.random_range(-bound..bound))
                                .collect(),
                            bias: (0..w[1]).map(|_| rng.random_range(-0.1..0.1)).collect(),
                        }
                    })
                    .collect(),
                max_logvar: (0..OUTPUT_DIM)
                    .map(|_| rng.random_range(0.0..0.5))
                    .collect(),
                min_logvar: (0..OUTPUT_DIM)
                    .map(|_| rng.random_range(-10.0..-8.0))
                    .collect(),
            })
            .collect();
        Ensemble {
            members,
            input_norm: Normalizer {
                mean: (0..INPUT_DIM)
                    .map(|_| rng.random_range(-0.5..0.5))
                    .collect(),
                std: (0..INPUT_DIM).map(|_| rng.random_range(0.2..2.0)).collect(),
            },
            output_norm: Normalizer {
                mean: (0..OUTPUT_DIM)
                    .map(|_| rng.random_range(-0.01..0.01))
                    .collect(),
                std: (0..OUTPUT_DIM)
                    .map(|_| rng.random_range(0.001..0.05))
                    .collect(),
            },
        }
    }

    fn inputs(n: usize, seed: u64) -> Vec<f32> {
        let mut rng = Pcg64Mcg::seed_from_u64(seed);
        (0..n * INPUT_DIM)
            .map(|_| rng.random_range(-1.5..1.5))
            .collect()
    }

    fn predict(p: &Predictor, x: &[f32], n: usize, vd: usize) -> (Vec<f32>, Vec<f32>) {
        let (mut m, mut v) = (Vec::new(), Vec::new());
        p.predict_batch(x, n, vd, &mut PredictorScratch::default(), &mut m, &mut v);
        (m, v)
    }

    /// Largest |a − b| relative to the largest |b|.
    fn relative_gap(a: &[f32], b: &[f32]) -> f32 {
        assert_eq!(a.len(), b.len());
        let scale = b.iter().fold(0.0f32, |m, x| m.max(x.abs())).max(1e-12);
        a.iter()
            .zip(b)
            .fold(0.0f32, |m, (x, y)| m.max((x - y).abs()))
            / scale
    }

    #[test]
    fn the_portable_path_is_the_ensembles_own_prediction() {
        let e = random_ensemble(3, &[32, 32], 1);
        let x = inputs(17, 2);
        let (m, v) = predict(&Predictor::portable(&e), &x, 17, OUTPUT_DIM);
        let (mut em, mut ev) = (Vec::new(), Vec::new());
        e.predict_batch(&x, 17, &mut PredictScratch::default(), &mut em, &mut ev);
        assert_eq!(m, em);
        assert_eq!(v, ev);
        let (m3, v3) = predict(&Predictor::portable(&e), &x, 17, 3);
        assert_eq!(m3, em);
        let firsts: Vec<f32> = ev
            .chunks(OUTPUT_DIM)
            .flat_map(|r| r[..3].to_vec())
            .collect();
        assert_eq!(v3, firsts);
    }

    #[test]
    fn packed_f32_agrees_with_the_portable_path_for_every_tile_shape() {
        // Widths that leave partial panels (37 → 48 = 3 vectors, 70 → 80 = 64 + 16) and row
        // counts that leave every remainder of the 6-row tile.
        for (hidden, seed) in [(vec![128, 128, 128, 128], 3), (vec![37, 70, 5], 4)] {
            let e = random_ensemble(3, &hidden, seed);
            let fast = Predictor::new(&e, Precision::F32);
            let reference = Predictor::portable(&e);
            for n in [1, 2, 5, 6, 7, 11, 64, 301] {
                let x = inputs(n, n as u64);
                let (m, v) = predict(&fast, &x, n, OUTPUT_DIM);
                let (rm, rv) = predict(&reference, &x, n, OUTPUT_DIM);
                assert!(relative_gap(&m, &rm) < 1e-5, "{hidden:?} n={n}: means");
                assert!(relative_gap(&v, &rv) < 1e-4, "{hidden:?} n={n}: variances");
            }
        }
    }

    #[test]
    fn avx2_agrees_with_the_portable_path_and_gives_the_avx512_kernels_bits() {
        #[cfg(target_arch = "x86_64")]
        {
            let shapes = [(vec![128, 128, 128, 128], 13), (vec![37, 70, 5], 14)];
            for (hidden, seed) in shapes {
                let e = random_ensemble(3, &hidden, seed);
                let Some(avx2) = Predictor::avx2(&e) else {
                    eprintln!("skipped: this CPU has no AVX2 and FMA");
                    return;
                };
                assert_eq!(avx2.kernel_name(), "avx2-f32");
                assert_eq!(avx2.precision(), Precision::F32);
                let reference = Predictor::portable(&e);
                let best = Predictor::new(&e, Precision::F32);
                for n in [1, 2, 5, 6, 7, 11, 64, 301] {
                    let x = inputs(n, 100 + n as u64);
                    let (m, v) = predict(&avx2, &x, n, OUTPUT_DIM);
                    let (rm, rv) = predict(&reference, &x, n, OUTPUT_DIM);
                    assert!(relative_gap(&m, &rm) < 1e-5, "{hidden:?} n={n}: means");
                    assert!(relative_gap(&v, &rv) < 1e-4, "{hidden:?} n={n}: variances");
                    assert!(m.iter().chain(&v).all(|x| x.is_finite()));
                    // The same tile order as AVX-512's f32 kernels: the same bits where both run.
                    if best.kernel_name() == "avx512-f32" {
                        assert_eq!(predict(&best, &x, n, OUTPUT_DIM), (m, v), "n={n}");
                    }
                }
            }
        }
    }

    #[test]
    fn avx2_rows_in_blocks_give_each_rows_own_bits() {
        #[cfg(target_arch = "x86_64")]
        {
            let e = random_ensemble(3, &[128, 128, 128, 128], 21);
            let Some(avx2) = Predictor::avx2(&e) else {
                eprintln!("skipped: this CPU has no AVX2 and FMA");
                return;
            };
            // Across the row blocks' edges, with a short last block and a short last tile.
            let n = 2 * AVX2_ROW_BLOCK + 7;
            let x = inputs(n, 22);
            let (m, v) = predict(&avx2, &x, n, 3);
            for i in [
                0,
                5,
                6,
                AVX2_ROW_BLOCK - 1,
                AVX2_ROW_BLOCK,
                2 * AVX2_ROW_BLOCK,
                n - 1,
            ] {
                let one = &x[i * INPUT_DIM..(i + 1) * INPUT_DIM];
                let (mi, vi) = predict(&avx2, one, 1, 3);
                assert_eq!(
                    mi[..],
                    m[i * OUTPUT_DIM..(i + 1) * OUTPUT_DIM],
                    "row {i}: means"
                );
                assert_eq!(vi[..], v[i * 3..(i + 1) * 3], "row {i}: variances");
            }
        }
    }

    #[test]
    fn bf16_stays_close_to_f32_and_a_cpu_without_it_gets_f32() {
        let e = random_ensemble(3, &[128, 128, 128, 128], 5);
        let bf16 = Predictor::new(&e, Precision::Bf16);
        let f32p = Predictor::new(&e, Precision::F32);
        let n = 200;
        let x = inputs(n, 6);
        let (m, _) = predict(&bf16, &x, n, 3);
        let (rm, _) = predict(&f32p, &x, n, 3);
        if bf16.precision() == Precision::Bf16 {
            let gap = relative_gap(&m, &rm);
            assert!(gap > 0.0, "bf16 rounds somewhere");
            assert!(gap < 0.05, "bf16 within 5 % of the largest mean: {gap}");
        } else {
            assert_eq!(m, rm, "without AVX512-BF16 the bf16 request runs f32");
        }
    }

    #[test]
    fn both_bf16_kernels_stay_close_to_f32_and_amx_with_its_residual_weights_closer() {
        let e = random_ensemble(3, &[128, 128, 128, 128], 8);
        let amx = Predictor::build(&e, Precision::Bf16, true);
        let dot = Predictor::build(&e, Precision::Bf16, false);
        let f32p = Predictor::new(&e, Precision::F32);
        if amx.kernel_name() != "amx-bf16" || dot.kernel_name() != "avx512-bf16" {
            eprintln!(
                "skipped: this CPU runs {} and {}",
                amx.kernel_name(),
                dot.kernel_name()
            );
            return;
        }
        // Row counts below, at and across the AMX block of 32 rows.
        for n in [1, 31, 32, 33, 200] {
            let x = inputs(n, 9 + n as u64);
            let (rm, rv) = predict(&f32p, &x, n, 3);
            let (am, av) = predict(&amx, &x, n, 3);
            let (dm, _) = predict(&dot, &x, n, 3);
            let (ga, gd) = (relative_gap(&am, &rm), relative_gap(&dm, &rm));
            assert!(
                ga < 0.02 && gd < 0.05,
                "n={n}: means {ga} (AMX), {gd} (dot)"
            );
            assert!(relative_gap(&av, &rv) < 0.05, "n={n}: variances");
            if n == 200 {
                assert!(ga < gd, "residual weights: AMX {ga} against {gd}");
            }
        }
    }

    #[test]
    fn bf16_rounding_is_to_nearest_even() {
        #[cfg(target_arch = "x86_64")]
        {
            use avx512::{bf16_bits, bf16_to_f32};
            assert_eq!(bf16_to_f32(bf16_bits(1.0)), 1.0);
            assert_eq!(bf16_to_f32(bf16_bits(-2.5)), -2.5);
            // 1 + 2^-8 is half way between 1 and 1 + 2^-7: to even (1).
            assert_eq!(bf16_to_f32(bf16_bits(1.0 + 1.0 / 256.0)), 1.0);
            // Just above half way: up.
            assert_eq!(
                bf16_to_f32(bf16_bits(1.0 + 1.0 / 256.0 + 1.0 / 65536.0)),
                1.0 + 1.0 / 128.0
            );
        }
    }

    #[test]
    fn the_vectorisable_exp_and_soft_bounds_match_the_library_functions() {
        for i in -2000..=2000 {
            let x = i as f32 * 0.04;
            let (a, b) = (exp_f32(x), x.exp());
            assert!((a - b).abs() <= 3e-7 * b, "exp({x}): {a} vs {b}");
            for (lo, hi) in [(-10.0, 0.5), (-8.0, -1.0)] {
                let (a, b) = (
                    soft_bound_logvar_f32(x, lo, hi),
                    crate::network::soft_bound_logvar(x, lo, hi),
                );
                assert!(
                    (a - b).abs() < 2e-6 * b.abs().max(1.0),
                    "bound({x}): {a} vs {b}"
                );
            }
        }
        assert_eq!(exp_f32(-200.0), (-87.0f32).exp());
    }

    #[test]
    fn precision_parses_from_its_name() {
        assert_eq!("f32".parse::<Precision>(), Ok(Precision::F32));
        assert_eq!("bf16".parse::<Precision>(), Ok(Precision::Bf16));
        assert!("fp8".parse::<Precision>().is_err());
        assert_eq!(Precision::Bf16.to_string(), "bf16");
    }
}
