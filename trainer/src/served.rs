//! A bundle served by `dpx-edge serve` as a child process: how `dpx
//! quickstart` and `dpx bench learn` evaluate, so that every decision they
//! score comes through the deployed path (iceoryx2 shared memory, the
//! robot-side binary). The quickstart then asks it from this process in
//! the built-in maze, `bench learn` from `python/ogbench_eval.py` in
//! OGBench's MuJoCo environments.

use anyhow::{Context, Result};
use dpx_edge::bundle::EdgeBackend;
use dpx_host::StopOnDrop;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

/// How to serve.
#[derive(Debug, Clone, Default)]
pub struct ServeOptions {
    /// The backend (`dpx-edge serve`'s default when none).
    pub backend: Option<EdgeBackend>,
    /// Pin the server to this CPU.
    pub cpu: Option<usize>,
    /// Where the server's own words go (stderr: this process's).
    pub log: Option<PathBuf>,
}

/// Starts `edge_bin serve` on `bundle` under `service`; the server stops
/// when the value is dropped. Clients connect with a timeout, so they wait
/// for it to come up.
pub fn serve(
    edge_bin: &Path,
    bundle: &Path,
    service: &str,
    o: &ServeOptions,
) -> Result<StopOnDrop> {
    let mut cmd = Command::new(edge_bin);
    cmd.args(["serve", "--bundle"])
        .arg(bundle)
        .args(["--service", service])
        .stdout(Stdio::null());
    if let Some(b) = o.backend {
        cmd.args(["--backend", b.name()]);
    }
    if let Some(cpu) = o.cpu {
        cmd.args(["--cpu", &cpu.to_string()]);
    }
    if let Some(log) = &o.log {
        if let Some(dir) = log.parent() {
            std::fs::create_dir_all(dir)?;
        }
        let file =
            std::fs::File::create(log).with_context(|| format!("creating {}", log.display()))?;
        cmd.stderr(file);
    }
    StopOnDrop::spawn(&mut cmd).with_context(|| format!("starting {}", edge_bin.display()))
}

/// `dpx-edge` next to the running binary, where `cargo build` puts it.
pub fn edge_binary_beside_self() -> PathBuf {
    let exe = std::env::current_exe().unwrap_or_default();
    exe.parent().unwrap_or(Path::new(".")).join("dpx-edge")
}

/// Refuses to start when `edge_bin` is missing, with what to do about it.
pub fn check_edge_binary(edge_bin: &Path) -> Result<()> {
    anyhow::ensure!(
        edge_bin.exists(),
        "{} not found: build the workspace first (cargo build --release)",
        edge_bin.display()
    );
    Ok(())
}
