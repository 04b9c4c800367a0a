//! The native backends at full capacity (`MAX_N` rows of `MAX_WIDTH`: half
//! a megabyte of f32 scratch) are built on the heap in place: building them
//! on a thread whose stack could not hold their scratch once succeeds.

use dpx_edge::bundle::{Bundle, EdgeBackend, MAX_WIDTH};
use dpx_edge::kernel::Isa;
use dpx_shared::wire::MAX_N;

#[test]
fn full_capacity_backends_build_on_a_small_stack() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../models/pointmaze-medium");
    let bundle = Bundle::load(dir).unwrap();
    let stack = 128 * 1024;
    assert!(
        stack < MAX_N * MAX_WIDTH * 5,
        "the stack would hold the scratch"
    );
    std::thread::Builder::new()
        .stack_size(stack)
        .spawn(move || {
            for which in [EdgeBackend::NativeF32, EdgeBackend::NativeInt8] {
                assert!(which.build(&bundle, Isa::detect()).is_ok(), "{which:?}");
            }
        })
        .unwrap()
        .join()
        .unwrap();
}
