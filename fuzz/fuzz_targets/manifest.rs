//! The manifest decoder: any bytes decode to a manifest that validates, or
//! to a typed error; one that decodes encodes back to itself.
#![no_main]

use dpx_shared::Manifest;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if let Ok(m) = Manifest::from_postcard(data) {
        let again = postcard::to_allocvec(&m).expect("a decoded manifest encodes");
        assert_eq!(Manifest::from_postcard(&again).as_ref(), Ok(&m));
        let _ = dpx_edge::Reranker::<{ dpx_shared::wire::MAX_N }>::new(&m);
    }
});
