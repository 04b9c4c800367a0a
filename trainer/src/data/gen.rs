//! Dataset generation for the built-in point mazes, following OGBench's
//! *navigate* protocol: each episode starts at a random free cell (with task
//! noise) and heads for a random non-corridor goal cell; the action is the
//! unit vector toward the BFS oracle's next cell plus N(0, noise^2), clipped;
//! on arrival a new goal cell is drawn; episodes have a fixed length.

use crate::data::Dataset;
use crate::env::pointmaze::{PointMaze, GOAL_TOL};
use rand::{RngExt, SeedableRng};
use rand_distr::{Distribution, Normal};
use std::path::Path;

/// Settings of `dpx data gen`.
#[derive(Debug, Clone)]
pub struct GenConfig {
    /// Number of episodes.
    pub episodes: usize,
    /// Rows per episode (OGBench: 1001).
    pub episode_len: usize,
    /// Standard deviation of the action noise (OGBench: 0.5).
    pub noise: f64,
    /// Seed.
    pub seed: u64,
}

/// Generates a navigate dataset in `maze`; `progress` is called once per episode.
pub fn generate(maze: &PointMaze, cfg: &GenConfig, mut progress: impl FnMut()) -> Dataset {
    let mut env = maze.clone();
    let mut rng = rand::rngs::StdRng::seed_from_u64(cfg.seed);
    let noise = Normal::new(0.0, cfg.noise.max(0.0)).expect("finite std");
    let starts = env.free_cells();
    let goals = env.goal_cells();
    let rows = cfg.episodes * cfg.episode_len;
    let (mut obs, mut act, mut term) = (
        Vec::with_capacity(rows * 2),
        Vec::with_capacity(rows * 2),
        Vec::with_capacity(rows),
    );
    for _ in 0..cfg.episodes {
        let start = env.jitter(
            env.cell_xy(starts[rng.random_range(0..starts.len())]),
            &mut rng,
        );
        let mut goal = env.cell_xy(goals[rng.random_range(0..goals.len())]);
        env.reset_to(start, goal);
        for t in 0..cfg.episode_len {
            let xy = env.xy();
            let sub = env.oracle_subgoal(xy, goal);
            let d = [sub[0] - xy[0], sub[1] - xy[1]];
            let norm = (d[0] * d[0] + d[1] * d[1]).sqrt() + 1e-6;
            let a = [0, 1].map(|k| (d[k] / norm + noise.sample(&mut rng)).clamp(-1.0, 1.0));
            obs.extend(xy.map(|v| v as f32));
            act.extend(a.map(|v| v as f32));
            term.push(t + 1 == cfg.episode_len);
            env.step(a);
            let p = env.xy();
            if ((p[0] - goal[0]).powi(2) + (p[1] - goal[1]).powi(2)).sqrt() <= GOAL_TOL {
                goal = env.cell_xy(goals[rng.random_range(0..goals.len())]);
                env.reset_to(p, goal);
            }
        }
        progress();
    }
    Dataset::from_arrays(Path::new(env.name()), 2, obs, 2, act, term)
        .expect("generated data is well formed")
}
