//! `dpx-edge`: runs an exported bundle on the robot side. A thin front: each
//! command is a module of its own.

mod bench;
mod bench_ipc;
mod floor;
mod matmuls;
mod onnxruntime;
mod serve;

use clap::{Parser, Subcommand};
use dpx_host::allocations::CountingAllocator;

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
    /// Serve decisions for a bundle until SIGINT/SIGTERM.
    ///
    /// Clients send a DecisionRequest (observation, goal, N, selection, noise
    /// key, deadline) on the service NAME and get a DecisionResponse back;
    /// docs/wire.md gives the layout and the status codes, and
    /// NAME/info answers what the served bundle takes (dims, default N).
    /// A bad request gets its status and the server goes on; one server per
    /// NAME (a second one is refused while the first lives). SIGHUP loads
    /// the bundle folder again (on another thread, while requests are
    /// answered) and swaps it in between two requests if it verifies
    /// (manifest, checksums, the same dims); otherwise the served one stays.
    Serve(serve::Args),
    /// Time one whole decision per backend and N, side by side on one core.
    ///
    /// Each round times one decision on every backend in turn (after 5
    /// warm-up rounds), so load from elsewhere falls on all of them; read the
    /// ratios. Each timed decision follows an untimed one on the same
    /// backend, so that its weights are in cache as in a control loop.
    /// Reports p50, p99, max and heap allocations per decision. On x86_64
    /// with AVX2 the rounds also time the core's multiply-add floors: a loop
    /// of each multiply-add instruction a kernel path has and the CPU runs
    /// (FMA on ymm and zmm; VPMADDUBSW + VPMADDWD; VPDPBUSD on ymm and zmm),
    /// for the decision's count of multiply-adds. Each row says how many
    /// times the fastest floor of its precision it took.
    /// DPX_KERNEL=portable|avx2|avxvnni|avx512vnni|amx|neon|dotprod|i8mm forces the
    /// native kernels' path.
    Bench(bench::Args),
    /// Time the IPC of a control loop against a served bundle.
    ///
    /// Starts `dpx-edge serve` on the bundle and a Unix-domain-socket echo
    /// process, then runs a loop at --rate for --seconds: each period one
    /// decision over iceoryx2 (deadline: the period) and one socket round
    /// trip of the same sizes. Reports the round trip minus the server's
    /// compute time (p50, p99, p99.9, max), lost answers (none within one
    /// second), late ones (after the period; very late: after ten periods)
    /// and the socket's round trip.
    BenchIpc(bench_ipc::Args),
    /// The socket peer of `bench-ipc` (not for direct use).
    #[command(hide = true)]
    UdsEcho {
        /// Socket path to listen on.
        #[arg(long)]
        path: std::path::PathBuf,
        /// SCHED_FIFO priority, as the loop's.
        #[arg(long, value_parser = dpx_host::realtime::parse_priority)]
        realtime: Option<u8>,
    },
}

fn main() -> std::process::ExitCode {
    let result = match Cli::parse().command {
        Command::Serve(args) => serve::command(&args),
        Command::Bench(args) => bench::command(&args),
        Command::BenchIpc(args) => bench_ipc::command(&args),
        Command::UdsEcho { path, realtime } => {
            bench_ipc::uds_echo(&path, realtime).map_err(Into::into)
        }
    };
    dpx_host::exit::report(result, "dpx-edge")
}
