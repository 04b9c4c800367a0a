//! AVX-512 forms of the two transposing packers, whose portable loops store
//! one bf16 at a time across rows: here 16 rows of 16 pairs (u32) are made
//! in registers, transposed as a 16 x 16 u32 block and stored as 16 rows of
//! 64 bytes. Whole blocks only; the callers finish the edges with the
//! portable code.

use super::{Done, Simd};
use core::arch::x86_64::*;

/// `x` rounded to bf16 (nearest even), the result in each lane's high 16 bits.
#[inline(always)]
unsafe fn round_high(x: __m512) -> __m512i {
    let b = _mm512_castps_si512(x);
    let odd = _mm512_and_si512(_mm512_srli_epi32(b, 16), _mm512_set1_epi32(1));
    _mm512_add_epi32(b, _mm512_add_epi32(odd, _mm512_set1_epi32(0x7fff)))
}

/// 16 pairs: `a`'s lanes in the low halves, `b`'s in the high ones.
#[inline(always)]
unsafe fn pairs(a: __m512, b: __m512) -> __m512i {
    let lo = _mm512_srli_epi32(round_high(a), 16);
    let hi = _mm512_and_si512(round_high(b), _mm512_set1_epi32(0xffff_0000u32 as i32));
    _mm512_or_si512(lo, hi)
}

/// 32 consecutive values as 16 pairs of neighbours.
#[inline(always)]
unsafe fn neighbours(v0: __m512, v1: __m512) -> __m512i {
    let lo = _mm512_cvtepi32_epi16(_mm512_srli_epi32(round_high(v0), 16));
    let hi = _mm512_cvtepi32_epi16(_mm512_srli_epi32(round_high(v1), 16));
    _mm512_inserti64x4(_mm512_castsi256_si512(lo), hi, 1)
}

/// Transposes a 16 x 16 block of u32 held one row per register.
#[inline(always)]
unsafe fn transpose(r: &mut [__m512i; 16]) {
    let mut a = [_mm512_setzero_si512(); 16];
    for k in 0..8 {
        a[2 * k] = _mm512_unpacklo_epi32(r[2 * k], r[2 * k + 1]);
        a[2 * k + 1] = _mm512_unpackhi_epi32(r[2 * k], r[2 * k + 1]);
    }
    // b[4k + m], 128-bit lane j: rows 4k..4k + 4 of column 4j + m.
    let mut b = [_mm512_setzero_si512(); 16];
    for k in 0..4 {
        b[4 * k] = _mm512_unpacklo_epi64(a[4 * k], a[4 * k + 2]);
        b[4 * k + 1] = _mm512_unpackhi_epi64(a[4 * k], a[4 * k + 2]);
        b[4 * k + 2] = _mm512_unpacklo_epi64(a[4 * k + 1], a[4 * k + 3]);
        b[4 * k + 3] = _mm512_unpackhi_epi64(a[4 * k + 1], a[4 * k + 3]);
    }
    for m in 0..4 {
        let c1 = _mm512_shuffle_i32x4::<0x88>(b[m], b[4 + m]);
        let c2 = _mm512_shuffle_i32x4::<0xdd>(b[m], b[4 + m]);
        let d1 = _mm512_shuffle_i32x4::<0x88>(b[8 + m], b[12 + m]);
        let d2 = _mm512_shuffle_i32x4::<0xdd>(b[8 + m], b[12 + m]);
        r[m] = _mm512_shuffle_i32x4::<0x88>(c1, d1);
        r[4 + m] = _mm512_shuffle_i32x4::<0x88>(c2, d2);
        r[8 + m] = _mm512_shuffle_i32x4::<0xdd>(c1, d1);
        r[12 + m] = _mm512_shuffle_i32x4::<0xdd>(c2, d2);
    }
}

/// `dst[c][r] = src[r][c]` (see `pack_rows_transposed`) for whole blocks of
/// 32 rows and 16 columns: a pair is rows 2q and 2q + 1 of one column.
pub(super) fn rows_transposed(
    simd: Simd,
    src: &[f32],
    rows: usize,
    cols: usize,
    dst: &mut [u32],
    ld: usize,
) -> Done {
    let done = Done {
        rows: rows / 32 * 32,
        cols: cols / 16 * 16,
    };
    if simd != Simd::Avx512 || done.rows == 0 || done.cols == 0 {
        return Done { rows: 0, cols: 0 };
    }
    // SAFETY: Simd::Avx512 is only detected on CPUs with AVX-512 F/BW/VL;
    // loads read rows < done.rows, columns < done.cols of src; stores write
    // rows < done.cols of dst, pairs < done.rows / 2 <= ld (the caller's
    // asserts bound both slices).
    unsafe { rows_transposed_avx512(src, cols, dst, ld, done) };
    done
}

#[target_feature(enable = "avx512f,avx512bw,avx512vl")]
unsafe fn rows_transposed_avx512(src: &[f32], cols: usize, dst: &mut [u32], ld: usize, done: Done) {
    let (s, d) = (src.as_ptr(), dst.as_mut_ptr());
    let mut r = [_mm512_setzero_si512(); 16];
    for r0 in (0..done.rows).step_by(32) {
        for c0 in (0..done.cols).step_by(16) {
            for (q, reg) in r.iter_mut().enumerate() {
                let row = s.add((r0 + 2 * q) * cols + c0);
                *reg = pairs(_mm512_loadu_ps(row), _mm512_loadu_ps(row.add(cols)));
            }
            transpose(&mut r);
            for (c, reg) in r.iter().enumerate() {
                _mm512_storeu_si512(d.add((c0 + c) * ld + r0 / 2) as *mut __m512i, *reg);
            }
        }
    }
}

/// `dst[p][j] = (src[j][2p], src[j][2p + 1])` (see `pack_pairs_transposed`)
/// for whole blocks of 16 rows of `src` and 32 of its columns.
pub(super) fn pairs_transposed(
    simd: Simd,
    src: &[f32],
    n: usize,
    k: usize,
    dst: &mut [u32],
    np: usize,
) -> Done {
    let done = Done {
        rows: n / 16 * 16,
        cols: k / 32 * 32,
    };
    if simd != Simd::Avx512 || done.rows == 0 || done.cols == 0 {
        return Done { rows: 0, cols: 0 };
    }
    // SAFETY: as in rows_transposed; loads read rows < done.rows, columns
    // < done.cols of src, stores write pairs < done.cols / 2, columns
    // < done.rows <= np of dst.
    unsafe { pairs_transposed_avx512(src, k, dst, np, done) };
    done
}

#[target_feature(enable = "avx512f,avx512bw,avx512vl")]
unsafe fn pairs_transposed_avx512(src: &[f32], k: usize, dst: &mut [u32], np: usize, done: Done) {
    let (s, d) = (src.as_ptr(), dst.as_mut_ptr());
    let mut r = [_mm512_setzero_si512(); 16];
    for j0 in (0..done.rows).step_by(16) {
        for k0 in (0..done.cols).step_by(32) {
            for (j, reg) in r.iter_mut().enumerate() {
                let row = s.add((j0 + j) * k + k0);
                *reg = neighbours(_mm512_loadu_ps(row), _mm512_loadu_ps(row.add(16)));
            }
            transpose(&mut r);
            for (m, reg) in r.iter().enumerate() {
                let p = k0 / 2 + m;
                _mm512_storeu_si512(d.add(p * np + j0) as *mut __m512i, *reg);
            }
        }
    }
}
