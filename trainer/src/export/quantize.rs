//! int8 quantization of a bundle's networks: weights symmetric int8 per
//! output channel (the formulas of [`dpx_edge::kernel::quant`]); each layer's
//! input scale from the largest magnitude it takes on calibration contexts,
//! run through the real reranker (normalization, every Euler step, every
//! candidate), so the scales see the inputs a deployed decision produces.
//! Hidden layers' inputs are smoothed per channel first
//! ([`dpx_edge::kernel::quant::smooth_factor`]): LayerNorm outputs have
//! channels of very different ranges, and one per-tensor scale left the
//! narrow ones a few int8 steps.

use super::ExportError;
use dpx_edge::kernel::act::gelu_layer_norm;
use dpx_edge::kernel::f32::{linear, PackedParams, PackedParamsBuf};
use dpx_edge::kernel::quant::{act_scale, quantize_weight, smooth_factor, weight_scale};
#[cfg(test)]
use dpx_edge::kernel::quant::{NARROW_WEIGHT_MAX, WEIGHT_MAX};
use dpx_edge::{Backend, BackendError, Reranker};
use dpx_shared::manifest::{Calibration, Int8Spec, Manifest, MAX_LINEAR};
use dpx_shared::weights::{Int8Layer, Int8Weights, NativeWeights};
use dpx_shared::wire::MAX_N;
use dpx_shared::{NetSpec, Selection};

/// Observation/goal pairs to calibrate on.
#[derive(Debug, Clone, Default)]
pub struct Contexts {
    /// Observations.
    pub obs: Vec<Vec<f32>>,
    /// Goals.
    pub goals: Vec<Vec<f32>>,
}

/// Symmetric per-channel int8 of every layer of one network, at most
/// `weight_max` in magnitude, with the smoothing factors of every
/// hidden-input layer from its calibrated largest magnitude per input
/// channel (`max[k][c]`); returns the layers and the activation scale of
/// each layer's (smoothed) input.
pub fn quantize_net(
    spec: &NetSpec,
    params: &[f32],
    max: &[Vec<f32>],
    weight_max: f32,
) -> (Vec<Int8Layer>, Vec<f32>) {
    spec.layers()
        .zip(max)
        .enumerate()
        .map(|(k, (s, max))| {
            let max_all = max.iter().fold(0.0, |m: f32, v| m.max(*v));
            let smooth: Vec<f32> = if k == 0 {
                Vec::new()
            } else {
                max.iter().map(|&m| smooth_factor(m, max_all)).collect()
            };
            let f = |i: usize| smooth.get(i).copied().unwrap_or(1.0);
            let w = &params[s.weights()];
            let scale: Vec<f32> = (0..s.output)
                .map(|o| {
                    let max = (0..s.input)
                        .map(|i| (w[i * s.output + o] * f(i)).abs())
                        .fold(0.0, f32::max);
                    weight_scale(max, weight_max)
                })
                .collect();
            let weight = (0..w.len())
                .map(|k| quantize_weight(w[k] * f(k / s.output), scale[k % s.output], weight_max))
                .collect();
            let input_max = (0..s.input).map(|i| max[i] / f(i)).fold(0.0, f32::max);
            (
                Int8Layer {
                    weight,
                    scale,
                    smooth,
                },
                act_scale(input_max),
            )
        })
        .unzip()
}

/// `params` with every layer's weight replaced by what its int8 weights
/// stand for (`weight * scale[o] / smooth[i]`, see [`Int8Layer`]): the f32
/// network that int8 weights alone make, before any activation is quantized.
pub fn dequantize_net(spec: &NetSpec, params: &[f32], layers: &[Int8Layer]) -> Vec<f32> {
    let mut out = params.to_vec();
    for (s, q) in spec.layers().zip(layers) {
        let f = |i: usize| q.smooth.get(i).copied().unwrap_or(1.0);
        let w = &mut out[s.weights()];
        for (k, (w, &q8)) in w.iter_mut().zip(&q.weight).enumerate() {
            *w = q8 as f32 * q.scale[k % s.output] / f(k / s.output);
        }
    }
    out
}

/// Runs the f32 networks (packed for the kernel's [`linear`]) while
/// recording the largest magnitude of every input channel of every layer.
struct Recorder<'a> {
    manifest: &'a Manifest,
    proposer: PackedParamsBuf,
    critics: Vec<PackedParamsBuf>,
    proposer_max: Vec<Vec<f32>>,
    critic_max: Vec<Vec<Vec<f32>>>,
}

fn run_recording(
    spec: &NetSpec,
    params: PackedParams,
    input: &[f32],
    n: usize,
    out: &mut [f32],
    max: &mut [Vec<f32>],
) {
    let params = params.as_slice();
    let mut x = input[..n * spec.input as usize].to_vec();
    for (k, l) in spec.layers().enumerate() {
        for row in x.chunks_exact(l.input) {
            for (m, v) in max[k].iter_mut().zip(row) {
                *m = m.max(v.abs());
            }
        }
        let mut y = vec![0f32; n * l.output];
        linear(&l, params, &x, n, &mut y);
        if l.hidden {
            gelu_layer_norm(
                &mut y,
                l.output,
                &params[l.gamma()],
                &params[l.beta()],
                spec.layer_norm_eps,
            );
        }
        x = y;
    }
    out[..x.len()].copy_from_slice(&x);
}

impl Backend for Recorder<'_> {
    fn velocity(&mut self, inputs: &[f32], n: usize, out: &mut [f32]) -> Result<(), BackendError> {
        run_recording(
            &self.manifest.proposer,
            self.proposer.view(),
            inputs,
            n,
            out,
            &mut self.proposer_max,
        );
        Ok(())
    }

    fn critic(&mut self, inputs: &[f32], n: usize, out: &mut [f32]) -> Result<(), BackendError> {
        let m = self.critics.len();
        let mut q = vec![0f32; n];
        for (j, params) in self.critics.iter().enumerate() {
            run_recording(
                &self.manifest.critic.net,
                params.view(),
                inputs,
                n,
                &mut q,
                &mut self.critic_max[j],
            );
            for r in 0..n {
                out[r * m + j] = q[r];
            }
        }
        Ok(())
    }
}

/// Quantizes a bundle's networks, weights at most `weight_max` in
/// magnitude ([`dpx_edge::kernel::quant::WEIGHT_MAX`] or
/// [`dpx_edge::kernel::quant::NARROW_WEIGHT_MAX`]), and calibrates the
/// activation scales on `contexts`, each decided among `candidates` (at
/// least 2) with noise from `seed`.
pub fn quantize(
    manifest: &Manifest,
    weights: &NativeWeights,
    contexts: &Contexts,
    candidates: usize,
    weight_max: f32,
    source: &str,
    seed: u64,
) -> Result<(Int8Spec, Int8Weights), ExportError> {
    let invalid = |reason: String| ExportError::Invalid { reason };
    if contexts.obs.is_empty() || contexts.obs.len() != contexts.goals.len() {
        return Err(invalid(
            "calibration needs at least one (observation, goal) context".into(),
        ));
    }
    let mut reranker =
        Box::new(Reranker::<MAX_N>::new(manifest).map_err(|e| invalid(format!("{e}")))?);
    let channels =
        |s: &NetSpec| -> Vec<Vec<f32>> { s.layers().map(|l| vec![0.0; l.input]).collect() };
    let pack = |spec: &NetSpec, params: &[f32]| {
        PackedParamsBuf::new(spec, params)
            .map_err(|e| invalid(format!("weights do not fit the manifest: {e:?}")))
    };
    let mut rec = Recorder {
        manifest,
        proposer: pack(&manifest.proposer, &weights.proposer)?,
        critics: weights
            .critics
            .iter()
            .map(|c| pack(&manifest.critic.net, c))
            .collect::<Result<_, _>>()?,
        proposer_max: channels(&manifest.proposer),
        critic_max: vec![channels(&manifest.critic.net); weights.critics.len()],
    };
    // At least two candidates, or the critic is never asked and never calibrated.
    let candidates = candidates.clamp(2, MAX_N);
    for (k, (o, g)) in contexts.obs.iter().zip(&contexts.goals).enumerate() {
        let key = seed.wrapping_mul(0x9e37_79b9_7f4a_7c15) ^ k as u64;
        reranker
            .decide(&mut rec, o, g, candidates, Selection::Critic, key)
            .map_err(|e| invalid(format!("calibration context {k}: {e}")))?;
    }
    let scales = |s: Vec<f32>| -> Result<heapless::Vec<f32, MAX_LINEAR>, ExportError> {
        heapless::Vec::from_slice(&s).map_err(|_| invalid("more layers than MAX_LINEAR".into()))
    };
    let (proposer, proposer_scales) = quantize_net(
        &manifest.proposer,
        &weights.proposer,
        &rec.proposer_max,
        weight_max,
    );
    let mut critics = Vec::new();
    let mut critic_scales = heapless::Vec::new();
    for (p, max) in weights.critics.iter().zip(&rec.critic_max) {
        let (layers, s) = quantize_net(&manifest.critic.net, p, max, weight_max);
        critics.push(layers);
        critic_scales
            .push(scales(s)?)
            .map_err(|_| invalid("more critic members than MAX_ENSEMBLE".into()))?;
    }
    let spec = Int8Spec {
        proposer_scales: scales(proposer_scales)?,
        critic_scales,
        calibration: Calibration {
            source: heapless::String::try_from(source)
                .map_err(|_| invalid(format!("source name '{source}' is too long")))?,
            contexts: contexts.obs.len() as u32,
            candidates: candidates as u32,
            seed,
        },
    };
    let int8 = Int8Weights { proposer, critics };
    Ok((spec, int8))
}

#[cfg(test)]
mod tests {
    use super::*;
    use dpx_shared::CandidateNoise;

    #[test]
    fn dequantized_weights_are_within_half_a_step_of_the_float_ones() {
        let spec = NetSpec::new(6, &[32, 16], 1).unwrap();
        let mut params = std::vec![0f32; spec.param_count()];
        CandidateNoise::new(3).fill_normal(0, &mut params);
        // Channels of unequal ranges, so that the hidden layers are smoothed.
        let max: Vec<Vec<f32>> = spec
            .layers()
            .map(|l| (0..l.input).map(|i| 0.1 + i as f32).collect())
            .collect();
        for weight_max in [WEIGHT_MAX, NARROW_WEIGHT_MAX] {
            let (layers, _) = quantize_net(&spec, &params, &max, weight_max);
            check_within_half_a_step(&spec, &params, &layers, weight_max);
        }
    }

    fn check_within_half_a_step(
        spec: &NetSpec,
        params: &[f32],
        layers: &[Int8Layer],
        weight_max: f32,
    ) {
        let back = dequantize_net(spec, params, layers);
        for (l, q) in spec.layers().zip(layers) {
            assert_eq!(q.smooth.is_empty(), l.offset == 0);
            // Each column reaches the grid's end and goes no further.
            for o in 0..l.output {
                let top = (0..l.input)
                    .map(|i| q.weight[i * l.output + o].unsigned_abs())
                    .max();
                assert_eq!(top, Some(weight_max as u8), "column {o}");
            }
            for k in 0..l.input * l.output {
                let f = q.smooth.get(k / l.output).copied().unwrap_or(1.0);
                let step = q.scale[k % l.output] / f;
                let err = (back[l.offset + k] - params[l.offset + k]).abs();
                assert!(
                    err <= 0.5 * step * (1.0 + 1e-5),
                    "weight {k}: {err} > {step} / 2"
                );
            }
            // Biases and LayerNorm parameters are the float ones.
            let rest = l.bias().start..l.beta().end;
            assert_eq!(back[rest.clone()], params[rest]);
        }
    }
}
