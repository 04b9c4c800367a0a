//! `dpx-edge bench`: the latency of one whole decision (K proposer calls on
//! N candidates, one ensemble call, the argmax) per backend, on one core.
//! Backends are timed in turns within each round, so that whatever else the
//! machine does falls on all of them alike; the numbers are ratios first.

use crate::backends::EdgeBackend;
use crate::bundle::{Bundle, BundleError};
use crate::export::{quantize, write, Contexts};
use crate::kernel::Isa;
use crate::reranker::Reranker;
use dpx_shared::manifest::{
    CriticKind, CriticSpec, Manifest, Normalization, Provenance, Sha256, SCHEMA_VERSION,
};
use dpx_shared::weights::NativeWeights;
use dpx_shared::wire::MAX_N;
use dpx_shared::{CandidateNoise, NetSpec, Selection};
use serde::Serialize;
use std::path::Path;
use std::string::String;
use std::time::Instant;
use std::vec::Vec;

/// One timed (backend, N) cell.
#[derive(Debug, Clone, Serialize)]
pub struct BenchRow {
    /// Backend name (`native-int8`, `tract-f32`, ...).
    pub backend: String,
    /// The kernel path of a `native-f32` or `native-int8` row (`amx`,
    /// `avx512vnni`, `avx2`, `portable`).
    pub kernel: Option<&'static str>,
    /// Candidates per decision.
    pub n: usize,
    /// Median decision time.
    pub p50_us: f64,
    /// 99th percentile.
    pub p99_us: f64,
    /// Slowest decision.
    pub max_us: f64,
    /// Heap allocations per decision (counted by the binary's allocator).
    pub allocs_per_decision: f64,
    /// Decisions timed.
    pub decisions: usize,
}

/// An untrained bundle of the paper's size: 3 x 512 proposer and twin critic,
/// observation and goal 29, action 8, K = 10; Glorot-normal weights, zero
/// biases, unit LayerNorm, int8 calibrated on 64 standard-normal contexts.
pub fn synth_paper(dir: &Path, seed: u64) -> Result<Manifest, BundleError> {
    synth(dir, seed, 29, 8, &[512, 512, 512])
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
) -> Result<Manifest, BundleError> {
    let invalid = |e: dpx_shared::ManifestError| BundleError::Invalid {
        reason: std::format!("{e}"),
    };
    let proposer = NetSpec::new(2 * obs + act + 1, hidden, act).map_err(invalid)?;
    let critic = NetSpec::new(2 * obs + act, hidden, 1).map_err(invalid)?;
    let noise = CandidateNoise::new(seed);
    let random = |spec: &NetSpec, key: u64| {
        let mut p = std::vec![0f32; spec.param_count()];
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
        critics: std::vec![random(&critic, 2), random(&critic, 3)],
    };
    let ones = heapless::Vec::from_slice(&std::vec![1.0f32; obs])
        .map_err(|_| invalid(dpx_shared::ManifestError::DimOutOfRange))?;
    let zeros = heapless::Vec::from_slice(&std::vec![0.0f32; obs])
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
    let q = quantize(&manifest, &weights, &contexts, 32, "synthetic", seed)?;
    write(dir, manifest, &weights, Some(q))
}

/// `count` standard-normal (observation, goal) pairs.
pub fn random_contexts(obs_dim: usize, goal_dim: usize, count: usize, seed: u64) -> Contexts {
    let noise = CandidateNoise::new(seed ^ 0x5eed);
    let mut ctx = Contexts::default();
    for k in 0..count as u64 {
        let mut v = std::vec![0f32; obs_dim + goal_dim];
        noise.fill_normal(k, &mut v);
        ctx.goals.push(v.split_off(obs_dim));
        ctx.obs.push(v);
    }
    ctx
}

/// Times `rounds` decisions per (backend, N) on `bundle`; `allocations`
/// reads the process's allocation counter.
pub fn run(
    bundle: &Bundle,
    backends: &[EdgeBackend],
    ns: &[usize],
    rounds: usize,
    kernels: &[Isa],
    allocations: &dyn Fn() -> u64,
    mut progress: impl FnMut(),
) -> Result<Vec<BenchRow>, BundleError> {
    let m = &bundle.manifest;
    let invalid = |reason: String| BundleError::Invalid { reason };
    let first = *kernels
        .first()
        .ok_or_else(|| invalid("no kernel path to time".into()))?;
    if rounds == 0 {
        return Err(invalid(
            "no decisions to time: --rounds must be at least 1".into(),
        ));
    }
    // The native backends once per kernel path, side by side like the backends.
    let mut built = Vec::new();
    for &b in backends {
        if matches!(b, EdgeBackend::NativeF32 | EdgeBackend::NativeInt8) {
            for &isa in kernels {
                built.push((b, Some(isa.kind().name()), b.build(bundle, isa)?));
            }
        } else {
            built.push((b, None, b.build(bundle, first)?));
        }
    }
    let mut reranker =
        std::boxed::Box::new(Reranker::<MAX_N>::new(m).map_err(|e| invalid(std::format!("{e}")))?);
    let ctx = random_contexts(m.obs_dim as usize, m.goal_dim as usize, 16, 7);
    // Standard-normal contexts are in normalized units; map them to raw ones.
    let raw = |v: &[f32], mean: &[f32], std: &[f32]| -> Vec<f32> {
        v.iter()
            .zip(mean)
            .zip(std)
            .map(|((x, m), s)| m + x * s)
            .collect()
    };
    let norm = &m.normalization;
    let obs: Vec<Vec<f32>> = ctx
        .obs
        .iter()
        .map(|o| raw(o, &norm.obs_mean, &norm.obs_std))
        .collect();
    let goals: Vec<Vec<f32>> = ctx
        .goals
        .iter()
        .map(|g| raw(g, &norm.goal_mean, &norm.goal_std))
        .collect();
    let mut rows = Vec::new();
    for &n in ns {
        if n == 0 || n > MAX_N {
            return Err(invalid(std::format!("N = {n} is outside 1..={MAX_N}")));
        }
        let mut times = std::vec![Vec::with_capacity(rounds); built.len()];
        let mut allocs = std::vec![0u64; built.len()];
        let warmup = 5;
        for round in 0..warmup + rounds {
            let c = round % obs.len();
            for (k, (_, _, backend)) in built.iter_mut().enumerate() {
                // An untimed decision first, so that the timed one finds the
                // backend's weights in cache as in a loop that runs only it
                // (the backend before it in the round has evicted them).
                let mut decide = |key: u64| {
                    reranker
                        .decide(backend, &obs[c], &goals[c], n, Selection::Critic, key)
                        .map_err(|e| invalid(std::format!("{e}")))
                };
                decide(u64::MAX - round as u64)?;
                let a0 = allocations();
                let t = Instant::now();
                decide(round as u64)?;
                let dt = t.elapsed().as_secs_f64() * 1e6;
                let da = allocations() - a0;
                if round >= warmup {
                    times[k].push(dt);
                    allocs[k] += da;
                }
            }
            progress();
        }
        for (k, (b, kernel, _)) in built.iter().enumerate() {
            let t = &mut times[k];
            t.sort_by(f64::total_cmp);
            let pct = |p: f64| t[((t.len() - 1) as f64 * p).round() as usize];
            rows.push(BenchRow {
                backend: b.name().into(),
                kernel: *kernel,
                n,
                p50_us: pct(0.5),
                p99_us: pct(0.99),
                max_us: t[t.len() - 1],
                allocs_per_decision: allocs[k] as f64 / rounds as f64,
                decisions: rounds,
            });
        }
    }
    Ok(rows)
}
