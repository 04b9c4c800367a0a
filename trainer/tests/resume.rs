//! A training killed after a checkpoint and started again with the same
//! command ends where one that never stopped ends: the same checkpoints and
//! the same metrics log, byte for byte, for the proposer and every critic
//! (with the coupled actors beside theirs, the Q-learning bank, n-step
//! targets).

use dpx_trainer::train::resume::{RunState, RESUME_FILE};
use dpx_trainer::train::TIMING;
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

fn dpx(args: &[&str]) -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_dpx"));
    c.args(args).stdin(Stdio::null()).stdout(Stdio::null());
    c
}

fn run_to_the_end(args: &[&str]) {
    let out = dpx(args).stderr(Stdio::piped()).output().unwrap();
    assert!(
        out.status.success(),
        "dpx {args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
}

/// Starts `args` (a training into `out`), kills it once its first state is
/// on disk, then runs it again to the end. Returns the step it was killed
/// after.
fn killed_then_resumed(args: &[&str], out: &Path) -> u64 {
    let mut child = dpx(args).stderr(Stdio::null()).spawn().unwrap();
    let t0 = Instant::now();
    while !out.join(RESUME_FILE).exists() {
        assert!(
            child.try_wait().unwrap().is_none(),
            "dpx {args:?} ended before its first state was written"
        );
        assert!(t0.elapsed() < Duration::from_secs(120), "no state written");
        std::thread::sleep(Duration::from_millis(1));
    }
    child.kill().unwrap();
    child.wait().unwrap();
    assert!(
        !out.join("checkpoint.postcard").exists(),
        "dpx {args:?} finished before it was killed: make the run longer"
    );
    let state = std::fs::read(out.join(RESUME_FILE)).unwrap();
    let state: RunState = postcard::from_bytes(&state).unwrap();
    run_to_the_end(args);
    assert!(
        !out.join(RESUME_FILE).exists(),
        "a finished run leaves no state"
    );
    assert!(
        out.join(TIMING).exists(),
        "a finished run writes its timing"
    );
    state.trainer.step
}

/// The files of two run directories that must be equal, byte for byte.
fn same_files(a: &Path, b: &Path, names: &[&str]) {
    for name in names {
        let (x, y) = (
            std::fs::read(a.join(name)).unwrap(),
            std::fs::read(b.join(name)).unwrap(),
        );
        assert!(
            x == y,
            "{name} differs between {} and {}",
            a.display(),
            b.display()
        );
    }
}

#[test]
fn a_killed_training_resumes_to_the_same_networks() {
    let dir = tempfile::tempdir().unwrap();
    let p = |name: &str| dir.path().join(name).to_str().unwrap().to_string();
    let data = p("d.npz");
    run_to_the_end(&[
        "data",
        "gen",
        "--out",
        &data,
        "--episodes",
        "20",
        "--episode-len",
        "200",
    ]);
    let common = |out: &str| -> Vec<String> {
        [
            "--data",
            &data,
            "--out",
            out,
            "--steps",
            "6000",
            "--hidden",
            "16,16",
            "--batch",
            "32",
            "--checkpoint-every",
            "200",
        ]
        .map(String::from)
        .to_vec()
    };
    let proposer = p("proposer-once");
    fn refs(v: &[String]) -> Vec<&str> {
        v.iter().map(|s| s.as_str()).collect()
    }
    let runs: Vec<(&str, Vec<String>)> = vec![
        ("proposer", vec!["train".into(), "proposer".into()]),
        (
            "transitive",
            [
                "train",
                "critic",
                "--kind",
                "transitive",
                "--trl-rpg-lambda",
                "1",
            ]
            .map(String::from)
            .to_vec(),
        ),
        (
            "iql",
            [
                "train",
                "critic",
                "--kind",
                "iql",
                "--fm-iql-alpha",
                "1",
                "--n-step",
                "3",
            ]
            .map(String::from)
            .to_vec(),
        ),
        (
            "q-learning",
            [
                "train",
                "critic",
                "--kind",
                "q-learning",
                "--proposer",
                &proposer,
                "--backup-candidates",
                "2",
            ]
            .map(String::from)
            .to_vec(),
        ),
    ];
    for (name, head) in runs {
        let (once, twice) = (p(&format!("{name}-once")), p(&format!("{name}-twice")));
        let args = |out: &str| -> Vec<String> { head.iter().cloned().chain(common(out)).collect() };
        run_to_the_end(&refs(&args(&once)));
        let killed_at = killed_then_resumed(&refs(&args(&twice)), Path::new(&twice));
        assert!(
            killed_at > 0 && killed_at % 200 == 0,
            "{name}: state at step {killed_at}"
        );
        let files = [
            "checkpoint.postcard",
            "checkpoint-200.postcard",
            "metrics.jsonl",
        ];
        same_files(Path::new(&once), Path::new(&twice), &files);
        if matches!(name, "transitive" | "iql") {
            let actor = |d: &str| Path::new(d).join("actor");
            same_files(&actor(&once), &actor(&twice), &files);
        }
        eprintln!("{name}: killed after step {killed_at}, resumed to the same bits");
    }
}
