//! `dpx data`: make and check OGBench-format datasets.

use anyhow::{Context, Result};
use clap::Subcommand;
use dpx_host::exit::print;
use dpx_trainer::data::gen::{generate, GenConfig};
use dpx_trainer::data::Dataset;
use dpx_trainer::env::PointMaze;
use std::path::PathBuf;

#[derive(Subcommand)]
pub enum Command {
    /// Generate a navigate dataset in a built-in maze (OGBench's protocol).
    Gen {
        /// Built-in environment.
        #[arg(long, default_value = "pointmaze-medium")]
        env: String,
        /// Episodes to record.
        #[arg(long, default_value_t = 1000, value_parser = dpx_host::numbers::count)]
        episodes: usize,
        /// Rows per episode (at least 2: one transition).
        #[arg(long, default_value_t = 1001)]
        episode_len: usize,
        /// Standard deviation of the action noise.
        #[arg(long, default_value_t = 0.5, value_parser = dpx_host::numbers::non_negative)]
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

pub fn run(c: Command) -> Result<()> {
    match c {
        Command::Gen {
            env,
            episodes,
            episode_len,
            noise,
            seed,
            out,
        } => {
            let maze = maze(&env)?;
            let cfg = GenConfig {
                episodes,
                episode_len,
                noise,
                seed,
            };
            cfg.rows()?;
            let bar = indicatif::ProgressBar::new(episodes as u64);
            let data = generate(&maze, &cfg, || bar.inc(1))?;
            bar.finish_and_clear();
            data.save(&out)
                .with_context(|| format!("writing {}", out.display()))?;
            eprintln!(
                "wrote {} ({} rows, {} episodes)",
                out.display(),
                data.rows(),
                episodes
            );
            Ok(())
        }
        Command::Inspect { file, json } => {
            let data = Dataset::load(&file)?;
            let s = data.summary(&file);
            if json {
                return Ok(print(&(serde_json::to_string_pretty(&s)? + "\n"))?);
            }
            let mut t = format!(
                "{}: {} rows, {} episodes (length {}..={}), {} transitions\n",
                s.path, s.rows, s.episodes, s.episode_len[0], s.episode_len[1], s.transitions
            );
            t += &format!(
                "obs dim {}, action dim {}, {:.1}% of action entries at +-1\n",
                s.obs_dim,
                s.action_dim,
                100.0 * s.action_clip_fraction
            );
            for (k, r) in s.obs_range.iter().enumerate() {
                t += &format!("  obs[{k}] in [{:.3}, {:.3}]\n", r[0], r[1]);
            }
            for w in &s.warnings {
                t += &format!("warning: {w}\n");
            }
            Ok(print(&t)?)
        }
    }
}

/// The built-in maze called `env`, or an error that lists them.
pub fn maze(env: &str) -> Result<PointMaze> {
    PointMaze::new(env).with_context(|| {
        format!(
            "unknown environment '{env}' (built in: {})",
            dpx_trainer::env::MAZE_NAMES.join(", ")
        )
    })
}
