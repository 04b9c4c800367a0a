//! Training batches, sampled into buffers that live as long as the run:
//! after the first step, sampling allocates nothing. Rows are network
//! inputs, standardized as the edge will standardize them.

use super::Normalizer;
use crate::data::sampler::{GoalMix, Sampler};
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
        let d = s.data;
        self.x.clear();
        self.target.clear();
        for _ in 0..rows {
            let i = s.start(rng);
            let g = s.goal(i, GoalMix::ACTOR, rng);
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

/// How a transitive row splits at its midpoint: `first` steps from the
/// start to the midpoint, `second` from the midpoint to the goal.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Split {
    /// Steps from start to midpoint.
    pub first: u32,
    /// Steps from midpoint to goal.
    pub second: u32,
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
    /// `rows` in-trajectory pairs `i <= j` under `mix` (whose random share
    /// is ignored: a transitive target needs the goal on the start's
    /// trajectory), each split at a midpoint `w` strictly between `i` and `j`
    /// when there is one (`j - i >= 2`); otherwise `w = i`, and both halves
    /// are exact (`gamma^0`, `gamma^(j - i)`).
    pub fn sample(
        &mut self,
        s: &Sampler,
        norm: &Normalizer,
        mix: GoalMix,
        rows: usize,
        rng: &mut impl rand::Rng,
    ) {
        let d = s.data;
        let mix = GoalMix { rand: 0.0, ..mix };
        self.main.clear();
        self.halves.clear();
        self.splits.clear();
        for _ in 0..rows {
            let i = s.start(rng);
            let j = s.goal(i, mix, rng);
            let w = midpoint(i, j, rng);
            push_row(norm, &mut self.main, d.obs(i), d.obs(j), d.action(i));
            push_row(norm, &mut self.halves, d.obs(i), d.obs(w), d.action(i));
            push_row(norm, &mut self.halves, d.obs(w), d.obs(j), d.action(w));
            self.splits.push(Split {
                first: (w - i) as u32,
                second: (j - w) as u32,
            });
        }
    }
}

/// A row strictly between `i` and `j` (uniform), or `i` when there is none.
pub fn midpoint(i: usize, j: usize, rng: &mut impl rand::Rng) -> usize {
    if j >= i + 2 {
        rng.random_range(i + 1..j)
    } else {
        i
    }
}

/// IQL: `(s, g, a)`, `(s, g)`, `(s', g)`, reward and mask from goal indices.
#[derive(Default)]
pub struct IqlBatch {
    /// `[rows][2 obs + act]`.
    pub qa: Vec<f32>,
    /// `[rows][2 obs]`.
    pub v_in: Vec<f32>,
    /// `[rows][2 obs]`: next observation and the same goal.
    pub v_next: Vec<f32>,
    /// `success - 1`.
    pub reward: Vec<f32>,
    /// `1 - success`.
    pub mask: Vec<f32>,
}

impl IqlBatch {
    /// `rows` transitions with goals under `mix`; success is the goal being
    /// the start row itself.
    pub fn sample(
        &mut self,
        s: &Sampler,
        norm: &Normalizer,
        mix: GoalMix,
        rows: usize,
        rng: &mut impl rand::Rng,
    ) {
        let d = s.data;
        for v in [
            &mut self.qa,
            &mut self.v_in,
            &mut self.v_next,
            &mut self.reward,
            &mut self.mask,
        ] {
            v.clear();
        }
        for _ in 0..rows {
            let i = s.start(rng);
            let g = s.goal(i, mix, rng);
            let success = (g == i) as u8 as f32;
            push_row(norm, &mut self.qa, d.obs(i), d.obs(g), d.action(i));
            push_row(norm, &mut self.v_in, d.obs(i), d.obs(g), &[]);
            push_row(norm, &mut self.v_next, d.obs(i + 1), d.obs(g), &[]);
            self.reward.push(success - 1.0);
            self.mask.push(1.0 - success);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::data::Dataset;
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

    /// Observations are row indices, so a row's standardized values give its
    /// rows back: each split matches the rows its halves were built from.
    #[test]
    fn transitive_rows_are_the_halves_of_their_split() {
        let rows = 300;
        let obs: Vec<f32> = (0..rows).map(|r| r as f32).collect();
        let mut terminals = vec![false; rows];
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
        b.sample(
            &s,
            &norm,
            GoalMix {
                cur: 0.1,
                geom: 0.5,
                traj: 0.4,
                rand: 0.3,
            },
            512,
            &mut rng,
        );
        assert_eq!(b.main.len(), 512 * 3);
        for (r, split) in b.splits.iter().enumerate() {
            let (i, j) = (b.main[3 * r], b.main[3 * r + 1]);
            let (h1, h2) = (&b.halves[6 * r..6 * r + 3], &b.halves[6 * r + 3..6 * r + 6]);
            let w = h1[1];
            assert_eq!((h1[0], h2[0], h2[1]), (i, w, j));
            assert_eq!(w - i, split.first as f32);
            assert_eq!(j - w, split.second as f32);
            if j - i >= 2.0 {
                assert!(split.first >= 1 && split.second >= 1, "row {r}: {split:?}");
            }
        }
    }
}
