//! A decision on the native backends allocates nothing: a counting global
//! allocator over 1000 decisions per backend and kernel path, every N, critic
//! and random selection.

use dpx_edge::backends::EdgeBackend;
use dpx_edge::bundle::Bundle;
use dpx_edge::kernel::Isa;
use dpx_edge::Reranker;
use dpx_shared::wire::MAX_N;
use dpx_shared::Selection;
use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicU64, Ordering};

struct Counting;

static ALLOCATIONS: AtomicU64 = AtomicU64::new(0);

// SAFETY: forwards every call to the system allocator unchanged.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::SeqCst);
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, size: usize) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::SeqCst);
        unsafe { System.realloc(ptr, layout, size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn native_decisions_allocate_nothing() {
    let dir = tempfile::tempdir().unwrap();
    dpx_edge::bench::synth(dir.path(), 1, 4, 2, &[64, 64]).unwrap();
    let bundle = Bundle::load(dir.path()).unwrap();
    let mut reranker = Box::new(Reranker::<MAX_N>::new(&bundle.manifest).unwrap());
    let (obs, goal) = ([0.1f32, -0.2, 0.3, 0.0], [1.0f32, 0.5, -0.5, 0.2]);
    // The f32 kernel has one path; the int8 kernel one per supported ISA.
    let int8_paths = dpx_edge::kernel::IsaKind::ALL
        .into_iter()
        .filter_map(Isa::if_supported)
        .map(|isa| (EdgeBackend::NativeInt8, isa));
    for (which, isa) in std::iter::once((EdgeBackend::NativeF32, Isa::portable())).chain(int8_paths)
    {
        let kind = isa.kind();
        let mut backend = which.build(&bundle, isa).unwrap();
        // The count must move at all, or the allocator is not installed.
        let before = ALLOCATIONS.load(Ordering::SeqCst);
        drop(std::hint::black_box(vec![0u8; 16]));
        assert!(ALLOCATIONS.load(Ordering::SeqCst) > before);

        let before = ALLOCATIONS.load(Ordering::SeqCst);
        let mut decisions = 0;
        for k in 0..1000u64 {
            let n = [1, 2, 7, 16, 32, MAX_N][k as usize % 6];
            let select = if k % 5 == 0 {
                Selection::Random
            } else {
                Selection::Critic
            };
            let d = reranker
                .decide(&mut backend, &obs, &goal, n, select, k)
                .unwrap();
            assert!(d.action().iter().all(|a| a.is_finite()));
            decisions += 1;
        }
        let allocs = ALLOCATIONS.load(Ordering::SeqCst) - before;
        assert_eq!(
            allocs,
            0,
            "{} on {}: {allocs} allocations in {decisions} decisions",
            which.name(),
            kind.name()
        );
    }
}
