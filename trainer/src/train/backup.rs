//! The Q-learning critic's batches. Its backup takes the max over next
//! actions among candidates the frozen proposer draws at s', so the critic is
//! only ever asked about actions the proposer can produce (the decoupling).
//!
//! Drawing K' candidates means K Euler steps of the proposer on K' rows per
//! transition, several times the cost of the critic's own step. The proposer
//! is frozen, so a transition's candidates never go stale: they are drawn once
//! into a [`CandidateBank`] of transitions, a slice of which is replaced by
//! fresh ones every step, and each batch is drawn from the whole bank. With
//! the bank [`BANK_BATCHES`] batches large and [`REUSE`] uses per transition,
//! a step pays for `batch / REUSE` transitions' candidates.

use super::batch::push_row;
use super::engine::Ensemble;
use super::resume::BankState;
use super::Normalizer;
use crate::data::sampler::{GoalMix, Sampler};
use anyhow::Result;
use rand::RngExt;
use rand_distr::{Distribution, StandardNormal};

/// The bank holds this many batches' worth of transitions.
pub const BANK_BATCHES: usize = 32;
/// How many batches use a transition, on average, before it is replaced.
pub const REUSE: usize = 8;
/// Transitions whose candidates are drawn in one proposer batch.
const DRAW_CHUNK: usize = 64;

/// Transitions `(s, g, a, s')` with goals from a mixture, `s'` the row
/// their n-step backup bootstraps from, each with K' proposer candidates at
/// `(s', g)`.
pub struct CandidateBank {
    capacity: usize,
    per_transition: usize,
    flow_steps: usize,
    n_step: usize,
    action_dim: usize,
    starts: Vec<usize>,
    goals: Vec<usize>,
    /// `[transition][K'][action]`.
    actions: Vec<f32>,
    /// The oldest transition, the next to be replaced.
    oldest: usize,
    /// Proposer rows `[chunk][K'][s', g, a, t]`.
    flow_in: Vec<f32>,
    /// The slots being redrawn.
    slots: Vec<usize>,
}

/// A Q-learning batch: the rows to train and the rows of their backups.
#[derive(Default)]
pub struct QBatch {
    /// `[rows][s, g, a]`, standardized observation and goal, raw action.
    pub qa: Vec<f32>,
    /// `[rows][K'][s', g, a']` with the K' proposer candidates a'.
    pub next: Vec<f32>,
    /// The backup's discounted rewards ([`Sampler::backup`]).
    pub reward: Vec<f32>,
    /// The backup's discount of the max over candidates.
    pub discount: Vec<f32>,
}

impl CandidateBank {
    /// An empty bank of `capacity` transitions with `per_transition` (K')
    /// candidates of `action_dim` each, drawn with `flow_steps` (K) Euler
    /// steps, backed up over `n_step` dataset steps. Its memory is taken
    /// here, once.
    pub fn new(
        capacity: usize,
        per_transition: usize,
        flow_steps: usize,
        n_step: usize,
        action_dim: usize,
    ) -> Self {
        Self {
            capacity,
            per_transition,
            flow_steps,
            n_step,
            action_dim,
            starts: Vec::with_capacity(capacity),
            goals: Vec::with_capacity(capacity),
            actions: Vec::with_capacity(capacity * per_transition * action_dim),
            oldest: 0,
            flow_in: Vec::new(),
            slots: Vec::with_capacity(DRAW_CHUNK),
        }
    }

    /// K'.
    pub fn per_transition(&self) -> usize {
        self.per_transition
    }

    /// Transitions in the bank.
    pub fn len(&self) -> usize {
        self.starts.len()
    }

    /// Whether the bank holds no transition yet.
    pub fn is_empty(&self) -> bool {
        self.starts.is_empty()
    }

    /// Whether new transitions now replace old ones.
    pub fn is_full(&self) -> bool {
        self.starts.len() == self.capacity
    }

    /// Its transitions and candidates, for a resumed run.
    pub fn state(&self) -> BankState {
        BankState {
            starts: self.starts.iter().map(|&i| i as u64).collect(),
            goals: self.goals.iter().map(|&g| g as u64).collect(),
            actions: self.actions.clone(),
            oldest: self.oldest as u64,
        }
    }

    /// Takes up what [`Self::state`] gave, refusing a bank of another size.
    pub fn restore(&mut self, s: &BankState) -> Result<()> {
        let n = s.starts.len();
        anyhow::ensure!(
            n <= self.capacity
                && s.goals.len() == n
                && s.actions.len() == n * self.per_transition * self.action_dim
                && (s.oldest as usize) < self.capacity.max(1),
            "the run state's Q-learning bank does not fit this run's"
        );
        self.starts = s.starts.iter().map(|&i| i as usize).collect();
        self.goals = s.goals.iter().map(|&g| g as usize).collect();
        self.actions.clear();
        self.actions.extend_from_slice(&s.actions);
        self.oldest = s.oldest as usize;
        Ok(())
    }

    /// Adds `count` fresh transitions with their candidates, replacing the
    /// oldest ones once the bank is full.
    pub fn refresh<E: Ensemble>(
        &mut self,
        count: usize,
        s: &Sampler,
        norm: &Normalizer,
        mix: GoalMix,
        proposer: &mut E,
        rng: &mut impl rand::Rng,
    ) -> Result<()> {
        // The slot list is taken out so that the bank can be borrowed beside it.
        let mut slots = std::mem::take(&mut self.slots);
        let mut left = count;
        let mut drawn = Ok(());
        while left > 0 && drawn.is_ok() {
            let chunk = left.min(DRAW_CHUNK);
            slots.clear();
            slots.extend((0..chunk).map(|_| {
                let i = s.start(rng);
                self.put(i, s.goal(i, mix, rng))
            }));
            drawn = self.draw_candidates(&slots, s, norm, proposer, rng);
            left -= chunk;
        }
        self.slots = slots;
        drawn
    }

    /// Stores transition `(i, g)` in a free slot, or in the oldest one when
    /// the bank is full, and returns the slot.
    fn put(&mut self, i: usize, g: usize) -> usize {
        if self.starts.len() < self.capacity {
            self.starts.push(i);
            self.goals.push(g);
            self.actions.resize(
                self.starts.len() * self.per_transition * self.action_dim,
                0.0,
            );
            self.starts.len() - 1
        } else {
            let slot = self.oldest;
            self.oldest = (self.oldest + 1) % self.capacity;
            self.starts[slot] = i;
            self.goals[slot] = g;
            slot
        }
    }

    /// The method's sampling, batched over transitions: from Gaussian noise,
    /// K Euler steps `a += v(s', g, a, k / K) / K`, then one clip to [-1, 1].
    /// The candidates integrate in place inside the proposer's input rows.
    fn draw_candidates<E: Ensemble>(
        &mut self,
        slots: &[usize],
        s: &Sampler,
        norm: &Normalizer,
        proposer: &mut E,
        rng: &mut impl rand::Rng,
    ) -> Result<()> {
        let d = s.data;
        let (ad, k) = (d.action_dim, self.per_transition);
        let ctx = 2 * d.obs_dim;
        let width = ctx + ad + 1;
        self.flow_in.clear();
        for &slot in slots {
            let goal = self.goals[slot];
            let next = s.backup(self.starts[slot], goal, self.n_step).next;
            contexts_with(
                norm,
                &mut self.flow_in,
                d.obs(next),
                d.obs(goal),
                k,
                |row| {
                    row.extend((0..ad).map(|_| -> f32 { StandardNormal.sample(&mut *rng) }));
                    row.push(0.0);
                },
            );
        }
        let rows = slots.len() * k;
        let dt = 1.0 / self.flow_steps as f32;
        for step in 0..self.flow_steps {
            let t = step as f32 / self.flow_steps as f32;
            for row in self.flow_in.chunks_exact_mut(width) {
                row[width - 1] = t;
            }
            let v = proposer.forward(&self.flow_in, rows)?;
            for (row, v) in self.flow_in.chunks_exact_mut(width).zip(v.chunks_exact(ad)) {
                for (a, v) in row[ctx..ctx + ad].iter_mut().zip(v) {
                    *a += v * dt;
                }
            }
        }
        let mut rows = self.flow_in.chunks_exact(width);
        for &slot in slots {
            for out in self.actions[slot * k * ad..(slot + 1) * k * ad].chunks_exact_mut(ad) {
                let row = rows.next().expect("a row per candidate");
                for (o, a) in out.iter_mut().zip(&row[ctx..ctx + ad]) {
                    *o = a.clamp(-1.0, 1.0);
                }
            }
        }
        Ok(())
    }

    /// Fills `batch` with `rows` transitions drawn uniformly from the bank.
    pub fn draw(
        &self,
        s: &Sampler,
        norm: &Normalizer,
        rows: usize,
        rng: &mut impl rand::Rng,
        batch: &mut QBatch,
    ) {
        let d = s.data;
        let (ad, k) = (d.action_dim, self.per_transition);
        for v in [
            &mut batch.qa,
            &mut batch.next,
            &mut batch.reward,
            &mut batch.discount,
        ] {
            v.clear();
        }
        for _ in 0..rows {
            let slot = rng.random_range(0..self.len());
            let (i, g) = (self.starts[slot], self.goals[slot]);
            push_row(norm, &mut batch.qa, d.obs(i), d.obs(g), d.action(i));
            let backup = s.backup(i, g, self.n_step);
            let mut cands = self.actions[slot * k * ad..(slot + 1) * k * ad].chunks_exact(ad);
            contexts_with(
                norm,
                &mut batch.next,
                d.obs(backup.next),
                d.obs(g),
                k,
                |row| {
                    row.extend_from_slice(cands.next().expect("K' candidates"));
                },
            );
            batch.reward.push(backup.reward);
            batch.discount.push(backup.discount);
        }
    }
}

/// Appends `count` rows that start with the same standardized `[s, g]`
/// (standardized once, then copied), each finished by `rest`.
fn contexts_with(
    norm: &Normalizer,
    out: &mut Vec<f32>,
    s: &[f32],
    g: &[f32],
    count: usize,
    mut rest: impl FnMut(&mut Vec<f32>),
) {
    let start = out.len();
    push_row(norm, out, s, g, &[]);
    let ctx = start..out.len();
    for c in 0..count {
        if c > 0 {
            out.extend_from_within(ctx.clone());
        }
        rest(out);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::data::Dataset;
    use crate::train::engine::{Engine, Fused};
    use dpx_shared::NetSpec;
    use rand::SeedableRng;

    /// One episode whose observations are their row indices.
    fn counting_episode(rows: usize) -> Dataset {
        let obs: Vec<f32> = (0..rows).map(|r| r as f32).collect();
        let mut terminals = vec![false; rows];
        terminals[rows - 1] = true;
        let actions = vec![0.25; rows];
        Dataset::from_arrays(std::path::Path::new("t"), 1, obs, 1, actions, terminals).unwrap()
    }

    /// A standardization that leaves a row's index as it is.
    fn identity() -> Normalizer {
        Normalizer {
            mean: vec![0.0],
            std: vec![1.0],
        }
    }

    /// Goals of every kind but uniform trajectory ones.
    const MIX: GoalMix = GoalMix {
        cur: 0.3,
        geom: 0.3,
        traj: 0.0,
        rand: 0.4,
    };

    /// A proposer whose velocity is `v` everywhere: zero weights, output bias `v`.
    fn constant_velocity(v: f32) -> Fused {
        let spec = NetSpec::new(4, &[8], 1).unwrap();
        let mut params = vec![0.0; spec.param_count()];
        let out = spec.layers().last().unwrap();
        params[out.bias().start] = v;
        Fused::build(&Engine::DEFAULT, &spec, &[params], None).unwrap()
    }

    /// Each training row backs up from its own next row with its own goal,
    /// the reward says whether the goal is the start, and the candidates are
    /// the flow's: a velocity of +-5 for one unit of time lands every one at
    /// the clip.
    #[test]
    fn bank_rows_back_up_from_the_next_row_through_the_proposers_candidates() {
        let data = counting_episode(50);
        let s = Sampler::new(&data, 0.9);
        let (norm, mix) = (identity(), MIX);
        let mut rng = rand::rngs::StdRng::seed_from_u64(5);
        for v in [5.0, -5.0] {
            let (k, rows) = (3, 40);
            let mut bank = CandidateBank::new(16, k, 4, 1, 1);
            let mut proposer = constant_velocity(v);
            bank.refresh(10, &s, &norm, mix, &mut proposer, &mut rng)
                .unwrap();
            assert_eq!((bank.len(), bank.is_full()), (10, false));
            bank.refresh(10, &s, &norm, mix, &mut proposer, &mut rng)
                .unwrap();
            assert_eq!((bank.len(), bank.is_full()), (16, true));
            let mut b = QBatch::default();
            bank.draw(&s, &norm, rows, &mut rng, &mut b);
            assert_eq!((b.qa.len(), b.next.len()), (rows * 3, rows * k * 3));
            for r in 0..rows {
                let (i, g, a) = (b.qa[3 * r], b.qa[3 * r + 1], b.qa[3 * r + 2]);
                assert_eq!(a, 0.25, "the dataset's action");
                let reached = i == g;
                assert_eq!(
                    (b.reward[r], b.discount[r]),
                    (reached as u8 as f32 - 1.0, !reached as u8 as f32 * 0.9)
                );
                for next in b.next[3 * k * r..3 * k * (r + 1)].chunks_exact(3) {
                    assert_eq!((next[0], next[1]), (i + 1.0, g));
                    assert_eq!(next[2], v.clamp(-1.0, 1.0));
                }
            }
        }
    }

    /// Over n steps, each row's candidates are drawn at the row its backup
    /// bootstraps from, with that backup's rewards and discount.
    #[test]
    fn n_step_bank_rows_back_up_from_n_rows_on() {
        let data = counting_episode(50);
        let s = Sampler::new(&data, 0.9);
        let (norm, mix) = (identity(), MIX);
        let mut rng = rand::rngs::StdRng::seed_from_u64(6);
        let (k, n) = (2, 5);
        let mut bank = CandidateBank::new(32, k, 2, n, 1);
        bank.refresh(32, &s, &norm, mix, &mut constant_velocity(5.0), &mut rng)
            .unwrap();
        let mut b = QBatch::default();
        bank.draw(&s, &norm, 64, &mut rng, &mut b);
        let mut bootstrapped = 0;
        for r in 0..64 {
            let (i, g) = (b.qa[3 * r] as usize, b.qa[3 * r + 1] as usize);
            let backup = s.backup(i, g, n);
            assert_eq!(
                (b.reward[r], b.discount[r]),
                (backup.reward, backup.discount)
            );
            for next in b.next[3 * k * r..3 * k * (r + 1)].chunks_exact(3) {
                assert_eq!(
                    (next[0], next[1], next[2]),
                    (backup.next as f32, g as f32, 1.0)
                );
            }
            bootstrapped += (backup.discount > 0.0 && backup.next > i + 1) as usize;
        }
        assert!(
            bootstrapped > 16,
            "{bootstrapped} rows backed up over several steps"
        );
    }
}
