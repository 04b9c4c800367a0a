//! Request validation: any bytes, read as the wire's `DecisionRequest`, are
//! refused with a status or accepted; an accepted request must decide on
//! the seed bundle, as the server would decide it.
#![no_main]

use dpx_edge::bundle::Bundle;
use dpx_edge::kernel::Isa;
use dpx_edge::{NativeBackend, Reranker};
use dpx_fuzz::{assert_not_malformed, scratch, write_files, SEED_BUNDLE};
use dpx_shared::wire::MAX_N;
use dpx_shared::DecisionRequest;
use libfuzzer_sys::fuzz_target;
use std::sync::OnceLock;

const SIZE: usize = core::mem::size_of::<DecisionRequest>();

static BUNDLE: OnceLock<Bundle> = OnceLock::new();

fuzz_target!(|data: &[u8]| {
    let mut bytes = [0u8; SIZE];
    let len = data.len().min(SIZE);
    bytes[..len].copy_from_slice(&data[..len]);
    // SAFETY: DecisionRequest is repr(C) of u32, u64 and f32 fields only,
    // for which every bit pattern is a value; the read is unaligned-safe.
    let req: DecisionRequest = unsafe { core::ptr::read_unaligned(bytes.as_ptr().cast()) };
    let bundle = BUNDLE.get_or_init(|| {
        let dir = scratch("wire");
        write_files(&dir, SEED_BUNDLE);
        Bundle::load(&dir).expect("the seed bundle loads")
    });
    let m = &bundle.manifest;
    let (od, gd) = (m.obs_dim as usize, m.goal_dim as usize);
    let Ok(checked) = req.validate(od, gd, m.default_n as usize, MAX_N) else {
        return;
    };
    let mut backend: Box<NativeBackend<'_, MAX_N, 64>> = bundle
        .native_backend(Isa::detect())
        .expect("the seed bundle fits");
    let mut reranker = Box::new(Reranker::<MAX_N>::new(m).expect("the seed manifest fits"));
    assert_not_malformed(reranker.decide(
        &mut *backend,
        &req.obs[..od],
        &req.goal[..gd],
        checked.n,
        checked.select,
        req.noise_key,
    ));
});
