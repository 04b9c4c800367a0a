//! The `dpx-edge` command line: help that explains, `bench-ipc`'s JSON
//! (blocking and spinning), and readable refusals, never a panic (exit
//! 101), of a folder that is not a bundle, a CPU that does not exist and
//! bad numbers. (Also makes `cargo test` build the binary that the
//! cross-crate IPC tests start.)

use std::process::Command;

#[test]
fn help_names_the_serve_command() {
    let out = Command::new(env!("CARGO_BIN_EXE_dpx-edge"))
        .arg("--help")
        .output()
        .unwrap();
    assert!(out.status.success());
    assert!(String::from_utf8_lossy(&out.stdout).contains("serve"));
}

#[test]
fn serve_refuses_a_folder_without_manifest() {
    let dir = tempfile::tempdir().unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_dpx-edge"))
        .args(["serve", "--service", "never-started", "--bundle"])
        .arg(dir.path())
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("manifest.bin"), "{err}");
}

#[test]
fn serve_refuses_a_cpu_the_machine_lacks() {
    let out = Command::new(env!("CARGO_BIN_EXE_dpx-edge"))
        .args([
            "serve",
            "--service",
            "never-started",
            "--cpu",
            "100000",
            "--bundle",
        ])
        .arg(std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../models/pointmaze-medium"))
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("CPU 100000 does not exist"), "{err}");
}

/// Runs `args` and asserts a refusal whose message contains `says`.
fn refused(args: &[&str], says: &str) {
    let out = Command::new(env!("CARGO_BIN_EXE_dpx-edge"))
        .args(args)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    let code = out.status.code();
    assert!(
        matches!(code, Some(1 | 2)),
        "dpx-edge {args:?} exited {code:?} (a panic is 101): {err}"
    );
    assert!(!err.contains("panicked"), "dpx-edge {args:?}: {err}");
    assert!(
        err.contains(says),
        "dpx-edge {args:?} said {err:?}, not {says:?}"
    );
}

#[test]
fn bad_numbers_are_refused_before_anything_starts() {
    let bundle =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../models/pointmaze-medium");
    let bundle = bundle.to_str().unwrap();
    let ipc = |extra: &[&str], says: &str| {
        let mut args = vec!["bench-ipc", "--bundle", bundle];
        args.extend(extra);
        refused(&args, says);
    };
    ipc(&["--rate", "0"], "above 0");
    ipc(&["--rate=-5"], "above 0");
    ipc(&["--rate", "NaN"], "finite");
    ipc(&["--rate", "1e9"], "at most");
    ipc(&["--seconds", "0"], "above 0");
    ipc(&["--seconds", "inf"], "finite");
    ipc(&["--backend", "onnxruntime"], "--backend");
    ipc(&["--realtime", "0"], "SCHED_FIFO priority, 1 to 99");
    ipc(&["--realtime", "100"], "SCHED_FIFO priority, 1 to 99");
    let bench = |extra: &[&str], says: &str| {
        let mut args = vec!["bench", "--bundle", bundle];
        args.extend(extra);
        refused(&args, says);
    };
    bench(&["--rounds", "0"], "at least 1");
    bench(&["--n", "0", "--rounds", "1"], "outside 1..=64");
    bench(&["--n", "65", "--rounds", "1"], "outside 1..=64");
    bench(&["--kernels", "sse9"], "--kernels");
    #[cfg(target_arch = "x86_64")]
    bench(&["--kernels", "neon"], "this CPU cannot run the neon path");
}

/// Runs `bench-ipc` for 100 requests at 200 Hz with `extra` arguments.
fn bench_ipc(extra: &[&str]) -> serde_json::Value {
    bench_ipc_with_env(&[], extra)
}

/// [`bench_ipc`] with `env` set for the loop and the server it starts.
fn bench_ipc_with_env(env: &[(&str, &str)], extra: &[&str]) -> serde_json::Value {
    let bundle =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../models/pointmaze-medium");
    let out = Command::new(env!("CARGO_BIN_EXE_dpx-edge"))
        .envs(env.iter().copied())
        .args(["bench-ipc", "--seconds", "0.5", "--rate", "200", "--json"])
        .args(extra)
        .arg("--bundle")
        .arg(&bundle)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap()
}

#[test]
fn serve_refuses_to_spin_real_time_under_throttling() {
    if dpx_host::realtime::throttling().is_none() {
        eprintln!(
            "SKIPPED: real-time throttling stops no thread here, so spinning under SCHED_FIFO is allowed"
        );
        return;
    }
    let bundle =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../models/pointmaze-medium");
    let args = [
        "serve",
        "--service",
        "never-started",
        "--wait",
        "spin",
        "--realtime",
        "10",
        "--bundle",
        bundle.to_str().unwrap(),
    ];
    refused(&args, "real-time throttling");
}

#[test]
fn bench_ipc_runs_real_time_where_permitted() {
    // Checked in-process first: a machine that does not permit SCHED_FIFO
    // fails the command with the permission's message, which says how.
    let permitted = std::thread::spawn(|| dpx_host::realtime::run_fifo(1))
        .join()
        .unwrap();
    if let Err(e) = permitted {
        eprintln!("SKIPPED: SCHED_FIFO is not permitted here ({e})");
        return;
    }
    let r = bench_ipc(&["--realtime", "1"]);
    assert_eq!(r["realtime"], 1, "{r}");
    assert_eq!(r["sent"], 100, "{r}");
    assert!(r["compute_us"]["p50"].as_f64().unwrap() > 10.0, "{r}");
}

#[test]
fn bench_ipc_names_the_kernel_path_the_server_ran() {
    let r = bench_ipc_with_env(&[("DPX_KERNEL", "portable")], &[]);
    assert_eq!(r["kernel"], "portable", "{r}");
    let r = bench_ipc(&["--backend", "tract-f32"]);
    assert!(r["kernel"].is_null(), "{r}");
}

#[test]
fn bench_ipc_with_fit_counts_the_n_it_was_answered_with() {
    let r = bench_ipc(&["--fit", "--n", "16"]);
    assert_eq!(
        (r["fit"].as_bool(), r["n"].as_u64()),
        (Some(true), Some(16)),
        "{r}"
    );
    let used = r["n_used"].as_object().unwrap();
    let answered: u64 = used.values().map(|v| v.as_u64().unwrap()).sum();
    assert!(answered >= 50, "{r}");
    for n in used.keys() {
        let n: u32 = n.parse().unwrap();
        assert!((1..=16).contains(&n), "{r}");
    }
}

#[test]
fn bench_ipc_prints_the_documented_json_blocking_and_spinning() {
    let two_cpus = std::thread::available_parallelism().map_or(1, |n| n.get()) >= 2;
    let spin: &[&str] = if two_cpus {
        &["--wait", "spin", "--server-cpu", "1", "--loop-cpu", "0"]
    } else {
        &["--wait", "spin"]
    };
    for (extra, wait) in [(&[][..], "block"), (spin, "spin")] {
        let r = bench_ipc(extra);
        assert_eq!(r["rate_hz"], 200.0);
        assert_eq!(r["sent"], 100);
        assert_eq!(r["wait"], wait);
        // What only a server that answered can give: most requests answered
        // (a loaded machine may lose a few past a second, or have them
        // refused as `WouldMiss`), the bundle's default N reported back (the
        // loop asks with N = 0), and decisions that took real compute, not
        // status-only answers.
        let unanswered = r["lost"].as_u64().unwrap() + r["refused"].as_u64().unwrap();
        assert!(unanswered <= 50, "{r}");
        assert_eq!(r["n"], 16, "{r}");
        assert!(r["compute_us"]["p50"].as_f64().unwrap() > 10.0, "{r}");
        for key in ["late", "very_late", "stalls"] {
            assert!(r[key].as_u64().unwrap() <= 100, "{key}: {r}");
        }
        for table in ["overhead_us", "uds_us", "compute_us", "wake_late_us"] {
            for p in ["p50", "p99", "p999", "max"] {
                let v = r[table][p].as_f64().unwrap();
                assert!(v > 0.0 && v.is_finite(), "{table}.{p}: {r}");
            }
            assert!(r[table]["p50"].as_f64() <= r[table]["max"].as_f64());
        }
    }
}
