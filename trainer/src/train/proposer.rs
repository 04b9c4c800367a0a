//! The FM-BC proposer: a velocity field v(s, g, x_t, t) trained by flow
//! matching on dataset actions with trajectory goals, then frozen. It never
//! sees a critic value.

use super::batch::FlowBatch;
use super::engine::{Backend, CandleNets, Ensemble, Fused};
use super::resume::{self, TrainRng, TrainerState};
use super::{
    loss, progress, Checkpoint, DataSource, NetParams, Normalizer, Role, RunConfig, RunDir,
};
use crate::data::sampler::Sampler;
use crate::data::Dataset;
use crate::nets::glorot;
use anyhow::Result;
use dpx_shared::NetSpec;
use rand::SeedableRng;
use std::path::Path;

/// One proposer training run's state: the network, its batch and gradient
/// buffers, the sampler and the random stream.
pub struct ProposerTrainer<'d, E> {
    sampler: Sampler<'d>,
    norm: Normalizer,
    cfg: RunConfig,
    /// Steps taken, for the learning-rate schedule.
    steps_done: u64,
    net: E,
    batch: FlowBatch,
    d: Vec<f32>,
    rng: TrainRng,
}

impl<'d, E: Ensemble> ProposerTrainer<'d, E> {
    /// A fresh network for `data` under `cfg`.
    pub fn new(data: &'d Dataset, cfg: &RunConfig) -> Result<Self> {
        cfg.check()?;
        let mut rng = TrainRng::seed_from_u64(cfg.seed);
        let (od, ad) = (data.obs_dim, data.action_dim);
        let spec =
            NetSpec::new(2 * od + ad + 1, &cfg.hidden, ad).map_err(|e| anyhow::anyhow!("{e}"))?;
        let init = glorot(&spec, &mut rng);
        Ok(Self {
            sampler: Sampler::new(data, cfg.gamma),
            norm: Normalizer::of(data),
            cfg: cfg.clone(),
            steps_done: 0,
            net: E::build(&cfg.engine, &spec, &[init], Some(cfg.lr))?,
            batch: FlowBatch::default(),
            d: Vec::new(),
            rng,
        })
    }

    /// One gradient step; returns the flow-matching loss.
    pub fn step(&mut self) -> Result<f32> {
        self.steps_done += 1;
        self.net.set_lr(self.cfg.lr_at(self.steps_done))?;
        let rows = self.cfg.batch;
        self.batch
            .sample(&self.sampler, &self.norm, rows, &mut self.rng);
        let v = self.net.forward_train(&self.batch.x, rows)?;
        self.d.resize(v.len(), 0.0);
        let l = loss::flow_matching(v, &self.batch.target, &mut self.d);
        self.net.backward_step(&self.d)?;
        Ok(l)
    }

    /// The network as checkpoint entries.
    pub fn nets(&self) -> Result<Vec<NetParams>> {
        self.net.params()
    }

    /// Everything the next steps depend on, for a resumed run (none on a
    /// backend that cannot give its optimizer up).
    pub fn state(&self) -> Option<TrainerState> {
        Some(TrainerState {
            step: self.steps_done,
            nets: vec![self.net.state()?],
            rngs: vec![self.rng.clone()],
            bank: None,
        })
    }

    /// Takes up what [`Self::state`] gave.
    pub fn restore(&mut self, s: &TrainerState) -> Result<()> {
        self.net
            .restore(resume::next(&mut s.nets.iter(), "the proposer")?)?;
        self.rng = resume::next(&mut s.rngs.iter(), "the random stream")?.clone();
        self.steps_done = s.step;
        Ok(())
    }

    /// The observation standardization it trains with.
    pub fn normalizer(&self) -> &Normalizer {
        &self.norm
    }
}

/// Trains the proposer and returns its last checkpoint.
pub fn train(
    data: &Dataset,
    source: &DataSource,
    cfg: &RunConfig,
    dir: &Path,
    multi: Option<&indicatif::MultiProgress>,
) -> Result<Checkpoint> {
    match cfg.engine.backend {
        Backend::Fused => run(
            ProposerTrainer::<Fused>::new(data, cfg)?,
            source,
            cfg,
            dir,
            multi,
        ),
        Backend::Candle => run(
            ProposerTrainer::<CandleNets>::new(data, cfg)?,
            source,
            cfg,
            dir,
            multi,
        ),
    }
}

fn run<E: Ensemble>(
    mut t: ProposerTrainer<'_, E>,
    source: &DataSource,
    cfg: &RunConfig,
    dir: &Path,
    multi: Option<&indicatif::MultiProgress>,
) -> Result<Checkpoint> {
    let (mut run, state) = RunDir::open(dir, cfg, source)?;
    if let Some(s) = &state {
        t.restore(s)?;
    }
    let bar = progress(multi, cfg.steps, "proposer");
    bar.set_position(t.steps_done);
    for step in t.steps_done + 1..=cfg.steps {
        let l = t.step()?;
        bar.inc(1);
        if step % 100 == 0 || step == cfg.steps {
            bar.set_message(format!("loss {l:.4}"));
            run.log(serde_json::json!({ "step": step, "flow_loss": l }))?;
        }
        if step % cfg.checkpoint_every == 0 || step == cfg.steps {
            let ckpt =
                Checkpoint::new(Role::Proposer, step, t.nets()?, t.normalizer(), source, cfg);
            run.checkpoint(&ckpt, step == cfg.steps)?;
            if step < cfg.steps {
                run.save_state(t.state())?;
            }
        }
    }
    run.finish(cfg.steps)?;
    bar.finish();
    Ok(Checkpoint::new(
        Role::Proposer,
        cfg.steps,
        t.nets()?,
        t.normalizer(),
        source,
        cfg,
    ))
}
