//! The native f32 MLP: Linear -> exact GELU -> LayerNorm per hidden layer,
//! plain Linear last, in the flat parameter layout that
//! [`dpx_shared::NetSpec`] documents (weights `[in][out]`). The fast path is
//! portable Rust that the compiler vectorizes; [`linear_reference`] is the
//! plain definition it is tested against.

use super::act::gelu_layer_norm;
use dpx_shared::manifest::{LayerShape, NetSpec};

/// Rows and columns of one register tile of [`linear`].
const TILE_ROWS: usize = 4;
const TILE_COLS: usize = 16;

/// `y[r] = x[r] @ W + b` for `n` rows.
///
/// Works on 4 x 16 output tiles whose accumulators stay in registers while
/// the inner loop walks the input dimension, so each weight row is loaded
/// once per 4 rows instead of once per row.
pub fn linear(layer: &LayerShape, params: &[f32], x: &[f32], n: usize, y: &mut [f32]) {
    let (iw, ow) = (layer.input, layer.output);
    let w = &params[layer.offset..layer.offset + iw * ow];
    let b = &params[layer.offset + iw * ow..layer.offset + iw * ow + ow];
    let x = &x[..n * iw];
    let y = &mut y[..n * ow];
    let mut r = 0;
    while r < n {
        let rows = (n - r).min(TILE_ROWS);
        let mut o = 0;
        while o < ow {
            let cols = (ow - o).min(TILE_COLS);
            if rows == TILE_ROWS && cols == TILE_COLS {
                tile::<TILE_ROWS, TILE_COLS>(w, b, x, y, iw, ow, r, o);
            } else {
                edge_tile(w, b, x, y, iw, ow, r, o, rows, cols);
            }
            o += TILE_COLS;
        }
        r += TILE_ROWS;
    }
}

/// A full tile with compile-time bounds, so the accumulators live in registers.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn tile<const R: usize, const C: usize>(
    w: &[f32],
    b: &[f32],
    x: &[f32],
    y: &mut [f32],
    iw: usize,
    ow: usize,
    r: usize,
    o: usize,
) {
    let mut acc = [[0f32; C]; R];
    for i in 0..iw {
        let wr: &[f32; C] = w[i * ow + o..i * ow + o + C]
            .try_into()
            .expect("tile inside the weight");
        for (rr, acc_row) in acc.iter_mut().enumerate() {
            let a = x[(r + rr) * iw + i];
            for c in 0..C {
                acc_row[c] += a * wr[c];
            }
        }
    }
    for (rr, acc_row) in acc.iter().enumerate() {
        let yr = &mut y[(r + rr) * ow + o..(r + rr) * ow + o + C];
        for c in 0..C {
            yr[c] = acc_row[c] + b[o + c];
        }
    }
}

/// The ragged border of the output, with the same summation order as [`tile`].
#[allow(clippy::too_many_arguments)]
fn edge_tile(
    w: &[f32],
    b: &[f32],
    x: &[f32],
    y: &mut [f32],
    iw: usize,
    ow: usize,
    r: usize,
    o: usize,
    rows: usize,
    cols: usize,
) {
    for rr in r..r + rows {
        for c in o..o + cols {
            let mut acc = 0f32;
            for i in 0..iw {
                acc += x[rr * iw + i] * w[i * ow + c];
            }
            y[rr * ow + c] = acc + b[c];
        }
    }
}

/// The plain definition, kept beside the tiled kernel for tests to compare against.
pub fn linear_reference(layer: &LayerShape, params: &[f32], x: &[f32], n: usize, y: &mut [f32]) {
    let (iw, ow) = (layer.input, layer.output);
    let w = &params[layer.offset..layer.offset + iw * ow];
    let b = &params[layer.offset + iw * ow..layer.offset + iw * ow + ow];
    for r in 0..n {
        for c in 0..ow {
            let mut acc = 0f64;
            for i in 0..iw {
                acc += x[r * iw + i] as f64 * w[i * ow + c] as f64;
            }
            y[r * ow + c] = (acc + b[c] as f64) as f32;
        }
    }
}

/// Runs the whole network on `n` rows of `input`, writing `n * output` values
/// to `out`. `a` and `b` are scratch of at least `n * max hidden width` each;
/// hidden activations ping-pong between them.
pub fn mlp_forward(
    spec: &NetSpec,
    params: &[f32],
    input: &[f32],
    n: usize,
    out: &mut [f32],
    a: &mut [f32],
    b: &mut [f32],
) {
    let (mut src, mut dst) = (a, b);
    let mut first = true;
    for layer in spec.layers() {
        let x: &[f32] = if first {
            &input[..n * layer.input]
        } else {
            &src[..n * layer.input]
        };
        if layer.hidden {
            let y = &mut dst[..n * layer.output];
            linear(&layer, params, x, n, y);
            let o = layer.offset + layer.input * layer.output + layer.output;
            let w = layer.output;
            gelu_layer_norm(
                y,
                w,
                &params[o..o + w],
                &params[o + w..o + 2 * w],
                spec.layer_norm_eps,
            );
            core::mem::swap(&mut src, &mut dst);
        } else {
            linear(&layer, params, x, n, &mut out[..n * layer.output]);
        }
        first = false;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use dpx_shared::NetSpec;

    #[test]
    fn tiled_linear_matches_reference_on_ragged_shapes() {
        for (i, o, n) in [
            (7, 256, 16),
            (6, 33, 5),
            (3, 16, 4),
            (130, 17, 9),
            (2, 2, 1),
        ] {
            let spec = NetSpec::new(i, &[], o).unwrap();
            let layer = spec.layers().next().unwrap();
            let params: std::vec::Vec<f32> = (0..spec.param_count())
                .map(|k| (k * 7919 % 1000) as f32 / 500.0 - 1.0)
                .collect();
            let x: std::vec::Vec<f32> = (0..n * i)
                .map(|k| (k * 104_729 % 997) as f32 / 498.0 - 1.0)
                .collect();
            let (mut y, mut r) = (std::vec![0f32; n * o], std::vec![0f32; n * o]);
            linear(&layer, &params, &x, n, &mut y);
            linear_reference(&layer, &params, &x, n, &mut r);
            for (a, b) in y.iter().zip(&r) {
                assert!(
                    (a - b).abs() <= 1e-5 * (1.0 + b.abs()),
                    "{i}x{o} n={n}: {a} vs {b}"
                );
            }
        }
    }
}
