//! Critics, trained apart from the frozen proposer:
//!
//! - *transitive* (TRL): Q = sigmoid(logit) ~ gamma^distance on in-trajectory
//!   goals, target = Qbar(s_i, a_i, s_w) * Qbar(s_w, a_w, g) through a
//!   midpoint w strictly between start and goal (exact gamma^m for one-step
//!   halves), weighted by an expectile and by (1 / (1 + d))^lambda; no
//!   rewards, no long bootstrap chains;
//! - *IQL*: V by expectile regression toward min Qbar on dataset actions, Q
//!   toward r + gamma * mask * V(s', g), with rewards from goal indices.
//!
//! Both keep a twin ensemble with Polyak-averaged targets.

use super::batch::{IqlBatch, TransitiveBatch};
use super::engine::{Backend, CandleNets, Ensemble, Fused};
use super::loss::{self, TransitiveWeights};
use super::{progress, Checkpoint, DataSource, NetParams, Normalizer, Role, RunConfig, RunDir};
use crate::data::sampler::{GoalMix, Sampler};
use crate::data::Dataset;
use crate::nets::spread_first_layer;
use anyhow::Result;
use dpx_shared::{CriticKind, NetSpec};
use rand::SeedableRng;
use serde::{Deserialize, Serialize};
use std::path::Path;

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
    /// Goal mixture (current, geometric, trajectory, random); TRL needs goals
    /// on the start's own trajectory, so its random share must be 0.
    pub goals: [f64; 4],
    /// Width of the first layer's initial weights against Glorot's, with
    /// biases spread to match ([`spread_first_layer`]); 1 is plain Glorot.
    #[serde(default = "CriticConfig::glorot_first_layer")]
    pub first_layer_scale: f64,
}

impl CriticConfig {
    /// The `first_layer_scale` of plain Glorot, every critic's default.
    pub const GLOROT_FIRST_LAYER: f64 = 1.0;

    fn glorot_first_layer() -> f64 {
        Self::GLOROT_FIRST_LAYER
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
                goals: [0.0, 1.0, 0.0, 0.0],
                first_layer_scale: Self::GLOROT_FIRST_LAYER,
            },
            _ => Self {
                kind,
                ensemble: 2,
                expectile: 0.9,
                distance_lambda: 0.0,
                goals: [v.cur, v.geom, v.traj, v.rand],
                first_layer_scale: Self::GLOROT_FIRST_LAYER,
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
}

/// Named values of one step, for the metrics log.
pub type Metrics = heapless::Vec<(&'static str, f32), 4>;

/// What each critic kind keeps besides the twin and its targets.
enum Extra<E> {
    Transitive {
        batch: TransitiveBatch,
        /// Sigmoid of the targets' values of the halves, `[E][2 rows]`.
        halves_q: Vec<f32>,
    },
    Iql {
        batch: IqlBatch,
        value: E,
        qmin: Vec<f32>,
        y: Vec<f32>,
        dv: Vec<f32>,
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
    rng: rand::rngs::StdRng,
}

impl<'d, E: Ensemble> CriticTrainer<'d, E> {
    /// Fresh networks for `data`; the Q-learning critic is refused.
    pub fn new(data: &'d Dataset, cfg: &RunConfig, ccfg: &CriticConfig) -> Result<Self> {
        if ccfg.kind == CriticKind::QLearning {
            anyhow::bail!(
                "the Q-learning critic is not implemented yet; train a transitive or IQL critic"
            );
        }
        anyhow::ensure!(
            ccfg.first_layer_scale.is_finite() && ccfg.first_layer_scale > 0.0,
            "the first-layer scale must be a positive number, got {}",
            ccfg.first_layer_scale
        );
        let mut rng = rand::rngs::StdRng::seed_from_u64(cfg.seed ^ 0x5eed_c417);
        let (od, ad) = (data.obs_dim, data.action_dim);
        let spec = |input| NetSpec::new(input, &cfg.hidden, 1).map_err(|e| anyhow::anyhow!("{e}"));
        let qspec = spec(2 * od + ad)?;
        let init: Vec<Vec<f32>> = (0..ccfg.ensemble)
            .map(|_| spread_first_layer(&qspec, ccfg.first_layer_scale as f32, &mut rng))
            .collect();
        let online = E::build(&cfg.engine, &qspec, &init, Some(cfg.lr))?;
        let targets = E::build(&cfg.engine, &qspec, &init, None)?;
        let extra = match ccfg.kind {
            CriticKind::Iql => {
                let vspec = spec(2 * od)?;
                let v0 = spread_first_layer(&vspec, ccfg.first_layer_scale as f32, &mut rng);
                Extra::Iql {
                    batch: IqlBatch::default(),
                    value: E::build(&cfg.engine, &vspec, &[v0], Some(cfg.lr))?,
                    qmin: Vec::new(),
                    y: Vec::new(),
                    dv: Vec::new(),
                }
            }
            _ => Extra::Transitive {
                batch: TransitiveBatch::default(),
                halves_q: Vec::new(),
            },
        };
        Ok(Self {
            sampler: Sampler::new(data, cfg.gamma),
            norm: Normalizer::of(data),
            cfg: cfg.clone(),
            ccfg: ccfg.clone(),
            online,
            targets,
            extra,
            d: Vec::new(),
            rng,
        })
    }

    /// One gradient step of every network, then the Polyak update.
    pub fn step(&mut self) -> Result<Metrics> {
        let b = self.cfg.batch;
        let gamma = self.cfg.gamma as f32;
        let mut m = Metrics::new();
        let mut put = |k, v| {
            let _ = m.push((k, v));
        };
        match &mut self.extra {
            Extra::Transitive { batch, halves_q } => {
                batch.sample(&self.sampler, &self.norm, self.ccfg.mix(), b, &mut self.rng);
                let tq = self.targets.forward(&batch.halves, 2 * b)?;
                halves_q.clear();
                halves_q.extend(tq.iter().map(|&x| dpx_mlp::sigmoid(x)));
                let logits = self.online.forward_train(&batch.main, b)?;
                self.d.resize(logits.len(), 0.0);
                let weights = TransitiveWeights {
                    gamma,
                    expectile: self.ccfg.expectile as f32,
                    distance_lambda: self.ccfg.distance_lambda as f32,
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
            } => {
                batch.sample(&self.sampler, &self.norm, self.ccfg.mix(), b, &mut self.rng);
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
                        .zip(&batch.mask)
                        .zip(vn)
                        .map(|((r, m), v)| r + gamma * m * v),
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
        }
        self.targets.polyak_from(&self.online, self.cfg.tau)?;
        Ok(m)
    }

    /// The critic members as checkpoint entries.
    pub fn nets(&self) -> Result<Vec<NetParams>> {
        self.online.params()
    }

    /// The observation standardization it trains with.
    pub fn normalizer(&self) -> &Normalizer {
        &self.norm
    }
}

/// Trains a critic and returns its last checkpoint.
pub fn train(
    data: &Dataset,
    source: &DataSource,
    cfg: &RunConfig,
    ccfg: &CriticConfig,
    dir: &Path,
    multi: Option<&indicatif::MultiProgress>,
) -> Result<Checkpoint> {
    match cfg.engine.backend {
        Backend::Fused => run(
            CriticTrainer::<Fused>::new(data, cfg, ccfg)?,
            source,
            cfg,
            ccfg,
            dir,
            multi,
        ),
        Backend::Candle => run(
            CriticTrainer::<CandleNets>::new(data, cfg, ccfg)?,
            source,
            cfg,
            ccfg,
            dir,
            multi,
        ),
    }
}

fn run<E: Ensemble>(
    mut t: CriticTrainer<'_, E>,
    source: &DataSource,
    cfg: &RunConfig,
    ccfg: &CriticConfig,
    dir: &Path,
    multi: Option<&indicatif::MultiProgress>,
) -> Result<Checkpoint> {
    let mut run = RunDir::create(
        dir,
        &FullConfig {
            run: cfg,
            critic: ccfg,
        },
    )?;
    let label = match ccfg.kind {
        CriticKind::Transitive => "trl",
        _ => "iql",
    };
    let bar = progress(multi, cfg.steps, label);
    let role = Role::Critic(ccfg.kind);
    for step in 1..=cfg.steps {
        let metrics = t.step()?;
        bar.inc(1);
        if step % 100 == 0 || step == cfg.steps {
            bar.set_message(format!("loss {:.4}", metrics[0].1));
            let mut line = serde_json::json!({ "step": step });
            for (k, v) in &metrics {
                line[*k] = serde_json::json!(v);
            }
            run.log(line)?;
        }
        if step % cfg.checkpoint_every == 0 || step == cfg.steps {
            let ckpt = Checkpoint::new(role, step, t.nets()?, t.normalizer(), source, cfg);
            run.checkpoint(&ckpt, step == cfg.steps)?;
        }
    }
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

    fn config(precision: Precision) -> RunConfig {
        RunConfig {
            steps: 0,
            batch: 64,
            lr: 3e-4,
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
        for kind in [CriticKind::Transitive, CriticKind::Iql] {
            let mut c =
                CriticTrainer::<Fused>::new(&data, &cfg, &CriticConfig::default_for(kind)).unwrap();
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

    #[test]
    fn a_first_layer_scale_that_is_not_a_positive_number_is_refused() {
        let data = synthetic_dataset(Dims::Pointmaze);
        let cfg = config(Precision::F32);
        for scale in [0.0, -1.0, f64::NAN, f64::INFINITY] {
            let ccfg = CriticConfig {
                first_layer_scale: scale,
                ..CriticConfig::default_for(CriticKind::Transitive)
            };
            let err = CriticTrainer::<Fused>::new(&data, &cfg, &ccfg).err();
            let msg = err.map(|e| e.to_string()).unwrap_or_default();
            assert!(msg.contains("first-layer scale"), "{scale}: {msg:?}");
        }
    }
}
