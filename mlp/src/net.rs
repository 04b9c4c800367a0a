//! [`Mlp`]: an ensemble of `E` networks of one [`NetSpec`] that see the same
//! input (twin critics; `E = 1` for one network), trained in place.
//!
//! Parameters are `E` flat vectors in the shared layout (weight `[in][out]`,
//! bias, LayerNorm gamma and beta per hidden layer), so a checkpoint is a
//! copy and the edge reads the same numbers. Every buffer a step needs is
//! owned here and sized on first use: a step at a batch size seen before
//! allocates nothing.
//!
//! With [`Precision::Bf16`] each matmul reads bf16 copies of its operands
//! and sums in f32; the weights stay f32 (the "master" copy Adam updates)
//! and are packed again only when they changed.

use crate::bf16::{
    k_padded, n_padded, pack_pairs, pack_pairs_transposed, pack_rows, pack_rows_transposed,
    row_pairs,
};
use crate::isa::Kernels;
use crate::matmul::{self, Packed, View};
use crate::rows;
use dpx_shared::manifest::{LayerShape, NetSpec};

/// The arithmetic of the matmuls.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Precision {
    /// f32 operands and sums.
    F32,
    /// bf16 operands, f32 sums; f32 everywhere else (weights, Adam,
    /// GELU, LayerNorm, losses).
    Bf16,
}

/// Why an [`Mlp`] call was refused.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum MlpError {
    /// A buffer does not have the size the network and row count imply.
    #[error("{what} has {got} values, expected {expected}")]
    Size {
        /// Which buffer.
        what: &'static str,
        /// Its length.
        got: usize,
        /// The length the call needs.
        expected: usize,
    },
    /// `backward` without a `forward_train` before it.
    #[error("backward needs a forward_train first")]
    NoForward,
    /// An ensemble needs at least one member.
    #[error("an ensemble needs at least one member")]
    NoMembers,
}

/// What a forward pass leaves behind, per layer.
#[derive(Default)]
struct LayerActs {
    /// `[E][rows][out]`: the layer's output.
    y: Vec<f32>,
    /// Hidden layers, training: normalized GELU output, GELU derivative,
    /// `1 / sqrt(var + eps)` per row.
    xhat: Vec<f32>,
    dgelu: Vec<f32>,
    rstd: Vec<f32>,
    /// bf16, hidden layers: `y` as the next layer's A operand
    /// (`[E][rows][kp(out)]`), and transposed as its weight gradient's
    /// (`[E][out][kp(rows)]`, training only).
    y_rows: Vec<u32>,
    y_t: Vec<u32>,
}

/// One forward pass's buffers.
#[derive(Default)]
struct Acts {
    rows: usize,
    /// The input `[rows][in]`, and in bf16 as rows and transposed.
    x: Vec<f32>,
    x_rows: Vec<u32>,
    x_t: Vec<u32>,
    layers: Vec<LayerActs>,
}

/// The backward pass's scratch.
#[derive(Default)]
struct Back {
    /// dL/d(pre-activation) of the current layer, `[E][rows][out]`.
    d: Vec<f32>,
    /// dL/d(output) of the layer below, `[E][rows][in]`.
    d_below: Vec<f32>,
    /// bf16 forms of one member's `d`: rows (A of dX) and pairs (B of dW).
    d_rows: Vec<u32>,
    d_pairs: Vec<u32>,
    /// dL/d(input) of the network, `[E][rows][input]`, when asked for
    /// ([`Mlp::input_gradient`]).
    d_input: Vec<f32>,
}

/// bf16 packs of one layer's weights for every member, tagged with the
/// parameter version they were made from.
#[derive(Default)]
struct PackedWeights {
    /// `[E][kp(in) * np(out)]`: B of the forward matmul.
    fwd: Vec<u32>,
    fwd_version: Option<u64>,
    /// `[E][kp(out) * np(in)]`: B of the input-gradient matmul (W transposed).
    bwd: Vec<u32>,
    bwd_version: Option<u64>,
}

/// An ensemble of MLPs with its gradients and every buffer of a step.
pub struct Mlp {
    spec: NetSpec,
    layers: Vec<LayerShape>,
    members: usize,
    params: Vec<f32>,
    grads: Vec<f32>,
    /// Bumped whenever `params` change, so that stale packs are redone.
    version: u64,
    precision: Precision,
    kernels: Kernels,
    train: Acts,
    infer: Acts,
    packed: Vec<PackedWeights>,
    back: Back,
}

impl Mlp {
    /// An ensemble from each member's flat parameters.
    pub fn new(
        spec: NetSpec,
        members: &[&[f32]],
        precision: Precision,
        kernels: Kernels,
    ) -> Result<Self, MlpError> {
        if members.is_empty() {
            return Err(MlpError::NoMembers);
        }
        let count = spec.param_count();
        let mut params = Vec::with_capacity(count * members.len());
        for m in members {
            if m.len() != count {
                return Err(MlpError::Size {
                    what: "member parameters",
                    got: m.len(),
                    expected: count,
                });
            }
            params.extend_from_slice(m);
        }
        let layers: Vec<LayerShape> = spec.layers().collect();
        Ok(Self {
            packed: layers.iter().map(|_| PackedWeights::default()).collect(),
            spec,
            members: members.len(),
            grads: vec![0.0; params.len()],
            params,
            version: 0,
            precision,
            kernels,
            train: Acts::default(),
            infer: Acts::default(),
            layers,
            back: Back::default(),
        })
    }

    /// The members' shape.
    pub fn spec(&self) -> &NetSpec {
        &self.spec
    }

    /// Number of members.
    pub fn members(&self) -> usize {
        self.members
    }

    /// The matmul precision.
    pub fn precision(&self) -> Precision {
        self.precision
    }

    /// Member `e`'s flat parameters.
    pub fn params(&self, e: usize) -> &[f32] {
        let n = self.spec.param_count();
        &self.params[e * n..(e + 1) * n]
    }

    /// Replaces every member's parameters (`[E][param_count]`), as a
    /// resumed run restores them.
    pub fn set_params(&mut self, params: &[f32]) -> Result<(), MlpError> {
        if params.len() != self.params.len() {
            return Err(MlpError::Size {
                what: "the parameters",
                got: params.len(),
                expected: self.params.len(),
            });
        }
        self.params_mut().copy_from_slice(params);
        Ok(())
    }

    /// Every member's parameters, `[E][param_count]`.
    pub fn all_params(&self) -> &[f32] {
        &self.params
    }

    /// Member `e`'s gradients from the last [`Mlp::backward`].
    pub fn grads(&self, e: usize) -> &[f32] {
        let n = self.spec.param_count();
        &self.grads[e * n..(e + 1) * n]
    }

    /// Every member's parameters and gradients, for the optimizer; the
    /// parameters count as changed.
    pub(crate) fn params_and_grads(&mut self) -> (&mut [f32], &[f32]) {
        self.version += 1;
        (&mut self.params, &self.grads)
    }

    /// Every member's parameters, to be changed in place (Polyak averaging).
    pub(crate) fn params_mut(&mut self) -> &mut [f32] {
        self.version += 1;
        &mut self.params
    }

    /// The kernels this network runs on.
    pub(crate) fn kernels(&self) -> Kernels {
        self.kernels
    }

    /// Inference on `rows` input rows (`x` is `[rows][input]`): returns
    /// `[E][rows][output]`. Leaves the training pass's saved state alone.
    pub fn forward(&mut self, x: &[f32], rows: usize) -> Result<&[f32], MlpError> {
        self.run_forward(x, rows, false)
    }

    /// The training forward pass: as [`Mlp::forward`], keeping what
    /// [`Mlp::backward`] needs.
    pub fn forward_train(&mut self, x: &[f32], rows: usize) -> Result<&[f32], MlpError> {
        self.run_forward(x, rows, true)
    }

    fn run_forward(&mut self, x: &[f32], rows: usize, train: bool) -> Result<&[f32], MlpError> {
        let input = self.spec.input as usize;
        if x.len() != rows * input {
            return Err(MlpError::Size {
                what: "input",
                got: x.len(),
                expected: rows * input,
            });
        }
        let (e_count, bf16, simd) = (
            self.members,
            self.precision == Precision::Bf16,
            self.kernels.simd(),
        );
        self.pack_forward_weights();
        let acts = if train {
            &mut self.train
        } else {
            &mut self.infer
        };
        acts.shape(&self.layers, e_count, rows, train, bf16);
        if train && !bf16 {
            // The f32 weight gradient of the first layer reads it.
            acts.x.copy_from_slice(x);
        }
        if bf16 {
            pack_rows(simd, x, rows, input, &mut acts.x_rows, row_pairs(input));
            if train {
                pack_rows_transposed(simd, x, rows, input, &mut acts.x_t, row_pairs(rows));
            }
        }
        let count = self.spec.param_count();
        let eps = self.spec.layer_norm_eps;
        for (l, shape) in self.layers.iter().enumerate() {
            let (inp, out) = (shape.input, shape.output);
            let (below, here) = acts.layers.split_at_mut(l);
            let here = &mut here[0];
            for e in 0..e_count {
                let p = &self.params[e * count + shape.offset..];
                let (w, rest) = p.split_at(inp * out);
                let bias = &rest[..out];
                let y = &mut here.y[e * rows * out..(e + 1) * rows * out];
                if bf16 {
                    let (a, lda) = match below.last() {
                        None => (&acts.x_rows[..], row_pairs(inp)),
                        Some(b) => {
                            let lda = row_pairs(inp);
                            (&b.y_rows[e * rows * lda..(e + 1) * rows * lda], lda)
                        }
                    };
                    let (kp, np) = (k_padded(inp), n_padded(out));
                    let b = &self.packed[l].fwd[e * lda * np..(e + 1) * lda * np];
                    matmul::bf16(
                        self.kernels.bf16(),
                        rows,
                        out,
                        Packed { a, lda, b, np, kp },
                        y,
                        out,
                    );
                } else {
                    let a = match below.last() {
                        None => x,
                        Some(b) => &b.y[e * rows * inp..(e + 1) * rows * inp],
                    };
                    matmul::f32(rows, out, inp, View::rows(a, inp), View::rows(w, out), y);
                }
                if !shape.hidden {
                    rows::add_bias(simd, y, out, bias);
                    continue;
                }
                let (gamma, beta) = (&rest[out..2 * out], &rest[2 * out..3 * out]);
                if train {
                    let at = e * rows * out..(e + 1) * rows * out;
                    rows::hidden_forward_train(
                        simd,
                        y,
                        out,
                        bias,
                        gamma,
                        beta,
                        eps,
                        &mut here.xhat[at.clone()],
                        &mut here.dgelu[at],
                        &mut here.rstd[e * rows..(e + 1) * rows],
                    );
                } else {
                    rows::hidden_forward(simd, y, out, bias, gamma, beta, eps);
                }
                if bf16 {
                    let ld = row_pairs(out);
                    pack_rows(
                        simd,
                        y,
                        rows,
                        out,
                        &mut here.y_rows[e * rows * ld..(e + 1) * rows * ld],
                        ld,
                    );
                    if train {
                        let ld = row_pairs(rows);
                        pack_rows_transposed(
                            simd,
                            y,
                            rows,
                            out,
                            &mut here.y_t[e * out * ld..(e + 1) * out * ld],
                            ld,
                        );
                    }
                }
            }
        }
        Ok(&acts.layers.last().expect("a net has an output layer").y)
    }

    /// Gradients of `sum(d_out * output)` for the last [`Mlp::forward_train`]
    /// (`d_out` is dL/d(output), `[E][rows][output]`), into [`Mlp::grads`].
    pub fn backward(&mut self, d_out: &[f32]) -> Result<(), MlpError> {
        self.backward_through(d_out, false)
    }

    /// [`Mlp::backward`], and the gradient with respect to the network's
    /// input of the last [`Mlp::forward_train`], `[E][rows][input]` (each
    /// member's own): what an actor trained through a critic needs. The
    /// first layer's input gradient always runs in f32.
    pub fn input_gradient(&mut self, d_out: &[f32]) -> Result<&[f32], MlpError> {
        self.backward_through(d_out, true)?;
        Ok(&self.back.d_input)
    }

    fn backward_through(&mut self, d_out: &[f32], want_input: bool) -> Result<(), MlpError> {
        let rows = self.train.rows;
        if self.train.layers.is_empty() || rows == 0 {
            return Err(MlpError::NoForward);
        }
        let (e_count, bf16, simd) = (
            self.members,
            self.precision == Precision::Bf16,
            self.kernels.simd(),
        );
        let out_w = self.spec.output as usize;
        if d_out.len() != e_count * rows * out_w {
            return Err(MlpError::Size {
                what: "output gradient",
                got: d_out.len(),
                expected: e_count * rows * out_w,
            });
        }
        if bf16 {
            self.pack_backward_weights();
        }
        let widest = self.spec.max_width();
        let back = &mut self.back;
        for buf in [&mut back.d, &mut back.d_below] {
            buf.resize(e_count * rows * widest, 0.0);
        }
        if bf16 {
            back.d_rows.resize(rows * row_pairs(widest), 0);
            back.d_pairs.resize(row_pairs(rows) * n_padded(widest), 0);
        }
        back.d[..d_out.len()].copy_from_slice(d_out);
        // Weight gradients are written whole by their matmul; the bias and
        // LayerNorm ones are sums.
        for e in 0..e_count {
            for shape in &self.layers {
                let at = e * self.spec.param_count() + shape.offset + shape.input * shape.output;
                self.grads[at..at + shape.param_count() - shape.input * shape.output].fill(0.0);
            }
        }
        let count = self.spec.param_count();
        let acts = &self.train;
        for (l, shape) in self.layers.iter().enumerate().rev() {
            let (inp, out) = (shape.input, shape.output);
            for e in 0..e_count {
                let p = &self.params[e * count + shape.offset..];
                let (w, rest) = p.split_at(inp * out);
                let g = &mut self.grads[e * count + shape.offset..];
                let (dw, grest) = g.split_at_mut(inp * out);
                let d = &mut back.d[e * rows * out..(e + 1) * rows * out];
                if shape.hidden {
                    let here = &acts.layers[l];
                    let at = e * rows * out..(e + 1) * rows * out;
                    let (dbias, gr) = grest.split_at_mut(out);
                    let (dgamma, dbeta) = gr.split_at_mut(out);
                    rows::hidden_backward(
                        simd,
                        d,
                        out,
                        &here.xhat[at.clone()],
                        &here.dgelu[at],
                        &here.rstd[e * rows..(e + 1) * rows],
                        &rest[out..2 * out],
                        dbias,
                        dgamma,
                        &mut dbeta[..out],
                    );
                } else {
                    rows::add_column_sums(simd, d, out, &mut grest[..out]);
                }
                // dW = X^T d, and dX = d W^T for the layer below.
                if bf16 {
                    let (kp, np) = (k_padded(rows), n_padded(out));
                    pack_pairs(simd, d, rows, out, &mut back.d_pairs, np);
                    let a = match l {
                        0 => &acts.x_t[..],
                        _ => &acts.layers[l - 1].y_t[e * inp * kp / 2..(e + 1) * inp * kp / 2],
                    };
                    let packed = Packed {
                        a,
                        lda: kp / 2,
                        b: &back.d_pairs,
                        np,
                        kp,
                    };
                    matmul::bf16(self.kernels.bf16(), inp, out, packed, dw, out);
                    if l > 0 {
                        let (kp, np) = (k_padded(out), n_padded(inp));
                        pack_rows(simd, d, rows, out, &mut back.d_rows, kp / 2);
                        let b = &self.packed[l].bwd[e * kp / 2 * np..(e + 1) * kp / 2 * np];
                        let packed = Packed {
                            a: &back.d_rows,
                            lda: kp / 2,
                            b,
                            np,
                            kp,
                        };
                        let below = &mut back.d_below[e * rows * inp..(e + 1) * rows * inp];
                        matmul::bf16(self.kernels.bf16(), rows, inp, packed, below, inp);
                    }
                } else {
                    let x = match l {
                        0 => &acts.x[..],
                        _ => &acts.layers[l - 1].y[e * rows * inp..(e + 1) * rows * inp],
                    };
                    matmul::f32(
                        inp,
                        out,
                        rows,
                        View::transposed(x, inp),
                        View::rows(d, out),
                        dw,
                    );
                    if l > 0 {
                        let below = &mut back.d_below[e * rows * inp..(e + 1) * rows * inp];
                        input_gradient_f32(rows, inp, out, d, w, below);
                    }
                }
                if l == 0 && want_input {
                    back.d_input.resize(e_count * rows * inp, 0.0);
                    let below = &mut back.d_input[e * rows * inp..(e + 1) * rows * inp];
                    input_gradient_f32(rows, inp, out, d, w, below);
                }
            }
            std::mem::swap(&mut back.d, &mut back.d_below);
        }
        Ok(())
    }

    fn pack_forward_weights(&mut self) {
        if self.precision != Precision::Bf16 {
            return;
        }
        let (count, simd) = (self.spec.param_count(), self.kernels.simd());
        for (shape, pw) in self.layers.iter().zip(&mut self.packed) {
            if pw.fwd_version == Some(self.version) {
                continue;
            }
            let (kp, np) = (k_padded(shape.input), n_padded(shape.output));
            pw.fwd.resize(self.members * kp / 2 * np, 0);
            for e in 0..self.members {
                let w = &self.params[e * count + shape.offset..][..shape.input * shape.output];
                pack_pairs(
                    simd,
                    w,
                    shape.input,
                    shape.output,
                    &mut pw.fwd[e * kp / 2 * np..(e + 1) * kp / 2 * np],
                    np,
                );
            }
            pw.fwd_version = Some(self.version);
        }
    }

    fn pack_backward_weights(&mut self) {
        let (count, simd) = (self.spec.param_count(), self.kernels.simd());
        // The first layer's input gradient is never needed.
        for (shape, pw) in self.layers.iter().zip(&mut self.packed).skip(1) {
            if pw.bwd_version == Some(self.version) {
                continue;
            }
            let (kp, np) = (k_padded(shape.output), n_padded(shape.input));
            pw.bwd.resize(self.members * kp / 2 * np, 0);
            for e in 0..self.members {
                let w = &self.params[e * count + shape.offset..][..shape.input * shape.output];
                pack_pairs_transposed(
                    simd,
                    w,
                    shape.input,
                    shape.output,
                    &mut pw.bwd[e * kp / 2 * np..(e + 1) * kp / 2 * np],
                    np,
                );
            }
            pw.bwd_version = Some(self.version);
        }
    }
}

/// dX = d W^T of one member's layer in f32: `d` is `[rows][out]`, `w`
/// `[inp][out]`, `below` `[rows][inp]`.
fn input_gradient_f32(
    rows: usize,
    inp: usize,
    out: usize,
    d: &[f32],
    w: &[f32],
    below: &mut [f32],
) {
    matmul::f32(
        rows,
        inp,
        out,
        View::rows(d, out),
        View::transposed(w, out),
        below,
    );
}

impl Acts {
    /// Sizes every buffer for `rows` (no allocation when nothing changed).
    fn shape(&mut self, layers: &[LayerShape], e: usize, rows: usize, train: bool, bf16: bool) {
        self.rows = rows;
        let input = layers[0].input;
        if train && !bf16 {
            self.x.resize(rows * input, 0.0);
        }
        if bf16 {
            self.x_rows.resize(rows * row_pairs(input), 0);
            if train {
                self.x_t.resize(input * row_pairs(rows), 0);
            }
        }
        self.layers.resize_with(layers.len(), LayerActs::default);
        for (s, a) in layers.iter().zip(&mut self.layers) {
            let n = e * rows * s.output;
            a.y.resize(n, 0.0);
            if s.hidden && train {
                a.xhat.resize(n, 0.0);
                a.dgelu.resize(n, 0.0);
                a.rstd.resize(e * rows, 0.0);
            }
            if s.hidden && bf16 {
                a.y_rows.resize(e * rows * row_pairs(s.output), 0);
                if train {
                    a.y_t.resize(e * s.output * row_pairs(rows), 0);
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testing::{erf64, values};

    /// The network in f64, straight from its definition.
    fn forward_f64(spec: &NetSpec, p: &[f64], x: &[f64]) -> Vec<f64> {
        let mut h = x.to_vec();
        for l in spec.layers() {
            let (i, o) = (l.input, l.output);
            let w = &p[l.offset..l.offset + i * o];
            let b = &p[l.offset + i * o..l.offset + i * o + o];
            let mut z: Vec<f64> = (0..o)
                .map(|c| b[c] + (0..i).map(|k| h[k] * w[k * o + c]).sum::<f64>())
                .collect();
            if l.hidden {
                let g = &p[l.offset + i * o + o..l.offset + i * o + 2 * o];
                let beta = &p[l.offset + i * o + 2 * o..l.offset + i * o + 3 * o];
                for v in &mut z {
                    *v = 0.5 * *v * (1.0 + erf64(*v / std::f64::consts::SQRT_2));
                }
                let mean = z.iter().sum::<f64>() / o as f64;
                let var = z.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / o as f64;
                for (c, v) in z.iter_mut().enumerate() {
                    *v = (*v - mean) / (var + spec.layer_norm_eps as f64).sqrt() * g[c] + beta[c];
                }
            }
            h = z;
        }
        h
    }

    fn net(spec: &NetSpec, members: usize, precision: Precision) -> (Mlp, Vec<Vec<f32>>) {
        let params: Vec<Vec<f32>> = (0..members)
            .map(|e| {
                values(spec.param_count(), 10 + e as u64)
                    .iter()
                    .map(|v| v * 0.5)
                    .collect()
            })
            .collect();
        let refs: Vec<&[f32]> = params.iter().map(|p| &p[..]).collect();
        (
            Mlp::new(spec.clone(), &refs, precision, Kernels::detect()).unwrap(),
            params,
        )
    }

    #[test]
    fn forward_matches_the_definition_in_every_precision() {
        let spec = NetSpec::new(5, &[24, 40], 3).unwrap();
        let rows = 9;
        let x = values(rows * 5, 1);
        for precision in [Precision::F32, Precision::Bf16] {
            let (mut mlp, params) = net(&spec, 2, precision);
            let out = mlp.forward(&x, rows).unwrap().to_vec();
            let out_train = mlp.forward_train(&x, rows).unwrap().to_vec();
            let tol = if precision == Precision::F32 {
                1e-4
            } else {
                5e-2
            };
            for (e, p) in params.iter().enumerate() {
                let p: Vec<f64> = p.iter().map(|&v| v as f64).collect();
                for r in 0..rows {
                    let xr: Vec<f64> = x[r * 5..(r + 1) * 5].iter().map(|&v| v as f64).collect();
                    let want = forward_f64(&spec, &p, &xr);
                    for c in 0..3 {
                        let got = out[(e * rows + r) * 3 + c] as f64;
                        assert!(
                            (got - want[c]).abs() < tol * (1.0 + want[c].abs()),
                            "{precision:?} e={e} r={r}: {got} vs {}",
                            want[c]
                        );
                        assert!((out_train[(e * rows + r) * 3 + c] as f64 - got).abs() < 1e-5);
                    }
                }
            }
        }
    }

    /// Every parameter's gradient of `sum(d_out * output)` against central
    /// differences of the f64 network.
    #[test]
    fn gradients_match_finite_differences() {
        let spec = NetSpec::new(4, &[8, 6], 2).unwrap();
        let rows = 5;
        let x = values(rows * 4, 2);
        let d_out = values(2 * rows * 2, 3);
        let (mut mlp, params) = net(&spec, 2, Precision::F32);
        mlp.forward_train(&x, rows).unwrap();
        mlp.backward(&d_out).unwrap();
        for (e, p) in params.iter().enumerate() {
            let loss = |p: &[f64]| -> f64 {
                (0..rows)
                    .map(|r| {
                        let xr: Vec<f64> =
                            x[r * 4..(r + 1) * 4].iter().map(|&v| v as f64).collect();
                        let o = forward_f64(&spec, p, &xr);
                        (0..2)
                            .map(|c| o[c] * d_out[(e * rows + r) * 2 + c] as f64)
                            .sum::<f64>()
                    })
                    .sum()
            };
            let base: Vec<f64> = p.iter().map(|&v| v as f64).collect();
            for k in 0..base.len() {
                let h = 1e-6;
                let (mut a, mut b) = (base.clone(), base.clone());
                a[k] += h;
                b[k] -= h;
                let fd = (loss(&a) - loss(&b)) / (2.0 * h);
                let got = mlp.grads(e)[k] as f64;
                assert!(
                    (got - fd).abs() < 1e-3 * (1.0 + fd.abs()),
                    "member {e} parameter {k}: {got} vs {fd}"
                );
            }
        }
    }

    /// Each member's input gradient of `sum(d_out * output)` against central
    /// differences in the input, in both precisions (bf16 within its own
    /// precision), with the parameter gradients those of `backward`.
    #[test]
    fn input_gradients_match_finite_differences() {
        let spec = NetSpec::new(4, &[8, 6], 2).unwrap();
        let rows = 5;
        let x = values(rows * 4, 6);
        let d_out = values(2 * rows * 2, 7);
        for (precision, tol) in [(Precision::F32, 1e-3), (Precision::Bf16, 5e-2)] {
            let (mut mlp, params) = net(&spec, 2, precision);
            mlp.forward_train(&x, rows).unwrap();
            let dx = mlp.input_gradient(&d_out).unwrap().to_vec();
            let grads = [mlp.grads(0).to_vec(), mlp.grads(1).to_vec()];
            mlp.forward_train(&x, rows).unwrap();
            mlp.backward(&d_out).unwrap();
            assert_eq!(grads, [mlp.grads(0).to_vec(), mlp.grads(1).to_vec()]);
            for (e, p) in params.iter().enumerate() {
                let p: Vec<f64> = p.iter().map(|&v| v as f64).collect();
                for r in 0..rows {
                    let xr: Vec<f64> = x[r * 4..(r + 1) * 4].iter().map(|&v| v as f64).collect();
                    let loss = |xr: &[f64]| -> f64 {
                        let o = forward_f64(&spec, &p, xr);
                        (0..2)
                            .map(|c| o[c] * d_out[(e * rows + r) * 2 + c] as f64)
                            .sum()
                    };
                    for k in 0..4 {
                        let h = 1e-6;
                        let (mut a, mut b) = (xr.clone(), xr.clone());
                        a[k] += h;
                        b[k] -= h;
                        let fd = (loss(&a) - loss(&b)) / (2.0 * h);
                        let got = dx[(e * rows + r) * 4 + k] as f64;
                        assert!(
                            (got - fd).abs() < tol * (1.0 + fd.abs()),
                            "{precision:?} member {e} row {r} input {k}: {got} vs {fd}"
                        );
                    }
                }
            }
        }
    }

    /// bf16 matmuls move each gradient by about bf16's precision, no more.
    #[test]
    fn bf16_gradients_follow_f32_ones() {
        let spec = NetSpec::new(29, &[64, 64, 64], 1).unwrap();
        let rows = 70;
        let x = values(rows * 29, 4);
        let d_out = values(2 * rows, 5);
        let mut grads = Vec::new();
        for precision in [Precision::F32, Precision::Bf16] {
            let (mut mlp, _) = net(&spec, 2, precision);
            mlp.forward_train(&x, rows).unwrap();
            mlp.backward(&d_out).unwrap();
            grads.push([mlp.grads(0).to_vec(), mlp.grads(1).to_vec()]);
        }
        for (e, (f, b)) in grads[0].iter().zip(&grads[1]).enumerate() {
            let err: f64 = f
                .iter()
                .zip(b)
                .map(|(x, y)| ((x - y) as f64).powi(2))
                .sum::<f64>()
                .sqrt();
            let norm: f64 = f.iter().map(|x| (*x as f64).powi(2)).sum::<f64>().sqrt();
            assert!(
                err < 0.05 * norm,
                "member {e}: bf16 gradient off by {err} of {norm}"
            );
        }
    }

    #[test]
    fn wrong_sizes_are_refused_and_backward_needs_a_forward() {
        let spec = NetSpec::new(3, &[4], 2).unwrap();
        let (mut mlp, _) = net(&spec, 1, Precision::F32);
        assert_eq!(mlp.backward(&[0.0; 4]), Err(MlpError::NoForward));
        assert!(matches!(
            mlp.forward(&[0.0; 7], 2),
            Err(MlpError::Size {
                what: "input",
                got: 7,
                expected: 6
            })
        ));
        mlp.forward_train(&[0.0; 6], 2).unwrap();
        assert!(matches!(
            mlp.backward(&[0.0; 3]),
            Err(MlpError::Size { expected: 4, .. })
        ));
        assert_eq!(
            Mlp::new(spec, &[], Precision::F32, Kernels::detect()).err(),
            Some(MlpError::NoMembers)
        );
    }
}
