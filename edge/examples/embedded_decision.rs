//! A decision embedded in the control process, without IPC: load a bundle,
//! build the native int8 backend for up to 16 candidates, and decide.
//!
//!     cargo run --release -p dpx-edge --example embedded_decision -- models/pointmaze-medium

use dpx_edge::bundle::Bundle;
use dpx_edge::kernel::Isa;
use dpx_edge::Reranker;
use dpx_shared::Selection;

/// Candidates the static buffers hold, and the widest layer.
const N: usize = 16;
const WIDTH: usize = 512;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let dir = std::env::args()
        .nth(1)
        .ok_or("usage: embedded_decision BUNDLE_DIR")?;
    let bundle = Bundle::load(&dir)?;
    // Sized once, at start: nothing below allocates per decision.
    let mut backend = bundle.native_int8_backend::<N, WIDTH>(Isa::detect())?;
    let mut reranker = Box::new(Reranker::<N>::new(&bundle.manifest)?);
    let m = &bundle.manifest;
    // The dataset's mean observation, heading for its mean goal.
    let (obs, goal) = (&m.normalization.obs_mean, &m.normalization.goal_mean);
    for noise_key in 0..3 {
        let d = reranker.decide(&mut backend, obs, goal, N, Selection::Critic, noise_key)?;
        println!(
            "noise key {noise_key}: candidate {} of {} (critic value {:.3}), action {:?}",
            d.chosen,
            d.n,
            d.score,
            d.action()
        );
    }
    Ok(())
}
