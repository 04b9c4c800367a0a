//! The exact GELU, `(x / 2) (erf(x / sqrt 2) + 1)`, as every side computes
//! it: the edge's kernels, the training kernels (`dpx-mlp`) and the ONNX
//! graphs the exporter writes node by node from [`consts`]. One definition
//! below all of them, so that a trained network and its deployed copy run
//! the same function to the bit.
//!
//! `#[inline(always)]`, so that each use is compiled with the target
//! features of the kernel around it.

/// The constants of the function, which the exported graphs carry too.
pub mod consts {
    /// `1 / sqrt 2`, the erf argument's scale.
    pub const ERF_SCALE: f32 = core::f32::consts::FRAC_1_SQRT_2;
    /// erf is +-1 in f32 beyond this.
    pub const ERF_CLAMP: f32 = 4.0;
    /// Numerator of erf's rational form in `x^2`, highest power first.
    pub const ERF_P: [f32; 7] = [
        -2.726_142_3e-10,
        2.770_681_4e-8,
        -2.101_024_1e-6,
        -5.692_506_4e-5,
        -7.349_906_3e-4,
        -2.954_600_2e-3,
        -1.609_603_3e-2,
    ];
    /// Denominator, highest power first.
    pub const ERF_Q: [f32; 5] = [
        -1.456_607_2e-5,
        -2.133_740_6e-4,
        -1.682_827e-3,
        -7.373_329_2e-3,
        -1.426_473_9e-2,
    ];
}
use consts::*;

/// Exact GELU, `(x / 2) (erf(x / sqrt 2) + 1)`.
#[inline(always)]
pub fn gelu(x: f32) -> f32 {
    (x * 0.5) * (erf(x * ERF_SCALE) + 1.0)
}

/// erf as a branch-free rational function, `x P(x^2) / Q(x^2)` on [-4, 4]
/// (a reciprocal and a multiply, as the graphs write it): within 1e-6 of
/// `libm::erff`, and it vectorizes, while the libm call per activation made
/// GELU most of a decision's time.
#[inline(always)]
pub fn erf(x: f32) -> f32 {
    let x = x.clamp(-ERF_CLAMP, ERF_CLAMP);
    let x2 = x * x;
    (x * horner(&ERF_P, x2)) * (1.0 / horner(&ERF_Q, x2))
}

/// `c[0] x^(k-1) + ... + c[k-1]`, one multiply and one add per step.
#[inline(always)]
fn horner(c: &[f32], x: f32) -> f32 {
    let mut acc = c[0];
    for &k in &c[1..] {
        acc = acc * x + k;
    }
    acc
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn erf_is_within_1e6_of_libm() {
        let mut worst = 0f32;
        for k in -60_000..=60_000 {
            let x = k as f32 * 1e-4;
            worst = worst.max((erf(x) - libm::erff(x)).abs());
        }
        assert!(worst < 1e-6, "largest error {worst}");
        // Past the clamp erf is +-1 to f32 precision.
        assert_eq!(erf(9.0), erf(ERF_CLAMP));
        assert!((erf(-9.0) + 1.0).abs() < 1e-6);
    }

    #[test]
    fn gelu_is_x_times_the_normal_cdf() {
        for k in -80..=80 {
            let x = k as f32 * 0.1;
            let exact = 0.5 * x * (1.0 + libm::erff(x * ERF_SCALE));
            assert!((gelu(x) - exact).abs() < 1e-5 * (1.0 + x.abs()), "x={x}");
        }
    }
}
