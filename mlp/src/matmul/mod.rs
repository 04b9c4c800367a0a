//! The two matmuls a training step is made of.
//!
//! - [`f32`](f32()): `C = A B` on strided f32 views, through the `gemm` crate
//!   (well kept, run-time AVX-512 / AVX2 / portable dispatch): transposed
//!   operands are only strides, nothing is copied.
//! - [`bf16`]: `C = A B` on bf16 operands packed by [`crate::bf16`], with f32
//!   accumulation: AMX tiles ([`amx`]), VDPBF16PS ([`avx512bf16`]), or the
//!   [`reference`] elsewhere. No well-kept crate offers bf16 matmuls with
//!   these instructions on stable Rust, hence the hand-written kernels.

#[cfg(target_arch = "x86_64")]
pub mod amx;
#[cfg(target_arch = "x86_64")]
pub mod avx512bf16;
pub mod reference;

use crate::isa::Bf16Matmul;

/// A strided read-only f32 matrix view: element `(i, j)` is
/// `data[i * row_stride + j * col_stride]`.
#[derive(Clone, Copy)]
pub struct View<'a> {
    /// The elements.
    pub data: &'a [f32],
    /// Step between rows.
    pub row_stride: usize,
    /// Step between columns.
    pub col_stride: usize,
}

impl<'a> View<'a> {
    /// A row-major `_ x cols` matrix.
    pub fn rows(data: &'a [f32], cols: usize) -> Self {
        Self {
            data,
            row_stride: cols,
            col_stride: 1,
        }
    }

    /// The transpose of a row-major `_ x cols` matrix.
    pub fn transposed(data: &'a [f32], cols: usize) -> Self {
        Self {
            data,
            row_stride: 1,
            col_stride: cols,
        }
    }

    fn last_index(&self, rows: usize, cols: usize) -> usize {
        (rows - 1) * self.row_stride + (cols - 1) * self.col_stride
    }
}

/// `c = a b`: `a` is `m x k`, `b` is `k x n`, `c` is `m x n` row-major.
pub fn f32(m: usize, n: usize, k: usize, a: View<'_>, b: View<'_>, c: &mut [f32]) {
    if m == 0 || n == 0 {
        return;
    }
    assert!(c.len() >= m * n);
    if k == 0 {
        c[..m * n].fill(0.0);
        return;
    }
    assert!(a.data.len() > a.last_index(m, k) && b.data.len() > b.last_index(k, n));
    // SAFETY: the asserts above keep every index the views and c describe
    // inside their slices; c does not alias a or b (it is &mut).
    unsafe {
        gemm::gemm(
            m,
            n,
            k,
            c.as_mut_ptr(),
            1,
            n as isize,
            false,
            a.data.as_ptr(),
            a.col_stride as isize,
            a.row_stride as isize,
            b.data.as_ptr(),
            b.col_stride as isize,
            b.row_stride as isize,
            0.0,
            1.0,
            false,
            false,
            false,
            gemm::Parallelism::None,
        );
    }
}

/// The packed operands of one bf16 matmul (layouts: [`crate::bf16`]).
#[derive(Clone, Copy)]
pub struct Packed<'a> {
    /// `A`: `m` rows of `lda` pairs (the first `kp / 2` used, zero beyond `k`).
    pub a: &'a [u32],
    /// Row stride of `a` in pairs, at least `kp / 2`.
    pub lda: usize,
    /// `B`: `[kp / 2][np]` pairs.
    pub b: &'a [u32],
    /// Columns of `b`, a multiple of 16.
    pub np: usize,
    /// K, padded: a multiple of 32.
    pub kp: usize,
}

/// `c = a b` for `m` rows and `n <= np` columns, `c` row-major with row
/// stride `ldc`, on the given kernel.
pub fn bf16(kernel: Bf16Matmul, m: usize, n: usize, p: Packed<'_>, c: &mut [f32], ldc: usize) {
    if m == 0 || n == 0 {
        return;
    }
    assert!(p.kp.is_multiple_of(32) && p.np.is_multiple_of(16) && n <= p.np && 2 * p.lda >= p.kp);
    assert!(p.a.len() >= (m - 1) * p.lda + p.kp / 2 && p.b.len() >= p.kp / 2 * p.np);
    assert!(ldc >= n && c.len() >= (m - 1) * ldc + n);
    match kernel {
        Bf16Matmul::Portable => reference::matmul(m, n, p, c, ldc),
        // SAFETY (both x86 kernels): Amx is only detected with AMX-BF16,
        // AVX-512 and the tile state granted, Avx512Bf16 with AVX-512 F and
        // BF16; the asserts above are the kernels' bounds.
        #[cfg(target_arch = "x86_64")]
        Bf16Matmul::Amx => unsafe { amx::matmul(m, n, p, c, ldc) },
        #[cfg(target_arch = "x86_64")]
        Bf16Matmul::Avx512Bf16 => unsafe { avx512bf16::matmul(m, n, p, c, ldc) },
        #[cfg(not(target_arch = "x86_64"))]
        Bf16Matmul::Amx | Bf16Matmul::Avx512Bf16 => unreachable!("only detected on x86_64"),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bf16::{from_bf16, k_padded, n_padded, pack_pairs, pack_rows, to_bf16};

    fn matrix(rows: usize, cols: usize, seed: usize) -> Vec<f32> {
        (0..rows * cols)
            .map(|i| (((i + seed) * 7919 % 1009) as f32 - 504.0) / 300.0)
            .collect()
    }

    /// `a b` in f64 on the given (already rounded, if bf16) values.
    fn naive(m: usize, n: usize, k: usize, a: &[f32], b: &[f32]) -> Vec<f64> {
        let mut c = vec![0f64; m * n];
        for i in 0..m {
            for p in 0..k {
                for j in 0..n {
                    c[i * n + j] += a[i * k + p] as f64 * b[p * n + j] as f64;
                }
            }
        }
        c
    }

    #[test]
    fn f32_matmul_handles_transposed_views() {
        let (m, n, k) = (37, 19, 45);
        let a = matrix(m, k, 1);
        let b = matrix(k, n, 2);
        let want = naive(m, n, k, &a, &b);
        // a^T stored as k x m, b^T stored as n x k.
        let mut at = vec![0.0; k * m];
        let mut bt = vec![0.0; n * k];
        for i in 0..m {
            for p in 0..k {
                at[p * m + i] = a[i * k + p];
            }
        }
        for p in 0..k {
            for j in 0..n {
                bt[j * k + p] = b[p * n + j];
            }
        }
        for (va, vb) in [
            (View::rows(&a, k), View::rows(&b, n)),
            (View::transposed(&at, m), View::transposed(&bt, k)),
        ] {
            let mut c = vec![f32::NAN; m * n];
            f32(m, n, k, va, vb, &mut c);
            for (x, y) in c.iter().zip(&want) {
                assert!((*x as f64 - y).abs() < 1e-4, "{x} vs {y}");
            }
        }
    }

    /// Every bf16 kernel this CPU has against the f64 product of the rounded
    /// values, over ragged shapes (partial tiles in m, n and k).
    #[test]
    fn bf16_kernels_match_the_product_of_rounded_values() {
        let simd = crate::Kernels::detect().simd();
        let best = crate::Kernels::detect();
        let mut kernels: Vec<Bf16Matmul> = [
            Bf16Matmul::Portable,
            Bf16Matmul::Avx512Bf16,
            Bf16Matmul::Amx,
        ]
        .into_iter()
        .map(|k| best.with_bf16_at_most(k).bf16())
        .collect();
        kernels.dedup();
        for (k, name) in [
            (Bf16Matmul::Portable, "portable"),
            (Bf16Matmul::Avx512Bf16, "avx512bf16"),
            (Bf16Matmul::Amx, "amx"),
        ] {
            if kernels.contains(&k) {
                dpx_host::paths::ran("mlp bf16 matmul", name);
            } else {
                dpx_host::paths::skipped("mlp bf16 matmul", name);
            }
        }
        for (m, n, k) in [
            (1, 1, 1),
            (16, 16, 32),
            (17, 33, 31),
            (40, 8, 70),
            (256, 64, 256),
            (5, 130, 512),
            (100, 1, 96),
        ] {
            let a = matrix(m, k, 3);
            let b = matrix(k, n, 4);
            let round = |v: &[f32]| v.iter().map(|&x| from_bf16(to_bf16(x))).collect::<Vec<_>>();
            let want = naive(m, n, k, &round(&a), &round(&b));
            let (kp, np) = (k_padded(k), n_padded(n));
            let lda = kp / 2 + 16; // a stride wider than K, as views of bigger buffers have
            let mut pa = vec![0u32; m * lda];
            pack_rows(simd, &a, m, k, &mut pa, lda);
            let mut pb = vec![0u32; kp / 2 * np];
            pack_pairs(simd, &b, k, n, &mut pb, np);
            let p = Packed {
                a: &pa,
                lda,
                b: &pb,
                np,
                kp,
            };
            for &kernel in &kernels {
                let ldc = n + 3;
                let mut c = vec![f32::NAN; m * ldc];
                bf16(kernel, m, n, p, &mut c, ldc);
                for i in 0..m {
                    for j in 0..n {
                        let (x, y) = (c[i * ldc + j] as f64, want[i * n + j]);
                        assert!(
                            (x - y).abs() < 1e-4 * (1.0 + y.abs()),
                            "{kernel:?} m={m} n={n} k={k} ({i},{j}): {x} vs {y}"
                        );
                    }
                    // Padding columns of c are left alone.
                    for j in n..ldc {
                        if i + 1 < m {
                            assert!(c[i * ldc + j].is_nan(), "{kernel:?} wrote past n");
                        }
                    }
                }
            }
        }
    }
}
