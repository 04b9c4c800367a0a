//! `dpx import`: a critic trained outside dpx into a checkpoint that `dpx
//! export` bundles.

use anyhow::Result;
use clap::Args as ClapArgs;
use std::path::PathBuf;

#[derive(ClapArgs)]
pub struct Args {
    /// The critic's JSON: `members` (each ensemble member's parameters in
    /// dpx's flat layout: per layer the weight [input][output] row-major,
    /// the bias, then for a hidden layer LayerNorm's gamma and beta),
    /// `obs_mean` and `obs_std` (the standardization it was trained with)
    /// and `step` (its training steps).
    #[arg(long)]
    critic: PathBuf,
    /// A dpx critic of the same kind and shape, trained on the same dataset
    /// (checkpoint or run folder): the imported one takes its kind, recipe,
    /// dataset and standardization.
    #[arg(long)]
    like: PathBuf,
    /// Output run folder; `dpx export --critic` takes it.
    #[arg(long)]
    out: PathBuf,
}

pub fn run(a: Args) -> Result<()> {
    let ckpt = dpx_trainer::import::critic_file(&a.critic, &a.like, &a.out)?;
    println!(
        "imported {} members of {} parameters, {} steps, into {}",
        ckpt.nets.len(),
        ckpt.nets[0].params.len(),
        ckpt.step,
        a.out.display()
    );
    Ok(())
}
