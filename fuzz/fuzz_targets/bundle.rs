//! The whole bundle load from a folder of files on disk. The input is a
//! flag byte, then files as (name index: u8, length: u16 LE, bytes): each
//! replaces one of the seed bundle's files; with the flag's low bit set the
//! manifest is re-signed after, so mutations reach the decoders behind the
//! checksums. The bundle must load and decide, or be refused.
#![no_main]

use dpx_fuzz::{load_and_decide, resign, scratch, write_files, SEED_BUNDLE};
use libfuzzer_sys::fuzz_target;
use std::path::PathBuf;
use std::sync::OnceLock;

static DIR: OnceLock<PathBuf> = OnceLock::new();

fuzz_target!(|data: &[u8]| {
    let Some((&flags, mut rest)) = data.split_first() else {
        return;
    };
    let dir = DIR.get_or_init(|| scratch("bundle"));
    write_files(dir, SEED_BUNDLE);
    while let [index, lo, hi, tail @ ..] = rest {
        let len = (u16::from_le_bytes([*lo, *hi]) as usize).min(tail.len());
        let (bytes, next) = tail.split_at(len);
        let (name, _) = SEED_BUNDLE[*index as usize % SEED_BUNDLE.len()];
        write_files(dir, [(name, bytes)]);
        rest = next;
    }
    if flags & 1 == 1 {
        resign(dir);
    }
    load_and_decide(dir);
});
