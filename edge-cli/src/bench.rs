//! `dpx-edge bench`: the latency of one whole decision (K proposer calls on
//! N candidates, one ensemble call, the argmax) per backend, on one core.
//! Backends are timed in turns within each round, so that whatever else the
//! machine does falls on all of them alike; the numbers are ratios first.
//! The core's multiply-add floors ([`crate::floor`]) are timed in the same
//! rounds, for the decision's count of multiply-adds, and every row says how
//! many times the fastest floor of its precision it took, and a native row
//! how many times its own instruction's floor.

use crate::floor::Floor;
use crate::matmuls::Matmuls;
use anyhow::{bail, Context, Result};
use dpx_edge::bundle::{Bundle, BundleError, EdgeBackend};
use dpx_edge::kernel::{Isa, IsaKind};
use dpx_edge::{Backend, DecideError, Reranker};
use dpx_host::allocations::thread_allocations;
use dpx_shared::wire::MAX_N;
use dpx_shared::{CandidateNoise, Manifest, ManifestError, NetSpec, Selection};
use serde::Serialize;
use std::path::PathBuf;
use std::time::Instant;

#[derive(clap::Args)]
pub struct Args {
    /// Bundle folder (`dpx export --synth paper --out DIR` writes an
    /// untrained one of the paper's size: 3 x 512 proposer and twin
    /// critic, obs 29 + goal 29, action 8, K = 10).
    #[arg(long)]
    bundle: PathBuf,
    /// Candidate counts to time (each 1 to 64).
    #[arg(long, value_delimiter = ',', default_value = "1,2,4,8,16,32")]
    n: Vec<usize>,
    /// Timed decisions per backend and N.
    #[arg(long, default_value_t = 200, value_parser = dpx_host::numbers::count)]
    rounds: usize,
    /// Backends to time (default: all that this build has and the bundle
    /// has files for).
    #[arg(long, value_enum, value_delimiter = ',')]
    backends: Vec<EdgeBackend>,
    /// Native kernel paths to time side by side, one row each per native
    /// backend (default: the one detected). native-f32 runs its AVX2
    /// matmul on `avx2` and `avxvnni`, its AVX-512 one on `avx512vnni` and
    /// `amx`.
    #[arg(long, value_enum, value_delimiter = ',')]
    kernels: Vec<IsaKind>,
    /// Also time each native backend's matmuls alone, per kernel path (the
    /// same decisions without GELU, LayerNorm and the int8 requantization
    /// between layers), to split its distance from the floor into the
    /// matmul's and the rest's. Rows `native-f32-matmuls` and
    /// `native-int8-matmuls`; their picks mean nothing.
    #[arg(long)]
    matmuls: bool,
    /// Also run onnxruntime (Python, CPU, one thread) on the same ONNX
    /// files and batched decision.
    #[arg(long)]
    with_onnxruntime: bool,
    /// The Python that runs onnxruntime (the README's test command
    /// makes one with it in .venv).
    #[arg(long, env = "DPX_PYTHON", default_value = "python3")]
    python: PathBuf,
    /// Print JSON.
    #[arg(long)]
    json: bool,
}

pub fn command(a: &Args) -> Result<()> {
    let b = Bundle::load(&a.bundle)
        .with_context(|| format!("loading bundle {}", a.bundle.display()))?;
    if let Some(e) = a.backends.iter().find(|e| e.is_int8() && !b.has_int8()) {
        bail!(
            "{} needs int8 files, which {} has not",
            e.name(),
            a.bundle.display()
        );
    }
    let backends: Vec<EdgeBackend> = EdgeBackend::ALL
        .into_iter()
        .filter(|e| {
            if a.backends.is_empty() {
                e.is_built() && (b.has_int8() || !e.is_int8())
            } else {
                a.backends.contains(e)
            }
        })
        .collect();
    let isa = Isa::detect();
    let kernels = if a.kernels.is_empty() {
        vec![isa]
    } else {
        a.kernels
            .iter()
            .map(|&k| {
                Isa::if_supported(k)
                    .with_context(|| format!("this CPU cannot run the {} path", k.name()))
            })
            .collect::<Result<Vec<_>>>()?
    };
    let bar = indicatif::ProgressBar::new((a.n.len() * (a.rounds + WARMUP)) as u64);
    let mut rows = run(
        &b,
        &backends,
        &a.n,
        a.rounds,
        &kernels,
        a.matmuls,
        &thread_allocations,
        || bar.inc(1),
    )?;
    bar.finish_and_clear();
    if a.with_onnxruntime {
        rows.extend(crate::onnxruntime::rows(
            &a.python,
            &a.bundle,
            &b.manifest,
            &a.n,
            a.rounds,
        )?);
    }
    set_floor_ratios(&mut rows);
    if a.json {
        let out = serde_json::json!({
            "command": dpx_host::machine::command(),
            "bundle": a.bundle.display().to_string(),
            "cpu": dpx_host::machine::cpu(),
            "native_int8_path": isa.kind().name(),
            "results": rows,
        });
        return Ok(dpx_host::exit::println(&serde_json::to_string_pretty(
            &out,
        )?)?);
    }
    let mut t = format!("native int8 path: {}\n", isa.kind().name());
    if Floor::available().is_empty() {
        t += "multiply-add floors: not measured on this CPU (they need x86_64 with AVX2)\n";
    }
    t += &format!(
        "{:<24} {:>4} {:>10} {:>10} {:>10} {:>12} {:>8} {:>8}\n",
        "backend", "N", "p50 us", "p99 us", "max us", "allocs/dec", "x floor", "x own"
    );
    for r in &rows {
        let name = match r.kernel {
            Some(k) if kernels.len() > 1 => format!("{} ({k})", r.backend),
            _ => r.backend.clone(),
        };
        let ratio = |x: Option<f64>| x.map_or("-".into(), |x| format!("{x:.2}"));
        t += &format!(
            "{:<24} {:>4} {:>10.1} {:>10.1} {:>10.1} {:>12.1} {:>8} {:>8}\n",
            name,
            r.n,
            r.p50_us,
            r.p99_us,
            r.max_us,
            r.allocs_per_decision,
            ratio(r.floor_ratio),
            ratio(r.own_floor_ratio)
        );
    }
    Ok(dpx_host::exit::print(&t)?)
}

/// Untimed rounds before the timed ones.
const WARMUP: usize = 5;

/// One timed (backend, N) cell.
#[derive(Debug, Clone, Serialize)]
pub struct BenchRow {
    /// Backend name (`native-int8`, `tract-f32`, ...).
    pub backend: String,
    /// The kernel path of a `native-f32` or `native-int8` row (`amx`,
    /// `avx512vnni`, `avxvnni`, `avx2`, `portable`).
    pub kernel: Option<&'static str>,
    /// Whether it runs the int8 models (or, for a floor, stands for those).
    pub int8: bool,
    /// Candidates per decision.
    pub n: usize,
    /// Median decision time.
    pub p50_us: f64,
    /// 99th percentile.
    pub p99_us: f64,
    /// Slowest decision.
    pub max_us: f64,
    /// Heap allocations per decision (counted by the binary's allocator;
    /// NaN where nothing counts them: onnxruntime).
    pub allocs_per_decision: f64,
    /// Decisions timed.
    pub decisions: usize,
    /// Multiply-adds of one decision at this N (the networks' weights, not
    /// counting any padding a kernel adds).
    pub multiply_adds: u64,
    /// Its p50 over the p50 of the fastest multiply-add floor of its
    /// precision (f32 or int8) at the same N; none for the floors
    /// themselves and where no floor was measured.
    pub floor_ratio: Option<f64>,
    /// The floor `floor_ratio` is over.
    pub floor: Option<String>,
    /// A native row's own floor: the loop of the instruction its kernel
    /// path's matmuls are built on ([`Floor::of_path`]), where timed.
    pub own_floor: Option<String>,
    /// Its p50 over its own floor's p50 at the same N.
    pub own_floor_ratio: Option<f64>,
}

/// Multiply-adds of one pass of `spec` on one row.
fn net_macs(spec: &NetSpec) -> u64 {
    spec.layers().map(|l| (l.input * l.output) as u64).sum()
}

/// Multiply-adds of one decision on `n` candidates: K proposer passes and
/// one pass of each critic member, per candidate.
pub fn decision_macs(m: &Manifest, n: usize) -> u64 {
    let per_row = u64::from(m.flow_steps) * net_macs(&m.proposer)
        + u64::from(m.critic.ensemble) * net_macs(&m.critic.net);
    n as u64 * per_row
}

/// Each row's time over the fastest floor of its precision (f32 or int8)
/// at the same N: the core's limit, whichever instruction reaches it; and
/// over its own floor at the same N: its kernel's distance from what its
/// instruction allows.
fn set_floor_ratios(rows: &mut [BenchRow]) {
    let available = Floor::available();
    let is_floor = |r: &BenchRow| available.iter().any(|f| f.name() == r.backend);
    let floors: Vec<(String, bool, usize, f64)> = rows
        .iter()
        .filter(|r| is_floor(r))
        .map(|r| (r.backend.clone(), r.int8, r.n, r.p50_us))
        .collect();
    for r in rows.iter_mut().filter(|r| !is_floor(r)) {
        let fastest = floors
            .iter()
            .filter(|(_, int8, n, _)| *int8 == r.int8 && *n == r.n)
            .min_by(|a, b| a.3.total_cmp(&b.3));
        if let Some((name, _, _, floor)) = fastest {
            r.floor_ratio = Some(r.p50_us / floor);
            r.floor = Some(name.clone());
        }
        let own = floors
            .iter()
            .find(|(name, _, n, _)| Some(name) == r.own_floor.as_ref() && *n == r.n);
        r.own_floor_ratio = own.map(|(_, _, _, floor)| r.p50_us / floor);
    }
}

/// Why a bench could not run.
#[derive(Debug, thiserror::Error)]
enum BenchError {
    /// Nothing to time: no kernel path, or an N off the wire.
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

/// A backend to time: its row name, kernel path, precision, and itself.
type Timed<'b> = (
    &'static str,
    Option<IsaKind>,
    bool,
    Box<dyn Backend + Send + 'b>,
);

/// Times `rounds` decisions per (backend, N) on `bundle`, and with
/// `matmuls` each native backend's matmuls alone; `allocations` reads the
/// calling thread's allocation counter.
#[allow(clippy::too_many_arguments)]
fn run(
    bundle: &Bundle,
    backends: &[EdgeBackend],
    ns: &[usize],
    rounds: usize,
    kernels: &[Isa],
    matmuls: bool,
    allocations: &dyn Fn() -> u64,
    mut progress: impl FnMut(),
) -> Result<Vec<BenchRow>, BenchError> {
    let m = &bundle.manifest;
    let first = *kernels
        .first()
        .ok_or_else(|| BenchError::Nothing("no kernel path to time".into()))?;
    // The native backends once per kernel path, side by side like the backends.
    let mut built: Vec<Timed> = Vec::new();
    for &b in backends {
        if matches!(b, EdgeBackend::NativeF32 | EdgeBackend::NativeInt8) {
            for &isa in kernels {
                let kernel = Some(isa.kind());
                built.push((b.name(), kernel, b.is_int8(), b.build(bundle, isa)?));
                if matmuls {
                    let alone = Box::new(Matmuls::new(bundle, b.is_int8(), isa)?);
                    let name = if b.is_int8() {
                        "native-int8-matmuls"
                    } else {
                        "native-f32-matmuls"
                    };
                    built.push((name, kernel, b.is_int8(), alone));
                }
            }
        } else {
            built.push((b.name(), None, b.is_int8(), b.build(bundle, first)?));
        }
    }
    let mut reranker = Box::new(Reranker::<MAX_N>::new(m)?);
    // Standard-normal contexts in normalized units, mapped to raw ones.
    let norm = &m.normalization;
    let noise = CandidateNoise::new(0x5eed);
    let raw = |key: u64, mean: &[f32], std: &[f32]| -> Vec<f32> {
        let mut v = vec![0f32; mean.len()];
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
    let floors = Floor::available();
    let mut rows = Vec::new();
    for &n in ns {
        if n == 0 || n > MAX_N {
            return Err(BenchError::Nothing(format!(
                "N = {n} is outside 1..={MAX_N}"
            )));
        }
        let macs = decision_macs(m, n);
        let mut times = vec![Vec::with_capacity(rounds); built.len() + floors.len()];
        let mut allocs = vec![0u64; built.len() + floors.len()];
        for round in 0..WARMUP + rounds {
            let c = round % obs.len();
            for (k, (_, _, _, backend)) in built.iter_mut().enumerate() {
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
                if round >= WARMUP {
                    times[k].push(dt);
                    allocs[k] += da;
                }
            }
            for (k, floor) in floors.iter().enumerate() {
                let t = Instant::now();
                floor.run(macs);
                if round >= WARMUP {
                    times[built.len() + k].push(t.elapsed().as_secs_f64() * 1e6);
                }
            }
            progress();
        }
        let names = built
            .iter()
            .map(|(name, kernel, int8, _)| (*name, *kernel, *int8))
            .chain(floors.iter().map(|f| (f.name(), None, f.int8())));
        for (k, (backend, kernel, int8)) in names.enumerate() {
            let t = &mut times[k];
            t.sort_by(f64::total_cmp);
            let pct = |p: f64| t[((t.len() - 1) as f64 * p).round() as usize];
            let own_floor = kernel
                .and_then(|k| Floor::of_path(k, int8))
                .filter(|f| floors.contains(f));
            rows.push(BenchRow {
                backend: backend.into(),
                kernel: kernel.map(IsaKind::name),
                int8,
                n,
                p50_us: pct(0.5),
                p99_us: pct(0.99),
                max_us: t[t.len() - 1],
                allocs_per_decision: allocs[k] as f64 / rounds as f64,
                decisions: rounds,
                multiply_adds: macs,
                floor_ratio: None,
                floor: None,
                own_floor: own_floor.map(|f| f.name().into()),
                own_floor_ratio: None,
            });
        }
    }
    Ok(rows)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(backend: &str, int8: bool, n: usize, p50_us: f64) -> BenchRow {
        BenchRow {
            backend: backend.into(),
            kernel: None,
            int8,
            n,
            p50_us,
            p99_us: p50_us,
            max_us: p50_us,
            allocs_per_decision: 0.0,
            decisions: 1,
            multiply_adds: 1,
            floor_ratio: None,
            floor: None,
            own_floor: None,
            own_floor_ratio: None,
        }
    }

    /// With `matmuls`, every native backend gets a matmuls-alone row beside
    /// its own on every kernel path; the matmuls-alone backend refuses more
    /// rows than its scratch holds.
    #[test]
    fn each_native_row_has_its_matmuls_beside_it() {
        let dir =
            std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../models/pointmaze-medium");
        let bundle = Bundle::load(dir).unwrap();
        let kernels = [Isa::portable(), Isa::detect()];
        let backends = [EdgeBackend::NativeF32, EdgeBackend::NativeInt8];
        let rows = run(&bundle, &backends, &[1, 4], 2, &kernels, true, &|| 0, || ()).unwrap();
        for n in [1, 4] {
            for isa in kernels {
                for (backend, int8) in [("native-f32", false), ("native-int8", true)] {
                    for name in [backend.to_string(), format!("{backend}-matmuls")] {
                        let found = rows.iter().find(|r| {
                            r.backend == name && r.kernel == Some(isa.kind().name()) && r.n == n
                        });
                        let r = found.unwrap_or_else(|| panic!("no {name} row at N = {n}"));
                        assert_eq!((r.int8, r.decisions), (int8, 2));
                        assert!(r.p50_us > 0.0 && r.p50_us.is_finite());
                    }
                }
            }
        }
        let mut alone = Matmuls::new(&bundle, true, Isa::detect()).unwrap();
        let mut out = vec![1.0f32; 2 * (MAX_N + 1)];
        assert_eq!(
            alone.critic(&[], MAX_N + 1, &mut out),
            Err(dpx_edge::BackendError::Capacity)
        );
    }

    /// A row is over the fastest floor of its own precision at its own N,
    /// whichever floors this CPU timed.
    #[test]
    fn rows_are_over_the_fastest_floor_of_their_precision() {
        let floors = Floor::available();
        let mut rows = vec![
            row("native-int8", true, 8, 300.0),
            row("native-f32", false, 8, 600.0),
        ];
        for (k, f) in floors.iter().enumerate() {
            // Each floor a different time, the later ones faster.
            rows.push(row(f.name(), f.int8(), 8, 100.0 / (k + 1) as f64));
            rows.push(row(f.name(), f.int8(), 32, 1.0));
        }
        set_floor_ratios(&mut rows);
        for (r, int8) in rows[..2].iter().zip([true, false]) {
            let fastest = floors.iter().enumerate().rfind(|(_, f)| f.int8() == int8);
            match fastest {
                Some((k, f)) => {
                    assert_eq!(r.floor.as_deref(), Some(f.name()));
                    let want = r.p50_us / (100.0 / (k + 1) as f64);
                    assert!((r.floor_ratio.unwrap() - want).abs() < 1e-9, "{r:?}");
                }
                None => assert_eq!((r.floor_ratio, r.floor.as_deref()), (None, None)),
            }
        }
        assert!(rows[2..].iter().all(|r| r.floor_ratio.is_none()));
    }

    /// A native row is also over its own instruction's floor at its own
    /// N, which need not be the fastest.
    #[test]
    fn native_rows_are_over_their_own_floor() {
        let Some(&own) = Floor::available().first() else {
            eprintln!("SKIPPED: no multiply-add floor on this CPU");
            return;
        };
        let name = if own.int8() {
            "native-int8"
        } else {
            "native-f32"
        };
        let mut native = row(name, own.int8(), 8, 300.0);
        native.own_floor = Some(own.name().into());
        let mut rows = vec![native, row("onnxruntime-f32", false, 8, 300.0)];
        rows.push(row(own.name(), own.int8(), 8, 200.0));
        rows.push(row(own.name(), own.int8(), 32, 1.0));
        set_floor_ratios(&mut rows);
        assert_eq!(rows[0].own_floor_ratio, Some(1.5));
        assert_eq!(rows[1].own_floor_ratio, None);
    }

    /// Every x86 kernel path has a floor of its own in each precision but
    /// AMX's int8 tiles; the other paths have none.
    #[test]
    fn own_floors_follow_the_kernel_paths() {
        assert_eq!(Floor::of_path(IsaKind::Avx2, true), Some(Floor::Int8Madd));
        assert_eq!(
            Floor::of_path(IsaKind::AvxVnni, true),
            Some(Floor::Int8Vpdpbusd256)
        );
        assert_eq!(Floor::of_path(IsaKind::Amx, false), Some(Floor::F32Fma512));
        assert_eq!(Floor::of_path(IsaKind::Amx, true), None);
        for kind in [
            IsaKind::Portable,
            IsaKind::Neon,
            IsaKind::Dotprod,
            IsaKind::I8mm,
        ] {
            assert_eq!(Floor::of_path(kind, false), None);
            assert_eq!(Floor::of_path(kind, true), None);
        }
    }
}
