//! FM-IQL's actor, the coupled rival: a flow-matching actor like the
//! proposer, trained alongside an IQL critic with each row's flow loss
//! weighted by `exp(alpha * (min Qbar(s, a, g) - V(s, g)))` on its dataset
//! action, so that it clones the actions the critic rates above their
//! state's value.
//!
//! The critic's losses never query the actor (IQL learns in-sample), so
//! the actor only reads the critic after each of its steps, and draws its
//! batches from a random stream of its own: the critic trains to the bit as
//! it does without an actor, and the coupled and decoupled methods share
//! one critic.

use super::batch::WeightedFlowBatch;
use super::engine::Ensemble;
use super::{loss, NetParams, Normalizer, RunConfig};
use crate::data::sampler::Sampler;
use crate::data::Dataset;
use crate::nets::glorot;
use anyhow::Result;
use dpx_shared::NetSpec;
use rand::SeedableRng;

/// Salt of the actor's random stream, apart from the critic's.
const ACTOR_STREAM: u64 = 0xac70_4f1e;

/// The actor's network, batch and buffers.
pub struct AdvantageActor<E> {
    net: E,
    alpha: f32,
    batch: WeightedFlowBatch,
    weights: Vec<f32>,
    d: Vec<f32>,
    rng: rand::rngs::StdRng,
}

impl<E: Ensemble> AdvantageActor<E> {
    /// A fresh actor for `data`, shaped as the proposer, weighting by
    /// `exp(alpha * advantage)` (an alpha that
    /// [`super::critic::CriticConfig::check`] has passed).
    pub(super) fn new(data: &Dataset, cfg: &RunConfig, alpha: f64) -> Result<Self> {
        let mut rng = rand::rngs::StdRng::seed_from_u64(cfg.seed ^ ACTOR_STREAM);
        let (od, ad) = (data.obs_dim, data.action_dim);
        let spec =
            NetSpec::new(2 * od + ad + 1, &cfg.hidden, ad).map_err(|e| anyhow::anyhow!("{e}"))?;
        let init = glorot(&spec, &mut rng);
        Ok(Self {
            net: E::build(&cfg.engine, &spec, &[init], Some(cfg.lr))?,
            alpha: alpha as f32,
            batch: WeightedFlowBatch::default(),
            weights: Vec::new(),
            d: Vec::new(),
            rng,
        })
    }

    /// One gradient step against the critic's target Q members `q` and its
    /// value network `v`, at learning rate `lr`; returns the weighted flow
    /// loss and the mean weight.
    pub fn step(
        &mut self,
        sampler: &Sampler,
        norm: &Normalizer,
        rows: usize,
        lr: f64,
        q: &mut E,
        v: &mut E,
    ) -> Result<(f32, f32)> {
        self.net.set_lr(lr)?;
        let b = &mut self.batch;
        b.sample(sampler, norm, rows, &mut self.rng);
        let qs = q.forward(&b.qa, rows)?;
        self.weights.clear();
        self.weights.extend_from_slice(&qs[..rows]);
        for member in qs.chunks_exact(rows).skip(1) {
            for (m, &q) in self.weights.iter_mut().zip(member) {
                *m = m.min(q);
            }
        }
        let values = v.forward(&b.v_in, rows)?;
        for (w, &value) in self.weights.iter_mut().zip(values) {
            *w = loss::advantage_weight(self.alpha, *w - value);
        }
        let out = self.net.forward_train(&b.flow.x, rows)?;
        self.d.resize(out.len(), 0.0);
        let l = loss::weighted_flow_matching(out, &b.flow.target, &self.weights, &mut self.d);
        self.net.backward_step(&self.d)?;
        let mean_weight = self.weights.iter().sum::<f32>() / rows as f32;
        Ok((l, mean_weight))
    }

    /// The actor's network, as a proposer checkpoint holds it.
    pub fn nets(&self) -> Result<Vec<NetParams>> {
        self.net.params()
    }
}
