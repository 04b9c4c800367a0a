//! The MLP every dpx network is made of, in candle (the reference backend
//! and the host policy): hidden layers are
//! Linear -> exact GELU -> LayerNorm, the last layer plain Linear; weights
//! are stored `[in, out]` so that their flat form is exactly the layout
//! [`dpx_shared::NetSpec`] documents and the edge kernels read.
//!
//! LayerNorm goes through `layer_norm_slow`, built from differentiable ops,
//! because `candle_nn::LayerNorm::forward` has no backward pass.

use candle_core::{DType, Device, Result, Tensor, Var};
use dpx_shared::NetSpec;
use rand::RngExt;

/// One linear layer and, for hidden layers, its LayerNorm affine.
struct Layer {
    weight: Var,
    bias: Var,
    norm: Option<(Var, Var)>,
}

/// A trainable MLP.
pub struct Mlp {
    spec: NetSpec,
    layers: Vec<Layer>,
}

impl Mlp {
    /// Glorot-uniform weights, zero biases, unit LayerNorm gain ([`glorot`]).
    pub fn new(spec: NetSpec, rng: &mut impl rand::Rng, dev: &Device) -> Result<Self> {
        let flat = glorot(&spec, rng);
        Self::from_flat(spec, &flat, dev)
    }

    /// Rebuilds a network from its flat parameters.
    pub fn from_flat(spec: NetSpec, flat: &[f32], dev: &Device) -> Result<Self> {
        if flat.len() != spec.param_count() {
            candle_core::bail!(
                "{} parameters for a network that has {}",
                flat.len(),
                spec.param_count()
            );
        }
        let var = |off: usize, shape: &[usize]| -> Result<Var> {
            let n: usize = shape.iter().product();
            Var::from_tensor(&Tensor::from_slice(&flat[off..off + n], shape, dev)?)
        };
        let mut layers = Vec::new();
        for l in spec.layers() {
            let (i, o) = (l.input, l.output);
            let weight = var(l.weights().start, &[i, o])?;
            let bias = var(l.bias().start, &[1, o])?;
            let norm = if l.hidden {
                Some((
                    var(l.gamma().start, &[1, o])?,
                    var(l.beta().start, &[1, o])?,
                ))
            } else {
                None
            };
            layers.push(Layer { weight, bias, norm });
        }
        Ok(Self { spec, layers })
    }

    /// The network's shape.
    pub fn spec(&self) -> &NetSpec {
        &self.spec
    }

    /// Forward pass on a `[batch, input]` tensor.
    pub fn forward(&self, x: &Tensor) -> Result<Tensor> {
        let mut x = x.clone();
        for l in &self.layers {
            x = x
                .matmul(l.weight.as_tensor())?
                .broadcast_add(l.bias.as_tensor())?;
            if let Some((g, b)) = &l.norm {
                x = x.gelu_erf()?;
                x = candle_nn::ops::layer_norm_slow(
                    &x,
                    g.as_tensor(),
                    b.as_tensor(),
                    self.spec.layer_norm_eps,
                )?;
            }
        }
        Ok(x)
    }

    /// Trainable variables, in layout order.
    pub fn vars(&self) -> Vec<Var> {
        let mut v = Vec::new();
        for l in &self.layers {
            v.push(l.weight.clone());
            v.push(l.bias.clone());
            if let Some((g, b)) = &l.norm {
                v.push(g.clone());
                v.push(b.clone());
            }
        }
        v
    }

    /// Flat parameters in the shared layout.
    pub fn flat(&self) -> Result<Vec<f32>> {
        let mut out = Vec::with_capacity(self.spec.param_count());
        for v in self.vars() {
            out.extend(v.as_tensor().flatten_all()?.to_vec1::<f32>()?);
        }
        Ok(out)
    }

    /// Polyak update in place: self <- (1 - tau) self + tau src.
    pub fn polyak(&self, src: &Mlp, tau: f64) -> Result<()> {
        for (t, s) in self.vars().iter().zip(src.vars()) {
            let mixed = ((t.as_tensor() * (1.0 - tau))? + (s.as_tensor() * tau)?)?;
            t.set(&mixed)?;
        }
        Ok(())
    }

    /// A detached copy (for target networks).
    pub fn duplicate(&self, dev: &Device) -> Result<Self> {
        Self::from_flat(self.spec.clone(), &self.flat()?, dev)
    }
}

/// Initial flat parameters of a network: Glorot-uniform weights, zero
/// biases, unit LayerNorm gain and zero shift, in the shared layout. Every
/// training backend starts from these.
pub fn glorot(spec: &NetSpec, rng: &mut impl rand::Rng) -> Vec<f32> {
    let mut flat = Vec::with_capacity(spec.param_count());
    for l in spec.layers() {
        let limit = (6.0 / (l.input + l.output) as f32).sqrt();
        flat.extend((0..l.input * l.output).map(|_| rng.random_range(-limit..limit)));
        flat.extend(std::iter::repeat_n(0.0, l.output));
        if l.hidden {
            flat.extend(std::iter::repeat_n(1.0, l.output));
            flat.extend(std::iter::repeat_n(0.0, l.output));
        }
    }
    flat
}

/// [`glorot`], then a first layer `scale` times wider, with biases uniform
/// in +-2 times that width.
///
/// Why: the critics read raw coordinates (a maze's x, y), and their values
/// change sharply across walls. With Glorot's small first layer and zero
/// biases every first-layer unit bends at a line through the data's mean,
/// so the network starts nearly linear in the coordinates and is slow to
/// learn such edges. A wide first layer with spread biases starts with
/// bends all over the input range, like random Fourier features; the
/// network's shape, and so the bundle, stays the same. `scale = 1` is
/// [`glorot`] exactly, and the default: at the quickstart's budget a scale
/// of 8 won on one seed's quickstart and lost badly on the two others.
pub fn spread_first_layer(spec: &NetSpec, scale: f32, rng: &mut impl rand::Rng) -> Vec<f32> {
    let mut flat = glorot(spec, rng);
    if scale == 1.0 {
        return flat;
    }
    if let Some(l) = spec.layers().next() {
        let width = scale * (6.0 / (l.input + l.output) as f32).sqrt();
        let (weights, rest) = flat[l.offset..].split_at_mut(l.input * l.output);
        for w in weights {
            *w *= scale;
        }
        for b in &mut rest[..l.output] {
            *b = rng.random_range(-2.0 * width..2.0 * width);
        }
    }
    flat
}

/// A `[rows, width]` f32 tensor from a row-major vector.
pub fn matrix(data: Vec<f32>, width: usize, dev: &Device) -> Result<Tensor> {
    let rows = data.len() / width.max(1);
    Tensor::from_vec(data, (rows, width), dev)
}

/// Values of a `[rows, 1]` or `[rows]` tensor.
pub fn column(t: &Tensor) -> Result<Vec<f32>> {
    t.flatten_all()?.to_dtype(DType::F32)?.to_vec1::<f32>()
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn a_spread_first_layer_is_glorot_widened_with_spread_biases() {
        let spec = NetSpec::new(6, &[32, 32], 1).unwrap();
        let rng = || rand::rngs::StdRng::seed_from_u64(7);
        let plain = glorot(&spec, &mut rng());
        assert_eq!(spread_first_layer(&spec, 1.0, &mut rng()), plain);

        let spread = spread_first_layer(&spec, 8.0, &mut rng());
        let first = spec.layers().next().unwrap();
        let (n_w, n_b) = (first.input * first.output, first.output);
        for (s, p) in spread[..n_w].iter().zip(&plain[..n_w]) {
            assert_eq!(*s, 8.0 * p);
        }
        let width = 8.0 * (6.0f32 / 38.0).sqrt();
        let biases = &spread[n_w..n_w + n_b];
        assert!(biases.iter().all(|b| b.abs() <= 2.0 * width));
        // Spread over the range, not bunched at zero.
        assert!(biases.iter().any(|b| b.abs() > width));
        // Everything after the first layer's biases is untouched.
        assert_eq!(spread[n_w + n_b..], plain[n_w + n_b..]);
    }
}
