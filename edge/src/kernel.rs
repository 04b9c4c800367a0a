//! The native f32 MLP kernel: Linear -> exact GELU -> LayerNorm per hidden
//! layer, plain Linear last, in the flat parameter layout that
//! [`dpx_shared::NetSpec`] documents (weights `[in][out]`).
//!
//! Written by hand because the edge must run without std or an allocator and
//! no well-kept no_std crate runs an MLP on borrowed weights. The inner loop
//! is an axpy over the output row, which the compiler vectorizes without
//! reassociating floating-point sums.

use dpx_shared::manifest::{LayerShape, NetSpec};

/// `y[r] = b + x[r] @ W` for `n` rows.
pub fn linear(layer: &LayerShape, params: &[f32], x: &[f32], n: usize, y: &mut [f32]) {
    let (i_w, o_w) = (layer.input, layer.output);
    let w = &params[layer.offset..layer.offset + i_w * o_w];
    let b = &params[layer.offset + i_w * o_w..layer.offset + i_w * o_w + o_w];
    for r in 0..n {
        let xr = &x[r * i_w..(r + 1) * i_w];
        let yr = &mut y[r * o_w..(r + 1) * o_w];
        yr.copy_from_slice(b);
        for (&xi, wi) in xr.iter().zip(w.chunks_exact(o_w)) {
            for (yo, &wo) in yr.iter_mut().zip(wi) {
                *yo += xi * wo;
            }
        }
    }
}

/// Exact GELU, `x * Phi(x)` with erf, as in the trainer and the ONNX export.
#[inline]
pub fn gelu(x: f32) -> f32 {
    0.5 * x * (1.0 + libm::erff(x * core::f32::consts::FRAC_1_SQRT_2))
}

/// GELU then LayerNorm (biased variance) in place on each row of width `w`.
pub fn gelu_layer_norm(y: &mut [f32], w: usize, gamma: &[f32], beta: &[f32], eps: f32) {
    for row in y.chunks_exact_mut(w) {
        let mut mean = 0.0;
        for v in row.iter_mut() {
            *v = gelu(*v);
            mean += *v;
        }
        mean /= w as f32;
        let var = row.iter().map(|v| (v - mean) * (v - mean)).sum::<f32>() / w as f32;
        let inv = 1.0 / libm::sqrtf(var + eps);
        for ((v, g), b) in row.iter_mut().zip(gamma).zip(beta) {
            *v = (*v - mean) * inv * g + b;
        }
    }
}

/// Runs the whole network on `n` rows of `input`, writing `n * output` values
/// to `out`. `a` and `b` are scratch of at least `n * max hidden width` each;
/// hidden activations ping-pong between them.
pub fn mlp_forward(spec: &NetSpec, params: &[f32], input: &[f32], n: usize, out: &mut [f32], a: &mut [f32], b: &mut [f32]) {
    let (mut src, mut dst) = (a, b);
    let mut first = true;
    for layer in spec.layers() {
        let x: &[f32] = if first { &input[..n * layer.input] } else { &src[..n * layer.input] };
        if layer.hidden {
            let y = &mut dst[..n * layer.output];
            linear(&layer, params, x, n, y);
            let o = layer.offset + layer.input * layer.output + layer.output;
            let w = layer.output;
            gelu_layer_norm(y, w, &params[o..o + w], &params[o + w..o + 2 * w], spec.layer_norm_eps);
            core::mem::swap(&mut src, &mut dst);
        } else {
            linear(&layer, params, x, n, &mut out[..n * layer.output]);
        }
        first = false;
    }
}
