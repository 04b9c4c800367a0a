//! Goal sampling for goal-conditioned training, as OGBench does it: for a
//! start row i, the goal is the current state, a geometric future offset of
//! the same episode, a uniform future row of the same episode, or any valid
//! row. Rewards come from indices: success = (goal index == i).

use crate::data::Dataset;
use rand::RngExt;

/// Probabilities of (current, geometric, trajectory, random) goals.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GoalMix {
    /// g = s_i.
    pub cur: f64,
    /// i + Geometric(1 - gamma), clamped to the episode's end.
    pub geom: f64,
    /// Uniform in [i + 1, final].
    pub traj: f64,
    /// Any valid row.
    pub rand: f64,
}

impl GoalMix {
    /// Actor (proposer) default: trajectory goals only.
    pub const ACTOR: Self = Self {
        cur: 0.0,
        geom: 0.0,
        traj: 1.0,
        rand: 0.0,
    };
    /// IQL / Q-learning critic default.
    pub const VALUE: Self = Self {
        cur: 0.2,
        geom: 0.5,
        traj: 0.0,
        rand: 0.3,
    };
}

/// Draws start rows and goals from a dataset.
pub struct Sampler<'d> {
    /// The dataset.
    pub data: &'d Dataset,
    /// Discount of the geometric offsets.
    pub gamma: f64,
}

impl<'d> Sampler<'d> {
    /// A sampler over `data`.
    pub fn new(data: &'d Dataset, gamma: f64) -> Self {
        Self { data, gamma }
    }

    /// A uniformly random valid start row.
    pub fn start(&self, rng: &mut impl rand::Rng) -> usize {
        self.data.valid[rng.random_range(0..self.data.valid.len())]
    }

    /// A geometric future row of i's episode: i + k with k >= 1, clamped to its final row.
    pub fn geometric(&self, i: usize, rng: &mut impl rand::Rng) -> usize {
        let u: f64 = 1.0 - rng.random::<f64>(); // (0, 1]
        let k = 1 + (u.ln() / self.gamma.ln()).floor() as usize;
        (i + k).min(self.data.final_index[i].max(i))
    }

    /// A goal row for start row `i` under `mix`.
    pub fn goal(&self, i: usize, mix: GoalMix, rng: &mut impl rand::Rng) -> usize {
        let final_i = self.data.final_index[i].max(i);
        let p: f64 = rng.random::<f64>() * (mix.cur + mix.geom + mix.traj + mix.rand);
        if p < mix.cur {
            i
        } else if p < mix.cur + mix.geom {
            self.geometric(i, rng)
        } else if p < mix.cur + mix.geom + mix.traj {
            if final_i > i {
                rng.random_range(i + 1..=final_i)
            } else {
                i
            }
        } else {
            self.start(rng)
        }
    }
}
