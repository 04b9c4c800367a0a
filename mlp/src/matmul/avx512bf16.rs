//! The bf16 matmul with VDPBF16PS (AVX-512 BF16: AMD Zen 4 and later, Intel
//! Cooper Lake and Sapphire Rapids): each f32 lane adds the two products of
//! a pair of bf16 to its sum, so one instruction is 32 multiply-adds. On
//! CPUs without AMX this is twice the f32 FMA rate.
//!
//! A register tile is up to 8 rows by 32 columns (16 accumulators); per pair
//! of K it loads two vectors of B and broadcasts one pair of A per row.

use super::Packed;
use core::arch::x86_64::*;

/// Rows of a register tile.
const ROWS: usize = 8;

/// `c = a b` (see [`super::bf16`]).
///
/// # Safety
/// The CPU must have AVX-512 F and BF16 (`Kernels::detect` checks); the
/// bounds are those [`super::bf16`] asserts.
#[target_feature(enable = "avx512f,avx512bf16")]
pub unsafe fn matmul(m: usize, n: usize, p: Packed<'_>, c: &mut [f32], ldc: usize) {
    let mut r0 = 0;
    while r0 < m {
        let rows = (m - r0).min(ROWS);
        let mut c0 = 0;
        while c0 < n {
            // SAFETY: rows r0..r0 + rows < m and columns c0..c0 + 32 of
            // the padded B (c0 + 16 when only one vector is left) are in
            // bounds; stores are masked to columns < n.
            unsafe {
                match (rows, c0 + 16 < n) {
                    (8, true) => tile::<8, 2>(r0, c0, n, p, c, ldc),
                    (8, false) => tile::<8, 1>(r0, c0, n, p, c, ldc),
                    (r, two) => {
                        for i in 0..r {
                            if two {
                                tile::<1, 2>(r0 + i, c0, n, p, c, ldc)
                            } else {
                                tile::<1, 1>(r0 + i, c0, n, p, c, ldc)
                            }
                        }
                    }
                }
            }
            c0 += 32;
        }
        r0 += rows;
    }
}

/// Rows `r0..r0 + R`, columns `c0..c0 + 16 V` (masked to `n`).
#[target_feature(enable = "avx512f,avx512bf16")]
#[inline]
unsafe fn tile<const R: usize, const V: usize>(
    r0: usize,
    c0: usize,
    n: usize,
    p: Packed<'_>,
    c: &mut [f32],
    ldc: usize,
) {
    let mut acc = [[_mm512_setzero_ps(); V]; R];
    let (a, b) = (p.a.as_ptr(), p.b.as_ptr());
    for q in 0..p.kp / 2 {
        let mut bv = [_mm512_setzero_si512(); V];
        for (v, bv) in bv.iter_mut().enumerate() {
            *bv = _mm512_loadu_si512(b.add(q * p.np + c0 + 16 * v) as *const __m512i);
        }
        for (r, acc) in acc.iter_mut().enumerate() {
            let pair = _mm512_set1_epi32(*a.add((r0 + r) * p.lda + q) as i32);
            for (acc, &bv) in acc.iter_mut().zip(&bv) {
                *acc = _mm512_dpbf16_ps(
                    *acc,
                    core::mem::transmute::<__m512i, __m512bh>(pair),
                    core::mem::transmute::<__m512i, __m512bh>(bv),
                );
            }
        }
    }
    for (r, acc) in acc.iter().enumerate() {
        for (v, &sum) in acc.iter().enumerate() {
            let col = c0 + 16 * v;
            if col >= n {
                continue;
            }
            let mask: __mmask16 = if n - col >= 16 {
                0xffff
            } else {
                (1u16 << (n - col)) - 1
            };
            _mm512_mask_storeu_ps(c.as_mut_ptr().add((r0 + r) * ldc + col), mask, sum);
        }
    }
}
