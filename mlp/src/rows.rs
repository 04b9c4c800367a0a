//! The elementwise half of a hidden block, fused: one pass per row does
//! bias, GELU and LayerNorm forward, and one pass per row their backward.
//! A general framework runs each as several ops with a buffer between each
//! (candle: about ten per block, each a walk over memory and an allocation).
//!
//! Shapes: every matrix is `rows x w` row-major; `rstd` has one value per
//! row; column accumulators (`dbias`, `dgamma`, `dbeta`) have `w` values and
//! are added to.

use crate::isa::multiversion;
use crate::math::{dot, gelu, gelu_with_grad, sum, sum_of};

multiversion! {
    /// Training forward, in place: `y` holds `x W` on entry and the block's
    /// output `gamma * xhat + beta` on return; `xhat` (the normalized GELU
    /// output), `dgelu` (GELU's derivative at `x W + b`) and `rstd`
    /// (`1 / sqrt(var + eps)`) are what the backward pass needs.
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn hidden_forward_train(
        y: &mut [f32],
        w: usize,
        bias: &[f32],
        gamma: &[f32],
        beta: &[f32],
        eps: f32,
        xhat: &mut [f32],
        dgelu: &mut [f32],
        rstd: &mut [f32],
    ) {
        let inv_w = 1.0 / w as f32;
        let rows = y.chunks_exact_mut(w).zip(xhat.chunks_exact_mut(w)).zip(dgelu.chunks_exact_mut(w));
        for (((y, xh), dg), rs) in rows.zip(rstd.iter_mut()) {
            for ((xh, dg), (&y, &b)) in xh.iter_mut().zip(dg.iter_mut()).zip(y.iter().zip(bias)) {
                (*xh, *dg) = gelu_with_grad(y + b);
            }
            let mean = sum(xh) * inv_w;
            let var = sum_of(xh, |v| (v - mean) * (v - mean)) * inv_w;
            let r = 1.0 / (var + eps).sqrt();
            for ((y, xh), (&g, &b)) in y.iter_mut().zip(xh.iter_mut()).zip(gamma.iter().zip(beta)) {
                let n = (*xh - mean) * r;
                *xh = n;
                *y = n * g + b;
            }
            *rs = r;
        }
    }
}

multiversion! {
    /// Inference forward, in place, saving nothing.
    pub(crate) fn hidden_forward(y: &mut [f32], w: usize, bias: &[f32], gamma: &[f32], beta: &[f32], eps: f32) {
        let inv_w = 1.0 / w as f32;
        for y in y.chunks_exact_mut(w) {
            for (y, &b) in y.iter_mut().zip(bias) {
                *y = gelu(*y + b);
            }
            let mean = sum(y) * inv_w;
            let var = sum_of(y, |v| (v - mean) * (v - mean)) * inv_w;
            let r = 1.0 / (var + eps).sqrt();
            for (y, (&g, &b)) in y.iter_mut().zip(gamma.iter().zip(beta)) {
                *y = (*y - mean) * r * g + b;
            }
        }
    }
}

multiversion! {
    /// Backward, in place: `d` holds dL/d(output) on entry and dL/d(x W + b)
    /// on return; adds the bias, gamma and beta gradients.
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn hidden_backward(
        d: &mut [f32],
        w: usize,
        xhat: &[f32],
        dgelu: &[f32],
        rstd: &[f32],
        gamma: &[f32],
        dbias: &mut [f32],
        dgamma: &mut [f32],
        dbeta: &mut [f32],
    ) {
        let inv_w = 1.0 / w as f32;
        let rows = d.chunks_exact_mut(w).zip(xhat.chunks_exact(w)).zip(dgelu.chunks_exact(w));
        for (((d, xh), dg), &r) in rows.zip(rstd) {
            for ((d, &xh), ((db, dg), &g)) in d.iter_mut().zip(xh).zip(dbeta.iter_mut().zip(dgamma.iter_mut()).zip(gamma)) {
                *db += *d;
                *dg += *d * xh;
                *d *= g;
            }
            let a = sum(d) * inv_w;
            let b = dot(d, xh) * inv_w;
            for ((d, db), (&xh, &dg)) in d.iter_mut().zip(dbias.iter_mut()).zip(xh.iter().zip(dg)) {
                *d = r * (*d - a - xh * b) * dg;
                *db += *d;
            }
        }
    }
}

multiversion! {
    /// `y += bias` on every row (the last, plain linear layer).
    pub(crate) fn add_bias(y: &mut [f32], w: usize, bias: &[f32]) {
        for y in y.chunks_exact_mut(w) {
            for (y, &b) in y.iter_mut().zip(bias) {
                *y += b;
            }
        }
    }
}

multiversion! {
    /// `out += sum over rows of d` (the last layer's bias gradient).
    pub(crate) fn add_column_sums(d: &[f32], w: usize, out: &mut [f32]) {
        for d in d.chunks_exact(w) {
            for (o, &d) in out.iter_mut().zip(d) {
                *o += d;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testing::{erf64, levels, values};

    /// The block's output as a function of its pre-activation, in f64.
    fn block_f64(z: &[f64], gamma: &[f32], beta: &[f32], eps: f64) -> Vec<f64> {
        let w = z.len() as f64;
        let h: Vec<f64> = z
            .iter()
            .map(|&x| 0.5 * x * (1.0 + erf64(x / std::f64::consts::SQRT_2)))
            .collect();
        let mean = h.iter().sum::<f64>() / w;
        let var = h.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / w;
        h.iter()
            .enumerate()
            .map(|(c, v)| (v - mean) / (var + eps).sqrt() * gamma[c] as f64 + beta[c] as f64)
            .collect()
    }

    #[test]
    fn forward_paths_agree_and_match_the_definition() {
        for w in [1, 7, 16, 33, 128] {
            let rows = 5;
            let z = values(rows * w, w as u64);
            let bias = values(w, 99);
            let gamma: Vec<f32> = values(w, 7).iter().map(|g| 1.0 + 0.2 * g).collect();
            let beta = values(w, 8);
            for simd in levels() {
                let mut y = z.clone();
                let (mut xh, mut dg, mut rs) =
                    (vec![0.0; rows * w], vec![0.0; rows * w], vec![0.0; rows]);
                hidden_forward_train(
                    simd, &mut y, w, &bias, &gamma, &beta, 1e-6, &mut xh, &mut dg, &mut rs,
                );
                let mut y2 = z.clone();
                hidden_forward(simd, &mut y2, w, &bias, &gamma, &beta, 1e-6);
                for r in 0..rows {
                    let zr: Vec<f64> = (0..w).map(|c| (z[r * w + c] + bias[c]) as f64).collect();
                    let want = block_f64(&zr, &gamma, &beta, 1e-6);
                    for c in 0..w {
                        let tol = if w == 1 { 1e-2 } else { 2e-4 };
                        assert!(
                            (y[r * w + c] as f64 - want[c]).abs() < tol,
                            "{simd:?} w={w}: {} vs {}",
                            y[r * w + c],
                            want[c]
                        );
                        assert!((y2[r * w + c] - y[r * w + c]).abs() < 1e-5);
                    }
                }
            }
        }
    }

    /// The backward pass against central differences of the f64 block, on a
    /// random linear functional of the output.
    #[test]
    fn backward_matches_finite_differences() {
        for w in [7, 16, 64] {
            let rows = 3;
            let z = values(rows * w, 3 + w as u64);
            let bias = values(w, 4);
            let gamma: Vec<f32> = values(w, 5).iter().map(|g| 1.0 + 0.2 * g).collect();
            let beta = values(w, 6);
            let up = values(rows * w, 9); // dL/d(output)
            for simd in levels() {
                let mut y = z.clone();
                let (mut xh, mut dg, mut rs) =
                    (vec![0.0; rows * w], vec![0.0; rows * w], vec![0.0; rows]);
                hidden_forward_train(
                    simd, &mut y, w, &bias, &gamma, &beta, 1e-6, &mut xh, &mut dg, &mut rs,
                );
                let mut d = up.clone();
                let (mut db, mut dgm, mut dbt) = (vec![0.0; w], vec![0.0; w], vec![0.0; w]);
                hidden_backward(
                    simd, &mut d, w, &xh, &dg, &rs, &gamma, &mut db, &mut dgm, &mut dbt,
                );
                let mut fd_bias = vec![0f64; w];
                for r in 0..rows {
                    let loss = |zr: &[f64]| -> f64 {
                        block_f64(zr, &gamma, &beta, 1e-6)
                            .iter()
                            .zip(&up[r * w..(r + 1) * w])
                            .map(|(o, u)| o * *u as f64)
                            .sum()
                    };
                    let zr: Vec<f64> = (0..w).map(|c| (z[r * w + c] + bias[c]) as f64).collect();
                    for c in 0..w {
                        let h = 1e-5;
                        let (mut p, mut m) = (zr.clone(), zr.clone());
                        p[c] += h;
                        m[c] -= h;
                        let fd = (loss(&p) - loss(&m)) / (2.0 * h);
                        fd_bias[c] += fd;
                        let got = d[r * w + c] as f64;
                        assert!(
                            (got - fd).abs() < 1e-3 * (1.0 + fd.abs()),
                            "{simd:?} w={w} ({r},{c}): {got} vs {fd}"
                        );
                    }
                }
                for c in 0..w {
                    assert!((db[c] as f64 - fd_bias[c]).abs() < 1e-3 * (1.0 + fd_bias[c].abs()));
                    let want_beta: f32 = (0..rows).map(|r| up[r * w + c]).sum();
                    assert!((dbt[c] - want_beta).abs() < 1e-5);
                    let want_gamma: f32 = (0..rows).map(|r| up[r * w + c] * xh[r * w + c]).sum();
                    assert!((dgm[c] - want_gamma).abs() < 1e-4);
                }
            }
        }
    }
}
