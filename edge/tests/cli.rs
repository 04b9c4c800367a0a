//! The `dpx-edge` command line: help that explains, and a readable refusal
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
