//! The f32 parts every hidden layer shares, native f32 and int8 alike: the
//! exact GELU (defined once in [`dpx_shared::gelu`]) and LayerNorm. Written
//! so that the compiler vectorizes them (no calls, no branches, sums over
//! explicit lanes); `#[inline(always)]` so that they are compiled with the
//! target features of the kernel that calls them.
//!
//! Each function is the same sequence of IEEE operations as the ONNX nodes
//! that the trainer's ONNX writer (`dpx_trainer::export::onnx`) writes for
//! it (a division is a reciprocal and a multiply on both sides), so tract,
//! onnxruntime and this kernel compute the same bits and an int8 activation never lands on the other side of a
//! rounding step. The one reduction, the LayerNorm sums, accumulates in f64:
//! f32 sums depend on the order (tract's SIMD order is not ours), a f64 sum
//! of f32 values rounded once to f32 practically never does.

/// Lanes of the explicit partial sums (eight 512-bit registers of f64), so
/// that the additions of a sum do not wait on each other.
const LANES: usize = 64;

pub use dpx_shared::gelu::gelu;
use dpx_shared::gelu::gelu_lanes;

/// Values that [`gelu_row`] takes in step: four AVX2 vectors, two AVX-512
/// ones. GELU on 32 rows of 512 took 0.85 times as long as one value at a
/// time on the AVX2 path and 0.9 times on the AVX-512 one (Zen 5); 8 and
/// 16 lanes gained less.
const GELU_LANES: usize = 32;

/// GELU in place on one row, [`GELU_LANES`] values in step
/// ([`gelu_lanes`]), the rest one by one.
#[inline(always)]
pub fn gelu_row(row: &mut [f32]) {
    let mut blocks = row.chunks_exact_mut(GELU_LANES);
    for b in &mut blocks {
        let b: &mut [f32; GELU_LANES] = b.try_into().expect("chunks_exact");
        gelu_lanes(b);
    }
    for v in blocks.into_remainder() {
        *v = gelu(*v);
    }
}

/// `sum_i f(x_i)` accumulated in f64 over [`LANES`] partial sums, rounded
/// once to f32.
#[inline(always)]
fn sum_f64(xs: &[f32], f: impl Fn(f32) -> f64) -> f32 {
    let mut acc = [0f64; LANES];
    let mut chunks = xs.chunks_exact(LANES);
    for c in &mut chunks {
        for l in 0..LANES {
            acc[l] += f(c[l]);
        }
    }
    for (l, v) in chunks.remainder().iter().enumerate() {
        acc[l] += f(*v);
    }
    // A pairwise tree; constant bounds let every level vectorize.
    fold::<32>(&mut acc);
    fold::<16>(&mut acc);
    fold::<8>(&mut acc);
    fold::<4>(&mut acc);
    fold::<2>(&mut acc);
    fold::<1>(&mut acc);
    acc[0] as f32
}

/// `acc[l] += acc[l + H]` for `l < H`.
#[inline(always)]
fn fold<const H: usize>(acc: &mut [f64; LANES]) {
    for l in 0..H {
        acc[l] += acc[l + H];
    }
}

/// GELU in place on one row; returns the row's LayerNorm statistics, mean
/// and `1 / sqrt(var + eps)` (biased variance), each sum times `1 / width`.
#[inline(always)]
pub fn gelu_stats(row: &mut [f32], eps: f32) -> (f32, f32) {
    gelu_row(row);
    let inv_w = 1.0 / row.len() as f32;
    let mean = sum_f64(row, |v| v as f64) * inv_w;
    let var = sum_f64(row, |v| {
        let d = (v - mean) as f64;
        d * d
    }) * inv_w;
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
