//! `dpx`: from an offline dataset to an exported, served, evaluated policy.

use anyhow::{Context, Result};
use clap::{Args, Parser, Subcommand, ValueEnum};
use dpx_edge::bundle::Bundle;
use dpx_edge::bundle::EdgeBackend;
use dpx_edge::kernel::Isa;
use dpx_edge::MemberCombine;
use dpx_shared::CriticKind;
use dpx_shared::Selection;
use dpx_trainer::bench;
use dpx_trainer::data::gen::{generate, GenConfig};
use dpx_trainer::data::Dataset;
use dpx_trainer::env::PointMaze;
use dpx_trainer::eval::{evaluate, EvalConfig, IpcDecider, LocalDecider};
use dpx_trainer::export::{export, ExportOptions, Int8Calibration, CALIBRATION_CONTEXTS};
use dpx_trainer::learn;
use dpx_trainer::parity;
use dpx_trainer::quickstart::{self, QuickstartConfig};
use dpx_trainer::train::engine::{Backend, Engine, Precision};
use dpx_trainer::train::loss::TransitiveLoss;
use dpx_trainer::train::Checkpoint;
use dpx_trainer::train::{self, critic::CriticConfig, DataSource, LrSchedule, RunConfig};
use std::path::PathBuf;

#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

#[derive(Parser)]
#[command(name = "dpx", version, about = "Decoupled policy extraction: a frozen flow-matching proposer samples N actions, a separately trained critic picks one", long_about = None)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Create or check OGBench-format datasets.
    #[command(subcommand)]
    Data(DataCmd),
    /// Train the proposer or a critic.
    #[command(subcommand)]
    Train(TrainCmd),
    /// Write a bundle (manifest, ONNX, native weights) from two checkpoints.
    Export {
        /// Proposer checkpoint or run directory.
        #[arg(long, required_unless_present = "synth")]
        proposer: Option<PathBuf>,
        /// Critic checkpoint or run directory.
        #[arg(long, required_unless_present = "synth")]
        critic: Option<PathBuf>,
        /// Write an untrained bundle of this size instead, f32 and int8
        /// (calibrated on standard-normal contexts): `paper` (for `dpx-edge
        /// bench --bundle`) or `tiny` (the fuzz targets' seed).
        #[arg(long, value_enum, conflicts_with_all = ["proposer", "critic", "quant", "data"])]
        synth: Option<SynthArg>,
        /// Output bundle folder.
        #[arg(long)]
        out: PathBuf,
        /// Environment name recorded in the manifest.
        #[arg(long, default_value = "pointmaze-medium")]
        env: String,
        /// Default number of candidates N.
        #[arg(long, default_value_t = 16)]
        n: u32,
        /// Euler steps K of the flow.
        #[arg(long, default_value_t = dpx_shared::DEFAULT_FLOW_STEPS)]
        flow_steps: u32,
        /// Seed of the candidate noise.
        #[arg(long, default_value_t = 0)]
        noise_seed: u64,
        /// Also write int8 models (ONNX with integer matmuls, native int8
        /// weights), activation scales calibrated on contexts from --data.
        #[arg(long, value_enum)]
        quant: Option<QuantArg>,
        /// The training dataset, to calibrate int8 activation scales on
        /// (required with --quant; must be the checkpoints' dataset).
        #[arg(long, required_if_eq("quant", "int8"))]
        data: Option<PathBuf>,
        /// Calibration contexts drawn from --data.
        #[arg(long, default_value_t = CALIBRATION_CONTEXTS)]
        calibration_contexts: usize,
    },
    /// Run the evaluation tasks of a built-in environment with a bundle.
    Eval {
        /// Bundle folder (not needed with --via).
        #[arg(long, required_unless_present = "via")]
        bundle: Option<PathBuf>,
        /// Ask a running `dpx-edge serve` instead: `ipc:NAME`.
        #[arg(long)]
        via: Option<String>,
        /// Backend when running the bundle in this process.
        #[arg(long, value_parser = dpx_edge::cli::backend(), default_value = "native-f32")]
        backend: EdgeBackend,
        /// Built-in environment.
        #[arg(long, default_value = "pointmaze-medium")]
        env: String,
        /// Candidates per decision (1 = plain BC).
        #[arg(long, default_value_t = 16)]
        n: usize,
        /// How to pick among the candidates.
        #[arg(long, value_enum, default_value_t = SelectArg::Critic)]
        select: SelectArg,
        /// How a candidate's value is made of the critic members' values
        /// (in this process only; a served bundle uses min).
        #[arg(long, value_parser = dpx_edge::cli::member_combine(), default_value = "min")]
        members: MemberCombine,
        /// Episodes per task.
        #[arg(long, default_value_t = 20)]
        episodes: usize,
        /// Seed of starts, goals and noise.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Print JSON.
        #[arg(long)]
        json: bool,
    },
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
    Parity {
        /// Bundle folder.
        #[arg(long)]
        bundle: PathBuf,
        /// Contexts (observation, goal) to compare on.
        #[arg(long, default_value_t = 1000)]
        contexts: usize,
        /// Dataset to draw contexts from (default: a generated navigate
        /// dataset of 20 episodes in the bundle's environment).
        #[arg(long)]
        data: Option<PathBuf>,
        /// Candidates per decision.
        #[arg(long, default_value_t = 16)]
        n: usize,
        /// Episodes per task for the success comparison (0 skips it).
        #[arg(long, default_value_t = 20)]
        episodes: usize,
        /// Seed of the contexts and episodes.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Print JSON.
        #[arg(long)]
        json: bool,
    },
    /// Measure dpx against reference implementations.
    #[command(subcommand)]
    Bench(BenchCmd),
    /// Dataset -> proposer + critic -> bundle -> dpx-edge over iceoryx2 -> evaluation table.
    Quickstart {
        /// Output folder (data, runs, bundle, summary.json).
        #[arg(long, default_value = "runs/quickstart")]
        out: PathBuf,
        /// Built-in environment.
        #[arg(long, default_value = "pointmaze-medium")]
        env: String,
        /// Dataset episodes (1001 rows each) to generate.
        #[arg(long, default_value_t = 1000)]
        episodes: usize,
        /// Train on this OGBench-format navigate dataset of the maze instead
        /// of generating one (e.g. from scripts/gen_ogbench_pointmaze.py).
        #[arg(long)]
        data: Option<PathBuf>,
        /// Proposer steps [default: 100000].
        #[arg(long)]
        proposer_steps: Option<u64>,
        /// Proposer hidden widths [default: 256,256,256].
        #[arg(long, value_delimiter = ',')]
        proposer_hidden: Option<Vec<usize>>,
        /// Critic steps [default: 75000 with bf16 matmuls (`--precision
        /// bf16`, or `auto` on a CPU with AMX or AVX-512 BF16), else 64000].
        #[arg(long)]
        critic_steps: Option<u64>,
        /// Critic hidden widths [default: 512,512,512 with bf16 matmuls,
        /// else 256,256,256].
        #[arg(long, value_delimiter = ',')]
        critic_hidden: Option<Vec<usize>>,
        /// Which critic.
        #[arg(long, value_enum, default_value_t = CriticArg::Transitive)]
        critic: CriticArg,
        /// Polyak rate of the critic's target networks.
        #[arg(long, default_value_t = QUICK_TAU)]
        tau: f64,
        /// Critic goal mixture: current,geometric,trajectory,random shares
        /// [default: 0,0.3,0.3,0.4 in f32, 0,0.5,0.5,0 with bf16 matmuls].
        #[arg(long, value_delimiter = ',')]
        critic_goals: Option<Vec<f64>>,
        /// Critic's first-layer initial width against Glorot's, biases
        /// spread to match (1 = plain Glorot).
        #[arg(long, default_value_t = QUICK_CRITIC_FIRST_LAYER_SCALE)]
        critic_first_layer_scale: f64,
        /// Transitive critic's loss (see `dpx train critic --help`)
        /// [default: log-distance in f32, bce with bf16 matmuls].
        #[arg(long, value_enum)]
        critic_transitive_loss: Option<TransitiveLossArg>,
        /// Transitive critic's share of rows stitched through a midpoint
        /// anywhere in the dataset (see `dpx train critic --help`).
        #[arg(long, default_value_t = 0.0)]
        critic_stitch: f64,
        /// Critic's random goals: the nearest to the start of this many
        /// random rows (see `dpx train critic --help`) [default: 16 in f32,
        /// 1 with bf16 matmuls, whose mixture has no random goals].
        #[arg(long)]
        critic_random_goal_candidates: Option<usize>,
        /// Critic's Adam learning rate, the proposer's staying at 3e-4
        /// [default: 6e-4 in f32, 3e-4 with bf16 matmuls].
        #[arg(long)]
        critic_lr: Option<f64>,
        /// Critic's learning-rate schedule.
        #[arg(long, value_enum, default_value_t = LrScheduleArg::Constant)]
        critic_lr_schedule: LrScheduleArg,
        /// Candidates for random selection and reranking.
        #[arg(long, default_value_t = 16)]
        n: usize,
        /// Evaluation episodes per task.
        #[arg(long, default_value_t = 20)]
        eval_episodes: usize,
        /// Parity contexts.
        #[arg(long, default_value_t = 1000)]
        parity_contexts: usize,
        /// Seed.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        #[command(flatten)]
        engine: EngineArgs,
        /// Print the summary as JSON.
        #[arg(long)]
        json: bool,
    },
}

// The quickstart's training budget (see README: "Quickstart"): about 15
// minutes on two threads, one per network, so it is sized by what this CPU's
// engine does in that time. The proposer is done well within it (BC success
// stops rising long before); the critic is the bottleneck. With bf16
// matmuls it gets a 3 x 512 network, which ranked the easy tasks right more
// steadily than 3 x 256 at any step count tried; in f32 on an AVX2 core a
// 3 x 512 critic makes about a ninth of the steps AMX bf16 makes, so it gets
// 3 x 256. Each budget's critic recipe is the one its README table
// measured: f32's (log-distance loss, twice the learning rate, two fifths
// random goals each the nearest of 16 rows to the start) came out of the
// variants in README "Critic settings" and was never run with bf16 matmuls.
struct QuickBudget {
    proposer_steps: u64,
    proposer_hidden: [usize; 3],
    critic_steps: u64,
    critic_hidden: [usize; 3],
    critic_goals: [f64; 4],
    critic_transitive_loss: TransitiveLoss,
    critic_lr: f64,
    critic_random_goal_candidates: usize,
}

impl QuickBudget {
    const BF16: Self = Self {
        proposer_steps: 100_000,
        proposer_hidden: [256; 3],
        critic_steps: 75_000,
        critic_hidden: [512; 3],
        critic_goals: HALF_GEOMETRIC_HALF_TRAJECTORY,
        critic_transitive_loss: TransitiveLoss::Bce,
        critic_lr: 3e-4,
        critic_random_goal_candidates: 1,
    };
    const F32: Self = Self {
        critic_steps: 64_000,
        critic_hidden: [256; 3],
        critic_goals: [0.0, 0.3, 0.3, 0.4],
        critic_transitive_loss: TransitiveLoss::LogDistance,
        critic_lr: 6e-4,
        critic_random_goal_candidates: 16,
        ..Self::BF16
    };

    fn for_engine(engine: &Engine) -> &'static Self {
        match (engine.backend, engine.precision) {
            (Backend::Fused, Precision::Bf16) => &Self::BF16,
            _ => &Self::F32,
        }
    }
}

const QUICK_TAU: f64 = 0.005;
// Half geometric, half uniform-trajectory goals: farther pairs than the
// method's geometric-only default, measured better for the far tasks with
// the cross-entropy critic (scripts/compare-critics.sh).
const HALF_GEOMETRIC_HALF_TRAJECTORY: [f64; 4] = [0.0, 0.5, 0.5, 0.0];
// Glorot's first layer: a wide one with spread biases (8) won on seed 0's
// data and lost badly on seed 1's (README: "Critic settings at the f32
// budget").
const QUICK_CRITIC_FIRST_LAYER_SCALE: f64 = CriticConfig::GLOROT_FIRST_LAYER;

#[derive(Clone, Copy, ValueEnum)]
enum QuantArg {
    /// Symmetric per-channel int8 weights, calibrated uint8 activations.
    Int8,
}

#[derive(Clone, Copy, ValueEnum)]
enum SelectArg {
    /// The critic's best candidate.
    Critic,
    /// A uniform pick (the control).
    Random,
}

#[derive(Subcommand)]
enum BenchCmd {
    /// Training steps per second, dpx beside PyTorch on the same steps.
    ///
    /// Every case (proposer, twin transitive, IQL and Q-learning critics) at
    /// every dims and width: dpx's real training step on CPU 0 and
    /// `scripts/torch_train_bench.py` (PyTorch, the same networks, losses,
    /// batch and Adam) on CPU 1, one thread each, timed over the same
    /// seconds. Without a Python that has torch, dpx alone.
    Train {
        /// Cases: proposer, critic-transitive, critic-iql, critic-q-learning.
        #[arg(
            long,
            value_enum,
            value_delimiter = ',',
            default_value = "proposer,critic-transitive,critic-iql,critic-q-learning"
        )]
        cases: Vec<CaseArg>,
        /// Dimensions: pointmaze (obs 2, goal 2, action 2), paper (29, 29, 8).
        #[arg(
            long,
            value_enum,
            value_delimiter = ',',
            default_value = "pointmaze,paper"
        )]
        dims: Vec<DimsArg>,
        /// Hidden widths (3 hidden layers each).
        #[arg(long, value_delimiter = ',', default_value = "256,512")]
        widths: Vec<usize>,
        /// Batch size.
        #[arg(long, default_value_t = 256)]
        batch: usize,
        /// Timed seconds per case.
        #[arg(long, default_value_t = 5.0)]
        seconds: f64,
        /// Untimed steps before each timed run.
        #[arg(long, default_value_t = 20)]
        warmup: u64,
        /// Python with torch for the reference (default: python3, skipped if it lacks torch).
        #[arg(long)]
        torch: Option<PathBuf>,
        /// The reference script.
        #[arg(long, default_value = "scripts/torch_train_bench.py")]
        torch_script: PathBuf,
        /// Measure dpx alone.
        #[arg(long)]
        no_torch: bool,
        #[command(flatten)]
        engine: EngineArgs,
        /// Print JSON: {"results": [{"case", "dims", "width", "batch", "steps_per_s", ...}]}.
        #[arg(long)]
        json: bool,
    },
    /// The method's claim in OGBench's MuJoCo environments, through `dpx-edge serve`.
    ///
    /// Per seed: trains the proposer and each critic (the Q-learning one
    /// through that proposer), two at a time; then evaluates BC (N = 1),
    /// random among --random-n, every critic's N sweep at its last
    /// checkpoint (--sweep-episodes per task), and each critic at its best N
    /// at 80, 90 and 100% of its training (--episodes per task), every
    /// decision asked of a `dpx-edge serve` process by
    /// python/ogbench_eval.py, two evaluations at a time. Finished trainings
    /// and evaluations are kept in --out and not run again, so an
    /// interrupted run resumes; a seed whose evaluations are all on file is
    /// not trained at all. Writes OUT/results.json, OUT/n-sweep.png
    /// (success against N) and OUT/training.png (each network's loss).
    Learn {
        /// OGBench environment (e.g. pointmaze-medium-navigate-v0,
        /// cube-single-play-v0, puzzle-3x3-play-v0).
        #[arg(long)]
        env: String,
        /// OGBench-format dataset of that environment (scripts/gen_ogbench_*.py).
        #[arg(long)]
        data: PathBuf,
        /// Output folder (a folder per seed, results.json, the plots).
        #[arg(long)]
        out: PathBuf,
        /// Seeds.
        #[arg(long, value_delimiter = ',', default_value = "0")]
        seeds: Vec<u64>,
        /// Critics.
        #[arg(
            long,
            value_enum,
            value_delimiter = ',',
            default_value = "transitive,iql,q-learning"
        )]
        critics: Vec<CriticArg>,
        /// N of the sweep.
        #[arg(long, value_delimiter = ',', default_value = "1,2,4,8,16,32")]
        n: Vec<usize>,
        /// N of random selection.
        #[arg(long, default_value_t = 16)]
        random_n: usize,
        /// Proposer steps.
        #[arg(long, default_value_t = 100_000)]
        proposer_steps: u64,
        /// Proposer hidden widths.
        #[arg(long, value_delimiter = ',', default_value = "256,256,256")]
        proposer_hidden: Vec<usize>,
        /// Critic steps, each a multiple of 10: a count for every critic,
        /// KIND=COUNT for one (e.g. 32000,transitive=128000).
        #[arg(long, value_delimiter = ',', default_value = "32000")]
        critic_steps: Vec<String>,
        /// Critic hidden widths.
        #[arg(long, value_delimiter = ',', default_value = "256,256,256")]
        critic_hidden: Vec<usize>,
        /// Q-learning: proposer candidates K' per next state in the backup
        /// (each costs a target-critic row per training row).
        #[arg(long, default_value_t = CriticConfig::BACKUP_CANDIDATES)]
        backup_candidates: usize,
        /// The transitive critic's loss (see `dpx train critic --help`).
        #[arg(long, value_enum, default_value_t = TransitiveLossArg::Bce)]
        transitive_loss: TransitiveLossArg,
        /// Episodes per task of BC, random and the table's rows.
        #[arg(long, default_value_t = 20)]
        episodes: usize,
        /// Episodes per task of the N sweep.
        #[arg(long, default_value_t = 10)]
        sweep_episodes: usize,
        /// A Python with ogbench, mujoco and the iceoryx2 wheel (the
        /// README's test command makes one in .venv).
        #[arg(long, env = "DPX_PYTHON", default_value = "python3")]
        python: PathBuf,
        /// The evaluation client.
        #[arg(long, default_value = "python/ogbench_eval.py")]
        eval_script: PathBuf,
        #[command(flatten)]
        engine: EngineArgs,
        /// Print results.json's content on stdout.
        #[arg(long)]
        json: bool,
    },
}

#[derive(Clone, Copy, ValueEnum)]
enum CaseArg {
    /// The flow-matching proposer.
    Proposer,
    /// Twin transitive critic.
    CriticTransitive,
    /// Twin IQL critic and value network.
    CriticIql,
    /// Twin Q-learning critic, backed up through banked proposer candidates.
    CriticQLearning,
}

#[derive(Clone, Copy, ValueEnum)]
enum DimsArg {
    /// obs 2, goal 2, action 2.
    Pointmaze,
    /// obs 29, goal 29, action 8.
    Paper,
}

#[derive(Subcommand)]
enum DataCmd {
    /// Generate a navigate dataset in a built-in maze (OGBench's protocol).
    Gen {
        /// Built-in environment.
        #[arg(long, default_value = "pointmaze-medium")]
        env: String,
        /// Episodes to record.
        #[arg(long, default_value_t = 1000)]
        episodes: usize,
        /// Rows per episode.
        #[arg(long, default_value_t = 1001)]
        episode_len: usize,
        /// Standard deviation of the action noise.
        #[arg(long, default_value_t = 0.5)]
        noise: f64,
        /// Seed.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Output `.npz` file.
        #[arg(long)]
        out: PathBuf,
    },
    /// Print rows, episodes, dims and problems of a dataset.
    Inspect {
        /// The `.npz` file.
        file: PathBuf,
        /// Print JSON instead of text.
        #[arg(long)]
        json: bool,
    },
}

#[derive(Clone, Copy, ValueEnum)]
enum BackendArg {
    /// dpx's fused CPU kernels (dpx-mlp): the fast one.
    Fused,
    /// candle, the reference implementation.
    Candle,
}

#[derive(Clone, Copy, ValueEnum)]
enum PrecisionArg {
    /// bf16 matmuls where the CPU has AMX or AVX-512 BF16, f32 elsewhere.
    Auto,
    /// f32 matmuls.
    F32,
    /// bf16 matmuls with f32 sums and f32 master weights (slow without AMX).
    Bf16,
}

/// How networks are trained.
#[derive(Args, Clone)]
struct EngineArgs {
    /// Training backend.
    #[arg(long, value_enum, default_value_t = BackendArg::Fused)]
    backend: BackendArg,
    /// Matmul precision of the fused backend (candle is f32). bf16 is not
    /// the default until it is shown to learn as well as f32.
    #[arg(long, value_enum, default_value_t = PrecisionArg::F32)]
    precision: PrecisionArg,
}

impl EngineArgs {
    fn engine(&self) -> Engine {
        let auto = Engine::fastest_for_this_cpu();
        match self.backend {
            BackendArg::Candle => Engine::CANDLE,
            BackendArg::Fused => Engine {
                backend: Backend::Fused,
                precision: match self.precision {
                    PrecisionArg::Auto => auto.precision,
                    PrecisionArg::F32 => Precision::F32,
                    PrecisionArg::Bf16 => Precision::Bf16,
                },
            },
        }
    }
}

#[derive(Args, Clone)]
struct RunArgs {
    /// Dataset (`.npz`, OGBench format).
    #[arg(long)]
    data: PathBuf,
    /// Run directory (config, metrics.jsonl, checkpoints).
    #[arg(long)]
    out: PathBuf,
    /// Gradient steps.
    #[arg(long)]
    steps: Option<u64>,
    /// Batch size.
    #[arg(long, default_value_t = 256)]
    batch: usize,
    /// Adam learning rate.
    #[arg(long, default_value_t = 3e-4)]
    lr: f64,
    /// How the learning rate moves over the steps.
    #[arg(long, value_enum, default_value_t = LrScheduleArg::Constant)]
    lr_schedule: LrScheduleArg,
    /// Hidden widths, comma separated.
    #[arg(long, value_delimiter = ',', default_value = "256,256,256")]
    hidden: Vec<usize>,
    /// Seed.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Discount.
    #[arg(long, default_value_t = 0.99)]
    gamma: f64,
    /// Polyak rate of the target networks.
    #[arg(long, default_value_t = 0.005)]
    tau: f64,
    /// Checkpoint every this many steps.
    #[arg(long, default_value_t = 10_000)]
    checkpoint_every: u64,
    #[command(flatten)]
    engine: EngineArgs,
}

impl RunArgs {
    fn config(&self, default_steps: u64) -> RunConfig {
        RunConfig {
            steps: self.steps.unwrap_or(default_steps),
            batch: self.batch,
            lr: self.lr,
            lr_schedule: self.lr_schedule.into(),
            hidden: self.hidden.clone(),
            seed: self.seed,
            gamma: self.gamma,
            tau: self.tau,
            checkpoint_every: self.checkpoint_every,
            engine: self.engine.engine(),
        }
    }
}

#[derive(Clone, Copy, ValueEnum)]
enum SynthArg {
    /// The paper's size: 3 x 512 proposer and twin critic, obs 29 + goal
    /// 29, action 8, K = 10.
    Paper,
    /// Obs 2 + goal 2, action 2, one hidden layer of 8: files of a few kB.
    Tiny,
}

#[derive(Clone, Copy, ValueEnum)]
enum LrScheduleArg {
    /// The same rate at every step.
    Constant,
    /// Half a cosine from the rate down to zero at the last step.
    Cosine,
}

impl From<LrScheduleArg> for LrSchedule {
    fn from(s: LrScheduleArg) -> Self {
        match s {
            LrScheduleArg::Constant => Self::Constant,
            LrScheduleArg::Cosine => Self::Cosine,
        }
    }
}

#[derive(Clone, Copy, ValueEnum)]
enum TransitiveLossArg {
    /// TRL's binary cross-entropy against gamma^d.
    Bce,
    /// Squared error of log Q against log gamma^d.
    LogDistance,
}

impl From<TransitiveLossArg> for TransitiveLoss {
    fn from(l: TransitiveLossArg) -> Self {
        match l {
            TransitiveLossArg::Bce => TransitiveLoss::Bce,
            TransitiveLossArg::LogDistance => TransitiveLoss::LogDistance,
        }
    }
}

#[derive(Clone, Copy, ValueEnum)]
enum CriticArg {
    /// Transitive RL (long horizons without long bootstrap chains).
    Transitive,
    /// Implicit Q-learning.
    Iql,
    /// Q-learning, backed up through the frozen proposer's candidates.
    QLearning,
}

impl From<CriticArg> for CriticKind {
    fn from(c: CriticArg) -> Self {
        match c {
            CriticArg::Transitive => CriticKind::Transitive,
            CriticArg::Iql => CriticKind::Iql,
            CriticArg::QLearning => CriticKind::QLearning,
        }
    }
}

#[derive(Subcommand)]
enum TrainCmd {
    /// Train the flow-matching proposer (behavior cloning).
    Proposer {
        #[command(flatten)]
        run: RunArgs,
    },
    /// Train a critic, separately from the proposer.
    Critic {
        #[command(flatten)]
        run: RunArgs,
        /// Which critic.
        #[arg(long, value_enum, default_value_t = CriticArg::Transitive)]
        kind: CriticArg,
        /// Goal mixture: current,geometric,trajectory,random shares
        /// (default: 0,1,0,0 for transitive, 0.2,0.5,0,0.3 for IQL and Q-learning).
        /// The transitive critic backs a random goal up one step, as no
        /// midpoint on the start's trajectory leads to it.
        #[arg(long, value_delimiter = ',')]
        goals: Option<Vec<f64>>,
        /// Transitive critic: exponent lambda of the (1 / (1 + d))^lambda weight.
        #[arg(long)]
        distance_lambda: Option<f64>,
        /// Transitive critic: share of rows whose midpoint is any dataset
        /// row, joining two trajectories. Such a row only ever shortens
        /// the distance (a poor midpoint, most of them, leaves it alone).
        #[arg(long, default_value_t = 0.0)]
        stitch: f64,
        /// A random goal (the --goals mixture's last share) is the nearest
        /// to the start of this many random rows: close, but maybe across
        /// a wall. 1 draws a plain random row.
        #[arg(long, default_value_t = 1)]
        random_goal_candidates: usize,
        /// Transitive critic: what its fit to the target measures. bce is
        /// TRL's; log-distance weighs every step of distance the same, so
        /// far pairs are told apart as well as near ones.
        #[arg(long, value_enum, default_value_t = TransitiveLossArg::Bce)]
        transitive_loss: TransitiveLossArg,
        /// Expectile (transitive: upward weight; IQL: V expectile).
        #[arg(long)]
        expectile: Option<f64>,
        /// Critic members; decisions use the minimum over them (1 to 4).
        #[arg(long, default_value_t = 2)]
        ensemble: usize,
        /// First-layer initial width against Glorot's, with biases spread to
        /// match: > 1 starts a critic on raw coordinates with bends all over
        /// the input range (1 = plain Glorot, which did better over seeds).
        #[arg(long, default_value_t = CriticConfig::GLOROT_FIRST_LAYER)]
        first_layer_scale: f64,
        /// Q-learning: the frozen proposer's checkpoint or run directory;
        /// the backup's max over next actions runs over its candidates.
        #[arg(long, required_if_eq("kind", "q-learning"))]
        proposer: Option<PathBuf>,
        /// Q-learning: proposer candidates K' per next state. Each costs a
        /// target-critic row per training row; K' = 1 evaluates BC itself.
        #[arg(long, default_value_t = CriticConfig::BACKUP_CANDIDATES)]
        backup_candidates: usize,
    },
}

fn main() -> Result<()> {
    dpx_trainer::single_threaded_math();
    match Cli::parse().command {
        Command::Data(DataCmd::Gen {
            env,
            episodes,
            episode_len,
            noise,
            seed,
            out,
        }) => {
            let maze = PointMaze::new(&env).with_context(|| {
                format!(
                    "unknown environment '{env}' (built in: {})",
                    dpx_trainer::env::MAZE_NAMES.join(", ")
                )
            })?;
            let bar = indicatif::ProgressBar::new(episodes as u64);
            let data = generate(
                &maze,
                &GenConfig {
                    episodes,
                    episode_len,
                    noise,
                    seed,
                },
                || bar.inc(1),
            );
            bar.finish_and_clear();
            data.save(&out)
                .with_context(|| format!("writing {}", out.display()))?;
            eprintln!(
                "wrote {} ({} rows, {} episodes)",
                out.display(),
                data.rows(),
                episodes
            );
        }
        Command::Data(DataCmd::Inspect { file, json }) => {
            let data = Dataset::load(&file)?;
            let s = data.summary(&file);
            if json {
                println!("{}", serde_json::to_string_pretty(&s)?);
            } else {
                println!(
                    "{}: {} rows, {} episodes (length {}..={}), {} transitions",
                    s.path, s.rows, s.episodes, s.episode_len[0], s.episode_len[1], s.transitions
                );
                println!(
                    "obs dim {}, action dim {}, {:.1}% of action entries at +-1",
                    s.obs_dim,
                    s.action_dim,
                    100.0 * s.action_clip_fraction
                );
                for (k, r) in s.obs_range.iter().enumerate() {
                    println!("  obs[{k}] in [{:.3}, {:.3}]", r[0], r[1]);
                }
                for w in &s.warnings {
                    println!("warning: {w}");
                }
            }
        }
        Command::Train(TrainCmd::Proposer { run }) => {
            let data = Dataset::load(&run.data)?;
            let src = DataSource::of(&run.data)?;
            train::proposer::train(&data, &src, &run.config(50_000), &run.out, None)?;
        }
        Command::Train(TrainCmd::Critic {
            run,
            kind,
            goals,
            distance_lambda,
            stitch,
            random_goal_candidates,
            transitive_loss,
            expectile,
            ensemble,
            first_layer_scale,
            proposer,
            backup_candidates,
        }) => {
            let data = Dataset::load(&run.data)?;
            let src = DataSource::of(&run.data)?;
            let mut ccfg = CriticConfig::default_for(kind.into());
            if let Some(g) = goals {
                ccfg.goals = g.try_into().map_err(|g: Vec<f64>| {
                    anyhow::anyhow!("--goals takes 4 shares, got {}", g.len())
                })?;
            }
            ccfg.distance_lambda = distance_lambda.unwrap_or(ccfg.distance_lambda);
            ccfg.stitch = stitch;
            ccfg.random_goal_candidates = random_goal_candidates;
            ccfg.transitive_loss = transitive_loss.into();
            ccfg.expectile = expectile.unwrap_or(ccfg.expectile);
            ccfg.ensemble = ensemble;
            ccfg.first_layer_scale = first_layer_scale;
            ccfg.backup_candidates = backup_candidates;
            let proposer = match &proposer {
                Some(path) => Some(Checkpoint::load(path)?),
                None => None,
            };
            let cfg = run.config(50_000);
            train::critic::train(&data, &src, &cfg, &ccfg, proposer.as_ref(), &run.out, None)?;
        }
        Command::Export {
            synth: Some(size),
            out,
            noise_seed,
            ..
        } => {
            use dpx_trainer::export::synth;
            let m = match size {
                SynthArg::Paper => synth::synth_paper(&out, noise_seed)?,
                SynthArg::Tiny => synth::synth_tiny(&out, noise_seed)?,
            };
            eprintln!(
                "wrote untrained bundle {} (obs {}, action {}, hidden {:?}, N = {}, f32 + int8)",
                out.display(),
                m.obs_dim,
                m.action_dim,
                m.proposer
                    .layers()
                    .filter(|l| l.hidden)
                    .map(|l| l.output)
                    .collect::<Vec<_>>(),
                m.default_n
            );
        }
        Command::Export {
            proposer: Some(proposer),
            critic: Some(critic),
            out,
            env,
            n,
            flow_steps,
            noise_seed,
            quant,
            data,
            calibration_contexts,
            synth: None,
        } => {
            let (p, c) = (Checkpoint::load(&proposer)?, Checkpoint::load(&critic)?);
            let calibration = match (quant, data) {
                (Some(QuantArg::Int8), Some(path)) => Some(Int8Calibration::from_dataset(
                    &Dataset::load(&path)?,
                    &DataSource::of(&path)?,
                    &p,
                    calibration_contexts,
                    noise_seed,
                )?),
                _ => None,
            };
            let m = export(
                &p,
                &c,
                &ExportOptions {
                    env,
                    default_n: n,
                    flow_steps,
                    noise_seed,
                },
                calibration.as_ref(),
                &out,
            )?;
            eprintln!(
                "wrote bundle {} ({:?} critic, N = {}, K = {}{})",
                out.display(),
                m.critic.kind,
                m.default_n,
                m.flow_steps,
                if m.int8.is_some() {
                    ", f32 + int8"
                } else {
                    ", f32"
                }
            );
        }
        Command::Export { .. } => anyhow::bail!("give --proposer and --critic, or --synth paper"),
        Command::Eval {
            bundle,
            via,
            backend,
            env,
            n,
            select,
            members,
            episodes,
            seed,
            json,
        } => {
            let maze =
                PointMaze::new(&env).with_context(|| format!("unknown environment '{env}'"))?;
            let select = match select {
                SelectArg::Critic => Selection::Critic,
                SelectArg::Random => Selection::Random,
            };
            let cfg = EvalConfig {
                episodes,
                tasks: (1..=5).collect(),
                seed,
            };
            let bar = indicatif::ProgressBar::new((episodes * 5) as u64);
            let result = match (via, bundle) {
                (Some(via), _) => {
                    let name = via
                        .strip_prefix("ipc:")
                        .with_context(|| format!("--via takes ipc:NAME, not '{via}'"))?;
                    if members != MemberCombine::Min {
                        anyhow::bail!("--members applies in this process only: give --bundle");
                    }
                    let mut d = IpcDecider::connect(name)?;
                    evaluate(&maze, &mut d, n, select, &cfg, || bar.inc(1))?
                }
                (None, Some(dir)) => {
                    let b = Bundle::load(&dir)?;
                    let backend = backend.build(&b, Isa::detect())?;
                    let mut d =
                        LocalDecider::new(&b.manifest, backend)?.with_member_combine(members);
                    evaluate(&maze, &mut d, n, select, &cfg, || bar.inc(1))?
                }
                (None, None) => unreachable!("clap requires --bundle without --via"),
            };
            bar.finish_and_clear();
            if json {
                println!("{}", serde_json::to_string_pretty(&result)?);
            } else {
                println!(
                    "{env}: success {:.1}% over {} episodes (per task: {:?}), mean {:.0} steps",
                    100.0 * result.success,
                    result.episodes,
                    result.per_task,
                    result.mean_steps
                );
                print!("{}", result.failures(&cfg.tasks));
            }
        }
        Command::Parity {
            bundle,
            contexts,
            data,
            n,
            episodes,
            seed,
            json,
        } => parity_command(&bundle, contexts, data, n, episodes, seed, json)?,
        Command::Bench(BenchCmd::Learn {
            env,
            data,
            out,
            seeds,
            critics,
            n,
            random_n,
            proposer_steps,
            proposer_hidden,
            critic_steps,
            critic_hidden,
            backup_candidates,
            transitive_loss,
            episodes,
            sweep_episodes,
            python,
            eval_script,
            engine,
            json,
        }) => {
            let engine = engine.engine();
            let run = |steps, hidden: Vec<usize>| RunConfig {
                steps,
                batch: 256,
                lr: 3e-4,
                lr_schedule: LrSchedule::Constant,
                hidden,
                seed: 0,
                gamma: 0.99,
                tau: QUICK_TAU,
                checkpoint_every: 10_000,
                engine,
            };
            let critics = critics
                .into_iter()
                .map(|c| {
                    let mut cfg = CriticConfig::default_for(c.into());
                    cfg.backup_candidates = backup_candidates;
                    if cfg.kind == CriticKind::Transitive {
                        // The quickstart's mixture, which measured better than the method's default.
                        cfg.goals = HALF_GEOMETRIC_HALF_TRAJECTORY;
                        cfg.transitive_loss = transitive_loss.into();
                    }
                    Ok(learn::LearnCritic {
                        steps: learn::steps_of(&critic_steps, cfg.kind)?,
                        config: cfg,
                    })
                })
                .collect::<Result<Vec<_>>>()?;
            let cfg = learn::LearnConfig {
                env,
                data,
                out,
                seeds,
                critics,
                ns: n,
                random_n,
                proposer: run(proposer_steps, proposer_hidden),
                // Each critic's steps replace these.
                critic: run(0, critic_hidden),
                episodes,
                sweep_episodes,
                edge_bin: quickstart::edge_binary_beside_self(),
                python,
                eval_script,
            };
            let r = learn::run(&cfg)?;
            if json {
                println!("{}", serde_json::to_string_pretty(&r)?);
            } else {
                println!("{}", learn::table(&r));
            }
        }
        Command::Bench(BenchCmd::Train {
            cases,
            dims,
            widths,
            batch,
            seconds,
            warmup,
            torch,
            torch_script,
            no_torch,
            engine,
            json,
        }) => {
            let torch = match (no_torch, torch) {
                (true, _) => None,
                (false, Some(python)) => Some(bench::TorchReference {
                    python,
                    script: torch_script,
                }),
                (false, None) => {
                    let has_torch = std::process::Command::new("python3")
                        .args(["-c", "import torch"])
                        .stderr(std::process::Stdio::null())
                        .status()
                        .is_ok_and(|s| s.success());
                    if !has_torch {
                        eprintln!("python3 has no torch: measuring dpx alone (--torch PYTHON names one that has it)");
                    }
                    has_torch.then(|| bench::TorchReference {
                        python: "python3".into(),
                        script: torch_script,
                    })
                }
            };
            let cfg = bench::BenchConfig {
                cases: cases
                    .iter()
                    .map(|c| match c {
                        CaseArg::Proposer => bench::Case::Proposer,
                        CaseArg::CriticTransitive => bench::Case::CriticTransitive,
                        CaseArg::CriticIql => bench::Case::CriticIql,
                        CaseArg::CriticQLearning => bench::Case::CriticQLearning,
                    })
                    .collect(),
                dims: dims
                    .iter()
                    .map(|d| match d {
                        DimsArg::Pointmaze => bench::Dims::Pointmaze,
                        DimsArg::Paper => bench::Dims::Paper,
                    })
                    .collect(),
                widths,
                batch,
                seconds,
                warmup,
                engine: engine.engine(),
                torch,
            };
            if !json {
                println!("dpx: {}", cfg.engine.describe());
                println!(
                    "{:<18} {:<9} {:>5} {:>5} {:>10} {:>10} {:>7}",
                    "case", "dims", "width", "batch", "dpx/s", "torch/s", "ratio"
                );
            }
            let report = bench::run(&cfg, |r| {
                if !json {
                    let opt = |v: Option<f64>, p: usize| {
                        v.map_or("-".to_string(), |v| format!("{v:.prec$}", prec = p))
                    };
                    println!(
                        "{:<18} {:<9} {:>5} {:>5} {:>10.1} {:>10} {:>7}",
                        r.case.name(),
                        r.dims.name(),
                        r.width,
                        r.batch,
                        r.steps_per_s,
                        opt(r.torch_steps_per_s, 1),
                        opt(r.speedup, 2)
                    );
                }
            })?;
            if json {
                println!("{}", serde_json::to_string_pretty(&report)?);
            } else if let Some(v) = &report.torch {
                println!("PyTorch {v}, one thread each, side by side");
            }
        }
        Command::Quickstart {
            out,
            env,
            episodes,
            data,
            proposer_steps,
            proposer_hidden,
            critic_steps,
            critic_hidden,
            critic,
            tau,
            critic_goals,
            critic_first_layer_scale,
            critic_transitive_loss,
            critic_stitch,
            critic_random_goal_candidates,
            critic_lr,
            critic_lr_schedule,
            n,
            eval_episodes,
            parity_contexts,
            seed,
            engine,
            json,
        } => {
            let engine = engine.engine();
            let budget = QuickBudget::for_engine(&engine);
            let mut critic_config = CriticConfig::default_for(critic.into());
            critic_config.goals = match critic_goals {
                Some(g) => g.try_into().map_err(|g: Vec<f64>| {
                    anyhow::anyhow!("--critic-goals takes 4 shares, got {}", g.len())
                })?,
                None => budget.critic_goals,
            };
            critic_config.first_layer_scale = critic_first_layer_scale;
            critic_config.transitive_loss =
                critic_transitive_loss.map_or(budget.critic_transitive_loss, Into::into);
            critic_config.stitch = critic_stitch;
            critic_config.random_goal_candidates =
                critic_random_goal_candidates.unwrap_or(budget.critic_random_goal_candidates);
            let run = |steps, hidden: Vec<usize>| RunConfig {
                steps,
                batch: 256,
                lr: 3e-4,
                lr_schedule: LrSchedule::Constant,
                hidden,
                seed,
                gamma: 0.99,
                tau,
                checkpoint_every: 10_000,
                engine,
            };
            let cfg = QuickstartConfig {
                out,
                env,
                episodes,
                data,
                proposer: run(
                    proposer_steps.unwrap_or(budget.proposer_steps),
                    proposer_hidden.unwrap_or(budget.proposer_hidden.to_vec()),
                ),
                critic: RunConfig {
                    lr: critic_lr.unwrap_or(budget.critic_lr),
                    lr_schedule: critic_lr_schedule.into(),
                    ..run(
                        critic_steps.unwrap_or(budget.critic_steps),
                        critic_hidden.unwrap_or(budget.critic_hidden.to_vec()),
                    )
                },
                critic_config,
                n,
                episodes_per_task: eval_episodes,
                parity_contexts,
                seed,
                edge_bin: quickstart::edge_binary_beside_self(),
            };
            let summary = quickstart::run(&cfg)?;
            if json {
                println!("{}", serde_json::to_string_pretty(&summary)?);
            } else {
                print!("{}", quickstart::table(&summary));
                eprintln!("wrote {}", cfg.out.join("summary.json").display());
            }
        }
    }
    Ok(())
}

fn parity_command(
    dir: &std::path::Path,
    contexts: usize,
    data: Option<PathBuf>,
    n: usize,
    episodes: usize,
    seed: u64,
    json: bool,
) -> Result<()> {
    let b = Bundle::load(dir).with_context(|| format!("loading bundle {}", dir.display()))?;
    let env = b.manifest.env.as_str();
    let maze = PointMaze::new(env)
        .with_context(|| format!("bundle environment '{env}' is not a built-in one"))?;
    let data = match data {
        Some(path) => Dataset::load(&path)?,
        None => generate(
            &maze,
            &GenConfig {
                episodes: 20,
                episode_len: 1001,
                noise: 0.5,
                seed,
            },
            || {},
        ),
    };
    let ctx = parity::sample_contexts(&data, contexts, seed);
    let isa = Isa::detect();
    let bar = indicatif::ProgressBar::new_spinner();
    let recorded = parity::record_backends(&b, &ctx, n, isa, |name| {
        bar.set_message(format!("deciding with {name}"));
        bar.tick();
    })?;
    bar.finish_and_clear();
    let success = if episodes > 0 {
        let cfg = EvalConfig {
            episodes,
            tasks: (1..=5).collect(),
            seed,
        };
        let runs = if b.has_int8() { 2 } else { 1 };
        let bar = indicatif::ProgressBar::new((runs * episodes * 5) as u64);
        let s = parity::success(&b, &maze, n, &cfg, isa, || bar.inc(1))?;
        bar.finish_and_clear();
        Some(s)
    } else {
        None
    };
    let report = parity::ParityReport::new(&b, n, isa, &recorded, success);
    if json {
        println!("{}", serde_json::to_string_pretty(&report)?);
        return Ok(());
    }
    println!(
        "{contexts} contexts, N = {n}, native int8 path {}",
        report.native_int8_path
    );
    println!(
        "{:<12} {:<20} {:>10} {:>16} {:>12} {:>12}",
        "a", "b", "same pick", "max action diff", "max Q diff", "regret"
    );
    for p in report.pairs.iter().chain(&report.split) {
        println!(
            "{:<12} {:<20} {:>9.1}% {:>16.2e} {:>12.2e} {:>12.2e}",
            p.a,
            p.b,
            100.0 * p.same_pick,
            p.max_action_diff,
            p.max_q_diff,
            p.regret_mean
        );
    }
    if let Some(s) = &report.success {
        println!(
            "success over {} episodes: f32 {:.1}% {:?}",
            s.episodes,
            100.0 * s.f32,
            s.per_task.f32
        );
        if let (Some(i), Some(t)) = (s.int8, &s.per_task.int8) {
            println!("{:>30} int8 {:.1}% {t:?}", "", 100.0 * i);
        }
    }
    Ok(())
}
