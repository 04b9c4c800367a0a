//! The fixed-N reranked decision: draw N noises from the shared generator,
//! integrate all N candidates through the frozen proposer as one batch
//! (K Euler steps), score them with one batched ensemble call, return the
//! argmax of the members' values combined ([`MemberCombine`]: min by
//! default). N = 1 is plain behavior cloning; the random
//! selection control picks uniformly among the same candidates.
//!
//! Every buffer is a fixed-size field sized by the const `N` and the
//! capacities in [`dpx_shared::manifest`]; a decision allocates nothing.

use crate::decision::backend::{Backend, BackendError};
use dpx_shared::manifest::{Manifest, ManifestError, MAX_ACTION, MAX_DIM, MAX_ENSEMBLE};
use dpx_shared::{standardize, CandidateNoise, Selection};

/// Widest proposer row: `[obs, goal, x_t, t]`.
const ROW: usize = 2 * MAX_DIM + MAX_ACTION + 1;

/// Why a decision was refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DecideError {
    /// Observation or goal length differs from the bundle's dims.
    BadLength,
    /// Observation or goal holds NaN or Inf.
    NonFinite,
    /// N is zero or above the reranker's capacity.
    BadN,
    /// The networks gave NaN or Inf: the chosen action, or every
    /// candidate's value (a broken bundle; nothing is executed).
    NonFiniteOutput,
    /// The backend failed.
    Backend(BackendError),
}

impl From<BackendError> for DecideError {
    fn from(e: BackendError) -> Self {
        Self::Backend(e)
    }
}

impl core::fmt::Display for DecideError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            Self::BadLength => f.write_str("observation or goal has the wrong length"),
            Self::NonFinite => f.write_str("observation or goal is not finite"),
            Self::BadN => f.write_str("N is zero or above capacity"),
            Self::NonFiniteOutput => {
                f.write_str("the networks gave NaN or Inf for the action or every value")
            }
            Self::Backend(e) => write!(f, "backend: {e}"),
        }
    }
}

impl core::error::Error for DecideError {}

/// How a candidate's value is made of the critic members' values.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum MemberCombine {
    /// The worst member's (pessimism against any one member's overrating).
    #[default]
    Min,
    /// The members' mean: each member's own errors average out instead of
    /// every member's low spots being kept.
    Mean,
}

impl MemberCombine {
    /// Every combination, in the order of [`Self::name`].
    pub const ALL: [Self; 2] = [Self::Min, Self::Mean];

    /// The combination's name on command lines.
    pub const fn name(self) -> &'static str {
        match self {
            Self::Min => "min",
            Self::Mean => "mean",
        }
    }

    /// The combined value of one candidate's member values; NaN when any
    /// of them is (`f32::min` alone would pass over it).
    pub fn of(self, members: &[f32]) -> f32 {
        if members.iter().any(|q| q.is_nan()) {
            return f32::NAN;
        }
        match self {
            Self::Min => members.iter().copied().fold(f32::INFINITY, f32::min),
            Self::Mean => members.iter().sum::<f32>() / members.len() as f32,
        }
    }
}

/// The outcome of one decision.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Decision {
    /// The chosen action; first `action_len` entries valid.
    pub action: [f32; MAX_ACTION],
    /// Action dimension.
    pub action_len: usize,
    /// Index of the chosen candidate in `0..n`.
    pub chosen: usize,
    /// Number of candidates.
    pub n: usize,
    /// The members' combined critic output for the chosen candidate;
    /// NaN when the critic was not asked (N = 1 or random selection).
    pub score: f32,
}

impl Decision {
    /// The action as a slice.
    pub fn action(&self) -> &[f32] {
        &self.action[..self.action_len]
    }
}

/// Decides among up to `N` candidates with static buffers.
pub struct Reranker<const N: usize> {
    obs_dim: usize,
    goal_dim: usize,
    action_dim: usize,
    members: usize,
    combine: MemberCombine,
    flow_steps: usize,
    obs_mean: [f32; MAX_DIM],
    obs_std: [f32; MAX_DIM],
    goal_mean: [f32; MAX_DIM],
    goal_std: [f32; MAX_DIM],
    noise: CandidateNoise,
    candidates: [[f32; MAX_ACTION]; N],
    velocity: [[f32; MAX_ACTION]; N],
    rows: [[f32; ROW]; N],
    q: [[f32; MAX_ENSEMBLE]; N],
}

impl<const N: usize> Reranker<N> {
    /// A reranker for a manifest's dims, normalization, K and noise seed.
    pub fn new(m: &Manifest) -> Result<Self, ManifestError> {
        m.validate_shapes()?;
        let norm = &m.normalization;
        let copy = |v: &[f32]| {
            let mut a = [0.0; MAX_DIM];
            a[..v.len()].copy_from_slice(v);
            a
        };
        Ok(Self {
            obs_dim: m.obs_dim as usize,
            goal_dim: m.goal_dim as usize,
            action_dim: m.action_dim as usize,
            members: m.critic.ensemble as usize,
            combine: MemberCombine::Min,
            flow_steps: m.flow_steps as usize,
            obs_mean: copy(&norm.obs_mean),
            obs_std: copy(&norm.obs_std),
            goal_mean: copy(&norm.goal_mean),
            goal_std: copy(&norm.goal_std),
            noise: CandidateNoise::new(m.noise_seed),
            candidates: [[0.0; MAX_ACTION]; N],
            velocity: [[0.0; MAX_ACTION]; N],
            rows: [[0.0; ROW]; N],
            q: [[0.0; MAX_ENSEMBLE]; N],
        })
    }

    /// Combines the critic members' values with `combine` from now on.
    pub fn set_member_combine(&mut self, combine: MemberCombine) {
        self.combine = combine;
    }

    /// Largest N this reranker can take.
    pub const fn capacity(&self) -> usize {
        N
    }

    /// `[obs, goal]` standardized with the bundle's statistics, after the
    /// checks every request gets.
    fn standardize(&self, obs: &[f32], goal: &[f32]) -> Result<[f32; 2 * MAX_DIM], DecideError> {
        let (od, gd) = (self.obs_dim, self.goal_dim);
        if obs.len() != od || goal.len() != gd {
            return Err(DecideError::BadLength);
        }
        if !obs.iter().chain(goal).all(|x| x.is_finite()) {
            return Err(DecideError::NonFinite);
        }
        let mut ctx = [0.0f32; 2 * MAX_DIM];
        let (o, g) = ctx.split_at_mut(od);
        standardize(obs, &self.obs_mean, &self.obs_std, o);
        standardize(goal, &self.goal_mean, &self.goal_std, g);
        Ok(ctx)
    }

    /// The critic's value of one action, its members combined: what a
    /// decision maximizes, for scoring another backend's pick with this one's critic.
    pub fn value<B: Backend>(
        &mut self,
        backend: &mut B,
        obs: &[f32],
        goal: &[f32],
        action: &[f32],
    ) -> Result<f32, DecideError> {
        let (od, gd, ad) = (self.obs_dim, self.goal_dim, self.action_dim);
        if action.len() != ad {
            return Err(DecideError::BadLength);
        }
        if !action.iter().all(|x| x.is_finite()) {
            return Err(DecideError::NonFinite);
        }
        let ctx = self.standardize(obs, goal)?;
        let row = &mut self.rows[0][..od + gd + ad];
        row[..od + gd].copy_from_slice(&ctx[..od + gd]);
        row[od + gd..].copy_from_slice(action);
        let q = &mut self.q[0][..self.members];
        backend.critic(row, 1, q)?;
        Ok(best_candidate(q, self.members, self.combine).1)
    }

    /// One decision for observation `obs` and goal `goal` among `n` candidates
    /// drawn from noise stream `key`.
    pub fn decide<B: Backend>(
        &mut self,
        backend: &mut B,
        obs: &[f32],
        goal: &[f32],
        n: usize,
        select: Selection,
        key: u64,
    ) -> Result<Decision, DecideError> {
        let (od, gd, ad) = (self.obs_dim, self.goal_dim, self.action_dim);
        let ctx = self.standardize(obs, goal)?;
        if n == 0 || n > N {
            return Err(DecideError::BadN);
        }
        let ctx = &ctx[..od + gd];

        let cand = &mut self.candidates.as_flattened_mut()[..n * ad];
        self.noise.fill_normal(key, cand);
        let pw = od + gd + ad + 1;
        let rows = &mut self.rows.as_flattened_mut()[..n * pw];
        let vel = &mut self.velocity.as_flattened_mut()[..n * ad];
        let k_steps = self.flow_steps;
        let dt = 1.0 / k_steps as f32;
        for k in 0..k_steps {
            let t = k as f32 / k_steps as f32;
            for (row, a) in rows.chunks_exact_mut(pw).zip(cand.chunks_exact(ad)) {
                row[..od + gd].copy_from_slice(ctx);
                row[od + gd..od + gd + ad].copy_from_slice(a);
                row[pw - 1] = t;
            }
            backend.velocity(rows, n, vel)?;
            for (a, v) in cand.iter_mut().zip(vel.iter()) {
                *a += v * dt;
            }
        }
        for a in cand.iter_mut() {
            *a = a.clamp(-1.0, 1.0);
        }

        let (chosen, score) = if n == 1 {
            (0, f32::NAN)
        } else if select == Selection::Random {
            (self.noise.random_index(key, n), f32::NAN)
        } else {
            let cw = od + gd + ad;
            let rows = &mut self.rows.as_flattened_mut()[..n * cw];
            for (row, a) in rows.chunks_exact_mut(cw).zip(cand.chunks_exact(ad)) {
                row[..od + gd].copy_from_slice(ctx);
                row[od + gd..].copy_from_slice(a);
            }
            let m = self.members;
            let q = &mut self.q.as_flattened_mut()[..n * m];
            backend.critic(rows, n, q)?;
            let best = best_candidate(q, m, self.combine);
            if !best.1.is_finite() {
                return Err(DecideError::NonFiniteOutput);
            }
            best
        };
        let mut action = [0.0; MAX_ACTION];
        action[..ad].copy_from_slice(&cand[chosen * ad..(chosen + 1) * ad]);
        if !action[..ad].iter().all(|x| x.is_finite()) {
            return Err(DecideError::NonFiniteOutput);
        }
        Ok(Decision {
            action,
            action_len: ad,
            chosen,
            n,
            score,
        })
    }
}

/// Index and value of the candidate whose members' values, combined, are
/// best; the first wins ties, NaN never wins.
pub fn best_candidate(q: &[f32], members: usize, combine: MemberCombine) -> (usize, f32) {
    let mut best = (0, f32::NEG_INFINITY);
    for (i, row) in q.chunks_exact(members).enumerate() {
        let v = combine.of(row);
        if v > best.1 {
            best = (i, v);
        }
    }
    best
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn min_and_mean_pick_different_candidates() {
        // Two candidates, two members: the first is better on average, the
        // second has the better worst member.
        let q = [1.0, 0.2, 0.5, 0.5];
        assert_eq!(best_candidate(&q, 2, MemberCombine::Min), (1, 0.5));
        assert_eq!(best_candidate(&q, 2, MemberCombine::Mean), (0, 0.6));
        // A candidate with a NaN member never wins under either.
        let q = [f32::NAN, 2.0, 0.1, 0.3];
        assert_eq!(best_candidate(&q, 2, MemberCombine::Mean).0, 1);
        assert_eq!(best_candidate(&q, 2, MemberCombine::Min).0, 1);
    }
}
