//! The dataset loader: any bytes, written as an `.npz` file, load as a
//! dataset that passes its checks or are refused with a typed error.
#![no_main]

use dpx_data::Dataset;
use dpx_fuzz::scratch;
use libfuzzer_sys::fuzz_target;
use std::path::PathBuf;
use std::sync::OnceLock;

static FILE: OnceLock<PathBuf> = OnceLock::new();

fuzz_target!(|data: &[u8]| {
    let file = FILE.get_or_init(|| scratch("npz").join("data.npz"));
    std::fs::write(file, data).expect("temp dir is writable");
    if let Ok(d) = Dataset::load(file) {
        let s = d.summary(file);
        assert_eq!(s.rows, d.rows());
    }
});
