//! Every training loss, with its gradient with respect to the network
//! outputs, written out by hand: the backends only backpropagate that
//! gradient through their networks. Each function writes dL/d(output) into
//! `d` (same layout as the outputs) and returns the loss. The gradient tests
//! in this module compare them with candle's autograd on the same formulas.

use super::batch::Split;
use dpx_mlp::sigmoid;
use serde::{Deserialize, Serialize};

/// Flow matching: `mean((v - target)^2)` over every row and action entry.
pub fn flow_matching(v: &[f32], target: &[f32], d: &mut [f32]) -> f32 {
    let scale = 1.0 / v.len() as f32;
    let mut loss = 0.0;
    for ((d, &v), &t) in d.iter_mut().zip(v).zip(target) {
        let e = v - t;
        loss += e * e;
        *d = 2.0 * e * scale;
    }
    loss * scale
}

/// Advantage-weighted flow matching (FM-IQL's actor loss):
/// `mean(w[r] * (v - target)^2)` over every row `r` and action entry, `w`
/// one weight per row. With every weight 1 it is [`flow_matching`].
pub fn weighted_flow_matching(v: &[f32], target: &[f32], w: &[f32], d: &mut [f32]) -> f32 {
    let per_row = v.len() / w.len().max(1);
    let scale = 1.0 / v.len() as f32;
    let mut loss = 0.0;
    for (k, ((d, &v), &t)) in d.iter_mut().zip(v).zip(target).enumerate() {
        let (e, w) = (v - t, w[k / per_row]);
        loss += w * e * e;
        *d = 2.0 * w * e * scale;
    }
    loss * scale
}

/// FM-IQL's weight of a row of advantage `a`: `exp(alpha * a)`, capped at
/// [`MAX_ADVANTAGE_WEIGHT`] so that one overrated action cannot take the
/// whole batch (IQL's cap).
pub fn advantage_weight(alpha: f32, a: f32) -> f32 {
    let w = (alpha * a).exp();
    // NaN (a diverged critic) weighs nothing rather than everything.
    if w.is_nan() {
        0.0
    } else {
        w.min(MAX_ADVANTAGE_WEIGHT)
    }
}

/// The cap of [`advantage_weight`].
pub const MAX_ADVANTAGE_WEIGHT: f32 = 100.0;

/// The transitive target for one row: the product of the halves, each the
/// exact `gamma^steps` when it is at most one step and the target network's
/// value otherwise, clamped to `[1e-6, 1]`.
pub fn transitive_target(split: Split, q_first: f32, q_second: f32, gamma: f32) -> f32 {
    let half = |steps: u32, q: f32| {
        if steps <= 1 {
            gamma.powi(steps as i32)
        } else {
            q
        }
    };
    (half(split.first, q_first) * half(split.second, q_second)).clamp(1e-6, 1.0)
}

/// What the transitive critic's fit of `sigmoid(logit)` to its target
/// measures.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum TransitiveLoss {
    /// TRL's binary cross-entropy against `gamma^d`. Its pull on a far
    /// pair's value shrinks with `gamma^d` itself (the sigmoid's slope), so
    /// distances of hundreds of steps are barely told apart.
    #[default]
    Bce,
    /// `(log sigmoid(logit) - log target)^2`, that is `(log gamma)^2 (d -
    /// d_target)^2`: every step of distance weighs the same, near or far.
    LogDistance,
}

/// The transitive critic's settings.
#[derive(Debug, Clone, Copy)]
pub struct TransitiveWeights {
    /// Discount.
    pub gamma: f32,
    /// Weight of rows whose target lies above the value (`1 - expectile`
    /// below).
    pub expectile: f32,
    /// Exponent of the distance weight `(1 / (1 + d))^lambda`.
    pub distance_lambda: f32,
    /// What the fit measures.
    pub loss: TransitiveLoss,
}

/// Transitive critic: for each member `e` and row `r`, the [`TransitiveLoss`]
/// of `logits[e][r]` against [`transitive_target`] from that member's target
/// values of the two halves (`halves_q[e][2r]`, `halves_q[e][2r + 1]`,
/// already through the sigmoid), weighted by the expectile (zero below the
/// value for a [`Split::STITCHED`] row) and by `(1 / (1 + d))^lambda` with
/// `d = log(target) / log(gamma)`; the mean over rows, summed over members.
/// Returns the loss and the members' mean value.
pub fn transitive(
    logits: &[f32],
    halves_q: &[f32],
    splits: &[Split],
    w: TransitiveWeights,
    d: &mut [f32],
) -> (f32, f32) {
    let rows = splits.len();
    let (scale, log_gamma) = (1.0 / rows as f32, w.gamma.ln());
    let (mut loss, mut q_sum) = (0.0, 0.0);
    for (e, (logits, d)) in logits
        .chunks_exact(rows)
        .zip(d.chunks_exact_mut(rows))
        .enumerate()
    {
        let hq = &halves_q[e * 2 * rows..(e + 1) * 2 * rows];
        for (r, ((&x, d), &split)) in logits.iter().zip(d.iter_mut()).zip(splits).enumerate() {
            let y = transitive_target(split, hq[2 * r], hq[2 * r + 1], w.gamma);
            let q = sigmoid(x);
            let dist = y.ln() / log_gamma;
            // A stitched midpoint only bounds the distance from above: a
            // poor one (most of them) says nothing against the value.
            let up = if y > q {
                w.expectile
            } else if split.is_stitched() {
                0.0
            } else {
                1.0 - w.expectile
            };
            let weight = up * (1.0 / (1.0 + dist)).powf(w.distance_lambda);
            let (l, dl) = match w.loss {
                // Stable form: max(x, 0) - x y + log(1 + exp(-|x|)).
                TransitiveLoss::Bce => (x.max(0.0) - x * y + (-x.abs()).exp().ln_1p(), q - y),
                TransitiveLoss::LogDistance => {
                    // log sigmoid(x) = -softplus(-x), stable for any x.
                    let e = -((-x).max(0.0) + (-x.abs()).exp().ln_1p()) - y.ln();
                    (e * e, 2.0 * e * (1.0 - q))
                }
            };
            loss += weight * l * scale;
            *d = weight * dl * scale;
            q_sum += q;
        }
    }
    (loss, q_sum / logits.len() as f32)
}

/// IQL's value loss: `mean(|tau - 1(diff < 0)| diff^2)`, `diff = qmin - v`.
pub fn expectile(v: &[f32], qmin: &[f32], tau: f32, d: &mut [f32]) -> f32 {
    let scale = 1.0 / v.len() as f32;
    let mut loss = 0.0;
    for ((d, &v), &q) in d.iter_mut().zip(v).zip(qmin) {
        let diff = q - v;
        let weight = if diff < 0.0 { 1.0 - tau } else { tau };
        loss += weight * diff * diff * scale;
        *d = -2.0 * weight * diff * scale;
    }
    loss
}

/// Q-learning targets: `y[r] = reward[r] + discount[r] * max_k min_e
/// q_next[e][r][k]`, the backup through the best of row `r`'s K' proposer
/// candidates under the worst target member. `q_next` is `[E][rows][K']`.
pub fn q_learning_targets(
    q_next: &[f32],
    per_row: usize,
    reward: &[f32],
    discount: &[f32],
    y: &mut Vec<f32>,
) {
    let rows = reward.len();
    let members = q_next.len() / (rows * per_row);
    y.clear();
    y.extend((0..rows).map(|r| {
        let best = (0..per_row)
            .map(|k| {
                (0..members)
                    .map(|e| q_next[(e * rows + r) * per_row + k])
                    .fold(f32::INFINITY, f32::min)
            })
            .fold(f32::NEG_INFINITY, f32::max);
        reward[r] + discount[r] * best
    }));
}

/// IQL's and Q-learning's Q loss: `mean((q_e - y)^2)` per member `e` (`q` is `[E][rows]`),
/// summed over members.
pub fn regression(q: &[f32], y: &[f32], d: &mut [f32]) -> f32 {
    let scale = 1.0 / y.len() as f32;
    let mut loss = 0.0;
    for (q, d) in q.chunks_exact(y.len()).zip(d.chunks_exact_mut(y.len())) {
        for ((d, &q), &y) in d.iter_mut().zip(q).zip(y) {
            let e = q - y;
            loss += e * e * scale;
            *d = 2.0 * e * scale;
        }
    }
    loss
}

/// TRL-RPG's critic term, `-mean_r(min_e q[e][r]) / mean_r |min_e q[e][r]|`
/// with the denominator held constant (DDPG+BC's normalization: the term's
/// scale does not depend on the critic's): `q` is `[E][rows]`, `d` gets
/// dL/dq, nonzero only at each row's minimum member. Returns the loss.
pub fn rpg_critic_term(q: &[f32], rows: usize, d: &mut [f32]) -> f32 {
    let members = q.len() / rows;
    // Row r's minimum member and its value.
    let min = |r: usize| {
        (0..members)
            .map(|e| (e, q[e * rows + r]))
            .min_by(|a, b| a.1.total_cmp(&b.1))
            .unwrap_or((0, 0.0))
    };
    let magnitude = (0..rows).map(|r| min(r).1.abs()).sum::<f32>() / rows as f32;
    let scale = 1.0 / (rows as f32 * magnitude.max(1e-6));
    d.fill(0.0);
    let mut loss = 0.0;
    for r in 0..rows {
        let (e, v) = min(r);
        d[e * rows + r] = -scale;
        loss -= v * scale;
    }
    loss
}

/// TRL-RPG's behavior-cloning term, `lambda * mean_r 0.5 ||a_r - data_r||^2`
/// (the negative log-likelihood of the dataset action under a unit
/// Gaussian at the actor's action, as TRL's actor has it): adds dL/da to
/// `d` (`[rows][act]` like `a`). Returns the loss.
pub fn rpg_bc_term(a: &[f32], data: &[f32], lambda: f32, rows: usize, d: &mut [f32]) -> f32 {
    let scale = lambda / rows as f32;
    let mut loss = 0.0;
    for ((d, &a), &x) in d.iter_mut().zip(a).zip(data) {
        loss += 0.5 * scale * (a - x) * (a - x);
        *d += scale * (a - x);
    }
    loss
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The critic term's gradient reaches each row's minimum member only, is
    /// the derivative with the normalization held, and its loss is -1 when
    /// every minimum is positive.
    #[test]
    fn rpg_critic_term_pushes_the_minimum_member_up() {
        // Two members, three rows: [E][rows].
        let q = [1.0f32, 4.0, -2.0, 3.0, 2.0, -1.0];
        let mut d = [0f32; 6];
        let l = rpg_critic_term(&q, 3, &mut d);
        let magnitude = (1.0 + 2.0 + 2.0) / 3.0;
        assert!(
            (l - (-(1.0 + 2.0 - 2.0) / 3.0 / magnitude)).abs() < 1e-6,
            "{l}"
        );
        let g = -1.0 / (3.0 * magnitude);
        assert_eq!(d, [g, 0.0, g, 0.0, g, 0.0]);
        let mut d = [0f32; 4];
        assert!((rpg_critic_term(&[2.0, 3.0, 5.0, 7.0], 2, &mut d) + 1.0).abs() < 1e-6);
    }

    #[test]
    fn rpg_bc_term_is_lambda_times_half_the_squared_distance() {
        let (a, x) = ([0.5f32, -1.0, 2.0, 0.0], [0.0f32, 0.0, 1.0, 1.0]);
        let mut d = [1f32; 4];
        let l = rpg_bc_term(&a, &x, 2.0, 2, &mut d);
        assert!(
            (l - 2.0 * 0.5 * (0.25 + 1.0 + 1.0 + 1.0) / 2.0).abs() < 1e-6,
            "{l}"
        );
        for k in 0..4 {
            let h = 1e-3f32;
            let mut ap = a;
            ap[k] += h;
            let fd = (rpg_bc_term(&ap, &x, 2.0, 2, &mut [0f32; 4]) - l) / h;
            assert!(
                (1.0 + fd - d[k]).abs() < 1e-2,
                "{k}: {fd} vs {}",
                d[k] - 1.0
            );
        }
    }

    /// Unit weights give plain flow matching; a row's weight scales its
    /// share of the loss and its gradient, and the gradient is the loss's
    /// derivative (checked by finite differences).
    #[test]
    fn weighted_flow_matching_weighs_each_row() {
        let (v, t) = ([0.5f32, -1.0, 2.0, 0.25], [0.0f32, 1.0, 1.5, -0.5]);
        let (mut d, mut d_plain) = ([0f32; 4], [0f32; 4]);
        let plain = flow_matching(&v, &t, &mut d_plain);
        assert_eq!(weighted_flow_matching(&v, &t, &[1.0, 1.0], &mut d), plain);
        assert_eq!(d, d_plain);

        let w = [3.0f32, 0.5];
        let l = weighted_flow_matching(&v, &t, &w, &mut d);
        let row = |r: usize| {
            (0..2)
                .map(|j| (v[2 * r + j] - t[2 * r + j]).powi(2))
                .sum::<f32>()
        };
        assert!(
            (l - (3.0 * row(0) + 0.5 * row(1)) / 4.0).abs() < 1e-6,
            "{l}"
        );
        for k in 0..4 {
            let h = 1e-3f32;
            let mut vp = v;
            vp[k] += h;
            let lp = weighted_flow_matching(&vp, &t, &w, &mut [0f32; 4]);
            assert!(
                ((lp - l) / h - d[k]).abs() < 1e-2,
                "entry {k}: {} against {}",
                (lp - l) / h,
                d[k]
            );
        }
    }

    #[test]
    fn advantage_weights_grow_with_the_advantage_up_to_the_cap() {
        assert_eq!(advantage_weight(2.5, 0.0), 1.0);
        assert!(advantage_weight(2.5, 0.5) > advantage_weight(2.5, 0.1));
        assert!(advantage_weight(2.5, -1.0) < 1.0 && advantage_weight(2.5, -1.0) > 0.0);
        assert_eq!(advantage_weight(2.5, 10.0), MAX_ADVANTAGE_WEIGHT);
        assert_eq!(advantage_weight(2.5, f32::INFINITY), MAX_ADVANTAGE_WEIGHT);
        assert_eq!(advantage_weight(2.5, f32::NAN), 0.0);
        // alpha = 0 is behavior cloning: every row weighs 1.
        assert_eq!(advantage_weight(0.0, 7.0), 1.0);
    }

    #[test]
    fn one_step_halves_are_exact_and_longer_ones_come_from_the_target() {
        let g = 0.99f32;
        let t = |first, second, q1, q2| transitive_target(Split { first, second }, q1, q2, g);
        // Goal = start: both halves empty.
        assert_eq!(t(0, 0, 0.3, 0.3), 1.0);
        // One step, no midpoint: gamma exactly, whatever the target says.
        assert_eq!(t(0, 1, 0.3, 0.3), g);
        // Two steps through the midpoint between them: gamma^2 exactly.
        assert_eq!(t(1, 1, 0.3, 0.3), g * g);
        // Longer halves read the target network.
        assert_eq!(t(1, 5, 0.3, 0.4), g * 0.4);
        assert_eq!(t(4, 1, 0.3, 0.4), 0.3 * g);
        assert_eq!(t(4, 5, 0.3, 0.4), 0.3 * 0.4);
        assert_eq!(t(4, 5, 0.0, 0.4), 1e-6);
        // A goal off the trajectory: one exact step, then the target's value.
        assert_eq!(t(1, Split::UNKNOWN, 0.3, 0.4), g * 0.4);
    }

    /// A stitched row pulls the value up toward a higher target and never
    /// down toward a lower one; a trajectory's row pulls both ways.
    #[test]
    fn a_stitched_midpoint_only_raises_the_value() {
        let w = TransitiveWeights {
            gamma: 0.99,
            expectile: 0.7,
            distance_lambda: 0.7,
            loss: TransitiveLoss::LogDistance,
        };
        let long = Split {
            first: 10,
            second: 10,
        };
        // Value sigmoid(0) = 0.5; the halves' product 0.81 above it, 0.09 below.
        let grad = |split, half| {
            let mut d = [0.0];
            transitive(&[0.0], &[half, half], &[split], w, &mut d);
            d[0]
        };
        assert!(grad(Split::STITCHED, 0.9) < 0.0, "raise toward 0.81");
        assert_eq!(grad(Split::STITCHED, 0.3), 0.0);
        assert!(grad(long, 0.9) < 0.0);
        assert!(grad(long, 0.3) > 0.0, "a trajectory's row lowers the value");
    }

    /// Two members, three rows, two candidates each: the backup takes each
    /// candidate's worse member, then the better candidate; a reached goal
    /// (discount 0) keeps only its reward.
    #[test]
    fn q_learning_backs_up_the_best_candidate_under_the_worst_member() {
        #[rustfmt::skip]
        let q_next = [
            // member 0: rows 0, 1, 2 x candidates 0, 1
            -5.0, -2.0,   -1.0, -9.0,   -3.0, -3.0,
            // member 1
            -4.0, -6.0,   -2.0, -1.0,   -7.0, -8.0,
        ];
        let reward = [-1.0, -1.0, 0.0];
        let discount = [0.5, 0.5, 0.0];
        let mut y = Vec::new();
        q_learning_targets(&q_next, 2, &reward, &discount, &mut y);
        // Row 0: min per candidate (-5, -6) -> max -5. Row 1: (-2, -9) -> -2.
        assert_eq!(y, vec![-1.0 + 0.5 * -5.0, -1.0 + 0.5 * -2.0, 0.0]);
    }

    use crate::nets::{glorot, Mlp as CandleMlp};
    use candle_core::{Device, Tensor};
    use dpx_shared::NetSpec;
    use rand::{RngExt, SeedableRng};

    /// A batch of `rows` inputs, `members` initial networks, and random values.
    struct Case {
        spec: NetSpec,
        members: Vec<Vec<f32>>,
        x: Vec<f32>,
        rows: usize,
        rng: rand::rngs::StdRng,
    }

    impl Case {
        fn new(input: usize, output: usize, members: usize, seed: u64) -> Self {
            let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
            let spec = NetSpec::new(input, &[48, 40, 32], output).unwrap();
            let members = (0..members).map(|_| glorot(&spec, &mut rng)).collect();
            let rows = 77;
            let x = (0..rows * input)
                .map(|_| rng.random_range(-2.0f32..2.0))
                .collect();
            Self {
                spec,
                members,
                x,
                rows,
                rng,
            }
        }

        fn uniform(&mut self, n: usize, lo: f32, hi: f32) -> Vec<f32> {
            (0..n).map(|_| self.rng.random_range(lo..hi)).collect()
        }

        /// dpx-mlp in f32: outputs through `loss` (which writes dL/d(output)),
        /// then backward; the loss and every member's flat gradient.
        fn fused(&self, loss: impl Fn(&[f32], &mut [f32]) -> f32) -> (f32, Vec<Vec<f32>>) {
            let refs: Vec<&[f32]> = self.members.iter().map(|m| &m[..]).collect();
            let mut net = dpx_mlp::Mlp::new(
                self.spec.clone(),
                &refs,
                dpx_mlp::Precision::F32,
                dpx_mlp::Kernels::detect(),
            )
            .unwrap();
            let out = net.forward_train(&self.x, self.rows).unwrap().to_vec();
            let mut d = vec![0.0; out.len()];
            let l = loss(&out, &mut d);
            net.backward(&d).unwrap();
            (
                l,
                (0..self.members.len())
                    .map(|e| net.grads(e).to_vec())
                    .collect(),
            )
        }

        /// candle's autograd of the loss written in candle ops on the
        /// members' `[rows, output]` outputs.
        fn candle(
            &self,
            loss: impl Fn(&[Tensor]) -> candle_core::Result<Tensor>,
        ) -> (f32, Vec<Vec<f32>>) {
            let dev = Device::Cpu;
            let nets: Vec<CandleMlp> = self
                .members
                .iter()
                .map(|p| CandleMlp::from_flat(self.spec.clone(), p, &dev).unwrap())
                .collect();
            let x =
                Tensor::from_slice(&self.x, (self.rows, self.spec.input as usize), &dev).unwrap();
            let outs: Vec<Tensor> = nets.iter().map(|n| n.forward(&x).unwrap()).collect();
            let l = loss(&outs).unwrap();
            let grads = l.backward().unwrap();
            let flat = nets
                .iter()
                .map(|n| {
                    n.vars()
                        .iter()
                        .flat_map(|v| {
                            grads
                                .get(v)
                                .unwrap()
                                .flatten_all()
                                .unwrap()
                                .to_vec1::<f32>()
                                .unwrap()
                        })
                        .collect()
                })
                .collect();
            (l.to_scalar::<f32>().unwrap(), flat)
        }
    }

    /// Each parameter tensor's gradient within 1e-4 of candle's, relative
    /// to its norm, and the same loss.
    fn assert_same(
        what: &str,
        spec: &NetSpec,
        fused: (f32, Vec<Vec<f32>>),
        candle: (f32, Vec<Vec<f32>>),
    ) {
        assert!(
            (fused.0 - candle.0).abs() <= 1e-5 * (1.0 + candle.0.abs()),
            "{what}: loss {} vs {}",
            fused.0,
            candle.0
        );
        for (e, (f, c)) in fused.1.iter().zip(&candle.1).enumerate() {
            for l in spec.layers() {
                let parts = [
                    ("weight", l.input * l.output),
                    ("bias", l.output),
                    ("gamma", if l.hidden { l.output } else { 0 }),
                    ("beta", if l.hidden { l.output } else { 0 }),
                ];
                let mut at = l.offset;
                for (name, n) in parts {
                    let (f, c) = (&f[at..at + n], &c[at..at + n]);
                    let err: f64 = f
                        .iter()
                        .zip(c)
                        .map(|(a, b)| ((a - b) as f64).powi(2))
                        .sum::<f64>()
                        .sqrt();
                    let norm: f64 = c.iter().map(|b| (*b as f64).powi(2)).sum::<f64>().sqrt();
                    assert!(err <= 1e-4 * norm.max(1e-6), "{what}: member {e}, layer at {}, {name}: |fused - candle| = {err:e}, |candle| = {norm:e}", l.offset);
                    at += n;
                }
            }
        }
    }

    #[test]
    fn flow_matching_gradients_match_candle() {
        let mut case = Case::new(7, 2, 1, 10);
        let target = case.uniform(case.rows * 2, -2.0, 2.0);
        let fused = case.fused(|v, d| flow_matching(v, &target, d));
        let t = Tensor::from_slice(&target, (case.rows, 2), &Device::Cpu).unwrap();
        let candle = case.candle(|o| (&o[0] - &t)?.sqr()?.mean_all());
        assert_same("flow matching", &case.spec, fused, candle);
    }

    #[test]
    fn transitive_gradients_match_candle() {
        for loss in [TransitiveLoss::Bce, TransitiveLoss::LogDistance] {
            let mut case = Case::new(6, 1, 2, 11);
            let rows = case.rows;
            let halves_q = case.uniform(2 * 2 * rows, 0.05, 0.99);
            let splits: Vec<Split> = (0..rows)
                .map(|r| match r % 5 {
                    4 => Split::STITCHED,
                    _ => Split {
                        first: (r % 4) as u32,
                        second: (r % 7) as u32,
                    },
                })
                .collect();
            let w = TransitiveWeights {
                gamma: 0.99,
                expectile: 0.7,
                distance_lambda: 0.7,
                loss,
            };
            let fused = case.fused(|logits, d| transitive(logits, &halves_q, &splits, w, d).0);
            let dev = Device::Cpu;
            let candle = case.candle(|outs| {
                let mut total = Tensor::zeros((), candle_core::DType::F32, &dev)?;
                for (e, out) in outs.iter().enumerate() {
                    let logit = out.flatten_all()?;
                    let q = logit.to_vec1::<f32>()?;
                    // Target and weight are constants of the loss (no gradient).
                    let (mut target, mut weight) = (Vec::new(), Vec::new());
                    for (r, &split) in splits.iter().enumerate() {
                        let hq = &halves_q[e * 2 * rows..];
                        let y = transitive_target(split, hq[2 * r], hq[2 * r + 1], w.gamma);
                        let dist = y.ln() / w.gamma.ln();
                        let up = if y > 1.0 / (1.0 + (-q[r]).exp()) {
                            w.expectile
                        } else if split == Split::STITCHED {
                            0.0
                        } else {
                            1.0 - w.expectile
                        };
                        weight.push(up * (1.0 / (1.0 + dist)).powf(w.distance_lambda));
                        target.push(y);
                    }
                    let y = Tensor::from_vec(target, rows, &dev)?;
                    let weight = Tensor::from_vec(weight, rows, &dev)?;
                    let soft = (logit.abs()?.neg()?.exp()? + 1.0)?.log()?;
                    let per_row = match loss {
                        TransitiveLoss::Bce => ((logit.relu()? - (&logit * &y)?)? + soft)?,
                        TransitiveLoss::LogDistance => {
                            let log_q = (logit.neg()?.relu()? + soft)?.neg()?;
                            (log_q - y.log()?)?.sqr()?
                        }
                    };
                    total = (total + (per_row * weight)?.mean_all()?)?;
                }
                Ok(total)
            });
            assert_same(&format!("transitive {loss:?}"), &case.spec, fused, candle);
        }
    }

    #[test]
    fn iql_value_gradients_match_candle() {
        let mut case = Case::new(4, 1, 1, 12);
        let qmin = case.uniform(case.rows, -3.0, 3.0);
        let fused = case.fused(|v, d| expectile(v, &qmin, 0.9, d));
        let q = Tensor::from_slice(&qmin, case.rows, &Device::Cpu).unwrap();
        let candle = case.candle(|o| {
            let diff = (&q - o[0].flatten_all()?)?;
            let below = diff.lt(0.0)?.to_dtype(candle_core::DType::F32)?;
            let weight = ((below * (1.0 - 2.0 * 0.9))? + 0.9)?;
            (weight * diff.sqr()?)?.mean_all()
        });
        assert_same("IQL value", &case.spec, fused, candle);
    }

    #[test]
    fn iql_q_gradients_match_candle() {
        let mut case = Case::new(6, 1, 2, 13);
        let y = case.uniform(case.rows, -3.0, 0.0);
        let fused = case.fused(|q, d| regression(q, &y, d));
        let t = Tensor::from_slice(&y, case.rows, &Device::Cpu).unwrap();
        let candle = case.candle(|outs| {
            let mut loss = Tensor::zeros((), candle_core::DType::F32, &Device::Cpu)?;
            for o in outs {
                loss = (loss + (o.flatten_all()? - &t)?.sqr()?.mean_all()?)?;
            }
            Ok(loss)
        });
        assert_same("IQL Q", &case.spec, fused, candle);
    }
}
