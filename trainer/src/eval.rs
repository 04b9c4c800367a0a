//! Evaluation in the built-in environments with OGBench's protocol: the five
//! fixed tasks, E episodes each, an episode ends on success or at the step
//! limit, the score is the mean final success. Every configuration sees the
//! same episodes (starts, goals and candidate noise keys depend only on the
//! seed, task and episode), so differences between them are the policy's.

use crate::env::pointmaze::{PointMaze, MAX_STEPS};
use anyhow::{bail, Context, Result};
use dpx_edge::ipc::Client;
use dpx_edge::{Backend, MemberCombine, Reranker};
use dpx_shared::wire::{DecisionRequest, MAX_N};
use dpx_shared::{Manifest, Selection, Status};
use rand::SeedableRng;
use serde::Serialize;
use std::time::Duration;

/// A decision as the caller sees it; two are equal when they are the same
/// bits (a NaN score, no critic asked, equals itself).
#[derive(Debug, Clone)]
pub struct Choice {
    /// The action.
    pub action: Vec<f32>,
    /// Index of the chosen candidate.
    pub chosen: usize,
    /// The decider's own critic value of it (min over members); NaN when
    /// the critic was not asked.
    pub score: f32,
}

impl PartialEq for Choice {
    fn eq(&self, other: &Self) -> bool {
        let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        self.chosen == other.chosen
            && bits(&self.action) == bits(&other.action)
            && self.score.to_bits() == other.score.to_bits()
    }
}

/// Anything that turns (observation, goal) into an action.
pub trait Decider {
    /// The decision for `obs` and `goal` among `n` candidates from noise stream `key`.
    fn decide(
        &mut self,
        obs: &[f32],
        goal: &[f32],
        n: usize,
        select: Selection,
        key: u64,
    ) -> Result<Choice>;
}

/// Decisions computed in this process.
pub struct LocalDecider<B: Backend> {
    reranker: Box<Reranker<MAX_N>>,
    backend: B,
}

impl<B: Backend> LocalDecider<B> {
    /// A decider for `manifest` on `backend`.
    pub fn new(manifest: &Manifest, backend: B) -> Result<Self> {
        let reranker = Box::new(Reranker::new(manifest).map_err(|e| anyhow::anyhow!("{e}"))?);
        Ok(Self { reranker, backend })
    }

    /// Combines the critic members' values with `combine` (min by default).
    pub fn with_member_combine(mut self, combine: MemberCombine) -> Self {
        self.reranker.set_member_combine(combine);
        self
    }

    /// The full decision (chosen index, score), for parity checks.
    pub fn decision(
        &mut self,
        obs: &[f32],
        goal: &[f32],
        n: usize,
        select: Selection,
        key: u64,
    ) -> Result<dpx_edge::Decision> {
        self.reranker
            .decide(&mut self.backend, obs, goal, n, select, key)
            .map_err(|e| anyhow::anyhow!("{e}"))
    }

    /// This decider's critic value of `action` (its members combined).
    pub fn value(&mut self, obs: &[f32], goal: &[f32], action: &[f32]) -> Result<f32> {
        self.reranker
            .value(&mut self.backend, obs, goal, action)
            .map_err(|e| anyhow::anyhow!("{e}"))
    }
}

impl<B: Backend> Decider for LocalDecider<B> {
    fn decide(
        &mut self,
        obs: &[f32],
        goal: &[f32],
        n: usize,
        select: Selection,
        key: u64,
    ) -> Result<Choice> {
        let d = self.decision(obs, goal, n, select, key)?;
        Ok(Choice {
            action: d.action().to_vec(),
            chosen: d.chosen,
            score: d.score,
        })
    }
}

/// Decisions served by `dpx-edge serve` over iceoryx2.
pub struct IpcDecider {
    client: Client,
    seq: u64,
    timeout: Duration,
}

impl IpcDecider {
    /// Connects to the decision service `name`.
    pub fn connect(name: &str) -> Result<Self> {
        Ok(Self {
            client: Client::connect(name, Duration::from_secs(10))?,
            seq: 0,
            timeout: Duration::from_secs(5),
        })
    }

    /// Sends one request and returns the whole response.
    pub fn request(
        &mut self,
        obs: &[f32],
        goal: &[f32],
        n: usize,
        select: Selection,
        key: u64,
    ) -> Result<dpx_shared::DecisionResponse> {
        self.seq += 1;
        let req = DecisionRequest::new(self.seq, obs, goal, n as u32, select, key)
            .ok_or_else(|| anyhow::anyhow!("observation or goal too wide for the wire"))?;
        let resp = self.client.decide(&req, self.timeout)?;
        if resp.seq != self.seq {
            bail!("response {} for request {}", resp.seq, self.seq);
        }
        if resp.status() != Status::Ok {
            bail!("server answered {:?}", resp.status());
        }
        Ok(resp)
    }
}

impl Decider for IpcDecider {
    fn decide(
        &mut self,
        obs: &[f32],
        goal: &[f32],
        n: usize,
        select: Selection,
        key: u64,
    ) -> Result<Choice> {
        let r = self.request(obs, goal, n, select, key)?;
        let action = r.action().with_context(|| {
            format!(
                "the server answered an action of {} values, more than the wire carries",
                r.action_len
            )
        })?;
        Ok(Choice {
            action: action.to_vec(),
            chosen: r.chosen as usize,
            score: r.score,
        })
    }
}

/// Which episodes to run.
#[derive(Debug, Clone)]
pub struct EvalConfig {
    /// Episodes per task.
    pub episodes: usize,
    /// Tasks (1..=5).
    pub tasks: Vec<usize>,
    /// Seed of starts, goals and noise keys.
    pub seed: u64,
}

/// Success of one configuration.
#[derive(Debug, Clone, Serialize)]
pub struct EvalResult {
    /// Mean success over all episodes, in [0, 1].
    pub success: f64,
    /// Mean success per task.
    pub per_task: Vec<f64>,
    /// Episodes run.
    pub episodes: usize,
    /// Mean episode length in steps.
    pub mean_steps: f64,
    /// Per task, in `per_task`'s order, the cells where its failed episodes
    /// ended, most first: a policy held by a trap ends its episodes there.
    pub failed_in: Vec<Vec<FailedIn>>,
}

/// A cell where failed episodes of a task ended.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct FailedIn {
    /// Maze cell (row, column), as OGBench numbers them.
    pub cell: [usize; 2],
    /// How many of the task's failed episodes ended there.
    pub episodes: usize,
}

impl EvalResult {
    /// One line per task with failures: where its failed episodes ended;
    /// `tasks` are the run's task numbers ([`EvalConfig::tasks`]).
    pub fn failures(&self, tasks: &[usize]) -> String {
        let mut out = String::new();
        for (task, cells) in tasks.iter().zip(&self.failed_in) {
            if cells.is_empty() {
                continue;
            }
            let ends: Vec<String> = cells
                .iter()
                .map(|f| format!("({},{}) x{}", f.cell[0], f.cell[1], f.episodes))
                .collect();
            let failed: usize = cells.iter().map(|f| f.episodes).sum();
            out += &format!(
                "  task {task}: {failed} failed, ended in {}\n",
                ends.join(", ")
            );
        }
        out
    }
}

/// Counts of `ends`, most first, then by cell.
fn count_cells(ends: &[(usize, usize)]) -> Vec<FailedIn> {
    let mut counts = std::collections::BTreeMap::new();
    for &(i, j) in ends {
        *counts.entry([i, j]).or_insert(0) += 1;
    }
    let mut cells: Vec<FailedIn> = counts
        .into_iter()
        .map(|(cell, episodes)| FailedIn { cell, episodes })
        .collect();
    cells.sort_by(|a, b| b.episodes.cmp(&a.episodes).then(a.cell.cmp(&b.cell)));
    cells
}

/// Noise key of a decision: unique per (task, episode, step).
pub fn noise_key(task: usize, episode: usize, step: usize) -> u64 {
    ((task as u64) << 48) | ((episode as u64) << 24) | step as u64
}

/// Runs the tasks with `decider` choosing among `n` candidates.
pub fn evaluate(
    maze: &PointMaze,
    decider: &mut dyn Decider,
    n: usize,
    select: Selection,
    cfg: &EvalConfig,
    mut progress: impl FnMut(),
) -> Result<EvalResult> {
    let mut env = maze.clone();
    let (mut per_task, mut failed_in) = (Vec::new(), Vec::new());
    let mut steps_total = 0usize;
    for &task in &cfg.tasks {
        let (mut wins, mut ends) = (0usize, Vec::new());
        for ep in 0..cfg.episodes {
            let mut rng = rand::rngs::StdRng::seed_from_u64(
                cfg.seed ^ noise_key(task, ep, 0).wrapping_mul(0x9e37_79b9_7f4a_7c15),
            );
            let (obs, goal) = env.reset_task(task, &mut rng);
            let goal = goal.map(|v| v as f32);
            let mut obs = obs.map(|v| v as f32);
            let mut won = false;
            for step in 0..MAX_STEPS {
                let a = decider
                    .decide(&obs, &goal, n, select, noise_key(task, ep, step))?
                    .action;
                let &[dx, dy] = a.as_slice() else {
                    bail!(
                        "the built-in maze takes 2-D actions; the policy answered {} values (a bundle for another environment?)",
                        a.len()
                    );
                };
                let s = env.step([dx as f64, dy as f64]);
                obs = s.obs.map(|v| v as f32);
                steps_total += 1;
                if s.success {
                    won = true;
                    break;
                }
            }
            if won {
                wins += 1;
            } else {
                ends.push(env.xy_cell(env.xy()));
            }
            progress();
        }
        per_task.push(wins as f64 / cfg.episodes as f64);
        failed_in.push(count_cells(&ends));
    }
    let episodes = cfg.episodes * cfg.tasks.len();
    let success = per_task.iter().sum::<f64>() / per_task.len().max(1) as f64;
    Ok(EvalResult {
        success,
        per_task,
        episodes,
        mean_steps: steps_total as f64 / episodes.max(1) as f64,
        failed_in,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use dpx_edge::bundle::Bundle;
    use dpx_edge::bundle::EdgeBackend;
    use dpx_edge::kernel::Isa;

    #[test]
    fn failed_ends_are_counted_most_first() {
        let cells = count_cells(&[(6, 2), (5, 3), (6, 2), (1, 1), (6, 2), (1, 1)]);
        let got: Vec<([usize; 2], usize)> = cells.iter().map(|f| (f.cell, f.episodes)).collect();
        assert_eq!(got, [([6, 2], 3), ([1, 1], 2), ([5, 3], 1)]);
        let r = EvalResult {
            success: 0.0,
            per_task: vec![1.0, 0.0],
            episodes: 12,
            mean_steps: 0.0,
            failed_in: vec![vec![], cells],
        };
        assert_eq!(
            r.failures(&[2, 4]),
            "  task 4: 6 failed, ended in (6,2) x3, (1,1) x2, (5,3) x1\n"
        );
    }

    /// A bundle whose actions are not the maze's 2-D moves gets an error
    /// that says so, not an index panic.
    #[test]
    fn a_policy_for_other_actions_is_refused_by_the_maze() {
        let dir = tempfile::tempdir().unwrap();
        crate::export::synth::synth(
            dir.path(),
            0,
            2,
            3,
            &[8],
            dpx_edge::kernel::quant::WEIGHT_MAX,
        )
        .unwrap();
        let bundle = Bundle::load(dir.path()).unwrap();
        let backend = EdgeBackend::NativeF32
            .build(&bundle, Isa::detect())
            .unwrap();
        let mut decider = LocalDecider::new(&bundle.manifest, backend).unwrap();
        let maze = PointMaze::new(crate::env::MAZE_NAMES[0]).unwrap();
        let cfg = EvalConfig {
            episodes: 1,
            tasks: vec![1],
            seed: 0,
        };
        let err = evaluate(&maze, &mut decider, 2, Selection::Critic, &cfg, || {}).unwrap_err();
        assert!(
            err.to_string()
                .contains("2-D actions; the policy answered 3"),
            "{err}"
        );
    }
}
