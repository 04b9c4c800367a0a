//! `dpx-edge`: serves a bundle's reranked decisions over iceoryx2.

use anyhow::{Context, Result};
use clap::{Parser, Subcommand, ValueEnum};
use dpx_edge::bundle::{Bundle, MAX_WIDTH};
use dpx_edge::ipc::Server;
use dpx_edge::tract_backend::TractBackend;
use dpx_shared::wire::MAX_N;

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
    /// key) on the service NAME and get a DecisionResponse back; see
    /// dpx_shared::wire for the layout.
    Serve {
        /// Bundle folder written by `dpx export`.
        #[arg(long)]
        bundle: std::path::PathBuf,
        /// Service name; clients connect with the same name.
        #[arg(long)]
        service: String,
        /// Which backend computes the networks.
        #[arg(long, value_enum, default_value_t = BackendKind::Native)]
        backend: BackendKind,
        /// Print a JSON line with the number of answered requests on exit.
        #[arg(long)]
        json: bool,
    },
}

#[derive(Clone, Copy, ValueEnum)]
enum BackendKind {
    /// Native f32 kernels with static buffers (no heap per decision).
    Native,
    /// The bundle's ONNX graphs run by tract.
    Tract,
}

fn main() -> Result<()> {
    match Cli::parse().command {
        Command::Serve {
            bundle,
            service,
            backend,
            json,
        } => {
            let b = Bundle::load(&bundle)
                .with_context(|| format!("loading bundle {}", bundle.display()))?;
            let served = match backend {
                BackendKind::Native => run(
                    &service,
                    &b,
                    b.native_backend::<MAX_N, MAX_WIDTH>()
                        .map_err(|e| anyhow::anyhow!("{e}"))?,
                )?,
                BackendKind::Tract => run(&service, &b, TractBackend::new(&b)?)?,
            };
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
