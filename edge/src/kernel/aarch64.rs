//! aarch64 overrides of the native kernels, for the ARM cores robots compute
//! on (Jetson Orin, Raspberry Pi 5, i.MX 8 and 9, Neoverse servers):
//!
//! - [`linear_neon`]: the f32 matmul in 6 x 16 register tiles of NEON FMA,
//!   held to [`super::f32::linear_reference`] with the x86 FMA paths'
//!   tolerance (an FMA rounds once);
//! - [`matmul_sdot`]: the int8 matmul with SDOT (`dotprod`, ARMv8.2), four
//!   i8 x i8 products summed into each i32 lane;
//! - [`matmul_smmla`]: the int8 matmul with SMMLA (`i8mm`, ARMv8.6), a
//!   2 x 8 by 8 x 2 int8 block product per instruction.
//!
//! Both int8 matmuls multiply the activation's signed distance from the
//! zero point (`x - 128`, as the AVX2 path does), so their exact i32 sums are
//! the portable path's `acc - correction` and dequantize to the same bits
//! (a multiply then an add, never fused). NEON is part of every aarch64
//! Linux target, so the GELU and LayerNorm between the matmuls vectorize
//! with it as they are; SDOT and SMMLA are inline assembly, since their
//! intrinsics are not stable Rust.

use super::f32::{forward_with as forward_f32, panel, PANEL};
use super::int8::{forward_with as forward_int8, QLayer, QNet};
use crate::kernel::quant::{packed_index, padded_input, padded_output, GROUP_STRIDE};
use core::arch::aarch64::*;
use core::arch::asm;
use dpx_shared::manifest::{LayerShape, NetSpec};

/// Rows of one f32 tile: 6 rows x 4 vectors = 24 accumulators of the 32
/// registers, leaving the four weight vectors and the broadcast.
const ROWS: usize = 6;
/// Columns of one f32 tile, four 4-lane vectors: one weight panel.
const COLS: usize = PANEL;

/// [`super::f32::mlp_forward`] on the NEON matmul.
pub fn forward_neon(
    spec: &NetSpec,
    params: &[f32],
    input: &[f32],
    n: usize,
    out: &mut [f32],
    a: &mut [f32],
    b: &mut [f32],
) {
    forward_f32(linear_neon, spec, params, input, n, out, a, b)
}

/// `y[r] = x[r] @ W + b` for `n` rows, like [`super::f32::linear`]: for each
/// weight panel, every tile of up to 6 rows; a ragged last panel is summed
/// column by column in the same order.
pub fn linear_neon(layer: &LayerShape, params: &[f32], x: &[f32], n: usize, y: &mut [f32]) {
    let (iw, ow) = (layer.input, layer.output);
    // Bounds checked once here; the tiles index inside these slices.
    let (w, b) = (&params[layer.weights()], &params[layer.bias()]);
    let x = &x[..n * iw];
    let y = &mut y[..n * ow];
    for c0 in (0..ow).step_by(COLS) {
        let (start, cols) = panel(iw, ow, c0);
        let p = &w[start..start + iw * cols];
        if cols < COLS {
            for r in 0..n {
                for c in 0..cols {
                    let mut acc = 0f32;
                    for i in 0..iw {
                        acc += x[r * iw + i] * p[i * cols + c];
                    }
                    y[r * ow + c0 + c] = acc + b[c0 + c];
                }
            }
            continue;
        }
        let mut r0 = 0;
        while r0 < n {
            let rows = (n - r0).min(ROWS);
            // SAFETY: rows r0..r0 + rows are inside x and y, the panel's
            // iw x 16 weights inside p, columns c0..c0 + 16 inside b and y.
            unsafe {
                match rows {
                    6 => tile_f32::<6>(p, b, x, y, iw, ow, r0, c0),
                    5 => tile_f32::<5>(p, b, x, y, iw, ow, r0, c0),
                    4 => tile_f32::<4>(p, b, x, y, iw, ow, r0, c0),
                    3 => tile_f32::<3>(p, b, x, y, iw, ow, r0, c0),
                    2 => tile_f32::<2>(p, b, x, y, iw, ow, r0, c0),
                    _ => tile_f32::<1>(p, b, x, y, iw, ow, r0, c0),
                }
            }
            r0 += rows;
        }
    }
}

/// One `R x 16` tile of [`linear_neon`], on the whole panel `p`.
///
/// # Safety
/// Rows `r0..r0 + R` of `x` and `y`, `iw x 16` weights in `p` and columns
/// `c0..c0 + 16` of `b` and `y` must exist.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
unsafe fn tile_f32<const R: usize>(
    p: &[f32],
    b: &[f32],
    x: &[f32],
    y: &mut [f32],
    iw: usize,
    ow: usize,
    r0: usize,
    c0: usize,
) {
    unsafe {
        let mut acc = [[vdupq_n_f32(0.0); 4]; R];
        let (wp, xp) = (p.as_ptr(), x.as_ptr());
        for i in 0..iw {
            let row = wp.add(i * COLS);
            let wv = [0, 1, 2, 3].map(|v| vld1q_f32(row.add(4 * v)));
            for (r, acc) in acc.iter_mut().enumerate() {
                let a = *xp.add((r0 + r) * iw + i);
                for (acc, &wv) in acc.iter_mut().zip(&wv) {
                    *acc = vfmaq_n_f32(*acc, wv, a);
                }
            }
        }
        let bp = b.as_ptr().add(c0);
        for (r, acc) in acc.iter().enumerate() {
            let yp = y.as_mut_ptr().add((r0 + r) * ow + c0);
            for (v, &a) in acc.iter().enumerate() {
                vst1q_f32(yp.add(4 * v), vaddq_f32(a, vld1q_f32(bp.add(4 * v))));
            }
        }
    }
}

/// [`super::int8::forward`] on the SDOT matmul.
///
/// # Safety
/// The CPU must have `dotprod`; the slices must have the lengths
/// [`super::int8::forward`] checks.
#[target_feature(enable = "dotprod")]
pub unsafe fn forward_dotprod(
    net: &QNet,
    input: &[f32],
    n: usize,
    out: &mut [f32],
    act: &mut [u8],
    y: &mut [f32],
) {
    // SAFETY: same features as this function; lengths checked by the caller.
    forward_int8(
        |l, a, n, y| unsafe { matmul_sdot(l, a, n, y) },
        net,
        input,
        n,
        out,
        act,
        y,
    )
}

/// [`super::int8::forward`] on the SMMLA matmul.
///
/// # Safety
/// The CPU must have `i8mm`; the slices must have the lengths
/// [`super::int8::forward`] checks.
#[target_feature(enable = "i8mm")]
pub unsafe fn forward_i8mm(
    net: &QNet,
    input: &[f32],
    n: usize,
    out: &mut [f32],
    act: &mut [u8],
    y: &mut [f32],
) {
    // SAFETY: same features as this function; lengths checked by the caller.
    forward_int8(
        |l, a, n, y| unsafe { matmul_smmla(l, a, n, y) },
        net,
        input,
        n,
        out,
        act,
        y,
    )
}

/// Columns of one int8 strip: four vectors of four i32 sums.
const STRIP: usize = 16;
/// Rows of one SDOT tile: 4 rows x 4 vectors = 16 accumulators.
const SDOT_ROWS: usize = 4;

/// `acc[l] += dot(a[4l..4l + 4], b[4l..4l + 4])` in each i32 lane, signed.
#[target_feature(enable = "dotprod")]
#[inline]
unsafe fn sdot(acc: int32x4_t, a: int8x16_t, b: int8x16_t) -> int32x4_t {
    let mut acc = acc;
    // SAFETY: SDOT reads and writes registers only; the CPU has `dotprod`.
    unsafe {
        asm!("sdot {acc:v}.4s, {a:v}.16b, {b:v}.16b",
             acc = inout(vreg) acc, a = in(vreg) a, b = in(vreg) b,
             options(pure, nomem, nostack, preserves_flags));
    }
    acc
}

/// `acc += A B^T` on 2 x 2 i32 sums, `A` (`a`) and `B` (`b`) two rows of
/// eight i8 each; lanes `[a0 b0, a0 b1, a1 b0, a1 b1]`.
#[target_feature(enable = "i8mm")]
#[inline]
unsafe fn smmla(acc: int32x4_t, a: int8x16_t, b: int8x16_t) -> int32x4_t {
    let mut acc = acc;
    // SAFETY: SMMLA reads and writes registers only; the CPU has `i8mm`.
    unsafe {
        asm!("smmla {acc:v}.4s, {a:v}.16b, {b:v}.16b",
             acc = inout(vreg) acc, a = in(vreg) a, b = in(vreg) b,
             options(pure, nomem, nostack, preserves_flags));
    }
    acc
}

/// The activation bytes `x` as `x - 128`, signed (`x ^ 0x80`).
#[inline(always)]
fn centered(x: uint8x16_t) -> int8x16_t {
    // SAFETY: plain NEON, which every aarch64 target has.
    unsafe { vreinterpretq_s8_u8(veorq_u8(x, vdupq_n_u8(0x80))) }
}

/// `acc * out_scale + bias` of columns `c..c + 4`, into `dst`: the
/// dequantization of every int8 path, with the correction already out.
///
/// # Safety
/// Columns `c..c + 4` inside the layer's padded output, 4 writable floats
/// at `dst`.
#[inline(always)]
unsafe fn dequantize_4(l: &QLayer, acc: int32x4_t, c: usize, dst: *mut f32) {
    unsafe {
        let v = vmulq_f32(vcvtq_f32_s32(acc), vld1q_f32(l.out_scale.as_ptr().add(c)));
        vst1q_f32(dst, vaddq_f32(v, vld1q_f32(l.bias.as_ptr().add(c))));
    }
}

/// The int8 matmul of one layer on `n` packed u8 rows with SDOT: for each
/// 16-column half of a packed strip, every 4-row tile. The packed layout is
/// SDOT's: four consecutive columns' four inputs are one 16-byte vector,
/// dotted lane by lane with the row's four activations broadcast.
///
/// # Safety
/// The CPU must have `dotprod`.
#[target_feature(enable = "dotprod")]
pub(crate) unsafe fn matmul_sdot(l: &QLayer, act: &[u8], n: usize, y: &mut [f32]) {
    let (ip, op) = (padded_input(l.input), padded_output(l.output));
    assert!(act.len() >= n * ip && y.len() >= n * op && l.packed.len() >= ip * op);
    for c0 in (0..op).step_by(STRIP) {
        let mut r0 = 0;
        while r0 < n {
            let rows = (n - r0).min(SDOT_ROWS);
            // SAFETY: rows r0..r0 + rows and columns c0..c0 + 16 are inside
            // act, y and the packed weights (asserted above).
            unsafe {
                match rows {
                    4 => tile_sdot::<4>(l, act, y, ip, op, r0, c0),
                    3 => tile_sdot::<3>(l, act, y, ip, op, r0, c0),
                    2 => tile_sdot::<2>(l, act, y, ip, op, r0, c0),
                    _ => tile_sdot::<1>(l, act, y, ip, op, r0, c0),
                }
            }
            r0 += rows;
        }
    }
}

/// One `R x 16` tile of [`matmul_sdot`].
#[target_feature(enable = "dotprod")]
#[inline]
#[allow(clippy::too_many_arguments)]
unsafe fn tile_sdot<const R: usize>(
    l: &QLayer,
    act: &[u8],
    y: &mut [f32],
    ip: usize,
    op: usize,
    r0: usize,
    c0: usize,
) {
    unsafe {
        let mut acc = [[vdupq_n_s32(0); 4]; R];
        let (w, x) = (l.packed.as_ptr(), act.as_ptr().add(r0 * ip));
        for g in 0..ip / 4 {
            let wp = w.add(packed_index(ip, g, c0));
            let wv = [0, 1, 2, 3].map(|v| vld1q_s8(wp.add(16 * v)));
            for (r, acc) in acc.iter_mut().enumerate() {
                let quad = (x.add(r * ip + 4 * g) as *const u32).read_unaligned();
                let a = centered(vreinterpretq_u8_u32(vdupq_n_u32(quad)));
                for (acc, &wv) in acc.iter_mut().zip(&wv) {
                    *acc = sdot(*acc, wv, a);
                }
            }
        }
        for (r, acc) in acc.iter().enumerate() {
            let dst = y.as_mut_ptr().add((r0 + r) * op + c0);
            for (v, &a) in acc.iter().enumerate() {
                dequantize_4(l, a, c0 + 4 * v, dst.add(4 * v));
            }
        }
    }
}

/// The int8 matmul of one layer on `n` packed u8 rows with SMMLA: for each
/// 16-column strip, every pair of rows. SMMLA wants eight consecutive
/// inputs per column, which the packed layout keeps in two groups of four:
/// zipping the two groups' vectors gives them, two columns per vector. An
/// odd last group is paired with zero weights, an odd last row with a row
/// of zero-point activations, whose sums are not stored.
///
/// # Safety
/// The CPU must have `i8mm`.
#[target_feature(enable = "i8mm")]
pub(crate) unsafe fn matmul_smmla(l: &QLayer, act: &[u8], n: usize, y: &mut [f32]) {
    let (ip, op) = (padded_input(l.input), padded_output(l.output));
    assert!(act.len() >= n * ip && y.len() >= n * op && l.packed.len() >= ip * op);
    for c0 in (0..op).step_by(STRIP) {
        for r0 in (0..n).step_by(2) {
            // SAFETY: rows r0..min(r0 + 2, n) and columns c0..c0 + 16 are
            // inside act, y and the packed weights (asserted above).
            unsafe { tile_smmla(l, act, y, ip, op, r0, n - r0 >= 2, c0) };
        }
    }
}

/// One `2 x 16` tile of [`matmul_smmla`]; `pair` is whether row `r0 + 1`
/// exists.
#[target_feature(enable = "i8mm")]
#[inline]
#[allow(clippy::too_many_arguments)]
unsafe fn tile_smmla(
    l: &QLayer,
    act: &[u8],
    y: &mut [f32],
    ip: usize,
    op: usize,
    r0: usize,
    pair: bool,
    c0: usize,
) {
    unsafe {
        // acc[2v] holds columns c0 + 4v, +1 and acc[2v + 1] columns +2, +3,
        // each as [r0 c, r0 c+1, r1 c, r1 c+1].
        let mut acc = [vdupq_n_s32(0); 8];
        let groups = ip / 4;
        let w = l.packed.as_ptr();
        // Eight activation bytes of `row` from group g, the zero point past
        // its last group.
        let eight = |row: *const u8, g: usize| -> u64 {
            let lo = (row.add(4 * g) as *const u32).read_unaligned() as u64;
            let hi = if g + 1 < groups {
                (row.add(4 * g + 4) as *const u32).read_unaligned() as u64
            } else {
                0x8080_8080
            };
            lo | hi << 32
        };
        let row0 = act.as_ptr().add(r0 * ip);
        for g in (0..groups).step_by(2) {
            let first = eight(row0, g);
            let second = if pair {
                eight(row0.add(ip), g)
            } else {
                0x8080_8080_8080_8080
            };
            let a = centered(vreinterpretq_u8_u64(vcombine_u64(
                vcreate_u64(first),
                vcreate_u64(second),
            )));
            let lo = w.add(packed_index(ip, g, c0));
            for v in 0..4 {
                let here = vreinterpretq_s32_s8(vld1q_s8(lo.add(16 * v)));
                let next = if g + 1 < groups {
                    vreinterpretq_s32_s8(vld1q_s8(lo.add(GROUP_STRIDE + 16 * v)))
                } else {
                    vdupq_n_s32(0)
                };
                let (c01, c23) = (vzip1q_s32(here, next), vzip2q_s32(here, next));
                acc[2 * v] = smmla(acc[2 * v], a, vreinterpretq_s8_s32(c01));
                acc[2 * v + 1] = smmla(acc[2 * v + 1], a, vreinterpretq_s8_s32(c23));
            }
        }
        let dst0 = y.as_mut_ptr().add(r0 * op + c0);
        for v in 0..4 {
            let (a, b) = (
                vreinterpretq_s64_s32(acc[2 * v]),
                vreinterpretq_s64_s32(acc[2 * v + 1]),
            );
            let c = c0 + 4 * v;
            dequantize_4(
                l,
                vreinterpretq_s32_s64(vzip1q_s64(a, b)),
                c,
                dst0.add(4 * v),
            );
            if pair {
                let row1 = vreinterpretq_s32_s64(vzip2q_s64(a, b));
                dequantize_4(l, row1, c, dst0.add(op + 4 * v));
            }
        }
    }
}
