//! Scalar math of the fused blocks, written so that loops over it vectorize:
//! no calls, no branches, `#[inline(always)]` so that each use is compiled
//! with the target features of the kernel around it.
//!
//! GELU is the exact (erf) GELU of [`dpx_shared::gelu`], the function the
//! deployed kernels compute; its derivative needs `exp`, written here
//! because the libm call does not vectorize.

use dpx_shared::gelu::{consts::ERF_SCALE, erf};

/// `1 / sqrt(2 pi)`, the standard normal density's scale.
const INV_SQRT_2PI: f32 = 0.398_942_3;

/// `exp(x)` within 2 ulp for x in [-87, 88] (and clamped outside): the
/// Cephes polynomial on `r = x - n ln 2`, scaled by `2^n` built in the
/// exponent bits.
#[inline(always)]
pub fn exp(x: f32) -> f32 {
    // Adding 1.5 * 2^23 rounds to an integer and leaves it in the low mantissa bits.
    const ROUND: f32 = 12_582_912.0;
    const LN2_HI: f32 = 0.693_359_4;
    const LN2_LO: f32 = -2.121_944_4e-4;
    let x = x.clamp(-87.0, 88.0);
    let t = x * core::f32::consts::LOG2_E + ROUND;
    let n = t - ROUND;
    let r = x - n * LN2_HI - n * LN2_LO;
    let mut p = 1.987_569_1e-4;
    p = p * r + 1.398_199_9e-3;
    p = p * r + 8.333_452e-3;
    p = p * r + 4.166_579_6e-2;
    p = p * r + 1.666_666_5e-1;
    p = p * r + 0.5;
    let y = p * (r * r) + r + 1.0;
    let ni = t.to_bits() as i32 - ROUND.to_bits() as i32;
    y * f32::from_bits(((ni + 127) << 23) as u32)
}

/// Exact GELU and its derivative: `x Phi(x)` and `Phi(x) + x phi(x)`.
#[inline(always)]
pub fn gelu_with_grad(x: f32) -> (f32, f32) {
    let cdf = 0.5 * (erf(x * ERF_SCALE) + 1.0);
    let pdf = INV_SQRT_2PI * exp(-0.5 * x * x);
    (x * cdf, cdf + x * pdf)
}

pub use dpx_shared::gelu::gelu;

/// The logistic function, for losses on logits.
#[inline(always)]
pub fn sigmoid(x: f32) -> f32 {
    1.0 / (1.0 + exp(-x))
}

/// `sum(xs)` over 16 explicit partial sums, so that the additions
/// vectorize (a plain float sum is a serial chain the compiler may not reorder).
#[inline(always)]
pub fn sum(xs: &[f32]) -> f32 {
    sum_of(xs, |v| v)
}

/// `sum(f(x))` over 16 explicit partial sums.
#[inline(always)]
pub fn sum_of(xs: &[f32], f: impl Fn(f32) -> f32) -> f32 {
    let mut acc = [0f32; 16];
    let mut chunks = xs.chunks_exact(16);
    for c in &mut chunks {
        for l in 0..16 {
            acc[l] += f(c[l]);
        }
    }
    for (l, v) in chunks.remainder().iter().enumerate() {
        acc[l] += f(*v);
    }
    for h in [8, 4, 2, 1] {
        for l in 0..h {
            acc[l] += acc[l + h];
        }
    }
    acc[0]
}

/// `sum(a * b)` over 16 explicit partial sums.
#[inline(always)]
pub fn dot(a: &[f32], b: &[f32]) -> f32 {
    let mut acc = [0f32; 16];
    let (mut ca, mut cb) = (a.chunks_exact(16), b.chunks_exact(16));
    for (x, y) in (&mut ca).zip(&mut cb) {
        for l in 0..16 {
            acc[l] += x[l] * y[l];
        }
    }
    for (l, (x, y)) in ca.remainder().iter().zip(cb.remainder()).enumerate() {
        acc[l] += x * y;
    }
    for h in [8, 4, 2, 1] {
        for l in 0..h {
            acc[l] += acc[l + h];
        }
    }
    acc[0]
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testing::erf64;

    #[test]
    fn exp_is_within_two_ulp_of_std() {
        let mut worst = 0f64;
        for k in -870_000..=880_000 {
            let x = k as f32 * 1e-4;
            let (a, b) = (exp(x) as f64, (x as f64).exp());
            worst = worst.max(((a - b) / b).abs());
        }
        assert!(worst < 2.5e-7, "largest relative error {worst}");
    }

    #[test]
    fn gelu_derivative_matches_finite_differences() {
        for k in -800..=800 {
            let x = k as f64 * 0.01;
            let (g, d) = gelu_with_grad(x as f32);
            assert!((g - gelu(x as f32)).abs() < 1e-7);
            // Central difference of the exact function in f64.
            let f = |x: f64| 0.5 * x * (1.0 + erf64(x / std::f64::consts::SQRT_2));
            let h = 1e-5;
            let fd = (f(x + h) - f(x - h)) / (2.0 * h);
            assert!((d as f64 - fd).abs() < 2e-6, "x={x}: {d} vs {fd}");
        }
    }

    #[test]
    fn sums_match_serial_sums() {
        let xs: Vec<f32> = (0..517)
            .map(|k| ((k * 31 % 97) as f32 - 48.0) / 7.0)
            .collect();
        let serial: f64 = xs.iter().map(|&v| v as f64).sum();
        assert!((sum(&xs) as f64 - serial).abs() < 1e-3);
        let sq: f64 = xs.iter().map(|&v| (v as f64).powi(2)).sum();
        assert!((dot(&xs, &xs) as f64 - sq).abs() < 1e-2);
        assert!((sum_of(&xs, |v| v * v) as f64 - sq).abs() < 1e-2);
    }
}
