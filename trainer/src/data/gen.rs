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

/// The most rows one generated dataset may hold: 100 times OGBench's
/// million, about 2.4 GB in memory.
pub const MAX_ROWS: usize = 100_000_000;

/// Settings [`generate`] refuses.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum GenError {
    /// No episodes.
    #[error("a dataset needs at least 1 episode")]
    NoEpisodes,
    /// An episode of fewer than two rows has no transition.
    #[error("an episode needs at least 2 rows (one transition), got {0}")]
    ShortEpisodes(usize),
    /// More rows than [`MAX_ROWS`].
    #[error(
        "{episodes} episodes of {episode_len} rows exceed the {MAX_ROWS} rows one dataset may hold"
    )]
    TooLarge {
        /// Episodes asked for.
        episodes: usize,
        /// Rows per episode asked for.
        episode_len: usize,
    },
    /// The action noise is not a standard deviation.
    #[error("the action noise must be a finite number of at least 0, got {0}")]
    Noise(f64),
    /// The dataset's own checks refused what was generated (a bug).
    #[error("the generated dataset failed its checks: {0}")]
    Refused(String),
}

impl GenConfig {
    /// The rows of the dataset these settings make, or why they make none.
    pub fn rows(&self) -> Result<usize, GenError> {
        if self.episodes == 0 {
            return Err(GenError::NoEpisodes);
        }
        if self.episode_len < 2 {
            return Err(GenError::ShortEpisodes(self.episode_len));
        }
        if !(self.noise.is_finite() && self.noise >= 0.0) {
            return Err(GenError::Noise(self.noise));
        }
        self.episodes
            .checked_mul(self.episode_len)
            .filter(|&r| r <= MAX_ROWS)
            .ok_or(GenError::TooLarge {
                episodes: self.episodes,
                episode_len: self.episode_len,
            })
    }
}

/// Generates a navigate dataset in `maze`; `progress` is called once per episode.
pub fn generate(
    maze: &PointMaze,
    cfg: &GenConfig,
    mut progress: impl FnMut(),
) -> Result<Dataset, GenError> {
    let rows = cfg.rows()?;
    let mut env = maze.clone();
    let mut rng = rand::rngs::StdRng::seed_from_u64(cfg.seed);
    let noise = Normal::new(0.0, cfg.noise).map_err(|_| GenError::Noise(cfg.noise))?;
    let starts = env.free_cells();
    let goals = env.goal_cells();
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
        .map_err(|e| GenError::Refused(e.to_string()))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn config(episodes: usize, episode_len: usize, noise: f64) -> GenConfig {
        GenConfig {
            episodes,
            episode_len,
            noise,
            seed: 0,
        }
    }

    #[test]
    fn settings_that_make_no_dataset_are_refused() {
        let maze = PointMaze::new("pointmaze-medium").unwrap();
        let refused = |c: GenConfig| generate(&maze, &c, || {}).unwrap_err();
        assert_eq!(refused(config(0, 1001, 0.5)), GenError::NoEpisodes);
        assert_eq!(refused(config(3, 1, 0.5)), GenError::ShortEpisodes(1));
        assert_eq!(refused(config(3, 0, 0.5)), GenError::ShortEpisodes(0));
        assert!(matches!(
            refused(config(3, 10, f64::NAN)),
            GenError::Noise(_)
        ));
        assert!(matches!(refused(config(3, 10, -1.0)), GenError::Noise(_)));
        let huge = config(usize::MAX / 2, 1001, 0.5);
        assert!(matches!(refused(huge), GenError::TooLarge { .. }));
        let d = generate(&maze, &config(2, 5, 0.0), || {}).unwrap();
        assert_eq!(d.rows(), 10);
    }
}
