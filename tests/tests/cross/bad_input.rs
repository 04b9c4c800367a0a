//! Bad input at the file boundaries gets a typed error that names the problem:
//! datasets (missing keys, NaN, wrong dtype, mismatched lengths, truncation,
//! no transitions), bundles (edited, truncated, foreign schema, missing
//! files, zero widths) and networks that give NaN.

use dpx_edge::backends::EdgeBackend;
use dpx_edge::bundle::{Bundle, BundleError};
use dpx_edge::kernel::Isa;
use dpx_edge::{DecideError, Reranker};
use dpx_shared::manifest::{Manifest, ManifestError};
use dpx_shared::Selection;
use dpx_tests::random_bundle;
use dpx_trainer::data::{Dataset, DatasetError};
use npyz::WriterBuilder;
use std::path::Path;

/// One array of `npz`, with its dtype taken from `T`.
fn put<T: npyz::Serialize + npyz::AutoSerialize + Copy>(
    npz: &mut npyz::npz::NpzWriter<std::io::BufWriter<std::fs::File>>,
    key: &str,
    shape: &[u64],
    data: &[T],
) {
    let mut w = npz
        .array::<T>(key, Default::default())
        .unwrap()
        .default_dtype()
        .shape(shape)
        .begin_nd()
        .unwrap();
    w.extend(data.iter().copied()).unwrap();
    w.finish().unwrap();
}

fn write_npz(
    path: &Path,
    obs: Option<&[f32]>,
    actions_f64: Option<&[f64]>,
    actions: Option<&[f32]>,
    terminals: &[f32],
) {
    let mut npz = npyz::npz::NpzWriter::create(path).unwrap();
    if let Some(o) = obs {
        put(&mut npz, "observations", &[o.len() as u64 / 2, 2], o);
    }
    if let Some(a) = actions {
        put(&mut npz, "actions", &[a.len() as u64 / 2, 2], a);
    }
    if let Some(a) = actions_f64 {
        put(&mut npz, "actions", &[a.len() as u64 / 2, 2], a);
    }
    put(&mut npz, "terminals", &[terminals.len() as u64], terminals);
}

#[test]
fn datasets_with_problems_are_refused_by_name() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("d.npz");
    let obs = [0.0f32, 1.0, 2.0, 3.0, 4.0, 5.0];
    let act = [0.1f32, 0.2, 0.3, 0.4, 0.5, 0.6];
    let term = [0.0f32, 0.0, 1.0];

    write_npz(&p, Some(&obs), None, Some(&act), &term);
    let d = Dataset::load(&p).unwrap();
    assert_eq!(
        (d.rows(), d.valid.clone(), d.final_index[0]),
        (3, vec![0, 1], 2)
    );

    write_npz(&p, None, None, Some(&act), &term);
    assert!(matches!(
        Dataset::load(&p),
        Err(DatasetError::MissingKey {
            key: "observations",
            ..
        })
    ));

    let mut bad = obs;
    bad[3] = f32::NAN;
    write_npz(&p, Some(&bad), None, Some(&act), &term);
    assert!(matches!(
        Dataset::load(&p),
        Err(DatasetError::NonFinite {
            key: "observations",
            row: 1,
            ..
        })
    ));

    write_npz(&p, Some(&obs), Some(&[0.0; 6]), None, &term);
    let e = Dataset::load(&p).unwrap_err();
    assert!(
        matches!(e, DatasetError::WrongDtype { key: "actions", .. }),
        "{e}"
    );
    assert!(e.to_string().contains("float32"), "{e}");

    write_npz(&p, Some(&obs), None, Some(&act[..4]), &term);
    assert!(matches!(Dataset::load(&p), Err(DatasetError::Shape { .. })));

    write_npz(&p, Some(&obs), None, Some(&act), &[1.0, 1.0, 1.0]);
    assert!(matches!(
        Dataset::load(&p),
        Err(DatasetError::NoTransitions { .. })
    ));

    write_npz(&p, Some(&obs), None, Some(&act), &term);
    let bytes = std::fs::read(&p).unwrap();
    std::fs::write(&p, &bytes[..bytes.len() / 2]).unwrap();
    let e = Dataset::load(&p).unwrap_err();
    assert!(matches!(e, DatasetError::Io { .. }), "{e}");
    assert!(
        e.to_string().contains("d.npz"),
        "the error names the file: {e}"
    );
}

#[test]
fn bundles_that_do_not_match_their_manifest_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let (_, _, m) = random_bundle(dir.path(), &[16], 2).unwrap();
    Bundle::load(dir.path()).unwrap();

    // One flipped byte in the weights.
    let w = dir.path().join("weights.postcard");
    let orig = std::fs::read(&w).unwrap();
    let mut edited = orig.clone();
    edited[orig.len() / 2] ^= 1;
    std::fs::write(&w, &edited).unwrap();
    let e = Bundle::load(dir.path()).unwrap_err();
    assert!(matches!(e, BundleError::Checksum { .. }), "{e}");
    assert!(e.to_string().contains("weights.postcard"), "{e}");

    // Truncated ONNX.
    std::fs::write(&w, &orig).unwrap();
    let onnx = dir.path().join("critic.onnx");
    let o = std::fs::read(&onnx).unwrap();
    std::fs::write(&onnx, &o[..o.len() - 10]).unwrap();
    assert!(
        matches!(Bundle::load(dir.path()), Err(BundleError::Checksum { found_bytes, expected_bytes, .. }) if found_bytes + 10 == expected_bytes)
    );
    std::fs::write(&onnx, &o).unwrap();

    // A manifest from another schema, and a truncated one.
    let mpath = dir.path().join("manifest.bin");
    let mut other = m.clone();
    other.schema_version = 99;
    std::fs::write(&mpath, postcard::to_allocvec(&other).unwrap()).unwrap();
    assert!(matches!(
        Bundle::load(dir.path()),
        Err(BundleError::Manifest {
            source: ManifestError::Schema { found: 99 },
            ..
        })
    ));
    let good = postcard::to_allocvec(&m).unwrap();
    std::fs::write(&mpath, &good[..good.len() / 2]).unwrap();
    assert!(matches!(
        Bundle::load(dir.path()),
        Err(BundleError::Manifest {
            source: ManifestError::Decode,
            ..
        })
    ));

    // Dims that do not fit the networks.
    let mut wrong = m.clone();
    wrong.obs_dim = 3;
    assert_eq!(
        Manifest::from_postcard(&postcard::to_allocvec(&wrong).unwrap()),
        Err(ManifestError::NetShape)
    );

    // A hidden width of zero.
    let mut zero = m.clone();
    zero.critic.net.hidden[0] = 0;
    assert_eq!(
        Manifest::from_postcard(&postcard::to_allocvec(&zero).unwrap()),
        Err(ManifestError::Width)
    );

    // A listed file that is gone.
    std::fs::write(&mpath, &good).unwrap();
    std::fs::remove_file(&onnx).unwrap();
    assert!(matches!(
        Bundle::load(dir.path()),
        Err(BundleError::Io { .. })
    ));
}

/// Networks that give NaN fail the decision with a typed error, instead of
/// candidate 0 answered as the critic's pick or a NaN action answered Ok.
#[test]
fn networks_that_give_nan_fail_the_decision() {
    let dir = tempfile::tempdir().unwrap();
    random_bundle(dir.path(), &[16], 4).unwrap();
    let (obs, goal) = ([1.0f32, 2.0], [3.0f32, 4.0]);
    let decide = |bundle: &Bundle, n, select| {
        let mut backend = EdgeBackend::NativeF32.build(bundle, Isa::detect()).unwrap();
        let mut reranker = Reranker::<32>::new(&bundle.manifest).unwrap();
        reranker.decide(&mut backend, &obs, &goal, n, select, 7)
    };
    let mut bundle = Bundle::load(dir.path()).unwrap();
    assert!(decide(&bundle, 4, Selection::Critic).is_ok());
    for critic in &mut bundle.weights.critics {
        critic.fill(f32::NAN);
    }
    assert_eq!(
        decide(&bundle, 4, Selection::Critic).err(),
        Some(DecideError::NonFiniteOutput)
    );
    // The proposer is sound: a random pick asks the critic nothing.
    assert!(decide(&bundle, 4, Selection::Random).is_ok());
    bundle.weights.proposer.fill(f32::NAN);
    assert_eq!(
        decide(&bundle, 1, Selection::Critic).err(),
        Some(DecideError::NonFiniteOutput)
    );
}

#[test]
fn a_bench_of_no_rounds_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    random_bundle(dir.path(), &[16], 5).unwrap();
    let bundle = Bundle::load(dir.path()).unwrap();
    let backends = [EdgeBackend::NativeF32];
    let err = dpx_edge::bench::run(
        &bundle,
        &backends,
        &[2],
        0,
        &[Isa::portable()],
        &|| 0,
        || {},
    )
    .unwrap_err();
    assert!(
        err.to_string().contains("--rounds must be at least 1"),
        "{err}"
    );
}
