//! `dpx quickstart`: the whole chain once, on its recipe's budget, every
//! part of which a flag may change.

use crate::args::{candidates, goals, CriticArg, EngineArgs, LrScheduleArg, TransitiveLossArg};
use anyhow::Result;
use clap::Args as ClapArgs;
use dpx_host::exit::print;
use dpx_host::numbers;
use dpx_trainer::quickstart::{self, QuickstartConfig};
use dpx_trainer::recipe::Recipe;
use dpx_trainer::train::critic::CriticConfig;
use dpx_trainer::train::RunConfig;
use std::path::PathBuf;

#[derive(ClapArgs)]
pub struct Args {
    /// Output folder (data, runs, bundle, summary.json).
    #[arg(long, default_value = "runs/quickstart")]
    out: PathBuf,
    /// Built-in environment.
    #[arg(long, default_value = "pointmaze-medium")]
    env: String,
    /// Dataset episodes (1001 rows each) to generate.
    #[arg(long, default_value_t = 1000, value_parser = numbers::count)]
    episodes: usize,
    /// Train on this OGBench-format navigate dataset of the maze instead
    /// of generating one (e.g. from scripts/gen_ogbench_pointmaze.py).
    #[arg(long)]
    data: Option<PathBuf>,
    /// Proposer steps [default: 100000].
    #[arg(long, value_parser = numbers::count_u64)]
    proposer_steps: Option<u64>,
    /// Proposer hidden widths [default: 256,256,256].
    #[arg(long, value_delimiter = ',', value_parser = numbers::count)]
    proposer_hidden: Option<Vec<usize>>,
    /// Critic steps [default: 75000 with bf16 matmuls (`--precision
    /// bf16`, or `auto` on a CPU with AMX or AVX-512 BF16), else 64000].
    #[arg(long, value_parser = numbers::count_u64)]
    critic_steps: Option<u64>,
    /// Critic hidden widths [default: 512,512,512 with bf16 matmuls,
    /// else 256,256,256].
    #[arg(long, value_delimiter = ',', value_parser = numbers::count)]
    critic_hidden: Option<Vec<usize>>,
    /// Which critic (Q-learning trains after the proposer, through it).
    #[arg(long, value_enum, default_value_t = CriticArg::Transitive)]
    critic: CriticArg,
    /// Polyak rate of the critic's target networks, in (0, 1].
    #[arg(long, default_value_t = RunConfig::TAU, value_parser = numbers::positive)]
    tau: f64,
    /// Critic goal mixture: current,geometric,trajectory,random shares
    /// [default: 0,0.3,0.3,0.4 in f32, 0,0.5,0.5,0 with bf16 matmuls].
    #[arg(long, value_delimiter = ',', value_parser = numbers::non_negative)]
    critic_goals: Option<Vec<f64>>,
    /// Critic's first-layer initial width against Glorot's, biases
    /// spread to match (1 = plain Glorot).
    #[arg(long, default_value_t = CriticConfig::GLOROT_FIRST_LAYER, value_parser = numbers::positive)]
    critic_first_layer_scale: f64,
    /// Transitive critic's loss (see `dpx train critic --help`)
    /// [default: log-distance in f32, bce with bf16 matmuls].
    #[arg(long, value_enum)]
    critic_transitive_loss: Option<TransitiveLossArg>,
    /// Transitive critic's share of rows stitched through a midpoint
    /// anywhere in the dataset (see `dpx train critic --help`).
    #[arg(long, default_value_t = 0.0, value_parser = numbers::share)]
    critic_stitch: f64,
    /// Critic's random goals: the nearest to the start of this many
    /// random rows (see `dpx train critic --help`) [default: 16 in f32,
    /// 1 with bf16 matmuls, whose mixture has no random goals].
    #[arg(long, value_parser = numbers::count)]
    critic_random_goal_candidates: Option<usize>,
    /// Critic's Adam learning rate, the proposer's staying at 3e-4
    /// [default: 6e-4 in f32, 3e-4 with bf16 matmuls].
    #[arg(long, value_parser = numbers::positive)]
    critic_lr: Option<f64>,
    /// Critic's learning-rate schedule.
    #[arg(long, value_enum, default_value_t = LrScheduleArg::Constant)]
    critic_lr_schedule: LrScheduleArg,
    /// Candidates for random selection and reranking, 1 to 64.
    #[arg(long, default_value_t = 16, value_parser = candidates)]
    n: usize,
    /// Evaluation episodes per task.
    #[arg(long, default_value_t = 20, value_parser = numbers::count)]
    eval_episodes: usize,
    /// Parity contexts.
    #[arg(long, default_value_t = 1000, value_parser = numbers::count)]
    parity_contexts: usize,
    /// Seed.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    #[command(flatten)]
    engine: EngineArgs,
    /// Print the summary as JSON.
    #[arg(long)]
    json: bool,
}

pub fn run(a: Args) -> Result<()> {
    let mut recipe = Recipe::quickstart(a.engine.engine(), a.critic.into(), a.seed);
    let p = &mut recipe.proposer;
    p.steps = a.proposer_steps.unwrap_or(p.steps);
    p.hidden = a.proposer_hidden.unwrap_or(p.hidden.clone());
    let c = &mut recipe.critics[0];
    c.run.steps = a.critic_steps.unwrap_or(c.run.steps);
    c.run.hidden = a.critic_hidden.unwrap_or(c.run.hidden.clone());
    c.run.lr = a.critic_lr.unwrap_or(c.run.lr);
    c.run.lr_schedule = a.critic_lr_schedule.into();
    // Recorded in both runs' configs; only the critic has target networks.
    p.tau = a.tau;
    c.run.tau = a.tau;
    if let Some(g) = a.critic_goals {
        c.config.goals = goals("--critic-goals", g)?;
    }
    c.config.first_layer_scale = a.critic_first_layer_scale;
    if let Some(l) = a.critic_transitive_loss {
        c.config.transitive_loss = l.into();
    }
    c.config.stitch = a.critic_stitch;
    c.config.random_goal_candidates = a
        .critic_random_goal_candidates
        .unwrap_or(c.config.random_goal_candidates);
    let cfg = QuickstartConfig {
        out: a.out,
        env: a.env,
        episodes: a.episodes,
        data: a.data,
        recipe,
        n: a.n,
        episodes_per_task: a.eval_episodes,
        parity_contexts: a.parity_contexts,
        seed: a.seed,
        edge_bin: dpx_trainer::served::edge_binary_beside_self(),
    };
    let summary = quickstart::run(&cfg)?;
    if a.json {
        print(&(serde_json::to_string_pretty(&summary)? + "\n"))?;
    } else {
        print(&quickstart::table(&summary))?;
        eprintln!("wrote {}", cfg.out.join("summary.json").display());
    }
    Ok(())
}
