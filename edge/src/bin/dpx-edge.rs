//! `dpx-edge`: serves a bundle's reranked decisions over iceoryx2.

use anyhow::{Context, Result};
use clap::{Parser, Subcommand, ValueEnum};
use dpx_edge::backends::EdgeBackend;
use dpx_edge::bundle::Bundle;
use dpx_edge::ipc::Server;
use dpx_edge::kernel::Isa;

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
        #[arg(long, value_enum, default_value_t = BackendKind::NativeF32)]
        backend: BackendKind,
        /// Print a JSON line with the number of answered requests on exit.
        #[arg(long)]
        json: bool,
    },
}

#[derive(Clone, Copy, ValueEnum)]
enum BackendKind {
    /// Native f32 kernels with static buffers (no heap per decision).
    #[value(name = "native-f32", alias = "native")]
    NativeF32,
    /// Native int8 kernels with static buffers (needs an int8 bundle).
    #[value(name = "native-int8")]
    NativeInt8,
    /// The bundle's f32 ONNX graphs run by tract.
    #[value(name = "tract-f32", alias = "tract")]
    TractF32,
    /// The bundle's int8 ONNX graphs run by tract.
    #[value(name = "tract-int8")]
    TractInt8,
}

impl BackendKind {
    fn edge(self) -> EdgeBackend {
        match self {
            Self::NativeF32 => EdgeBackend::NativeF32,
            Self::NativeInt8 => EdgeBackend::NativeInt8,
            Self::TractF32 => EdgeBackend::TractF32,
            Self::TractInt8 => EdgeBackend::TractInt8,
        }
    }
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
            let served = run(&service, &b, backend.edge().build(&b, Isa::detect())?)?;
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
