//! The manifest survives postcard (what the edge reads) and JSON (what people
//! read) unchanged; the wire types keep the layout other languages rely on.

use dpx_shared::wire::{DecisionRequest, DecisionResponse, Selection, Status};
use dpx_shared::Manifest;
use dpx_tests::random_bundle;

#[test]
fn manifest_round_trips_through_postcard_and_json() {
    let dir = tempfile::tempdir().unwrap();
    let (_, _, m) = random_bundle(dir.path(), &[32, 32], 1).unwrap();
    let bytes = postcard::to_allocvec(&m).unwrap();
    assert_eq!(Manifest::from_postcard(&bytes).unwrap(), m);
    let mut buf = [0u8; 4096];
    let used = m.to_postcard(&mut buf).unwrap().len();
    assert_eq!(&buf[..used], &bytes[..]);
    let json = serde_json::to_string(&m).unwrap();
    assert!(
        json.contains(&m.files[0].sha256.to_string()),
        "checksums are hex in JSON"
    );
    assert_eq!(serde_json::from_str::<Manifest>(&json).unwrap(), m);
    // What is on disk is what was returned.
    assert_eq!(
        Manifest::from_postcard(&std::fs::read(dir.path().join("manifest.bin")).unwrap()).unwrap(),
        m
    );
}

#[test]
fn wire_layout_is_pinned() {
    // docs/wire.md lists these; a change here is a new wire version.
    use std::mem::{align_of, offset_of, size_of};
    assert_eq!(
        (size_of::<DecisionRequest>(), align_of::<DecisionRequest>()),
        (560, 8)
    );
    assert_eq!(
        [
            offset_of!(DecisionRequest, version),
            offset_of!(DecisionRequest, obs_len),
            offset_of!(DecisionRequest, goal_len),
            offset_of!(DecisionRequest, n),
            offset_of!(DecisionRequest, select),
            offset_of!(DecisionRequest, reserved),
            offset_of!(DecisionRequest, seq),
            offset_of!(DecisionRequest, noise_key),
            offset_of!(DecisionRequest, deadline_ns),
            offset_of!(DecisionRequest, obs),
            offset_of!(DecisionRequest, goal),
        ],
        [0, 4, 8, 12, 16, 20, 24, 32, 40, 48, 304]
    );
    assert_eq!(
        (
            size_of::<DecisionResponse>(),
            align_of::<DecisionResponse>()
        ),
        (104, 8)
    );
    assert_eq!(
        [
            offset_of!(DecisionResponse, version),
            offset_of!(DecisionResponse, status),
            offset_of!(DecisionResponse, seq),
            offset_of!(DecisionResponse, action_len),
            offset_of!(DecisionResponse, chosen),
            offset_of!(DecisionResponse, n),
            offset_of!(DecisionResponse, score),
            offset_of!(DecisionResponse, compute_ns),
            offset_of!(DecisionResponse, action),
        ],
        [0, 4, 8, 16, 20, 24, 28, 32, 40]
    );
    assert_eq!(dpx_shared::wire::WIRE_VERSION, 2);
    for (code, status) in [
        (0, Status::Ok),
        (1, Status::BadVersion),
        (2, Status::BadLength),
        (3, Status::NonFinite),
        (4, Status::BadN),
        (5, Status::BadSelect),
        (6, Status::Internal),
        (7, Status::DeadlinePassed),
        (8, Status::WouldMiss),
        (9, Status::Late),
    ] {
        assert_eq!(status as u32, code);
    }
    let r = DecisionRequest::new(1, &[0.5; 2], &[1.5; 2], 4, Selection::Random, 7).unwrap();
    let copy: DecisionRequest = unsafe { std::ptr::read(&r as *const DecisionRequest) };
    assert_eq!(copy, r);
    assert_eq!(
        DecisionResponse::status_only(3, Status::NonFinite).status(),
        Status::NonFinite
    );
}
