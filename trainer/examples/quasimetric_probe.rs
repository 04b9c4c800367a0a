//! A research probe, not part of the pipeline: can a quasimetric head keep
//! a wall's two sides apart where an MLP does not?
//!
//! Every transitive critic dpx has trained on `pointmaze-medium` rates the
//! dead end of task 4 closer to the goal than the one cell it opens onto, so
//! greedy reranking pushes into the wall there. This trains a transitive
//! *state* value V(s, g) = gamma^d(s, g) on a navigate dataset, with TRL's
//! targets and loss (midpoints on the trajectory, expectile 0.7, distance
//! weight lambda 0.7, binary cross-entropy), in candle, with one of two
//! heads over the same 3-layer trunk:
//!
//! - `mlp`: one MLP over `[s, g]`, its output the logit of gamma^d (the form
//!   of today's critics);
//! - `fourier`: the `mlp` head over Fourier features of each state,
//!   `[x, sin(x B), cos(x B)]` with B fixed and Gaussian (Tancik et al.
//!   2020; Yang et al. 2022 for value functions): an MLP over raw
//!   coordinates fits smooth functions first (its spectral bias), which
//!   may be what smooths the values across a thin wall;
//! - `mrn`: one MLP embedding each state alone, and d the metric residual
//!   distance between the embeddings of s and g (a Euclidean part plus
//!   max_k relu(x_k - y_k)): a quasimetric whatever the weights, so the
//!   triangle inequality holds by construction;
//! - `qrl`: the `mrn` head trained by QRL's objective instead of TRL's
//!   (Wang et al. 2023: random pairs pushed apart, every transition held
//!   to one step).
//! - `iqe`: QRL's own head, an interval quasimetric embedding (Wang and
//!   Isola 2022), trained by QRL's objective: per component, the length of
//!   the union of the intervals from each coordinate of s up to that of g,
//!   summed where g lies above s; the components' max and mean averaged.
//!   A sum over coordinates can give a dead end its own coordinate, so that
//!   its depth adds to every distance out of it, which a Euclidean part and
//!   a max (`mrn`) cannot.
//!
//! Then, for every free cell as the goal, it rates every free cell's centre
//! and counts *traps*: cells other than the goal from which no open
//! neighbour is rated closer, where greedy descent stops. It also prints
//! the task-4 map (goal (6,1)).
//!
//!   cargo run --release --example quasimetric_probe -- DATA.npz mlp|fourier|mrn|qrl|iqe 20000 0
//!
//! (arguments: dataset, head, steps, seed; one thread, batch 256.) With a
//! fifth argument, a bundle trained on that dataset, the `qrl` or `iqe` head then
//! reranks its proposer's candidates through the simulator
//! ([`rerank_through_the_simulator`]).

use anyhow::{bail, Context, Result};
use candle_core::{Device, Tensor, D};
use candle_nn::{AdamW, Optimizer, ParamsAdamW};
use dpx_shared::NetSpec;
use dpx_trainer::data::sampler::{GoalMix, Sampler};
use dpx_trainer::data::Dataset;
use dpx_trainer::env::PointMaze;
use dpx_trainer::nets::Mlp;
use dpx_trainer::train::batch::TransitiveBatch;
use dpx_trainer::train::loss::transitive_target;
use dpx_trainer::train::Normalizer;
use rand::SeedableRng;
use std::collections::VecDeque;

#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

const GAMMA: f32 = 0.99;
const BATCH: usize = 256;
const WIDTH: usize = 256;
/// Embedding size of the quasimetric heads, split evenly into its two parts.
const EMBED: usize = 64;
/// IQE's components and coordinates per component (QRL's 8 x 64 at half
/// the coordinates, as the trunk here is half as wide).
const IQE_COMPONENTS: usize = 8;
const IQE_DIM: usize = 32;
/// Steps of distance per unit of the quasimetric heads' embedding distance,
/// so that an embedding of LayerNorm scale spans hundreds of steps.
const STEPS_PER_UNIT: f32 = 50.0;
/// Fourier features per state, and the standard deviation of B's entries
/// (the inputs are standardized: a cell is about 0.6 units).
const FOURIER_FEATURES: usize = 32;
const FOURIER_SCALE: f64 = 3.0;

#[derive(Clone, Copy, PartialEq)]
enum HeadKind {
    Mlp,
    /// The `mlp` head over Fourier features.
    Fourier,
    Mrn,
    /// The `mrn` head trained by QRL's objective instead of TRL's.
    Qrl,
    /// The interval quasimetric embedding, trained by QRL's objective.
    Iqe,
}

impl HeadKind {
    fn trained_by_qrl(self) -> bool {
        matches!(self, HeadKind::Qrl | HeadKind::Iqe)
    }
}

/// V's network and how its output becomes log gamma^d.
struct Head {
    kind: HeadKind,
    net: Mlp,
    /// The `fourier` head's fixed projection, `[od, FOURIER_FEATURES]`.
    projection: Option<Tensor>,
}

impl Head {
    fn new(kind: HeadKind, od: usize, rng: &mut impl rand::Rng, dev: &Device) -> Result<Self> {
        let spec = match kind {
            HeadKind::Mlp => NetSpec::new(2 * od, &[WIDTH; 3], 1),
            HeadKind::Fourier => NetSpec::new(2 * (od + 2 * FOURIER_FEATURES), &[WIDTH; 3], 1),
            HeadKind::Mrn | HeadKind::Qrl => NetSpec::new(od, &[WIDTH; 3], EMBED),
            HeadKind::Iqe => NetSpec::new(od, &[WIDTH; 3], IQE_COMPONENTS * IQE_DIM),
        }
        .map_err(|e| anyhow::anyhow!("{e}"))?;
        let projection = match kind {
            HeadKind::Fourier => {
                let normal = rand_distr::Normal::new(0.0, FOURIER_SCALE as f32)?;
                let b: Vec<f32> = (0..od * FOURIER_FEATURES)
                    .map(|_| rand::RngExt::sample(rng, normal))
                    .collect();
                Some(Tensor::from_slice(&b, (od, FOURIER_FEATURES), dev)?)
            }
            _ => None,
        };
        Ok(Self {
            kind,
            net: Mlp::new(spec, rng, dev)?,
            projection,
        })
    }

    fn duplicate(&self, dev: &Device) -> Result<Self> {
        Ok(Self {
            kind: self.kind,
            net: self.net.duplicate(dev)?,
            projection: self.projection.clone(),
        })
    }

    /// log V for `[rows, 2 od]` pairs `(s, g)`.
    fn log_v(&self, pairs: &Tensor, od: usize) -> Result<Tensor> {
        let ln_gamma = GAMMA.ln() as f64;
        Ok(match self.kind {
            HeadKind::Mlp | HeadKind::Fourier => {
                let input = match &self.projection {
                    Some(b) => {
                        let features = |x: &Tensor| -> Result<Tensor> {
                            let xb = x.matmul(b)?;
                            Ok(Tensor::cat(&[x, &xb.sin()?, &xb.cos()?], 1)?)
                        };
                        let (s, g) = (pairs.narrow(1, 0, od)?, pairs.narrow(1, od, od)?);
                        Tensor::cat(&[features(&s)?, features(&g)?], 1)?
                    }
                    None => pairs.clone(),
                };
                // log sigmoid(x) = -softplus(-x).
                let x = self.net.forward(&input)?.squeeze(1)?;
                softplus(&x.neg()?)?.neg()?
            }
            HeadKind::Mrn | HeadKind::Qrl | HeadKind::Iqe => (self.steps(pairs, od)? * ln_gamma)?,
        })
    }

    /// The quasimetric heads' distance in steps for `[rows, 2 od]` pairs.
    fn steps(&self, pairs: &Tensor, od: usize) -> Result<Tensor> {
        let distance = match self.kind {
            HeadKind::Mrn | HeadKind::Qrl => mrn,
            HeadKind::Iqe => iqe,
            HeadKind::Mlp | HeadKind::Fourier => {
                bail!("only the quasimetric heads have an embedding distance")
            }
        };
        let s = self.net.forward(&pairs.narrow(1, 0, od)?)?;
        let g = self.net.forward(&pairs.narrow(1, od, od)?)?;
        Ok((distance(&s, &g)? * STEPS_PER_UNIT as f64)?)
    }
}

/// The metric residual distance from `[rows, EMBED]` embeddings `x` to `y`:
/// a Euclidean part plus max_k relu(x_k - y_k).
fn mrn(x: &Tensor, y: &Tensor) -> Result<Tensor> {
    let diff = (x - y)?;
    let half = EMBED / 2;
    let sym = (diff.narrow(1, 0, half)?.sqr()?.sum(D::Minus1)? + 1e-8)?.sqrt()?;
    let asym = diff.narrow(1, half, half)?.relu()?.max(D::Minus1)?;
    Ok((sym + asym)?)
}

/// IQE's distance from `[rows, C * M]` embeddings `x` to `y`: per component
/// c, the length of the union of the intervals `[x_j, max(x_j, y_j)]`, then
/// the mean of the components' max and mean (QRL learns that weight; a
/// half here). The union's length is the sum,
/// over the sorted endpoints, of each endpoint times -1 where the covering
/// count rises from 0 and +1 where it falls back: the sort and the counts
/// are computed on the host and carry no gradient; the endpoints do, through
/// `gather`.
fn iqe(x: &Tensor, y: &Tensor) -> Result<Tensor> {
    let rows = x.dim(0)?;
    let (c, m) = (IQE_COMPONENTS, IQE_DIM);
    let x = x.reshape((rows, c, m))?;
    let y = y.reshape((rows, c, m))?;
    let ends = x.maximum(&y)?;
    let points = Tensor::cat(&[&x, &ends], 2)?;
    let pv = points.flatten_all()?.to_vec1::<f32>()?;
    let (mut order, mut coef) = (Vec::with_capacity(pv.len()), Vec::with_capacity(pv.len()));
    let mut idx: Vec<u32> = Vec::with_capacity(2 * m);
    for r in 0..rows * c {
        let p = &pv[r * 2 * m..(r + 1) * 2 * m];
        // Interval j is empty unless y_j > x_j, that is max(x_j, y_j) > x_j.
        let nonempty = |j: usize| p[j] < p[m + j];
        idx.clear();
        idx.extend(0..2 * m as u32);
        idx.sort_by(|&a, &b| p[a as usize].total_cmp(&p[b as usize]));
        let mut covering = 0i32;
        for &k in &idx {
            let k = k as usize;
            let before = covering > 0;
            match k < m {
                true if nonempty(k) => covering += 1,
                false if nonempty(k - m) => covering -= 1,
                _ => {}
            }
            order.push(k as u32);
            coef.push(before as i32 as f32 - (covering > 0) as i32 as f32);
        }
    }
    let dev = x.device();
    let order = Tensor::from_vec(order, (rows, c, 2 * m), dev)?;
    let coef = Tensor::from_vec(coef, (rows, c, 2 * m), dev)?;
    let per_component = (points.gather(&order, 2)? * coef)?.sum(2)?;
    Ok(((per_component.max(1)? + per_component.mean(1)?)? * 0.5)?)
}

/// log(1 + e^x), stable for any x.
fn softplus(x: &Tensor) -> Result<Tensor> {
    Ok((x.relu()? + (x.abs()?.neg()?.exp()? + 1.0)?.log()?)?)
}

/// The first `2 od` columns (the state pair) of `[rows, width]` rows.
fn pairs(rows: &[f32], width: usize, od: usize, dev: &Device) -> Result<Tensor> {
    let n = rows.len() / width;
    Ok(Tensor::from_slice(rows, (n, width), dev)?.narrow(1, 0, 2 * od)?)
}

fn main() -> Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let (data, head, steps, seed, bundle) = match &args[..] {
        [d, h, st, se] => (d, h, st, se, None),
        [d, h, st, se, b] => (d, h, st, se, Some(b)),
        _ => bail!("usage: quasimetric_probe DATA.npz mlp|fourier|mrn|qrl|iqe STEPS SEED [BUNDLE]"),
    };
    let kind = match head.as_str() {
        "mlp" => HeadKind::Mlp,
        "fourier" => HeadKind::Fourier,
        "mrn" => HeadKind::Mrn,
        "qrl" => HeadKind::Qrl,
        "iqe" => HeadKind::Iqe,
        other => bail!("head is mlp, fourier, mrn, qrl or iqe, not {other}"),
    };
    dpx_trainer::single_threaded_math();
    let steps: usize = steps.parse().context("steps")?;
    let seed: u64 = seed.parse().context("seed")?;
    let data = Dataset::load(std::path::Path::new(data))?;
    let (od, width) = (data.obs_dim, 2 * data.obs_dim + data.action_dim);
    let dev = Device::Cpu;
    let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
    let norm = Normalizer::of(&data);
    let sampler = Sampler::new(&data, GAMMA as f64);
    // The quickstart critic's goals: half geometric, half uniform on the trajectory.
    let mix = GoalMix {
        cur: 0.0,
        geom: 0.5,
        traj: 0.5,
        rand: 0.0,
    };
    let online = Head::new(kind, od, &mut rng, &dev)?;
    if kind.trained_by_qrl() {
        train_qrl(&online, &data, &norm, steps, &mut rng, &dev)?;
        report(&online, &norm, od, &dev)?;
        return match bundle {
            Some(dir) => rerank_through_the_simulator(&online, &norm, od, dir, seed, &dev),
            None => Ok(()),
        };
    }
    let target = online.duplicate(&dev)?;
    let mut opt = AdamW::new(
        online.net.vars(),
        ParamsAdamW {
            lr: 3e-4,
            weight_decay: 0.0,
            ..Default::default()
        },
    )?;
    let mut batch = TransitiveBatch::default();
    let start = std::time::Instant::now();
    for step in 1..=steps {
        batch.sample(&sampler, &norm, mix, 0.0, BATCH, &mut rng);
        let halves = target
            .log_v(&pairs(&batch.halves, width, od, &dev)?, od)?
            .exp()?
            .to_vec1::<f32>()?;
        let y: Vec<f32> = (batch.splits.iter().enumerate())
            .map(|(r, &split)| transitive_target(split, halves[2 * r], halves[2 * r + 1], GAMMA))
            .collect();
        let log_v = online.log_v(&pairs(&batch.main, width, od, &dev)?, od)?;
        let v_now = log_v.exp()?.to_vec1::<f32>()?;
        // TRL's weights: the expectile's upward 0.7, times (1 / (1 + d))^0.7.
        let weights: Vec<f32> = (y.iter().zip(&v_now))
            .map(|(&y, &v)| {
                let up = if y > v { 0.7 } else { 0.3 };
                let d = y.ln() / GAMMA.ln();
                up * (1.0 + d).powf(-0.7) / BATCH as f32
            })
            .collect();
        let yt = Tensor::from_slice(&y, BATCH, &dev)?;
        let wt = Tensor::from_slice(&weights, BATCH, &dev)?;
        // log(1 - V), with V kept under 1 for the mrn head's d = 0.
        let log_not_v = (1.0 - log_v.exp()?)?.clamp(1e-6, 1.0)?.log()?;
        let bce = ((&yt * &log_v)? + ((1.0 - &yt)? * log_not_v)?)?.neg()?;
        let loss = (bce * wt)?.sum_all()?;
        opt.backward_step(&loss)?;
        target.net.polyak(&online.net, 0.005)?;
        if step % 2000 == 0 || step == steps {
            eprintln!(
                "step {step}: loss {:.5}, {:.0} s",
                loss.to_scalar::<f32>()?,
                start.elapsed().as_secs_f64()
            );
        }
    }
    report(&online, &norm, od, &dev)
}

/// QRL's objective (Wang et al. 2023, as OGBench runs it): push the
/// distance to random goals up, saturating past about 500 steps, subject to
/// every transition's distance staying within one step, the constraint held
/// by a Lagrange multiplier. A quasimetric so trained tends to the
/// shortest-path distance: the push lifts each state as far as the
/// triangle inequality through its next states allows.
fn train_qrl(
    head: &Head,
    data: &Dataset,
    norm: &Normalizer,
    steps: usize,
    rng: &mut impl rand::Rng,
    dev: &Device,
) -> Result<()> {
    /// Mean squared step-constraint violation the multiplier holds.
    const EPS: f64 = 0.05;
    let od = data.obs_dim;
    let sampler = Sampler::new(data, GAMMA as f64);
    let log_lam = candle_core::Var::zeros(1, candle_core::DType::F32, dev)?;
    let mut vars = head.net.vars();
    vars.push(log_lam.clone());
    let mut opt = AdamW::new(
        vars,
        ParamsAdamW {
            lr: 3e-4,
            weight_decay: 0.0,
            ..Default::default()
        },
    )?;
    let (mut near, mut far) = (Vec::new(), Vec::new());
    let start = std::time::Instant::now();
    for step in 1..=steps {
        near.clear();
        far.clear();
        for _ in 0..BATCH {
            let i = sampler.start(rng);
            norm.push(data.obs(i), &mut near);
            norm.push(data.obs(i + 1), &mut near);
            norm.push(data.obs(i), &mut far);
            norm.push(data.obs(sampler.start(rng)), &mut far);
        }
        let d_pos = head.steps(&Tensor::from_slice(&near, (BATCH, 2 * od), dev)?, od)?;
        let d_neg = head.steps(&Tensor::from_slice(&far, (BATCH, 2 * od), dev)?, od)?;
        let push = (softplus(&(5.0 - (d_neg / 100.0)?)?)? * 100.0)?.mean_all()?;
        let violation = (d_pos - 1.0)?.relu()?.sqr()?.mean_all()?;
        let lam = log_lam.as_tensor().exp()?.squeeze(0)?;
        let loss =
            ((&push + (&violation * lam.detach())?)? + (&lam * (EPS - violation.detach())?)?)?;
        opt.backward_step(&loss)?;
        if step % 2000 == 0 || step == steps {
            eprintln!(
                "step {step}: push {:.3}, violation {:.4}, lambda {:.3}, {:.0} s",
                push.to_scalar::<f32>()?,
                violation.to_scalar::<f32>()?,
                lam.to_scalar::<f32>()?,
                start.elapsed().as_secs_f64()
            );
        }
    }
    Ok(())
}

/// Reranking with V where the decision would need Q: each of the bundle's
/// proposer's 16 candidates is stepped in the built-in maze itself (a
/// perfect one-step model, which no deployed critic has) and the one whose
/// next state V rates nearest the goal is taken: what a critic of QRL's
/// form could make of this V with a perfect latent step. The same tasks,
/// episodes and seed as `dpx eval --n 16 --episodes 20`, with candidates
/// drawn one per noise stream.
fn rerank_through_the_simulator(
    head: &Head,
    norm: &Normalizer,
    od: usize,
    bundle: &str,
    seed: u64,
    dev: &Device,
) -> Result<()> {
    use dpx_shared::Selection;
    use dpx_trainer::eval::{evaluate, Choice, Decider, EvalConfig, LocalDecider};
    use dpx_trainer::policy::CandleBackend;

    struct ThroughTheSimulator<'a> {
        proposer: LocalDecider<CandleBackend>,
        maze: PointMaze,
        head: &'a Head,
        norm: &'a Normalizer,
        od: usize,
        dev: &'a Device,
    }
    impl Decider for ThroughTheSimulator<'_> {
        fn decide(
            &mut self,
            obs: &[f32],
            goal: &[f32],
            n: usize,
            _: Selection,
            key: u64,
        ) -> Result<Choice> {
            let (mut rows, mut actions) = (Vec::new(), Vec::new());
            let xy = |v: &[f32]| [v[0] as f64, v[1] as f64];
            for k in 0..n {
                // One candidate per noise stream: the proposer's samples.
                let key = key.wrapping_mul(n as u64).wrapping_add(k as u64);
                let a = self
                    .proposer
                    .decide(obs, goal, 1, Selection::Critic, key)?
                    .action;
                self.maze.reset_to(xy(obs), xy(goal));
                let next = self.maze.step(xy(&a)).obs.map(|v| v as f32);
                self.norm.push(&next, &mut rows);
                self.norm.push(goal, &mut rows);
                actions.push(a);
            }
            let t = Tensor::from_slice(&rows, (n, 2 * self.od), self.dev)?;
            let log_v = self.head.log_v(&t, self.od)?.to_vec1::<f32>()?;
            let (chosen, &score) = (log_v.iter().enumerate())
                .max_by(|a, b| a.1.total_cmp(b.1))
                .context("no candidates")?;
            Ok(Choice {
                action: actions.swap_remove(chosen),
                chosen,
                score,
            })
        }
    }

    let b = dpx_edge::bundle::Bundle::load(bundle)?;
    let maze = PointMaze::new("pointmaze-medium").context("maze")?;
    let mut decider = ThroughTheSimulator {
        proposer: LocalDecider::new(&b.manifest, CandleBackend::from_bundle(&b)?)?,
        maze: maze.clone(),
        head,
        norm,
        od,
        dev,
    };
    let cfg = EvalConfig {
        episodes: 20,
        tasks: (1..=5).collect(),
        seed,
    };
    let r = evaluate(&maze, &mut decider, 16, Selection::Critic, &cfg, || {})?;
    println!(
        "rerank among 16 by V of the simulated next state: {:.0}% (per task {:?})",
        100.0 * r.success,
        r.per_task
            .iter()
            .map(|p| (100.0 * p).round())
            .collect::<Vec<_>>()
    );
    Ok(())
}

/// Traps over every goal cell, and the task-4 map.
fn report(head: &Head, norm: &Normalizer, od: usize, dev: &Device) -> Result<()> {
    let maze = PointMaze::new("pointmaze-medium").context("maze")?;
    let cells = maze.free_cells();
    let centre = |c| maze.cell_xy(c).map(|v| v as f32);
    let open = |(i, j): (usize, usize)| {
        [(i - 1, j), (i + 1, j), (i, j - 1), (i, j + 1)]
            .into_iter()
            .filter(|&c| !maze.is_wall(c))
            .collect::<Vec<_>>()
    };
    let distances = |goal| -> Result<Vec<f32>> {
        let mut rows = Vec::new();
        for &c in &cells {
            norm.push(&centre(c), &mut rows);
            norm.push(&centre(goal), &mut rows);
        }
        let t = Tensor::from_slice(&rows, (cells.len(), 2 * od), dev)?;
        let log_v = head.log_v(&t, od)?.to_vec1::<f32>()?;
        Ok(log_v.iter().map(|l| l / GAMMA.ln()).collect())
    };
    let (mut traps, mut pairs_seen, mut wrong_way) = (0, 0, 0);
    for &goal in &cells {
        let d = distances(goal)?;
        let at = |c| d[cells.iter().position(|&x| x == c).expect("free cell")];
        let bfs = cell_steps(&maze, goal);
        for &c in cells.iter().filter(|&&c| c != goal) {
            pairs_seen += 1;
            let next = open(c);
            if next.iter().all(|&n| at(n) >= at(c)) {
                traps += 1;
            }
            let best = *next
                .iter()
                .min_by(|&&a, &&b| at(a).total_cmp(&at(b)))
                .expect("a free cell has an open neighbour");
            if bfs[best.0][best.1] >= bfs[c.0][c.1] {
                wrong_way += 1;
            }
        }
    }
    println!(
        "traps {traps} of {pairs_seen} (cell, goal) pairs; the best-rated neighbour leads away from the goal in {wrong_way}"
    );
    let goal = (6, 1);
    let d = distances(goal)?;
    println!("distance to (6,1) at each free cell's centre:");
    for i in 1..7 {
        let line: String = (1..7)
            .map(|j| match cells.iter().position(|&c| c == (i, j)) {
                Some(k) => format!("{:6.0}", d[k]),
                None => "    ##".to_string(),
            })
            .collect();
        println!("{line}");
    }
    Ok(())
}

/// Cell steps to `goal` by breadth-first search (pointmaze-medium's map is
/// 8 x 8 cells, walls all round).
fn cell_steps(maze: &PointMaze, goal: (usize, usize)) -> Vec<Vec<usize>> {
    let mut steps = vec![vec![usize::MAX; 8]; 8];
    steps[goal.0][goal.1] = 0;
    let mut queue = VecDeque::from([goal]);
    while let Some((i, j)) = queue.pop_front() {
        for c in [(i - 1, j), (i + 1, j), (i, j - 1), (i, j + 1)] {
            if !maze.is_wall(c) && steps[c.0][c.1] == usize::MAX {
                steps[c.0][c.1] = steps[i][j] + 1;
                queue.push_back(c);
            }
        }
    }
    steps
}

#[cfg(test)]
mod tests {
    use super::*;

    /// One row, component 0 set from `pairs` of (x_j, y_j), every other
    /// coordinate an empty interval; returns component 0's union length.
    fn union_length(pairs: &[(f32, f32)]) -> f32 {
        let n = IQE_COMPONENTS * IQE_DIM;
        let (mut x, mut y) = (vec![0.0f32; n], vec![-1.0f32; n]);
        for (j, &(a, b)) in pairs.iter().enumerate() {
            (x[j], y[j]) = (a, b);
        }
        let t = |v: Vec<f32>| Tensor::from_vec(v, (1, n), &Device::Cpu).unwrap();
        let d = iqe(&t(x), &t(y)).unwrap().to_vec1::<f32>().unwrap()[0];
        // Only component 0 is nonzero: max = l, mean = l / C.
        d / (0.5 * (1.0 + 1.0 / IQE_COMPONENTS as f32))
    }

    #[test]
    fn iqe_measures_the_union_of_the_intervals_up_to_g() {
        let close = |a: f32, b: f32| (a - b).abs() < 1e-5;
        assert!(close(union_length(&[(0.0, 1.0), (0.0, 2.0)]), 2.0));
        assert!(close(union_length(&[(0.0, 1.0), (3.0, 5.0)]), 3.0));
        assert!(close(
            union_length(&[(0.0, 2.0), (1.0, 3.0), (5.0, 4.0)]),
            3.0
        ));
        assert!(close(union_length(&[(2.0, 1.0)]), 0.0));
    }
}
