//! `dpx quickstart`: the whole chain once, on the built-in point maze.
//! Generate a navigate dataset (or read one with `--data`), train the
//! proposer and the critic side by
//! side (one core each), export a bundle, start `dpx-edge serve` as its own
//! process, run the evaluation tasks through iceoryx2 for BC (N = 1), random
//! selection among N and critic reranking among N, check host/edge parity,
//! and write the table as `summary.json`.

use crate::data::gen::{generate, GenConfig};
use crate::data::Dataset;
use crate::env::PointMaze;
use crate::eval::{evaluate, EvalConfig, EvalResult, IpcDecider, LocalDecider};
use crate::export::{export, ExportOptions, Int8Calibration, CALIBRATION_CONTEXTS};
use crate::parity::{decide_all, pair, sample_contexts, PairReport, Picks, HOST};
use crate::policy::CandleBackend;
use crate::recipe::Recipe;
use crate::served::{self, ServeOptions};
use crate::train::loss::TransitiveLoss;
use crate::train::{self, DataSource, LrSchedule};
use anyhow::{bail, Context, Result};
use dpx_shared::Selection;
use serde::Serialize;
use std::path::PathBuf;

/// Settings of a quickstart run (its recipe: [`Recipe::quickstart`]).
#[derive(Debug, Clone)]
pub struct QuickstartConfig {
    /// Output folder.
    pub out: PathBuf,
    /// Built-in environment.
    pub env: String,
    /// Dataset episodes (1001 rows each) when one is generated.
    pub episodes: usize,
    /// An OGBench-format dataset to train on instead of a generated one.
    pub data: Option<PathBuf>,
    /// What to train: the proposer and one critic.
    pub recipe: Recipe,
    /// Candidates for random selection and reranking.
    pub n: usize,
    /// Evaluation episodes per task.
    pub episodes_per_task: usize,
    /// Parity contexts.
    pub parity_contexts: usize,
    /// Seed of data, training and evaluation.
    pub seed: u64,
    /// Path of the `dpx-edge` binary.
    pub edge_bin: PathBuf,
}

/// The table `dpx quickstart` prints and writes as `summary.json`.
#[derive(Debug, Clone, Serialize)]
pub struct QuickstartSummary {
    /// Environment.
    pub env: String,
    /// The command that ran.
    pub command: String,
    /// The CPU it ran on.
    pub cpu: String,
    /// Seed of data, training and evaluation.
    pub seed: u64,
    /// The training dataset: a file name, or `generated`.
    pub dataset: String,
    /// The training backend.
    pub engine: String,
    /// N of random selection and reranking.
    pub n: usize,
    /// Mean success (fractions in [0, 1]) per configuration.
    pub success: Successes,
    /// Per-task success per configuration.
    pub per_task: PerTaskSuccesses,
    /// Host f32 (candle) against the served edge (native f32) on the same contexts.
    pub parity: PairReport,
    /// Budget that produced the table.
    pub budget: Budget,
}

/// Mean success per configuration.
#[derive(Debug, Clone, Serialize)]
pub struct Successes {
    /// Plain BC (N = 1).
    pub bc: f64,
    /// Random pick among N.
    pub random: f64,
    /// Critic reranking among N.
    pub rerank: f64,
}

/// Per-task success per configuration.
#[derive(Debug, Clone, Serialize)]
pub struct PerTaskSuccesses {
    /// Plain BC.
    pub bc: Vec<f64>,
    /// Random pick.
    pub random: Vec<f64>,
    /// Reranking.
    pub rerank: Vec<f64>,
}

/// What was spent.
#[derive(Debug, Clone, Serialize)]
pub struct Budget {
    /// Dataset rows.
    pub dataset_rows: usize,
    /// Proposer steps.
    pub proposer_steps: u64,
    /// Proposer hidden widths.
    pub proposer_hidden: Vec<usize>,
    /// Critic steps.
    pub critic_steps: u64,
    /// Critic hidden widths.
    pub critic_hidden: Vec<usize>,
    /// Critic kind.
    pub critic: String,
    /// Critic goal mixture (current, geometric, trajectory, random).
    pub critic_goals: [f64; 4],
    /// Critic's first-layer initial scale (1 = Glorot).
    pub critic_first_layer_scale: f64,
    /// Transitive critic's loss.
    pub critic_transitive_loss: TransitiveLoss,
    /// Transitive critic's share of stitched rows.
    pub critic_stitch: f64,
    /// Critic's random goals: the nearest of this many random rows.
    pub critic_random_goal_candidates: usize,
    /// Critic's Adam learning rate (its schedule's start).
    pub critic_lr: f64,
    /// Critic's learning-rate schedule.
    pub critic_lr_schedule: LrSchedule,
    /// Wall-clock seconds of training (both networks, in parallel).
    pub train_seconds: f64,
    /// Evaluation episodes per task.
    pub episodes_per_task: usize,
}

/// Runs the quickstart and returns its summary.
pub fn run(cfg: &QuickstartConfig) -> Result<QuickstartSummary> {
    let maze =
        PointMaze::new(&cfg.env).with_context(|| format!("unknown environment '{}'", cfg.env))?;
    served::check_edge_binary(&cfg.edge_bin)?;
    let [critic_recipe] = cfg.recipe.critics.as_slice() else {
        bail!(
            "the quickstart trains one critic, not {}",
            cfg.recipe.critics.len()
        );
    };
    let (pcfg, ccfg) = (&cfg.recipe.proposer, &critic_recipe.config);
    let crun = &critic_recipe.run;
    pcfg.check()?;
    crun.check()?;
    ccfg.check()?;
    std::fs::create_dir_all(&cfg.out)?;
    let data_path = match &cfg.data {
        Some(path) => {
            eprintln!("[1/5] dataset: {}", path.display());
            path.clone()
        }
        None => {
            let path = cfg.out.join("data.npz");
            eprintln!(
                "[1/5] dataset: {} episodes of {} navigate",
                cfg.episodes, cfg.env
            );
            let bar = indicatif::ProgressBar::new(cfg.episodes as u64);
            let data = generate(
                &maze,
                &GenConfig {
                    episodes: cfg.episodes,
                    episode_len: 1001,
                    noise: 0.5,
                    seed: cfg.seed,
                },
                || bar.inc(1),
            )?;
            bar.finish_and_clear();
            data.save(&path)?;
            path
        }
    };
    let data = Dataset::load(&data_path)?;
    if (data.obs_dim, data.action_dim) != (maze.obs_dim(), 2) {
        bail!(
            "{} has observations of {} and actions of {} values; {} has 2 and 2",
            data_path.display(),
            data.obs_dim,
            data.action_dim,
            cfg.env
        );
    }
    let source = DataSource::of(&data_path)?;

    eprintln!(
        "[2/5] training proposer ({} steps) and {:?} critic ({} steps) side by side, {}",
        pcfg.steps,
        ccfg.kind,
        crun.steps,
        crun.engine.describe()
    );
    let t0 = std::time::Instant::now();
    let multi = indicatif::MultiProgress::new();
    let (pdir, cdir) = (cfg.out.join("runs/proposer"), cfg.out.join("runs/critic"));
    let (proposer, critic) = crate::lanes::train(
        &[ccfg.kind],
        || train::proposer::train(&data, &source, pcfg, &pdir, Some(&multi)),
        |_, p| train::critic::train(&data, &source, crun, ccfg, p, &cdir, Some(&multi)),
    )?;
    let critic = critic
        .into_iter()
        .next()
        .context("the critic's checkpoint")?;
    let train_seconds = t0.elapsed().as_secs_f64();

    eprintln!("[3/5] exporting bundle");
    let bundle_dir = cfg.out.join("bundle");
    let opts = ExportOptions {
        env: cfg.env.clone(),
        default_n: cfg.n as u32,
        flow_steps: dpx_shared::DEFAULT_FLOW_STEPS,
        noise_seed: cfg.seed,
    };
    let calibration =
        Int8Calibration::from_dataset(&data, &source, &proposer, CALIBRATION_CONTEXTS, cfg.seed)?;
    let manifest = export(&proposer, &critic, &opts, Some(&calibration), &bundle_dir)?;

    eprintln!("[4/5] serving the bundle with two dpx-edge processes, evaluating through iceoryx2");
    // One server per core: random selection and reranking run side by side.
    let services: Vec<String> = (0..2)
        .map(|k| format!("quickstart-{}-{k}", std::process::id()))
        .collect();
    let _servers = services
        .iter()
        .map(|name| served::serve(&cfg.edge_bin, &bundle_dir, name, &ServeOptions::default()))
        .collect::<Result<Vec<_>>>()?;
    let ecfg = EvalConfig {
        episodes: cfg.episodes_per_task,
        tasks: (1..=5).collect(),
        seed: cfg.seed,
    };
    let total = (3 * ecfg.episodes * ecfg.tasks.len()) as u64;
    let bar = indicatif::ProgressBar::new(total).with_style(
        indicatif::ProgressStyle::with_template(
            "  evaluating [{bar:30}] {pos}/{len} episodes eta {eta}",
        )
        .expect("valid template"),
    );
    let run_on = |service: &str, configs: &[(usize, Selection)]| -> Result<Vec<EvalResult>> {
        let mut edge = IpcDecider::connect(service)?;
        configs
            .iter()
            .map(|&(n, sel)| evaluate(&maze, &mut edge, n, sel, &ecfg, || bar.inc(1)))
            .collect()
    };
    let (first, second) = std::thread::scope(|s| {
        let a = s.spawn(|| {
            run_on(
                &services[0],
                &[(1, Selection::Critic), (cfg.n, Selection::Random)],
            )
        });
        let b = run_on(&services[1], &[(cfg.n, Selection::Critic)]);
        (a.join().expect("evaluation thread panicked"), b)
    });
    bar.finish_and_clear();
    let (mut first, mut second) = (first?, second?);
    let rerank = second.remove(0);
    let random = first.remove(1);
    let bc = first.remove(0);

    eprintln!(
        "[5/5] parity: host f32 (candle) vs served edge on {} contexts",
        cfg.parity_contexts
    );
    let mut host = LocalDecider::new(&manifest, CandleBackend::new(&proposer, &critic)?)?;
    let ctx = sample_contexts(&data, cfg.parity_contexts, cfg.seed ^ 0xc0de);
    let mut edge = IpcDecider::connect(&services[0])?;
    let choices = decide_all(&mut host, &ctx, cfg.n, Selection::Critic)?;
    let host_picks = Picks::valued(HOST, choices, &mut host, &ctx)?;
    let edge_picks = Picks::record("edge-served", &mut edge, &mut host, &ctx, cfg.n)?;
    let parity = pair(&host_picks, &edge_picks);

    let summary = QuickstartSummary {
        env: cfg.env.clone(),
        command: dpx_host::machine::command(),
        cpu: dpx_host::machine::cpu(),
        seed: cfg.seed,
        dataset: match &cfg.data {
            Some(_) => source.name.clone(),
            None => "generated".into(),
        },
        engine: crun.engine.describe(),
        n: cfg.n,
        success: Successes {
            bc: bc.success,
            random: random.success,
            rerank: rerank.success,
        },
        per_task: PerTaskSuccesses {
            bc: bc.per_task,
            random: random.per_task,
            rerank: rerank.per_task,
        },
        parity,
        budget: Budget {
            dataset_rows: data.rows(),
            proposer_steps: pcfg.steps,
            proposer_hidden: pcfg.hidden.clone(),
            critic_steps: crun.steps,
            critic_hidden: crun.hidden.clone(),
            critic: format!("{:?}", ccfg.kind),
            critic_goals: ccfg.goals,
            critic_first_layer_scale: ccfg.first_layer_scale,
            critic_transitive_loss: ccfg.transitive_loss,
            critic_stitch: ccfg.stitch,
            critic_random_goal_candidates: ccfg.random_goal_candidates,
            critic_lr: crun.lr,
            critic_lr_schedule: crun.lr_schedule,
            train_seconds,
            episodes_per_task: cfg.episodes_per_task,
        },
    };
    std::fs::write(
        cfg.out.join("summary.json"),
        serde_json::to_string_pretty(&summary)?,
    )?;
    Ok(summary)
}

/// The summary as a table for people.
pub fn table(s: &QuickstartSummary) -> String {
    let pct = |v: f64| format!("{:>5.1}%", 100.0 * v);
    let tasks = |v: &[f64]| {
        v.iter()
            .map(|x| format!("{:>4.0}", 100.0 * x))
            .collect::<Vec<_>>()
            .join(" ")
    };
    let mut t = format!(
        "{} — success over 5 tasks x {} episodes (seed {}, dataset {})\n",
        s.env, s.budget.episodes_per_task, s.seed, s.dataset
    );
    t += &format!("  {:<22} {:>7}   per task (%)\n", "policy", "success");
    t += &format!(
        "  {:<22} {}   {}\n",
        "BC (N = 1)",
        pct(s.success.bc),
        tasks(&s.per_task.bc)
    );
    t += &format!(
        "  {:<22} {}   {}\n",
        format!("random among {}", s.n),
        pct(s.success.random),
        tasks(&s.per_task.random)
    );
    t += &format!(
        "  {:<22} {}   {}\n",
        format!("critic rerank among {}", s.n),
        pct(s.success.rerank),
        tasks(&s.per_task.rerank)
    );
    t += &format!(
        "parity host f32 vs served edge: same pick {:.1}% of {} contexts, largest action difference {:.2e}\n",
        100.0 * s.parity.same_pick,
        s.parity.contexts,
        s.parity.max_action_diff
    );
    t += &format!(
        "budget: {} rows; proposer {} steps {:?}; {} critic {} steps {:?}; training {:.0} s wall on 2 cores\n",
        s.budget.dataset_rows, s.budget.proposer_steps, s.budget.proposer_hidden, s.budget.critic, s.budget.critic_steps, s.budget.critic_hidden, s.budget.train_seconds
    );
    t
}
