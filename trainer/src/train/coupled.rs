//! The coupled rivals' actors, each trained alongside the critic it is
//! coupled to:
//!
//! - FM-IQL ([`AdvantageActor`]): a flow-matching actor like the proposer,
//!   beside an IQL critic, each row's flow loss weighted by
//!   `exp(alpha * (min Qbar(s, a, g) - V(s, g)))` on its dataset action, so
//!   that it clones the actions the critic rates above their state's value;
//! - TRL-RPG ([`RpgActor`]): a one-step actor `a = x0 + f(s, g, x0, 0)`
//!   beside a transitive critic, trained by the reparameterized gradient of
//!   the critic at its own action plus behavior cloning.
//!
//! The critics' losses never query an actor (IQL and the transitive critic
//! learn in-sample), so an actor only reads its critic's target networks
//! after each critic step, and draws its batches from a random stream of
//! its own: the critic trains to the bit as it does without an actor, and
//! the coupled and decoupled methods share one critic.

use super::batch::{OneStepBatch, WeightedFlowBatch};
use super::engine::Ensemble;
use super::resume::{NetState, TrainRng};
use super::{loss, NetParams, Normalizer, RunConfig};
use crate::data::sampler::Sampler;
use crate::data::Dataset;
use crate::nets::glorot;
use anyhow::Result;
use dpx_shared::NetSpec;
use rand::SeedableRng;

/// Salt of the actor's random stream, apart from the critic's.
const ACTOR_STREAM: u64 = 0xac70_4f1e;

/// A fresh actor network for `data`, shaped as the proposer (`[s, g, x_t, t]`
/// to a velocity), Glorot-initialized from the actor's own random stream,
/// which it hands back for the actor's batches.
fn fresh_actor<E: Ensemble>(data: &Dataset, cfg: &RunConfig) -> Result<(E, TrainRng)> {
    let mut rng = TrainRng::seed_from_u64(cfg.seed ^ ACTOR_STREAM);
    let (od, ad) = (data.obs_dim, data.action_dim);
    let spec =
        NetSpec::new(2 * od + ad + 1, &cfg.hidden, ad).map_err(|e| anyhow::anyhow!("{e}"))?;
    let init = glorot(&spec, &mut rng);
    Ok((E::build(&cfg.engine, &spec, &[init], Some(cfg.lr))?, rng))
}

/// The actor's network, batch and buffers.
pub struct AdvantageActor<E> {
    net: E,
    alpha: f32,
    batch: WeightedFlowBatch,
    weights: Vec<f32>,
    d: Vec<f32>,
    rng: TrainRng,
}

impl<E: Ensemble> AdvantageActor<E> {
    /// A fresh actor for `data`, shaped as the proposer, weighting by
    /// `exp(alpha * advantage)` (an alpha that
    /// [`super::critic::CriticConfig::check`] has passed).
    pub(super) fn new(data: &Dataset, cfg: &RunConfig, alpha: f64) -> Result<Self> {
        let (net, rng) = fresh_actor(data, cfg)?;
        Ok(Self {
            net,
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

    /// The network's and the random stream's state, for a resumed run.
    pub(super) fn state(&self) -> Option<(NetState, TrainRng)> {
        Some((self.net.state()?, self.rng.clone()))
    }

    /// Takes up what [`Self::state`] gave.
    pub(super) fn restore(&mut self, net: &NetState, rng: &TrainRng) -> Result<()> {
        self.rng = rng.clone();
        self.net.restore(net)
    }
}

/// TRL-RPG's actor: the proposer's network run as one Euler step from noise
/// (`a = x0 + f(s, g, x0, 0)`, a bundle's proposer at K = 1), trained on
/// `-min Qbar(s, a, g) / mean |min Qbar|` through the critic's target
/// members (DDPG+BC's normalization) plus `lambda * 0.5 ||a - a_data||^2`.
pub struct RpgActor<E> {
    net: E,
    lambda: f32,
    batch: OneStepBatch,
    /// The critic's rows `[s, g, a]` of the actor's actions.
    qa: Vec<f32>,
    /// The actor's actions, `[rows][act]`.
    actions: Vec<f32>,
    /// dL/d(critic output) and dL/d(action).
    dq: Vec<f32>,
    da: Vec<f32>,
    rng: TrainRng,
}

impl<E: Ensemble> RpgActor<E> {
    /// A fresh actor for `data` with behavior-cloning weight `lambda` (one
    /// that [`super::critic::CriticConfig::check`] has passed).
    pub(super) fn new(data: &Dataset, cfg: &RunConfig, lambda: f64) -> Result<Self> {
        let (net, rng) = fresh_actor(data, cfg)?;
        Ok(Self {
            net,
            lambda: lambda as f32,
            batch: OneStepBatch::default(),
            qa: Vec::new(),
            actions: Vec::new(),
            dq: Vec::new(),
            da: Vec::new(),
            rng,
        })
    }

    /// One gradient step through the critic's target members `q` at
    /// learning rate `lr`; returns the critic term and the BC term.
    pub fn step(
        &mut self,
        sampler: &Sampler,
        norm: &Normalizer,
        rows: usize,
        lr: f64,
        q: &mut E,
    ) -> Result<(f32, f32)> {
        self.net.set_lr(lr)?;
        let b = &mut self.batch;
        b.sample(sampler, norm, rows, &mut self.rng);
        let out = self.net.forward_train(&b.x, rows)?;
        let ad = out.len() / rows;
        self.actions.clear();
        self.actions
            .extend(out.iter().zip(&b.noise).map(|(f, x0)| x0 + f));
        let sg_width = b.sg.len() / rows;
        self.qa.clear();
        for (sg, a) in
            b.sg.chunks_exact(sg_width)
                .zip(self.actions.chunks_exact(ad))
        {
            self.qa.extend_from_slice(sg);
            self.qa.extend_from_slice(a);
        }
        let qs = q.forward_train(&self.qa, rows)?;
        self.dq.resize(qs.len(), 0.0);
        let critic_loss = loss::rpg_critic_term(qs, rows, &mut self.dq);
        let dx = q.input_gradient(&self.dq)?;
        self.da.clear();
        for row in dx.chunks_exact(sg_width + ad) {
            self.da.extend_from_slice(&row[sg_width..]);
        }
        let bc = loss::rpg_bc_term(&self.actions, &b.action, self.lambda, rows, &mut self.da);
        // a = x0 + f: dL/df = dL/da.
        self.net.backward_step(&self.da)?;
        Ok((critic_loss, bc))
    }

    /// The actor's network, as a one-step actor's checkpoint holds it.
    pub fn nets(&self) -> Result<Vec<NetParams>> {
        self.net.params()
    }

    /// The network's and the random stream's state, for a resumed run.
    pub(super) fn state(&self) -> Option<(NetState, TrainRng)> {
        Some((self.net.state()?, self.rng.clone()))
    }

    /// Takes up what [`Self::state`] gave.
    pub(super) fn restore(&mut self, net: &NetState, rng: &TrainRng) -> Result<()> {
        self.rng = rng.clone();
        self.net.restore(net)
    }
}
