//! AVX-512 kernels of the packed network: one dense layer `relu(X · W + b)` at a time, the
//! weights packed once into column panels so that no operand is re-packed per call (the general
//! sgemm packed both operands on every product: 10 % of a cycle), the bias and ReLU fused into
//! the product's epilogue (no bias copy, no separate activation pass, no memset).
//!
//! Why by hand: the layers are small (13 or 128 inputs, 128 outputs, a few hundred rows per
//! thread) and called 5 × M times per rollout step; the well-kept GEMM crates (matrixmultiply,
//! gemm) are built for large products and re-pack both operands on every call, and none offers a
//! bf16 dot-product (AVX512-BF16) path with f32 accumulation.
//!
//! Register tile: 6 rows × 64 columns (24 zmm accumulators, 4 for the weights' row): per input
//! column 4 loads of weights, 6 broadcasts and 24 FMAs (or `vdpbf16ps`, two inputs at once), so
//! the FMA ports, not the loads, bound it.
//!
//! Every function here is `unsafe` for one reason: it must only be called on a CPU with the
//! features it enables (checked once, when the [`super::Predictor`] is built), with slices as
//! long as the shapes say (checked by the safe wrapper [`layer`]).

#![allow(unsafe_code)]

use std::arch::x86_64::*;

/// Rows per register tile.
pub(super) const MR: usize = 6;
/// Columns per weight panel (4 zmm of 16 lanes).
pub(super) const PANEL: usize = 64;

/// Whether this CPU runs the f32 kernels.
pub(super) fn has_f32() -> bool {
    is_x86_feature_detected!("avx512f")
}

/// Whether this CPU runs the bf16 kernels (AVX512-BF16's `vdpbf16ps`).
pub(super) fn has_bf16() -> bool {
    is_x86_feature_detected!("avx512f") && is_x86_feature_detected!("avx512bf16")
}

/// Input activations of a layer, row-major with a stride.
#[derive(Clone, Copy)]
pub(super) enum Input<'a> {
    /// f32.
    F32(&'a [f32]),
    /// bf16 bit patterns.
    Bf16(&'a [u16]),
}

/// Output activations of a layer.
pub(super) enum Output<'a> {
    /// f32.
    F32(&'a mut [f32]),
    /// bf16 bit patterns (round to nearest even).
    Bf16(&'a mut [u16]),
}

/// Packed weights of one layer.
#[derive(Debug, Clone, PartialEq)]
pub(super) enum Weights {
    /// Panel q (columns 64q..): `k_rows × w` f32 row-major (w = the panel's width).
    F32(Vec<f32>),
    /// Panel q: `k_rows / 2` rows of `w` pairs (W[2p][j], W[2p+1][j]) as bf16.
    Bf16(Vec<u16>),
}

/// One layer, packed: its weights in panels, bias and output width padded to 16 lanes with
/// zeros (so padded output columns are exactly 0 and the next layer may read them).
#[derive(Debug, Clone, PartialEq)]
pub(super) struct PackedLayer {
    /// Logical inputs.
    pub k: usize,
    /// Rows of packed weights: k (f32) or k rounded up to even (bf16).
    pub k_rows: usize,
    /// Output width padded to a multiple of 16.
    pub n_pad: usize,
    /// ReLU after the product.
    pub relu: bool,
    /// Bias, `n_pad`.
    pub bias: Vec<f32>,
    /// Weights.
    pub weights: Weights,
    /// Runs on AMX tiles ([`super::amx`]): bf16 weights of a shape in whole tiles, on a CPU
    /// and kernel that grant AMX.
    pub amx: bool,
    /// For AMX: what bf16 rounding left of each weight (W − bf16(W), in bf16, the same layout),
    /// multiplied as a second product so that the weights count to about 16 bits; the
    /// activations stay bf16.
    pub residual: Vec<u16>,
}

/// f32 → bf16 bits, round to nearest even (the rounding of `vcvtneps2bf16`).
pub(super) fn bf16_bits(x: f32) -> u16 {
    let b = x.to_bits();
    if x.is_nan() {
        return ((b >> 16) | 0x40) as u16;
    }
    ((b + 0x7fff + ((b >> 16) & 1)) >> 16) as u16
}

/// bf16 bits → f32 (exact).
#[cfg(test)]
pub(super) fn bf16_to_f32(b: u16) -> f32 {
    f32::from_bits((b as u32) << 16)
}

impl PackedLayer {
    /// Packs a row-major `inputs × outputs` weight matrix.
    pub fn pack(
        inputs: usize,
        outputs: usize,
        weight: &[f32],
        bias: &[f32],
        relu: bool,
        bf16: bool,
    ) -> Self {
        let n_pad = outputs.div_ceil(16) * 16;
        let k_rows = if bf16 { inputs.div_ceil(2) * 2 } else { inputs };
        let w_at = |p: usize, j: usize| {
            if p < inputs && j < outputs {
                weight[p * outputs + j]
            } else {
                0.0
            }
        };
        let split = |x: f32| {
            let hi = bf16_bits(x);
            let lo = bf16_bits(x - f32::from_bits((hi as u32) << 16));
            (hi, lo)
        };
        let (mut h, mut r) = (Vec::new(), Vec::new());
        if bf16 {
            h.reserve(k_rows * n_pad);
            r.reserve(k_rows * n_pad);
            for col0 in (0..n_pad).step_by(PANEL) {
                let w = PANEL.min(n_pad - col0);
                for p2 in 0..k_rows / 2 {
                    for j in col0..col0 + w {
                        for p in [2 * p2, 2 * p2 + 1] {
                            let (hi, lo) = split(w_at(p, j));
                            h.push(hi);
                            r.push(lo);
                        }
                    }
                }
            }
        }
        PackedLayer {
            k: inputs,
            k_rows,
            n_pad,
            relu,
            bias: super::padded_bias(bias, outputs, n_pad),
            weights: if bf16 {
                Weights::Bf16(h)
            } else {
                Weights::F32(super::f32_panels(inputs, outputs, weight, n_pad, PANEL))
            },
            amx: bf16 && super::amx::fits(inputs, n_pad) && super::amx::available(),
            residual: r,
        }
    }
}

/// Runs one layer on `rows` rows: `input` with stride `lda` (≥ k), `output` with stride
/// `n_pad`. Checks the lengths and the CPU features that the packed form needs.
///
/// Panics if a slice is shorter than the shapes (a bug in the caller, never data).
pub(super) fn layer(
    l: &PackedLayer,
    rows: usize,
    input: Input<'_>,
    lda: usize,
    output: Output<'_>,
) {
    let in_len = match input {
        Input::F32(a) => a.len(),
        Input::Bf16(a) => a.len(),
    };
    let out_len = match &output {
        Output::F32(c) => c.len(),
        Output::Bf16(c) => c.len(),
    };
    assert!(
        rows == 0 || (lda >= l.k_rows && in_len >= (rows - 1) * lda + l.k_rows),
        "layer input shorter than its shape"
    );
    assert!(
        out_len >= rows * l.n_pad,
        "layer output shorter than its shape"
    );
    if let Input::Bf16(_) = input {
        assert!(
            has_bf16() && matches!(l.weights, Weights::Bf16(_)),
            "bf16 layer without bf16"
        );
    } else {
        assert!(
            has_f32() && matches!(l.weights, Weights::F32(_)),
            "f32 layer without AVX-512"
        );
    }
    let ldc = l.n_pad;
    for col0 in (0..l.n_pad).step_by(PANEL) {
        let w = PANEL.min(l.n_pad - col0);
        let bias = &l.bias[col0..col0 + w];
        for i0 in (0..rows).step_by(MR) {
            let mr = MR.min(rows - i0);
            let out = match &output {
                Output::F32(c) => Out::F32(c[i0 * ldc + col0..].as_ptr() as *mut f32),
                Output::Bf16(c) => Out::Bf16(c[i0 * ldc + col0..].as_ptr() as *mut u16),
            };
            // SAFETY: the features were checked above; the panel holds k_rows × w weights at
            // offset k_rows × col0; rows i0..i0+mr of the input hold k_rows values from their
            // start (checked above); the output rows i0..i0+mr hold w values from col0 (checked
            // above, the output is exclusively borrowed and the pointer comes from it).
            unsafe {
                match (&l.weights, input) {
                    (Weights::F32(b), Input::F32(a)) => tile_f32_dispatch(
                        mr,
                        w / 16,
                        a[i0 * lda..].as_ptr(),
                        lda,
                        b[l.k_rows * col0..].as_ptr(),
                        l.k_rows,
                        bias.as_ptr(),
                        out,
                        ldc,
                        l.relu,
                    ),
                    (Weights::Bf16(b), Input::Bf16(a)) => tile_bf16_dispatch(
                        mr,
                        w / 16,
                        a[i0 * lda..].as_ptr(),
                        lda,
                        b[l.k_rows * col0..].as_ptr(),
                        l.k_rows / 2,
                        bias.as_ptr(),
                        out,
                        ldc,
                        l.relu,
                    ),
                    _ => unreachable!("input format checked against the weights above"),
                }
            }
        }
    }
}

/// Where a tile writes (the AMX epilogue's blocks too).
#[derive(Clone, Copy)]
pub(super) enum Out {
    F32(*mut f32),
    Bf16(*mut u16),
}

/// Applies ReLU to the tile (bias already in `acc`) and stores it.
#[target_feature(enable = "avx512f")]
#[inline]
pub(super) unsafe fn store_tile<const R: usize, const NV: usize>(
    acc: &[[__m512; NV]; R],
    out: Out,
    ldc: usize,
    relu: bool,
) {
    let zero = _mm512_setzero_ps();
    for (r, row) in acc.iter().enumerate() {
        for (v, x) in row.iter().enumerate() {
            let x = if relu { _mm512_max_ps(*x, zero) } else { *x };
            match out {
                Out::F32(c) => _mm512_storeu_ps(c.add(r * ldc + 16 * v), x),
                Out::Bf16(c) => {
                    _mm256_storeu_si256(c.add(r * ldc + 16 * v) as *mut __m256i, round_to_bf16(x))
                }
            }
        }
    }
}

/// 16 f32 to 16 bf16, round to nearest even as [`bf16_bits`] (finite values: a layer's
/// activations are finite products of finite weights).
#[target_feature(enable = "avx512f")]
#[inline]
fn round_to_bf16(x: __m512) -> __m256i {
    let b = _mm512_castps_si512(x);
    let lsb = _mm512_and_si512(_mm512_srli_epi32::<16>(b), _mm512_set1_epi32(1));
    let rounded = _mm512_add_epi32(_mm512_add_epi32(b, _mm512_set1_epi32(0x7fff)), lsb);
    _mm512_cvtepi32_epi16(_mm512_srli_epi32::<16>(rounded))
}

/// A tile of R rows, each the bias of its 16·NV columns (the accumulators' start).
#[target_feature(enable = "avx512f")]
#[inline]
unsafe fn bias_tile<const R: usize, const NV: usize>(bias: *const f32) -> [[__m512; NV]; R] {
    let mut row = [_mm512_setzero_ps(); NV];
    for (v, x) in row.iter_mut().enumerate() {
        *x = _mm512_loadu_ps(bias.add(16 * v));
    }
    [row; R]
}

/// One f32 tile: R rows × 16·NV columns over k inputs.
#[target_feature(enable = "avx512f")]
#[allow(clippy::too_many_arguments)]
unsafe fn tile_f32<const R: usize, const NV: usize>(
    a: *const f32,
    lda: usize,
    b: *const f32,
    k: usize,
    bias: *const f32,
    out: Out,
    ldc: usize,
    relu: bool,
) {
    let w = 16 * NV;
    let mut acc = bias_tile::<R, NV>(bias);
    for p in 0..k {
        let mut bv = [_mm512_setzero_ps(); NV];
        for (v, x) in bv.iter_mut().enumerate() {
            *x = _mm512_loadu_ps(b.add(p * w + 16 * v));
        }
        for (r, row) in acc.iter_mut().enumerate() {
            let av = _mm512_set1_ps(*a.add(r * lda + p));
            for v in 0..NV {
                row[v] = _mm512_fmadd_ps(av, bv[v], row[v]);
            }
        }
    }
    store_tile(&acc, out, ldc, relu);
}

/// One bf16 tile: R rows × 16·NV columns over 2·k2 inputs, f32 accumulation.
#[target_feature(enable = "avx512f,avx512bf16")]
#[allow(clippy::too_many_arguments)]
unsafe fn tile_bf16<const R: usize, const NV: usize>(
    a: *const u16,
    lda: usize,
    b: *const u16,
    k2: usize,
    bias: *const f32,
    out: Out,
    ldc: usize,
    relu: bool,
) {
    let w = 16 * NV;
    let mut acc = bias_tile::<R, NV>(bias);
    for p2 in 0..k2 {
        let mut bv = [_mm512_setzero_si512(); NV];
        for (v, x) in bv.iter_mut().enumerate() {
            *x = _mm512_loadu_si512(b.add(2 * (p2 * w + 16 * v)) as *const __m512i);
        }
        for (r, row) in acc.iter_mut().enumerate() {
            let pair = (a.add(r * lda + 2 * p2) as *const i32).read_unaligned();
            let av: __m512bh = std::mem::transmute(_mm512_set1_epi32(pair));
            for v in 0..NV {
                row[v] =
                    _mm512_dpbf16_ps(row[v], av, std::mem::transmute::<__m512i, __m512bh>(bv[v]));
            }
        }
    }
    store_tile(&acc, out, ldc, relu);
}

/// Picks the tile instantiation for (rows, vectors).
macro_rules! dispatch {
    ($name:ident, $tile:ident, $elem:ty) => {
        #[allow(clippy::too_many_arguments)]
        unsafe fn $name(
            rows: usize,
            nv: usize,
            a: *const $elem,
            lda: usize,
            b: *const $elem,
            k: usize,
            bias: *const f32,
            out: Out,
            ldc: usize,
            relu: bool,
        ) {
            macro_rules! by_nv {
                ($r:literal) => {
                    match nv {
                        1 => $tile::<$r, 1>(a, lda, b, k, bias, out, ldc, relu),
                        2 => $tile::<$r, 2>(a, lda, b, k, bias, out, ldc, relu),
                        3 => $tile::<$r, 3>(a, lda, b, k, bias, out, ldc, relu),
                        _ => $tile::<$r, 4>(a, lda, b, k, bias, out, ldc, relu),
                    }
                };
            }
            match rows {
                1 => by_nv!(1),
                2 => by_nv!(2),
                3 => by_nv!(3),
                4 => by_nv!(4),
                5 => by_nv!(5),
                _ => by_nv!(6),
            }
        }
    };
}

dispatch!(tile_f32_dispatch, tile_f32, f32);
dispatch!(tile_bf16_dispatch, tile_bf16, u16);
