//! Untrained bundles of any size, for timing and for tests that need a
//! bundle of given dimensions: `dpx export --synth paper` writes the
//! paper-size one that `dpx-edge bench --bundle` times.

use super::quantize::{quantize, Contexts};
use super::writer::write;
use super::ExportError;
use dpx_shared::manifest::{
    CriticKind, CriticSpec, Manifest, Normalization, Provenance, Sha256, SCHEMA_VERSION,
};
use dpx_shared::weights::NativeWeights;
use dpx_shared::{CandidateNoise, NetSpec};
use std::path::Path;

/// An untrained bundle of the paper's size: 3 x 512 proposer and twin critic,
/// observation and goal 29, action 8, K = 10; Glorot-normal weights, zero
/// biases, unit LayerNorm, int8 (weights at most `weight_max`) calibrated
/// on 64 standard-normal contexts.
pub fn synth_paper(dir: &Path, seed: u64, weight_max: f32) -> Result<Manifest, ExportError> {
    synth(dir, seed, 29, 8, &[512, 512, 512], weight_max)
}

/// An untrained bundle with files of a few kB (observation and goal 2,
/// action 2, one hidden layer of 8), made as [`synth_paper`] makes its own:
/// the fuzz targets' seed.
pub fn synth_tiny(dir: &Path, seed: u64, weight_max: f32) -> Result<Manifest, ExportError> {
    synth(dir, seed, 2, 2, &[8], weight_max)
}

/// An untrained bundle of any size (observation = goal dimension `obs`,
/// action `act`, the same hidden widths for proposer and critic), made as
/// [`synth_paper`] makes its own.
pub fn synth(
    dir: &Path,
    seed: u64,
    obs: usize,
    act: usize,
    hidden: &[usize],
    weight_max: f32,
) -> Result<Manifest, ExportError> {
    let invalid = |e: dpx_shared::ManifestError| ExportError::Invalid {
        reason: format!("{e}"),
    };
    let proposer = NetSpec::new(2 * obs + act + 1, hidden, act).map_err(invalid)?;
    let critic = NetSpec::new(2 * obs + act, hidden, 1).map_err(invalid)?;
    let noise = CandidateNoise::new(seed);
    let random = |spec: &NetSpec, key: u64| {
        let mut p = vec![0f32; spec.param_count()];
        for (k, l) in spec.layers().enumerate() {
            let w = &mut p[l.weights()];
            noise.fill_normal(key * 16 + k as u64, w);
            let std = (2.0 / (l.input + l.output) as f32).sqrt();
            w.iter_mut().for_each(|v| *v *= std);
            p[l.gamma()].fill(1.0);
        }
        p
    };
    let weights = NativeWeights {
        proposer: random(&proposer, 1),
        critics: vec![random(&critic, 2), random(&critic, 3)],
    };
    let ones = heapless::Vec::from_slice(&vec![1.0f32; obs])
        .map_err(|_| invalid(dpx_shared::ManifestError::DimOutOfRange))?;
    let zeros = heapless::Vec::from_slice(&vec![0.0f32; obs])
        .map_err(|_| invalid(dpx_shared::ManifestError::DimOutOfRange))?;
    let manifest = Manifest {
        schema_version: SCHEMA_VERSION,
        env: heapless::String::try_from("synthetic").unwrap_or_default(),
        obs_dim: obs as u32,
        goal_dim: obs as u32,
        action_dim: act as u32,
        proposer,
        critic: CriticSpec {
            kind: CriticKind::Transitive,
            ensemble: 2,
            net: critic,
        },
        flow_steps: dpx_shared::DEFAULT_FLOW_STEPS,
        default_n: 32,
        noise_seed: seed,
        normalization: Normalization {
            obs_mean: zeros.clone(),
            obs_std: ones.clone(),
            goal_mean: zeros,
            goal_std: ones,
        },
        int8: None,
        files: heapless::Vec::new(),
        provenance: Provenance {
            dataset: heapless::String::try_from("synthetic").unwrap_or_default(),
            dataset_sha256: Sha256::default(),
            seed,
            proposer_steps: 0,
            critic_steps: 0,
            dpx_version: heapless::String::try_from(env!("CARGO_PKG_VERSION")).unwrap_or_default(),
        },
    };
    let contexts = random_contexts(obs, obs, 64, seed);
    let q = quantize(
        &manifest,
        &weights,
        &contexts,
        32,
        weight_max,
        "synthetic",
        seed,
    )?;
    write(dir, manifest, &weights, Some(q))
}

/// `count` standard-normal (observation, goal) pairs.
pub fn random_contexts(obs_dim: usize, goal_dim: usize, count: usize, seed: u64) -> Contexts {
    let noise = CandidateNoise::new(seed ^ 0x5eed);
    let mut ctx = Contexts::default();
    for k in 0..count as u64 {
        let mut v = vec![0f32; obs_dim + goal_dim];
        noise.fill_normal(k, &mut v);
        ctx.goals.push(v.split_off(obs_dim));
        ctx.obs.push(v);
    }
    ctx
}
