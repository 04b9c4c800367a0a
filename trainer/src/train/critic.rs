//! Critics, trained apart from the frozen proposer:
//!
//! - *transitive* (TRL): Q = sigmoid(logit) ~ gamma^distance on in-trajectory
//!   geometric goals, target = Qbar(s_i, a_i, s_w) * Qbar(s_w, a_w, g) through
//!   a midpoint w (exact gamma^m for one-step halves), weighted by an expectile
//!   and by (1 / (1 + d))^lambda; no rewards, no long bootstrap chains;
//! - *IQL*: V by expectile regression toward min Qbar on dataset actions, Q
//!   toward r + gamma * mask * V(s', g), with rewards from goal indices.
//!
//! Both keep a twin ensemble with Polyak-averaged targets.

use super::{progress, Checkpoint, DataSource, Normalizer, Role, RunConfig, RunDir};
use crate::data::sampler::{GoalMix, Sampler};
use crate::data::Dataset;
use crate::nets::{column, matrix, Mlp};
use anyhow::Result;
use candle_core::{Device, Tensor};
use candle_nn::{AdamW, Optimizer, ParamsAdamW};
use dpx_shared::{CriticKind, NetSpec};
use rand::{RngExt, SeedableRng};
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
}

impl CriticConfig {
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
            },
            _ => Self {
                kind,
                ensemble: 2,
                expectile: 0.9,
                distance_lambda: 0.0,
                goals: [v.cur, v.geom, v.traj, v.rand],
            },
        }
    }
}

#[derive(Serialize)]
struct FullConfig<'a> {
    run: &'a RunConfig,
    critic: &'a CriticConfig,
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
    if ccfg.kind == CriticKind::QLearning {
        anyhow::bail!(
            "the Q-learning critic is not implemented yet; use --critic transitive or --critic iql"
        );
    }
    let dev = Device::Cpu;
    let mut rng = rand::rngs::StdRng::seed_from_u64(cfg.seed ^ 0x5eed_c417);
    let (od, ad) = (data.obs_dim, data.action_dim);
    let qspec = NetSpec::new(2 * od + ad, &cfg.hidden, 1).map_err(|e| anyhow::anyhow!("{e}"))?;
    let members: Vec<Mlp> = (0..ccfg.ensemble)
        .map(|_| Mlp::new(qspec.clone(), &mut rng, &dev))
        .collect::<candle_core::Result<_>>()?;
    let targets: Vec<Mlp> = members
        .iter()
        .map(|m| m.duplicate(&dev))
        .collect::<candle_core::Result<_>>()?;
    let value = match ccfg.kind {
        CriticKind::Iql => Some(Mlp::new(
            NetSpec::new(2 * od, &cfg.hidden, 1).map_err(|e| anyhow::anyhow!("{e}"))?,
            &mut rng,
            &dev,
        )?),
        _ => None,
    };
    let mut vars: Vec<_> = members.iter().flat_map(|m| m.vars()).collect();
    if let Some(v) = &value {
        vars.extend(v.vars());
    }
    let mut opt = AdamW::new(
        vars,
        ParamsAdamW {
            lr: cfg.lr,
            weight_decay: 0.0,
            ..Default::default()
        },
    )?;
    let norm = Normalizer::of(data);
    let sampler = Sampler::new(data, cfg.gamma);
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
        let metrics = match ccfg.kind {
            CriticKind::Transitive => trl_step(
                &sampler, &norm, &members, &targets, ccfg, cfg, &mut opt, &mut rng, &dev,
            )?,
            _ => iql_step(
                &sampler,
                &norm,
                &members,
                &targets,
                value.as_ref().expect("IQL has V"),
                ccfg,
                cfg,
                &mut opt,
                &mut rng,
                &dev,
            )?,
        };
        for (t, m) in targets.iter().zip(&members) {
            t.polyak(m, cfg.tau)?;
        }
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
            let nets: Vec<&Mlp> = members.iter().collect();
            run.checkpoint(
                &Checkpoint::new(role, step, &nets, &norm, source, cfg)?,
                step == cfg.steps,
            )?;
        }
    }
    bar.finish();
    let nets: Vec<&Mlp> = members.iter().collect();
    Checkpoint::new(role, cfg.steps, &nets, &norm, source, cfg)
}

type Metrics = Vec<(&'static str, f32)>;

fn row(norm: &Normalizer, x: &mut Vec<f32>, s: &[f32], g: &[f32], a: &[f32]) {
    norm.push(s, x);
    norm.push(g, x);
    x.extend_from_slice(a);
}

/// Numerically stable binary cross-entropy on logits, per element.
fn bce_with_logits(logit: &Tensor, target: &Tensor) -> candle_core::Result<Tensor> {
    let soft = (logit.abs()?.neg()?.exp()? + 1.0)?.log()?;
    (logit.relu()? - (logit * target)?)? + soft
}

#[allow(clippy::too_many_arguments)]
fn trl_step(
    s: &Sampler,
    norm: &Normalizer,
    members: &[Mlp],
    targets: &[Mlp],
    c: &CriticConfig,
    cfg: &RunConfig,
    opt: &mut AdamW,
    rng: &mut impl rand::Rng,
    dev: &Device,
) -> Result<Metrics> {
    let d = s.data;
    let w = 2 * d.obs_dim + d.action_dim;
    let b = cfg.batch;
    let mix = GoalMix {
        cur: c.goals[0],
        geom: c.goals[1],
        traj: c.goals[2],
        rand: 0.0,
    };
    let (mut main, mut halves) = (Vec::with_capacity(b * w), Vec::with_capacity(2 * b * w));
    let mut dist = Vec::with_capacity(b);
    for _ in 0..b {
        let i = s.start(rng);
        let j = s.goal(i, mix, rng);
        let k = j - i;
        let mid = if k > 0 { rng.random_range(i..j) } else { i };
        row(norm, &mut main, d.obs(i), d.obs(j), d.action(i));
        row(norm, &mut halves, d.obs(i), d.obs(mid), d.action(i));
        row(norm, &mut halves, d.obs(mid), d.obs(j), d.action(mid));
        dist.push((mid - i, k - (mid - i)));
    }
    let main = matrix(main, w, dev)?;
    let halves = matrix(halves, w, dev)?;
    let gamma = cfg.gamma as f32;
    let mut loss = Tensor::zeros((), candle_core::DType::F32, dev)?;
    let mut q_mean = 0.0;
    for (m, t) in members.iter().zip(targets) {
        let tq = column(&candle_nn::ops::sigmoid(&t.forward(&halves)?)?)?;
        let logit = m.forward(&main)?.flatten_all()?;
        let q = column(&candle_nn::ops::sigmoid(&logit)?)?;
        let mut target = Vec::with_capacity(b);
        let mut weight = Vec::with_capacity(b);
        for (r, &(m1, m2)) in dist.iter().enumerate() {
            let first = if m1 <= 1 {
                gamma.powi(m1 as i32)
            } else {
                tq[2 * r]
            };
            let second = if m2 <= 1 {
                gamma.powi(m2 as i32)
            } else {
                tq[2 * r + 1]
            };
            let y = (first * second).clamp(1e-6, 1.0);
            let dd = y.ln() / gamma.ln();
            let expectile = if y > q[r] {
                c.expectile
            } else {
                1.0 - c.expectile
            } as f32;
            weight.push(expectile * (1.0 / (1.0 + dd)).powf(c.distance_lambda as f32));
            target.push(y);
        }
        q_mean += q.iter().sum::<f32>() / b as f32;
        let target = Tensor::from_vec(target, b, dev)?;
        let weight = Tensor::from_vec(weight, b, dev)?;
        loss = (loss + (bce_with_logits(&logit, &target)? * weight)?.mean_all()?)?;
    }
    opt.backward_step(&loss)?;
    Ok(vec![
        ("loss", loss.to_scalar::<f32>()?),
        ("q_mean", q_mean / members.len() as f32),
    ])
}

#[allow(clippy::too_many_arguments)]
fn iql_step(
    s: &Sampler,
    norm: &Normalizer,
    members: &[Mlp],
    targets: &[Mlp],
    value: &Mlp,
    c: &CriticConfig,
    cfg: &RunConfig,
    opt: &mut AdamW,
    rng: &mut impl rand::Rng,
    dev: &Device,
) -> Result<Metrics> {
    let d = s.data;
    let (od, ad) = (d.obs_dim, d.action_dim);
    let b = cfg.batch;
    let mix = GoalMix {
        cur: c.goals[0],
        geom: c.goals[1],
        traj: c.goals[2],
        rand: c.goals[3],
    };
    let (mut qa, mut v_in, mut v_next) = (Vec::new(), Vec::new(), Vec::new());
    let (mut reward, mut mask) = (Vec::with_capacity(b), Vec::with_capacity(b));
    for _ in 0..b {
        let i = s.start(rng);
        let g = s.goal(i, mix, rng);
        let success = g == i;
        row(norm, &mut qa, d.obs(i), d.obs(g), d.action(i));
        row(norm, &mut v_in, d.obs(i), d.obs(g), &[]);
        row(norm, &mut v_next, d.obs(i + 1), d.obs(g), &[]);
        reward.push(success as u8 as f32 - 1.0);
        mask.push(1.0 - success as u8 as f32);
    }
    let qa = matrix(qa, 2 * od + ad, dev)?;
    let v_in = matrix(v_in, 2 * od, dev)?;
    let v_next = matrix(v_next, 2 * od, dev)?;
    // V toward min over target members, by expectile regression.
    let mut qmin: Option<Tensor> = None;
    for t in targets {
        let q = t.forward(&qa)?.flatten_all()?.detach();
        qmin = Some(match qmin {
            None => q,
            Some(m) => m.minimum(&q)?,
        });
    }
    let qmin = qmin.expect("at least one member");
    let v = value.forward(&v_in)?.flatten_all()?;
    let diff = (&qmin - &v)?;
    let below = diff.lt(0.0)?.to_dtype(candle_core::DType::F32)?;
    let tau = c.expectile;
    // |tau - 1(diff < 0)| = tau + (1 - 2 tau) * below
    let weight = ((below * (1.0 - 2.0 * tau))? + tau)?;
    let v_loss = (weight * diff.sqr()?)?.mean_all()?;
    // Q toward r + gamma * mask * V(s', g).
    let vn = value.forward(&v_next)?.flatten_all()?.detach();
    let y = (Tensor::from_vec(reward, b, dev)?
        + (Tensor::from_vec(mask, b, dev)? * vn)?.affine(cfg.gamma, 0.0)?)?;
    let mut q_loss = Tensor::zeros((), candle_core::DType::F32, dev)?;
    for m in members {
        let q = m.forward(&qa)?.flatten_all()?;
        q_loss = (q_loss + (q - &y)?.sqr()?.mean_all()?)?;
    }
    let loss = (&v_loss + &q_loss)?;
    opt.backward_step(&loss)?;
    Ok(vec![
        ("loss", loss.to_scalar::<f32>()?),
        ("v_loss", v_loss.to_scalar::<f32>()?),
        ("q_loss", q_loss.to_scalar::<f32>()?),
        ("v_mean", v.mean_all()?.to_scalar::<f32>()?),
    ])
}
