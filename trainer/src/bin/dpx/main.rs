//! `dpx`: from an offline dataset to an exported, served, evaluated policy.
//! A thin front: each command is a module of its own over `dpx_trainer`.

mod args;
mod bench;
mod data;
mod diagnose;
mod eval;
mod export;
mod import;
mod parity;
mod quickstart;
mod train;

use clap::{Parser, Subcommand};

#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

#[derive(Parser)]
#[command(
    name = "dpx",
    version,
    about = "Decoupled policy extraction: a frozen flow-matching proposer samples N actions, a separately trained critic picks one"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Create or check OGBench-format datasets.
    #[command(subcommand)]
    Data(data::Command),
    /// Train the proposer or a critic.
    ///
    /// A run writes its whole state beside each checkpoint. Started again
    /// with the same settings and dataset into the same --out, a run
    /// stopped after a checkpoint resumes there and ends as it would have
    /// without the stop (fused backend; a candle run starts over).
    #[command(subcommand)]
    Train(train::Command),
    /// Write a bundle (manifest, ONNX, native weights) from two checkpoints.
    Export(export::Args),
    /// Take a critic trained elsewhere (another framework's weights, as
    /// JSON in dpx's layout) into a checkpoint that `dpx export` bundles.
    Import(import::Args),
    /// Run the evaluation tasks of a built-in environment with a bundle.
    Eval(eval::Args),
    /// Compare every backend on the same contexts and candidate noise.
    ///
    /// Backends: host-f32 (the trainer's networks in candle, the reference),
    /// native-f32, native-int8, tract-f32, tract-int8 (int8 ones when the
    /// bundle has int8 files). For every pair: identical-pick rate, largest
    /// action and value differences where the picks agree, and the mean
    /// regret (the host critic's value of the first one's action minus its
    /// value of the second one's). Split rows compare host-f32 with a uniform
    /// pick among its candidates (`random-pick`, the regret of no critic),
    /// an int8 proposer and f32 critic (`int8-proposer`) and the other way
    /// round (`int8-critic`), to show whose quantization moves the picks. Then
    /// success in the built-in environment, native f32 and native int8 on
    /// the same episodes.
    Parity(parity::Args),
    /// Measure dpx against reference implementations.
    #[command(subcommand)]
    Bench(bench::Command),
    /// Diagnose trained policies: where their actions fall against BC's.
    #[command(subcommand)]
    Diagnose(diagnose::Command),
    /// Dataset -> proposer + critic -> bundle -> dpx-edge over iceoryx2 -> evaluation table.
    Quickstart(Box<quickstart::Args>),
}

fn main() -> std::process::ExitCode {
    dpx_trainer::single_threaded_math();
    let result = match Cli::parse().command {
        Command::Data(c) => data::run(c),
        Command::Train(c) => train::run(c),
        Command::Export(a) => export::run(a),
        Command::Import(a) => import::run(a),
        Command::Eval(a) => eval::run(a),
        Command::Parity(a) => parity::run(a),
        Command::Bench(c) => bench::run(c),
        Command::Diagnose(c) => diagnose::run(c),
        Command::Quickstart(a) => quickstart::run(*a),
    };
    dpx_host::exit::report(result, "dpx")
}
