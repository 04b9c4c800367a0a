//! `dpx diagnose`: diagnostics of trained policies.

use anyhow::Result;
use clap::{Args as ClapArgs, Subcommand};
use dpx_host::exit::print;
use dpx_host::numbers;
use dpx_trainer::support::{self, SupportConfig};
use std::path::PathBuf;

#[derive(Subcommand)]
pub enum Command {
    /// How often each policy's actions leave the BC proposer's BC95 region.
    ///
    /// At each anchor (a dataset observation and a goal ahead on its
    /// trajectory) the BC bundle's proposer draws 1000 reference actions:
    /// the first 500 fit a 2-D PCA and a Gaussian KDE on its plane (Scott's
    /// bandwidth), the other 500 calibrate a split-conformal threshold
    /// (the 476th smallest -log density). Each --policy bundle's proposer
    /// then acts --samples times per anchor on fresh noise (one candidate,
    /// N = 1); an action is outside when its conformal p-value is at most
    /// 0.05. The BC bundle on fresh noise is the control (about 5%).
    /// Writes OUT/support.json and OUT/support.png (a panel per anchor:
    /// the reference cloud, the BC95 boundary, each policy's actions).
    Support(SupportArgs),
}

#[derive(ClapArgs)]
pub struct SupportArgs {
    /// The dataset the anchors come from.
    #[arg(long)]
    data: PathBuf,
    /// The frozen BC proposer's bundle.
    #[arg(long)]
    bc: PathBuf,
    /// A policy's bundle (repeat for several, e.g. one per checkpoint).
    #[arg(long = "policy")]
    policies: Vec<PathBuf>,
    /// Anchor states.
    #[arg(long, default_value_t = 8, value_parser = numbers::count)]
    anchors: usize,
    /// Each policy's actions per anchor.
    #[arg(long, default_value_t = 200, value_parser = numbers::count)]
    samples: usize,
    /// Seed of the anchors' draw.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Output folder.
    #[arg(long)]
    out: PathBuf,
    /// Print support.json's content on stdout.
    #[arg(long)]
    json: bool,
}

pub fn run(c: Command) -> Result<()> {
    let Command::Support(a) = c;
    let r = support::run(&SupportConfig {
        data: a.data,
        bc: a.bc,
        policies: a.policies,
        anchors: a.anchors,
        samples: a.samples,
        seed: a.seed,
        out: a.out,
    })?;
    if a.json {
        return Ok(print(&(serde_json::to_string_pretty(&r)? + "\n"))?);
    }
    let mut t = format!(
        "outside BC95 over {} anchors, {} actions each\n",
        r.anchors.len(),
        r.samples
    );
    for row in &r.rows {
        let per: Vec<String> = row
            .per_anchor
            .iter()
            .map(|x| format!("{:.0}", 100.0 * x))
            .collect();
        t += &format!(
            "{:<32} {:>5.1}%  per anchor {}\n",
            row.policy,
            100.0 * row.outside,
            per.join(" ")
        );
    }
    Ok(print(&t)?)
}
