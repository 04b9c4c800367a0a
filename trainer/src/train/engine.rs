//! The two ways a network is trained, behind one trait: [`Fused`] (the
//! default: dpx-mlp's fused CPU kernels, f32 or bf16 matmuls) and
//! [`CandleNets`] (candle, the reference implementation). The training loops
//! in [`super::proposer`] and [`super::critic`] compute each loss and its
//! gradient with respect to the network outputs themselves ([`super::loss`])
//! and hand that gradient to the backend, so both backends run the very
//! same step.

use crate::nets::{self, Mlp as CandleMlp};
use crate::train::resume::NetState;
use crate::train::NetParams;
use anyhow::{Context, Result};
use candle_core::{Device, Tensor};
use candle_nn::{AdamW, Optimizer, ParamsAdamW};
use dpx_shared::NetSpec;
use serde::{Deserialize, Serialize};

/// Which implementation trains the networks.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum Backend {
    /// dpx-mlp: fused blocks, reused buffers, AMX or gemm matmuls.
    Fused,
    /// candle: the reference.
    Candle,
}

/// The arithmetic of the fused backend's matmuls (candle is always f32).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum Precision {
    /// f32 operands and sums.
    F32,
    /// bf16 operands, f32 sums, f32 master weights.
    Bf16,
}

impl From<Precision> for dpx_mlp::Precision {
    fn from(p: Precision) -> Self {
        match p {
            Precision::F32 => Self::F32,
            Precision::Bf16 => Self::Bf16,
        }
    }
}

/// A backend and its precision.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Engine {
    /// Which implementation.
    pub backend: Backend,
    /// Matmul precision (fused backend).
    pub precision: Precision,
}

impl Engine {
    /// The default: the fused backend in f32. bf16 matmuls are faster where
    /// the CPU multiplies bf16 natively, but they become the default only
    /// once a side-by-side run shows they learn as well as f32, which none
    /// has yet (docs/method.md, "Recipes").
    pub const DEFAULT: Self = Self {
        backend: Backend::Fused,
        precision: Precision::F32,
    };

    /// The fused backend in bf16 where the CPU multiplies bf16 natively
    /// (AMX, AVX-512 BF16), f32 elsewhere.
    pub fn fastest_for_this_cpu() -> Self {
        let precision = if dpx_mlp::Kernels::detect().has_fast_bf16() {
            Precision::Bf16
        } else {
            Precision::F32
        };
        Self {
            backend: Backend::Fused,
            precision,
        }
    }

    /// The candle reference.
    pub const CANDLE: Self = Self {
        backend: Backend::Candle,
        precision: Precision::F32,
    };

    /// Short description for logs and reports.
    pub fn describe(&self) -> String {
        match self.backend {
            Backend::Candle => "candle f32".into(),
            Backend::Fused => format!(
                "fused {} ({})",
                match self.precision {
                    Precision::F32 => "f32",
                    Precision::Bf16 => "bf16",
                },
                dpx_mlp::Kernels::detect().describe(self.precision.into())
            ),
        }
    }
}

/// An ensemble of networks of one shape that see the same input, with its
/// optimizer (Adam) when it is trained.
pub trait Ensemble: Sized {
    /// The members from their flat parameters; `lr` gives them an optimizer
    /// (target networks have none).
    fn build(
        engine: &Engine,
        spec: &NetSpec,
        members: &[Vec<f32>],
        lr: Option<f64>,
    ) -> Result<Self>;
    /// Inference on `rows` rows: `[E][rows][output]`.
    fn forward(&mut self, x: &[f32], rows: usize) -> Result<&[f32]>;
    /// The training forward pass, remembered for [`Ensemble::backward_step`].
    fn forward_train(&mut self, x: &[f32], rows: usize) -> Result<&[f32]>;
    /// Backpropagates dL/d(output) (`[E][rows][output]`) of the last training
    /// forward pass and takes one Adam step.
    fn backward_step(&mut self, d_out: &[f32]) -> Result<()>;
    /// dL/d(input) of the last training forward pass for dL/d(output)
    /// `d_out`, summed over the members (`[rows][input]`), with no step: what
    /// an actor trained through a critic backpropagates.
    fn input_gradient(&mut self, d_out: &[f32]) -> Result<&[f32]>;
    /// The learning rate of the optimizer's next steps.
    fn set_lr(&mut self, lr: f64) -> Result<()>;
    /// `self <- (1 - tau) self + tau online`, in place.
    fn polyak_from(&mut self, online: &Self, tau: f64) -> Result<()>;
    /// Every member's shape and parameters.
    fn params(&self) -> Result<Vec<NetParams>>;
    /// The parameters and optimizer moments a resumed run needs, or none
    /// where the backend cannot give its optimizer's moments up.
    fn state(&self) -> Option<NetState>;
    /// Takes up a state [`Ensemble::state`] gave, of this ensemble's shape.
    fn restore(&mut self, state: &NetState) -> Result<()>;
}

/// The fused backend.
pub struct Fused {
    net: dpx_mlp::Mlp,
    adam: Option<dpx_mlp::Adam>,
    /// The members' summed input gradient.
    d_input: Vec<f32>,
}

impl Ensemble for Fused {
    fn build(
        engine: &Engine,
        spec: &NetSpec,
        members: &[Vec<f32>],
        lr: Option<f64>,
    ) -> Result<Self> {
        let precision = engine.precision.into();
        let refs: Vec<&[f32]> = members.iter().map(|m| &m[..]).collect();
        let net = dpx_mlp::Mlp::new(spec.clone(), &refs, precision, dpx_mlp::Kernels::detect())?;
        let adam = lr.map(|lr| dpx_mlp::Adam::new(&net, dpx_mlp::AdamConfig::with_lr(lr as f32)));
        Ok(Self {
            net,
            adam,
            d_input: Vec::new(),
        })
    }

    fn forward(&mut self, x: &[f32], rows: usize) -> Result<&[f32]> {
        Ok(self.net.forward(x, rows)?)
    }

    fn forward_train(&mut self, x: &[f32], rows: usize) -> Result<&[f32]> {
        Ok(self.net.forward_train(x, rows)?)
    }

    fn backward_step(&mut self, d_out: &[f32]) -> Result<()> {
        self.net.backward(d_out)?;
        let adam = self
            .adam
            .as_mut()
            .context("a target network is not trained")?;
        adam.step(&mut self.net);
        Ok(())
    }

    fn input_gradient(&mut self, d_out: &[f32]) -> Result<&[f32]> {
        let members = self.net.members();
        let per_member = self.net.input_gradient(d_out)?;
        let n = per_member.len() / members;
        self.d_input.clear();
        self.d_input.extend_from_slice(&per_member[..n]);
        for member in per_member.chunks_exact(n).skip(1) {
            for (d, &g) in self.d_input.iter_mut().zip(member) {
                *d += g;
            }
        }
        Ok(&self.d_input)
    }

    fn set_lr(&mut self, lr: f64) -> Result<()> {
        self.adam
            .as_mut()
            .context("a target network is not trained")?
            .set_lr(lr as f32);
        Ok(())
    }

    fn polyak_from(&mut self, online: &Self, tau: f64) -> Result<()> {
        dpx_mlp::polyak(&mut self.net, &online.net, tau as f32);
        Ok(())
    }

    fn params(&self) -> Result<Vec<NetParams>> {
        Ok((0..self.net.members())
            .map(|e| NetParams {
                spec: self.net.spec().clone(),
                params: self.net.params(e).to_vec(),
            })
            .collect())
    }

    fn state(&self) -> Option<NetState> {
        Some(NetState {
            params: self.net.all_params().to_vec(),
            adam: self.adam.as_ref().map(dpx_mlp::Adam::state),
        })
    }

    fn restore(&mut self, state: &NetState) -> Result<()> {
        self.net.set_params(&state.params)?;
        match (&mut self.adam, &state.adam) {
            (Some(adam), Some(s)) => adam.restore(s)?,
            (None, None) => {}
            _ => anyhow::bail!("the run state's optimizer does not match the network's"),
        }
        Ok(())
    }
}

/// The candle backend. Gradients come from candle's autograd through the
/// surrogate `sum(d_out * output)`, whose gradient is the loss's.
pub struct CandleNets {
    members: Vec<CandleMlp>,
    opt: Option<AdamW>,
    /// The training forward pass's input, a variable so that its gradient
    /// can be asked for.
    input: Option<candle_core::Var>,
    /// The training forward pass's outputs, one `[rows, output]` per member.
    outputs: Vec<Tensor>,
    /// The last input gradient as values.
    d_input: Vec<f32>,
    /// The last outputs as values.
    values: Vec<f32>,
    dev: Device,
}

impl CandleNets {
    /// `sum(d_out * output)` over the training pass's members, whose
    /// gradient is the loss's.
    fn surrogate(&self, d_out: &[f32]) -> Result<Tensor> {
        anyhow::ensure!(
            !self.outputs.is_empty(),
            "backward needs a forward_train first"
        );
        let per = d_out.len() / self.outputs.len();
        let mut surrogate = Tensor::zeros((), candle_core::DType::F32, &self.dev)?;
        for (y, d) in self.outputs.iter().zip(d_out.chunks_exact(per)) {
            let d = Tensor::from_slice(d, y.shape(), &self.dev)?;
            surrogate = (surrogate + (y * d)?.sum_all()?)?;
        }
        Ok(surrogate)
    }

    fn run(&mut self, x: &[f32], rows: usize, keep: bool) -> Result<&[f32]> {
        let input = self.members[0].spec().input as usize;
        anyhow::ensure!(
            x.len() == rows * input,
            "input has {} values, expected {}",
            x.len(),
            rows * input
        );
        let x = candle_core::Var::from_tensor(&nets::matrix(x.to_vec(), input, &self.dev)?)?;
        self.outputs.clear();
        self.values.clear();
        for m in &self.members {
            let y = m.forward(x.as_tensor())?;
            self.values.extend(nets::column(&y)?);
            if keep {
                self.outputs.push(y);
            }
        }
        self.input = keep.then_some(x);
        Ok(&self.values)
    }
}

impl Ensemble for CandleNets {
    fn build(
        _engine: &Engine,
        spec: &NetSpec,
        members: &[Vec<f32>],
        lr: Option<f64>,
    ) -> Result<Self> {
        let dev = Device::Cpu;
        let members = members
            .iter()
            .map(|p| CandleMlp::from_flat(spec.clone(), p, &dev))
            .collect::<candle_core::Result<Vec<_>>>()?;
        let opt = match lr {
            Some(lr) => Some(AdamW::new(
                members.iter().flat_map(|m| m.vars()).collect(),
                ParamsAdamW {
                    lr,
                    weight_decay: 0.0,
                    ..Default::default()
                },
            )?),
            None => None,
        };
        Ok(Self {
            members,
            opt,
            input: None,
            outputs: Vec::new(),
            d_input: Vec::new(),
            values: Vec::new(),
            dev,
        })
    }

    fn forward(&mut self, x: &[f32], rows: usize) -> Result<&[f32]> {
        self.run(x, rows, false)
    }

    fn forward_train(&mut self, x: &[f32], rows: usize) -> Result<&[f32]> {
        self.run(x, rows, true)
    }

    fn backward_step(&mut self, d_out: &[f32]) -> Result<()> {
        let surrogate = self.surrogate(d_out)?;
        self.opt
            .as_mut()
            .context("a target network is not trained")?
            .backward_step(&surrogate)?;
        self.outputs.clear();
        Ok(())
    }

    fn input_gradient(&mut self, d_out: &[f32]) -> Result<&[f32]> {
        let grads = self.surrogate(d_out)?.backward()?;
        let x = self
            .input
            .as_ref()
            .context("backward needs a forward_train first")?;
        let g = grads.get(x).context("the input has no gradient")?;
        self.d_input = g.flatten_all()?.to_vec1()?;
        Ok(&self.d_input)
    }

    fn set_lr(&mut self, lr: f64) -> Result<()> {
        self.opt
            .as_mut()
            .context("a target network is not trained")?
            .set_learning_rate(lr);
        Ok(())
    }

    fn polyak_from(&mut self, online: &Self, tau: f64) -> Result<()> {
        for (t, m) in self.members.iter().zip(&online.members) {
            t.polyak(m, tau)?;
        }
        Ok(())
    }

    fn params(&self) -> Result<Vec<NetParams>> {
        self.members
            .iter()
            .map(|m| {
                Ok(NetParams {
                    spec: m.spec().clone(),
                    params: m.flat()?,
                })
            })
            .collect()
    }

    /// candle's AdamW keeps its moments to itself.
    fn state(&self) -> Option<NetState> {
        None
    }

    fn restore(&mut self, _: &NetState) -> Result<()> {
        anyhow::bail!("only the fused backend resumes a run")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Both backends give the same input gradient of a two-member ensemble,
    /// summed over the members, and taking it trains nothing.
    #[test]
    fn every_backend_gives_the_same_input_gradient() {
        let spec = NetSpec::new(3, &[8, 8], 1).unwrap();
        let members: Vec<Vec<f32>> = (0..2)
            .map(|e| {
                (0..spec.param_count())
                    .map(|i| ((i * 7919 + e * 31) % 23) as f32 / 23.0 - 0.5)
                    .collect()
            })
            .collect();
        let x = [0.3, -1.2, 0.8, 1.0, 0.1, -0.4];
        let d_out = [0.5, -0.25, 1.0, 0.75];
        fn gradient<E: Ensemble>(
            spec: &NetSpec,
            members: &[Vec<f32>],
            x: &[f32],
            d: &[f32],
        ) -> Vec<f32> {
            let mut net = E::build(&Engine::DEFAULT, spec, members, None).unwrap();
            net.forward_train(x, 2).unwrap();
            let g = net.input_gradient(d).unwrap().to_vec();
            let params: Vec<Vec<f32>> = net
                .params()
                .unwrap()
                .into_iter()
                .map(|p| p.params)
                .collect();
            assert_eq!(params, members, "an input gradient trains nothing");
            g
        }
        let fused = gradient::<Fused>(&spec, &members, &x, &d_out);
        let candle = gradient::<CandleNets>(&spec, &members, &x, &d_out);
        assert_eq!(fused.len(), 6);
        assert!(fused.iter().any(|g| g.abs() > 1e-3));
        for (a, b) in fused.iter().zip(&candle) {
            assert!((a - b).abs() < 1e-4 * (1.0 + b.abs()), "{a} vs {b}");
        }
    }

    /// One Adam step of every backend from the same weights and gradient:
    /// a rate set by `set_lr` is the rate the step takes (a zero rate leaves
    /// the weights as they were, a new one moves them as a network built
    /// with it would).
    #[test]
    fn every_backend_steps_with_the_rate_set_last() {
        let spec = NetSpec::new(3, &[8], 1).unwrap();
        let init: Vec<f32> = (0..spec.param_count())
            .map(|i| ((i * 7919) % 23) as f32 / 23.0 - 0.5)
            .collect();
        let x = [0.3, -1.2, 0.8, 1.0, 0.1, -0.4];
        let d_out = [0.5, -0.25];
        fn stepped<E: Ensemble>(
            spec: &NetSpec,
            init: &[f32],
            x: &[f32],
            d_out: &[f32],
            built: f64,
            set: Option<f64>,
        ) -> Vec<f32> {
            let engine = Engine::DEFAULT;
            let mut net = E::build(&engine, spec, &[init.to_vec()], Some(built)).unwrap();
            if let Some(lr) = set {
                net.set_lr(lr).unwrap();
            }
            net.forward_train(x, 2).unwrap();
            net.backward_step(d_out).unwrap();
            net.params().unwrap().remove(0).params
        }
        fn check<E: Ensemble>(spec: &NetSpec, init: &[f32], x: &[f32], d: &[f32], name: &str) {
            assert_eq!(
                stepped::<E>(spec, init, x, d, 1e-2, Some(0.0)),
                init,
                "{name}"
            );
            let built = stepped::<E>(spec, init, x, d, 1e-3, None);
            let set = stepped::<E>(spec, init, x, d, 1e-2, Some(1e-3));
            assert_ne!(built, init, "{name}");
            for (a, b) in built.iter().zip(&set) {
                assert!((a - b).abs() <= 1e-7, "{name}: {a} against {b}");
            }
        }
        check::<Fused>(&spec, &init, &x, &d_out, "fused");
        check::<CandleNets>(&spec, &init, &x, &d_out, "candle");
    }
}
