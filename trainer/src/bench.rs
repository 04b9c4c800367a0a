//! `dpx bench train`: training steps per second, dpx beside the PyTorch
//! reference (`scripts/torch_train_bench.py`), case by case.
//!
//! Each case runs dpx's real training step (sampling its batch from a
//! synthetic dataset of the case's dimensions included) on one core while
//! the PyTorch script runs the same step on the other, both single-threaded,
//! started together after their warm-up: noise on this shared machine hits
//! both sides of a ratio alike. PyTorch's batches are drawn ahead of time,
//! so its figure leaves sampling out.

use crate::data::Dataset;
use crate::train::backup::BANK_BATCHES;
use crate::train::critic::{CriticConfig, CriticTrainer};
use crate::train::engine::{Backend, CandleNets, Engine, Ensemble, Fused};
use crate::train::proposer::ProposerTrainer;
use crate::train::{Checkpoint, DataSource, Role, RunConfig};
use anyhow::{bail, Context, Result};
use dpx_shared::CriticKind;
use rand::{RngExt, SeedableRng};
use serde::Serialize;
use std::io::{BufRead, BufReader, Write};
use std::path::PathBuf;
use std::process::{Child, ChildStdin, ChildStdout, Command, Stdio};
use std::time::{Duration, Instant};

/// What one step trains.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Case {
    /// The flow-matching proposer.
    Proposer,
    /// The twin transitive critic with its targets.
    CriticTransitive,
    /// The twin IQL critic, its value network and targets.
    CriticIql,
    /// The twin Q-learning critic and its targets, backed up through a
    /// frozen proposer's banked candidates (their renewal included).
    CriticQLearning,
}

impl Case {
    /// The name the JSON and the PyTorch script use.
    pub fn name(self) -> &'static str {
        match self {
            Self::Proposer => "proposer",
            Self::CriticTransitive => "critic-transitive",
            Self::CriticIql => "critic-iql",
            Self::CriticQLearning => "critic-q-learning",
        }
    }
}

/// Observation (= goal) and action widths.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Dims {
    /// OGBench's point maze: 2, 2.
    Pointmaze,
    /// The paper's manipulation size: 29, 8.
    Paper,
}

impl Dims {
    /// The name the JSON and the PyTorch script use.
    pub fn name(self) -> &'static str {
        match self {
            Self::Pointmaze => "pointmaze",
            Self::Paper => "paper",
        }
    }

    /// (observation, action) widths.
    pub fn widths(self) -> (usize, usize) {
        match self {
            Self::Pointmaze => (2, 2),
            Self::Paper => (29, 8),
        }
    }
}

/// The PyTorch side.
#[derive(Debug, Clone)]
pub struct TorchReference {
    /// A Python that has `torch`.
    pub python: PathBuf,
    /// `scripts/torch_train_bench.py`.
    pub script: PathBuf,
}

/// What to measure.
#[derive(Debug, Clone)]
pub struct BenchConfig {
    /// Cases, each at every dims and width.
    pub cases: Vec<Case>,
    /// Dimensions.
    pub dims: Vec<Dims>,
    /// Hidden widths (3 layers).
    pub widths: Vec<usize>,
    /// Batch size.
    pub batch: usize,
    /// Timed seconds per case and side.
    pub seconds: f64,
    /// Untimed steps before.
    pub warmup: u64,
    /// dpx's backend.
    pub engine: Engine,
    /// The reference, if it is to run.
    pub torch: Option<TorchReference>,
}

/// One case's figures.
#[derive(Debug, Clone, Serialize)]
pub struct Row {
    /// What was trained.
    pub case: Case,
    /// At which dimensions.
    pub dims: Dims,
    /// Hidden width.
    pub width: usize,
    /// Batch size.
    pub batch: usize,
    /// dpx's steps per second.
    pub steps_per_s: f64,
    /// PyTorch's, in the same run.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub torch_steps_per_s: Option<f64>,
    /// dpx over PyTorch.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub speedup: Option<f64>,
}

/// The whole run.
#[derive(Debug, Clone, Serialize)]
pub struct Report {
    /// One row per case, dims and width.
    pub results: Vec<Row>,
    /// dpx's backend and kernels.
    pub engine: String,
    /// The command that ran.
    pub command: String,
    /// The CPU it ran on.
    pub cpu: String,
    /// PyTorch's version, when it ran.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub torch: Option<String>,
}

/// Runs every case; `on_row` sees each row as it is measured.
pub fn run(cfg: &BenchConfig, mut on_row: impl FnMut(&Row)) -> Result<Report> {
    let two_cores = std::thread::available_parallelism().map_or(1, |n| n.get()) >= 2;
    if cfg.torch.is_some() && !two_cores {
        eprintln!("warning: one CPU: dpx and PyTorch share it, each ratio still compares them in the same moments");
    }
    let mut report = Report {
        results: Vec::new(),
        engine: cfg.engine.describe(),
        command: dpx_host::machine::command(),
        cpu: dpx_host::machine::cpu(),
        torch: None,
    };
    for &dims in &cfg.dims {
        let data = synthetic_dataset(dims);
        for &case in &cfg.cases {
            for &width in &cfg.widths {
                let mut torch = match &cfg.torch {
                    Some(t) => Some(TorchRun::start(t, case, dims, width, cfg, two_cores)?),
                    None => None,
                };
                if two_cores {
                    dpx_host::affinity::pin_current_thread(0)?;
                }
                let dpx = measure(&data, case, width, cfg, || match torch.as_mut() {
                    Some(t) => t.go(),
                    None => Ok(()),
                });
                if two_cores {
                    dpx_host::affinity::unpin_current_thread()?;
                }
                let steps_per_s = dpx?;
                let torch_steps_per_s = match torch {
                    Some(t) => {
                        let (sps, version) = t.finish()?;
                        report.torch = Some(version);
                        Some(sps)
                    }
                    None => None,
                };
                let row = Row {
                    case,
                    dims,
                    width,
                    batch: cfg.batch,
                    steps_per_s,
                    torch_steps_per_s,
                    speedup: torch_steps_per_s.map(|t| steps_per_s / t),
                };
                on_row(&row);
                report.results.push(row);
            }
        }
    }
    Ok(report)
}

/// A navigate-like dataset of the given widths: 200 episodes of 500 rows,
/// a random walk driven by uniform actions. Only its shapes matter here.
pub fn synthetic_dataset(dims: Dims) -> Dataset {
    let (od, ad) = dims.widths();
    let (episodes, len) = (200, 500);
    let mut rng = rand::rngs::StdRng::seed_from_u64(7);
    let (mut obs, mut act, mut term) = (Vec::new(), Vec::new(), Vec::new());
    for _ in 0..episodes {
        let mut s: Vec<f32> = (0..od).map(|_| rng.random_range(-1.0..1.0)).collect();
        for t in 0..len {
            let a: Vec<f32> = (0..ad).map(|_| rng.random_range(-1.0..1.0)).collect();
            obs.extend_from_slice(&s);
            act.extend_from_slice(&a);
            term.push(t + 1 == len);
            for (k, v) in s.iter_mut().enumerate() {
                *v += 0.1 * a[k % ad];
            }
        }
    }
    Dataset::from_arrays(std::path::Path::new("synthetic"), od, obs, ad, act, term)
        .expect("a well-formed synthetic dataset")
}

fn measure(
    data: &Dataset,
    case: Case,
    width: usize,
    cfg: &BenchConfig,
    go: impl FnOnce() -> Result<()>,
) -> Result<f64> {
    let run = RunConfig {
        batch: cfg.batch,
        checkpoint_every: u64::MAX,
        ..RunConfig::new(0, vec![width; 3], 0, cfg.engine)
    };
    match cfg.engine.backend {
        Backend::Fused => measure_on::<Fused>(data, case, &run, cfg, go),
        Backend::Candle => measure_on::<CandleNets>(data, case, &run, cfg, go),
    }
}

fn measure_on<E: Ensemble>(
    data: &Dataset,
    case: Case,
    run: &RunConfig,
    cfg: &BenchConfig,
    go: impl FnOnce() -> Result<()>,
) -> Result<f64> {
    let time = |step: &mut dyn FnMut() -> Result<()>,
                go: Box<dyn FnOnce() -> Result<()> + '_>|
     -> Result<f64> {
        for _ in 0..cfg.warmup {
            step()?;
        }
        go()?;
        let (t0, limit) = (Instant::now(), Duration::from_secs_f64(cfg.seconds));
        let mut n = 0u64;
        while t0.elapsed() < limit {
            step()?;
            n += 1;
        }
        Ok(n as f64 / t0.elapsed().as_secs_f64())
    };
    match case {
        Case::Proposer => {
            let mut t = ProposerTrainer::<E>::new(data, run)?;
            time(&mut || t.step().map(|_| ()), Box::new(go))
        }
        Case::CriticTransitive | Case::CriticIql => {
            let kind = if case == Case::CriticIql {
                CriticKind::Iql
            } else {
                CriticKind::Transitive
            };
            let mut t = CriticTrainer::<E>::new(data, run, &CriticConfig::default_for(kind), None)?;
            time(&mut || t.step().map(|_| ()), Box::new(go))
        }
        Case::CriticQLearning => {
            // An untrained proposer of the same width costs what a trained one does.
            let p = ProposerTrainer::<E>::new(data, run)?;
            let source = DataSource {
                name: "synthetic".into(),
                sha256: String::new(),
            };
            let proposer =
                Checkpoint::new(Role::Proposer, 0, p.nets()?, p.normalizer(), &source, run);
            let ccfg = CriticConfig::default_for(CriticKind::QLearning);
            let mut t = CriticTrainer::<E>::new(data, run, &ccfg, Some(&proposer))?;
            // Fill the candidate bank first: the timed steps are the steady ones.
            for _ in 0..BANK_BATCHES {
                t.step()?;
            }
            time(&mut || t.step().map(|_| ()), Box::new(go))
        }
    }
}

/// The PyTorch script for one case, waiting at its start line.
struct TorchRun {
    child: Child,
    stdin: ChildStdin,
    stdout: BufReader<ChildStdout>,
}

impl TorchRun {
    fn start(
        t: &TorchReference,
        case: Case,
        dims: Dims,
        width: usize,
        cfg: &BenchConfig,
        pin: bool,
    ) -> Result<Self> {
        let mut cmd = Command::new(&t.python);
        cmd.arg(&t.script)
            .args(["--cases", case.name(), "--dims", dims.name()])
            .args([
                "--widths",
                &width.to_string(),
                "--batch",
                &cfg.batch.to_string(),
            ])
            .args([
                "--seconds",
                &cfg.seconds.to_string(),
                "--warmup",
                &cfg.warmup.to_string(),
            ])
            .args(["--json", "--sync"]);
        if pin {
            cmd.args(["--cpu", "1"]);
        }
        let mut child = cmd
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .spawn()
            .with_context(|| format!("starting {} {}", t.python.display(), t.script.display()))?;
        let stdin = child.stdin.take().context("no stdin")?;
        let mut stdout = BufReader::new(child.stdout.take().context("no stdout")?);
        let mut line = String::new();
        stdout.read_line(&mut line)?;
        if line.trim() != "ready" {
            bail!(
                "the PyTorch script did not start (it said {line:?}; is torch installed for {}?)",
                t.python.display()
            );
        }
        Ok(Self {
            child,
            stdin,
            stdout,
        })
    }

    fn go(&mut self) -> Result<()> {
        writeln!(self.stdin, "go")?;
        Ok(self.stdin.flush()?)
    }

    fn finish(mut self) -> Result<(f64, String)> {
        let mut line = String::new();
        self.stdout.read_line(&mut line)?;
        let status = self.child.wait()?;
        if !status.success() {
            bail!("the PyTorch script failed ({status})");
        }
        let v: serde_json::Value =
            serde_json::from_str(&line).context("reading the PyTorch script's JSON")?;
        let sps = v["results"][0]["steps_per_s"]
            .as_f64()
            .context("no steps_per_s in the PyTorch output")?;
        Ok((sps, v["torch"].as_str().unwrap_or("?").to_string()))
    }
}
