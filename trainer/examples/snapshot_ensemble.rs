//! A research probe, not part of the pipeline: one critic checkpoint whose
//! members are those of several checkpoints of the same run (a snapshot
//! ensemble), so that `dpx export` and `dpx eval --members mean` can rank
//! by the members of different training steps together.
//!
//!   cargo run --release --example snapshot_ensemble -- OUT.postcard IN.postcard IN.postcard...

use anyhow::{ensure, Context, Result};
use dpx_trainer::train::Checkpoint;
use std::path::Path;

fn main() -> Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let [out, first, rest @ ..] = &args[..] else {
        anyhow::bail!("usage: snapshot_ensemble OUT.postcard IN.postcard IN.postcard...");
    };
    let mut merged = Checkpoint::load(Path::new(first))?;
    for path in rest {
        let c = Checkpoint::load(Path::new(path))?;
        ensure!(
            c.role == merged.role
                && c.normalizer == merged.normalizer
                && c.dataset_sha256 == merged.dataset_sha256,
            "{path} is not a checkpoint of the same critic on the same data as {first}"
        );
        merged.step = merged.step.max(c.step);
        merged.nets.extend(c.nets);
    }
    std::fs::write(out, postcard::to_allocvec(&merged)?)
        .with_context(|| format!("writing {out}"))?;
    Checkpoint::load(Path::new(out))?;
    println!("{out}: {} members", merged.nets.len());
    Ok(())
}
