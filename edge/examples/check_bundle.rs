//! Loading and checking a bundle before serving it: the manifest against
//! this build's schema and capacities, every file's size and SHA-256, the
//! weights against the networks. Prints what the bundle takes and exits 1
//! with the reason when it would be refused.
//!
//!     cargo run --release -p dpx-edge --example check_bundle -- models/pointmaze-medium

use dpx_edge::bundle::Bundle;
use std::process::ExitCode;

fn main() -> ExitCode {
    let Some(dir) = std::env::args().nth(1) else {
        eprintln!("usage: check_bundle BUNDLE_DIR");
        return ExitCode::FAILURE;
    };
    match Bundle::load(&dir) {
        Ok(b) => {
            let m = &b.manifest;
            println!(
                "{dir}: {} bundle, observation {}, goal {}, action {}, N {} by default, \
                 K = {} flow steps, {:?} critic of {} members, {}",
                m.env,
                m.obs_dim,
                m.goal_dim,
                m.action_dim,
                m.default_n,
                m.flow_steps,
                m.critic.kind,
                m.critic.ensemble,
                if b.has_int8() {
                    "f32 and int8"
                } else {
                    "f32 only"
                }
            );
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("{dir}: refused: {e}");
            ExitCode::FAILURE
        }
    }
}
