//! A control loop asking a served bundle once per period: the loop never
//! waits past its deadline, asks for as many candidates as fit it (up to
//! the bundle's N), and holds its last action when the server is late,
//! refuses or is gone. Start a server first:
//!
//!     target/release/dpx-edge serve --bundle models/pointmaze-medium --service maze
//!     cargo run --release -p dpx-edge --example control_loop -- maze 2
//!
//! Runs for the given seconds (default 2) at 100 Hz and prints how many
//! periods got a fresh decision.

use dpx_edge::ipc::control::{ControlClient, Source};
use std::time::{Duration, Instant};

const PERIOD: Duration = Duration::from_millis(10);

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let service = args.next().ok_or("usage: control_loop SERVICE [SECONDS]")?;
    let seconds: f64 = args.next().map_or(Ok(2.0), |s| s.parse())?;
    if !(seconds.is_finite() && seconds > 0.0) {
        return Err("SECONDS must be a positive number".into());
    }
    // The point-maze bundle's action: two values, held at zero until the
    // first answer.
    let mut ctl = ControlClient::new(&service, &[0.0, 0.0])?.fitting();
    let (mut obs, goal) = ([1.0f32, 1.0], [6.0f32, 1.0]);
    let (mut fresh, mut held) = (0u64, 0u64);
    let start = Instant::now();
    let mut tick = start;
    let mut k = 0;
    while start.elapsed().as_secs_f64() < seconds {
        let a = ctl.act(&obs, &goal, 0, k, PERIOD);
        match a.source {
            Source::Fresh | Source::Late => fresh += 1,
            Source::Held(_) => held += 1,
        }
        // A stand-in for the robot: move by a fifth of the action.
        obs[0] += 0.2 * a.action[0];
        obs[1] += 0.2 * a.action[1];
        k += 1;
        tick += PERIOD;
        std::thread::sleep(tick.saturating_duration_since(Instant::now()));
    }
    println!(
        "{fresh} fresh decisions, {held} periods held; server alive: {}",
        ctl.server_alive()
    );
    Ok(())
}
