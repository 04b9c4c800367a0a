//! `dpx-edge bench`: the latency of one whole decision (K proposer calls on
//! N candidates, one ensemble call, the argmax) per backend, on one core.
//! Backends are timed in turns within each round, so that whatever else the
//! machine does falls on all of them alike; the numbers are ratios first.

use crate::bundle::edge_backend::EdgeBackend;
use crate::bundle::{Bundle, BundleError};
use crate::decision::reranker::Reranker;
use crate::kernel::Isa;
use crate::DecideError;
use dpx_shared::wire::MAX_N;
use dpx_shared::{CandidateNoise, ManifestError, Selection};
use serde::Serialize;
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

/// Why a bench could not run.
#[derive(Debug, thiserror::Error)]
pub enum BenchError {
    /// Nothing to time: no kernel path, no rounds, or an N off the wire.
    #[error("{0}")]
    Nothing(String),
    /// A backend could not be built from the bundle.
    #[error(transparent)]
    Backend(#[from] BundleError),
    /// The bundle's manifest does not fit this build's reranker.
    #[error("the bundle's manifest: {0}")]
    Manifest(#[from] ManifestError),
    /// A decision failed.
    #[error("a timed decision failed: {0}")]
    Decide(#[from] DecideError),
}

/// Times `rounds` decisions per (backend, N) on `bundle`; `allocations`
/// reads the calling thread's allocation counter.
pub fn run(
    bundle: &Bundle,
    backends: &[EdgeBackend],
    ns: &[usize],
    rounds: usize,
    kernels: &[Isa],
    allocations: &dyn Fn() -> u64,
    mut progress: impl FnMut(),
) -> Result<Vec<BenchRow>, BenchError> {
    let m = &bundle.manifest;
    let first = *kernels
        .first()
        .ok_or_else(|| BenchError::Nothing("no kernel path to time".into()))?;
    if rounds == 0 {
        return Err(BenchError::Nothing(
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
    let mut reranker = std::boxed::Box::new(Reranker::<MAX_N>::new(m)?);
    // Standard-normal contexts in normalized units, mapped to raw ones.
    let norm = &m.normalization;
    let noise = CandidateNoise::new(0x5eed);
    let raw = |key: u64, mean: &[f32], std: &[f32]| -> Vec<f32> {
        let mut v = std::vec![0f32; mean.len()];
        noise.fill_normal(key, &mut v);
        v.iter()
            .zip(mean)
            .zip(std)
            .map(|((x, m), s)| m + x * s)
            .collect()
    };
    let obs: Vec<Vec<f32>> = (0..16)
        .map(|k| raw(2 * k, &norm.obs_mean, &norm.obs_std))
        .collect();
    let goals: Vec<Vec<f32>> = (0..16)
        .map(|k| raw(2 * k + 1, &norm.goal_mean, &norm.goal_std))
        .collect();
    let mut rows = Vec::new();
    for &n in ns {
        if n == 0 || n > MAX_N {
            return Err(BenchError::Nothing(std::format!(
                "N = {n} is outside 1..={MAX_N}"
            )));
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
                    reranker.decide(backend, &obs[c], &goals[c], n, Selection::Critic, key)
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
