//! The host reference backend: the trained candle networks behind the edge's
//! [`Backend`] trait, so that host and edge run the very same reranking code
//! and differ only in how the networks are computed.

use crate::nets::Mlp;
use crate::train::Checkpoint;
use anyhow::Result;
use candle_core::{Device, Tensor};
use dpx_edge::{Backend, BackendError};

/// Proposer and critic members as candle networks (f32, CPU).
pub struct CandleBackend {
    proposer: Mlp,
    critics: Vec<Mlp>,
    dev: Device,
}

impl CandleBackend {
    /// Loads the networks of a proposer and a critic checkpoint.
    pub fn new(proposer: &Checkpoint, critic: &Checkpoint) -> Result<Self> {
        let dev = Device::Cpu;
        let p = &proposer.nets[0];
        let proposer = Mlp::from_flat(p.spec.clone(), &p.params, &dev)?;
        let critics = critic
            .nets
            .iter()
            .map(|n| Mlp::from_flat(n.spec.clone(), &n.params, &dev))
            .collect::<candle_core::Result<_>>()?;
        Ok(Self {
            proposer,
            critics,
            dev,
        })
    }

    /// The networks of an exported bundle, from its native weights.
    pub fn from_bundle(bundle: &dpx_edge::bundle::Bundle) -> Result<Self> {
        let dev = Device::Cpu;
        let m = &bundle.manifest;
        let proposer = Mlp::from_flat(m.proposer.clone(), &bundle.weights().proposer, &dev)?;
        let critics = bundle
            .weights()
            .critics
            .iter()
            .map(|p| Mlp::from_flat(m.critic.net.clone(), p, &dev))
            .collect::<candle_core::Result<_>>()?;
        Ok(Self {
            proposer,
            critics,
            dev,
        })
    }

    fn run(net: &Mlp, inputs: &[f32], n: usize, dev: &Device) -> candle_core::Result<Vec<f32>> {
        let w = net.spec().input as usize;
        let x = Tensor::from_slice(&inputs[..n * w], (n, w), dev)?;
        net.forward(&x)?.flatten_all()?.to_vec1::<f32>()
    }
}

impl Backend for CandleBackend {
    fn velocity(&mut self, inputs: &[f32], n: usize, out: &mut [f32]) -> Result<(), BackendError> {
        let v =
            Self::run(&self.proposer, inputs, n, &self.dev).map_err(|_| BackendError::Engine)?;
        out[..v.len()].copy_from_slice(&v);
        Ok(())
    }

    fn critic(&mut self, inputs: &[f32], n: usize, out: &mut [f32]) -> Result<(), BackendError> {
        let m = self.critics.len();
        for (j, net) in self.critics.iter().enumerate() {
            let q = Self::run(net, inputs, n, &self.dev).map_err(|_| BackendError::Engine)?;
            for (r, v) in q.into_iter().enumerate() {
                out[r * m + j] = v;
            }
        }
        Ok(())
    }
}
