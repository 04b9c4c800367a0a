//! `dpx-edge`: serves a bundle's reranked decisions over iceoryx2.

use anyhow::{bail, Context, Result};
use clap::{Parser, Subcommand, ValueEnum};
use dpx_edge::backends::EdgeBackend;
use dpx_edge::bench::{self, BenchRow};
use dpx_edge::bundle::Bundle;
use dpx_edge::ipc::Server;
use dpx_edge::kernel::{Isa, IsaKind};
use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicU64, Ordering};

/// The system allocator, counting allocations so that `bench` can report
/// how many a decision makes.
struct CountingAlloc;

static ALLOCATIONS: AtomicU64 = AtomicU64::new(0);

// SAFETY: forwards every call to the system allocator unchanged.
unsafe impl GlobalAlloc for CountingAlloc {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, size: usize) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        unsafe { System.realloc(ptr, layout, size) }
    }
}

#[global_allocator]
static GLOBAL: CountingAlloc = CountingAlloc;

#[derive(Parser)]
#[command(
    name = "dpx-edge",
    version,
    about = "Run an exported dpx bundle on the robot side: fixed-N reranked decisions over iceoryx2 shared memory"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Serve decisions for a bundle until SIGINT/SIGTERM.
    ///
    /// Clients send a DecisionRequest (observation, goal, N, selection, noise
    /// key, deadline) on the service NAME and get a DecisionResponse back;
    /// docs/wire.md gives the layout and the status codes. A bad request gets
    /// its status and the server goes on; one server per NAME (a second one
    /// is refused while the first lives).
    Serve {
        /// Bundle folder written by `dpx export`.
        #[arg(long)]
        bundle: std::path::PathBuf,
        /// Service name; clients connect with the same name.
        #[arg(long)]
        service: String,
        /// Which backend computes the networks.
        #[arg(long, value_enum, default_value_t = EdgeBackend::NativeF32)]
        backend: EdgeBackend,
        /// Print a JSON line with the number of answered requests on exit.
        #[arg(long)]
        json: bool,
    },
    /// Time one whole decision per backend and N, side by side on one core.
    ///
    /// Each round times one decision on every backend in turn (after 5
    /// warm-up rounds), so load from elsewhere falls on all of them; read the
    /// ratios. Each timed decision follows an untimed one on the same
    /// backend, so that its weights are in cache as in a control loop. Reports p50, p99, max and heap allocations per decision.
    /// DPX_KERNEL=portable|avx2|avx512vnni forces the native int8 path.
    Bench {
        /// Bundle folder (or use --synth).
        #[arg(long, required_unless_present = "synth")]
        bundle: Option<std::path::PathBuf>,
        /// Time an untrained bundle of this size instead: `paper` is 3 x 512
        /// proposer and twin critic, obs 29 + goal 29, action 8, K = 10.
        #[arg(long, value_enum)]
        synth: Option<Synth>,
        /// Candidate counts to time.
        #[arg(long, value_delimiter = ',', default_value = "1,2,4,8,16,32")]
        n: Vec<usize>,
        /// Timed decisions per backend and N.
        #[arg(long, default_value_t = 200)]
        rounds: usize,
        /// Backends to time (default: all that the bundle has files for).
        #[arg(long, value_enum, value_delimiter = ',')]
        backends: Vec<EdgeBackend>,
        /// Native int8 kernel paths to time side by side, one row each
        /// (portable, avx2, avx512vnni, amx; default: the one detected).
        #[arg(long, value_delimiter = ',')]
        kernels: Vec<String>,
        /// Also run onnxruntime (Python, CPU, one thread) on the same ONNX
        /// files and batched decision, via scripts/ort_bench.py.
        #[arg(long)]
        with_onnxruntime: bool,
        /// Print JSON.
        #[arg(long)]
        json: bool,
    },
}

#[derive(Clone, Copy, ValueEnum)]
enum Synth {
    /// The paper's network size.
    Paper,
}

fn main() -> Result<()> {
    match Cli::parse().command {
        Command::Bench {
            bundle,
            synth,
            n,
            rounds,
            backends,
            with_onnxruntime,
            kernels,
            json,
        } => bench_command(
            bundle,
            synth,
            &n,
            rounds,
            &backends,
            &kernels,
            with_onnxruntime,
            json,
        ),
        Command::Serve {
            bundle,
            service,
            backend,
            json,
        } => {
            let b = Bundle::load(&bundle)
                .with_context(|| format!("loading bundle {}", bundle.display()))?;
            let served = run(&service, &b, backend.build(&b, Isa::detect())?)?;
            if json {
                println!(
                    "{}",
                    serde_json::json!({ "service": service, "served": served })
                );
            } else {
                eprintln!("dpx-edge: served {served} requests on '{service}'");
            }
            Ok(())
        }
    }
}

fn bench_command(
    bundle: Option<std::path::PathBuf>,
    synth: Option<Synth>,
    ns: &[usize],
    rounds: usize,
    only: &[EdgeBackend],
    kernels: &[String],
    with_onnxruntime: bool,
    json: bool,
) -> Result<()> {
    let tmp;
    let dir = match (synth, bundle) {
        (Some(Synth::Paper), _) => {
            tmp = std::env::temp_dir().join(format!("dpx-bench-paper-{}", std::process::id()));
            bench::synth_paper(&tmp, 0)?;
            tmp.clone()
        }
        (None, Some(dir)) => dir,
        (None, None) => bail!("give --bundle DIR or --synth paper"),
    };
    let b = Bundle::load(&dir).with_context(|| format!("loading bundle {}", dir.display()))?;
    if let Some(e) = only.iter().find(|e| e.is_int8() && !b.has_int8()) {
        bail!(
            "{} needs int8 files, which {} has not",
            e.name(),
            dir.display()
        );
    }
    let backends: Vec<EdgeBackend> = EdgeBackend::ALL
        .into_iter()
        .filter(|e| {
            if only.is_empty() {
                b.has_int8() || !e.is_int8()
            } else {
                only.contains(e)
            }
        })
        .collect();
    let isa = Isa::detect();
    let kernels = if kernels.is_empty() {
        vec![isa]
    } else {
        kernels
            .iter()
            .map(|name| {
                IsaKind::ALL
                    .into_iter()
                    .find(|k| k.name() == name)
                    .with_context(|| format!("unknown kernel path '{name}'"))
                    .and_then(|k| {
                        Isa::if_supported(k)
                            .with_context(|| format!("this CPU cannot run the {name} path"))
                    })
            })
            .collect::<Result<Vec<_>>>()?
    };
    let bar = indicatif::ProgressBar::new((ns.len() * (rounds + 5)) as u64);
    let mut rows = bench::run(
        &b,
        &backends,
        ns,
        rounds,
        &kernels,
        &|| ALLOCATIONS.load(Ordering::Relaxed),
        || bar.inc(1),
    )?;
    bar.finish_and_clear();
    if with_onnxruntime {
        rows.extend(onnxruntime_rows(&dir, ns, rounds)?);
    }
    if synth.is_some() {
        std::fs::remove_dir_all(&dir).ok();
    }
    if json {
        let out = serde_json::json!({
            "bundle": if synth.is_some() { "synthetic-paper".to_string() } else { dir.display().to_string() },
            "native_int8_path": isa.kind().name(),
            "results": rows,
        });
        println!("{}", serde_json::to_string_pretty(&out)?);
    } else {
        println!("native int8 path: {}", isa.kind().name());
        println!(
            "{:<24} {:>4} {:>10} {:>10} {:>10} {:>12}",
            "backend", "N", "p50 us", "p99 us", "max us", "allocs/dec"
        );
        for r in &rows {
            let name = match r.kernel {
                Some(k) if kernels.len() > 1 => format!("{} ({k})", r.backend),
                _ => r.backend.clone(),
            };
            println!(
                "{:<24} {:>4} {:>10.1} {:>10.1} {:>10.1} {:>12.1}",
                name, r.n, r.p50_us, r.p99_us, r.max_us, r.allocs_per_decision
            );
        }
    }
    Ok(())
}

/// Rows from scripts/ort_bench.py, run on the same bundle now.
fn onnxruntime_rows(dir: &std::path::Path, ns: &[usize], rounds: usize) -> Result<Vec<BenchRow>> {
    let script = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../scripts/ort_bench.py");
    let list: Vec<String> = ns.iter().map(|n| n.to_string()).collect();
    let out = std::process::Command::new("python3")
        .arg(&script)
        .arg("--bundle")
        .arg(dir)
        .args(["--n", &list.join(","), "--rounds", &rounds.to_string()])
        .output()
        .with_context(|| format!("running python3 {}", script.display()))?;
    if !out.status.success() {
        bail!(
            "{} failed: {}",
            script.display(),
            String::from_utf8_lossy(&out.stderr)
        );
    }
    #[derive(serde::Deserialize)]
    struct Row {
        backend: String,
        n: usize,
        p50_us: f64,
        p99_us: f64,
        max_us: f64,
        decisions: usize,
    }
    let parsed: Vec<Row> =
        serde_json::from_slice(&out.stdout).context("parsing ort_bench.py output")?;
    Ok(parsed
        .into_iter()
        .map(|r| BenchRow {
            backend: r.backend,
            kernel: None,
            n: r.n,
            p50_us: r.p50_us,
            p99_us: r.p99_us,
            max_us: r.max_us,
            // Python's allocations are not counted.
            allocs_per_decision: f64::NAN,
            decisions: r.decisions,
        })
        .collect())
}

fn run<B: dpx_edge::Backend>(service: &str, b: &Bundle, backend: B) -> Result<u64> {
    let mut server = Server::new(service, &b.manifest, backend)?;
    eprintln!(
        "dpx-edge: serving '{}' ({}, N default {}) on '{service}'",
        b.dir.display(),
        b.manifest.env,
        b.manifest.default_n
    );
    Ok(server.run()?)
}
