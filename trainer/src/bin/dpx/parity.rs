//! `dpx parity`: every backend pair on the same contexts and candidate noise.

use crate::args::candidates;
use anyhow::{Context, Result};
use clap::Args as ClapArgs;
use dpx_edge::bundle::Bundle;
use dpx_edge::kernel::Isa;
use dpx_host::exit::print;
use dpx_trainer::data::gen::{generate, GenConfig};
use dpx_trainer::data::Dataset;
use dpx_trainer::env::PointMaze;
use dpx_trainer::eval::EvalConfig;
use dpx_trainer::parity;
use std::path::PathBuf;

#[derive(ClapArgs)]
pub struct Args {
    /// Bundle folder.
    #[arg(long)]
    bundle: PathBuf,
    /// Contexts (observation, goal) to compare on.
    #[arg(long, default_value_t = 1000, value_parser = dpx_host::numbers::count)]
    contexts: usize,
    /// Dataset to draw contexts from (default: a generated navigate
    /// dataset of 20 episodes in the bundle's environment).
    #[arg(long)]
    data: Option<PathBuf>,
    /// Candidates per decision, 1 to 64.
    #[arg(long, default_value_t = 16, value_parser = candidates)]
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
}

pub fn run(a: Args) -> Result<()> {
    let b = Bundle::load(&a.bundle)
        .with_context(|| format!("loading bundle {}", a.bundle.display()))?;
    let env = b.manifest.env.as_str();
    let maze = PointMaze::new(env)
        .with_context(|| format!("bundle environment '{env}' is not a built-in one"))?;
    let data = match &a.data {
        Some(path) => Dataset::load(path)?,
        None => {
            let contexts = GenConfig {
                episodes: 20,
                episode_len: 1001,
                noise: 0.5,
                seed: a.seed,
            };
            generate(&maze, &contexts, || {})?
        }
    };
    let ctx = parity::sample_contexts(&data, a.contexts, a.seed);
    let isa = Isa::detect();
    let bar = indicatif::ProgressBar::new_spinner();
    let recorded = parity::record_backends(&b, &ctx, a.n, isa, |name| {
        bar.set_message(format!("deciding with {name}"));
        bar.tick();
    })?;
    bar.finish_and_clear();
    let success = if a.episodes > 0 {
        let cfg = EvalConfig {
            episodes: a.episodes,
            tasks: (1..=5).collect(),
            seed: a.seed,
        };
        let runs = if b.has_int8() { 2 } else { 1 };
        let bar = indicatif::ProgressBar::new((runs * a.episodes * 5) as u64);
        let s = parity::success(&b, &maze, a.n, &cfg, isa, || bar.inc(1))?;
        bar.finish_and_clear();
        Some(s)
    } else {
        None
    };
    let report = parity::ParityReport::new(&b, a.n, isa, &recorded, success);
    if a.json {
        return Ok(print(&(serde_json::to_string_pretty(&report)? + "\n"))?);
    }
    let mut t = format!(
        "{} contexts, N = {}, native int8 path {}\n",
        a.contexts, a.n, report.native_int8_path
    );
    t += &format!(
        "{:<12} {:<20} {:>10} {:>16} {:>12} {:>12}\n",
        "a", "b", "same pick", "max action diff", "max Q diff", "regret"
    );
    for p in report.pairs.iter().chain(&report.split) {
        t += &format!(
            "{:<12} {:<20} {:>9.1}% {:>16.2e} {:>12.2e} {:>12.2e}\n",
            p.a,
            p.b,
            100.0 * p.same_pick,
            p.max_action_diff,
            p.max_q_diff,
            p.regret_mean
        );
    }
    if let Some(s) = &report.success {
        t += &format!(
            "success over {} episodes: f32 {:.1}% {:?}\n",
            s.episodes,
            100.0 * s.f32,
            s.per_task.f32
        );
        if let (Some(i), Some(per_task)) = (s.int8, &s.per_task.int8) {
            t += &format!("{:>30} int8 {:.1}% {per_task:?}\n", "", 100.0 * i);
        }
    }
    Ok(print(&t)?)
}
