//! `examples/decide.c`, compiled against the library `cargo test` built and
//! run on the committed bundle: every pick, value and action is the Rust
//! decision's to the bit, on both native backends, a bad request gets its
//! wire status, and the decisions allocate nothing.

use dpx_edge::bundle::{EdgeBackend, LoadedBackend};
use dpx_edge::kernel::Isa;
use dpx_edge::Reranker;
use dpx_shared::wire::MAX_N;
use dpx_shared::Selection;
use std::path::{Path, PathBuf};
use std::process::Command;

const DECISIONS: u32 = 100;

fn crate_dir() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

/// The decision of context `k`, as the C program makes its contexts.
fn context(k: u32, len: usize, salt: u32) -> Vec<f32> {
    (0..len as u32)
        .map(|i| 1.0 + ((k * 7 + i * 3 + salt * 5) % 19) as f32)
        .collect()
}

/// Compiles the example against the cdylib beside this test's executable.
fn build(dir: &Path) -> (PathBuf, PathBuf) {
    let exe = std::env::current_exe().unwrap();
    let deps = exe.parent().unwrap().to_path_buf();
    assert!(
        deps.join("libdpx_edge_c.so").exists(),
        "{} has no libdpx_edge_c.so",
        deps.display()
    );
    let program = dir.join("decide");
    let cc = std::env::var("CC").unwrap_or_else(|_| "cc".into());
    let out = Command::new(&cc)
        .args(["-O2", "-Wall", "-Werror", "-std=c11", "-I"])
        .arg(crate_dir().join("include"))
        .arg(crate_dir().join("examples/decide.c"))
        .arg("-L")
        .arg(&deps)
        .args(["-ldpx_edge_c", "-o"])
        .arg(&program)
        .output()
        .unwrap_or_else(|e| panic!("running {cc}: {e}"));
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    (program, deps)
}

#[test]
fn the_c_example_decides_as_rust_does_without_allocating() {
    let dir = tempfile::tempdir().unwrap();
    let (program, deps) = build(dir.path());
    let bundle = crate_dir().join("../models/pointmaze-medium");
    for (which, arg) in [
        (EdgeBackend::NativeF32, "f32"),
        (EdgeBackend::NativeInt8, "int8"),
    ] {
        let out = Command::new(&program)
            .arg(&bundle)
            .arg(DECISIONS.to_string())
            .arg(arg)
            .env("LD_LIBRARY_PATH", &deps)
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let text = String::from_utf8(out.stdout).unwrap();
        let mut lines = text.lines();
        assert_eq!(
            lines.next(),
            Some("observation 2, goal 2, action 2, N 16 by default")
        );
        // The counter sees the library's allocations.
        assert_eq!(lines.next(), Some("allocations while opening: some"));
        let mut backend = LoadedBackend::load(&bundle, which, Isa::detect()).unwrap();
        let m = backend.bundle().manifest.clone();
        let mut reranker = Box::new(Reranker::<MAX_N>::new(&m).unwrap());
        for k in 0..DECISIONS {
            let (obs, goal) = (context(k, 2, 0), context(k, 2, 1));
            let d = reranker
                .decide(&mut backend, &obs, &goal, 16, Selection::Critic, k as u64)
                .unwrap();
            let mut want = format!(
                "decision {k}: candidate {} of {}, value {}, action",
                d.chosen,
                d.n,
                c_float(d.score)
            );
            for a in d.action() {
                want += &format!(" {}", c_float(*a));
            }
            assert_eq!(lines.next(), Some(want.as_str()), "{arg}");
        }
        assert_eq!(lines.next(), Some("a wrong observation length: BadLength"));
        assert_eq!(
            lines.next(),
            Some(format!("allocations during {DECISIONS} decisions: 0").as_str()),
            "{arg}"
        );
    }
}

#[test]
fn the_c_example_reports_a_refused_bundle() {
    let dir = tempfile::tempdir().unwrap();
    let (program, deps) = build(dir.path());
    let out = Command::new(&program)
        .arg(dir.path())
        .arg("1")
        .env("LD_LIBRARY_PATH", &deps)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("BundleRefused") && err.contains("manifest.bin"),
        "{err}"
    );
}

/// `value` as C's `%.9g` prints it: nine significant digits, trailing
/// zeros dropped, exponent form below 1e-4 and from 1e9.
fn c_float(value: f32) -> String {
    let v = value as f64;
    if v == 0.0 {
        return if v.is_sign_negative() {
            "-0".into()
        } else {
            "0".into()
        };
    }
    let exp = v.abs().log10().floor() as i32;
    let trim = |s: String| -> String {
        if s.contains('.') {
            s.trim_end_matches('0').trim_end_matches('.').to_string()
        } else {
            s
        }
    };
    if (-4..9).contains(&exp) {
        trim(format!("{:.*}", (8 - exp).max(0) as usize, v))
    } else {
        let m = format!("{:.8e}", v);
        let (mantissa, e) = m.split_once('e').unwrap();
        let e: i32 = e.parse().unwrap();
        format!(
            "{}e{}{:02}",
            trim(mantissa.to_string()),
            if e < 0 { '-' } else { '+' },
            e.abs()
        )
    }
}
