//! The bf16 hidden layers on AMX (Intel Advanced Matrix Extensions): `tdpbf16ps` multiplies a
//! 16 × 32 bf16 tile by a 32 × 16 one into a 16 × 16 f32 tile, 8192 multiply-adds per
//! instruction (this CPU's AVX512-BF16 `vdpbf16ps` measured no faster than f32 FMAs, so AMX is
//! what makes bf16 pay). The weights are the bf16 panels of [`super::avx512::PackedLayer`],
//! which are already in the pair-interleaved ("VNNI") layout the B tile wants.
//!
//! Why by hand: Rust's AMX intrinsics are unstable, and no well-kept crate runs AMX (candle and
//! the gemm crate use AVX-512 at most); the instructions are issued with `asm!`, each one
//! documented where it is.
//!
//! Blocking: 32 rows × 32 columns of output per step in four C tiles (tmm0–3), two A tiles
//! (tmm4–5, rows 0–15 and 16–31) and two B tiles (tmm6–7, columns 0–15 and 16–31), over the
//! inputs 32 at a time; the f32 tiles go to a 4 KB scratch and the AVX-512 epilogue adds the
//! bias, applies ReLU and writes f32 or bf16.

#![allow(unsafe_code)]

use super::avx512::{store_tile, Out, Output, PackedLayer, Weights, PANEL};
use std::arch::asm;
use std::arch::x86_64::*;
use std::sync::OnceLock;

/// Rows and columns of an output block, and inputs per tile product.
pub(super) const BLOCK: usize = 32;

/// Whether AMX-BF16 can run here: the CPU has AMX-TILE and AMX-BF16 (CPUID leaf 7) and the
/// kernel grants this process the tile data state (Linux `arch_prctl(ARCH_REQ_XCOMP_PERM)`,
/// requested once).
pub(super) fn available() -> bool {
    static GRANTED: OnceLock<bool> = OnceLock::new();
    *GRANTED.get_or_init(|| {
        // CPUID leaf 7 exists on every x86-64 CPU that has AVX-512 (checked below as well).
        let leaf7 = __cpuid_count(7, 0);
        let amx_bf16 = leaf7.edx & (1 << 22) != 0;
        let amx_tile = leaf7.edx & (1 << 24) != 0;
        super::avx512::has_f32() && amx_bf16 && amx_tile && request_tile_permission()
    })
}

#[cfg(target_os = "linux")]
fn request_tile_permission() -> bool {
    const ARCH_REQ_XCOMP_PERM: libc::c_long = 0x1023;
    const XFEATURE_XTILEDATA: libc::c_long = 18;
    // SAFETY: arch_prctl with ARCH_REQ_XCOMP_PERM takes two integers and touches no memory of
    // ours; it fails (non-zero) on kernels or CPUs without AMX.
    unsafe {
        libc::syscall(
            libc::SYS_arch_prctl,
            ARCH_REQ_XCOMP_PERM,
            XFEATURE_XTILEDATA,
        ) == 0
    }
}

#[cfg(not(target_os = "linux"))]
fn request_tile_permission() -> bool {
    false
}

/// Whether a layer's shape fits the tiles: inputs and padded outputs in whole blocks.
pub(super) fn fits(k: usize, n_pad: usize) -> bool {
    k.is_multiple_of(BLOCK) && n_pad.is_multiple_of(BLOCK) && k > 0
}

/// The tile configuration (palette 1): all eight tiles 16 rows × 64 bytes.
#[repr(C, align(64))]
struct TileConfig {
    palette: u8,
    start_row: u8,
    reserved: [u8; 14],
    colsb: [u16; 16],
    rows: [u8; 16],
}

const CONFIG: TileConfig = TileConfig {
    palette: 1,
    start_row: 0,
    reserved: [0; 14],
    colsb: [64, 64, 64, 64, 64, 64, 64, 64, 0, 0, 0, 0, 0, 0, 0, 0],
    rows: [16, 16, 16, 16, 16, 16, 16, 16, 0, 0, 0, 0, 0, 0, 0, 0],
};

/// Runs a bf16 layer on `rows` rows (a multiple of [`BLOCK`]; the caller pads with zero rows):
/// `input` bf16 with stride `lda`, `output` with stride `n_pad`.
///
/// Panics on a shape the caller should not have sent (lengths, a layer that does not fit, AMX
/// not available).
pub(super) fn layer(l: &PackedLayer, rows: usize, input: &[u16], lda: usize, output: Output<'_>) {
    let Weights::Bf16(w) = &l.weights else {
        panic!("AMX layer with f32 weights");
    };
    assert_eq!(
        w.len(),
        l.residual.len(),
        "AMX layer without its residual weights"
    );
    assert!(
        available() && fits(l.k, l.n_pad) && rows.is_multiple_of(BLOCK),
        "AMX layer shape"
    );
    assert!(
        rows == 0 || (lda >= l.k && input.len() >= (rows - 1) * lda + l.k),
        "AMX layer input shorter than its shape"
    );
    let out_len = match &output {
        Output::F32(c) => c.len(),
        Output::Bf16(c) => c.len(),
    };
    assert!(
        out_len >= rows * l.n_pad,
        "AMX layer output shorter than its shape"
    );
    let ldc = l.n_pad;
    let mut scratch = [0.0f32; BLOCK * BLOCK];
    // SAFETY: AMX and AVX-512 are available (asserted); every tile load reads 16 rows of 64
    // bytes inside the input (rows i0..i0+32 of k ≥ 32·(kk+1) values each, asserted) or inside
    // the panel (pair-rows 16·kk..16·kk+16 of the panel's w columns, columns c0..c0+32 ≤ w);
    // every store writes inside `scratch` (32 rows of 32 f32) or the output rows i0..i0+32,
    // columns j0..j0+32 ≤ n_pad (asserted).
    unsafe {
        asm!("ldtilecfg [{}]", in(reg) &CONFIG as *const TileConfig, options(nostack, readonly));
        for col0 in (0..l.n_pad).step_by(PANEL) {
            let pw = PANEL.min(l.n_pad - col0);
            let panel = w.as_ptr().add(l.k_rows * col0);
            let residual = l.residual.as_ptr().add(l.k_rows * col0);
            for c0 in (0..pw).step_by(BLOCK) {
                let bias = l.bias.as_ptr().add(col0 + c0);
                for i0 in (0..rows).step_by(BLOCK) {
                    block(
                        input.as_ptr().add(i0 * lda),
                        lda,
                        [panel.add(2 * c0), residual.add(2 * c0)],
                        pw,
                        l.k,
                        scratch.as_mut_ptr(),
                    );
                    let out = match &output {
                        Output::F32(c) => {
                            Out::F32(c.as_ptr().add(i0 * ldc + col0 + c0) as *mut f32)
                        }
                        Output::Bf16(c) => {
                            Out::Bf16(c.as_ptr().add(i0 * ldc + col0 + c0) as *mut u16)
                        }
                    };
                    epilogue(scratch.as_ptr(), bias, out, ldc, l.relu);
                }
            }
        }
        // Back to the initial tile state (cheaper context switches).
        asm!("tilerelease", options(nostack, nomem));
    }
}

/// 32 × 32 f32 products of 32 input rows (bf16, stride `lda` elements) and 32 pair-interleaved
/// weight columns (row stride `pw` pairs; the rounded weights and their residuals, summed) over
/// `k` inputs, into `c` (stride 32 f32).
#[inline]
unsafe fn block(
    a: *const u16,
    lda: usize,
    weights: [*const u16; 2],
    pw: usize,
    k: usize,
    c: *mut f32,
) {
    let a_stride = lda * 2;
    let b_stride = pw * 4;
    asm!(
        "tilezero tmm0",
        "tilezero tmm1",
        "tilezero tmm2",
        "tilezero tmm3",
        options(nostack, nomem)
    );
    for kk in 0..k / BLOCK {
        let a0 = a.add(kk * BLOCK);
        let a1 = a0.add(16 * lda);
        asm!(
            // A tiles: rows 0–15 and 16–31 of this block, inputs 32·kk..32·kk+32.
            "tileloadd tmm4, [{a0} + {sa}*1]",
            "tileloadd tmm5, [{a1} + {sa}*1]",
            a0 = in(reg) a0,
            a1 = in(reg) a1,
            sa = in(reg) a_stride,
            options(nostack, readonly)
        );
        for b in weights {
            let b0 = b.add(kk * 16 * pw * 2);
            let b1 = b0.add(32);
            asm!(
                // B tiles: the 16 pair-rows of these inputs, columns 0–15 and 16–31.
                "tileloadd tmm6, [{b0} + {sb}*1]",
                "tileloadd tmm7, [{b1} + {sb}*1]",
                // C += A · B for the four quarters.
                "tdpbf16ps tmm0, tmm4, tmm6",
                "tdpbf16ps tmm1, tmm4, tmm7",
                "tdpbf16ps tmm2, tmm5, tmm6",
                "tdpbf16ps tmm3, tmm5, tmm7",
                b0 = in(reg) b0,
                b1 = in(reg) b1,
                sb = in(reg) b_stride,
                options(nostack, readonly)
            );
        }
    }
    let row = BLOCK * 4;
    asm!(
        "tilestored [{c00} + {s}*1], tmm0",
        "tilestored [{c01} + {s}*1], tmm1",
        "tilestored [{c10} + {s}*1], tmm2",
        "tilestored [{c11} + {s}*1], tmm3",
        c00 = in(reg) c,
        c01 = in(reg) c.add(16),
        c10 = in(reg) c.add(16 * BLOCK),
        c11 = in(reg) c.add(16 * BLOCK + 16),
        s = in(reg) row,
        options(nostack)
    );
}

/// Bias, ReLU and the store of a 32 × 32 block from the scratch, through the f32 tiles' store.
#[target_feature(enable = "avx512f")]
unsafe fn epilogue(c: *const f32, bias: *const f32, out: Out, ldc: usize, relu: bool) {
    let b = [_mm512_loadu_ps(bias), _mm512_loadu_ps(bias.add(16))];
    let mut acc = [[_mm512_setzero_ps(); 2]; BLOCK];
    for (r, row) in acc.iter_mut().enumerate() {
        for (v, x) in row.iter_mut().enumerate() {
            *x = _mm512_add_ps(_mm512_loadu_ps(c.add(r * BLOCK + 16 * v)), b[v]);
        }
    }
    store_tile::<BLOCK, 2>(&acc, out, ldc, relu);
}
