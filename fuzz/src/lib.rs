//! What the fuzz targets share: a tiny real bundle (`dpx export --synth
//! tiny`, in `seed-bundle/`), writing a folder of files to disk, re-signing
//! a manifest so that mutated files get past their checksums to the
//! decoders behind them, and running a loaded bundle's decisions.

use dpx_edge::bundle::{Bundle, MANIFEST_BIN};
use dpx_edge::kernel::Isa;
use dpx_edge::{DecideError, Decision, Reranker};
use dpx_shared::manifest::Sha256;
use dpx_shared::wire::MAX_N;
use dpx_shared::{Manifest, Selection};
use std::path::{Path, PathBuf};

/// The seed bundle's files, by name.
pub const SEED_BUNDLE: [(&str, &[u8]); 7] = [
    (MANIFEST_BIN, include_bytes!("../seed-bundle/manifest.bin")),
    (
        "proposer.onnx",
        include_bytes!("../seed-bundle/proposer.onnx"),
    ),
    ("critic.onnx", include_bytes!("../seed-bundle/critic.onnx")),
    (
        "weights.postcard",
        include_bytes!("../seed-bundle/weights.postcard"),
    ),
    (
        "proposer.int8.onnx",
        include_bytes!("../seed-bundle/proposer.int8.onnx"),
    ),
    (
        "critic.int8.onnx",
        include_bytes!("../seed-bundle/critic.int8.onnx"),
    ),
    (
        "weights.int8.postcard",
        include_bytes!("../seed-bundle/weights.int8.postcard"),
    ),
];

/// A folder of this process's own under the temp dir, emptied.
pub fn scratch(target: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("dpx-fuzz-{target}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("temp dir is writable");
    dir
}

/// Writes `files` into `dir`.
pub fn write_files<'a>(dir: &Path, files: impl IntoIterator<Item = (&'a str, &'a [u8])>) {
    for (name, bytes) in files {
        std::fs::write(dir.join(name), bytes).expect("temp dir is writable");
    }
}

/// Rewrites `dir`'s manifest so that every file it lists has the size and
/// SHA-256 it has on disk now. Leaves a manifest that does not decode alone.
pub fn resign(dir: &Path) {
    let path = dir.join(MANIFEST_BIN);
    let Ok(bytes) = std::fs::read(&path) else {
        return;
    };
    let Ok(mut m) = postcard::from_bytes::<Manifest>(&bytes) else {
        return;
    };
    for entry in m.files.iter_mut() {
        if let Ok(data) = std::fs::read(dir.join(entry.name.as_str())) {
            entry.bytes = data.len() as u64;
            entry.sha256 = Sha256::of(&data);
        }
    }
    let bytes = postcard::to_allocvec(&m).expect("a decoded manifest encodes");
    std::fs::write(&path, bytes).expect("temp dir is writable");
}

/// Loads the bundle in `dir`; when it loads, decides on every native path it
/// has, which must succeed: a bundle that verifies is one the edge can run.
pub fn load_and_decide(dir: &Path) {
    let Ok(bundle) = Bundle::load(dir) else {
        return;
    };
    let m = &bundle.manifest;
    let mut reranker = Box::new(Reranker::<MAX_N>::new(m).expect("a loaded manifest fits"));
    let (obs, goal) = (
        vec![0.5f32; m.obs_dim as usize],
        vec![-0.5f32; m.goal_dim as usize],
    );
    let isa = Isa::detect();
    // A backend may refuse a bundle wider than it was built for (a typed
    // error); the requests here are well formed.
    if let Ok(mut native) = bundle.native_backend::<MAX_N, 64>(isa) {
        for (n, select) in [
            (1, Selection::Critic),
            (7, Selection::Critic),
            (MAX_N, Selection::Random),
        ] {
            assert_not_malformed(reranker.decide(&mut *native, &obs, &goal, n, select, 3));
        }
    }
    if bundle.has_int8() {
        if let Ok(mut int8) = bundle.native_int8_backend::<MAX_N, 64>(isa) {
            assert_not_malformed(reranker.decide(&mut *int8, &obs, &goal, 7, Selection::Critic, 5));
        }
    }
}

/// Panics when a decision on a well-formed request was refused as malformed
/// (bad length, non-finite input, bad N); a backend's refusal or outputs
/// that overflow are typed errors, and pass.
pub fn assert_not_malformed(d: Result<Decision, DecideError>) {
    assert!(
        !matches!(
            d,
            Err(DecideError::BadLength | DecideError::NonFinite | DecideError::BadN)
        ),
        "a well-formed request was refused: {d:?}"
    );
}
