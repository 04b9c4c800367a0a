//! The weights decoders: the input replaces the seed bundle's native weights
//! (first byte even) or int8 weights (odd), the manifest is re-signed so the
//! checksum passes, and the bundle must load and decide or be refused. The
//! no_std views of the same bytes must read what serde reads, or refuse.
#![no_main]

use dpx_fuzz::{load_and_decide, resign, scratch, write_files, SEED_BUNDLE};
use dpx_shared::weights::view::{F32s, Int8WeightsView, NativeWeightsView};
use dpx_shared::weights::{Int8Weights, NativeWeights};
use libfuzzer_sys::fuzz_target;
use std::path::PathBuf;
use std::sync::OnceLock;

static DIR: OnceLock<PathBuf> = OnceLock::new();

fn bits(f: F32s<'_>) -> Vec<u32> {
    f.iter().map(f32::to_bits).collect()
}

fn raw(v: &[f32]) -> Vec<u32> {
    v.iter().map(|x| x.to_bits()).collect()
}

/// Whatever a view reads, serde reads the same (a view refuses more:
/// trailing bytes and more members or layers than a manifest holds).
fn views_agree_with_serde(int8: bool, bytes: &[u8]) {
    if int8 {
        let Ok(v) = Int8WeightsView::decode(bytes) else {
            return;
        };
        let w: Int8Weights = postcard::from_bytes(bytes).expect("serde reads what the view read");
        let nets =
            core::iter::once((&v.proposer, &w.proposer)).chain(v.critics.iter().zip(&w.critics));
        assert_eq!(v.critics.len(), w.critics.len());
        for (vn, wn) in nets {
            assert_eq!(vn.len(), wn.len());
            for (a, b) in vn.iter().zip(wn) {
                assert_eq!(a.weight, &b.weight[..]);
                assert_eq!(
                    (bits(a.scale), bits(a.smooth)),
                    (raw(&b.scale), raw(&b.smooth))
                );
            }
        }
    } else {
        let Ok(v) = NativeWeightsView::decode(bytes) else {
            return;
        };
        let w: NativeWeights = postcard::from_bytes(bytes).expect("serde reads what the view read");
        assert_eq!(bits(v.proposer), raw(&w.proposer));
        let critics: Vec<_> = v.critics.iter().map(|c| bits(*c)).collect();
        assert_eq!(
            critics,
            w.critics.iter().map(|c| raw(c)).collect::<Vec<_>>()
        );
    }
}

fuzz_target!(|data: &[u8]| {
    let Some((&which, weights)) = data.split_first() else {
        return;
    };
    views_agree_with_serde(which % 2 == 1, weights);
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
