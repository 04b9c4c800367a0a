//! `dpx-edge serve`: the decision service on a bundle, reloaded on SIGHUP.

use anyhow::{Context, Result};
use dpx_edge::bundle::{EdgeBackend, LoadedBackend};
use dpx_edge::ipc::{Server, Wait};
use dpx_edge::kernel::Isa;
use dpx_host::affinity::{pin_current_thread, unpin_current_thread};
use dpx_host::realtime;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

#[derive(clap::Args)]
pub struct Args {
    /// Bundle folder written by `dpx export`.
    #[arg(long)]
    bundle: PathBuf,
    /// Service name; clients connect with the same name.
    #[arg(long)]
    service: String,
    /// Which backend computes the networks.
    #[arg(long, value_enum, default_value_t = EdgeBackend::NativeF32)]
    backend: EdgeBackend,
    /// How to wait for requests: `block` sleeps until a client notifies
    /// (no CPU while idle), `spin` polls shared memory and keeps one core
    /// busy for the lowest latency (give it a core of its own).
    #[arg(long, value_enum, default_value_t = Wait::Block)]
    wait: Wait,
    /// Pin the serving thread to this CPU (with `--wait spin`, keep the
    /// control loop off it).
    #[arg(long)]
    cpu: Option<usize>,
    /// Run the serving thread under SCHED_FIFO at this priority (1-99), as
    /// a robot's control threads run, so that no other task on its core
    /// delays an answer. Needs CAP_SYS_NICE or an rtprio limit; refused
    /// with `--wait spin` while the kernel's real-time throttling is on
    /// (by default it would stop the spinning thread for 50 ms of every
    /// second).
    #[arg(long, value_name = "PRIORITY", value_parser = realtime::parse_priority)]
    realtime: Option<u8>,
    /// Print a JSON line with the number of answered requests on exit.
    #[arg(long)]
    json: bool,
}

pub fn command(a: &Args) -> Result<()> {
    if let Some(cpu) = a.cpu {
        pin_current_thread(cpu).with_context(|| format!("pinning to CPU {cpu}"))?;
    }
    if let Some(priority) = a.realtime {
        if a.wait == Wait::Spin {
            realtime::check_spinning().context("--realtime with --wait spin")?;
        }
        realtime::run_fifo(priority).context("--realtime")?;
    }
    let served = serve(&a.service, &a.bundle, a.backend, a.wait)?;
    if a.json {
        let line = serde_json::json!({ "service": a.service, "served": served });
        dpx_host::exit::println(&line.to_string())?;
    } else {
        eprintln!("dpx-edge: served {served} requests on '{}'", a.service);
    }
    Ok(())
}

/// Serves the bundle in `dir` until SIGINT/SIGTERM; on SIGHUP loads it again
/// (manifest, checksums, dims) on another thread, so that requests are
/// answered meanwhile, and swaps it in between two requests, or keeps the
/// served one if the new one is refused.
fn serve(service: &str, dir: &Path, backend: EdgeBackend, wait: Wait) -> Result<u64> {
    let isa = Isa::detect();
    let load = move |dir: &Path| {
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
    let hup = Arc::new(AtomicBool::new(false));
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
                // Off the serving thread's CPU and priority, if it has them.
                let _ = unpin_current_thread();
                let _ = realtime::run_default();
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
