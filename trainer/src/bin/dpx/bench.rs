//! `dpx bench`: dpx measured against reference implementations and in
//! OGBench's environments.

use crate::args::{candidates, CriticArg, EngineArgs, MethodArg, TransitiveLossArg};
use anyhow::Result;
use clap::{Subcommand, ValueEnum};
use dpx_host::exit::{print, println};
use dpx_host::numbers;
use dpx_shared::CriticKind;
use dpx_trainer::bench;
use dpx_trainer::learn;
use dpx_trainer::recipe::{self, Method, Recipe};
use dpx_trainer::train::critic::CriticConfig;
use std::path::PathBuf;

#[derive(Subcommand)]
pub enum Command {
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
        #[arg(long, value_delimiter = ',', default_value = "256,512", value_parser = numbers::count)]
        widths: Vec<usize>,
        /// Batch size.
        #[arg(long, default_value_t = 256, value_parser = numbers::count)]
        batch: usize,
        /// Timed seconds per case.
        #[arg(long, default_value_t = 5.0, value_parser = numbers::positive)]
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
        /// Print JSON: {"cpu", "engine", "torch", "results": [{"case", "dims", "width", "batch", "steps_per_s", ...}]}.
        #[arg(long)]
        json: bool,
    },
    /// The method's claim in OGBench's MuJoCo environments, through `dpx-edge serve`.
    ///
    /// Per seed: trains the proposer and each critic (the Q-learning one
    /// through that proposer), two at a time; then evaluates BC (N = 1),
    /// random among --random-n, every critic's N sweep at its last
    /// checkpoint (--sweep-episodes per task), and each critic at its best N
    /// at 80, 90 and 100% of its training (--episodes per task), and the
    /// same for each coupled rival asked for (--fm-iql-alpha,
    /// --trl-rpg-lambda: its actor alone and reranked by its own critic,
    /// then the support diagnostic of its actor), every
    /// decision asked of a `dpx-edge serve` process by
    /// python/ogbench_eval.py, two evaluations at a time. Finished trainings
    /// and evaluations are kept in --out and not run again, so an
    /// interrupted run resumes; a seed whose evaluations are all on file is
    /// not trained at all. Writes OUT/results.json, OUT/n-sweep.png
    /// (success against N) and OUT/training.png (each network's loss).
    Learn(Box<LearnArgs>),
}

#[derive(clap::Args)]
pub struct LearnArgs {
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
    /// The paper's columns, instead of --critics and the rivals' flags
    /// (e.g. fm-bc,fm-iql,trl-rpg,rerank-iql,rerank-transitive,rerank-q-learning).
    /// A coupled rival trains beside its critic, so that critic's rerank
    /// columns come with it; FM-BC comes with every run. FM-IQL's alpha
    /// and TRL-RPG's lambda are the paper's for the environment unless
    /// --fm-iql-alpha and --trl-rpg-lambda say otherwise: alpha 2.5;
    /// lambda 2 on puzzle-4x4, 1 on cube-double and scene, and where the
    /// paper gives none, 2 on the puzzles and 1 elsewhere.
    #[arg(long, value_enum, value_delimiter = ',', conflicts_with = "critics")]
    methods: Option<Vec<MethodArg>>,
    /// N of the sweep, each 1 to 64.
    #[arg(long, value_delimiter = ',', default_value = "1,2,4,8,16,32", value_parser = candidates)]
    n: Vec<usize>,
    /// N of random selection.
    #[arg(long, default_value_t = 16, value_parser = candidates)]
    random_n: usize,
    /// Proposer steps.
    #[arg(long, default_value_t = 100_000, value_parser = numbers::count_u64)]
    proposer_steps: u64,
    /// Proposer hidden widths.
    #[arg(long, value_delimiter = ',', default_value = "256,256,256", value_parser = numbers::count)]
    proposer_hidden: Vec<usize>,
    /// Critic steps, each a multiple of 10: a count for every critic,
    /// KIND=COUNT for one (e.g. 32000,transitive=128000).
    #[arg(long, value_delimiter = ',', default_value = "32000")]
    critic_steps: Vec<String>,
    /// Critic hidden widths.
    #[arg(long, value_delimiter = ',', default_value = "256,256,256", value_parser = numbers::count)]
    critic_hidden: Vec<usize>,
    /// Q-learning: proposer candidates K' per next state in the backup
    /// (each costs a target-critic row per training row).
    #[arg(long, default_value_t = CriticConfig::BACKUP_CANDIDATES, value_parser = numbers::count)]
    backup_candidates: usize,
    /// IQL and Q-learning: steps each target sums rewards over before it
    /// bootstraps (see `dpx train critic --help`); 1 is the one-step target.
    #[arg(long, default_value_t = 1, value_parser = numbers::count)]
    n_step: usize,
    /// The transitive critic's loss (see `dpx train critic --help`).
    #[arg(long, value_enum, default_value_t = TransitiveLossArg::Bce)]
    transitive_loss: TransitiveLossArg,
    /// Also train FM-IQL's coupled actor beside the IQL critic, its flow
    /// loss weighted by exp(ALPHA * (Q - V)) (the paper's 2.5 on the
    /// manipulation environments), and evaluate it alone (N = 1) and
    /// reranked by that critic over the same Ns. Needs iql in --critics.
    #[arg(long, value_parser = numbers::non_negative)]
    fm_iql_alpha: Option<f64>,
    /// Also train TRL-RPG's coupled one-step actor beside the transitive
    /// critic, its behavior-cloning term weighted by LAMBDA (the paper's
    /// 1.0 on cube-double and scene, 2.0 on puzzle-4x4), and evaluate it
    /// alone (N = 1) and reranked by that critic over the same Ns. Needs
    /// transitive in --critics.
    #[arg(long, value_parser = numbers::non_negative)]
    trl_rpg_lambda: Option<f64>,
    /// Episodes per task of BC, random and the table's rows.
    #[arg(long, default_value_t = 20, value_parser = numbers::count)]
    episodes: usize,
    /// Episodes per task of the N sweep.
    #[arg(long, default_value_t = 10, value_parser = numbers::count)]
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
}

#[derive(Clone, Copy, ValueEnum)]
pub enum CaseArg {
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
pub enum DimsArg {
    /// obs 2, goal 2, action 2.
    Pointmaze,
    /// obs 29, goal 29, action 8.
    Paper,
}

pub fn run(c: Command) -> Result<()> {
    match c {
        Command::Learn(a) => learn_command(*a),
        Command::Train {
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
        } => {
            let torch = match (no_torch, torch) {
                (true, _) => None,
                (false, Some(python)) => Some(python),
                (false, None) => {
                    let has_torch = std::process::Command::new("python3")
                        .args(["-c", "import torch"])
                        .stderr(std::process::Stdio::null())
                        .status()
                        .is_ok_and(|s| s.success());
                    if !has_torch {
                        eprintln!("python3 has no torch: measuring dpx alone (--torch PYTHON names one that has it)");
                    }
                    has_torch.then(|| "python3".into())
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
                torch: torch.map(|python| bench::TorchReference {
                    python,
                    script: torch_script,
                }),
            };
            if !json {
                println(&format!("dpx: {}", cfg.engine.describe()))?;
                println(&format!(
                    "{:<18} {:<9} {:>5} {:>5} {:>10} {:>10} {:>7}",
                    "case", "dims", "width", "batch", "dpx/s", "torch/s", "ratio"
                ))?;
            }
            let mut printed = Ok(());
            let report = bench::run(&cfg, |r| {
                if json || printed.is_err() {
                    return;
                }
                let opt = |v: Option<f64>, p: usize| {
                    v.map_or("-".to_string(), |v| format!("{v:.prec$}", prec = p))
                };
                printed = println(&format!(
                    "{:<18} {:<9} {:>5} {:>5} {:>10.1} {:>10} {:>7}",
                    r.case.name(),
                    r.dims.name(),
                    r.width,
                    r.batch,
                    r.steps_per_s,
                    opt(r.torch_steps_per_s, 1),
                    opt(r.speedup, 2)
                ));
            })?;
            printed?;
            if json {
                print(&(serde_json::to_string_pretty(&report)? + "\n"))?;
            } else if let Some(v) = &report.torch {
                println(&format!("PyTorch {v}, one thread each, side by side"))?;
            }
            Ok(())
        }
    }
}

fn learn_command(a: LearnArgs) -> Result<()> {
    let (kinds, fm_iql_alpha, trl_rpg_lambda) = match &a.methods {
        Some(methods) => {
            let methods: Vec<Method> = methods.iter().map(|&m| m.into()).collect();
            let planned = recipe::for_methods(&methods, &a.env, a.fm_iql_alpha, a.trl_rpg_lambda)?;
            anyhow::ensure!(
                !planned.0.is_empty(),
                "--methods names no critic: FM-BC comes with every run, add a rerank-* method, fm-iql or trl-rpg"
            );
            planned
        }
        None => (
            a.critics.iter().map(|&c| c.into()).collect(),
            a.fm_iql_alpha,
            a.trl_rpg_lambda,
        ),
    };
    let mut recipe = Recipe::bench_learn(a.engine.engine(), &kinds);
    recipe.proposer.steps = a.proposer_steps;
    recipe.proposer.hidden = a.proposer_hidden;
    for c in &mut recipe.critics {
        c.run.steps = learn::steps_of(&a.critic_steps, c.config.kind)?;
        c.run.hidden = a.critic_hidden.clone();
        c.config.backup_candidates = a.backup_candidates;
        if c.config.kind != CriticKind::Transitive {
            c.config.n_step = a.n_step;
        }
        if c.config.kind == CriticKind::Transitive {
            c.config.transitive_loss = a.transitive_loss.into();
            c.config.trl_rpg_lambda = trl_rpg_lambda;
        }
        if c.config.kind == CriticKind::Iql {
            c.config.fm_iql_alpha = fm_iql_alpha;
        }
    }
    anyhow::ensure!(
        fm_iql_alpha.is_none() || kinds.contains(&CriticKind::Iql),
        "FM-IQL's actor trains beside the IQL critic: add iql to --critics"
    );
    anyhow::ensure!(
        trl_rpg_lambda.is_none() || kinds.contains(&CriticKind::Transitive),
        "TRL-RPG's actor trains beside the transitive critic: add transitive to --critics"
    );
    let cfg = learn::LearnConfig {
        env: a.env,
        data: a.data,
        out: a.out,
        seeds: a.seeds,
        recipe,
        ns: a.n,
        random_n: a.random_n,
        episodes: a.episodes,
        sweep_episodes: a.sweep_episodes,
        edge_bin: dpx_trainer::served::edge_binary_beside_self(),
        python: a.python,
        eval_script: a.eval_script,
    };
    let r = learn::run(&cfg)?;
    if a.json {
        print(&(serde_json::to_string_pretty(&r)? + "\n"))?;
    } else {
        print(&learn::table(&r))?;
    }
    Ok(())
}
