//! A decision on the native backends allocates nothing: a counting global
//! allocator over 1000 decisions per backend and kernel path, every N, critic
//! and random selection. Nor does a connected control client's call; a
//! warm server allocates only what iceoryx2 itself does per request.
//! The count is per thread, so that tests running side by side do not add to
//! each other's.

use dpx_edge::bundle::Bundle;
use dpx_edge::bundle::EdgeBackend;
use dpx_edge::kernel::Isa;
use dpx_edge::Reranker;
use dpx_host::allocations::{thread_allocations as allocations, CountingAllocator};
use dpx_shared::wire::MAX_N;
use dpx_shared::Selection;

#[global_allocator]
static GLOBAL: CountingAllocator = CountingAllocator;

/// The quickstart bundle in `models/` (f32 and int8, a twin critic): the
/// edge reads bundles and never writes them.
fn committed_bundle() -> std::path::PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../models/pointmaze-medium")
}

#[test]
fn native_decisions_allocate_nothing() {
    let bundle = Bundle::load(committed_bundle()).unwrap();
    let mut reranker = Box::new(Reranker::<MAX_N>::new(&bundle.manifest).unwrap());
    let (obs, goal) = ([1.1f32, 2.3], [6.0f32, 1.0]);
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
        let before = allocations();
        drop(std::hint::black_box(vec![0u8; 16]));
        assert!(allocations() > before);

        let before = allocations();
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
        let allocs = allocations() - before;
        assert_eq!(
            allocs,
            0,
            "{} on {}: {allocs} allocations in {decisions} decisions",
            which.name(),
            kind.name()
        );
    }
}

#[cfg(feature = "ipc")]
#[test]
fn a_connected_control_client_call_allocates_nothing() {
    use dpx_edge::ipc::control::{ControlClient, Source};
    use dpx_edge::ipc::{Server, Wait};
    use std::sync::atomic::{AtomicBool, Ordering};
    use std::sync::Arc;
    let service = format!("dpx-test-alloc-client-{}", std::process::id());
    let (stop, stopped) = (
        Arc::new(AtomicBool::new(false)),
        Arc::new(AtomicBool::new(false)),
    );
    let (path, name, until, ready) = (
        committed_bundle(),
        service.clone(),
        stop.clone(),
        stopped.clone(),
    );
    // The server on a thread of its own: the count is the client's thread's.
    let server = std::thread::spawn(move || {
        let bundle = Bundle::load(&path).unwrap();
        let backend = EdgeBackend::NativeF32
            .build(&bundle, Isa::detect())
            .unwrap();
        let mut server = Server::new(&name, &bundle.manifest, backend, Wait::Block).unwrap();
        ready.store(true, Ordering::Release);
        while !until.load(Ordering::Acquire) {
            server.answer_pending().unwrap();
        }
    });
    while !stopped.load(Ordering::Acquire) {
        std::thread::sleep(std::time::Duration::from_millis(1));
    }
    let mut ctl = ControlClient::new(&service, &[0.0, 0.0]).unwrap();
    let (obs, goal) = ([1.1f32, 2.3], [6.0f32, 1.0]);
    let wait = std::time::Duration::from_millis(200);
    // First calls may set up iceoryx2's per-port state.
    for k in 0..50 {
        assert_eq!(ctl.act(&obs, &goal, 8, k, wait).source, Source::Fresh);
    }
    let before = allocations();
    for k in 0..1000 {
        assert_eq!(ctl.act(&obs, &goal, 8, k, wait).source, Source::Fresh);
    }
    // iceoryx2 0.10's ipc::Service would allocate one Rc per loaned request
    // here; dpx_edge::ipc::Service recycles those blocks.
    assert_eq!(
        allocations() - before,
        0,
        "allocations in 1000 connected calls"
    );
    stop.store(true, Ordering::Release);
    server.join().unwrap();
}

#[cfg(feature = "ipc")]
#[test]
fn a_warm_server_allocates_only_iceoryx2s_loan_counter_per_request() {
    use dpx_edge::ipc::{Client, Server, Wait};
    use dpx_shared::wire::{DecisionRequest, Status};
    use std::sync::atomic::{AtomicU8, Ordering};
    use std::sync::Arc;
    // The client asks the server to start counting and waits until it has,
    // so that every request from then on, and none before, is counted.
    const WARMING: u8 = 0;
    const COUNT: u8 = 1;
    const COUNTING: u8 = 2;
    const DONE: u8 = 3;
    let service = format!("dpx-test-alloc-server-{}", std::process::id());
    let phase = Arc::new(AtomicU8::new(WARMING));
    let (path, name, seen) = (committed_bundle(), service.clone(), phase.clone());
    // The server on a thread of its own, so that the per-thread count is its alone.
    let server = std::thread::spawn(move || {
        let bundle = Bundle::load(&path).unwrap();
        let backend = EdgeBackend::NativeInt8
            .build(&bundle, Isa::detect())
            .unwrap();
        let mut server = Server::new(&name, &bundle.manifest, backend, Wait::Spin).unwrap();
        let mut before = None;
        loop {
            let now = seen.load(Ordering::Acquire);
            if now == DONE {
                break;
            }
            if now == COUNT {
                before = Some(allocations());
                seen.store(COUNTING, Ordering::Release);
            }
            server.answer_pending().unwrap();
        }
        allocations() - before.unwrap()
    });
    let mut client =
        Client::connect_with(&service, std::time::Duration::from_secs(10), Wait::Spin).unwrap();
    let (obs, goal) = ([1.1f32, 2.3], [6.0f32, 1.0]);
    for k in 0..1050u64 {
        if k == 50 {
            phase.store(COUNT, Ordering::Release);
            while phase.load(Ordering::Acquire) != COUNTING {
                std::hint::spin_loop();
            }
        }
        let req = DecisionRequest::new(k, &obs, &goal, 8, Selection::Critic, k).unwrap();
        let resp = client
            .decide(&req, std::time::Duration::from_secs(5))
            .unwrap();
        assert_eq!(resp.status(), Status::Ok);
    }
    phase.store(DONE, Ordering::Release);
    let allocs = server.join().unwrap();
    // iceoryx2 0.10's Server::receive gives every request an Arc loan counter
    // (ActiveRequest), whatever the service type; the response's shared
    // state, a second allocation with ipc::Service, is recycled here.
    assert_eq!(
        allocs, 1000,
        "server allocations while answering 1000 requests"
    );
}
