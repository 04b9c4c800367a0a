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
    let mut v = [x];
    gelu_lanes(&mut v);
    v[0]
}

/// [`gelu`] in place on `L` independent values, each step of the function
/// taken across all of them before the next. Each value goes through the
/// same operations as alone, so the bits are [`gelu`]'s; what changes is
/// the schedule: erf's Horner chains are long and serial, and `L` lanes in
/// step give a vector core that many chains to overlap (one vector at a
/// time left the multipliers idle part of the time on the AVX2 path).
#[inline(always)]
pub fn gelu_lanes<const L: usize>(x: &mut [f32; L]) {
    let mut t = [0f32; L];
    for l in 0..L {
        t[l] = erf_clamp(x[l] * ERF_SCALE);
    }
    let (p, q) = erf_polynomials(&t);
    for l in 0..L {
        x[l] = (x[l] * 0.5) * (erf_ratio(t[l], p[l], q[l]) + 1.0);
    }
}

/// erf as a branch-free rational function, `x P(x^2) / Q(x^2)` on [-4, 4]
/// (a reciprocal and a multiply, as the graphs write it): within 1e-6 of
/// `libm::erff`, and it vectorizes, while the libm call per activation made
/// GELU most of a decision's time.
#[inline(always)]
pub fn erf(x: f32) -> f32 {
    let t = [erf_clamp(x)];
    let (p, q) = erf_polynomials(&t);
    erf_ratio(t[0], p[0], q[0])
}

/// erf's argument on [-4, 4], where the rational form holds.
#[inline(always)]
fn erf_clamp(x: f32) -> f32 {
    x.clamp(-ERF_CLAMP, ERF_CLAMP)
}

/// `P(x^2)` and `Q(x^2)` of each clamped argument.
#[inline(always)]
fn erf_polynomials<const L: usize>(t: &[f32; L]) -> ([f32; L], [f32; L]) {
    let mut x2 = [0f32; L];
    for l in 0..L {
        x2[l] = t[l] * t[l];
    }
    (horner(&ERF_P, &x2), horner(&ERF_Q, &x2))
}

/// erf of the clamped argument `t` from its polynomials.
#[inline(always)]
fn erf_ratio(t: f32, p: f32, q: f32) -> f32 {
    (t * p) * (1.0 / q)
}

/// `c[0] x^(k-1) + ... + c[k-1]` on each lane, one multiply and one add
/// per step.
#[inline(always)]
fn horner<const L: usize>(c: &[f32], x: &[f32; L]) -> [f32; L] {
    let mut acc = [c[0]; L];
    for &k in &c[1..] {
        for l in 0..L {
            acc[l] = acc[l] * x[l] + k;
        }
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
    fn lanes_in_step_give_the_bits_of_one_value_alone() {
        let mut x = [0f32; 32];
        for k in (-200_000..200_000).step_by(32) {
            for (l, v) in x.iter_mut().enumerate() {
                *v = (k + l as i32) as f32 * 5e-5;
            }
            let alone = x.map(gelu);
            gelu_lanes(&mut x);
            assert_eq!(x.map(f32::to_bits), alone.map(f32::to_bits), "from {k}");
        }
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
