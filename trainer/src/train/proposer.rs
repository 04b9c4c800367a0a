//! The FM-BC proposer: a velocity field v(s, g, x_t, t) trained by flow
//! matching on dataset actions with trajectory goals, then frozen. It never
//! sees a critic value.

use super::{progress, Checkpoint, DataSource, Normalizer, Role, RunConfig, RunDir};
use crate::data::sampler::{GoalMix, Sampler};
use crate::data::Dataset;
use crate::nets::{matrix, Mlp};
use anyhow::Result;
use candle_core::Device;
use candle_nn::{AdamW, Optimizer, ParamsAdamW};
use dpx_shared::NetSpec;
use rand::{RngExt, SeedableRng};
use rand_distr::{Distribution, StandardNormal};
use std::path::Path;

/// Trains the proposer and returns its last checkpoint.
pub fn train(
    data: &Dataset,
    source: &DataSource,
    cfg: &RunConfig,
    dir: &Path,
    multi: Option<&indicatif::MultiProgress>,
) -> Result<Checkpoint> {
    let dev = Device::Cpu;
    let mut rng = rand::rngs::StdRng::seed_from_u64(cfg.seed);
    let (od, ad) = (data.obs_dim, data.action_dim);
    let spec =
        NetSpec::new(2 * od + ad + 1, &cfg.hidden, ad).map_err(|e| anyhow::anyhow!("{e}"))?;
    let net = Mlp::new(spec, &mut rng, &dev)?;
    let mut opt = AdamW::new(
        net.vars(),
        ParamsAdamW {
            lr: cfg.lr,
            weight_decay: 0.0,
            ..Default::default()
        },
    )?;
    let norm = Normalizer::of(data);
    let sampler = Sampler::new(data, cfg.gamma);
    let mut run = RunDir::create(dir, cfg)?;
    let bar = progress(multi, cfg.steps, "proposer");
    let width = 2 * od + ad + 1;
    for step in 1..=cfg.steps {
        let mut x = Vec::with_capacity(cfg.batch * width);
        let mut target = Vec::with_capacity(cfg.batch * ad);
        for _ in 0..cfg.batch {
            let i = sampler.start(&mut rng);
            let g = sampler.goal(i, GoalMix::ACTOR, &mut rng);
            norm.push(data.obs(i), &mut x);
            norm.push(data.obs(g), &mut x);
            let t: f32 = rng.random::<f32>();
            for &x1 in data.action(i) {
                let x0: f32 = StandardNormal.sample(&mut rng);
                x.push((1.0 - t) * x0 + t * x1);
                target.push(x1 - x0);
            }
            x.push(t);
        }
        let v = net.forward(&matrix(x, width, &dev)?)?;
        let loss = (v - matrix(target, ad, &dev)?)?.sqr()?.mean_all()?;
        opt.backward_step(&loss)?;
        bar.inc(1);
        if step % 100 == 0 || step == cfg.steps {
            let l = loss.to_scalar::<f32>()?;
            bar.set_message(format!("loss {l:.4}"));
            run.log(serde_json::json!({ "step": step, "flow_loss": l }))?;
        }
        if step % cfg.checkpoint_every == 0 || step == cfg.steps {
            run.checkpoint(
                &Checkpoint::new(Role::Proposer, step, &[&net], &norm, source, cfg)?,
                step == cfg.steps,
            )?;
        }
    }
    bar.finish();
    Checkpoint::new(Role::Proposer, cfg.steps, &[&net], &norm, source, cfg)
}
