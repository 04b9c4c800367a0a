//! Helpers shared by the unit tests.

/// erf in f64: its Taylor series up to |x| = 2.5, the continued fraction of
/// erfc beyond (both converge to f64 precision there).
pub fn erf64(x: f64) -> f64 {
    let a = x.abs();
    if a <= 2.5 {
        let (mut term, mut s) = (x, x);
        for n in 1..100 {
            term *= -x * x / n as f64;
            s += term / (2 * n + 1) as f64;
        }
        return s * 2.0 / std::f64::consts::PI.sqrt();
    }
    let mut k = a;
    for n in (1..80).rev() {
        k = a + (n as f64 / 2.0) / k;
    }
    let erfc = (-a * a).exp() / (std::f64::consts::PI.sqrt() * k);
    x.signum() * (1.0 - erfc)
}

/// `n` deterministic values in [-2, 2) (xorshift).
pub fn values(n: usize, seed: u64) -> Vec<f32> {
    let mut x = seed.wrapping_mul(0x9e37_79b9_7f4a_7c15) | 1;
    (0..n)
        .map(|_| {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            ((x >> 40) as f32 / (1u64 << 24) as f32) * 4.0 - 2.0
        })
        .collect()
}

#[test]
fn erf64_is_erf() {
    // Known values: erf(0.5), erf(1), erf(2), erf(3).
    for (x, want) in [
        (0.5, 0.520_499_877_813_046_5),
        (1.0, 0.842_700_792_949_714_9),
        (2.0, 0.995_322_265_018_952_7),
        (3.0, 0.999_977_909_503_001_4),
    ] {
        assert!((erf64(x) - want).abs() < 1e-12, "{x}");
        assert!((erf64(-x) + want).abs() < 1e-12);
    }
}

/// Every SIMD level this CPU runs, portable first; records which ran and
/// which it has not ([`dpx_host::paths`]).
pub fn levels() -> Vec<crate::Simd> {
    const KERNEL: &str = "mlp elementwise";
    let best = crate::Kernels::detect().simd();
    let mut run = Vec::new();
    for (s, name) in [
        (crate::Simd::Portable, "portable"),
        (crate::Simd::Avx2, "avx2"),
        (crate::Simd::Avx512, "avx512"),
    ] {
        if s <= best {
            dpx_host::paths::ran(KERNEL, name);
            run.push(s);
        } else {
            dpx_host::paths::skipped(KERNEL, name);
        }
    }
    run
}
