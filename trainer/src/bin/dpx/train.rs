//! `dpx train`: one network's training run, the proposer or a critic.

use crate::args::{goals, CriticArg, EngineArgs, LrScheduleArg, TransitiveLossArg};
use anyhow::Result;
use clap::{Args, Subcommand};
use dpx_host::numbers;
use dpx_trainer::data::Dataset;
use dpx_trainer::train::critic::CriticConfig;
use dpx_trainer::train::{self, Checkpoint, DataSource, RunConfig};
use std::path::PathBuf;

#[derive(Subcommand)]
pub enum Command {
    /// Train the flow-matching proposer (behavior cloning).
    Proposer {
        #[command(flatten)]
        run: RunArgs,
    },
    /// Train a critic, separately from the proposer.
    Critic {
        #[command(flatten)]
        run: RunArgs,
        #[command(flatten)]
        critic: CriticArgs,
    },
}

/// Steps of a run that names none.
const DEFAULT_STEPS: u64 = 50_000;

/// What every training run takes.
#[derive(Args, Clone)]
pub struct RunArgs {
    /// Dataset (`.npz`, OGBench format).
    #[arg(long)]
    data: PathBuf,
    /// Run directory (config, metrics.jsonl, checkpoints).
    #[arg(long)]
    out: PathBuf,
    /// Gradient steps.
    #[arg(long, default_value_t = DEFAULT_STEPS, value_parser = numbers::count_u64)]
    steps: u64,
    /// Batch size.
    #[arg(long, default_value_t = RunConfig::BATCH, value_parser = numbers::count)]
    batch: usize,
    /// Adam learning rate.
    #[arg(long, default_value_t = RunConfig::LR, value_parser = numbers::positive)]
    lr: f64,
    /// How the learning rate moves over the steps.
    #[arg(long, value_enum, default_value_t = LrScheduleArg::Constant)]
    lr_schedule: LrScheduleArg,
    /// Hidden widths, comma separated.
    #[arg(long, value_delimiter = ',', default_value = "256,256,256", value_parser = numbers::count)]
    hidden: Vec<usize>,
    /// Seed.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Discount, in (0, 1).
    #[arg(long, default_value_t = RunConfig::GAMMA, value_parser = numbers::positive)]
    gamma: f64,
    /// Polyak rate of the target networks, in (0, 1].
    #[arg(long, default_value_t = RunConfig::TAU, value_parser = numbers::positive)]
    tau: f64,
    /// Checkpoint every this many steps.
    #[arg(long, default_value_t = RunConfig::CHECKPOINT_EVERY, value_parser = numbers::count_u64)]
    checkpoint_every: u64,
    #[command(flatten)]
    engine: EngineArgs,
}

impl RunArgs {
    fn config(&self) -> RunConfig {
        RunConfig {
            batch: self.batch,
            lr: self.lr,
            lr_schedule: self.lr_schedule.into(),
            gamma: self.gamma,
            tau: self.tau,
            checkpoint_every: self.checkpoint_every,
            ..RunConfig::new(
                self.steps,
                self.hidden.clone(),
                self.seed,
                self.engine.engine(),
            )
        }
    }
}

/// A critic's own settings.
#[derive(Args, Clone)]
pub struct CriticArgs {
    /// Which critic.
    #[arg(long, value_enum, default_value_t = CriticArg::Transitive)]
    kind: CriticArg,
    /// Goal mixture: current,geometric,trajectory,random shares
    /// (default: 0,1,0,0 for transitive, 0.2,0.5,0,0.3 for IQL and Q-learning).
    /// The transitive critic backs a random goal up one step, as no
    /// midpoint on the start's trajectory leads to it.
    #[arg(long, value_delimiter = ',', value_parser = numbers::non_negative)]
    goals: Option<Vec<f64>>,
    /// Transitive critic: exponent lambda of the (1 / (1 + d))^lambda weight.
    #[arg(long, value_parser = numbers::non_negative)]
    distance_lambda: Option<f64>,
    /// Transitive critic: share of rows whose midpoint is any dataset
    /// row, joining two trajectories. Such a row only ever shortens
    /// the distance (a poor midpoint, most of them, leaves it alone).
    #[arg(long, default_value_t = 0.0, value_parser = numbers::share)]
    stitch: f64,
    /// A random goal (the --goals mixture's last share) is the nearest
    /// to the start of this many random rows: close, but maybe across
    /// a wall. 1 draws a plain random row.
    #[arg(long, default_value_t = 1, value_parser = numbers::count)]
    random_goal_candidates: usize,
    /// Transitive critic: what its fit to the target measures. bce is
    /// TRL's; log-distance weighs every step of distance the same, so
    /// far pairs are told apart as well as near ones.
    #[arg(long, value_enum, default_value_t = TransitiveLossArg::Bce)]
    transitive_loss: TransitiveLossArg,
    /// Expectile, in (0, 1) (transitive: upward weight; IQL: V expectile).
    #[arg(long, value_parser = numbers::positive)]
    expectile: Option<f64>,
    /// Critic members, 1 to 4; decisions use the minimum over them.
    #[arg(long, default_value_t = 2, value_parser = numbers::count)]
    ensemble: usize,
    /// First-layer initial width against Glorot's, with biases spread to
    /// match: > 1 starts a critic on raw coordinates with bends all over
    /// the input range (1 = plain Glorot, which did better over seeds).
    #[arg(long, default_value_t = CriticConfig::GLOROT_FIRST_LAYER, value_parser = numbers::positive)]
    first_layer_scale: f64,
    /// Q-learning: the frozen proposer's checkpoint or run directory;
    /// the backup's max over next actions runs over its candidates.
    #[arg(long, required_if_eq("kind", "q-learning"))]
    proposer: Option<PathBuf>,
    /// Q-learning: proposer candidates K' per next state. Each costs a
    /// target-critic row per training row; K' = 1 evaluates BC itself.
    #[arg(long, default_value_t = CriticConfig::BACKUP_CANDIDATES, value_parser = numbers::count)]
    backup_candidates: usize,
    /// IQL and Q-learning: each target sums the dataset's rewards over
    /// this many steps of the start's episode (fewer where the goal or the
    /// episode comes first) and bootstraps from the row it reaches:
    /// fewer bootstraps between goal and start, for a bias toward the
    /// data's own actions on the way. 1 is the one-step target.
    #[arg(long, default_value_t = 1, value_parser = numbers::count)]
    n_step: usize,
    /// IQL: also train FM-IQL's coupled actor beside the critic, its flow
    /// loss weighted by exp(ALPHA * (Q - V)), capped at 100; its
    /// checkpoints go to OUT/actor/, proposer checkpoints that
    /// `dpx export` takes.
    #[arg(long, value_parser = numbers::non_negative)]
    fm_iql_alpha: Option<f64>,
    /// Transitive: also train TRL-RPG's coupled actor beside the critic, a
    /// one-step actor on the critic's gradient at its own action plus
    /// LAMBDA x 0.5 ||a - a_data||^2 (the paper's 1.0 on cube-double and
    /// scene, 2.0 on puzzle-4x4); its checkpoints go to OUT/actor/, which
    /// `dpx export --flow-steps 1` takes as the proposer.
    #[arg(long, value_parser = numbers::non_negative)]
    trl_rpg_lambda: Option<f64>,
}

impl CriticArgs {
    fn config(&self) -> Result<CriticConfig> {
        let mut c = CriticConfig::default_for(self.kind.into());
        if let Some(g) = &self.goals {
            c.goals = goals("--goals", g.clone())?;
        }
        c.distance_lambda = self.distance_lambda.unwrap_or(c.distance_lambda);
        c.stitch = self.stitch;
        c.random_goal_candidates = self.random_goal_candidates;
        c.transitive_loss = self.transitive_loss.into();
        c.expectile = self.expectile.unwrap_or(c.expectile);
        c.ensemble = self.ensemble;
        c.first_layer_scale = self.first_layer_scale;
        c.backup_candidates = self.backup_candidates;
        c.n_step = self.n_step;
        c.fm_iql_alpha = self.fm_iql_alpha;
        c.trl_rpg_lambda = self.trl_rpg_lambda;
        c.check()?;
        Ok(c)
    }
}

pub fn run(c: Command) -> Result<()> {
    match c {
        Command::Proposer { run } => {
            let cfg = run.config();
            cfg.check()?;
            let data = Dataset::load(&run.data)?;
            let src = DataSource::of(&run.data)?;
            train::proposer::train(&data, &src, &cfg, &run.out, None)?;
        }
        Command::Critic { run, critic } => {
            // Every setting is checked before the dataset is read.
            let (cfg, ccfg) = (run.config(), critic.config()?);
            cfg.check()?;
            let proposer = critic
                .proposer
                .as_deref()
                .map(Checkpoint::load)
                .transpose()?;
            let data = Dataset::load(&run.data)?;
            let src = DataSource::of(&run.data)?;
            train::critic::train(&data, &src, &cfg, &ccfg, proposer.as_ref(), &run.out, None)?;
        }
    }
    Ok(())
}
