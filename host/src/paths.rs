//! Which kernel paths a test run exercised. A test that runs a kernel on
//! every path this CPU has calls [`ran`] for each and [`skipped`] for the
//! paths the CPU lacks; with `DPX_PATHS_LOG=FILE` each call appends a line
//! `kernel<TAB>path<TAB>ran|skipped` to FILE, which `scripts/check_paths.py`
//! turns into the table CI prints, failing where a kernel ran no SIMD path.
//! A skip is also said on stderr (shown with `--nocapture`).

use std::io::Write;

/// The environment variable naming the log file.
pub const LOG: &str = "DPX_PATHS_LOG";

/// `kernel`'s `path` ran in this test.
pub fn ran(kernel: &str, path: &str) {
    record(kernel, path, "ran");
}

/// `kernel`'s `path` did not run: this CPU lacks it.
pub fn skipped(kernel: &str, path: &str) {
    record(kernel, path, "skipped");
    eprintln!("skipped {kernel} on {path}: this CPU lacks it, or a knob caps the paths");
}

fn record(kernel: &str, path: &str, outcome: &str) {
    let Some(file) = std::env::var_os(LOG) else {
        return;
    };
    // One write per line with O_APPEND: lines of tests on other threads
    // and in other test binaries do not interleave.
    let line = format!("{kernel}\t{path}\t{outcome}\n");
    let written = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(&file)
        .and_then(|mut f| f.write_all(line.as_bytes()));
    if let Err(e) = written {
        panic!("cannot append to {LOG}={}: {e}", file.to_string_lossy());
    }
}
