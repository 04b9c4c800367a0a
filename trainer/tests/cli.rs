//! `dpx` refuses bad numbers and impossible settings with a message and
//! exit status 1 or 2, never a panic (101); a closed stdout ends a command
//! quietly.

use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};

fn dpx(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_dpx"))
        .args(args)
        .stdin(Stdio::null())
        .output()
        .unwrap()
}

fn committed_bundle() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../models/pointmaze-medium")
}

/// Runs `args` and asserts a refusal whose message contains `says`.
fn refused(args: &[&str], says: &str) {
    let out = dpx(args);
    let err = String::from_utf8_lossy(&out.stderr);
    let code = out.status.code();
    assert!(
        matches!(code, Some(1 | 2)),
        "dpx {args:?} exited {code:?} (a panic is 101): {err}"
    );
    assert!(!err.contains("panicked"), "dpx {args:?}: {err}");
    assert!(
        err.contains(says),
        "dpx {args:?} said {err:?}, not {says:?}"
    );
}

#[test]
fn data_gen_refuses_datasets_it_cannot_make() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("d.npz");
    let out = out.to_str().unwrap();
    let gen = |extra: &[&str], says: &str| {
        let mut args = vec!["data", "gen", "--out", out];
        args.extend(extra);
        refused(&args, says);
    };
    gen(&["--episodes", "0"], "at least 1");
    gen(&["--episodes=-3"], "--episodes");
    gen(&["--episodes", "99999999999999999999999"], "--episodes");
    gen(
        &["--episode-len", "0", "--episodes", "2"],
        "at least 2 rows",
    );
    gen(
        &["--episode-len", "1", "--episodes", "2"],
        "at least 2 rows",
    );
    gen(
        &["--episodes", "1000000", "--episode-len", "1000000"],
        "exceed",
    );
    gen(&["--noise", "NaN"], "finite");
    gen(&["--noise=-0.5"], "at least 0");
    gen(&["--env", "pointmaze-huge"], "unknown environment");
    assert!(!Path::new(out).exists(), "nothing is written on a refusal");
}

#[test]
fn training_settings_are_checked_before_any_data_is_read() {
    // The dataset does not exist: each refusal comes from the settings.
    let common = ["--data", "/nonexistent/d.npz", "--out", "/nonexistent/run"];
    let critic = |extra: &[&str], says: &str| {
        let mut args = vec!["train", "critic"];
        args.extend(common);
        args.extend(extra);
        refused(&args, says);
    };
    critic(&["--ensemble", "0"], "--ensemble");
    critic(
        &["--ensemble", "5", "--backend", "candle"],
        "1 to 4 members",
    );
    critic(&["--lr", "NaN"], "finite");
    critic(&["--lr", "0"], "above 0");
    critic(&["--batch", "0"], "at least 1");
    critic(&["--gamma", "1.5"], "discount");
    critic(&["--tau=-1"], "above 0");
    critic(&["--goals", "0.5,0.5"], "4 shares");
    critic(&["--goals", "0,0,0,0"], "not all 0");
    critic(&["--expectile", "1.5"], "expectile");
    critic(&["--stitch", "2"], "[0, 1]");
    critic(&["--hidden", "256,0"], "at least 1");
    critic(&["--kind", "iql", "--n-step", "0"], "at least 1");
    critic(&["--kind", "iql", "--n-step=-2"], "--n-step");
    critic(
        &["--kind", "transitive", "--n-step", "4"],
        "no rewards to sum",
    );
    let mut args = vec!["train", "proposer", "--steps", "0"];
    args.extend(common);
    refused(&args, "at least 1");
}

#[test]
fn deciding_commands_refuse_an_n_off_the_wire() {
    let bundle = committed_bundle();
    let bundle = bundle.to_str().unwrap();
    for n in ["0", "65", "4294967297", "-1", "NaN"] {
        let n = format!("--n={n}");
        refused(&["eval", "--bundle", bundle, &n], "--n");
        refused(&["parity", "--bundle", bundle, &n], "--n");
        refused(&["quickstart", &n], "--n");
    }
    refused(
        &["eval", "--bundle", bundle, "--episodes", "0"],
        "at least 1",
    );
    refused(
        &["parity", "--bundle", bundle, "--contexts", "0"],
        "at least 1",
    );
    refused(&["eval", "--via", "tcp:host"], "ipc:NAME");
}

#[test]
fn quickstart_and_benches_refuse_bad_numbers_before_they_start() {
    refused(&["quickstart", "--episodes", "0"], "at least 1");
    refused(&["quickstart", "--critic-lr", "NaN"], "finite");
    refused(&["quickstart", "--tau", "0"], "above 0");
    refused(&["quickstart", "--critic-steps", "0"], "at least 1");
    refused(&["quickstart", "--critic-goals", "1,2,3"], "4 shares");
    refused(&["bench", "train", "--seconds", "0"], "above 0");
    refused(&["bench", "train", "--seconds", "inf"], "finite");
    refused(&["bench", "train", "--batch", "0"], "at least 1");
    let learn = |extra: &[&str], says: &str| {
        let mut args = vec![
            "bench",
            "learn",
            "--env",
            "cube-single-play-v0",
            "--data",
            "/nonexistent/d.npz",
            "--out",
            "/nonexistent/out",
        ];
        args.extend(extra);
        refused(&args, says);
    };
    learn(&["--critic-steps", "15"], "multiple of 10");
    learn(&["--critic-steps", "iql=ten"], "whole number");
    learn(&["--random-n", "100"], "at most 64");
    learn(&["--episodes", "0"], "at least 1");
    learn(
        &["--methods", "rerank-iql", "--critics", "iql"],
        "cannot be used with",
    );
    learn(&["--methods", "fm-bc"], "names no critic");
    learn(&["--methods", "fm-dpo"], "possible values");
    learn(
        &["--methods", "rerank-iql", "--fm-iql-alpha", "1"],
        "add fm-iql",
    );
    learn(
        &["--methods", "fm-iql", "--trl-rpg-lambda", "1"],
        "add trl-rpg",
    );
    // Every column accepted: the run gets as far as the dataset.
    let all = "fm-bc,fm-iql,trl-rpg,rerank-iql,rerank-transitive,rerank-q-learning";
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/../python/ogbench_eval.py");
    learn(
        &["--methods", all, "--eval-script", script],
        "/nonexistent/d.npz",
    );
}

#[test]
fn export_refuses_impossible_bundles() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("b");
    let out = out.to_str().unwrap();
    refused(
        &["export", "--synth", "tiny", "--out", out, "--n", "0"],
        "--n",
    );
    refused(
        &[
            "export",
            "--synth",
            "tiny",
            "--out",
            out,
            "--flow-steps",
            "0",
        ],
        "at least 1",
    );
    let missing = [
        "export",
        "--proposer",
        "/nonexistent",
        "--critic",
        "/nonexistent",
        "--out",
        out,
    ];
    refused(&missing, "checkpoint");
    for w in ["0", "128"] {
        refused(
            &[
                "export",
                "--synth",
                "tiny",
                "--out",
                out,
                "--int8-weight-max",
                w,
            ],
            "--int8-weight-max",
        );
    }
    refused(
        &[&missing[..], &["--int8-weight-max", "64"]].concat(),
        "--quant int8",
    );
}

#[test]
fn a_closed_stdout_ends_a_command_quietly() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("d.npz");
    let made = dpx(&[
        "data",
        "gen",
        "--episodes",
        "3",
        "--episode-len",
        "20",
        "--out",
        data.to_str().unwrap(),
    ]);
    assert!(
        made.status.success(),
        "{}",
        String::from_utf8_lossy(&made.stderr)
    );
    // The reading end is gone before the command starts, so its first
    // write fails as it does under `| head -1`.
    let (reader, writer) = std::io::pipe().unwrap();
    drop(reader);
    let out = Command::new(env!("CARGO_BIN_EXE_dpx"))
        .args(["data", "inspect"])
        .arg(&data)
        .stdout(writer)
        .stderr(Stdio::piped())
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "exit {:?}: {err}", out.status.code());
    assert!(err.is_empty(), "{err}");
}

/// A critic's networks written out as `dpx import` reads them, changed, and
/// taken back in beside the run they came from: the checkpoint holds the
/// changed networks and `dpx export` bundles it. A file that does not fit
/// is refused and writes nothing.
#[test]
fn import_takes_a_foreign_critic_in_and_refuses_one_that_does_not_fit() {
    use dpx_trainer::train::Checkpoint;
    let dir = tempfile::tempdir().unwrap();
    let p = |name: &str| dir.path().join(name).to_str().unwrap().to_string();
    let ok = |args: &[&str]| {
        let out = dpx(args);
        assert!(
            out.status.success(),
            "dpx {args:?}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
    };
    let (data, critic, proposer) = (p("d.npz"), p("critic"), p("proposer"));
    ok(&[
        "data",
        "gen",
        "--out",
        &data,
        "--episodes",
        "10",
        "--episode-len",
        "100",
    ]);
    let small = [
        "--data", &data, "--steps", "20", "--hidden", "8", "--batch", "16",
    ];
    ok(&[
        &["train", "critic", "--kind", "iql", "--out", &critic],
        &small[..],
    ]
    .concat());
    ok(&[&["train", "proposer", "--out", &proposer], &small[..]].concat());

    let like = Checkpoint::load(Path::new(&critic)).unwrap();
    let members: Vec<Vec<f32>> = like
        .nets
        .iter()
        .map(|n| n.params.iter().map(|x| 2.0 * x + 0.25).collect())
        .collect();
    let file = |members: &[Vec<f32>]| {
        serde_json::json!({
            "members": members,
            "obs_mean": like.normalizer.mean,
            "obs_std": like.normalizer.std,
            "step": 7,
        })
        .to_string()
    };
    let json = p("foreign.json");
    std::fs::write(&json, file(&members)).unwrap();
    let imported = p("imported");
    ok(&[
        "import", "--critic", &json, "--like", &critic, "--out", &imported,
    ]);
    let got = Checkpoint::load(Path::new(&imported)).unwrap();
    assert_eq!(got.step, 7);
    assert_eq!(got.role, like.role);
    for (net, want) in got.nets.iter().zip(&members) {
        assert_eq!(&net.params, want);
    }
    let bundle = p("bundle");
    ok(&[
        "export",
        "--proposer",
        &proposer,
        "--critic",
        &imported,
        "--out",
        &bundle,
    ]);
    assert!(Path::new(&bundle).join("manifest.json").exists());

    std::fs::write(&json, file(&members[..1])).unwrap();
    let refused_out = p("refused");
    refused(
        &[
            "import",
            "--critic",
            &json,
            "--like",
            &critic,
            "--out",
            &refused_out,
        ],
        "1 members where the dpx critic has 2",
    );
    assert!(
        !Path::new(&refused_out).exists(),
        "a refused import wrote its folder"
    );
    refused(
        &[
            "import",
            "--critic",
            &json,
            "--like",
            &proposer,
            "--out",
            &refused_out,
        ],
        "critic's run",
    );
}
