//! The programs in `edge/examples/` run as their comments say: each one
//! briefly, on the committed bundle, as `cargo test` builds them.

use dpx_edge::bundle::{Bundle, EdgeBackend};
use dpx_edge::ipc::{Server, Wait};
use dpx_edge::kernel::Isa;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

fn committed_bundle() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../models/pointmaze-medium")
}

/// Runs the example `name` that `cargo test` built beside this test.
fn example(name: &str, args: &[&std::ffi::OsStr]) -> Output {
    let exe = std::env::current_exe().unwrap();
    // target/<profile>/deps/<test> -> target/<profile>/examples/<name>
    let path = exe
        .parent()
        .unwrap()
        .parent()
        .unwrap()
        .join("examples")
        .join(name);
    assert!(
        path.exists(),
        "{} not built: run `cargo test` with all targets",
        path.display()
    );
    Command::new(path).args(args).output().unwrap()
}

fn stdout(o: &Output) -> String {
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    String::from_utf8_lossy(&o.stdout).into_owned()
}

#[test]
fn check_bundle_describes_a_good_bundle_and_refuses_a_broken_one() {
    let b = committed_bundle();
    let out = stdout(&example("check_bundle", &[b.as_os_str()]));
    assert!(out.contains("observation 2, goal 2, action 2"), "{out}");
    assert!(out.contains("f32 and int8"), "{out}");
    let dir = tempfile::tempdir().unwrap();
    for f in std::fs::read_dir(&b).unwrap() {
        let f = f.unwrap().path();
        std::fs::copy(&f, dir.path().join(f.file_name().unwrap())).unwrap();
    }
    let weights = dir.path().join("weights.int8.postcard");
    let bytes = std::fs::read(&weights).unwrap();
    std::fs::write(&weights, &bytes[..bytes.len() / 2]).unwrap();
    let o = example("check_bundle", &[dir.path().as_os_str()]);
    assert_eq!(o.status.code(), Some(1));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("refused") && err.contains("weights.int8.postcard"),
        "{err}"
    );
}

#[test]
fn embedded_decision_picks_what_the_library_picks() {
    let b = committed_bundle();
    let out = stdout(&example("embedded_decision", &[b.as_os_str()]));
    // The same decision made here, on the same path.
    let bundle = Bundle::load(&b).unwrap();
    let mut backend = bundle
        .native_int8_backend::<16, 512>(Isa::detect())
        .unwrap();
    let mut r = Box::new(dpx_edge::Reranker::<16>::new(&bundle.manifest).unwrap());
    let m = &bundle.manifest;
    let (obs, goal) = (&m.normalization.obs_mean, &m.normalization.goal_mean);
    let d = r
        .decide(
            &mut backend,
            obs,
            goal,
            16,
            dpx_shared::Selection::Critic,
            0,
        )
        .unwrap();
    let want = format!("noise key 0: candidate {} of 16", d.chosen);
    assert!(out.lines().next().unwrap().starts_with(&want), "{out}");
    assert_eq!(out.lines().count(), 3, "{out}");
}

#[test]
fn control_loop_gets_fresh_decisions_from_a_served_bundle() {
    let service = format!("dpx-test-example-loop-{}", std::process::id());
    let (stop, up) = (
        Arc::new(AtomicBool::new(false)),
        Arc::new(AtomicBool::new(false)),
    );
    let (name, until, ready) = (service.clone(), stop.clone(), up.clone());
    let server = std::thread::spawn(move || {
        let bundle = Bundle::load(committed_bundle()).unwrap();
        let backend = EdgeBackend::NativeF32
            .build(&bundle, Isa::detect())
            .unwrap();
        let mut s = Server::new(&name, &bundle.manifest, backend, Wait::Block).unwrap();
        ready.store(true, Ordering::Release);
        while !until.load(Ordering::Acquire) {
            s.answer_pending().unwrap();
            std::thread::sleep(std::time::Duration::from_micros(100));
        }
    });
    while !up.load(Ordering::Acquire) {
        std::thread::sleep(std::time::Duration::from_millis(1));
    }
    let out = stdout(&example("control_loop", &[service.as_ref(), "1".as_ref()]));
    stop.store(true, Ordering::Release);
    server.join().unwrap();
    let fresh: u64 = out.split_whitespace().next().unwrap().parse().unwrap();
    // 100 periods in the second; a loaded machine may miss some deadlines.
    assert!(fresh >= 50, "{out}");
    assert!(out.contains("server alive: true"), "{out}");
}
