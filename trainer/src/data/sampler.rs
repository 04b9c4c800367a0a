//! Goal sampling for goal-conditioned training, as OGBench does it: for a
//! start row i, the goal is the current state, a geometric future offset of
//! the same episode, a uniform future row of the same episode, or any valid
//! row. Rewards come from indices: success = (goal index == i), and a
//! transition's n-step backup ([`Sampler::backup`]) reads them along the
//! start's episode.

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

/// How a target backs up the transition from row `i` toward goal `g` over
/// up to n dataset steps: `target = reward + discount * value(next, g)`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Backup {
    /// The row whose value the target bootstraps from (`i + steps`; its
    /// value counts for nothing when the discount is 0).
    pub next: usize,
    /// The discounted rewards on the way: -1 for each row before the goal.
    pub reward: f32,
    /// `gamma^(next - i)`, or 0 when the goal is reached on the way.
    pub discount: f32,
}

/// Draws start rows and goals from a dataset.
pub struct Sampler<'d> {
    /// The dataset.
    pub data: &'d Dataset,
    /// Discount of the geometric offsets.
    pub gamma: f64,
    /// Random goals: the nearest to the start of this many random rows.
    random_candidates: usize,
    /// `1 / std` per observation dimension, the distance's scale.
    inv_std: Vec<f32>,
}

impl<'d> Sampler<'d> {
    /// A sampler over `data`.
    pub fn new(data: &'d Dataset, gamma: f64) -> Self {
        Self {
            data,
            gamma,
            random_candidates: 1,
            inv_std: Vec::new(),
        }
    }

    /// Random goals become the nearest of `k` random rows to the start, in
    /// observation distance scaled by `obs_std` (the networks'
    /// standardization): goals close to the start but not necessarily
    /// reachable from it, such as the far side of a wall. `k` = 1 is a
    /// plain random row.
    pub fn with_random_candidates(mut self, k: usize, obs_std: &[f32]) -> Self {
        self.random_candidates = k;
        if k > 1 {
            self.inv_std = obs_std.iter().map(|s| 1.0 / s.max(1e-6)).collect();
        }
        self
    }

    /// The nearest to row `i` of `random_candidates` random rows.
    fn random_near(&self, i: usize, rng: &mut impl rand::Rng) -> usize {
        let si = self.data.obs(i);
        let dist = |j: usize| -> f32 {
            let sj = self.data.obs(j);
            si.iter()
                .zip(sj)
                .zip(&self.inv_std)
                .map(|((a, b), w)| ((a - b) * w).powi(2))
                .sum()
        };
        let mut best = self.start(rng);
        let mut best_d = dist(best);
        for _ in 1..self.random_candidates {
            let j = self.start(rng);
            let d = dist(j);
            if d < best_d {
                (best, best_d) = (j, d);
            }
        }
        best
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

    /// The backup of start row `i` toward goal row `g` over `n` steps of
    /// `i`'s episode, fewer where it ends first. The goal counts as reached
    /// at row `i + k` when it is that row (success = goal index == row), so
    /// a goal reached at `k < steps` ends the sum there with nothing to
    /// bootstrap; otherwise `next = i + steps`. With `n = 1` this is the
    /// one-step target `r + gamma * (1 - success) * value(i + 1)`, to the bit.
    ///
    /// Summing the dataset's own rewards over n steps trades a bias toward
    /// the behavior's value (its actions, not the best ones, for n - 1
    /// steps) for n times fewer bootstraps between the goal and the start,
    /// which a critic trained for few steps needs most.
    pub fn backup(&self, i: usize, g: usize, n: usize) -> Backup {
        let steps = n.min(self.data.final_index[i].saturating_sub(i)).max(1);
        let reached = (i..i + steps).contains(&g).then(|| g - i);
        let rewarded = reached.unwrap_or(steps);
        // Folded from +0 so that a goal reached at once gives +0, as
        // `success - 1` did.
        let reward = (0..rewarded).fold(0.0, |r, k| r - self.gamma.powi(k as i32));
        let discount = match reached {
            Some(_) => 0.0,
            None => self.gamma.powi(steps as i32),
        };
        Backup {
            next: i + steps,
            reward: reward as f32,
            discount: discount as f32,
        }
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
        } else if self.random_candidates > 1 {
            self.random_near(i, rng)
        } else {
            self.start(rng)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    /// Two episodes: rows 0..=4 (terminal at 4) and 5..=8 (terminal at 8),
    /// observation = row index.
    fn two_episodes() -> Dataset {
        let rows = 9;
        let obs: Vec<f32> = (0..rows).map(|r| r as f32).collect();
        let mut terminals = vec![false; rows];
        terminals[4] = true;
        terminals[8] = true;
        Dataset::from_arrays(
            std::path::Path::new("t"),
            1,
            obs,
            1,
            vec![0.0; rows],
            terminals,
        )
        .unwrap()
    }

    #[test]
    fn an_episodes_last_observation_is_its_final_goal() {
        let d = two_episodes();
        assert_eq!(d.valid, vec![0, 1, 2, 3, 5, 6, 7]);
        assert_eq!(d.final_index, vec![4, 4, 4, 4, 4, 8, 8, 8, 8]);
        let s = Sampler::new(&d, 0.5);
        let mut rng = rand::rngs::StdRng::seed_from_u64(0);
        let traj = GoalMix {
            cur: 0.0,
            geom: 0.0,
            traj: 1.0,
            rand: 0.0,
        };
        let mut reached_end = false;
        for _ in 0..2000 {
            let i = s.start(&mut rng);
            let g = s.goal(i, traj, &mut rng);
            let end = if i < 5 { 4 } else { 8 };
            assert!(g > i && g <= end, "trajectory goal {g} for start {i}");
            reached_end |= i == 3 && g == 4;
            let geo = s.geometric(i, &mut rng);
            assert!(geo > i && geo <= end, "geometric goal {geo} for start {i}");
        }
        assert!(
            reached_end,
            "the last row before the end never got the end as its goal"
        );
    }

    #[test]
    fn mixtures_draw_each_kind() {
        let d = two_episodes();
        let s = Sampler::new(&d, 0.99);
        let mut rng = rand::rngs::StdRng::seed_from_u64(1);
        let cur = GoalMix {
            cur: 1.0,
            geom: 0.0,
            traj: 0.0,
            rand: 0.0,
        };
        let rand = GoalMix {
            cur: 0.0,
            geom: 0.0,
            traj: 0.0,
            rand: 1.0,
        };
        let mut crossed = false;
        for _ in 0..500 {
            let i = s.start(&mut rng);
            assert_eq!(s.goal(i, cur, &mut rng), i);
            let g = s.goal(i, rand, &mut rng);
            assert!(d.valid.contains(&g));
            crossed |= (g < 5) != (i < 5);
        }
        assert!(crossed, "random goals never came from the other episode");
    }

    /// The n-step backup sums -1 per row before the goal, stops at the goal
    /// or the episode's end, and is the one-step target's at n = 1.
    #[test]
    fn backups_sum_the_rewards_up_to_the_goal_or_n_steps() {
        let d = two_episodes();
        let gamma = 0.5;
        let s = Sampler::new(&d, gamma);
        let b = |i, g, n| {
            let b = s.backup(i, g, n);
            (b.next, b.reward, b.discount)
        };
        // One step, as `r + gamma * (1 - success) * V(i + 1)` has it.
        assert_eq!(b(0, 0, 1), (1, 0.0, 0.0));
        assert!(b(0, 0, 1).1.is_sign_positive());
        assert_eq!(b(0, 3, 1), (1, -1.0, 0.5));
        assert_eq!(b(0, 6, 1), (1, -1.0, 0.5));
        // Three steps toward a goal beyond them, or in the other episode.
        assert_eq!(b(0, 4, 3), (3, -1.75, 0.125));
        assert_eq!(b(0, 7, 3), (3, -1.75, 0.125));
        // A goal reached on the way: its distance's rewards, no bootstrap.
        assert_eq!(b(0, 2, 3), (3, -1.5, 0.0));
        assert_eq!(b(1, 1, 3), (4, 0.0, 0.0));
        // A goal at the window's end is bootstrapped, as at one step.
        assert_eq!(b(0, 3, 3), (3, -1.75, 0.125));
        // The episode ends first: rows 2 -> 4 are two steps.
        assert_eq!(b(2, 7, 5), (4, -1.5, 0.25));
        assert_eq!(b(6, 2, 5), (8, -1.5, 0.25));
        // The one-step target's f32 values, for any gamma.
        let s = Sampler::new(&d, 0.99);
        let one = s.backup(5, 8, 1);
        assert_eq!((one.reward, one.discount), (-1.0, 0.99f32));
    }

    /// The nearest of several random rows lies much closer to the start, on
    /// average, than one random row, and is still a valid row.
    #[test]
    fn random_goals_can_be_the_nearest_of_several_rows() {
        let d = two_episodes();
        let rand = GoalMix {
            cur: 0.0,
            geom: 0.0,
            traj: 0.0,
            rand: 1.0,
        };
        let mean_gap = |s: &Sampler| {
            let mut rng = rand::rngs::StdRng::seed_from_u64(2);
            let draws = 4000;
            let mut gap = 0.0;
            for _ in 0..draws {
                let i = s.start(&mut rng);
                let g = s.goal(i, rand, &mut rng);
                assert!(d.valid.contains(&g), "goal {g} is not a valid row");
                gap += (d.obs(g)[0] - d.obs(i)[0]).abs();
            }
            gap / draws as f32
        };
        let one = mean_gap(&Sampler::new(&d, 0.99));
        let std = d.obs_stats().1;
        let three = mean_gap(&Sampler::new(&d, 0.99).with_random_candidates(3, &std));
        assert!(three < 0.5 * one, "nearest of 3: {three}, one row: {one}");
        assert!(
            three > 0.0,
            "the nearest of 3 is not always the start itself"
        );
    }
}
