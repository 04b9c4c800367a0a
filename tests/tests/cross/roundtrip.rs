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
    assert_eq!(std::mem::size_of::<DecisionRequest>(), 552);
    assert_eq!(std::mem::size_of::<DecisionResponse>(), 104);
    assert_eq!(std::mem::offset_of!(DecisionRequest, seq), 24);
    assert_eq!(std::mem::offset_of!(DecisionRequest, obs), 40);
    assert_eq!(std::mem::offset_of!(DecisionResponse, action), 40);
    let r = DecisionRequest::new(1, &[0.5; 2], &[1.5; 2], 4, Selection::Random, 7).unwrap();
    let copy: DecisionRequest = unsafe { std::ptr::read(&r as *const DecisionRequest) };
    assert_eq!(copy, r);
    assert_eq!(
        DecisionResponse::status_only(3, Status::NonFinite).status(),
        Status::NonFinite
    );
}
