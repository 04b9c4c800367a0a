//! bf16 operands of the matmul, packed from f32 matrices.
//!
//! TDPBF16PS (and the reference) multiply a row-major `A` (`m` rows of `kp`
//! bf16, `kp` a multiple of 32) by a `B` stored as pairs: `[kp / 2][np][2]`,
//! the two values of consecutive `k` side by side for each column (`np` a
//! multiple of 16). Padding is zero, so it adds nothing to a sum. Every
//! operand a training step needs is one of four packings of an f32 matrix
//! that is already in memory: its rows, its transpose's rows, its pairs, or
//! its transpose's pairs.

use crate::isa::multiversion;

/// `k` rounded up to the matmul's K step (32 bf16 values).
pub const fn k_padded(k: usize) -> usize {
    k.div_ceil(32) * 32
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

multiversion! {
    /// `A` from the rows of `src` (`rows x cols`): `dst[r][c]`, rows of `ld`
    /// (`>= k_padded(cols)`), zero beyond `cols`.
    pub(crate) fn pack_rows(src: &[f32], rows: usize, cols: usize, dst: &mut [u16], ld: usize) {
        assert!(src.len() >= rows * cols && dst.len() >= rows * ld && ld >= cols);
        for (s, d) in src.chunks_exact(cols).zip(dst.chunks_exact_mut(ld)).take(rows) {
            for (d, &s) in d.iter_mut().zip(s) {
                *d = to_bf16(s);
            }
            d[cols..].fill(0);
        }
    }
}

multiversion! {
    /// `A` from the transpose of `src` (`rows x cols`): `dst[c][r]`, rows of
    /// `ld` (`>= k_padded(rows)`), zero beyond `rows`.
    pub(crate) fn pack_rows_transposed(src: &[f32], rows: usize, cols: usize, dst: &mut [u16], ld: usize) {
        assert!(src.len() >= rows * cols && dst.len() >= cols * ld && ld >= rows);
        // Blocks of 16 x 16 keep both sides' lines in L1.
        const T: usize = 16;
        for r0 in (0..rows).step_by(T) {
            let r1 = (r0 + T).min(rows);
            for c0 in (0..cols).step_by(T) {
                let c1 = (c0 + T).min(cols);
                for r in r0..r1 {
                    let s = &src[r * cols..];
                    for c in c0..c1 {
                        dst[c * ld + r] = to_bf16(s[c]);
                    }
                }
            }
        }
        for c in 0..cols {
            dst[c * ld + rows..(c + 1) * ld].fill(0);
        }
    }
}

multiversion! {
    /// `B` from `src` (`k x n`, row-major): `dst[p][j][s] = src[2p + s][j]`,
    /// `np` columns, `k_padded(k) / 2` pairs, zero padding.
    pub(crate) fn pack_pairs(src: &[f32], k: usize, n: usize, dst: &mut [u16], np: usize) {
        let kp = k_padded(k);
        assert!(src.len() >= k * n && dst.len() >= kp * np && np >= n);
        for p in 0..kp / 2 {
            let d = &mut dst[p * np * 2..(p + 1) * np * 2];
            let (r0, r1) = (2 * p, 2 * p + 1);
            if r1 < k {
                let (a, b) = (&src[r0 * n..(r0 + 1) * n], &src[r1 * n..(r1 + 1) * n]);
                for ((d, &a), &b) in d.chunks_exact_mut(2).zip(a).zip(b) {
                    d[0] = to_bf16(a);
                    d[1] = to_bf16(b);
                }
            } else if r0 < k {
                let a = &src[r0 * n..(r0 + 1) * n];
                for (d, &a) in d.chunks_exact_mut(2).zip(a) {
                    d[0] = to_bf16(a);
                    d[1] = 0;
                }
            } else {
                d[..2 * n].fill(0);
            }
            d[2 * n..].fill(0);
        }
    }
}

multiversion! {
    /// `B` from the transpose of `src` (`n x k`, row-major):
    /// `dst[p][j][s] = src[j][2p + s]`, `np` columns, zero padding.
    pub(crate) fn pack_pairs_transposed(src: &[f32], n: usize, k: usize, dst: &mut [u16], np: usize) {
        let kp = k_padded(k);
        assert!(src.len() >= k * n && dst.len() >= kp * np && np >= n);
        // One pair is one u32: a row of src is every pair of its column.
        for j in 0..n {
            let row = &src[j * k..(j + 1) * k];
            for p in 0..kp / 2 {
                let a = row.get(2 * p).copied().unwrap_or(0.0);
                let b = row.get(2 * p + 1).copied().unwrap_or(0.0);
                let at = (p * np + j) * 2;
                dst[at] = to_bf16(a);
                dst[at + 1] = to_bf16(b);
            }
        }
        for p in 0..kp / 2 {
            dst[(p * np + n) * 2..(p + 1) * np * 2].fill(0);
        }
    }
}

/// Runs the packers with the detected SIMD level (for tests in other modules).
#[cfg(test)]
pub(crate) fn simd() -> crate::Simd {
    crate::Kernels::detect().simd()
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
    }

    #[test]
    fn packings_hold_the_values_where_the_layout_says() {
        let s = simd();
        for (rows, cols) in [(1, 1), (5, 7), (33, 17), (64, 32), (70, 130)] {
            let src = matrix(rows, cols);
            let at = |r: usize, c: usize| from_bf16(to_bf16(src[r * cols + c]));

            let ld = k_padded(cols);
            let mut d = vec![7u16; rows * ld];
            pack_rows(s, &src, rows, cols, &mut d, ld);
            for r in 0..rows {
                for c in 0..ld {
                    let want = if c < cols { at(r, c) } else { 0.0 };
                    assert_eq!(from_bf16(d[r * ld + c]), want);
                }
            }

            let ld = k_padded(rows);
            let mut d = vec![7u16; cols * ld];
            pack_rows_transposed(s, &src, rows, cols, &mut d, ld);
            for c in 0..cols {
                for r in 0..ld {
                    let want = if r < rows { at(r, c) } else { 0.0 };
                    assert_eq!(from_bf16(d[c * ld + r]), want);
                }
            }

            // src as k x n = rows x cols.
            let np = n_padded(cols);
            let kp = k_padded(rows);
            let mut d = vec![7u16; kp * np];
            pack_pairs(s, &src, rows, cols, &mut d, np);
            for kk in 0..kp {
                for j in 0..np {
                    let want = if kk < rows && j < cols {
                        at(kk, j)
                    } else {
                        0.0
                    };
                    assert_eq!(from_bf16(d[((kk / 2) * np + j) * 2 + kk % 2]), want);
                }
            }

            // src as n x k = rows x cols: B[kk][j] = src[j][kk].
            let np = n_padded(rows);
            let kp = k_padded(cols);
            let mut d = vec![7u16; kp * np];
            pack_pairs_transposed(s, &src, rows, cols, &mut d, np);
            for kk in 0..kp {
                for j in 0..np {
                    let want = if kk < cols && j < rows {
                        at(j, kk)
                    } else {
                        0.0
                    };
                    assert_eq!(from_bf16(d[((kk / 2) * np + j) * 2 + kk % 2]), want);
                }
            }
        }
    }
}
