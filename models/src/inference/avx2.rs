//! AVX2 + FMA kernels of the packed network, for CPUs without AVX-512 (AMD before Zen 4, Intel
//! desktops and laptops before Ice Lake, many a lab PC): one dense layer `relu(X · W + b)` at a
//! time, as [`super::avx512`] does it, in 8-lane registers. The weights are packed once into
//! panels of 16 columns, the bias and ReLU are fused into the product's epilogue.
//!
//! Why by hand: matrixmultiply, the portable path, re-packs both operands on every call and adds
//! bias and ReLU in separate passes; at these small shapes that costs a third of its time.
//!
//! Register tile: 6 rows × 16 columns (12 ymm accumulators, 2 for the weights' row, 1
//! broadcast). Each output starts at its bias and takes one FMA per input in input order,
//! exactly as the AVX-512 tile does, so both kernels give the same bits.
//!
//! Every function here is `unsafe` for one reason: it must only be called on a CPU with AVX2 and
//! FMA (checked once, when the [`super::Predictor`] is built, and again in [`layer`]), with
//! slices as long as the shapes say (checked by [`layer`]).

#![allow(unsafe_code)]

use std::arch::x86_64::*;

/// Rows per register tile.
const MR: usize = 6;
/// Columns per weight panel (2 ymm of 8 lanes).
const PANEL: usize = 16;

/// Whether this CPU runs these kernels.
pub(super) fn has_f32() -> bool {
    is_x86_feature_detected!("avx2") && is_x86_feature_detected!("fma")
}

/// One layer, packed: its weights in panels of [`PANEL`] columns, bias and output width padded
/// to 16 lanes with zeros (so padded output columns are exactly 0 and the next layer may read
/// them, and the output layer's row is the 16 lanes [`super::combine::Combine`] reads).
#[derive(Debug, Clone, PartialEq)]
pub(super) struct PackedLayer {
    /// Inputs.
    pub k: usize,
    /// Output width padded to a multiple of 16.
    pub n_pad: usize,
    /// ReLU after the product.
    pub relu: bool,
    /// Bias, `n_pad`.
    pub bias: Vec<f32>,
    /// Panel q (columns 16q..16q + 16): `k × 16` row-major.
    pub weights: Vec<f32>,
}

impl PackedLayer {
    /// Packs a row-major `inputs × outputs` weight matrix.
    pub fn pack(inputs: usize, outputs: usize, weight: &[f32], bias: &[f32], relu: bool) -> Self {
        let n_pad = outputs.div_ceil(16) * 16;
        PackedLayer {
            k: inputs,
            n_pad,
            relu,
            bias: super::padded_bias(bias, outputs, n_pad),
            weights: super::f32_panels(inputs, outputs, weight, n_pad, PANEL),
        }
    }
}

/// Runs one layer on `rows` rows: `input` with stride `lda` (≥ k), `output` with stride `n_pad`.
///
/// Panics if a slice is shorter than the shapes or the CPU lacks AVX2 or FMA (a bug in the
/// caller, never data).
pub(super) fn layer(l: &PackedLayer, rows: usize, input: &[f32], lda: usize, output: &mut [f32]) {
    assert!(
        rows == 0 || (lda >= l.k && input.len() >= (rows - 1) * lda + l.k),
        "layer input shorter than its shape"
    );
    assert!(
        output.len() >= rows * l.n_pad,
        "layer output shorter than its shape"
    );
    assert!(
        l.weights.len() >= l.k * l.n_pad && l.bias.len() >= l.n_pad,
        "packed layer shorter than its shape"
    );
    assert!(has_f32(), "f32 layer without AVX2 and FMA");
    let ldc = l.n_pad;
    for col0 in (0..l.n_pad).step_by(PANEL) {
        for i0 in (0..rows).step_by(MR) {
            let mr = MR.min(rows - i0);
            // SAFETY: AVX2 and FMA were checked above; the panel holds k × 16 weights at offset
            // k × col0 and the bias 16 values at col0 (n_pad is a multiple of 16, lengths
            // checked above); rows i0..i0+mr of the input hold k values from their start, and
            // the output rows i0..i0+mr hold 16 values from col0 (checked above; the output is
            // exclusively borrowed and the pointer comes from it).
            unsafe {
                tile_dispatch(
                    mr,
                    input[i0 * lda..].as_ptr(),
                    lda,
                    l.weights[l.k * col0..].as_ptr(),
                    l.k,
                    l.bias[col0..].as_ptr(),
                    output[i0 * ldc + col0..].as_mut_ptr(),
                    ldc,
                    l.relu,
                )
            }
        }
    }
}

/// One tile: R rows × 16 columns over k inputs, from the bias, ReLU'd if asked, stored.
///
/// The rows' start pointers are computed once and the inputs are taken four at a time, so the
/// loop's body is the 2 weight loads, R broadcasts and 2R FMAs of each input with no address
/// arithmetic between them (the FMAs still run in input order: the same bits as one at a time).
#[target_feature(enable = "avx2,fma")]
#[allow(clippy::too_many_arguments)]
unsafe fn tile<const R: usize>(
    a: *const f32,
    lda: usize,
    b: *const f32,
    k: usize,
    bias: *const f32,
    c: *mut f32,
    ldc: usize,
    relu: bool,
) {
    /// Inputs per unrolled step.
    const U: usize = 4;
    let start = [_mm256_loadu_ps(bias), _mm256_loadu_ps(bias.add(8))];
    let mut acc = [start; R];
    let rows: [*const f32; R] = std::array::from_fn(|r| a.add(r * lda));
    let mut step = |p: usize, w: *const f32| {
        let b0 = _mm256_loadu_ps(w);
        let b1 = _mm256_loadu_ps(w.add(8));
        for (row, ptr) in acc.iter_mut().zip(rows.iter()) {
            let av = _mm256_broadcast_ss(&*ptr.add(p));
            row[0] = _mm256_fmadd_ps(av, b0, row[0]);
            row[1] = _mm256_fmadd_ps(av, b1, row[1]);
        }
    };
    let mut p = 0;
    while p + U <= k {
        for u in 0..U {
            step(p + u, b.add((p + u) * PANEL));
        }
        p += U;
    }
    while p < k {
        step(p, b.add(p * PANEL));
        p += 1;
    }
    let zero = _mm256_setzero_ps();
    for (r, row) in acc.iter().enumerate() {
        for (v, x) in row.iter().enumerate() {
            let x = if relu { _mm256_max_ps(*x, zero) } else { *x };
            _mm256_storeu_ps(c.add(r * ldc + 8 * v), x);
        }
    }
}

/// Picks the tile instantiation for the rows left.
#[allow(clippy::too_many_arguments)]
unsafe fn tile_dispatch(
    rows: usize,
    a: *const f32,
    lda: usize,
    b: *const f32,
    k: usize,
    bias: *const f32,
    c: *mut f32,
    ldc: usize,
    relu: bool,
) {
    match rows {
        1 => tile::<1>(a, lda, b, k, bias, c, ldc, relu),
        2 => tile::<2>(a, lda, b, k, bias, c, ldc, relu),
        3 => tile::<3>(a, lda, b, k, bias, c, ldc, relu),
        4 => tile::<4>(a, lda, b, k, bias, c, ldc, relu),
        5 => tile::<5>(a, lda, b, k, bias, c, ldc, relu),
        _ => tile::<6>(a, lda, b, k, bias, c, ldc, relu),
    }
}
