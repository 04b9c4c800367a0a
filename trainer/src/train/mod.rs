//! Training: the flow-matching proposer ([`proposer`]) and the critics
//! ([`critic`]), each in its own run directory with a config, a metrics log
//! (`metrics.jsonl`) and checkpoints. Batches come from [`batch`], losses
//! and their output gradients from [`loss`], and the networks train on one
//! of the backends of [`engine`].

pub mod backup;
pub mod batch;
pub mod coupled;
pub mod critic;
pub mod engine;
pub mod loss;
pub mod proposer;
pub mod resume;

use crate::data::Dataset;
use anyhow::{Context, Result};
use dpx_shared::{CriticKind, NetSpec};
use engine::Engine;
use serde::{Deserialize, Serialize};
use std::io::Write;
use std::path::{Path, PathBuf};

/// Settings shared by every training run.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct RunConfig {
    /// Gradient steps.
    pub steps: u64,
    /// Batch size.
    pub batch: usize,
    /// Adam learning rate (the schedule's start).
    pub lr: f64,
    /// How the learning rate moves over the run's steps.
    pub lr_schedule: LrSchedule,
    /// Hidden widths.
    pub hidden: Vec<usize>,
    /// Seed of initialization and sampling.
    pub seed: u64,
    /// Discount.
    pub gamma: f64,
    /// Polyak rate of target networks (critics only).
    pub tau: f64,
    /// Checkpoint every this many steps (and at the end).
    pub checkpoint_every: u64,
    /// Which backend trains, in which precision.
    pub engine: Engine,
}

/// How the learning rate moves over a run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum LrSchedule {
    /// The same rate at every step.
    Constant,
    /// From the rate down to zero along half a cosine: the last steps move
    /// the weights least, so the run ends on a settled network rather than
    /// wherever the last minibatches left it. (The quickstart's transitive
    /// critic decided much worse so settled, over three seeds.)
    Cosine,
}

impl LrSchedule {
    /// The rate of step `step` (1-based) of `steps`, starting from `lr`.
    pub fn at(self, lr: f64, step: u64, steps: u64) -> f64 {
        match self {
            Self::Constant => lr,
            Self::Cosine => {
                let done = (step.saturating_sub(1)) as f64 / steps.max(1) as f64;
                0.5 * lr * (1.0 + (std::f64::consts::PI * done).cos())
            }
        }
    }
}

impl RunConfig {
    /// Rows per batch, unless a recipe says otherwise.
    pub const BATCH: usize = 256;
    /// Adam's learning rate, unless a recipe says otherwise.
    pub const LR: f64 = 3e-4;
    /// The discount.
    pub const GAMMA: f64 = 0.99;
    /// Polyak rate of the critics' target networks.
    pub const TAU: f64 = 0.005;
    /// Steps between checkpoints.
    pub const CHECKPOINT_EVERY: u64 = 10_000;

    /// `steps` steps of a network of `hidden` widths on `engine`, every
    /// other setting the default above: the one place a run's
    /// configuration is made, by every command and recipe.
    pub fn new(steps: u64, hidden: Vec<usize>, seed: u64, engine: Engine) -> Self {
        Self {
            steps,
            batch: Self::BATCH,
            lr: Self::LR,
            lr_schedule: LrSchedule::Constant,
            hidden,
            seed,
            gamma: Self::GAMMA,
            tau: Self::TAU,
            checkpoint_every: Self::CHECKPOINT_EVERY,
            engine,
        }
    }

    /// The learning rate of step `step` (1-based).
    pub fn lr_at(&self, step: u64) -> f64 {
        self.lr_schedule.at(self.lr, step, self.steps)
    }

    /// Refuses settings a run cannot train with, before anything is built.
    pub fn check(&self) -> Result<()> {
        anyhow::ensure!(self.batch >= 1, "the batch must hold at least one row");
        anyhow::ensure!(
            self.checkpoint_every >= 1,
            "checkpoints must come every 1 or more steps, got {}",
            self.checkpoint_every
        );
        anyhow::ensure!(
            self.hidden.iter().all(|&w| w >= 1),
            "every hidden layer needs a width of at least 1, got {:?}",
            self.hidden
        );
        anyhow::ensure!(
            self.lr.is_finite() && self.lr > 0.0,
            "the learning rate must be a positive number, got {}",
            self.lr
        );
        anyhow::ensure!(
            self.gamma > 0.0 && self.gamma < 1.0,
            "the discount must lie in (0, 1), got {}",
            self.gamma
        );
        anyhow::ensure!(
            self.tau > 0.0 && self.tau <= 1.0,
            "the Polyak rate must lie in (0, 1], got {}",
            self.tau
        );
        Ok(())
    }
}

/// Observation standardization, computed from the dataset.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct Normalizer {
    /// Per-dimension mean.
    pub mean: Vec<f32>,
    /// Per-dimension standard deviation.
    pub std: Vec<f32>,
}

impl Normalizer {
    /// Statistics of the dataset's observations.
    pub fn of(data: &Dataset) -> Self {
        let (mean, std) = data.obs_stats();
        Self { mean, std }
    }

    /// Appends the standardized `x` to `out`, with the same arithmetic as the edge.
    pub fn push(&self, x: &[f32], out: &mut Vec<f32>) {
        let start = out.len();
        out.resize(start + x.len(), 0.0);
        dpx_shared::standardize(x, &self.mean, &self.std, &mut out[start..]);
    }
}

/// What a checkpoint holds.
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq, Eq)]
pub enum Role {
    /// Flow-matching velocity field.
    Proposer,
    /// Critic ensemble of this kind.
    Critic(CriticKind),
    /// A one-step actor in the proposer's layout: its action is
    /// `x0 + f(s, g, x0, 0)`, a proposer of one Euler step (TRL-RPG's).
    OneStepActor,
}

/// One network's shape and flat parameters.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct NetParams {
    /// Shape.
    pub spec: NetSpec,
    /// Flat parameters in the shared layout.
    pub params: Vec<f32>,
}

/// A training checkpoint (postcard), enough to export a bundle from.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Checkpoint {
    /// What it is.
    pub role: Role,
    /// Steps trained.
    pub step: u64,
    /// Networks: the proposer, or the critic members.
    pub nets: Vec<NetParams>,
    /// Observation (and goal) standardization used in training.
    pub normalizer: Normalizer,
    /// Dataset file name.
    pub dataset: String,
    /// Dataset SHA-256 (hex).
    pub dataset_sha256: String,
    /// The run's settings.
    pub config: RunConfig,
}

/// File name of a run's last checkpoint.
pub const LAST_CHECKPOINT: &str = "checkpoint.postcard";

impl Checkpoint {
    /// Wraps trained networks.
    pub fn new(
        role: Role,
        step: u64,
        nets: Vec<NetParams>,
        normalizer: &Normalizer,
        source: &DataSource,
        config: &RunConfig,
    ) -> Self {
        Self {
            role,
            step,
            nets,
            normalizer: normalizer.clone(),
            dataset: source.name.clone(),
            dataset_sha256: source.sha256.clone(),
            config: config.clone(),
        }
    }

    /// Reads a checkpoint file, or a run directory's last checkpoint.
    pub fn load(path: &Path) -> Result<Self> {
        let file = if path.is_dir() {
            path.join(LAST_CHECKPOINT)
        } else {
            path.to_path_buf()
        };
        let bytes = std::fs::read(&file)
            .with_context(|| format!("reading checkpoint {}", file.display()))?;
        let c: Self = postcard::from_bytes(&bytes)
            .with_context(|| format!("{} is not a dpx checkpoint", file.display()))?;
        c.check()
            .with_context(|| format!("checkpoint {}", file.display()))?;
        Ok(c)
    }

    /// Refuses networks that cannot be this checkpoint's: none at all,
    /// members of different shapes, widths of zero, parameters that do not
    /// fill their shape, or standardization of mismatched lengths.
    pub fn check(&self) -> Result<()> {
        let first = self.nets.first().context("it holds no networks")?;
        first
            .spec
            .check_widths()
            .map_err(|e| anyhow::anyhow!("{e}"))?;
        for (i, net) in self.nets.iter().enumerate() {
            anyhow::ensure!(
                net.spec == first.spec,
                "member {i}'s shape differs from member 0's"
            );
            anyhow::ensure!(
                net.params.len() == net.spec.param_count(),
                "member {i} has {} parameters where its shape has {}",
                net.params.len(),
                net.spec.param_count()
            );
        }
        anyhow::ensure!(
            self.normalizer.mean.len() == self.normalizer.std.len(),
            "its standardization has {} means and {} deviations",
            self.normalizer.mean.len(),
            self.normalizer.std.len()
        );
        Ok(())
    }

    pub(crate) fn save(&self, path: &Path) -> Result<()> {
        std::fs::write(path, postcard::to_allocvec(self)?)
            .with_context(|| format!("writing {}", path.display()))
    }
}

/// The dataset a run trains on, identified for provenance.
#[derive(Debug, Clone)]
pub struct DataSource {
    /// File name.
    pub name: String,
    /// SHA-256 of the file (hex).
    pub sha256: String,
}

impl DataSource {
    /// Identifies the dataset file at `path`.
    pub fn of(path: &Path) -> Result<Self> {
        let bytes = std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
        let name = path
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default();
        Ok(Self {
            name,
            sha256: dpx_shared::manifest::Sha256::of(&bytes).to_string(),
        })
    }
}

/// How long a finished training took ([`TIMING`] in its directory), over
/// every resumption, so that a resumed sweep still reports it.
#[derive(Debug, Clone, Copy, Serialize, Deserialize)]
pub struct Timing {
    /// Steps trained.
    pub steps: u64,
    /// Seconds of training, the steps a resumed run took again after its
    /// last state not counted.
    pub seconds: f64,
}

/// File name of a finished run's [`Timing`].
pub const TIMING: &str = "timing.json";

/// A run directory: config, metrics log, checkpoints, the state a run cut
/// short resumes from ([`resume`]) and, once finished, its [`Timing`].
pub struct RunDir {
    dir: PathBuf,
    metrics: std::io::BufWriter<std::fs::File>,
    /// `config.json`'s text, which a saved state must match.
    config: String,
    /// The dataset's SHA-256, which a saved state must match too.
    dataset_sha256: String,
    /// Training seconds behind the state taken up, and since.
    seconds_before: f64,
    opened: std::time::Instant,
}

impl RunDir {
    /// Opens `dir` for a run with `config` on `source`. Where a run with
    /// the same settings and dataset left its state, returns that state for
    /// the trainer to take up, with the metrics log cut back to its step;
    /// otherwise starts the directory afresh, removing any other run's
    /// state.
    pub fn open(
        dir: &Path,
        config: &impl Serialize,
        source: &DataSource,
    ) -> Result<(Self, Option<resume::TrainerState>)> {
        let text = serde_json::to_string_pretty(config)?;
        let state = resume::RunState::load(dir, &text, &source.sha256)?;
        if state.is_none() {
            // Another run's state: this run starts afresh over it.
            resume::RunState::remove(dir)?;
        }
        let upto = state.as_ref().map(|s| s.trainer.step);
        let mut run = Self::with_log(dir, text, upto)?;
        run.dataset_sha256 = source.sha256.clone();
        run.seconds_before = state.as_ref().map_or(0.0, |s| s.seconds);
        Ok((run, state.map(|s| s.trainer)))
    }

    /// A directory whose run's state another one keeps (a coupled actor's,
    /// beside its critic's): fresh, or with its metrics log cut back to
    /// `resumed_at` when that run resumed there.
    pub fn beside(dir: &Path, config: &impl Serialize, resumed_at: Option<u64>) -> Result<Self> {
        Self::with_log(dir, serde_json::to_string_pretty(config)?, resumed_at)
    }

    /// Creates `dir`, writes the config and opens the metrics log: empty,
    /// or kept up to step `upto`.
    fn with_log(dir: &Path, config: String, upto: Option<u64>) -> Result<Self> {
        std::fs::create_dir_all(dir)
            .with_context(|| format!("creating run directory {}", dir.display()))?;
        std::fs::write(dir.join("config.json"), &config)?;
        let log = dir.join("metrics.jsonl");
        let kept = match upto {
            Some(step) => logged_up_to(&log, step)?,
            None => String::new(),
        };
        std::fs::write(&log, kept).with_context(|| format!("writing {}", log.display()))?;
        let file = std::fs::OpenOptions::new().append(true).open(&log)?;
        Ok(Self {
            dir: dir.to_path_buf(),
            metrics: std::io::BufWriter::new(file),
            config,
            dataset_sha256: String::new(),
            seconds_before: 0.0,
            opened: std::time::Instant::now(),
        })
    }

    /// Appends one line of metrics, flushed so that a run can be followed
    /// with `tail -f`.
    pub fn log(&mut self, value: serde_json::Value) -> Result<()> {
        writeln!(self.metrics, "{value}")?;
        Ok(self.metrics.flush()?)
    }

    /// Writes a checkpoint as `checkpoint-<step>.postcard` and as the last checkpoint.
    pub fn checkpoint(&mut self, ckpt: &Checkpoint, last: bool) -> Result<()> {
        self.metrics.flush()?;
        ckpt.save(&self.dir.join(format!("checkpoint-{}.postcard", ckpt.step)))?;
        if last {
            ckpt.save(&self.dir.join(LAST_CHECKPOINT))?;
        }
        Ok(())
    }

    /// Seconds of training so far, over every resumption.
    fn seconds(&self) -> f64 {
        self.seconds_before + self.opened.elapsed().as_secs_f64()
    }

    /// Saves the trainer's state for a run cut short to resume from; a
    /// backend without one saves nothing, and such a run starts over.
    pub fn save_state(&self, trainer: Option<resume::TrainerState>) -> Result<()> {
        let Some(trainer) = trainer else {
            return Ok(());
        };
        resume::RunState {
            config: self.config.clone(),
            dataset_sha256: self.dataset_sha256.clone(),
            seconds: self.seconds(),
            trainer,
        }
        .save(&self.dir)
    }

    /// The run finished after `steps` steps: writes its [`Timing`], and
    /// nothing is left to resume.
    pub fn finish(&self, steps: u64) -> Result<()> {
        let timing = Timing {
            steps,
            seconds: self.seconds(),
        };
        std::fs::write(self.dir.join(TIMING), serde_json::to_string(&timing)?)?;
        resume::RunState::remove(&self.dir)
    }
}

/// The lines of the metrics log `log` up to step `step` (the log of the
/// steps a resumed run takes up); none when there is no log.
fn logged_up_to(log: &Path, step: u64) -> Result<String> {
    let text = match std::fs::read_to_string(log) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(String::new()),
        Err(e) => return Err(e).with_context(|| format!("reading {}", log.display())),
    };
    let mut kept = String::new();
    for line in text.lines() {
        let logged: serde_json::Value = match serde_json::from_str(line) {
            Ok(v) => v,
            // A line cut off when the run was stopped.
            Err(_) => break,
        };
        if logged["step"].as_u64().is_none_or(|s| s > step) {
            break;
        }
        kept.push_str(line);
        kept.push('\n');
    }
    Ok(kept)
}

/// A progress bar for `steps` steps, hidden when stderr is not a terminal.
pub fn progress(
    multi: Option<&indicatif::MultiProgress>,
    steps: u64,
    label: &str,
) -> indicatif::ProgressBar {
    let style = indicatif::ProgressStyle::with_template(
        "{prefix:>10} [{bar:30}] {pos}/{len} {per_sec} eta {eta} {msg}",
    )
    .expect("valid template")
    .progress_chars("=> ");
    let bar = indicatif::ProgressBar::new(steps)
        .with_style(style)
        .with_prefix(label.to_string());
    match multi {
        Some(m) => m.add(bar),
        None => bar,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_cosine_schedule_starts_at_the_rate_and_ends_near_zero() {
        let lr = 3e-4;
        assert_eq!(LrSchedule::Constant.at(lr, 70, 100), lr);
        let at = |step| LrSchedule::Cosine.at(lr, step, 100);
        assert_eq!(at(1), lr);
        assert!((at(51) - lr / 2.0).abs() < 1e-12, "{}", at(51));
        assert!(at(100) > 0.0 && at(100) < lr * 1e-3, "{}", at(100));
        assert!((1..100).all(|s| at(s + 1) < at(s)));
    }

    #[test]
    fn checkpoints_that_cannot_be_a_runs_networks_are_refused() {
        let spec = NetSpec::new(3, &[4], 1).unwrap();
        let net = NetParams {
            params: vec![0.5; spec.param_count()],
            spec,
        };
        let good = Checkpoint {
            role: Role::Critic(CriticKind::Iql),
            step: 7,
            nets: vec![net.clone(), net.clone()],
            normalizer: Normalizer {
                mean: vec![0.0],
                std: vec![1.0],
            },
            dataset: "d.npz".into(),
            dataset_sha256: "ab".repeat(32),
            config: RunConfig {
                steps: 7,
                batch: 1,
                lr: 1e-3,
                lr_schedule: LrSchedule::Constant,
                hidden: vec![4],
                seed: 0,
                gamma: 0.99,
                tau: 0.005,
                checkpoint_every: 1,
                engine: Engine::DEFAULT,
            },
        };
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("c.postcard");
        let load = |c: &Checkpoint| {
            c.save(&path).unwrap();
            Checkpoint::load(&path)
                .map(|_| ())
                .map_err(|e| format!("{e:#}"))
        };
        assert_eq!(load(&good), Ok(()));
        let mut empty = good.clone();
        empty.nets.clear();
        let mut short = good.clone();
        short.nets[1].params.pop();
        let mut other = good.clone();
        other.nets[1].spec = NetSpec::new(3, &[5], 1).unwrap();
        let mut zero = good.clone();
        for n in &mut zero.nets {
            n.spec.hidden[0] = 0;
        }
        let mut norm = good.clone();
        norm.normalizer.std.push(1.0);
        for (c, why) in [
            (empty, "no networks"),
            (short, "member 1 has 28 parameters where its shape has 29"),
            (other, "member 1's shape differs"),
            (zero, "width is zero"),
            (norm, "1 means and 2 deviations"),
        ] {
            let err = load(&c).unwrap_err();
            assert!(
                err.contains(why) && err.contains("c.postcard"),
                "{why}: {err}"
            );
        }
    }
}
