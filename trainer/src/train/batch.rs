//! Training batches, sampled into buffers that live as long as the run:
//! after the first step, sampling allocates nothing. Rows are network
//! inputs, standardized as the edge will standardize them.

use super::Normalizer;
use crate::data::sampler::{GoalMix, Sampler};
use crate::data::Dataset;
use rand::RngExt;
use rand_distr::{Distribution, StandardNormal};

/// `[s, g, a]` (standardized observation and goal, raw action) appended to `x`.
pub(super) fn push_row(norm: &Normalizer, x: &mut Vec<f32>, s: &[f32], g: &[f32], a: &[f32]) {
    norm.push(s, x);
    norm.push(g, x);
    x.extend_from_slice(a);
}

/// Flow matching: inputs `[s, g, x_t, t]` and velocity targets `x1 - x0`.
#[derive(Default)]
pub struct FlowBatch {
    /// `[rows][2 obs + act + 1]`.
    pub x: Vec<f32>,
    /// `[rows][act]`.
    pub target: Vec<f32>,
}

impl FlowBatch {
    /// `rows` dataset actions with trajectory goals, each at a uniform time
    /// on its straight path from Gaussian noise.
    pub fn sample(
        &mut self,
        s: &Sampler,
        norm: &Normalizer,
        rows: usize,
        rng: &mut impl rand::Rng,
    ) {
        self.sample_with(s, norm, rows, rng, |_, _| {});
    }

    /// [`Self::sample`], calling `also(start, goal)` with each row's dataset
    /// indices.
    pub fn sample_with(
        &mut self,
        s: &Sampler,
        norm: &Normalizer,
        rows: usize,
        rng: &mut impl rand::Rng,
        mut also: impl FnMut(usize, usize),
    ) {
        let d = s.data;
        self.x.clear();
        self.target.clear();
        for _ in 0..rows {
            let i = s.start(rng);
            let g = s.goal(i, GoalMix::ACTOR, rng);
            also(i, g);
            norm.push(d.obs(i), &mut self.x);
            norm.push(d.obs(g), &mut self.x);
            let t: f32 = rng.random::<f32>();
            for &x1 in d.action(i) {
                let x0: f32 = StandardNormal.sample(rng);
                self.x.push((1.0 - t) * x0 + t * x1);
                self.target.push(x1 - x0);
            }
            self.x.push(t);
        }
    }
}

/// A flow batch with the critic's rows of the same samples, for an actor
/// whose flow loss the critic weights (FM-IQL): `[s, g, a]` for Q and
/// `[s, g]` for V, the dataset action `a` itself.
#[derive(Default)]
pub struct WeightedFlowBatch {
    /// The flow-matching rows.
    pub flow: FlowBatch,
    /// `[rows][2 obs + act]`.
    pub qa: Vec<f32>,
    /// `[rows][2 obs]`.
    pub v_in: Vec<f32>,
}

impl WeightedFlowBatch {
    /// `rows` samples as [`FlowBatch::sample`] draws them.
    pub fn sample(
        &mut self,
        s: &Sampler,
        norm: &Normalizer,
        rows: usize,
        rng: &mut impl rand::Rng,
    ) {
        let d = s.data;
        let (qa, v_in) = (&mut self.qa, &mut self.v_in);
        qa.clear();
        v_in.clear();
        self.flow.sample_with(s, norm, rows, rng, |i, g| {
            push_row(norm, qa, d.obs(i), d.obs(g), d.action(i));
            push_row(norm, v_in, d.obs(i), d.obs(g), &[]);
        });
    }
}

/// A one-step actor's batch (TRL-RPG): the actor's inputs `[s, g, x0, 0]`
/// with Gaussian noise x0 (its action is `x0 + output`, one Euler step of
/// the proposer's layout), and the same rows' `[s, g]`, noise and dataset
/// actions, trajectory goals as the proposer draws them.
#[derive(Default)]
pub struct OneStepBatch {
    /// `[rows][2 obs + act + 1]`.
    pub x: Vec<f32>,
    /// `[rows][2 obs]`.
    pub sg: Vec<f32>,
    /// `[rows][act]`.
    pub noise: Vec<f32>,
    /// `[rows][act]`.
    pub action: Vec<f32>,
}

impl OneStepBatch {
    /// `rows` start rows with trajectory goals and fresh noise.
    pub fn sample(
        &mut self,
        s: &Sampler,
        norm: &Normalizer,
        rows: usize,
        rng: &mut impl rand::Rng,
    ) {
        let d = s.data;
        for v in [&mut self.x, &mut self.sg, &mut self.noise, &mut self.action] {
            v.clear();
        }
        for _ in 0..rows {
            let i = s.start(rng);
            let g = s.goal(i, GoalMix::ACTOR, rng);
            let at = self.sg.len();
            push_row(norm, &mut self.sg, d.obs(i), d.obs(g), &[]);
            self.x.extend_from_slice(&self.sg[at..]);
            for _ in 0..d.action_dim {
                let x0: f32 = StandardNormal.sample(rng);
                self.x.push(x0);
                self.noise.push(x0);
            }
            self.x.push(0.0);
            self.action.extend_from_slice(d.action(i));
        }
    }
}

/// How a transitive row splits at its midpoint: `first` steps from the
/// start to the midpoint, `second` from the midpoint to the goal.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Split {
    /// Steps from start to midpoint.
    pub first: u32,
    /// Steps from midpoint to goal, or [`Split::UNKNOWN`].
    pub second: u32,
}

impl Split {
    /// The steps to a goal off the start's trajectory: the dataset does not
    /// say how far it is, so that half always reads the target network.
    pub const UNKNOWN: u32 = u32::MAX;

    /// Both halves through a midpoint from anywhere in the dataset.
    pub const STITCHED: Self = Self {
        first: Self::UNKNOWN,
        second: Self::UNKNOWN,
    };

    /// Whether the midpoint came from anywhere in the dataset rather than
    /// from between start and goal: its path is one the data never drove
    /// in one piece, so it can only vouch that the goal is at most that far.
    pub fn is_stitched(self) -> bool {
        self.first == Self::UNKNOWN
    }
}

/// Transitive critic: `(s_i, g, a_i)` and the two halves through a midpoint.
#[derive(Default)]
pub struct TransitiveBatch {
    /// `[rows][2 obs + act]`: `(s_i, s_j, a_i)`.
    pub main: Vec<f32>,
    /// `[2 rows][2 obs + act]`: `(s_i, s_w, a_i)` then `(s_w, s_j, a_w)` per row.
    pub halves: Vec<f32>,
    /// Per row, the steps of each half.
    pub splits: Vec<Split>,
}

impl TransitiveBatch {
    /// `rows` pairs `(i, j)` under `mix`. A goal on the start's trajectory
    /// (`i <= j <= final`) splits at a midpoint `w` strictly between `i` and
    /// `j` when there is one (`j - i >= 2`); otherwise `w = i`, and both
    /// halves are exact (`gamma^0`, `gamma^(j - i)`). Any other goal (from
    /// the mixture's random share) is backed up one step, `w = i + 1`: the
    /// only path to it the data vouches for is the start's own next step,
    /// so those rows ask that the value fall by a step along every
    /// transition, for goals no trajectory reaches as well.
    ///
    /// A `stitch` share of rows instead splits at a midpoint drawn from the
    /// whole dataset ([`Split::STITCHED`]): start to there on one
    /// trajectory, there to the goal on another. No trajectory alone passes
    /// both, so these are the rows that can join two of them.
    pub fn sample(
        &mut self,
        s: &Sampler,
        norm: &Normalizer,
        mix: GoalMix,
        stitch: f64,
        rows: usize,
        rng: &mut impl rand::Rng,
    ) {
        let d = s.data;
        self.main.clear();
        self.halves.clear();
        self.splits.clear();
        for _ in 0..rows {
            let i = s.start(rng);
            let j = s.goal(i, mix, rng);
            // Drawn only when asked for, so that runs without stitching
            // keep their random stream.
            let (w, split) = if stitch > 0.0 && rng.random::<f64>() < stitch {
                (s.start(rng), Split::STITCHED)
            } else {
                split_at_midpoint(d, i, j, rng)
            };
            push_row(norm, &mut self.main, d.obs(i), d.obs(j), d.action(i));
            push_row(norm, &mut self.halves, d.obs(i), d.obs(w), d.action(i));
            push_row(norm, &mut self.halves, d.obs(w), d.obs(j), d.action(w));
            self.splits.push(split);
        }
    }
}

/// Where the pair `(i, j)` splits: at a uniform midpoint strictly between
/// them when `j` lies on `i`'s trajectory (`w = i` when `j - i < 2`),
/// else one step in, `w = i + 1`, with the goal's side [`Split::UNKNOWN`].
fn split_at_midpoint(d: &Dataset, i: usize, j: usize, rng: &mut impl rand::Rng) -> (usize, Split) {
    if on_trajectory(d, i, j) {
        let w = midpoint(i, j, rng);
        let split = Split {
            first: (w - i) as u32,
            second: (j - w) as u32,
        };
        (w, split)
    } else {
        let split = Split {
            first: 1,
            second: Split::UNKNOWN,
        };
        (i + 1, split)
    }
}

/// Whether row `j` is `i` or comes after it in `i`'s episode.
fn on_trajectory(d: &Dataset, i: usize, j: usize) -> bool {
    (i..=d.final_index[i].max(i)).contains(&j)
}

/// A row strictly between `i` and `j` (uniform), or `i` when there is none.
pub fn midpoint(i: usize, j: usize, rng: &mut impl rand::Rng) -> usize {
    if j >= i + 2 {
        rng.random_range(i + 1..j)
    } else {
        i
    }
}

/// IQL: `(s, g, a)`, `(s, g)`, `(s', g)` and each row's backup
/// ([`Sampler::backup`]), `s'` the row it bootstraps from.
#[derive(Default)]
pub struct IqlBatch {
    /// `[rows][2 obs + act]`.
    pub qa: Vec<f32>,
    /// `[rows][2 obs]`.
    pub v_in: Vec<f32>,
    /// `[rows][2 obs]`: the backup's observation and the same goal.
    pub v_next: Vec<f32>,
    /// The backup's discounted rewards.
    pub reward: Vec<f32>,
    /// The backup's discount of `V(s', g)`.
    pub discount: Vec<f32>,
}

impl IqlBatch {
    /// `rows` transitions with goals under `mix`, backed up over `n_step`
    /// dataset steps.
    pub fn sample(
        &mut self,
        s: &Sampler,
        norm: &Normalizer,
        mix: GoalMix,
        n_step: usize,
        rows: usize,
        rng: &mut impl rand::Rng,
    ) {
        let d = s.data;
        for v in [
            &mut self.qa,
            &mut self.v_in,
            &mut self.v_next,
            &mut self.reward,
            &mut self.discount,
        ] {
            v.clear();
        }
        for _ in 0..rows {
            let i = s.start(rng);
            let g = s.goal(i, mix, rng);
            let backup = s.backup(i, g, n_step);
            push_row(norm, &mut self.qa, d.obs(i), d.obs(g), d.action(i));
            push_row(norm, &mut self.v_in, d.obs(i), d.obs(g), &[]);
            push_row(norm, &mut self.v_next, d.obs(backup.next), d.obs(g), &[]);
            self.reward.push(backup.reward);
            self.discount.push(backup.discount);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn midpoints_lie_strictly_between_start_and_goal() {
        let mut rng = rand::rngs::StdRng::seed_from_u64(2);
        for (i, j) in [(3, 3), (3, 4), (3, 5), (3, 20)] {
            for _ in 0..200 {
                let w = midpoint(i, j, &mut rng);
                if j >= i + 2 {
                    assert!(i < w && w < j, "midpoint {w} of {i}..{j}");
                } else {
                    assert_eq!(w, i);
                }
            }
        }
    }

    /// Each split matches the rows its halves were built from, and a random
    /// goal off the start's trajectory (earlier in its episode, or in the
    /// other one) is backed up through the start's next row.
    #[test]
    fn transitive_rows_are_the_halves_of_their_split() {
        // Two episodes, rows 0..=149 and 150..=299, observation = row index,
        // an identity standardization: a row's inputs give its rows back.
        let rows = 300;
        let obs: Vec<f32> = (0..rows).map(|r| r as f32).collect();
        let mut terminals = vec![false; rows];
        terminals[149] = true;
        terminals[rows - 1] = true;
        let d = Dataset::from_arrays(
            std::path::Path::new("t"),
            1,
            obs,
            1,
            vec![0.5; rows],
            terminals,
        )
        .unwrap();
        let norm = Normalizer {
            mean: vec![0.0],
            std: vec![1.0],
        };
        let s = Sampler::new(&d, 0.97);
        let mut b = TransitiveBatch::default();
        let mut rng = rand::rngs::StdRng::seed_from_u64(3);
        let every_goal = GoalMix {
            cur: 0.1,
            geom: 0.5,
            traj: 0.4,
            rand: 0.3,
        };
        b.sample(&s, &norm, every_goal, 0.0, 512, &mut rng);
        assert_eq!(b.main.len(), 512 * 3);
        // Row r's start, midpoint and goal, checked to be the rows its
        // halves were built from.
        let start_mid_goal = |b: &TransitiveBatch, r: usize| {
            let (i, j) = (b.main[3 * r], b.main[3 * r + 1]);
            let (h1, h2) = (&b.halves[6 * r..6 * r + 3], &b.halves[6 * r + 3..6 * r + 6]);
            let w = h1[1];
            assert_eq!((h1[0], h2[0], h2[1]), (i, w, j), "row {r}");
            (i, w, j)
        };
        let mut off_trajectory = 0;
        for (r, split) in b.splits.iter().enumerate() {
            let (i, w, j) = start_mid_goal(&b, r);
            assert_eq!(w - i, split.first as f32);
            let final_row = if i < 150.0 { 149.0 } else { 299.0 };
            if (i..=final_row).contains(&j) {
                assert_eq!(j - w, split.second as f32);
                if j - i >= 2.0 {
                    assert!(split.first >= 1 && split.second >= 1, "row {r}: {split:?}");
                }
            } else {
                assert_eq!((split.first, split.second), (1, Split::UNKNOWN), "row {r}");
                off_trajectory += 1;
            }
        }
        // About the random share (0.3 of 1.3) lands off the trajectory.
        assert!((60..=180).contains(&off_trajectory), "{off_trajectory}");

        // Stitching: about its share of rows split at a dataset row with a
        // next step, from either episode, with neither half's steps known.
        b.sample(&s, &norm, every_goal, 0.5, 512, &mut rng);
        let mut stitched = 0;
        let mut other_episode = 0;
        for (r, split) in b.splits.iter().enumerate() {
            let (i, w, _) = start_mid_goal(&b, r);
            if split.is_stitched() {
                assert_eq!(*split, Split::STITCHED);
                assert!(w != 149.0 && w != 299.0, "midpoint {w} has no next step");
                stitched += 1;
                other_episode += ((i < 150.0) != (w < 150.0)) as usize;
            }
        }
        assert!((200..=312).contains(&stitched), "{stitched}");
        assert!(
            other_episode > stitched / 4,
            "{other_episode} of {stitched}"
        );
    }
}
