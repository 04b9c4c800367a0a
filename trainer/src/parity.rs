//! Host/edge parity: two deciders on the same contexts and the same candidate
//! noise must pick the same candidate and return (nearly) the same action.

use crate::data::Dataset;
use crate::eval::Decider;
use anyhow::Result;
pub use dpx_edge::export::Contexts;
use dpx_shared::Selection;
use rand::{RngExt, SeedableRng};
use serde::Serialize;

/// `count` contexts from `data`, reproducible from `seed`: a random row's
/// observation, and a random row's observation as the goal.
pub fn sample_contexts(data: &Dataset, count: usize, seed: u64) -> Contexts {
    let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
    let mut pick = || data.valid[rng.random_range(0..data.valid.len())];
    let mut ctx = Contexts::default();
    for _ in 0..count {
        ctx.obs.push(data.obs(pick()).to_vec());
        ctx.goals.push(data.obs(pick()).to_vec());
    }
    ctx
}

/// How two deciders compare.
#[derive(Debug, Clone, Serialize)]
pub struct PairReport {
    /// First decider.
    pub a: String,
    /// Second decider.
    pub b: String,
    /// Contexts compared.
    pub contexts: usize,
    /// Fraction of contexts where both chose the same candidate.
    pub same_pick: f64,
    /// Largest absolute difference of an action entry where both chose the
    /// same candidate (where they did not, the actions are different candidates).
    pub max_action_diff: f64,
}

/// Compares `a` and `b` on every context with `n` candidates (critic selection).
pub fn compare(
    names: (&str, &str),
    a: &mut dyn Decider,
    b: &mut dyn Decider,
    ctx: &Contexts,
    n: usize,
) -> Result<PairReport> {
    let (mut same, mut max_diff) = (0usize, 0f64);
    for (k, (o, g)) in ctx.obs.iter().zip(&ctx.goals).enumerate() {
        let x = a.decide(o, g, n, Selection::Critic, k as u64)?;
        let y = b.decide(o, g, n, Selection::Critic, k as u64)?;
        if x.chosen == y.chosen {
            same += 1;
            for (u, v) in x.action.iter().zip(&y.action) {
                max_diff = max_diff.max((u - v).abs() as f64);
            }
        }
    }
    Ok(PairReport {
        a: names.0.into(),
        b: names.1.into(),
        contexts: ctx.obs.len(),
        same_pick: same as f64 / ctx.obs.len().max(1) as f64,
        max_action_diff: max_diff,
    })
}
