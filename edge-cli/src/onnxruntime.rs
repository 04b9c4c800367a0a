//! `dpx-edge bench --with-onnxruntime`: the same batched decision timed by
//! onnxruntime in Python, beside the native rows. The script is compiled
//! into the binary and handed to Python on stdin, so that an installed
//! `dpx-edge` needs no source tree.

use crate::bench::BenchRow;
use anyhow::{bail, Context, Result};
use dpx_shared::Manifest;
use std::io::Write;
use std::path::Path;
use std::process::{Command, Stdio};

const SCRIPT: &str = include_str!("../../scripts/ort_bench.py");

/// onnxruntime's rows on the bundle in `dir` (whose manifest is `manifest`), run now.
pub fn rows(
    python: &Path,
    dir: &Path,
    manifest: &Manifest,
    ns: &[usize],
    rounds: usize,
) -> Result<Vec<BenchRow>> {
    let list: Vec<String> = ns.iter().map(|n| n.to_string()).collect();
    let mut child = Command::new(python)
        .arg("-")
        .arg("--bundle")
        .arg(dir)
        .args(["--n", &list.join(","), "--rounds", &rounds.to_string()])
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .with_context(|| format!("starting {} for onnxruntime", python.display()))?;
    child
        .stdin
        .take()
        .context("python's stdin")?
        .write_all(SCRIPT.as_bytes())?;
    let out = child.wait_with_output()?;
    if !out.status.success() {
        bail!(
            "the onnxruntime benchmark ({} with scripts/ort_bench.py) failed: {}",
            python.display(),
            String::from_utf8_lossy(&out.stderr)
        );
    }
    #[derive(serde::Deserialize)]
    struct Row {
        backend: String,
        n: usize,
        p50_us: f64,
        p99_us: f64,
        max_us: f64,
        decisions: usize,
    }
    let parsed: Vec<Row> = serde_json::from_slice(&out.stdout)
        .context("reading the onnxruntime benchmark's output")?;
    Ok(parsed
        .into_iter()
        .map(|r| BenchRow {
            // scripts/ort_bench.py names the int8 graphs' row `onnxruntime`.
            int8: r.backend == "onnxruntime",
            backend: r.backend,
            kernel: None,
            n: r.n,
            p50_us: r.p50_us,
            p99_us: r.p99_us,
            max_us: r.max_us,
            allocs_per_decision: f64::NAN,
            decisions: r.decisions,
            multiply_adds: crate::bench::decision_macs(manifest, r.n),
            floor_ratio: None,
            floor: None,
            own_floor: None,
            own_floor_ratio: None,
        })
        .collect())
}
