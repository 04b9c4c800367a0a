//! The Python client (python/dpx_client.py, ctypes mirrors of the wire
//! types on the iceoryx2 wheel) drives the served quickstart policy through
//! OGBench's MuJoCo point maze (python/maze_loop.py).

use dpx_tests::{serve_with, unique_service};
use std::path::Path;
use std::process::Command;

#[test]
fn the_python_example_loop_reaches_the_goal_through_the_served_policy() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    // Both sides blocking, then both spinning.
    let mut runs = Vec::new();
    for (server_wait, client_flags) in [("block", &[][..]), ("spin", &["--spin"][..])] {
        let service = unique_service("python");
        let _server = serve_with(
            &root.join("models/pointmaze-medium"),
            &service,
            &["--backend", "native-int8", "--wait", server_wait],
        );
        let out = Command::new("python3")
            .arg(root.join("python/maze_loop.py"))
            .args(["--service", &service, "--task", "1"])
            .args(client_flags)
            .output()
            .expect("python3 runs");
        assert!(
            out.status.success(),
            "maze_loop.py failed (pip install -r scripts/requirements.txt?): {}",
            String::from_utf8_lossy(&out.stderr)
        );
        let r: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
        eprintln!("{server_wait}: {r}");
        // Task 1 is one the quickstart policy solves every time in the built-in maze.
        assert_eq!(r["success"], true, "{server_wait}: {r}");
        let (steps, held) = (r["steps"].as_u64().unwrap(), r["held"].as_u64().unwrap());
        assert!(
            held * 10 <= steps,
            "{server_wait}: {held} of {steps} steps held the last action"
        );
        runs.push((steps, held));
    }
    // The same seed and the same decisions: the same episode, unless a held
    // action (a late answer) changed its course.
    if runs.iter().all(|&(_, held)| held == 0) {
        assert_eq!(runs[0].0, runs[1].0, "steps, blocking and spinning");
    }
}
