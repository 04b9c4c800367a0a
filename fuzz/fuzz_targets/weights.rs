//! The weights decoders: the input replaces the seed bundle's native weights
//! (first byte even) or int8 weights (odd), the manifest is re-signed so the
//! checksum passes, and the bundle must load and decide or be refused.
#![no_main]

use dpx_fuzz::{load_and_decide, resign, scratch, write_files, SEED_BUNDLE};
use libfuzzer_sys::fuzz_target;
use std::path::PathBuf;
use std::sync::OnceLock;

static DIR: OnceLock<PathBuf> = OnceLock::new();

fuzz_target!(|data: &[u8]| {
    let Some((&which, weights)) = data.split_first() else {
        return;
    };
    let dir = DIR.get_or_init(|| scratch("weights"));
    write_files(dir, SEED_BUNDLE);
    let name = if which % 2 == 0 {
        "weights.postcard"
    } else {
        "weights.int8.postcard"
    };
    write_files(dir, [(name, weights)]);
    resign(dir);
    load_and_decide(dir);
});
