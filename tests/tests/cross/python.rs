//! The Python client (python/dpx_client.py, ctypes mirrors of the wire
//! types on the iceoryx2 wheel) drives the served quickstart policy through
//! OGBench's MuJoCo point maze (python/maze_loop.py).

use dpx_tests::{serve_with, unique_service};
use std::path::Path;
use std::process::Command;

#[test]
fn the_python_example_loop_reaches_the_goal_through_the_served_policy() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let service = unique_service("python");
    let _server = serve_with(
        &root.join("models/pointmaze-medium"),
        &service,
        &["--backend", "native-int8"],
    );

    let out = Command::new("python3")
        .arg(root.join("python/maze_loop.py"))
        .args(["--service", &service, "--task", "1"])
        .output()
        .expect("python3 runs");
    assert!(
        out.status.success(),
        "maze_loop.py failed (pip install -r scripts/requirements.txt?): {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let r: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    eprintln!("{r}");
    // Task 1 is one the quickstart policy solves every time in the built-in maze.
    assert_eq!(r["success"], true, "{r}");
    let (steps, held) = (r["steps"].as_u64().unwrap(), r["held"].as_u64().unwrap());
    assert!(
        held * 10 <= steps,
        "{held} of {steps} steps held the last action"
    );
}
