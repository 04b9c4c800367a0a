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
    /// Steps from midpoint to goal, or [`Split::UNKNOWN`].
    pub second: u32,
}

impl Split {
    /// The steps to a goal off the start's trajectory: the dataset does not
    /// say how far it is, so that half always reads the target network.
    pub const UNKNOWN: u32 = u32::MAX;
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
    pub fn sample(
        &mut self,
        s: &Sampler,
        norm: &Normalizer,
        mix: GoalMix,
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
            let (w, split) = split_at_midpoint(d, i, j, rng);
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

/// Quasimetric critic: QRL's states for the teacher, and the student's rows
/// with what the teacher needs for their targets. Teacher and student share
/// each row's start `i`.
#[derive(Default)]
pub struct QuasimetricBatch {
    /// `[3 rows][obs]`: every start `s_i`, then every `s_i+1`, then a
    /// random dataset state per row.
    pub teacher: Vec<f32>,
    /// `[rows][2 obs + act]`: `(s_i, g, a_i)`, `g` under the goal mixture.
    pub student: Vec<f32>,
    /// `[2 rows][obs]`: every row's state `s_i+k` ahead on its trajectory,
    /// then every `g`: the teacher's distance from one to the other gives
    /// the student's target.
    pub ahead_and_goal: Vec<f32>,
    /// Per row, how its target is made.
    pub ahead: Vec<Ahead>,
    /// Per row: start, random state, goal.
    rows: Vec<[usize; 3]>,
}

/// How far a student row's target follows its trajectory.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Ahead {
    /// Steps `k` from `s_i` to the state ahead.
    pub steps: u32,
    /// Whether the trajectory reaches the goal within those steps (then the
    /// target is `gamma^steps` and the teacher is not read).
    pub reached: bool,
}

impl QuasimetricBatch {
    /// `rows` starts, each with a random state and a goal under `mix`; each
    /// target follows the start's trajectory `lookahead` steps (less where
    /// its episode ends or it meets the goal first).
    pub fn sample(
        &mut self,
        s: &Sampler,
        norm: &Normalizer,
        mix: GoalMix,
        lookahead: usize,
        rows: usize,
        rng: &mut impl rand::Rng,
    ) {
        let d = s.data;
        self.rows.clear();
        self.rows.extend((0..rows).map(|_| {
            let i = s.start(rng);
            [i, s.start(rng), s.goal(i, mix, rng)]
        }));
        self.teacher.clear();
        self.student.clear();
        self.ahead_and_goal.clear();
        self.ahead.clear();
        let blocks: [fn(&[usize; 3]) -> usize; 3] = [|r| r[0], |r| r[0] + 1, |r| r[1]];
        for block in blocks {
            for r in &self.rows {
                norm.push(d.obs(block(r)), &mut self.teacher);
            }
        }
        for &[i, _, g] in &self.rows {
            push_row(norm, &mut self.student, d.obs(i), d.obs(g), d.action(i));
            // A valid start has a next row, so at least one step is taken.
            let end = (i + lookahead.max(1)).min(d.final_index[i].max(i + 1));
            let ahead = if (i..=end).contains(&g) {
                Ahead {
                    steps: (g - i) as u32,
                    reached: true,
                }
            } else {
                Ahead {
                    steps: (end - i) as u32,
                    reached: false,
                }
            };
            norm.push(d.obs(i + ahead.steps as usize), &mut self.ahead_and_goal);
            self.ahead.push(ahead);
        }
        for &[_, _, g] in &self.rows {
            norm.push(d.obs(g), &mut self.ahead_and_goal);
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

    /// Two episodes, rows 0..=149 and 150..=299, observation = row index,
    /// action 0.5, and an identity standardization: a row's inputs give its
    /// rows back.
    fn two_episodes() -> (Dataset, Normalizer) {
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
        (d, norm)
    }

    /// Each split matches the rows its halves were built from, and a random
    /// goal off the start's trajectory (earlier in its episode, or in the
    /// other one) is backed up through the start's next row.
    #[test]
    fn transitive_rows_are_the_halves_of_their_split() {
        let (d, norm) = two_episodes();
        let s = Sampler::new(&d, 0.97);
        let mut b = TransitiveBatch::default();
        let mut rng = rand::rngs::StdRng::seed_from_u64(3);
        let every_goal = GoalMix {
            cur: 0.1,
            geom: 0.5,
            traj: 0.4,
            rand: 0.3,
        };
        b.sample(&s, &norm, every_goal, 512, &mut rng);
        assert_eq!(b.main.len(), 512 * 3);
        let mut off_trajectory = 0;
        for (r, split) in b.splits.iter().enumerate() {
            let (i, j) = (b.main[3 * r], b.main[3 * r + 1]);
            let (h1, h2) = (&b.halves[6 * r..6 * r + 3], &b.halves[6 * r + 3..6 * r + 6]);
            let w = h1[1];
            assert_eq!((h1[0], h2[0], h2[1]), (i, w, j));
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
    }

    /// The teacher's three blocks are each row's start, its next row and a
    /// random row; the student's row and the pair its target is read from
    /// share that start, and the state ahead stops at the goal or the
    /// episode's end.
    #[test]
    fn quasimetric_rows_share_their_start() {
        let (d, norm) = two_episodes();
        let s = Sampler::new(&d, 0.97);
        let mut b = QuasimetricBatch::default();
        let mut rng = rand::rngs::StdRng::seed_from_u64(4);
        let mix = GoalMix {
            cur: 0.2,
            geom: 0.4,
            traj: 0.0,
            rand: 0.4,
        };
        let (rows, lookahead) = (512, 10);
        b.sample(&s, &norm, mix, lookahead, rows, &mut rng);
        assert_eq!((b.teacher.len(), b.student.len()), (3 * rows, 3 * rows));
        assert_eq!((b.ahead_and_goal.len(), b.ahead.len()), (2 * rows, rows));
        let (mut reached, mut cut_short) = (0, 0);
        for r in 0..rows {
            let i = b.teacher[r];
            assert!(i != 149.0 && i != 299.0, "row {r}: a final row has no next");
            assert_eq!(b.teacher[rows + r], i + 1.0);
            let (start, g, a) = (b.student[3 * r], b.student[3 * r + 1], b.student[3 * r + 2]);
            assert_eq!((start, a), (i, 0.5));
            let (
                ahead,
                Ahead {
                    steps,
                    reached: met,
                },
            ) = (b.ahead_and_goal[r], b.ahead[r]);
            assert_eq!((ahead, b.ahead_and_goal[rows + r]), (i + steps as f32, g));
            let final_row = if i < 150.0 { 149.0 } else { 299.0 };
            if met {
                assert_eq!(ahead, g, "row {r}: the goal met is where the data stops");
                reached += 1;
            } else {
                assert!(
                    !(i..=ahead).contains(&g),
                    "row {r}: goal {g} passed on the way"
                );
                assert!(steps as usize == lookahead || ahead == final_row, "row {r}");
                cut_short += (ahead == final_row && (steps as usize) < lookahead) as usize;
            }
        }
        // The current goals (0.2) and the near geometric ones are met.
        assert!(
            (100..=300).contains(&reached),
            "{reached} of {rows} goals met"
        );
        assert!(cut_short > 0, "no row near an episode's end");
        let random = &b.teacher[2 * rows..];
        assert!(random.iter().any(|&x| x < 150.0) && random.iter().any(|&x| x >= 150.0));
    }
}
