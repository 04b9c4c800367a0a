//! `dpx-edge`: serves a bundle's reranked decisions over iceoryx2.

use anyhow::{bail, Context, Result};
use clap::{Parser, Subcommand};
use dpx_edge::bundle::Bundle;
use dpx_edge::bundle::{EdgeBackend, LoadedBackend};
use dpx_edge::decision::allocations::{thread_allocations, CountingAllocator};
use dpx_edge::decision::bench::{self, BenchRow};
use dpx_edge::ipc::affinity::{pin_current_thread, unpin_current_thread};
use dpx_edge::ipc::process::StopOnDrop;
use dpx_edge::ipc::{Server, Wait};
use dpx_edge::kernel::{Isa, IsaKind};
use std::sync::atomic::Ordering;

// Counted, so that `bench` can report how many allocations a decision makes.
#[global_allocator]
static GLOBAL: CountingAllocator = CountingAllocator;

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
    /// Time the IPC of a control loop against a served bundle.
    ///
    /// Starts `dpx-edge serve` on the bundle and a Unix-domain-socket echo
    /// process, then runs a loop at --rate for --seconds: each period one
    /// decision over iceoryx2 (deadline: the period) and one socket round
    /// trip of the same sizes. Reports the round trip minus the server's
    /// compute time (p50, p99, p99.9, max), lost answers (none within one
    /// second), late ones (after the period; very late: after ten periods)
    /// and the socket's round trip.
    BenchIpc(BenchIpcArgs),
    /// The socket peer of `bench-ipc` (not for direct use).
    #[command(hide = true)]
    UdsEcho {
        /// Socket path to listen on.
        #[arg(long)]
        path: std::path::PathBuf,
    },
    /// Serve decisions for a bundle until SIGINT/SIGTERM.
    ///
    /// Clients send a DecisionRequest (observation, goal, N, selection, noise
    /// key, deadline) on the service NAME and get a DecisionResponse back;
    /// docs/wire.md gives the layout and the status codes. A bad request gets
    /// its status and the server goes on; one server per NAME (a second one
    /// is refused while the first lives). SIGHUP loads the bundle folder
    /// again (on another thread, while requests are answered) and swaps it
    /// in between two requests if it verifies (manifest, checksums, the same
    /// dims); otherwise the served one stays.
    Serve {
        /// Bundle folder written by `dpx export`.
        #[arg(long)]
        bundle: std::path::PathBuf,
        /// Service name; clients connect with the same name.
        #[arg(long)]
        service: String,
        /// Which backend computes the networks.
        #[arg(long, value_parser = dpx_edge::cli::backend(), default_value = "native-f32")]
        backend: EdgeBackend,
        /// How to wait for requests: `block` sleeps until a client notifies
        /// (no CPU while idle), `spin` polls shared memory and keeps one core
        /// busy for the lowest latency (give it a core of its own).
        #[arg(long, value_parser = dpx_edge::cli::wait(), default_value = "block")]
        wait: Wait,
        /// Pin the serving thread to this CPU (with `--wait spin`, keep the
        /// control loop off it).
        #[arg(long)]
        cpu: Option<usize>,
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
    /// DPX_KERNEL=portable|avx2|avx512vnni|amx forces the native kernels' path.
    Bench {
        /// Bundle folder (`dpx export --synth paper --out DIR` writes an
        /// untrained one of the paper's size: 3 x 512 proposer and twin
        /// critic, obs 29 + goal 29, action 8, K = 10).
        #[arg(long)]
        bundle: std::path::PathBuf,
        /// Candidate counts to time.
        #[arg(long, value_delimiter = ',', default_value = "1,2,4,8,16,32")]
        n: Vec<usize>,
        /// Timed decisions per backend and N.
        #[arg(long, default_value_t = 200)]
        rounds: usize,
        /// Backends to time (default: all that the bundle has files for).
        #[arg(long, value_parser = dpx_edge::cli::backend(), value_delimiter = ',')]
        backends: Vec<EdgeBackend>,
        /// Native kernel paths to time side by side, one row each per native
        /// backend (portable, avx2, avx512vnni, amx; default: the one
        /// detected). native-f32 runs its AVX2 matmul on every x86 path.
        #[arg(long, value_delimiter = ',')]
        kernels: Vec<String>,
        /// Also run onnxruntime (Python, CPU, one thread) on the same ONNX
        /// files and batched decision, via scripts/ort_bench.py.
        #[arg(long)]
        with_onnxruntime: bool,
        /// The Python that runs onnxruntime (the README's test command
        /// makes one with it in .venv).
        #[arg(long, env = "DPX_PYTHON", default_value = "python3")]
        python: std::path::PathBuf,
        /// Print JSON.
        #[arg(long)]
        json: bool,
    },
}

#[derive(clap::Args)]
struct BenchIpcArgs {
    /// Bundle folder to serve.
    #[arg(long)]
    bundle: std::path::PathBuf,
    /// Control loop rate.
    #[arg(long, default_value_t = 1000.0)]
    rate: f64,
    /// How long the loop runs.
    #[arg(long, default_value_t = 60.0)]
    seconds: f64,
    /// Candidates per decision (0: the bundle's default).
    #[arg(long, default_value_t = 0)]
    n: u32,
    /// Backend of the served bundle.
    #[arg(long, value_parser = dpx_edge::cli::backend(), default_value = "native-int8")]
    backend: EdgeBackend,
    /// How the server and the loop wait for each other (see `serve --wait`);
    /// `spin` keeps two cores busy.
    #[arg(long, value_parser = dpx_edge::cli::wait(), default_value = "block")]
    wait: Wait,
    /// Pin the server's serving thread to this CPU.
    #[arg(long)]
    server_cpu: Option<usize>,
    /// Pin the control loop to this CPU.
    #[arg(long)]
    loop_cpu: Option<usize>,
    /// Print JSON.
    #[arg(long)]
    json: bool,
}

fn main() -> Result<()> {
    match Cli::parse().command {
        Command::BenchIpc(args) => bench_ipc_command(&args),
        Command::UdsEcho { path } => Ok(dpx_edge::ipc::bench::uds_echo(&path)?),
        Command::Bench {
            bundle,
            n,
            rounds,
            backends,
            with_onnxruntime,
            python,
            kernels,
            json,
        } => bench_command(
            &bundle,
            &n,
            rounds,
            &backends,
            &kernels,
            with_onnxruntime.then_some(python),
            json,
        ),
        Command::Serve {
            bundle,
            service,
            backend,
            wait,
            cpu,
            json,
        } => {
            if let Some(cpu) = cpu {
                pin_current_thread(cpu).with_context(|| format!("pinning to CPU {cpu}"))?;
            }
            let served = serve(&service, &bundle, backend, wait)?;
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

/// Serves the bundle in `dir` until SIGINT/SIGTERM; on SIGHUP loads it again
/// (manifest, checksums, dims) on another thread, so that requests are
/// answered meanwhile, and swaps it in between two requests, or keeps the
/// served one if the new one is refused.
fn serve(service: &str, dir: &std::path::Path, backend: EdgeBackend, wait: Wait) -> Result<u64> {
    let isa = Isa::detect();
    let load = move |dir: &std::path::Path| {
        LoadedBackend::load(dir, backend, isa)
            .with_context(|| format!("loading bundle {}", dir.display()))
    };
    let first = load(dir)?;
    let manifest = first.bundle().manifest.clone();
    let mut server = Server::new(service, &manifest, first, wait)?;
    let kernel = match backend {
        EdgeBackend::NativeF32 | EdgeBackend::NativeInt8 => isa.kind().name(),
        EdgeBackend::TractF32 | EdgeBackend::TractInt8 => "tract's own",
    };
    eprintln!(
        "dpx-edge: serving '{}' ({}, N default {}) on '{service}' with {} (kernel path: {kernel})",
        dir.display(),
        manifest.env,
        manifest.default_n,
        backend.name(),
    );
    let hup = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    signal_hook::flag::register(signal_hook::consts::SIGHUP, hup.clone())?;
    let (loaded_tx, loaded) = std::sync::mpsc::channel::<Result<LoadedBackend>>();
    let mut loading = false;
    let mut reported_internal = 0;
    let served = server.run_with(|s| {
        // At most one line per pass (every 100 ms or so), however many failed.
        let internal = s.internal_errors();
        if internal.count > reported_internal {
            let cause = internal.last.map(|e| e.to_string()).unwrap_or_default();
            eprintln!(
                "dpx-edge: {} request(s) answered Internal since the last report; the last: {cause}",
                internal.count - reported_internal
            );
            reported_internal = internal.count;
        }
        // A SIGHUP during a load stays pending and starts the next one.
        if !loading && hup.swap(false, Ordering::Relaxed) {
            loading = true;
            let (tx, dir) = (loaded_tx.clone(), dir.to_path_buf());
            std::thread::spawn(move || {
                // Off the serving thread's CPU, if it has one.
                let _ = unpin_current_thread();
                tx.send(load(&dir))
            });
        }
        let Ok(new) = loaded.try_recv() else {
            return;
        };
        loading = false;
        let swapped = new.and_then(|new| {
            let m = new.bundle().manifest.clone();
            Ok(s.swap(&m, new)?)
        });
        match swapped {
            Ok(()) => eprintln!("dpx-edge: reloaded '{}' on SIGHUP", dir.display()),
            Err(e) => eprintln!("dpx-edge: {e:#}; still serving the previous bundle"),
        }
    })?;
    Ok(served)
}

fn bench_command(
    dir: &std::path::Path,
    ns: &[usize],
    rounds: usize,
    only: &[EdgeBackend],
    kernels: &[String],
    onnxruntime_python: Option<std::path::PathBuf>,
    json: bool,
) -> Result<()> {
    let b = Bundle::load(dir).with_context(|| format!("loading bundle {}", dir.display()))?;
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
        &thread_allocations,
        || bar.inc(1),
    )?;
    bar.finish_and_clear();
    if let Some(python) = onnxruntime_python {
        rows.extend(onnxruntime_rows(&python, dir, ns, rounds)?);
    }
    if json {
        let out = serde_json::json!({
            "bundle": dir.display().to_string(),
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
fn onnxruntime_rows(
    python: &std::path::Path,
    dir: &std::path::Path,
    ns: &[usize],
    rounds: usize,
) -> Result<Vec<BenchRow>> {
    let script = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../scripts/ort_bench.py");
    let list: Vec<String> = ns.iter().map(|n| n.to_string()).collect();
    let out = std::process::Command::new(python)
        .arg(&script)
        .arg("--bundle")
        .arg(dir)
        .args(["--n", &list.join(","), "--rounds", &rounds.to_string()])
        .output()
        .with_context(|| format!("running {} {}", python.display(), script.display()))?;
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

/// Starts this binary with `args` and waits for a stdout or stderr line
/// containing `ready`.
fn start<S: AsRef<std::ffi::OsStr> + std::fmt::Debug>(
    args: &[S],
    ready: &str,
    from_stderr: bool,
) -> Result<StopOnDrop> {
    use std::io::BufRead;
    use std::process::Stdio;
    let piped = || Stdio::piped();
    let mut cmd = std::process::Command::new(std::env::current_exe()?);
    cmd.args(args);
    if from_stderr {
        cmd.stdout(Stdio::null()).stderr(piped());
    } else {
        cmd.stdout(piped()).stderr(Stdio::null());
    }
    let mut child = StopOnDrop::spawn(&mut cmd)?;
    let out: Box<dyn std::io::Read + Send> = if from_stderr {
        Box::new(child.stderr.take().context("child stderr")?)
    } else {
        Box::new(child.stdout.take().context("child stdout")?)
    };
    let mut lines = std::io::BufReader::new(out);
    let mut line = String::new();
    while !line.contains(ready) {
        line.clear();
        if lines.read_line(&mut line)? == 0 {
            bail!("{:?} exited before it was ready", args);
        }
    }
    // Keep draining, so that the child never writes into a closed pipe.
    std::thread::spawn(move || std::io::copy(&mut lines, &mut std::io::sink()));
    Ok(child)
}

fn bench_ipc_command(a: &BenchIpcArgs) -> Result<()> {
    let b = Bundle::load(&a.bundle)
        .with_context(|| format!("loading bundle {}", a.bundle.display()))?;
    let id = std::process::id();
    let service = format!("dpx-bench-ipc-{id}");
    let dir = tempfile_dir(&format!("dpx-bench-ipc-{id}"))?;
    let sock = dir.join("echo.sock");
    let backend = a.backend.name();
    let mut args: Vec<std::ffi::OsString> = ["serve", "--service", &service, "--backend", backend]
        .iter()
        .map(|s| s.into())
        .collect();
    args.extend(["--bundle".into(), a.bundle.clone().into()]);
    args.extend(["--wait".into(), a.wait.name().into()]);
    if let Some(cpu) = a.server_cpu {
        args.extend(["--cpu".into(), cpu.to_string().into()]);
    }
    let _server = start(&args, "serving", true)?;
    let _echo = start(
        &["uds-echo".as_ref(), "--path".as_ref(), sock.as_os_str()],
        "listening",
        false,
    )?;
    // After starting the echo process, which would inherit it.
    if let Some(cpu) = a.loop_cpu {
        pin_current_thread(cpu).with_context(|| format!("pinning the loop to CPU {cpu}"))?;
    }
    let norm = &b.manifest.normalization;
    let bar = indicatif::ProgressBar::new(a.seconds.ceil() as u64);
    let settings = dpx_edge::ipc::bench::LoopSettings {
        rate_hz: a.rate,
        seconds: a.seconds,
        n: a.n,
        wait: a.wait,
    };
    let report = dpx_edge::ipc::bench::run(
        &service,
        &sock,
        settings,
        (&norm.obs_mean, &norm.goal_mean),
        || bar.inc(1),
    );
    bar.finish_and_clear();
    std::fs::remove_dir_all(&dir).ok();
    let r = report?;
    if a.json {
        println!("{}", serde_json::to_string_pretty(&r)?);
        return Ok(());
    }
    let row = |name: &str, p: &dpx_edge::ipc::bench::Percentiles| {
        println!(
            "{name:<28} {:>9.1} {:>9.1} {:>9.1} {:>9.1}",
            p.p50, p.p99, p.p999, p.max
        )
    };
    println!(
        "{} Hz, {} requests ({backend}, N {}, {}): {} lost, {} late ({} very late), {} refused",
        r.rate_hz, r.sent, r.n, r.wait, r.lost, r.late, r.very_late, r.refused
    );
    println!(
        "{:<28} {:>9} {:>9} {:>9} {:>9}",
        "us", "p50", "p99", "p99.9", "max"
    );
    row("iceoryx2 overhead", &r.overhead_us);
    row("unix socket round trip", &r.uds_us);
    row("server compute", &r.compute_us);
    row("loop woke late by", &r.wake_late_us);
    println!(
        "{} periods the loop itself woke more than a period late",
        r.stalls
    );
    Ok(())
}

/// A fresh private folder under the system's temporary directory.
fn tempfile_dir(name: &str) -> Result<std::path::PathBuf> {
    let dir = std::env::temp_dir().join(name);
    std::fs::create_dir_all(&dir)?;
    Ok(dir)
}
