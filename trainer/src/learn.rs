//! `dpx bench learn`: the method's claim measured through the deployed path.
//!
//! Per seed: the proposer, then each critic (the Q-learning one backs up
//! through that proposer), two trainings at a time, one per core. Then every
//! evaluation, each a `dpx-edge serve` process (the int8 bundle on the
//! native int8 kernels, as on a robot) asked by `python/ogbench_eval.py` in
//! OGBench's MuJoCo environment, two at a time: BC (N = 1), random among N, the N sweep of every critic at its last
//! checkpoint, and each critic at its best N at 80%, 90% and 100% of its
//! training (the rows of the table, as the paper averages them).
//!
//! A training whose run directory holds its last checkpoint is not run
//! again, nor is an evaluation whose result file exists: an interrupted
//! sweep resumes where it stopped (a training cut short starts over). A seed
//! is trained only when an evaluation it owes has no file, so results kept
//! without their checkpoints (as `results/` keeps them in git) still resume.
//! Besides `results.json` it draws `n-sweep.png` (success against N) and
//! `training.png` (each network's loss).

use crate::data::Dataset;
use crate::export::{export, ExportOptions, Int8Calibration, CALIBRATION_CONTEXTS};
use crate::plot::{self, Level, Line};
use crate::recipe::{CriticRecipe, Recipe};
use crate::served::{self, ServeOptions};
use crate::support::{self, SupportConfig};
use crate::train::critic::ACTOR_DIR;
use crate::train::loss::TransitiveLoss;
use crate::train::{self, Checkpoint, DataSource, RunConfig, Timing, LAST_CHECKPOINT, TIMING};
use anyhow::{ensure, Context, Result};
use dpx_edge::bundle::EdgeBackend;
use dpx_shared::CriticKind;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::Mutex;

/// Fractions of critic training whose checkpoints the table averages.
pub const TABLE_CHECKPOINTS: [f64; 3] = [0.8, 0.9, 1.0];

/// Everything `dpx bench learn` needs.
#[derive(Debug, Clone)]
pub struct LearnConfig {
    /// OGBench environment, e.g. `pointmaze-medium-navigate-v0`.
    pub env: String,
    /// OGBench-format dataset of that environment.
    pub data: PathBuf,
    /// Output folder: one folder per seed, `results.json`.
    pub out: PathBuf,
    /// Seeds of training and evaluation.
    pub seeds: Vec<u64>,
    /// What to train for each seed (the runs' seeds are replaced by each
    /// seed; each critic's steps are a multiple of 10, so that its
    /// checkpoints fall at 80, 90 and 100%).
    pub recipe: Recipe,
    /// N of the sweep (1 is BC).
    pub ns: Vec<usize>,
    /// N of random selection.
    pub random_n: usize,
    /// Episodes per task of the table's rows, BC and random.
    pub episodes: usize,
    /// Episodes per task of the N sweep.
    pub sweep_episodes: usize,
    /// The `dpx-edge` binary.
    pub edge_bin: PathBuf,
    /// A Python with `ogbench` and the iceoryx2 wheel.
    pub python: PathBuf,
    /// `python/ogbench_eval.py`.
    pub eval_script: PathBuf,
}

/// `results.json`.
#[derive(Debug, Clone, Serialize)]
pub struct Results {
    /// OGBench environment.
    pub env: String,
    /// Seeds averaged over.
    pub seeds: Vec<u64>,
    /// What was spent.
    pub budget: LearnBudget,
    /// BC, random, the table's rerank rows at each critic's best N, and the sweep.
    pub rows: Vec<ResultRow>,
    /// Where a coupled actor trained: the share of actions outside BC95
    /// ([`crate::support`]) of the frozen proposer (the control) and of
    /// each actor at each of the table's checkpoints.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub support: Vec<SupportSummary>,
}

/// One policy's outside-BC95 share, over seeds.
#[derive(Debug, Clone, Serialize)]
pub struct SupportSummary {
    /// `bc` (the frozen proposer on fresh noise), `fm-iql` or `trl-rpg`.
    pub policy: String,
    /// Fraction of the critic's training of the actor's checkpoint (1 for BC).
    pub checkpoint: f64,
    /// Mean over seeds of the share outside.
    pub outside_mean: f64,
    /// Standard deviation over seeds.
    pub outside_std: f64,
}

/// The training budget of every seed.
#[derive(Debug, Clone, Serialize)]
pub struct LearnBudget {
    /// Proposer steps.
    pub proposer_steps: u64,
    /// Proposer hidden widths.
    pub proposer_hidden: Vec<usize>,
    /// Per critic, its training steps.
    pub critic_steps: BTreeMap<String, u64>,
    /// Critic hidden widths.
    pub critic_hidden: Vec<usize>,
    /// Batch size.
    pub batch: usize,
    /// Q-learning: proposer candidates K' per next state in the backup
    /// (none without a Q-learning critic).
    pub backup_candidates: Option<usize>,
    /// The transitive critic's loss (none without a transitive critic).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub transitive_loss: Option<TransitiveLoss>,
    /// IQL's and Q-learning's n-step targets, where n > 1.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub n_step: Option<usize>,
    /// FM-IQL's alpha, where its actor trained beside the IQL critic.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub fm_iql_alpha: Option<f64>,
    /// TRL-RPG's lambda, where its actor trained beside the transitive critic.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub trl_rpg_lambda: Option<f64>,
    /// The training engine.
    pub engine: String,
    /// The command of this invocation.
    pub command: String,
    /// The CPU of this invocation (a resumed sweep's earlier trainings may
    /// have run on another: see `steps_per_s`).
    pub cpu: String,
    /// Per network (`proposer` and each critic), training steps per second,
    /// mean over seeds; two trainings shared the machine at a time.
    pub steps_per_s: BTreeMap<String, f64>,
    /// Per network, training seconds, mean over seeds.
    pub train_seconds: BTreeMap<String, f64>,
}

/// One row: a method at one N, mean and spread over seeds.
#[derive(Debug, Clone, Serialize)]
pub struct ResultRow {
    /// `bc`, `random`, `rerank` (the frozen proposer's candidates ranked
    /// by `critic`), a coupled actor alone at N = 1 (`fm-iql`, `trl-rpg`)
    /// or its candidates ranked by its own critic (`fm-iql-rerank`,
    /// `trl-rpg-rerank`).
    pub method: String,
    /// The critic that ranks (rerank rows).
    pub critic: Option<String>,
    /// Candidates per decision.
    pub n: usize,
    /// Mean success over seeds (each seed's mean over `checkpoints`).
    pub success_mean: f64,
    /// Standard deviation of that over seeds.
    pub success_std: f64,
    /// Mean per-task success over seeds.
    pub per_task: Vec<f64>,
    /// Per task, the critic's value of the executed candidate, mean over
    /// decisions and seeds (none where the critic was not asked).
    pub score_per_task: Vec<Option<f64>>,
    /// Episodes per task of each evaluation.
    pub episodes_per_task: usize,
    /// Fractions of critic training whose checkpoints were evaluated.
    pub checkpoints: Vec<f64>,
    /// Whether the row belongs to the N sweep rather than the table.
    pub sweep: bool,
}

/// What `python/ogbench_eval.py` prints (the fields used here).
#[derive(Debug, Clone, Serialize, Deserialize)]
struct Evaluation {
    success: f64,
    per_task: Vec<f64>,
    held: u64,
    steps: u64,
    /// Per task, the critic's mean value of the executed candidates (none
    /// where the critic was not asked: BC, random).
    #[serde(default)]
    score_per_task: Vec<Option<f64>>,
}

/// One evaluation to run (or to read back): seed `seed`'s proposer (or,
/// with `actor`, the coupled actor trained beside the critic) with `critic`
/// at fraction `at` of its training.
struct Job<'a> {
    critic: &'a CriticRecipe,
    actor: bool,
    at: f64,
    n: usize,
    select: &'static str,
    episodes: usize,
    seed: u64,
    file: PathBuf,
}

/// The coupled rival whose actor trains beside critic `c`, if one does:
/// FM-IQL's beside IQL, TRL-RPG's beside the transitive critic.
fn rival(c: &CriticRecipe) -> Option<&'static str> {
    match c.config.kind {
        CriticKind::Iql => c.config.fm_iql_alpha.map(|_| "fm-iql"),
        CriticKind::Transitive => c.config.trl_rpg_lambda.map(|_| "trl-rpg"),
        CriticKind::QLearning => None,
    }
}

fn critic_name(kind: CriticKind) -> &'static str {
    match kind {
        CriticKind::Transitive => "transitive",
        CriticKind::Iql => "iql",
        CriticKind::QLearning => "q-learning",
    }
}

/// A critic's steps from `--critic-steps`' items: its own `KIND=COUNT` if
/// one is given, else the last bare count.
pub fn steps_of(specs: &[String], kind: CriticKind) -> Result<u64> {
    let kinds = [
        CriticKind::Transitive,
        CriticKind::Iql,
        CriticKind::QLearning,
    ];
    let mut steps = None;
    for spec in specs {
        let (named, count) = match spec.split_once('=') {
            Some((name, count)) => {
                let named = kinds
                    .into_iter()
                    .find(|&k| critic_name(k) == name.trim())
                    .with_context(|| {
                        let names = kinds.map(critic_name).join(", ");
                        format!("critic steps {spec:?}: no critic {name:?} (critics: {names})")
                    })?;
                (Some(named), count)
            }
            None => (None, spec.as_str()),
        };
        let count: u64 = count
            .trim()
            .parse()
            .with_context(|| format!("critic steps {spec:?}: the count must be a whole number"))?;
        match named {
            Some(k) if k == kind => return Ok(count),
            Some(_) => {}
            None => steps = Some(count),
        }
    }
    steps.with_context(|| {
        format!(
            "critic steps give no count for the {} critic",
            critic_name(kind)
        )
    })
}

/// Runs the whole sweep and writes `results.json` into `cfg.out`.
pub fn run(cfg: &LearnConfig) -> Result<Results> {
    ensure!(!cfg.seeds.is_empty(), "give at least one seed");
    let critics = &cfg.recipe.critics;
    ensure!(!critics.is_empty(), "give at least one critic");
    for (i, c) in critics.iter().enumerate() {
        let name = critic_name(c.config.kind);
        ensure!(
            critics[..i].iter().all(|d| d.config.kind != c.config.kind),
            "the {name} critic is named twice"
        );
        ensure!(
            c.run.steps >= 10 && c.run.steps % 10 == 0,
            "the {name} critic's steps must be a positive multiple of 10 (checkpoints at 80, 90 and 100%), got {}",
            c.run.steps
        );
        c.run.check()?;
        c.config.check()?;
    }
    cfg.recipe.proposer.check()?;
    let max_n = dpx_shared::wire::MAX_N;
    ensure!(
        cfg.ns
            .iter()
            .chain([&cfg.random_n])
            .all(|&n| (1..=max_n).contains(&n)),
        "every N must be in 1..={max_n}"
    );
    served::check_edge_binary(&cfg.edge_bin)?;
    ensure!(
        cfg.eval_script.exists(),
        "{} not found (run from the repository root, or give --eval-script)",
        cfg.eval_script.display()
    );
    let data = Dataset::load(&cfg.data)?;
    let source = DataSource::of(&cfg.data)?;
    std::fs::create_dir_all(&cfg.out)?;

    let bar = indicatif::ProgressBar::new(0).with_style(
        indicatif::ProgressStyle::with_template(
            "  evaluating [{bar:30}] {pos}/{len} episodes eta {eta} {msg}",
        )
        .expect("valid template"),
    );
    let mut rows = Vec::new();
    // BC and random need no critic: the first critic's last bundle serves them.
    let first = &critics[0];
    let baseline = |method: &str, n, select: &'static str| -> Vec<Job> {
        cfg.seeds
            .iter()
            .map(|&seed| {
                let name = format!("{method}-n{n}.json");
                job(cfg, seed, first, 1.0, n, select, cfg.episodes, &name)
            })
            .collect()
    };
    let bc = baseline("bc", 1, "critic");
    let random = baseline("random", cfg.random_n, "random");
    // The sweep at the last checkpoint.
    let mut sweeps = Vec::new();
    for c in critics {
        for &n in cfg.ns.iter().filter(|&&n| n > 1) {
            let name = format!("sweep-{}-n{n}.json", critic_name(c.config.kind));
            let jobs = cfg
                .seeds
                .iter()
                .map(|&seed| job(cfg, seed, c, 1.0, n, "critic", cfg.sweep_episodes, &name))
                .collect::<Vec<_>>();
            sweeps.push((c.config.kind, n, jobs));
        }
    }
    // The coupled actors, each where it trained beside its critic: alone
    // (N = 1) and reranked by that critic, over the same Ns.
    let coupled: Vec<(&str, &CriticRecipe)> = critics
        .iter()
        .filter_map(|c| Some((rival(c)?, c)))
        .collect();
    let coupled_sweep: Vec<(&str, &CriticRecipe, usize, Vec<Job>)> = coupled
        .iter()
        .flat_map(|&(name, c)| {
            cfg.ns.iter().map(move |&n| {
                let file = format!("sweep-{name}-n{n}.json");
                let jobs = cfg
                    .seeds
                    .iter()
                    .map(|&seed| Job {
                        actor: true,
                        ..job(cfg, seed, c, 1.0, n, "critic", cfg.sweep_episodes, &file)
                    })
                    .collect();
                (name, c, n, jobs)
            })
        })
        .collect();
    let mut first_stage: Vec<&Job> = bc.iter().chain(&random).collect();
    first_stage.extend(sweeps.iter().flat_map(|(_, _, j)| j));
    first_stage.extend(coupled_sweep.iter().flat_map(|(_, _, _, j)| j));
    let done = run_jobs(cfg, &data, &source, &first_stage, &bar)?;
    let result = |j: &Job| done.get(&j.file).cloned().expect("every job ran");

    let per_seed = |jobs: &[Job]| jobs.iter().map(|j| vec![result(j)]).collect::<Vec<_>>();
    rows.push(row(
        "bc",
        None,
        1,
        &per_seed(&bc),
        cfg.episodes,
        &[1.0],
        false,
    ));
    rows.push(row(
        "random",
        None,
        cfg.random_n,
        &per_seed(&random),
        cfg.episodes,
        &[1.0],
        false,
    ));
    let mut best = Vec::new();
    for (kind, n, jobs) in &sweeps {
        let r = row(
            "rerank",
            Some(*kind),
            *n,
            &per_seed(jobs),
            cfg.sweep_episodes,
            &[1.0],
            true,
        );
        match best.iter_mut().find(|(k, _, _)| k == kind) {
            Some(b) if r.success_mean > b.2 => *b = (*kind, *n, r.success_mean),
            Some(_) => {}
            None => best.push((*kind, *n, r.success_mean)),
        }
        rows.push(r);
    }
    // Per coupled rival, its best N above 1 and that N's success.
    let mut coupled_best: Vec<(&str, usize, f64)> = Vec::new();
    for (name, c, n, jobs) in &coupled_sweep {
        let method = if *n == 1 {
            name.to_string()
        } else {
            format!("{name}-rerank")
        };
        let r = row(
            &method,
            Some(c.config.kind),
            *n,
            &per_seed(jobs),
            cfg.sweep_episodes,
            &[1.0],
            true,
        );
        if *n > 1 {
            match coupled_best.iter_mut().find(|(k, _, _)| k == name) {
                Some(b) if r.success_mean > b.2 => *b = (name, *n, r.success_mean),
                Some(_) => {}
                None => coupled_best.push((name, *n, r.success_mean)),
            }
        }
        rows.push(r);
    }
    // The table: each critic at its best N, each coupled actor alone and at
    // its best N, each at 80, 90 and 100% of training.
    let mut table = Vec::new();
    for &(kind, n, _) in &best {
        let c = critics
            .iter()
            .find(|c| c.config.kind == kind)
            .expect("a swept critic");
        let jobs = at_checkpoints(cfg, c, critic_name(kind), n, false);
        table.push(("rerank".to_string(), kind, n, jobs));
    }
    for &(name, c) in &coupled {
        let kind = c.config.kind;
        table.push((
            name.to_string(),
            kind,
            1,
            at_checkpoints(cfg, c, name, 1, true),
        ));
        if let Some(&(_, n, _)) = coupled_best.iter().find(|(k, _, _)| *k == name) {
            let method = format!("{name}-rerank");
            let jobs = at_checkpoints(cfg, c, &method, n, true);
            table.push((method, kind, n, jobs));
        }
    }
    let second_stage: Vec<&Job> = table
        .iter()
        .flat_map(|(_, _, _, s)| s.iter().flatten())
        .collect();
    let done = run_jobs(cfg, &data, &source, &second_stage, &bar)?;
    bar.finish_and_clear();
    for (method, kind, n, per_seed) in &table {
        let evals: Vec<Vec<Evaluation>> = per_seed
            .iter()
            .map(|jobs| jobs.iter().map(|j| done[&j.file].clone()).collect())
            .collect();
        rows.push(row(
            method,
            Some(*kind),
            *n,
            &evals,
            cfg.episodes,
            &TABLE_CHECKPOINTS,
            false,
        ));
    }

    let support = if coupled.is_empty() {
        Vec::new()
    } else {
        support_of(cfg, &data, &source, &coupled)?
    };

    let (steps_per_s, train_seconds) = timings(cfg)?;
    let results = Results {
        env: cfg.env.clone(),
        seeds: cfg.seeds.clone(),
        budget: LearnBudget {
            proposer_steps: cfg.recipe.proposer.steps,
            proposer_hidden: cfg.recipe.proposer.hidden.clone(),
            critic_steps: critics
                .iter()
                .map(|c| (critic_name(c.config.kind).to_string(), c.run.steps))
                .collect(),
            critic_hidden: first.run.hidden.clone(),
            batch: first.run.batch,
            backup_candidates: critics
                .iter()
                .find(|c| c.config.kind == CriticKind::QLearning)
                .map(|c| c.config.backup_candidates),
            transitive_loss: critics
                .iter()
                .find(|c| c.config.kind == CriticKind::Transitive)
                .map(|c| c.config.transitive_loss),
            n_step: critics.iter().map(|c| c.config.n_step).find(|&n| n > 1),
            fm_iql_alpha: critics.iter().find_map(|c| c.config.fm_iql_alpha),
            trl_rpg_lambda: critics.iter().find_map(|c| c.config.trl_rpg_lambda),
            engine: first.run.engine.describe(),
            command: dpx_host::machine::command(),
            cpu: dpx_host::machine::cpu(),
            steps_per_s,
            train_seconds,
        },
        rows,
        support,
    };
    std::fs::write(
        cfg.out.join("results.json"),
        serde_json::to_string_pretty(&results)?,
    )?;
    plot_sweep(cfg, &results)?;
    plot_training(cfg)?;
    Ok(results)
}

/// Anchors and actions per anchor of the support diagnostic.
const SUPPORT_ANCHORS: usize = 8;
const SUPPORT_SAMPLES: usize = 200;

/// The support diagnostic of each seed (`seed-S/support/`, run unless its
/// `support.json` is there): the frozen proposer against its own BC95
/// regions, and each coupled actor (named, with the critic it trained
/// beside) at each of the table's checkpoints; then each policy's share
/// over the seeds.
fn support_of(
    cfg: &LearnConfig,
    data: &Dataset,
    source: &DataSource,
    coupled: &[(&str, &CriticRecipe)],
) -> Result<Vec<SupportSummary>> {
    let policies: Vec<(&str, f64)> = std::iter::once(("bc", 1.0))
        .chain(
            coupled
                .iter()
                .flat_map(|&(name, _)| TABLE_CHECKPOINTS.iter().map(move |&f| (name, f))),
        )
        .collect();
    let mut per_seed = Vec::new();
    for &seed in &cfg.seeds {
        let out = seed_dir(cfg, seed).join("support");
        let file = out.join("support.json");
        if !file.exists() {
            // Trains only what the seed lacks (nothing when its runs are done).
            train_seed(cfg, data, source, seed)?;
            // Jobs that name bundles only: nothing is evaluated.
            let at = |c, f: f64, actor: bool| Job {
                actor,
                ..job(cfg, seed, c, f, 1, "critic", 0, "")
            };
            let bc = bundle(cfg, data, source, &at(coupled[0].1, 1.0, false))?;
            let policies = coupled
                .iter()
                .flat_map(|&(_, c)| TABLE_CHECKPOINTS.iter().map(move |&f| (c, f)))
                .map(|(c, f)| bundle(cfg, data, source, &at(c, f, true)))
                .collect::<Result<_>>()?;
            support::run(&SupportConfig {
                data: cfg.data.clone(),
                bc,
                policies,
                anchors: SUPPORT_ANCHORS,
                samples: SUPPORT_SAMPLES,
                seed,
                out,
            })?;
        }
        let text = std::fs::read_to_string(&file)
            .with_context(|| format!("reading {}", file.display()))?;
        let v: serde_json::Value = serde_json::from_str(&text)?;
        let shares: Vec<f64> = v["rows"]
            .as_array()
            .map(|rows| rows.iter().filter_map(|r| r["outside"].as_f64()).collect())
            .unwrap_or_default();
        ensure!(
            shares.len() == policies.len(),
            "{} does not hold BC and each coupled actor's {} checkpoints",
            file.display(),
            TABLE_CHECKPOINTS.len()
        );
        per_seed.push(shares);
    }
    Ok(policies
        .into_iter()
        .enumerate()
        .map(|(k, (policy, checkpoint))| {
            let xs: Vec<f64> = per_seed.iter().map(|s| s[k]).collect();
            let mean = xs.iter().sum::<f64>() / xs.len() as f64;
            let var = xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / xs.len() as f64;
            SupportSummary {
                policy: policy.into(),
                checkpoint,
                outside_mean: mean,
                outside_std: var.sqrt(),
            }
        })
        .collect())
}

/// `n-sweep.png`: each critic's success against N (N = 1 is BC), BC and
/// random as levels.
fn plot_sweep(cfg: &LearnConfig, r: &Results) -> Result<()> {
    let level = |method: &str| r.rows.iter().find(|x| x.method == method);
    let (bc, random) = (level("bc"), level("random"));
    let lines: Vec<Line> = cfg
        .recipe
        .critics
        .iter()
        .map(|c| {
            let name = critic_name(c.config.kind);
            let mut points: Vec<(f64, f64)> = bc
                .filter(|_| cfg.ns.contains(&1))
                .map(|b| (1.0, 100.0 * b.success_mean))
                .into_iter()
                .collect();
            points.extend(
                r.rows
                    .iter()
                    .filter(|x| {
                        x.sweep && x.method == "rerank" && x.critic.as_deref() == Some(name)
                    })
                    .map(|x| (x.n as f64, 100.0 * x.success_mean)),
            );
            Line {
                label: format!("BC + rerank, {name} critic"),
                points,
            }
        })
        .chain(
            [
                ("fm-iql", "FM-IQL + rerank, its IQL critic (N = 1: FM-IQL)"),
                (
                    "trl-rpg",
                    "TRL-RPG + rerank, its transitive critic (N = 1: TRL-RPG)",
                ),
            ]
            .into_iter()
            .map(|(name, label)| Line {
                label: label.into(),
                points: r
                    .rows
                    .iter()
                    .filter(|x| x.sweep && x.method.starts_with(name))
                    .map(|x| (x.n as f64, 100.0 * x.success_mean))
                    .collect(),
            }),
        )
        .filter(|l| !l.points.is_empty())
        .collect();
    let levels: Vec<Level> = [
        (bc, "BC (N = 1)".to_string()),
        (random, format!("random among {}", cfg.random_n)),
    ]
    .into_iter()
    .filter_map(|(row, label)| {
        row.map(|x| Level {
            label,
            y: 100.0 * x.success_mean,
        })
    })
    .collect();
    let seeds: Vec<String> = cfg.seeds.iter().map(u64::to_string).collect();
    let title = format!(
        "{}: success against N (last checkpoint, {} episodes per task, seeds {})",
        cfg.env,
        cfg.sweep_episodes,
        seeds.join(", ")
    );
    plot::success_against_n(&cfg.out.join("n-sweep.png"), &title, &lines, &levels)
}

/// `training.png`: each network's logged loss against its step, a line per seed.
fn plot_training(cfg: &LearnConfig) -> Result<()> {
    let mut runs = vec![(
        "proposer (flow loss)".to_string(),
        PathBuf::from("proposer"),
        "flow_loss",
    )];
    for c in &cfg.recipe.critics {
        let name = critic_name(c.config.kind);
        runs.push((
            format!("{name} critic (loss)"),
            PathBuf::from(format!("critic-{name}")),
            "loss",
        ));
        let actor = match rival(c) {
            Some("fm-iql") => Some("FM-IQL actor (weighted flow loss)"),
            Some(_) => Some("TRL-RPG actor (critic term + BC)"),
            None => None,
        };
        if let Some(title) = actor {
            runs.push((
                title.to_string(),
                PathBuf::from(format!("critic-{name}")).join(ACTOR_DIR),
                "loss",
            ));
        }
    }
    let mut panels = Vec::new();
    for (title, dir, key) in runs {
        let mut lines = Vec::new();
        for &seed in &cfg.seeds {
            let file = seed_dir(cfg, seed).join(&dir).join("metrics.jsonl");
            let text = std::fs::read_to_string(&file)
                .with_context(|| format!("reading {}", file.display()))?;
            let points = text
                .lines()
                .filter_map(|l| serde_json::from_str::<serde_json::Value>(l).ok())
                .filter_map(|v| Some((v["step"].as_f64()?, v[key].as_f64()?)))
                .collect();
            lines.push(Line {
                label: format!("seed {seed}"),
                points,
            });
        }
        panels.push((title, lines));
    }
    plot::curves(
        &cfg.out.join("training.png"),
        &format!("{}: training", cfg.env),
        &panels,
    )
}

/// The mean training time of each network over the seeds.
fn timings(cfg: &LearnConfig) -> Result<(BTreeMap<String, f64>, BTreeMap<String, f64>)> {
    let mut names = vec![("proposer".to_string(), PathBuf::from("proposer"))];
    for c in &cfg.recipe.critics {
        let name = critic_name(c.config.kind);
        names.push((name.into(), PathBuf::from(format!("critic-{name}"))));
    }
    let (mut speed, mut seconds) = (BTreeMap::new(), BTreeMap::new());
    for (name, dir) in names {
        let mut ts = Vec::new();
        for &seed in &cfg.seeds {
            let file = seed_dir(cfg, seed).join(&dir).join(TIMING);
            let text = std::fs::read_to_string(&file)
                .with_context(|| format!("reading {}", file.display()))?;
            ts.push(serde_json::from_str::<Timing>(&text)?);
        }
        let mean = |f: &dyn Fn(&Timing) -> f64| ts.iter().map(f).sum::<f64>() / ts.len() as f64;
        speed.insert(name.clone(), mean(&|t| t.steps as f64 / t.seconds));
        seconds.insert(name, mean(&|t| t.seconds));
    }
    Ok((speed, seconds))
}

fn seed_dir(cfg: &LearnConfig, seed: u64) -> PathBuf {
    cfg.out.join(format!("seed-{seed}"))
}

fn critic_dir(cfg: &LearnConfig, seed: u64, kind: CriticKind) -> PathBuf {
    seed_dir(cfg, seed).join(format!("critic-{}", critic_name(kind)))
}

/// The run's last checkpoint, if it finished with `steps` steps (and its
/// timing was written).
fn finished(dir: &Path, steps: u64) -> Option<Checkpoint> {
    let ckpt = Checkpoint::load(&dir.join(LAST_CHECKPOINT)).ok()?;
    (ckpt.step == steps && dir.join(TIMING).exists()).then_some(ckpt)
}

/// Trains what seed `seed` still lacks, in two lanes ([`crate::lanes`]).
fn train_seed(cfg: &LearnConfig, data: &Dataset, source: &DataSource, seed: u64) -> Result<()> {
    let multi = indicatif::MultiProgress::new();
    let recipe = cfg.recipe.with_seed(seed);
    let pdir = seed_dir(cfg, seed).join("proposer");
    // Trains into `dir` unless it holds the finished run; a run cut short
    // resumes from its state.
    let resumed =
        |dir: &Path, steps: u64, train: &dyn Fn() -> Result<Checkpoint>| match finished(dir, steps)
        {
            Some(done) => Ok(done),
            None => train(),
        };
    let kinds: Vec<CriticKind> = recipe.critics.iter().map(|c| c.config.kind).collect();
    crate::lanes::train(
        &kinds,
        || {
            let p = &recipe.proposer;
            resumed(&pdir, p.steps, &|| {
                train::proposer::train(data, source, p, &pdir, Some(&multi))
            })
        },
        |k, proposer| {
            let c = &recipe.critics[k];
            let dir = critic_dir(cfg, seed, c.config.kind);
            let run = RunConfig {
                checkpoint_every: c.run.steps / 10,
                ..c.run.clone()
            };
            resumed(&dir, run.steps, &|| {
                train::critic::train(data, source, &run, &c.config, proposer, &dir, Some(&multi))
            })
        },
    )?;
    Ok(())
}

/// The int8 bundle of seed `seed`'s proposer (or, with `actor`, the coupled
/// actor of the same step, TRL-RPG's at one Euler step) with critic `c` at
/// fraction `f` of its training, exported unless it exists.
fn bundle(cfg: &LearnConfig, data: &Dataset, source: &DataSource, j: &Job) -> Result<PathBuf> {
    let (seed, c) = (j.seed, j.critic);
    let step = (j.at * c.run.steps as f64).round() as u64;
    let actor = if j.actor {
        Some(rival(c).context("this critic trained no coupled actor")?)
    } else {
        None
    };
    let name = actor.unwrap_or(critic_name(c.config.kind));
    let dir = seed_dir(cfg, seed).join(format!("bundle-{name}-{step}"));
    if dir.join("manifest.json").exists() {
        return Ok(dir);
    }
    let cdir = critic_dir(cfg, seed, c.config.kind);
    let proposer = if j.actor {
        Checkpoint::load(
            &cdir
                .join(ACTOR_DIR)
                .join(format!("checkpoint-{step}.postcard")),
        )?
    } else {
        Checkpoint::load(&seed_dir(cfg, seed).join("proposer"))?
    };
    let ckpt = cdir.join(format!("checkpoint-{step}.postcard"));
    let critic = Checkpoint::load(&ckpt)?;
    let opts = ExportOptions {
        env: cfg.env.clone(),
        default_n: cfg.random_n as u32,
        // A one-step actor (TRL-RPG's) is a proposer of one Euler step.
        flow_steps: if proposer.role == train::Role::OneStepActor {
            1
        } else {
            c.config.flow_steps as u32
        },
        noise_seed: seed,
    };
    let calibration =
        Int8Calibration::from_dataset(data, source, &proposer, CALIBRATION_CONTEXTS, seed)?;
    export(&proposer, &critic, &opts, Some(&calibration), &dir)?;
    Ok(dir)
}

/// Seed by seed, the jobs of critic `c` at N = `n` at each of the table's
/// checkpoints, in files named by `prefix`.
fn at_checkpoints<'a>(
    cfg: &LearnConfig,
    c: &'a CriticRecipe,
    prefix: &str,
    n: usize,
    actor: bool,
) -> Vec<Vec<Job<'a>>> {
    cfg.seeds
        .iter()
        .map(|&seed| {
            TABLE_CHECKPOINTS
                .iter()
                .map(|&f| {
                    let name = format!("table-{prefix}-n{n}-{:.0}.json", 100.0 * f);
                    Job {
                        actor,
                        ..job(cfg, seed, c, f, n, "critic", cfg.episodes, &name)
                    }
                })
                .collect()
        })
        .collect()
}

#[allow(clippy::too_many_arguments)]
fn job<'a>(
    cfg: &LearnConfig,
    seed: u64,
    critic: &'a CriticRecipe,
    at: f64,
    n: usize,
    select: &'static str,
    episodes: usize,
    name: &str,
) -> Job<'a> {
    Job {
        critic,
        actor: false,
        at,
        n,
        select,
        episodes,
        seed,
        file: seed_dir(cfg, seed).join("eval").join(name),
    }
}

/// Runs the jobs whose result files are missing, two at a time, and returns
/// every job's evaluation by result file. Only the seeds of those jobs are
/// trained (where their runs are not finished) and only their bundles
/// exported: a seed whose evaluations are all on file needs neither its
/// checkpoints nor its bundles.
fn run_jobs(
    cfg: &LearnConfig,
    data: &Dataset,
    source: &DataSource,
    jobs: &[&Job],
    bar: &indicatif::ProgressBar,
) -> Result<std::collections::HashMap<PathBuf, Evaluation>> {
    let read = |j: &Job| -> Option<Evaluation> {
        let text = std::fs::read_to_string(&j.file).ok()?;
        serde_json::from_str(&text).ok()
    };
    let todo: Vec<&&Job> = jobs.iter().filter(|j| read(j).is_none()).collect();
    let mut seeds: Vec<u64> = todo.iter().map(|j| j.seed).collect();
    seeds.sort_unstable();
    seeds.dedup();
    for seed in seeds {
        train_seed(cfg, data, source, seed)?;
    }
    let todo = todo
        .into_iter()
        .map(|j| Ok((*j, bundle(cfg, data, source, j)?)))
        .collect::<Result<Vec<_>>>()?;
    bar.inc_length(todo.iter().map(|(j, _)| (5 * j.episodes) as u64).sum());
    let next = Mutex::new(todo.into_iter());
    std::thread::scope(|s| -> Result<()> {
        let lanes: Vec<_> = (0..2)
            .map(|lane| {
                let next = &next;
                s.spawn(move || -> Result<()> {
                    loop {
                        let Some((j, bundle)) = next.lock().expect("no panics while held").next()
                        else {
                            return Ok(());
                        };
                        let e = evaluate(cfg, j, &bundle, lane)?;
                        bar.inc((5 * j.episodes) as u64);
                        if let Some(dir) = j.file.parent() {
                            std::fs::create_dir_all(dir)?;
                        }
                        std::fs::write(&j.file, serde_json::to_string(&e)?)?;
                    }
                })
            })
            .collect();
        for l in lanes {
            l.join().expect("evaluation thread panicked")?;
        }
        Ok(())
    })?;
    jobs.iter()
        .map(|j| {
            let e = read(j).with_context(|| format!("no result in {}", j.file.display()))?;
            Ok((j.file.clone(), e))
        })
        .collect()
}

/// Serves the job's bundle and runs OGBench's protocol against it.
fn evaluate(cfg: &LearnConfig, j: &Job, bundle: &Path, lane: usize) -> Result<Evaluation> {
    let service = format!("bench-learn-{}-{lane}", std::process::id());
    // The server's own words go beside the result, for when it refuses the bundle.
    let log = j.file.with_extension("server.log");
    let options = ServeOptions {
        backend: Some(EdgeBackend::NativeInt8),
        // One server per core where there are two.
        cpu: std::thread::available_parallelism()
            .is_ok_and(|n| n.get() >= 2)
            .then_some(lane),
        log: Some(log.clone()),
    };
    let _server = served::serve(&cfg.edge_bin, bundle, &service, &options)?;
    let out = Command::new(&cfg.python)
        .arg(&cfg.eval_script)
        .args(["--env", &cfg.env, "--service", &service])
        .args(["--n", &j.n.to_string(), "--select", j.select])
        .args(["--episodes", &j.episodes.to_string()])
        .args(["--seed", &j.seed.to_string()])
        .stderr(Stdio::piped())
        .output()
        .with_context(|| format!("running {}", cfg.python.display()))?;
    ensure!(
        out.status.success(),
        "{} failed on {}: {}\nthe server said: {}",
        cfg.eval_script.display(),
        bundle.display(),
        String::from_utf8_lossy(&out.stderr),
        std::fs::read_to_string(&log).unwrap_or_default()
    );
    serde_json::from_slice(&out.stdout)
        .with_context(|| format!("{} printed no result", cfg.eval_script.display()))
}

/// A row from per-seed evaluations (each seed: one per checkpoint).
fn row(
    method: &str,
    critic: Option<CriticKind>,
    n: usize,
    per_seed: &[Vec<Evaluation>],
    episodes: usize,
    checkpoints: &[f64],
    sweep: bool,
) -> ResultRow {
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
    let seed_success: Vec<f64> = per_seed
        .iter()
        .map(|evals| mean(&evals.iter().map(|e| e.success).collect::<Vec<_>>()))
        .collect();
    let m = mean(&seed_success);
    let var = seed_success.iter().map(|s| (s - m).powi(2)).sum::<f64>() / seed_success.len() as f64;
    let tasks = per_seed[0][0].per_task.len();
    let per_task = (0..tasks)
        .map(|t| {
            mean(
                &per_seed
                    .iter()
                    .flatten()
                    .map(|e| e.per_task[t])
                    .collect::<Vec<_>>(),
            )
        })
        .collect();
    let score_per_task = (0..tasks)
        .map(|t| {
            let scores = per_seed
                .iter()
                .flatten()
                .map(|e| e.score_per_task.get(t).copied().flatten())
                .collect::<Option<Vec<f64>>>()?;
            Some(mean(&scores))
        })
        .collect();
    ResultRow {
        method: method.into(),
        critic: critic.map(|k| critic_name(k).into()),
        n,
        success_mean: m,
        success_std: var.sqrt(),
        per_task,
        score_per_task,
        episodes_per_task: episodes,
        checkpoints: checkpoints.to_vec(),
        sweep,
    }
}

/// The results as a table for people: the table's rows, then the sweep.
pub fn table(r: &Results) -> String {
    let mut out = format!(
        "{} over seeds {:?} (success %, mean +- std over seeds)\n",
        r.env, r.seeds
    );
    out += &format!("{:<26} {:>4} {:>14}  per task\n", "method", "N", "success");
    let mut rows: Vec<&ResultRow> = r.rows.iter().filter(|x| !x.sweep).collect();
    rows.extend(r.rows.iter().filter(|x| x.sweep));
    for x in rows {
        let name = match (x.method.as_str(), &x.critic) {
            ("rerank", Some(c)) => format!("rerank {c}"),
            ("fm-iql-rerank", Some(c)) => format!("fm-iql + rerank {c}"),
            ("trl-rpg-rerank", Some(c)) => format!("trl-rpg + rerank {c}"),
            (method, _) => method.to_string(),
        };
        let name = if x.sweep {
            format!("{name} (sweep)")
        } else {
            name
        };
        let tasks: Vec<String> = x
            .per_task
            .iter()
            .map(|t| format!("{:.0}", 100.0 * t))
            .collect();
        out += &format!(
            "{:<26} {:>4} {:>6.1} +- {:>4.1}  {}\n",
            name,
            x.n,
            100.0 * x.success_mean,
            100.0 * x.success_std,
            tasks.join(" ")
        );
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn specs(s: &str) -> Vec<String> {
        s.split(',').map(String::from).collect()
    }

    #[test]
    fn critic_steps_take_a_count_for_all_and_one_per_critic() {
        let s = specs("32000,transitive=128000");
        assert_eq!(steps_of(&s, CriticKind::Transitive).unwrap(), 128_000);
        assert_eq!(steps_of(&s, CriticKind::Iql).unwrap(), 32_000);
        // A critic's own count wins wherever it stands; the last bare count is the rest's.
        let s = specs("q-learning=20,10,40");
        assert_eq!(steps_of(&s, CriticKind::QLearning).unwrap(), 20);
        assert_eq!(steps_of(&s, CriticKind::Iql).unwrap(), 40);
    }

    #[test]
    fn critic_steps_refuse_what_they_cannot_read() {
        let err = |s: &str, k| steps_of(&specs(s), k).unwrap_err().to_string();
        assert!(err("iql=10", CriticKind::Transitive).contains("no count for the transitive"));
        assert!(err("sarsa=10", CriticKind::Iql).contains("no critic \"sarsa\""));
        assert!(err("iql=ten", CriticKind::Iql).contains("whole number"));
    }
}
