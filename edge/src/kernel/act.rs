//! The f32 parts every hidden layer shares, native f32 and int8 alike: exact
//! GELU and LayerNorm. Written so that the compiler vectorizes them (no calls,
//! no branches, sums over explicit lanes); `#[inline(always)]` so that they are
//! compiled with the target features of the kernel that calls them.

/// Lanes of the explicit partial sums: four 512-bit registers of f32, so
/// that the additions of a sum do not wait on each other. The sum order is
/// fixed by this constant, not by the vector width the compiler picks, so
/// every ISA path computes the same bits.
const LANES: usize = 64;

/// Exact GELU, `x * Phi(x)` with erf, as in the trainer and the ONNX export.
#[inline(always)]
pub fn gelu(x: f32) -> f32 {
    0.5 * x * (1.0 + erf(x * core::f32::consts::FRAC_1_SQRT_2))
}

/// erf as a branch-free rational function, x P(x^2) / Q(x^2) on [-4, 4]
/// (beyond which erf is +-1 in f32): within 1e-6 of `libm::erff`, and it
/// vectorizes, while the libm call per activation made GELU most of a
/// decision's time.
#[inline(always)]
pub fn erf(x: f32) -> f32 {
    let x = x.clamp(-4.0, 4.0);
    let x2 = x * x;
    let p = -2.726_142_3e-10_f32;
    let p = p * x2 + 2.770_681_4e-8;
    let p = p * x2 - 2.101_024_1e-6;
    let p = p * x2 - 5.692_506_4e-5;
    let p = p * x2 - 7.349_906_3e-4;
    let p = p * x2 - 2.954_600_2e-3;
    let p = p * x2 - 1.609_603_3e-2;
    let q = -1.456_607_2e-5_f32;
    let q = q * x2 - 2.133_740_6e-4;
    let q = q * x2 - 1.682_827e-3;
    let q = q * x2 - 7.373_329_2e-3;
    let q = q * x2 - 1.426_473_9e-2;
    x * p / q
}

/// `sum_i f(x_i)` over [`LANES`] partial sums, then a fixed pairwise tree.
#[inline(always)]
fn lane_sum(xs: &[f32], f: impl Fn(f32) -> f32) -> f32 {
    let mut acc = [0f32; LANES];
    let mut chunks = xs.chunks_exact(LANES);
    for c in &mut chunks {
        for l in 0..LANES {
            acc[l] += f(c[l]);
        }
    }
    for (l, v) in chunks.remainder().iter().enumerate() {
        acc[l] += f(*v);
    }
    // A fixed pairwise tree; constant bounds let every level vectorize.
    fold::<32>(&mut acc);
    fold::<16>(&mut acc);
    fold::<8>(&mut acc);
    fold::<4>(&mut acc);
    fold::<2>(&mut acc);
    fold::<1>(&mut acc);
    acc[0]
}

/// `acc[l] += acc[l + H]` for `l < H`.
#[inline(always)]
fn fold<const H: usize>(acc: &mut [f32; LANES]) {
    for l in 0..H {
        acc[l] += acc[l + H];
    }
}

/// GELU in place on one row; returns the row's LayerNorm statistics, mean
/// and `1 / sqrt(var + eps)` (biased variance).
#[inline(always)]
pub fn gelu_stats(row: &mut [f32], eps: f32) -> (f32, f32) {
    for v in row.iter_mut() {
        *v = gelu(*v);
    }
    let w = row.len() as f32;
    let mean = lane_sum(row, |v| v) / w;
    let var = lane_sum(row, |v| (v - mean) * (v - mean)) / w;
    (mean, 1.0 / sqrt(var + eps))
}

/// Square root, correctly rounded either way. With std it is the compiler's
/// intrinsic, inlined with the caller's encoding; `libm::sqrtf` is a call
/// into baseline SSE code, and mixing that into AVX-512 code stalled it
/// (a quarter of the LayerNorm time, measured).
#[inline(always)]
fn sqrt(x: f32) -> f32 {
    #[cfg(feature = "std")]
    return x.sqrt();
    #[cfg(not(feature = "std"))]
    return libm::sqrtf(x);
}

/// LayerNorm of one value from its row's statistics.
#[inline(always)]
pub fn normalize(v: f32, (mean, inv): (f32, f32), gamma: f32, beta: f32) -> f32 {
    (v - mean) * inv * gamma + beta
}

/// GELU then LayerNorm in place on one row.
#[inline(always)]
pub fn gelu_layer_norm_row(row: &mut [f32], gamma: &[f32], beta: &[f32], eps: f32) {
    let stats = gelu_stats(row, eps);
    for ((v, g), b) in row.iter_mut().zip(gamma).zip(beta) {
        *v = normalize(*v, stats, *g, *b);
    }
}

/// [`gelu_layer_norm_row`] on each row of width `w`.
#[inline(always)]
pub fn gelu_layer_norm(y: &mut [f32], w: usize, gamma: &[f32], beta: &[f32], eps: f32) {
    for row in y.chunks_exact_mut(w) {
        gelu_layer_norm_row(row, gamma, beta, eps);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fast_erf_matches_libm() {
        let mut worst = 0f32;
        for k in -60_000..=60_000 {
            let x = k as f32 * 1e-4;
            worst = worst.max((erf(x) - libm::erff(x)).abs());
        }
        assert!(worst < 1e-6, "largest error {worst}");
    }

    #[test]
    fn layer_norm_matches_its_definition() {
        for w in [1, 7, 16, 33, 512] {
            let x: std::vec::Vec<f32> = (0..w)
                .map(|k| ((k * 37 % 101) as f32 - 50.0) / 17.0)
                .collect();
            let g: std::vec::Vec<f32> = (0..w).map(|k| 1.0 + k as f32 / 1000.0).collect();
            let b: std::vec::Vec<f32> = (0..w).map(|k| k as f32 / 500.0).collect();
            let mut y = x.clone();
            gelu_layer_norm_row(&mut y, &g, &b, 1e-6);
            let h: std::vec::Vec<f64> = x.iter().map(|&v| gelu(v) as f64).collect();
            let mean = h.iter().sum::<f64>() / w as f64;
            let var = h.iter().map(|v| (v - mean) * (v - mean)).sum::<f64>() / w as f64;
            for k in 0..w {
                let r = (h[k] - mean) / (var + 1e-6).sqrt() * g[k] as f64 + b[k] as f64;
                assert!(
                    (y[k] as f64 - r).abs() < 1e-4 * (1.0 + r.abs()),
                    "w={w} k={k}: {} vs {r}",
                    y[k]
                );
            }
        }
    }
}
