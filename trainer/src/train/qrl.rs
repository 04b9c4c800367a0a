//! The quasimetric critic's teacher: a distance d(s, g) between states
//! learned by QRL (Wang et al. 2023), a metric residual network
//! ([`loss::mrn_distance`]) whose distances to random states are pushed up
//! while no transition may be longer than one step ([`loss::qrl`]). Pushed
//! against that constraint, a quasimetric tends to the shortest-path
//! distance, and its triangle inequality keeps the two sides of a wall
//! apart: a dead end is rated farther from a goal than the cell it opens
//! onto, where an MLP over `[s, g]` blurs the wall (README: "Critic
//! settings"). The transitive critic reads it for goals off the start's
//! trajectory, where the data offers no midpoint.

use super::batch::{QrlBatch, Split, TransitiveBatch};
use super::engine::{Engine, Ensemble};
use super::loss::{self, QrlTerms};
use super::Normalizer;
use crate::data::sampler::Sampler;
use anyhow::Result;
use dpx_shared::NetSpec;

/// Embedding width (half symmetric, half asymmetric).
pub const EMBED: usize = 64;
/// The mean squared one-step violation the multiplier holds the teacher to.
const EPS: f32 = 0.05;
/// The multiplier's step in log space, each training step, towards holding
/// the constraint: what an Adam step on it comes to while the violation
/// stays on one side of `EPS` (QRL trains it with Adam at the critic's
/// learning rate).
const LAMBDA_STEP: f32 = 3e-4;

/// The teacher network, its multiplier and its buffers.
pub struct Teacher<E> {
    net: E,
    batch: QrlBatch,
    /// log of the constraint's Lagrange multiplier.
    log_lambda: f32,
    d: Vec<f32>,
    /// `[2 rows][obs]`: each row's midpoint, then its goal.
    pairs: Vec<f32>,
}

impl<E: Ensemble> Teacher<E> {
    /// A fresh teacher over `obs_dim` observations with `hidden` layers.
    pub fn new(
        engine: &Engine,
        obs_dim: usize,
        hidden: &[usize],
        lr: f64,
        rng: &mut impl rand::Rng,
    ) -> Result<Self> {
        let spec = NetSpec::new(obs_dim, hidden, EMBED).map_err(|e| anyhow::anyhow!("{e}"))?;
        let init = crate::nets::glorot(&spec, rng);
        Ok(Self {
            net: E::build(engine, &spec, &[init], Some(lr))?,
            batch: QrlBatch::default(),
            log_lambda: 0.0,
            d: Vec::new(),
            pairs: Vec::new(),
        })
    }

    /// One QRL step on `rows` fresh transitions; its loss terms and the
    /// multiplier it ran with.
    pub fn step(
        &mut self,
        sampler: &Sampler,
        norm: &Normalizer,
        rows: usize,
        rng: &mut impl rand::Rng,
    ) -> Result<(QrlTerms, f32)> {
        self.batch.sample(sampler, norm, rows, rng);
        let emb = self.net.forward_train(&self.batch.states, 3 * rows)?;
        self.d.resize(emb.len(), 0.0);
        let lambda = self.log_lambda.exp();
        let terms = loss::qrl(emb, EMBED, lambda, &mut self.d);
        self.net.backward_step(&self.d)?;
        self.log_lambda += LAMBDA_STEP * (terms.violation - EPS).signum();
        Ok((terms, lambda))
    }

    /// Gives every off-trajectory row of `batch` ([`Split::UNKNOWN`]) the
    /// teacher's `gamma^d(s_i+1, g)` as its second half, in each member's
    /// `[E][2 rows]` `halves_q`, in place of the target critic's value.
    pub fn fill_off_trajectory(
        &mut self,
        batch: &TransitiveBatch,
        obs_dim: usize,
        gamma: f32,
        halves_q: &mut [f32],
    ) -> Result<()> {
        let rows = batch.splits.len();
        if batch.splits.iter().all(|s| s.second != Split::UNKNOWN) {
            return Ok(());
        }
        // Every row's second half (s_w, g, a_w), not only the off-trajectory
        // ones: a fixed row count keeps the step free of allocation.
        let width = batch.halves.len() / (2 * rows);
        let second = |r: usize| &batch.halves[(2 * r + 1) * width..];
        self.pairs.clear();
        for part in [0, obs_dim] {
            for r in 0..rows {
                self.pairs
                    .extend_from_slice(&second(r)[part..part + obs_dim]);
            }
        }
        let emb = self.net.forward(&self.pairs, 2 * rows)?;
        let row = |k: usize| &emb[k * EMBED..(k + 1) * EMBED];
        for (r, split) in batch.splits.iter().enumerate() {
            if split.second != Split::UNKNOWN {
                continue;
            }
            let q = gamma.powf(loss::mrn_distance(row(r), row(rows + r)));
            for member in halves_q.chunks_exact_mut(2 * rows) {
                member[2 * r + 1] = q;
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::train::engine::Fused;

    /// Only the second halves of off-trajectory rows change, every member's
    /// alike, to gamma^d between the teacher's embeddings of that half's
    /// two states.
    #[test]
    fn off_trajectory_halves_read_the_teacher() {
        use rand::SeedableRng;
        let mut rng = rand::rngs::StdRng::seed_from_u64(5);
        let od = 2;
        let mut t = Teacher::<Fused>::new(&Engine::DEFAULT, od, &[16, 16], 1e-3, &mut rng).unwrap();
        let width = 2 * od + 1;
        let rows = 3;
        let halves: Vec<f32> = (0..2 * rows * width)
            .map(|k| (k as f32 * 0.37).sin())
            .collect();
        let split = |second| Split { first: 1, second };
        let batch = TransitiveBatch {
            main: vec![0.0; rows * width],
            halves: halves.clone(),
            splits: vec![split(4), split(Split::UNKNOWN), split(2)],
            ..TransitiveBatch::default()
        };
        let before: Vec<f32> = (0..2 * 2 * rows).map(|k| 0.1 + 0.01 * k as f32).collect();
        let mut halves_q = before.clone();
        t.fill_off_trajectory(&batch, od, 0.99, &mut halves_q)
            .unwrap();
        // Row 1's second half is halves row 3: (s_w, g, a_w).
        let second = &halves[3 * width..4 * width];
        let emb = t.net.forward(&second[..2 * od], 2).unwrap().to_vec();
        let q = 0.99f32.powf(loss::mrn_distance(&emb[..EMBED], &emb[EMBED..]));
        for (k, (&b, &a)) in before.iter().zip(&halves_q).enumerate() {
            if k % (2 * rows) == 3 {
                assert!(
                    (a - q).abs() < 1e-6,
                    "member {}: {a} vs {q}",
                    k / (2 * rows)
                );
            } else {
                assert_eq!(a, b, "entry {k} changed");
            }
        }
    }
}
