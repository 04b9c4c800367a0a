//! Helpers for the cross-crate tests in `tests/tests`: bundles made from
//! freshly initialized networks (parity and IPC do not need trained ones),
//! and the path of the `dpx-edge` binary that `cargo test` builds.

use anyhow::Result;
pub use dpx_host::StopOnDrop;
use dpx_shared::{CriticKind, Manifest, NetSpec};
use dpx_trainer::export::Contexts;
use dpx_trainer::export::{export, ExportOptions, Int8Calibration};
use dpx_trainer::nets::glorot;
use dpx_trainer::train::engine::Engine;
use dpx_trainer::train::{Checkpoint, NetParams, Normalizer, Role, RunConfig};
use rand::SeedableRng;
use std::path::{Path, PathBuf};

/// A proposer and a twin transitive critic with random weights, for a
/// 2-D observation and action, and the bundle (f32 and int8) exported from
/// them in `dir`, calibrated on 64 contexts spread over the maze.
pub fn random_bundle(
    dir: &Path,
    hidden: &[usize],
    seed: u64,
) -> Result<(Checkpoint, Checkpoint, Manifest)> {
    let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
    // Never trained: only the checkpoints' record of how.
    let config = RunConfig::new(0, hidden.to_vec(), seed, Engine::CANDLE);
    let normalizer = Normalizer {
        mean: vec![10.0, 9.0],
        std: vec![6.0, 5.5],
    };
    let mut net = |input, output| -> Result<NetParams> {
        let spec = NetSpec::new(input, hidden, output).map_err(|e| anyhow::anyhow!("{e}"))?;
        let params = glorot(&spec, &mut rng);
        Ok(NetParams { spec, params })
    };
    let ckpt = |role, nets| Checkpoint {
        role,
        step: 0,
        nets,
        normalizer: normalizer.clone(),
        dataset: "random".into(),
        dataset_sha256: "00".repeat(32),
        config: config.clone(),
    };
    let proposer = ckpt(Role::Proposer, vec![net(7, 2)?]);
    let critic = ckpt(
        Role::Critic(CriticKind::Transitive),
        vec![net(6, 1)?, net(6, 1)?],
    );
    let opts = ExportOptions {
        env: "pointmaze-medium".into(),
        default_n: 16,
        flow_steps: 10,
        noise_seed: seed,
    };
    let mut contexts = Contexts::default();
    for k in 0..64 {
        let u = |j: usize| ((k * 7 + j * 13) % 29) as f32 / 28.0 * 20.0;
        contexts.obs.push(vec![u(0), u(1)]);
        contexts.goals.push(vec![u(2), u(3)]);
    }
    let calibration = Int8Calibration {
        contexts,
        source: "synthetic".into(),
        seed,
        weight_max: dpx_edge::kernel::quant::WEIGHT_MAX,
    };
    let manifest = export(&proposer, &critic, &opts, Some(&calibration), dir)?;
    Ok((proposer, critic, manifest))
}

/// The `dpx-edge` binary in the same target folder as the running test.
pub fn edge_binary() -> PathBuf {
    let exe = std::env::current_exe().expect("test executable path");
    // target/<profile>/deps/<test> -> target/<profile>/dpx-edge
    exe.parent()
        .and_then(|d| d.parent())
        .expect("target folder")
        .join("dpx-edge")
}

/// The Python the tests run dpx's scripts with: `$DPX_PYTHON` (as the
/// binaries' `--python` reads it), else the repository's `.venv`, which the
/// README's test command makes, else `python3` on the PATH.
pub fn python() -> PathBuf {
    if let Some(p) = std::env::var_os("DPX_PYTHON") {
        return p.into();
    }
    let venv = Path::new(env!("CARGO_MANIFEST_DIR")).join("../.venv/bin/python3");
    if venv.exists() {
        venv
    } else {
        "python3".into()
    }
}

/// A service name no other process on this machine uses.
pub fn unique_service(tag: &str) -> String {
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.subsec_nanos())
        .unwrap_or(0);
    format!("dpx-test-{tag}-{}-{nanos}", std::process::id())
}

/// Starts `dpx-edge serve` on the bundle in `dir` under `service` (with
/// `extra` arguments) and returns once it says it serves; the stderr reader
/// stays with the caller, so that the server's later lines (and last words)
/// do not hit a closed pipe.
pub fn serve_with(
    dir: &Path,
    service: &str,
    extra: &[&str],
) -> (StopOnDrop, impl std::io::BufRead) {
    use std::io::BufRead;
    use std::process::{Command, Stdio};
    let mut child = StopOnDrop::spawn(
        Command::new(edge_binary())
            .arg("serve")
            .args(extra)
            .args(["--service", service, "--bundle"])
            .arg(dir)
            .stdout(Stdio::null())
            .stderr(Stdio::piped()),
    )
    .expect("dpx-edge built by cargo test");
    let mut err = std::io::BufReader::new(child.stderr.take().expect("piped stderr"));
    let mut line = String::new();
    err.read_line(&mut line).expect("server stderr");
    assert!(line.contains("serving"), "{line}");
    (child, err)
}

/// [`serve_with`] without extra arguments.
pub fn serve(dir: &Path, service: &str) -> (StopOnDrop, impl std::io::BufRead) {
    serve_with(dir, service, &[])
}
