//! Critics, trained apart from the frozen proposer:
//!
//! - *transitive* (TRL): Q = sigmoid(logit) ~ gamma^distance on in-trajectory
//!   goals, target = Qbar(s_i, a_i, s_w) * Qbar(s_w, a_w, g) through a
//!   midpoint w strictly between start and goal (exact gamma^m for one-step
//!   halves), weighted by an expectile and by (1 / (1 + d))^lambda; no
//!   rewards, no long bootstrap chains; a random goal off the trajectory
//!   (optionally the nearest of K random rows), where there is no midpoint
//!   to take, backs up one step, gamma * Qbar(s_i+1, a_i+1, g); an optional
//!   stitched share splits at any dataset row and only ever raises the
//!   value;
//! - *IQL*: V by expectile regression toward min Qbar on dataset actions, Q
//!   toward r + gamma * mask * V(s', g), with rewards from goal indices;
//! - *Q-learning*: Q toward r + gamma * mask * max over K' candidates a' of
//!   the frozen proposer at s' of min Qbar(s', a', g) ([`super::backup`]).
//!
//! IQL's and Q-learning's targets may instead sum the dataset's rewards
//! over n steps and bootstrap from s_{i+n} ([`Sampler::backup`]).
//!
//! Each keeps a twin ensemble with Polyak-averaged targets.

use super::backup::{CandidateBank, QBatch, BANK_BATCHES, REUSE};
use super::batch::{IqlBatch, TransitiveBatch};
use super::coupled::{AdvantageActor, RpgActor};
use super::engine::{Backend, CandleNets, Ensemble, Fused};
use super::loss::{self, TransitiveLoss, TransitiveWeights};
use super::resume::{self, TrainRng, TrainerState};
use super::{progress, Checkpoint, DataSource, NetParams, Normalizer, Role, RunConfig, RunDir};
use crate::data::sampler::{GoalMix, Sampler};
use crate::data::Dataset;
use crate::nets::spread_first_layer;
use anyhow::{Context, Result};
use dpx_shared::manifest::MAX_ENSEMBLE;
use dpx_shared::{CriticKind, NetSpec};
use rand::SeedableRng;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// The folder of a critic run where its coupled actor (FM-IQL's, TRL-RPG's)
/// keeps its checkpoints.
pub const ACTOR_DIR: &str = "actor";

/// Critic-specific settings.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct CriticConfig {
    /// Which critic.
    pub kind: CriticKind,
    /// Ensemble members.
    pub ensemble: usize,
    /// Expectile: TRL's upward weight (0.7), IQL's V expectile (0.9).
    pub expectile: f64,
    /// TRL's distance weighting exponent lambda.
    pub distance_lambda: f64,
    /// What the transitive critic's fit to its target measures.
    #[serde(default)]
    pub transitive_loss: TransitiveLoss,
    /// Goal mixture (current, geometric, trajectory, random); the transitive
    /// critic backs a random goal off the start's trajectory up one step
    /// instead of through a midpoint.
    pub goals: [f64; 4],
    /// Transitive: share of rows whose midpoint comes from anywhere in the
    /// dataset, a bound that only ever shortens the distance
    /// ([`super::batch::TransitiveBatch::sample`]); 0 keeps every midpoint
    /// on the start's trajectory.
    #[serde(default)]
    pub stitch: f64,
    /// A random goal is the nearest to the start of this many random rows
    /// ([`Sampler::with_random_candidates`]); 1 is a plain random row.
    #[serde(default = "CriticConfig::random_goal_candidates")]
    pub random_goal_candidates: usize,
    /// Width of the first layer's initial weights against Glorot's, with
    /// biases spread to match ([`spread_first_layer`]); 1 is plain Glorot.
    #[serde(default = "CriticConfig::glorot_first_layer")]
    pub first_layer_scale: f64,
    /// Q-learning: proposer candidates K' per next state; the backup's max
    /// runs over them.
    #[serde(default = "CriticConfig::backup_candidates")]
    pub backup_candidates: usize,
    /// Q-learning: Euler steps K of those candidates (the bundle's K).
    #[serde(default = "CriticConfig::flow_steps")]
    pub flow_steps: usize,
    /// IQL and Q-learning: dataset steps each target sums rewards over
    /// before it bootstraps ([`Sampler::backup`]); 1 is the one-step target.
    #[serde(default = "CriticConfig::one_step")]
    pub n_step: usize,
    /// IQL: also train FM-IQL's actor alongside, its flow loss weighted by
    /// `exp(alpha * advantage)` ([`super::coupled`]); its checkpoints go to
    /// the run's `actor/` folder.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fm_iql_alpha: Option<f64>,
    /// Transitive: also train TRL-RPG's one-step actor alongside, its
    /// behavior-cloning term weighted by `lambda` ([`super::coupled`]); its
    /// checkpoints go to the run's `actor/` folder.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub trl_rpg_lambda: Option<f64>,
}

impl CriticConfig {
    /// The `first_layer_scale` of plain Glorot, every critic's default.
    pub const GLOROT_FIRST_LAYER: f64 = 1.0;

    /// Q-learning's default K': half the quickstart's N, as each of them
    /// costs a target-network row per training row.
    pub const BACKUP_CANDIDATES: usize = 8;

    fn glorot_first_layer() -> f64 {
        Self::GLOROT_FIRST_LAYER
    }

    fn random_goal_candidates() -> usize {
        1
    }

    fn backup_candidates() -> usize {
        Self::BACKUP_CANDIDATES
    }

    fn flow_steps() -> usize {
        dpx_shared::DEFAULT_FLOW_STEPS as usize
    }

    fn one_step() -> usize {
        1
    }

    /// Refuses settings a critic cannot train with, before anything is built.
    pub fn check(&self) -> Result<()> {
        anyhow::ensure!(
            (1..=MAX_ENSEMBLE).contains(&self.ensemble),
            "a critic has 1 to {MAX_ENSEMBLE} members (the bundle's limit), got {}",
            self.ensemble
        );
        anyhow::ensure!(
            self.expectile > 0.0 && self.expectile < 1.0,
            "the expectile must lie in (0, 1), got {}",
            self.expectile
        );
        anyhow::ensure!(
            self.distance_lambda.is_finite() && self.distance_lambda >= 0.0,
            "the distance weight's exponent must be a number of at least 0, got {}",
            self.distance_lambda
        );
        anyhow::ensure!(
            self.goals.iter().all(|g| g.is_finite() && *g >= 0.0)
                && self.goals.iter().sum::<f64>() > 0.0,
            "the goal mixture takes 4 shares of at least 0 and not all 0, got {:?}",
            self.goals
        );
        anyhow::ensure!(
            self.backup_candidates >= 1 && self.flow_steps >= 1,
            "the backup needs at least one candidate and one flow step, got {} and {}",
            self.backup_candidates,
            self.flow_steps
        );
        anyhow::ensure!(
            (0.0..=1.0).contains(&self.stitch),
            "the stitched share is a fraction of rows, from 0 to 1, got {}",
            self.stitch
        );
        anyhow::ensure!(
            self.stitch == 0.0 || self.kind == CriticKind::Transitive,
            "only the transitive critic splits rows at midpoints to stitch; the {:?} critic has none",
            self.kind
        );
        anyhow::ensure!(
            self.n_step >= 1,
            "a target sums the rewards of at least one step, got {}",
            self.n_step
        );
        anyhow::ensure!(
            self.n_step == 1 || self.kind != CriticKind::Transitive,
            "the transitive critic has no rewards to sum over n steps; n-step targets are IQL's and Q-learning's"
        );
        anyhow::ensure!(
            self.random_goal_candidates >= 1,
            "a random goal is the nearest of at least one random row, got {} candidates",
            self.random_goal_candidates
        );
        anyhow::ensure!(
            self.fm_iql_alpha.is_none() || self.kind == CriticKind::Iql,
            "FM-IQL's actor trains against an IQL critic, not a {:?} one",
            self.kind
        );
        anyhow::ensure!(
            self.fm_iql_alpha.is_none_or(|a| a.is_finite() && a >= 0.0),
            "FM-IQL's alpha must be a number of at least 0, got {:?}",
            self.fm_iql_alpha
        );
        anyhow::ensure!(
            self.trl_rpg_lambda.is_none() || self.kind == CriticKind::Transitive,
            "TRL-RPG's actor trains against a transitive critic, not a {:?} one",
            self.kind
        );
        anyhow::ensure!(
            self.trl_rpg_lambda
                .is_none_or(|l| l.is_finite() && l >= 0.0),
            "TRL-RPG's lambda must be a number of at least 0, got {:?}",
            self.trl_rpg_lambda
        );
        anyhow::ensure!(
            self.first_layer_scale.is_finite() && self.first_layer_scale > 0.0,
            "the first-layer scale must be a positive number, got {}",
            self.first_layer_scale
        );
        Ok(())
    }

    /// Defaults from the method's description for `kind`.
    pub fn default_for(kind: CriticKind) -> Self {
        let v = GoalMix::VALUE;
        match kind {
            CriticKind::Transitive => Self {
                kind,
                ensemble: 2,
                expectile: 0.7,
                distance_lambda: 0.7,
                transitive_loss: TransitiveLoss::Bce,
                goals: [0.0, 1.0, 0.0, 0.0],
                stitch: 0.0,
                random_goal_candidates: 1,
                first_layer_scale: Self::GLOROT_FIRST_LAYER,
                backup_candidates: Self::BACKUP_CANDIDATES,
                flow_steps: Self::flow_steps(),
                n_step: Self::one_step(),
                fm_iql_alpha: None,
                trl_rpg_lambda: None,
            },
            _ => Self {
                kind,
                ensemble: 2,
                expectile: 0.9,
                distance_lambda: 0.0,
                transitive_loss: TransitiveLoss::Bce,
                goals: [v.cur, v.geom, v.traj, v.rand],
                stitch: 0.0,
                random_goal_candidates: 1,
                first_layer_scale: Self::GLOROT_FIRST_LAYER,
                backup_candidates: Self::BACKUP_CANDIDATES,
                flow_steps: Self::flow_steps(),
                n_step: Self::one_step(),
                fm_iql_alpha: None,
                trl_rpg_lambda: None,
            },
        }
    }

    fn mix(&self) -> GoalMix {
        let [cur, geom, traj, rand] = self.goals;
        GoalMix {
            cur,
            geom,
            traj,
            rand,
        }
    }
}

#[derive(Serialize)]
struct FullConfig<'a> {
    run: &'a RunConfig,
    critic: &'a CriticConfig,
    /// The proposer a Q-learning critic backs up through.
    #[serde(skip_serializing_if = "Option::is_none")]
    proposer: Option<ProposerOrigin<'a>>,
}

#[derive(Serialize)]
struct ProposerOrigin<'a> {
    step: u64,
    dataset_sha256: &'a str,
}

/// Named values of one step, for the metrics log.
pub type Metrics = heapless::Vec<(&'static str, f32), 6>;

/// What each critic kind keeps besides the twin and its targets.
enum Extra<E> {
    Transitive {
        batch: TransitiveBatch,
        /// Sigmoid of the targets' values of the halves, `[E][2 rows]`.
        halves_q: Vec<f32>,
        /// TRL-RPG's actor, when it trains alongside.
        actor: Option<RpgActor<E>>,
    },
    Iql {
        batch: IqlBatch,
        value: E,
        qmin: Vec<f32>,
        y: Vec<f32>,
        dv: Vec<f32>,
        /// FM-IQL's actor, when it trains alongside.
        actor: Option<AdvantageActor<E>>,
    },
    QLearning {
        bank: CandidateBank,
        batch: QBatch,
        /// The frozen proposer (no optimizer).
        proposer: E,
        y: Vec<f32>,
    },
}

/// One critic training run's state.
pub struct CriticTrainer<'d, E> {
    sampler: Sampler<'d>,
    norm: Normalizer,
    cfg: RunConfig,
    ccfg: CriticConfig,
    online: E,
    targets: E,
    extra: Extra<E>,
    d: Vec<f32>,
    rng: TrainRng,
    /// Steps taken, for the learning-rate schedule.
    steps_done: u64,
}

impl<'d, E: Ensemble> CriticTrainer<'d, E> {
    /// Fresh networks for `data`. The Q-learning critic needs `proposer`,
    /// the frozen proposer trained on the same data; the others take none.
    pub fn new(
        data: &'d Dataset,
        cfg: &RunConfig,
        ccfg: &CriticConfig,
        proposer: Option<&Checkpoint>,
    ) -> Result<Self> {
        cfg.check()?;
        let norm = Normalizer::of(data);
        let proposer = match (ccfg.kind, proposer) {
            (CriticKind::QLearning, Some(p)) => Some(backup_proposer(p, data, &norm)?),
            (CriticKind::QLearning, None) => anyhow::bail!(
                "the Q-learning critic backs up through the frozen proposer: give its checkpoint (--proposer)"
            ),
            (_, Some(_)) => anyhow::bail!(
                "only the Q-learning critic uses a proposer; the {:?} critic trains without one",
                ccfg.kind
            ),
            (_, None) => None,
        };
        ccfg.check()?;
        let mut rng = TrainRng::seed_from_u64(cfg.seed ^ 0x5eed_c417);
        let (od, ad) = (data.obs_dim, data.action_dim);
        let spec = |input| NetSpec::new(input, &cfg.hidden, 1).map_err(|e| anyhow::anyhow!("{e}"));
        let qspec = spec(2 * od + ad)?;
        let init: Vec<Vec<f32>> = (0..ccfg.ensemble)
            .map(|_| spread_first_layer(&qspec, ccfg.first_layer_scale as f32, &mut rng))
            .collect();
        let online = E::build(&cfg.engine, &qspec, &init, Some(cfg.lr))?;
        let targets = E::build(&cfg.engine, &qspec, &init, None)?;
        let extra = match ccfg.kind {
            CriticKind::QLearning => {
                let p = proposer.expect("checked above");
                Extra::QLearning {
                    bank: CandidateBank::new(
                        cfg.batch * BANK_BATCHES,
                        ccfg.backup_candidates,
                        ccfg.flow_steps,
                        ccfg.n_step,
                        ad,
                    ),
                    batch: QBatch::default(),
                    proposer: E::build(
                        &cfg.engine,
                        &p.spec,
                        std::slice::from_ref(&p.params),
                        None,
                    )?,
                    y: Vec::new(),
                }
            }
            CriticKind::Iql => {
                let vspec = spec(2 * od)?;
                let v0 = spread_first_layer(&vspec, ccfg.first_layer_scale as f32, &mut rng);
                Extra::Iql {
                    batch: IqlBatch::default(),
                    value: E::build(&cfg.engine, &vspec, &[v0], Some(cfg.lr))?,
                    qmin: Vec::new(),
                    y: Vec::new(),
                    dv: Vec::new(),
                    actor: ccfg
                        .fm_iql_alpha
                        .map(|alpha| AdvantageActor::new(data, cfg, alpha))
                        .transpose()?,
                }
            }
            CriticKind::Transitive => Extra::Transitive {
                batch: TransitiveBatch::default(),
                halves_q: Vec::new(),
                actor: ccfg
                    .trl_rpg_lambda
                    .map(|lambda| RpgActor::new(data, cfg, lambda))
                    .transpose()?,
            },
        };
        Ok(Self {
            sampler: Sampler::new(data, cfg.gamma)
                .with_random_candidates(ccfg.random_goal_candidates, &norm.std),
            norm,
            cfg: cfg.clone(),
            ccfg: ccfg.clone(),
            online,
            targets,
            extra,
            d: Vec::new(),
            rng,
            steps_done: 0,
        })
    }

    /// One gradient step of every network, then the Polyak update.
    pub fn step(&mut self) -> Result<Metrics> {
        self.steps_done += 1;
        let lr = self.cfg.lr_at(self.steps_done);
        self.online.set_lr(lr)?;
        if let Extra::Iql { value, .. } = &mut self.extra {
            value.set_lr(lr)?;
        }
        let b = self.cfg.batch;
        let gamma = self.cfg.gamma as f32;
        let mut m = Metrics::new();
        let mut put = |k, v| {
            let _ = m.push((k, v));
        };
        match &mut self.extra {
            Extra::Transitive {
                batch, halves_q, ..
            } => {
                let (mix, stitch) = (self.ccfg.mix(), self.ccfg.stitch);
                batch.sample(&self.sampler, &self.norm, mix, stitch, b, &mut self.rng);
                let tq = self.targets.forward(&batch.halves, 2 * b)?;
                halves_q.clear();
                halves_q.extend(tq.iter().map(|&x| dpx_mlp::sigmoid(x)));
                let logits = self.online.forward_train(&batch.main, b)?;
                self.d.resize(logits.len(), 0.0);
                let weights = TransitiveWeights {
                    gamma,
                    expectile: self.ccfg.expectile as f32,
                    distance_lambda: self.ccfg.distance_lambda as f32,
                    loss: self.ccfg.transitive_loss,
                };
                let (l, q_mean) =
                    loss::transitive(logits, halves_q, &batch.splits, weights, &mut self.d);
                self.online.backward_step(&self.d)?;
                put("loss", l);
                put("q_mean", q_mean);
            }
            Extra::Iql {
                batch,
                value,
                qmin,
                y,
                dv,
                ..
            } => {
                let (mix, n_step) = (self.ccfg.mix(), self.ccfg.n_step);
                batch.sample(&self.sampler, &self.norm, mix, n_step, b, &mut self.rng);
                let tq = self.targets.forward(&batch.qa, b)?;
                qmin.clear();
                qmin.extend_from_slice(&tq[..b]);
                for members in tq.chunks_exact(b).skip(1) {
                    for (m, &q) in qmin.iter_mut().zip(members) {
                        *m = m.min(q);
                    }
                }
                let vn = value.forward(&batch.v_next, b)?;
                y.clear();
                y.extend(
                    batch
                        .reward
                        .iter()
                        .zip(&batch.discount)
                        .zip(vn)
                        .map(|((r, discount), v)| r + discount * v),
                );
                let v = value.forward_train(&batch.v_in, b)?;
                let v_mean = v.iter().sum::<f32>() / b as f32;
                dv.resize(b, 0.0);
                let v_loss = loss::expectile(v, qmin, self.ccfg.expectile as f32, dv);
                value.backward_step(dv)?;
                let q = self.online.forward_train(&batch.qa, b)?;
                self.d.resize(q.len(), 0.0);
                let q_loss = loss::regression(q, y, &mut self.d);
                self.online.backward_step(&self.d)?;
                put("loss", v_loss + q_loss);
                put("v_loss", v_loss);
                put("q_loss", q_loss);
                put("v_mean", v_mean);
            }
            Extra::QLearning {
                bank,
                batch,
                proposer,
                y,
            } => {
                // The bank fills a batch per step, then renews a share of it.
                let fresh = if bank.is_full() { b.div_ceil(REUSE) } else { b };
                let mix = self.ccfg.mix();
                bank.refresh(
                    fresh,
                    &self.sampler,
                    &self.norm,
                    mix,
                    proposer,
                    &mut self.rng,
                )?;
                bank.draw(&self.sampler, &self.norm, b, &mut self.rng, batch);
                let k = bank.per_transition();
                let q_next = self.targets.forward(&batch.next, b * k)?;
                loss::q_learning_targets(q_next, k, &batch.reward, &batch.discount, y);
                let q = self.online.forward_train(&batch.qa, b)?;
                let q_mean = q.iter().sum::<f32>() / q.len() as f32;
                self.d.resize(q.len(), 0.0);
                let l = loss::regression(q, y, &mut self.d);
                self.online.backward_step(&self.d)?;
                put("loss", l);
                put("q_mean", q_mean);
            }
        }
        self.targets.polyak_from(&self.online, self.cfg.tau)?;
        let (sampler, norm) = (&self.sampler, &self.norm);
        match &mut self.extra {
            Extra::Iql {
                value,
                actor: Some(actor),
                ..
            } => {
                let (l, w) = actor.step(sampler, norm, b, lr, &mut self.targets, value)?;
                let _ = m.push(("actor_loss", l));
                let _ = m.push(("actor_weight", w));
            }
            Extra::Transitive {
                actor: Some(actor), ..
            } => {
                let (critic_term, bc) = actor.step(sampler, norm, b, lr, &mut self.targets)?;
                let _ = m.push(("actor_loss", critic_term + bc));
                let _ = m.push(("actor_bc", bc));
            }
            _ => {}
        }
        Ok(m)
    }

    /// The critic members as checkpoint entries.
    pub fn nets(&self) -> Result<Vec<NetParams>> {
        self.online.params()
    }

    /// The coupled actor's checkpoint role and network, if one trains:
    /// FM-IQL's (a proposer) or TRL-RPG's (a one-step actor).
    pub fn actor_nets(&self) -> Result<Option<(Role, Vec<NetParams>)>> {
        match &self.extra {
            Extra::Iql {
                actor: Some(actor), ..
            } => Ok(Some((Role::Proposer, actor.nets()?))),
            Extra::Transitive {
                actor: Some(actor), ..
            } => Ok(Some((Role::OneStepActor, actor.nets()?))),
            _ => Ok(None),
        }
    }

    /// The observation standardization it trains with.
    pub fn normalizer(&self) -> &Normalizer {
        &self.norm
    }

    /// Everything the next steps depend on, for a resumed run (none on a
    /// backend that cannot give its optimizer up): the networks online,
    /// target, then IQL's value network and a coupled actor's; the random
    /// streams, the critic's then the actor's; the Q-learning bank. The
    /// frozen proposer is the checkpoint the run starts from.
    pub fn state(&self) -> Option<TrainerState> {
        let mut nets = vec![self.online.state()?, self.targets.state()?];
        let mut rngs = vec![self.rng.clone()];
        let mut bank = None;
        let actor = match &self.extra {
            Extra::Iql { value, actor, .. } => {
                nets.push(value.state()?);
                actor.as_ref().map(|a| a.state())
            }
            Extra::Transitive { actor, .. } => actor.as_ref().map(|a| a.state()),
            Extra::QLearning { bank: b, .. } => {
                bank = Some(b.state());
                None
            }
        };
        if let Some(actor) = actor {
            let (net, rng) = actor?;
            nets.push(net);
            rngs.push(rng);
        }
        Some(TrainerState {
            step: self.steps_done,
            nets,
            rngs,
            bank,
        })
    }

    /// Takes up what [`Self::state`] gave.
    pub fn restore(&mut self, s: &TrainerState) -> Result<()> {
        let (mut nets, mut rngs) = (s.nets.iter(), s.rngs.iter());
        self.online
            .restore(resume::next(&mut nets, "the online critic")?)?;
        self.targets
            .restore(resume::next(&mut nets, "the target critic")?)?;
        self.rng = resume::next(&mut rngs, "the critic's random stream")?.clone();
        match &mut self.extra {
            Extra::Iql { value, actor, .. } => {
                value.restore(resume::next(&mut nets, "the value network")?)?;
                if let Some(a) = actor {
                    let net = resume::next(&mut nets, "the actor")?;
                    a.restore(net, resume::next(&mut rngs, "the actor's random stream")?)?;
                }
            }
            Extra::Transitive { actor: Some(a), .. } => {
                let net = resume::next(&mut nets, "the actor")?;
                a.restore(net, resume::next(&mut rngs, "the actor's random stream")?)?;
            }
            Extra::Transitive { actor: None, .. } => {}
            Extra::QLearning { bank, .. } => bank.restore(
                s.bank
                    .as_ref()
                    .context("the run state lacks the Q-learning bank")?,
            )?,
        }
        anyhow::ensure!(
            nets.next().is_none() && rngs.next().is_none(),
            "the run state holds more networks than this run trains"
        );
        self.steps_done = s.step;
        Ok(())
    }
}

/// The proposer checkpoint's network, if it can propose actions for `data`.
fn backup_proposer<'p>(
    p: &'p Checkpoint,
    data: &Dataset,
    norm: &Normalizer,
) -> Result<&'p NetParams> {
    anyhow::ensure!(
        p.role == Role::Proposer,
        "the Q-learning critic needs a proposer checkpoint, got a {:?} one",
        p.role
    );
    let [net] = &p.nets[..] else {
        anyhow::bail!(
            "a proposer checkpoint holds one network, this one {}",
            p.nets.len()
        );
    };
    let (od, ad) = (data.obs_dim, data.action_dim);
    anyhow::ensure!(
        net.spec.input as usize == 2 * od + ad + 1 && net.spec.output as usize == ad,
        "the proposer maps {} inputs to {} actions; this dataset needs {} to {}",
        net.spec.input,
        net.spec.output,
        2 * od + ad + 1,
        ad
    );
    anyhow::ensure!(
        &p.normalizer == norm,
        "the proposer was trained with other observation statistics: train the critic on its dataset ({})",
        p.dataset
    );
    Ok(net)
}

/// Trains a critic and returns its last checkpoint; `proposer` as for
/// [`CriticTrainer::new`].
pub fn train(
    data: &Dataset,
    source: &DataSource,
    cfg: &RunConfig,
    ccfg: &CriticConfig,
    proposer: Option<&Checkpoint>,
    dir: &Path,
    multi: Option<&indicatif::MultiProgress>,
) -> Result<Checkpoint> {
    let origin = proposer.map(|p| ProposerOrigin {
        step: p.step,
        dataset_sha256: &p.dataset_sha256,
    });
    let full = FullConfig {
        run: cfg,
        critic: ccfg,
        proposer: origin,
    };
    match cfg.engine.backend {
        Backend::Fused => run(
            CriticTrainer::<Fused>::new(data, cfg, ccfg, proposer)?,
            source,
            &full,
            dir,
            multi,
        ),
        Backend::Candle => run(
            CriticTrainer::<CandleNets>::new(data, cfg, ccfg, proposer)?,
            source,
            &full,
            dir,
            multi,
        ),
    }
}

fn run<E: Ensemble>(
    mut t: CriticTrainer<'_, E>,
    source: &DataSource,
    full: &FullConfig,
    dir: &Path,
    multi: Option<&indicatif::MultiProgress>,
) -> Result<Checkpoint> {
    let (cfg, ccfg) = (full.run, full.critic);
    let (mut run, state) = RunDir::open(dir, full, source)?;
    if let Some(s) = &state {
        t.restore(s)?;
    }
    let label = match ccfg.kind {
        CriticKind::Transitive => "trl",
        CriticKind::Iql => "iql",
        CriticKind::QLearning => "q-learning",
    };
    let bar = progress(multi, cfg.steps, label);
    bar.set_position(t.steps_done);
    let role = Role::Critic(ccfg.kind);
    // A coupled actor: a run folder of its own, whose state is the critic's.
    let mut actor_run = match ccfg.fm_iql_alpha.or(ccfg.trl_rpg_lambda) {
        Some(_) => Some(RunDir::beside(
            &dir.join(ACTOR_DIR),
            full,
            state.as_ref().map(|s| s.step),
        )?),
        None => None,
    };
    for step in t.steps_done + 1..=cfg.steps {
        let metrics = t.step()?;
        bar.inc(1);
        if step % 100 == 0 || step == cfg.steps {
            bar.set_message(format!("loss {:.4}", metrics[0].1));
            let mut line = serde_json::json!({ "step": step });
            for (k, v) in &metrics {
                line[*k] = serde_json::json!(v);
            }
            run.log(line)?;
            if let Some(actor_run) = &mut actor_run {
                let mut line = serde_json::json!({ "step": step });
                for (k, v) in metrics.iter().filter(|(k, _)| k.starts_with("actor_")) {
                    line[&k["actor_".len()..]] = serde_json::json!(v);
                }
                actor_run.log(line)?;
            }
        }
        if step % cfg.checkpoint_every == 0 || step == cfg.steps {
            let ckpt = Checkpoint::new(role, step, t.nets()?, t.normalizer(), source, cfg);
            run.checkpoint(&ckpt, step == cfg.steps)?;
            if let (Some(actor_run), Some((role, nets))) = (&mut actor_run, t.actor_nets()?) {
                let ckpt = Checkpoint::new(role, step, nets, t.normalizer(), source, cfg);
                actor_run.checkpoint(&ckpt, step == cfg.steps)?;
            }
            if step < cfg.steps {
                run.save_state(t.state())?;
            }
        }
    }
    run.finish(cfg.steps)?;
    bar.finish();
    Ok(Checkpoint::new(
        role,
        cfg.steps,
        t.nets()?,
        t.normalizer(),
        source,
        cfg,
    ))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bench::{synthetic_dataset, Dims};
    use crate::train::engine::{Engine, Precision};
    use crate::train::proposer::ProposerTrainer;
    use crate::train::LrSchedule;

    /// A setting a trainer refuses: what its error names, and how to set it.
    type Spoil<C> = (&'static str, fn(&mut C));

    fn config(precision: Precision) -> RunConfig {
        RunConfig {
            steps: 0,
            batch: 64,
            lr: 3e-4,
            lr_schedule: LrSchedule::Constant,
            hidden: vec![32, 32],
            seed: 0,
            gamma: 0.99,
            tau: 0.005,
            checkpoint_every: u64::MAX,
            engine: Engine {
                backend: Backend::Fused,
                precision,
            },
        }
    }

    /// After its first step, a fused bf16 training step (sampling, forward
    /// and backward passes, losses, Adam, Polyak) allocates nothing. (In f32
    /// the `gemm` crate allocates its packing buffers inside each matmul.)
    #[test]
    fn fused_steps_allocate_nothing_once_warm() {
        let data = synthetic_dataset(Dims::Paper);
        let precision = Precision::Bf16;
        let cfg = config(precision);
        let mut p = ProposerTrainer::<Fused>::new(&data, &cfg).unwrap();
        p.step().unwrap();
        let before = crate::testing::allocations();
        for _ in 0..5 {
            p.step().unwrap();
        }
        assert_eq!(
            crate::testing::allocations() - before,
            0,
            "proposer, {precision:?}"
        );
        let proposer = proposer_checkpoint(&p, &cfg);
        for kind in [
            CriticKind::Transitive,
            CriticKind::Iql,
            CriticKind::QLearning,
        ] {
            let backup = (kind == CriticKind::QLearning).then_some(&proposer);
            let ccfg = CriticConfig::default_for(kind);
            let mut c = CriticTrainer::<Fused>::new(&data, &cfg, &ccfg, backup).unwrap();
            c.step().unwrap();
            let before = crate::testing::allocations();
            for _ in 0..5 {
                c.step().unwrap();
            }
            assert_eq!(
                crate::testing::allocations() - before,
                0,
                "{kind:?} critic, {precision:?}"
            );
        }
        // The count moves at all, or the allocator is not installed.
        let before = crate::testing::allocations();
        drop(std::hint::black_box(vec![0u8; 16]));
        assert!(crate::testing::allocations() > before);
    }

    /// Each critic setting out of its range, refused with what was wrong.
    #[test]
    fn critic_settings_that_cannot_train_are_refused() {
        let data = synthetic_dataset(Dims::Pointmaze);
        let cfg = config(Precision::F32);
        let bad: [Spoil<CriticConfig>; 10] = [
            ("first-layer scale", |c| c.first_layer_scale = 0.0),
            ("first-layer scale", |c| c.first_layer_scale = -1.0),
            ("first-layer scale", |c| c.first_layer_scale = f64::NAN),
            ("first-layer scale", |c| c.first_layer_scale = f64::INFINITY),
            ("stitched share", |c| c.stitch = 1.5),
            ("stitched share", |c| c.stitch = f64::NAN),
            ("at least one random row", |c| c.random_goal_candidates = 0),
            ("only the transitive critic", |c| {
                c.kind = CriticKind::Iql;
                c.stitch = 0.5;
            }),
            ("at least one step", |c| {
                c.kind = CriticKind::Iql;
                c.n_step = 0;
            }),
            ("no rewards to sum", |c| c.n_step = 4),
        ];
        for (what, spoil) in bad {
            let mut ccfg = CriticConfig::default_for(CriticKind::Transitive);
            spoil(&mut ccfg);
            let err = CriticTrainer::<Fused>::new(&data, &cfg, &ccfg, None).err();
            let msg = err.map(|e| e.to_string()).unwrap_or_default();
            assert!(msg.contains(what), "{what}: {msg:?}");
        }
    }

    /// Each setting a run cannot train with, refused by the proposer's and
    /// the critic's trainers alike, with what was wrong.
    #[test]
    fn run_settings_that_cannot_train_are_refused() {
        let data = synthetic_dataset(Dims::Pointmaze);
        let ccfg = CriticConfig::default_for(CriticKind::Transitive);
        let bad: [Spoil<RunConfig>; 7] = [
            ("batch", |c| c.batch = 0),
            ("checkpoints", |c| c.checkpoint_every = 0),
            ("width", |c| c.hidden = vec![8, 0]),
            ("learning rate", |c| c.lr = f64::NAN),
            ("discount", |c| c.gamma = 1.0),
            ("Polyak", |c| c.tau = 0.0),
            ("Polyak", |c| c.tau = 1.5),
        ];
        for (what, spoil) in bad {
            let mut cfg = config(Precision::F32);
            spoil(&mut cfg);
            let critic = CriticTrainer::<Fused>::new(&data, &cfg, &ccfg, None).err();
            let proposer = ProposerTrainer::<Fused>::new(&data, &cfg).err();
            for err in [critic, proposer] {
                let msg = err.map(|e| e.to_string()).unwrap_or_default();
                assert!(msg.contains(what), "{what}: {msg:?}");
            }
        }
    }

    fn proposer_checkpoint<E: Ensemble>(p: &ProposerTrainer<E>, cfg: &RunConfig) -> Checkpoint {
        let source = DataSource {
            name: "synthetic".into(),
            sha256: String::new(),
        };
        Checkpoint::new(
            Role::Proposer,
            0,
            p.nets().unwrap(),
            p.normalizer(),
            &source,
            cfg,
        )
    }

    /// The IQL critic trains to the bit as it does without FM-IQL's actor
    /// beside it (the actor only reads it, from a random stream of its own),
    /// while the actor trains: its weighted loss falls.
    #[test]
    fn the_iql_critic_does_not_depend_on_the_actor_beside_it() {
        let data = synthetic_dataset(Dims::Pointmaze);
        let cfg = config(Precision::F32);
        let alone = CriticConfig::default_for(CriticKind::Iql);
        let coupled = CriticConfig {
            fm_iql_alpha: Some(2.5),
            ..alone.clone()
        };
        let mut a = CriticTrainer::<Fused>::new(&data, &cfg, &alone, None).unwrap();
        let mut b = CriticTrainer::<Fused>::new(&data, &cfg, &coupled, None).unwrap();
        let mut actor_loss = Vec::new();
        for _ in 0..200 {
            let (ma, mb) = (a.step().unwrap(), b.step().unwrap());
            assert_eq!(&mb[..ma.len()], &ma[..], "the critic's metrics");
            let (name, l) = mb[ma.len()];
            assert_eq!(name, "actor_loss");
            actor_loss.push(l);
        }
        let params = |t: &CriticTrainer<Fused>| -> Vec<Vec<f32>> {
            t.nets().unwrap().into_iter().map(|n| n.params).collect()
        };
        assert_eq!(params(&a), params(&b));
        assert!(a.actor_nets().unwrap().is_none());
        assert!(matches!(
            b.actor_nets().unwrap(),
            Some((Role::Proposer, nets)) if nets.len() == 1
        ));
        let mean = |xs: &[f32]| xs.iter().sum::<f32>() / xs.len() as f32;
        let (first, last) = (mean(&actor_loss[..20]), mean(&actor_loss[180..]));
        assert!(
            last < 0.8 * first,
            "the actor's loss went {first} -> {last}"
        );
    }

    /// TRL-RPG's actor beside a transitive critic: the critic trains to the
    /// bit as alone, in both backends, while the actor learns (its BC term
    /// falls as its actions leave the noise for the data's; the learning
    /// test shows them climb the critic) and its checkpoint is a one-step
    /// actor's.
    #[test]
    fn the_transitive_critic_does_not_depend_on_the_actor_beside_it() {
        fn check<E: Ensemble>(engine: Engine) {
            let data = synthetic_dataset(Dims::Pointmaze);
            let cfg = RunConfig {
                engine,
                ..config(Precision::F32)
            };
            let alone = CriticConfig::default_for(CriticKind::Transitive);
            let coupled = CriticConfig {
                trl_rpg_lambda: Some(1.0),
                ..alone.clone()
            };
            let mut a = CriticTrainer::<E>::new(&data, &cfg, &alone, None).unwrap();
            let mut b = CriticTrainer::<E>::new(&data, &cfg, &coupled, None).unwrap();
            let mut bc = Vec::new();
            for _ in 0..200 {
                let (ma, mb) = (a.step().unwrap(), b.step().unwrap());
                assert_eq!(&mb[..ma.len()], &ma[..], "the critic's metrics");
                assert_eq!(mb[ma.len()].0, "actor_loss");
                assert_eq!(mb[ma.len() + 1].0, "actor_bc");
                bc.push(mb[ma.len() + 1].1);
            }
            let params = |t: &CriticTrainer<E>| -> Vec<Vec<f32>> {
                t.nets().unwrap().into_iter().map(|n| n.params).collect()
            };
            assert_eq!(params(&a), params(&b));
            assert!(a.actor_nets().unwrap().is_none());
            assert!(matches!(
                b.actor_nets().unwrap(),
                Some((Role::OneStepActor, nets)) if nets.len() == 1
            ));
            // From noise actions toward the data's: the BC term falls.
            let mean = |xs: &[f32]| xs.iter().sum::<f32>() / xs.len() as f32;
            let (first, last) = (mean(&bc[..20]), mean(&bc[180..]));
            assert!(last < 0.5 * first, "the BC term went {first} -> {last}");
        }
        check::<Fused>(Engine::DEFAULT);
        check::<CandleNets>(Engine::CANDLE);
    }

    /// Each coupled actor with the wrong critic kind or a weight that is not a
    /// number of at least 0: refused, saying why; at 0 it trains.
    #[test]
    fn a_coupled_actor_needs_its_critic_and_a_real_weight() {
        let data = synthetic_dataset(Dims::Pointmaze);
        let cfg = config(Precision::F32);
        let refusal = |ccfg: CriticConfig| {
            CriticTrainer::<Fused>::new(&data, &cfg, &ccfg, None)
                .err()
                .map(|e| e.to_string())
                .unwrap_or_default()
        };
        let fm_iql = |kind, alpha| CriticConfig {
            fm_iql_alpha: Some(alpha),
            ..CriticConfig::default_for(kind)
        };
        assert!(refusal(fm_iql(CriticKind::Transitive, 2.5)).contains("IQL critic"));
        assert!(refusal(fm_iql(CriticKind::Iql, f64::NAN)).contains("alpha"));
        assert!(refusal(fm_iql(CriticKind::Iql, -1.0)).contains("alpha"));
        assert_eq!(refusal(fm_iql(CriticKind::Iql, 0.0)), "");
        let trl_rpg = |kind, lambda| CriticConfig {
            trl_rpg_lambda: Some(lambda),
            ..CriticConfig::default_for(kind)
        };
        assert!(refusal(trl_rpg(CriticKind::Iql, 1.0)).contains("transitive critic"));
        assert!(refusal(trl_rpg(CriticKind::Transitive, f64::INFINITY)).contains("lambda"));
        assert!(refusal(trl_rpg(CriticKind::Transitive, -1.0)).contains("lambda"));
        assert_eq!(refusal(trl_rpg(CriticKind::Transitive, 0.0)), "");
    }

    /// Q-learning without a proposer, with one for other data, with a critic
    /// in its place, and a proposer given to another critic: each refused,
    /// saying why.
    #[test]
    fn the_q_learning_critic_takes_only_a_matching_proposer() {
        let cfg = config(Precision::F32);
        let maze = synthetic_dataset(Dims::Pointmaze);
        let paper = synthetic_dataset(Dims::Paper);
        let q = CriticConfig::default_for(CriticKind::QLearning);
        let p = proposer_checkpoint(&ProposerTrainer::<Fused>::new(&maze, &cfg).unwrap(), &cfg);
        let refusal = |data, ccfg: &CriticConfig, proposer| {
            let err = CriticTrainer::<Fused>::new(data, &cfg, ccfg, proposer).err();
            err.map(|e| e.to_string()).unwrap_or_default()
        };
        assert!(refusal(&maze, &q, None).contains("--proposer"));
        assert!(refusal(&paper, &q, Some(&p)).contains("inputs"));
        let not_a_proposer = Checkpoint {
            role: Role::Critic(CriticKind::Iql),
            ..p.clone()
        };
        assert!(refusal(&maze, &q, Some(&not_a_proposer)).contains("proposer checkpoint"));
        let other_stats = Checkpoint {
            normalizer: Normalizer {
                mean: vec![9.0; 2],
                std: vec![1.0; 2],
            },
            ..p.clone()
        };
        assert!(refusal(&maze, &q, Some(&other_stats)).contains("observation statistics"));
        let trl = CriticConfig::default_for(CriticKind::Transitive);
        assert!(refusal(&maze, &trl, Some(&p)).contains("only the Q-learning critic"));
        assert!(CriticTrainer::<Fused>::new(&maze, &cfg, &q, Some(&p)).is_ok());
    }
}
