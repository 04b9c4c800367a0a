//! The `dpx-edge` command line: help that explains, `bench-ipc`'s JSON, and a readable refusal
//! of a folder that is not a bundle. (Also makes `cargo test` build the
//! binary that the cross-crate IPC tests start.)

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
fn bench_ipc_prints_the_documented_json() {
    let bundle =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../models/pointmaze-medium");
    let out = Command::new(env!("CARGO_BIN_EXE_dpx-edge"))
        .args([
            "bench-ipc",
            "--seconds",
            "0.5",
            "--rate",
            "200",
            "--json",
            "--bundle",
        ])
        .arg(&bundle)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let r: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(r["rate_hz"], 200.0);
    assert_eq!(r["sent"], 100);
    for key in ["lost", "late", "refused"] {
        assert!(r[key].as_u64().unwrap() <= 100, "{key}: {r}");
    }
    for table in ["overhead_us", "uds_us", "compute_us"] {
        for p in ["p50", "p99", "p999", "max"] {
            let v = r[table][p].as_f64().unwrap();
            assert!(v > 0.0 && v.is_finite(), "{table}.{p}: {r}");
        }
        assert!(r[table]["p50"].as_f64() <= r[table]["max"].as_f64());
    }
}
