//! bf16 operands of the matmul, packed from f32 matrices.
//!
//! TDPBF16PS (and the reference) multiply `A`, `m` rows of `kp` bf16 (`kp`
//! a multiple of 32), by `B`, `kp` rows of `np` bf16 (`np` a multiple of
//! 16). Both are stored as *pairs*: a `u32` holds two bf16 of consecutive
//! `k`, the lower `k` in the low half. `A` is `[m][lda]` pairs (row `i`,
//! pair `q` = `(A[i][2q], A[i][2q + 1])`), `B` is `[kp / 2][np]` pairs (pair
//! `p`, column `j` = `(B[2p][j], B[2p + 1][j])`). Padding is zero, so it
//! adds nothing to a sum.
//!
//! Every operand a training step needs is one of four packings of an f32
//! matrix already in memory: its rows as `A`, its transpose as `A`, itself
//! as `B`, its transpose as `B`. The two transposing ones have AVX-512 forms
//! in [`avx512`]; the plain loops here are the reference and the rest.

use crate::isa::{multiversion, Simd};
use core::ops::Range;

#[cfg(target_arch = "x86_64")]
mod avx512;

/// `k` rounded up to the matmul's K step (32 bf16 values).
pub const fn k_padded(k: usize) -> usize {
    k.div_ceil(32) * 32
}

/// Pairs that hold `k` values padded to the K step: a packed row's length.
pub const fn row_pairs(k: usize) -> usize {
    k_padded(k) / 2
}

/// `n` rounded up to a tile's 16 columns.
pub const fn n_padded(n: usize) -> usize {
    n.div_ceil(16) * 16
}

/// f32 to bf16, rounding to nearest even (finite inputs; training values are).
#[inline(always)]
pub fn to_bf16(x: f32) -> u16 {
    let b = x.to_bits();
    ((b + 0x7fff + ((b >> 16) & 1)) >> 16) as u16
}

/// bf16 to f32, exactly.
#[inline(always)]
pub fn from_bf16(h: u16) -> f32 {
    f32::from_bits((h as u32) << 16)
}

/// Two values as one pair: `lo` in the low half, `hi` in the high one.
#[inline(always)]
pub fn pair(lo: f32, hi: f32) -> u32 {
    to_bf16(lo) as u32 | (to_bf16(hi) as u32) << 16
}

/// The two values of a pair.
#[inline(always)]
pub fn unpair(p: u32) -> (f32, f32) {
    (from_bf16(p as u16), from_bf16((p >> 16) as u16))
}

multiversion! {
    /// `A` from the rows of `src` (`rows x cols`): row `r` is
    /// `src[r][..]` as `ld >= k_padded(cols) / 2` pairs.
    pub(crate) fn pack_rows(src: &[f32], rows: usize, cols: usize, dst: &mut [u32], ld: usize) {
        assert!(src.len() >= rows * cols && dst.len() >= rows * ld && 2 * ld >= cols);
        for (s, d) in src.chunks_exact(cols).zip(dst.chunks_exact_mut(ld)).take(rows) {
            let mut pairs = s.chunks_exact(2);
            for (d, p) in d.iter_mut().zip(&mut pairs) {
                *d = pair(p[0], p[1]);
            }
            let full = cols / 2;
            if let [last] = pairs.remainder() {
                d[full] = pair(*last, 0.0);
            }
            d[cols.div_ceil(2)..].fill(0);
        }
    }
}

multiversion! {
    /// `B` from `src` (`k x n`, row-major): pair `p`, column `j` is
    /// `(src[2p][j], src[2p + 1][j])`; `np` columns, `k_padded(k) / 2` pairs.
    pub(crate) fn pack_pairs(src: &[f32], k: usize, n: usize, dst: &mut [u32], np: usize) {
        let kp = k_padded(k);
        assert!(src.len() >= k * n && dst.len() >= kp / 2 * np && np >= n);
        let row = |r: usize| if r < k { &src[r * n..(r + 1) * n] } else { &src[..0] };
        for (p, d) in dst.chunks_exact_mut(np).take(kp / 2).enumerate() {
            let (a, b) = (row(2 * p), row(2 * p + 1));
            match (a.is_empty(), b.is_empty()) {
                (false, false) => {
                    for (d, (&a, &b)) in d.iter_mut().zip(a.iter().zip(b)) {
                        *d = pair(a, b);
                    }
                }
                (false, true) => {
                    for (d, &a) in d.iter_mut().zip(a) {
                        *d = pair(a, 0.0);
                    }
                }
                _ => d[..n].fill(0),
            }
            d[n..].fill(0);
        }
    }
}

/// `A` from the transpose of `src` (`rows x cols`): row `c` holds column
/// `c` of `src`, pair `q` = `(src[2q][c], src[2q + 1][c])`, in
/// `ld >= k_padded(rows) / 2` pairs.
pub(crate) fn pack_rows_transposed(
    simd: Simd,
    src: &[f32],
    rows: usize,
    cols: usize,
    dst: &mut [u32],
    ld: usize,
) {
    assert!(src.len() >= rows * cols && dst.len() >= cols * ld && 2 * ld >= rows);
    let done = fast::rows_transposed(simd, src, rows, cols, dst, ld);
    // The fast path packed src[0..done.rows][0..done.cols]; the rest here.
    let pairs = rows.div_ceil(2);
    rows_transposed_block(simd, src, rows, cols, dst, ld, 0..pairs, done.cols..cols);
    rows_transposed_block(
        simd,
        src,
        rows,
        cols,
        dst,
        ld,
        done.rows / 2..pairs,
        0..done.cols,
    );
    for d in dst.chunks_exact_mut(ld).take(cols) {
        d[pairs..].fill(0);
    }
}

multiversion! {
    /// [`pack_rows_transposed`] for pairs `q` of rows and the columns `c`.
    #[allow(clippy::too_many_arguments)]
    fn rows_transposed_block(src: &[f32], rows: usize, cols: usize, dst: &mut [u32], ld: usize, q: Range<usize>, c: Range<usize>) {
        for q in q {
            let lo = &src[2 * q * cols..(2 * q + 1) * cols];
            let hi = if 2 * q + 1 < rows { &src[(2 * q + 1) * cols..(2 * q + 2) * cols] } else { &src[..0] };
            for c in c.clone() {
                dst[c * ld + q] = pair(lo[c], hi.get(c).copied().unwrap_or(0.0));
            }
        }
    }
}

/// `B` from the transpose of `src` (`n x k`, row-major): pair `p`, column
/// `j` is `(src[j][2p], src[j][2p + 1])`; `np` columns, zero padding.
pub(crate) fn pack_pairs_transposed(
    simd: Simd,
    src: &[f32],
    n: usize,
    k: usize,
    dst: &mut [u32],
    np: usize,
) {
    let kp = k_padded(k);
    assert!(src.len() >= k * n && dst.len() >= kp / 2 * np && np >= n);
    let done = fast::pairs_transposed(simd, src, n, k, dst, np);
    pairs_transposed_block(simd, src, n, k, dst, np, done.rows..n, 0..kp / 2);
    pairs_transposed_block(
        simd,
        src,
        n,
        k,
        dst,
        np,
        0..done.rows,
        done.cols / 2..kp / 2,
    );
    for d in dst.chunks_exact_mut(np).take(kp / 2) {
        d[n..].fill(0);
    }
}

multiversion! {
    /// [`pack_pairs_transposed`] for rows `j` of `src` and pairs `p`.
    #[allow(clippy::too_many_arguments)]
    fn pairs_transposed_block(src: &[f32], _n: usize, k: usize, dst: &mut [u32], np: usize, j: Range<usize>, p: Range<usize>) {
        for j in j {
            let row = &src[j * k..(j + 1) * k];
            for p in p.clone() {
                let lo = row.get(2 * p).copied().unwrap_or(0.0);
                let hi = row.get(2 * p + 1).copied().unwrap_or(0.0);
                dst[p * np + j] = pair(lo, hi);
            }
        }
    }
}

/// How far a fast transposing packer got: it packed `src[0..rows][0..cols]`
/// (whole blocks), the portable code packs the rest.
#[derive(Debug, Clone, Copy)]
struct Done {
    rows: usize,
    cols: usize,
}

#[cfg(target_arch = "x86_64")]
mod fast {
    pub(super) use super::avx512::{pairs_transposed, rows_transposed};
}

#[cfg(not(target_arch = "x86_64"))]
mod fast {
    use super::{Done, Simd};
    pub(super) fn rows_transposed(
        _: Simd,
        _: &[f32],
        _: usize,
        _: usize,
        _: &mut [u32],
        _: usize,
    ) -> Done {
        Done { rows: 0, cols: 0 }
    }
    pub(super) fn pairs_transposed(
        _: Simd,
        _: &[f32],
        _: usize,
        _: usize,
        _: &mut [u32],
        _: usize,
    ) -> Done {
        Done { rows: 0, cols: 0 }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn matrix(rows: usize, cols: usize) -> Vec<f32> {
        (0..rows * cols)
            .map(|i| ((i * 7919 % 1009) as f32 - 504.0) / 100.0)
            .collect()
    }

    #[test]
    fn rounding_is_to_nearest_even() {
        assert_eq!(to_bf16(1.0), 0x3f80);
        // 1 + 2^-8 lies halfway between 1 and 1 + 2^-7: to even, 1.
        assert_eq!(to_bf16(f32::from_bits(0x3f80_8000)), 0x3f80);
        // 1 + 3 * 2^-8 is halfway between two odd/even neighbours: up to even.
        assert_eq!(to_bf16(f32::from_bits(0x3f81_8000)), 0x3f82);
        assert_eq!(to_bf16(f32::from_bits(0x3f80_8001)), 0x3f81);
        for x in [0.0f32, -2.5, 3.0e-20, 7.0e30] {
            assert!((from_bf16(to_bf16(x)) - x).abs() <= x.abs() / 256.0);
        }
        assert_eq!(unpair(pair(1.0, -2.0)), (1.0, -2.0));
    }

    /// Element `(r, c)` of a packed matrix of `ld` pairs per row.
    fn a_at(d: &[u32], ld: usize, r: usize, c: usize) -> f32 {
        let (lo, hi) = unpair(d[r * ld + c / 2]);
        if c.is_multiple_of(2) {
            lo
        } else {
            hi
        }
    }

    #[test]
    fn packings_hold_the_values_where_the_layout_says() {
        let shapes = [(1, 1), (5, 7), (33, 17), (64, 32), (70, 130)];
        for (s, (rows, cols)) in crate::testing::levels()
            .into_iter()
            .flat_map(|s| shapes.map(|shape| (s, shape)))
        {
            let src = matrix(rows, cols);
            let at = |r: usize, c: usize| from_bf16(to_bf16(src[r * cols + c]));

            let ld = k_padded(cols) / 2;
            let mut d = vec![7u32; rows * ld];
            pack_rows(s, &src, rows, cols, &mut d, ld);
            for r in 0..rows {
                for c in 0..2 * ld {
                    let want = if c < cols { at(r, c) } else { 0.0 };
                    assert_eq!(a_at(&d, ld, r, c), want, "{s:?} rows");
                }
            }

            let ld = k_padded(rows) / 2;
            let mut d = vec![7u32; cols * ld];
            pack_rows_transposed(s, &src, rows, cols, &mut d, ld);
            for c in 0..cols {
                for r in 0..2 * ld {
                    let want = if r < rows { at(r, c) } else { 0.0 };
                    assert_eq!(a_at(&d, ld, c, r), want, "{s:?} rows transposed");
                }
            }

            // src as k x n = rows x cols: B[kk][j] is pair kk / 2 of column j.
            let (kp, np) = (k_padded(rows), n_padded(cols));
            let mut d = vec![7u32; kp / 2 * np];
            pack_pairs(s, &src, rows, cols, &mut d, np);
            for kk in 0..kp {
                for j in 0..np {
                    let want = if kk < rows && j < cols {
                        at(kk, j)
                    } else {
                        0.0
                    };
                    let (lo, hi) = unpair(d[(kk / 2) * np + j]);
                    assert_eq!(if kk % 2 == 0 { lo } else { hi }, want, "{s:?} pairs");
                }
            }

            // src as n x k = rows x cols: B[kk][j] = src[j][kk].
            let (kp, np) = (k_padded(cols), n_padded(rows));
            let mut d = vec![7u32; kp / 2 * np];
            pack_pairs_transposed(s, &src, rows, cols, &mut d, np);
            for kk in 0..kp {
                for j in 0..np {
                    let want = if kk < cols && j < rows {
                        at(j, kk)
                    } else {
                        0.0
                    };
                    let (lo, hi) = unpair(d[(kk / 2) * np + j]);
                    assert_eq!(
                        if kk % 2 == 0 { lo } else { hi },
                        want,
                        "{s:?} pairs transposed"
                    );
                }
            }
        }
    }
}
