//! `dpx eval`: the built-in environment's evaluation tasks with a bundle,
//! in this process or through a running `dpx-edge serve`.

use crate::args::{candidates, SelectArg};
use anyhow::{Context, Result};
use clap::Args as ClapArgs;
use dpx_edge::bundle::{Bundle, EdgeBackend};
use dpx_edge::kernel::Isa;
use dpx_edge::MemberCombine;
use dpx_host::exit::print;
use dpx_trainer::eval::{evaluate, EvalConfig, IpcDecider, LocalDecider};
use std::path::PathBuf;

#[derive(ClapArgs)]
pub struct Args {
    /// Bundle folder (not needed with --via).
    #[arg(long, required_unless_present = "via")]
    bundle: Option<PathBuf>,
    /// Ask a running `dpx-edge serve` instead: `ipc:NAME`.
    #[arg(long)]
    via: Option<String>,
    /// Backend when running the bundle in this process.
    #[arg(long, value_enum, default_value_t = EdgeBackend::NativeF32)]
    backend: EdgeBackend,
    /// Built-in environment.
    #[arg(long, default_value = "pointmaze-medium")]
    env: String,
    /// Candidates per decision, 1 to 64 (1 = plain BC).
    #[arg(long, default_value_t = 16, value_parser = candidates)]
    n: usize,
    /// How to pick among the candidates.
    #[arg(long, value_enum, default_value_t = SelectArg::Critic)]
    select: SelectArg,
    /// How a candidate's value is made of the critic members' values
    /// (in this process only; a served bundle uses min).
    #[arg(long, value_enum, default_value_t = MemberCombine::Min)]
    members: MemberCombine,
    /// Episodes per task.
    #[arg(long, default_value_t = 20, value_parser = dpx_host::numbers::count)]
    episodes: usize,
    /// Seed of starts, goals and noise.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Print JSON.
    #[arg(long)]
    json: bool,
}

pub fn run(a: Args) -> Result<()> {
    let maze = crate::data::maze(&a.env)?;
    let cfg = EvalConfig {
        episodes: a.episodes,
        tasks: (1..=5).collect(),
        seed: a.seed,
    };
    let (n, select) = (a.n, a.select.into());
    let bar = indicatif::ProgressBar::new((a.episodes * 5) as u64);
    let result = match (&a.via, &a.bundle) {
        (Some(via), _) => {
            let name = via
                .strip_prefix("ipc:")
                .with_context(|| format!("--via takes ipc:NAME, not '{via}'"))?;
            anyhow::ensure!(
                a.members == MemberCombine::Min,
                "--members applies in this process only: give --bundle"
            );
            let mut d = IpcDecider::connect(name)?;
            evaluate(&maze, &mut d, n, select, &cfg, || bar.inc(1))?
        }
        (None, Some(dir)) => {
            let b = Bundle::load(dir)?;
            let backend = a.backend.build(&b, Isa::detect())?;
            let mut d = LocalDecider::new(&b.manifest, backend)?.with_member_combine(a.members);
            evaluate(&maze, &mut d, n, select, &cfg, || bar.inc(1))?
        }
        (None, None) => anyhow::bail!("give --bundle DIR or --via ipc:NAME"),
    };
    bar.finish_and_clear();
    if a.json {
        return Ok(print(&(serde_json::to_string_pretty(&result)? + "\n"))?);
    }
    let t = format!(
        "{}: success {:.1}% over {} episodes (per task: {:?}), mean {:.0} steps\n{}",
        a.env,
        100.0 * result.success,
        result.episodes,
        result.per_task,
        result.mean_steps,
        result.failures(&cfg.tasks)
    );
    Ok(print(&t)?)
}
