//! Host f32 (candle), edge native f32 and tract f32 on the same exported
//! bundle, contexts and candidate noise: the same pick nearly always, and
//! actions within 1e-4 where the pick is the same.

use dpx_edge::bundle::Bundle;
use dpx_edge::tract_backend::TractBackend;
use dpx_shared::wire::MAX_N;
use dpx_tests::random_bundle;
use dpx_trainer::eval::LocalDecider;
use dpx_trainer::parity::{compare, Contexts};
use dpx_trainer::policy::CandleBackend;

/// Compares the three f32 backends on `bundle` over 1000 contexts.
fn three_way(bundle: &Bundle, mut host: LocalDecider<CandleBackend>) {
    let m = &bundle.manifest;
    let native = bundle.native_backend::<MAX_N, 256>().unwrap();
    let mut native = LocalDecider::new(m, native).unwrap();
    let mut tract = LocalDecider::new(m, TractBackend::new(bundle).unwrap()).unwrap();
    let data = super::small_dataset(20, 101, 5);
    let ctx = Contexts::sample(&data, 1000, 9);
    for report in [
        compare(("host-f32", "native-f32"), &mut host, &mut native, &ctx, 16).unwrap(),
        compare(("host-f32", "tract-f32"), &mut host, &mut tract, &ctx, 16).unwrap(),
        compare(
            ("native-f32", "tract-f32"),
            &mut native,
            &mut tract,
            &ctx,
            16,
        )
        .unwrap(),
    ] {
        eprintln!("{report:?}");
        assert!(report.same_pick >= 0.99, "{report:?}");
        assert!(report.max_action_diff <= 1e-4, "{report:?}");
    }
}

#[test]
fn host_native_and_tract_agree_on_a_fresh_bundle() {
    let dir = tempfile::tempdir().unwrap();
    let (p, c, m) = random_bundle(dir.path(), &[64, 64], 3).unwrap();
    let host = LocalDecider::new(&m, CandleBackend::new(&p, &c).unwrap()).unwrap();
    three_way(&Bundle::load(dir.path()).unwrap(), host);
}

#[test]
fn host_native_and_tract_agree_on_the_committed_quickstart_bundle() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../models/pointmaze-medium");
    let bundle = Bundle::load(&dir).unwrap();
    let host = LocalDecider::new(
        &bundle.manifest,
        CandleBackend::from_bundle(&bundle).unwrap(),
    )
    .unwrap();
    three_way(&bundle, host);
}
