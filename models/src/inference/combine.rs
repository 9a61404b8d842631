//! Eq 3.4–3.5 over the packed members' output rows: the ensemble's mean and variances, the
//! last step of every packed kernel ([`super::avx512`], [`super::avx2`]). Safe code written so
//! that its loops over a row's 16 lanes vectorise; it is compiled once for each instruction set
//! it runs on, and performs the same operations in the same order on each (Rust contracts no
//! multiply and add into an FMA), so every instruction set gives the same bits.
//!
//! The one `unsafe` here is calling those compilations, each only after checking that the CPU
//! has its instruction set.

#![allow(unsafe_code)]

use crate::dataset::OUTPUT_DIM;
use crate::ensemble::Ensemble;

/// Lanes of an output row: mean (0–5), raw log-variance (6–11), padding.
const LANES: usize = 16;

/// What Eq 3.4–3.5 need per lane of an output row, built once per ensemble: the output scale
/// and shift of the mean lanes, the squared scale of the log-variance lanes, each member's
/// log-variance bounds (dummy finite bounds on the other lanes).
#[derive(Debug, Clone, PartialEq)]
pub(super) struct Combine {
    scale: [f32; LANES],
    shift: [f32; LANES],
    scale_sq: [f32; LANES],
    bounds: Vec<([f32; LANES], [f32; LANES])>,
}

impl Combine {
    pub(super) fn new(e: &Ensemble) -> Self {
        let d = OUTPUT_DIM;
        let mut scale = [0.0f32; LANES];
        let mut shift = [0.0f32; LANES];
        let mut scale_sq = [0.0f32; LANES];
        for j in 0..d {
            scale[j] = e.output_norm.std[j];
            shift[j] = e.output_norm.mean[j];
            scale_sq[d + j] = e.output_norm.std[j] * e.output_norm.std[j];
        }
        let bounds = e
            .members
            .iter()
            .map(|m| {
                let (mut lo, mut hi) = ([-10.0f32; LANES], [0.5f32; LANES]);
                lo[d..2 * d].copy_from_slice(&m.min_logvar[..d]);
                hi[d..2 * d].copy_from_slice(&m.max_logvar[..d]);
                (lo, hi)
            })
            .collect();
        Combine {
            scale,
            shift,
            scale_sq,
            bounds,
        }
    }

    /// Eq 3.4–3.5 over the members' output rows (`outs[m]`: rows × 16 lanes, the output
    /// layer's padded width): the ensemble mean (n × OUTPUT_DIM) and the variances of the first
    /// `vd` outputs (n × vd), physical units. One row is one 16-lane vector: the loops over its
    /// lanes vectorise under AVX-512 and AVX2.
    pub(super) fn run(
        &self,
        outs: &[Vec<f32>],
        n: usize,
        vd: usize,
        mean: &mut Vec<f32>,
        variance: &mut Vec<f32>,
    ) {
        assert!(
            outs.len() == self.bounds.len() && outs.iter().all(|o| o.len() >= n * LANES),
            "combine: member outputs shorter than their shape"
        );
        let d = OUTPUT_DIM;
        mean.clear();
        variance.clear();
        mean.resize(n * d, 0.0);
        variance.resize(n * vd, 0.0);
        let vd = vd.min(d);
        if super::avx512::has_f32() {
            // SAFETY: AVX-512F checked just above; the body is safe code.
            unsafe { self.rows_avx512(outs, n, vd, mean, variance) }
        } else if super::avx2::has_f32() {
            // SAFETY: AVX2 and FMA checked just above; the body is safe code.
            unsafe { self.rows_avx2(outs, n, vd, mean, variance) }
        } else {
            self.rows(outs, n, vd, mean, variance)
        }
    }

    /// [`rows`](Self::rows) compiled for AVX-512.
    #[target_feature(enable = "avx512f")]
    fn rows_avx512(
        &self,
        outs: &[Vec<f32>],
        n: usize,
        vd: usize,
        mean: &mut [f32],
        variance: &mut [f32],
    ) {
        self.rows(outs, n, vd, mean, variance)
    }

    /// [`rows`](Self::rows) compiled for AVX2 and FMA.
    #[target_feature(enable = "avx2,fma")]
    fn rows_avx2(
        &self,
        outs: &[Vec<f32>],
        n: usize,
        vd: usize,
        mean: &mut [f32],
        variance: &mut [f32],
    ) {
        self.rows(outs, n, vd, mean, variance)
    }

    #[inline(always)]
    fn rows(&self, outs: &[Vec<f32>], n: usize, vd: usize, mean: &mut [f32], variance: &mut [f32]) {
        let d = OUTPUT_DIM;
        let mm = outs.len() as f32;
        // The means: one 16-lane vector per row (the output layer's padded width).
        for i in 0..n {
            let mut sum = [0.0f32; LANES];
            for o in outs {
                let row = &o[i * LANES..(i + 1) * LANES];
                for l in 0..LANES {
                    sum[l] += row[l] * self.scale[l] + self.shift[l];
                }
            }
            for j in 0..d {
                mean[i * d + j] = sum[j] / mm;
            }
        }
        // The variances of the first `vd` outputs, 16 rows at a time in one vector per output:
        // the soft bounds and the exponential (the costly part) run on the lanes that are
        // used, not on all 16 of a row (the rollout asks for 3 of the 6 variances). The same
        // operations in the same order per value as a row at a time, so the same bits.
        const BLOCK: usize = LANES;
        for i0 in (0..n).step_by(BLOCK) {
            let here = (n - i0).min(BLOCK);
            for j in 0..vd {
                let (scale, shift, scale_sq) = (self.scale[j], self.shift[j], self.scale_sq[d + j]);
                let mut sum_sq = [0.0f32; BLOCK];
                for (o, (lo, hi)) in outs.iter().zip(&self.bounds) {
                    let (mut raw, mut mu) = ([0.0f32; BLOCK], [0.0f32; BLOCK]);
                    for r in 0..here {
                        let row = &o[(i0 + r) * LANES..(i0 + r + 1) * LANES];
                        raw[r] = row[d + j];
                        mu[r] = row[j] * scale + shift;
                    }
                    let (lo, hi) = (lo[d + j], hi[d + j]);
                    for r in 0..BLOCK {
                        let lv = super::soft_bound_logvar_f32(raw[r], lo, hi);
                        sum_sq[r] += super::exp_f32(lv) * scale_sq + mu[r] * mu[r];
                    }
                }
                for r in 0..here {
                    let m = mean[(i0 + r) * d + j];
                    variance[(i0 + r) * vd + j] = (sum_sq[r] / mm - m * m).max(0.0);
                }
            }
        }
    }
}
