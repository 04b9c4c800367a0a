//! Bad input at the file boundaries gets a typed error that names the problem:
//! datasets (missing keys, NaN, wrong dtype, mismatched lengths, truncation,
//! no transitions), bundles (edited, truncated, foreign schema, missing
//! files, zero widths) and networks that give NaN.

use dpx_edge::bundle::EdgeBackend;
use dpx_edge::bundle::{Bundle, BundleError};
use dpx_edge::kernel::Isa;
use dpx_edge::{DecideError, Reranker};
use dpx_shared::manifest::{Manifest, ManifestError};
use dpx_shared::Selection;
use dpx_tests::random_bundle;
use dpx_trainer::data::{Dataset, DatasetError, NpzWriter};
use std::path::Path;

fn write_npz(
    path: &Path,
    obs: Option<&[f32]>,
    actions_f64: Option<&[f64]>,
    actions: Option<&[f32]>,
    terminals: &[f32],
) {
    let mut npz = NpzWriter::create(path).unwrap();
    if let Some(o) = obs {
        let shape = [o.len() as u64 / 2, 2];
        npz.array("observations", &shape, o.iter().copied())
            .unwrap();
    }
    if let Some(a) = actions {
        let shape = [a.len() as u64 / 2, 2];
        npz.array("actions", &shape, a.iter().copied()).unwrap();
    }
    if let Some(a) = actions_f64 {
        let shape = [a.len() as u64 / 2, 2];
        npz.array("actions", &shape, a.iter().copied()).unwrap();
    }
    let shape = [terminals.len() as u64];
    npz.array("terminals", &shape, terminals.iter().copied())
        .unwrap();
    npz.finish().unwrap();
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
    // Flow steps or a default N that would stall or refuse every decision.
    for (flow_steps, default_n) in [(1001, 16), (10, 65), (0, 16)] {
        let mut odd = m.clone();
        (odd.flow_steps, odd.default_n) = (flow_steps, default_n);
        std::fs::write(&mpath, postcard::to_allocvec(&odd).unwrap()).unwrap();
        assert!(
            matches!(
                Bundle::load(dir.path()),
                Err(BundleError::Manifest {
                    source: ManifestError::Steps,
                    ..
                })
            ),
            "K {flow_steps}, N {default_n}"
        );
    }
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

    // A LayerNorm epsilon that would make every normalized row NaN or
    // infinite (found by fuzz/fuzz_targets/manifest.rs: a NaN one decoded).
    for eps in [f32::NAN, f32::INFINITY, 0.0, -1e-5] {
        let mut bad = m.clone();
        bad.proposer.layer_norm_eps = eps;
        assert_eq!(
            Manifest::from_postcard(&postcard::to_allocvec(&bad).unwrap()),
            Err(ManifestError::LayerNormEps),
            "epsilon {eps}"
        );
    }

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
    let mut weights = bundle.weights().clone();
    for critic in &mut weights.critics {
        critic.fill(f32::NAN);
    }
    bundle.replace_weights(weights.clone()).unwrap();
    assert_eq!(
        decide(&bundle, 4, Selection::Critic).err(),
        Some(DecideError::NonFiniteOutput)
    );
    // The proposer is sound: a random pick asks the critic nothing.
    assert!(decide(&bundle, 4, Selection::Random).is_ok());
    weights.proposer.fill(f32::NAN);
    bundle.replace_weights(weights).unwrap();
    assert_eq!(
        decide(&bundle, 1, Selection::Critic).err(),
        Some(DecideError::NonFiniteOutput)
    );
}

/// One random change to a bundle folder's files: what it did, for messages,
/// and the file whose checksum no longer matches when the change was not
/// re-signed in the manifest (the load must refuse it by that checksum).
fn mutate(
    dir: &Path,
    originals: &[(String, Vec<u8>)],
    rng: &mut rand::rngs::StdRng,
) -> (String, Option<String>) {
    use dpx_edge::bundle::MANIFEST_BIN;
    use dpx_shared::manifest::Sha256;
    use rand::RngExt;
    for (name, bytes) in originals {
        std::fs::write(dir.join(name), bytes).unwrap();
    }
    let manifest_at = originals
        .iter()
        .position(|(n, _)| n == MANIFEST_BIN)
        .unwrap();
    let mut manifest = Manifest::from_postcard(&originals[manifest_at].1).unwrap();
    let k = rng.random_range(0..originals.len());
    let (name, mut bytes) = originals[k].clone();
    let kind = rng.random_range(0..5);
    let what = match kind {
        // Bit flips or a truncation anywhere, the checksums left as they were.
        0 | 2 => {
            for _ in 0..rng.random_range(1..=8) {
                let i = rng.random_range(0..bytes.len());
                bytes[i] ^= 1 << rng.random_range(0..8);
            }
            format!("bits flipped in {name}")
        }
        1 | 3 => {
            bytes.truncate(rng.random_range(0..bytes.len()));
            format!("{name} cut to {} bytes", bytes.len())
        }
        // A network width, dimension or count changed in the manifest.
        _ => {
            let v = [0u32, 1, 3, 17, 64, 4096, 1 << 20, u32::MAX][rng.random_range(0..8)];
            let field = rng.random_range(0..8);
            match field {
                0 => manifest.proposer.hidden[0] = v,
                1 => manifest.critic.net.hidden[1] = v,
                2 => manifest.proposer.input = v,
                3 => manifest.critic.net.output = v,
                4 => manifest.critic.ensemble = v,
                5 => manifest.obs_dim = v,
                6 => manifest.flow_steps = v,
                _ => manifest.default_n = v,
            }
            bytes = Vec::new();
            format!("manifest field {field} set to {v}")
        }
    };
    if kind == 4 {
        std::fs::write(
            dir.join(MANIFEST_BIN),
            postcard::to_allocvec(&manifest).unwrap(),
        )
        .unwrap();
        return (what, None);
    }
    std::fs::write(dir.join(&name), &bytes).unwrap();
    // Kinds 2 and 3 also re-sign a changed data file in the manifest, so that
    // its decoder, not the checksum, has to find what is wrong.
    if kind >= 2 && k != manifest_at {
        if let Some(entry) = manifest.files.iter_mut().find(|e| e.name.as_str() == name) {
            entry.bytes = bytes.len() as u64;
            entry.sha256 = Sha256::of(&bytes);
        }
        std::fs::write(
            dir.join(MANIFEST_BIN),
            postcard::to_allocvec(&manifest).unwrap(),
        )
        .unwrap();
        return (format!("{what}, re-signed"), None);
    }
    // manifest.json is the manifest's copy for people, which the edge never reads.
    let checked = k != manifest_at && name != dpx_edge::bundle::MANIFEST_JSON;
    let unsigned = (checked && bytes != originals[k].1).then_some(name);
    (what, unsigned)
}

/// 1000 random mutations of a bundle's files (bit flips, truncations, with
/// and without fixed-up checksums, changed widths and counts): each either
/// loads, builds every backend and decides, or is refused with an error
/// that says what is wrong. Never a panic (a crash or a hang would end or
/// stall the test).
#[test]
fn a_thousand_mutated_bundles_load_or_are_refused_without_a_panic() {
    use rand::SeedableRng;
    let src = tempfile::tempdir().unwrap();
    random_bundle(src.path(), &[16, 16], 21).unwrap();
    let mut originals: Vec<(String, Vec<u8>)> = std::fs::read_dir(src.path())
        .unwrap()
        .map(|e| {
            let e = e.unwrap();
            (
                e.file_name().into_string().unwrap(),
                std::fs::read(e.path()).unwrap(),
            )
        })
        .collect();
    originals.sort();
    let dir = tempfile::tempdir().unwrap();
    let mut rng = rand::rngs::StdRng::seed_from_u64(7);
    let (mut decided, mut refused, mut by_checksum) = (0, 0, 0);
    for round in 0..1000 {
        let (what, unsigned) = mutate(dir.path(), &originals, &mut rng);
        let outcome = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
            let bundle = Bundle::load(dir.path()).map_err(|e| e.to_string())?;
            for which in EdgeBackend::ALL {
                let mut backend = which
                    .build(&bundle, Isa::detect())
                    .map_err(|e| e.to_string())?;
                let m = &bundle.manifest;
                let mut reranker = Reranker::<32>::new(m).map_err(|e| e.to_string())?;
                let (obs, goal) = (
                    vec![1.0; m.obs_dim as usize],
                    vec![2.0; m.goal_dim as usize],
                );
                // A decision may fail (NaN from flipped weights): typed, not a panic.
                let _ = reranker.decide(&mut backend, &obs, &goal, 4, Selection::Critic, round);
            }
            Ok::<(), String>(())
        }));
        match (outcome, unsigned) {
            (Err(_), _) => panic!("round {round} ({what}): loading or deciding panicked"),
            // A changed file the manifest was not told of: its checksum,
            // named, is what refuses it.
            (Ok(Ok(())), Some(file)) => panic!("round {round} ({what}): {file} loaded unchecked"),
            (Ok(Err(message)), Some(file)) => {
                assert!(
                    message.contains(&file) && message.contains("sha256"),
                    "round {round} ({what}): {message}"
                );
                by_checksum += 1;
                refused += 1;
            }
            (Ok(Ok(())), None) => decided += 1,
            (Ok(Err(message)), None) => {
                assert!(
                    !message.is_empty(),
                    "round {round} ({what}): an empty error"
                );
                refused += 1;
            }
        }
    }
    eprintln!("{decided} mutated bundles loaded and decided, {refused} refused ({by_checksum} by checksum)");
    // Each kind of outcome happened often enough to have been tested.
    assert!(by_checksum >= 100, "{by_checksum} unsigned changes");
    assert!(refused - by_checksum >= 100, "{refused} refused in all");
    assert!(decided >= 10, "{decided} loaded");
}
