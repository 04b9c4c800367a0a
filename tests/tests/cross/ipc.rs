//! Real processes over iceoryx2: `dpx-edge serve` as a child process, this
//! test as the control process. Served decisions equal local ones bit for
//! bit; every kind of bad request and deadline gets its status and the server
//! goes on; a 1 kHz loop survives kill -9 and restart of the server; killed
//! clients, eight clients, a second server, hot swaps on SIGHUP, file
//! permissions, and spinning servers and clients beside blocking ones.

use dpx_edge::bundle::Bundle;
use dpx_edge::ipc::control::{ControlClient, Source};
use dpx_edge::ipc::{monotonic_ns, Client, ServiceNames, Wait, CLEANUP_EVERY};
use dpx_edge::kernel::Isa;
use dpx_shared::wire::{DecisionRequest, DecisionResponse, Selection, Status, MAX_N};
use dpx_tests::{edge_binary, random_bundle, serve, serve_with, unique_service, StopOnDrop};
use dpx_trainer::eval::{Decider, IpcDecider, LocalDecider};
use iceoryx2::prelude::*;
use std::process::{Command, Stdio};
use std::time::Duration;

/// A client learns what the server takes from the service itself. While a
/// client holds the service of one bundle, a server of another (other
/// default N and environment) is refused rather than answer clients that
/// were told otherwise; a server of the same bundle takes over.
#[test]
fn clients_learn_the_served_bundle_and_another_bundle_is_refused_under_them() {
    let dir = tempfile::tempdir().unwrap();
    random_bundle(dir.path(), &[32, 32], 13).unwrap();
    let other = tempfile::tempdir().unwrap();
    dpx_trainer::export::synth::synth_tiny(other.path(), 1, dpx_edge::kernel::quant::WEIGHT_MAX)
        .unwrap();
    let service = unique_service("info");
    let (mut first, _err) = serve(dir.path(), &service);
    let client = Client::connect(&service, Duration::from_secs(10)).unwrap();
    let want = dpx_edge::ipc::ServiceInfo {
        wire_version: 3,
        obs_dim: 2,
        goal_dim: 2,
        action_dim: 2,
        default_n: 16,
        max_n: MAX_N as u32,
        env: "pointmaze-medium".into(),
    };
    assert_eq!(client.info(), &want);
    first.kill().unwrap();
    first.wait().unwrap();
    let refused = Command::new(edge_binary())
        .args(["serve", "--service", &service, "--bundle"])
        .arg(other.path())
        .output()
        .unwrap();
    assert_eq!(refused.status.code(), Some(1));
    let err = String::from_utf8_lossy(&refused.stderr);
    assert!(err.contains("clients still hold"), "{err}");
    let (_second, _err) = serve(dir.path(), &service);
    let again = Client::connect(&service, Duration::from_secs(10)).unwrap();
    assert_eq!(again.info(), &want);
    drop(client);
}

#[test]
fn served_decisions_match_local_and_bad_requests_get_statuses() {
    let dir = tempfile::tempdir().unwrap();
    random_bundle(dir.path(), &[32, 32], 11).unwrap();
    let service = unique_service("ipc");
    let mut child = StopOnDrop::spawn(
        Command::new(edge_binary())
            .args(["serve", "--json", "--service", &service, "--bundle"])
            .arg(dir.path())
            .stdout(Stdio::piped())
            .stderr(Stdio::null()),
    )
    .expect("dpx-edge built by cargo test");

    let bundle = Bundle::load(dir.path()).unwrap();
    let m = &bundle.manifest;
    let native = bundle.native_backend::<MAX_N, 256>(Isa::detect()).unwrap();
    let mut local = LocalDecider::new(m, native).unwrap();
    let mut served = IpcDecider::connect(&service).unwrap();
    for k in 0..50u64 {
        let obs = [k as f32 * 0.4, 20.0 - k as f32 * 0.3];
        let goal = [5.0, 15.0];
        for (n, sel) in [
            (1, Selection::Critic),
            (16, Selection::Random),
            (16, Selection::Critic),
        ] {
            assert_eq!(
                served.decide(&obs, &goal, n, sel, k).unwrap(),
                local.decide(&obs, &goal, n, sel, k).unwrap(),
                "k={k} n={n} {sel:?}"
            );
        }
    }

    let mut raw = Client::connect(&service, Duration::from_secs(5)).unwrap();
    let good = DecisionRequest::new(77, &[1.0, 2.0], &[3.0, 4.0], 0, Selection::Critic, 1).unwrap();
    let mut cases = Vec::new();
    let mut r = good;
    r.version = 999;
    cases.push((r, Status::BadVersion));
    let mut r = good;
    r.flags = 7;
    cases.push((r, Status::BadVersion));
    let mut r = good;
    r.obs_len = 3;
    cases.push((r, Status::BadLength));
    let mut r = good;
    r.obs[1] = f32::NAN;
    cases.push((r, Status::NonFinite));
    let mut r = good;
    r.goal[0] = f32::INFINITY;
    cases.push((r, Status::NonFinite));
    let mut r = good;
    r.n = MAX_N as u32 + 1;
    cases.push((r, Status::BadN));
    let mut r = good;
    r.select = 9;
    cases.push((r, Status::BadSelect));
    let bad = cases.len();
    for (req, status) in cases {
        let resp = raw.decide(&req, Duration::from_secs(5)).unwrap();
        assert_eq!(resp.status(), status);
        assert_eq!(resp.seq, 77);
        // What docs/wire.md promises of an answer without an action.
        assert_eq!(
            (resp.action_len, resp.n, resp.chosen),
            (0, 0, 0),
            "{status:?}"
        );
        assert!(resp.action.iter().all(|a| *a == 0.0), "{status:?}");
    }
    let resp = raw.decide(&good, Duration::from_secs(5)).unwrap();
    assert_eq!(
        resp.status(),
        Status::Ok,
        "the server keeps serving after bad requests"
    );
    assert_eq!(resp.n, 16, "n = 0 means the bundle's default N");
    assert!(resp.action[..2].iter().all(|a| (-1.0..=1.0).contains(a)));

    // SIGTERM ends the server cleanly, with its count of answered requests.
    unsafe { libc::kill(child.id() as libc::pid_t, libc::SIGTERM) };
    let mut stdout = String::new();
    std::io::Read::read_to_string(&mut child.stdout.take().unwrap(), &mut stdout).unwrap();
    let status = child.wait().unwrap();
    assert!(status.success(), "{status:?}");
    let line: serde_json::Value = serde_json::from_str(&stdout).unwrap();
    // 50 x 3 decisions, the bad ones and the good one after them.
    assert_eq!(line["served"], 150 + bad as u64 + 1);
}

/// A served network slow enough (3 x 1024, N = 64) that a decision takes
/// tens of milliseconds, so that deadlines around it are not a race with
/// the IPC, even on a loaded machine (at 3 x 512 a request 2 ms from its
/// deadline now and then reached the server after it).
#[test]
fn deadlines_get_their_statuses_and_the_server_goes_on() {
    let dir = tempfile::tempdir().unwrap();
    random_bundle(dir.path(), &[1024, 1024, 1024], 4).unwrap();
    let service = unique_service("deadline");
    let mut child = StopOnDrop::spawn(
        Command::new(edge_binary())
            .args(["serve", "--service", &service, "--bundle"])
            .arg(dir.path())
            .stdout(Stdio::null())
            .stderr(Stdio::null()),
    )
    .expect("dpx-edge built by cargo test");
    let mut client = Client::connect(&service, Duration::from_secs(10)).unwrap();
    let wait = Duration::from_secs(10);
    let req = |seq, deadline| {
        DecisionRequest::new(seq, &[1.0, 2.0], &[3.0, 4.0], 64, Selection::Critic, 1)
            .unwrap()
            .with_deadline(deadline)
    };

    // No estimate yet at N = 64: the server computes, and finishes late.
    let late = client
        .decide(&req(1, monotonic_ns() + 5_000_000), wait)
        .unwrap();
    assert_eq!(late.status(), Status::Late, "{late:?}");
    assert!(late.compute_ns > 5_000_000 && late.action_len == 2);
    // Now it knows: half that time left is refused at once.
    let t0 = monotonic_ns();
    let refused = client
        .decide(&req(2, t0 + late.compute_ns / 2), wait)
        .unwrap();
    assert_eq!(refused.status(), Status::WouldMiss, "{refused:?}");
    assert!(
        monotonic_ns() - t0 < late.compute_ns / 2,
        "answered before the deadline"
    );
    let passed = client.decide(&req(3, 1), wait).unwrap();
    assert_eq!(passed.status(), Status::DeadlinePassed);
    let ok = client
        .decide(&req(4, monotonic_ns() + 10_000_000_000), wait)
        .unwrap();
    assert_eq!(ok.status(), Status::Ok);
    assert_eq!(
        ok.action[..2],
        late.action[..2],
        "same request, same action"
    );
    // Asked to fit the deadline, the request that was refused gets fewer
    // candidates instead, and says how many.
    let fitted = client
        .decide(
            &req(5, monotonic_ns() + late.compute_ns / 2).fitting(),
            wait,
        )
        .unwrap();
    assert!(
        matches!(fitted.status(), Status::Ok | Status::Late),
        "{fitted:?}"
    );
    assert!(fitted.n >= 1 && fitted.n < 64, "{fitted:?}");
    // A fitting request with time for all it asks gets them all.
    let all = client
        .decide(&req(6, monotonic_ns() + 10_000_000_000).fitting(), wait)
        .unwrap();
    assert_eq!((all.status(), all.n), (Status::Ok, 64));

    unsafe { libc::kill(child.id() as libc::pid_t, libc::SIGTERM) };
    assert!(child.wait().unwrap().success());
}

#[test]
fn a_1khz_loop_holds_through_a_server_kill_and_reconnects_after_restart() {
    let dir = tempfile::tempdir().unwrap();
    random_bundle(dir.path(), &[32, 32], 6).unwrap();
    let service = unique_service("kill");
    let (mut first, _first_err) = serve(dir.path(), &service);
    let period = Duration::from_millis(1);
    let mut ctl = ControlClient::new(&service, &[0.0, 0.0]).unwrap();
    let (obs, goal) = ([3.0, 4.0], [12.0, 8.0]);
    let mut tick = std::time::Instant::now();
    let mut step = |ctl: &mut ControlClient, k: u64| {
        let s = ctl.act(&obs, &goal, 4, k, period);
        let out = (s.source, s.action.to_vec());
        tick += period;
        std::thread::sleep(tick.saturating_duration_since(std::time::Instant::now()));
        out
    };

    let (mut fresh, mut last) = (0, Vec::new());
    for k in 0..300 {
        let (source, action) = step(&mut ctl, k);
        if source == Source::Fresh {
            fresh += 1;
            last = action;
        }
    }
    assert!(fresh >= 270, "{fresh} of 300 answered in time");
    assert!(ctl.server_alive());

    first.kill().unwrap();
    first.wait().unwrap();
    for k in 0..2 {
        let (source, action) = step(&mut ctl, 1000 + k);
        assert!(matches!(source, Source::Held(_)), "{source:?}");
        assert_eq!(action, last, "the last action is held");
    }
    assert!(!ctl.server_alive(), "dead within two periods");
    for k in 0..50 {
        let (source, action) = step(&mut ctl, 2000 + k);
        assert!(matches!(source, Source::Held(_)) && action == last);
    }

    let (mut second, _second_err) = serve(dir.path(), &service);
    let ready = std::time::Instant::now();
    let mut k = 3000;
    while step(&mut ctl, k).0 != Source::Fresh {
        assert!(
            ready.elapsed() < Duration::from_millis(100),
            "no answer 100 ms after the restart"
        );
        k += 1;
    }
    eprintln!("reconnected {:?} after the restart", ready.elapsed());
    assert!(ctl.server_alive());
    assert!(ctl.answered() >= 271);
    unsafe { libc::kill(second.id() as libc::pid_t, libc::SIGTERM) };
    assert!(second.wait().unwrap().success());
}

#[test]
fn a_second_server_of_the_same_name_is_refused_and_eight_clients_share_the_first() {
    let dir = tempfile::tempdir().unwrap();
    random_bundle(dir.path(), &[32, 32], 9).unwrap();
    let service = unique_service("eight");
    let (mut first, _first_err) = serve(dir.path(), &service);

    let second = Command::new(edge_binary())
        .args(["serve", "--service", &service, "--bundle"])
        .arg(dir.path())
        .output()
        .unwrap();
    let said = String::from_utf8_lossy(&second.stderr);
    assert!(!second.status.success(), "{said}");
    assert!(said.contains("already running"), "{said}");

    let clients: Vec<_> = (0..8)
        .map(|_| {
            let service = service.clone();
            std::thread::spawn(move || {
                let mut ctl = ControlClient::new(&service, &[0.0, 0.0]).unwrap();
                (0..200u64)
                    .map(|k| {
                        let s = ctl.act(
                            &[k as f32 * 0.1, 3.0],
                            &[9.0, 9.0],
                            8,
                            k,
                            Duration::from_secs(2),
                        );
                        assert_eq!(s.source, Source::Fresh);
                        s.action.to_vec()
                    })
                    .collect::<Vec<_>>()
            })
        })
        .collect();
    let actions: Vec<_> = clients.into_iter().map(|c| c.join().unwrap()).collect();
    assert!(
        actions.iter().all(|a| a == &actions[0]),
        "same requests, same actions"
    );

    unsafe { libc::kill(first.id() as libc::pid_t, libc::SIGTERM) };
    assert!(first.wait().unwrap().success());
}

/// Not a test of its own: the client process that
/// `killed_clients_neither_block_the_server_nor_keep_their_slots` starts
/// (this test binary again) and kills mid-request.
#[test]
#[ignore = "a helper process, started by another test"]
fn client_process() {
    let Ok(service) = std::env::var("DPX_TEST_CLIENT_OF") else {
        return;
    };
    let mut ctl = ControlClient::new(&service, &[0.0, 0.0]).unwrap();
    println!("connected");
    for k in 0.. {
        // Deadlines too short to wait for: requests stay pending when killed.
        ctl.act(&[1.0, 1.0], &[2.0, 2.0], 64, k, Duration::from_micros(1));
    }
}

#[test]
fn killed_clients_neither_block_the_server_nor_keep_their_slots() {
    use std::io::BufRead;
    let dir = tempfile::tempdir().unwrap();
    random_bundle(dir.path(), &[32, 32], 12).unwrap();
    let service = unique_service("killclient");
    let (mut server, _server_err) = serve(dir.path(), &service);
    let helpers: Vec<_> = (0..3)
        .map(|_| {
            let mut c = StopOnDrop::spawn(
                Command::new(std::env::current_exe().unwrap())
                    .args(["--ignored", "--exact", "ipc::client_process", "--nocapture"])
                    .env("DPX_TEST_CLIENT_OF", &service)
                    .stdout(Stdio::piped())
                    .stderr(Stdio::null()),
            )
            .unwrap();
            let mut out = std::io::BufReader::new(c.stdout.take().unwrap());
            let mut line = String::new();
            while !line.contains("connected") {
                line.clear();
                assert!(out.read_line(&mut line).unwrap() > 0, "helper exited");
            }
            (c, out)
        })
        .collect();
    std::thread::sleep(Duration::from_millis(100));
    // Watch the client slots through a node made before the kill: iceoryx2
    // also cleans dead nodes up whenever a node is created, so a node made
    // later would do the server's job.
    let watcher = NodeBuilder::new().create::<ipc::Service>().unwrap();
    let name = ServiceNames::new(&service).decide;
    let rr = watcher
        .service_builder(&name.as_str().try_into().unwrap())
        .request_response::<DecisionRequest, DecisionResponse>()
        .open()
        .unwrap();
    assert_eq!(rr.dynamic_config().number_of_clients(), 3);
    for (mut c, _) in helpers {
        c.kill().unwrap();
        c.wait().unwrap();
    }
    let killed = std::time::Instant::now();
    while rr.dynamic_config().number_of_clients() > 0 {
        assert!(
            killed.elapsed() < CLEANUP_EVERY * 3,
            "the server did not free the killed clients' slots"
        );
        std::thread::sleep(Duration::from_millis(10));
    }
    eprintln!("slots freed {:?} after the kill", killed.elapsed());
    // Its node would take one of the service's node slots used below.
    drop((rr, watcher));

    let mut ctl = ControlClient::new(&service, &[0.0, 0.0]).unwrap();
    let start = std::time::Instant::now();
    let mut k = 0;
    // Past the server's cleanup period, every call is answered.
    while start.elapsed() < CLEANUP_EVERY * 2 {
        let s = ctl.act(&[1.0, 1.0], &[2.0, 2.0], 8, k, Duration::from_secs(1));
        assert_eq!(s.source, Source::Fresh, "call {k}");
        k += 1;
    }
    // The dead clients' slots are free again: as many new clients as the
    // service takes, minus the one above, all connect and are answered.
    let more: Vec<_> = (0..31)
        .map(|j| {
            let mut c = ControlClient::new(&service, &[0.0, 0.0]).unwrap();
            let s = c.act(&[1.0, 1.0], &[2.0, 2.0], 8, j, Duration::from_secs(1));
            assert_eq!(s.source, Source::Fresh, "client {j}");
            c
        })
        .collect();
    drop(more);
    unsafe { libc::kill(server.id() as libc::pid_t, libc::SIGTERM) };
    assert!(server.wait().unwrap().success());
}

#[test]
fn sighup_swaps_in_a_valid_bundle_without_dropping_a_request_and_refuses_a_corrupt_one() {
    use std::io::BufRead;
    let (served, other) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
    random_bundle(served.path(), &[32, 32], 21).unwrap();
    // Wider (same dims): verifying its ~60 MB takes longer than the loop's
    // deadline, so only a load beside the serving thread holds nothing.
    random_bundle(other.path(), &[1024, 1024, 1024], 22).unwrap();
    let service = unique_service("swap");
    let (server, mut err) = serve_with(served.path(), &service, &["--backend", "native-int8"]);
    let hup = |said: &str, err: &mut dyn BufRead| {
        let t = std::time::Instant::now();
        unsafe { libc::kill(server.id() as libc::pid_t, libc::SIGHUP) };
        let mut line = String::new();
        err.read_line(&mut line).unwrap();
        eprintln!("{said}: {:?}", t.elapsed());
        assert!(line.contains(said), "{line}");
    };
    // A 1 kHz loop that runs through both swaps (until 100 calls after the
    // second, however long a loaded machine takes to reload), then returns
    // what it saw.
    let swapped = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let looped = {
        let service = service.clone();
        let swapped = swapped.clone();
        std::thread::spawn(move || {
            let mut ctl = ControlClient::new(&service, &[0.0, 0.0]).unwrap();
            let (mut held, mut actions) = (0, Vec::new());
            let mut after = 0;
            while after < 100 {
                if swapped.load(std::sync::atomic::Ordering::Relaxed) {
                    after += 1;
                }
                let s = ctl.act(&[4.0, 4.0], &[16.0, 12.0], 8, 7, Duration::from_millis(100));
                if s.source != Source::Fresh {
                    eprintln!("call {}: {:?}", actions.len(), s.source);
                    held += 1;
                }
                actions.push(s.action.to_vec());
                std::thread::sleep(Duration::from_millis(1));
            }
            (held, actions)
        })
    };
    std::thread::sleep(Duration::from_millis(150));
    // A corrupt weights file: the checksum refuses it, the old bundle serves on.
    let weights = served.path().join("weights.postcard");
    let good = std::fs::read(&weights).unwrap();
    std::fs::write(&weights, &good[..good.len() / 2]).unwrap();
    hup("still serving the previous bundle", &mut err);
    std::thread::sleep(Duration::from_millis(150));
    // Another valid bundle of the same dims, copied in: swapped in.
    for entry in std::fs::read_dir(other.path()).unwrap() {
        let path = entry.unwrap().path();
        std::fs::copy(&path, served.path().join(path.file_name().unwrap())).unwrap();
    }
    hup("reloaded", &mut err);
    swapped.store(true, std::sync::atomic::Ordering::Relaxed);
    let (held, actions) = looped.join().unwrap();
    assert_eq!(held, 0, "no request dropped or held across the swaps");
    // Same request throughout: one action before the swap, another after.
    let (first, last) = (&actions[0], &actions[actions.len() - 1]);
    assert_ne!(first, last, "the new bundle answers after the swap");
    let changes = actions.windows(2).filter(|w| w[0] != w[1]).count();
    assert_eq!(changes, 1, "the corrupt bundle never served");
    drop(server);
}

#[test]
fn the_servers_shared_memory_and_sockets_are_not_world_writable() {
    use std::os::unix::fs::MetadataExt;
    let started = std::time::SystemTime::now() - Duration::from_secs(1);
    let dir = tempfile::tempdir().unwrap();
    random_bundle(dir.path(), &[16, 16], 13).unwrap();
    let service = unique_service("perm");
    let (server, _err) = serve(dir.path(), &service);
    let uid = unsafe { libc::getuid() };
    let mut seen = 0;
    for folder in ["/dev/shm", "/tmp/iceoryx2"] {
        let Ok(entries) = std::fs::read_dir(folder) else {
            continue;
        };
        for e in entries.flatten() {
            let name = e.file_name().to_string_lossy().into_owned();
            let Ok(meta) = e.metadata() else { continue };
            let new = meta.modified().is_ok_and(|t| t >= started);
            if !name.starts_with("iox2_") || meta.uid() != uid || !new {
                continue;
            }
            seen += 1;
            assert_eq!(meta.mode() & 0o002, 0, "{folder}/{name} is world-writable");
        }
    }
    assert!(seen > 0, "the server created no iceoryx2 files to check");
    drop(server);
}

#[test]
fn spinning_and_blocking_sides_answer_each_other_alike_and_servers_stop_on_sigterm_and_sigint() {
    let dir = tempfile::tempdir().unwrap();
    random_bundle(dir.path(), &[32, 32], 13).unwrap();
    let service = unique_service("spin");
    let run = |block: &mut ControlClient, spin: &mut ControlClient| {
        for k in 0..500u64 {
            let obs = [k as f32 * 0.05, 4.0];
            let act = |c: &mut ControlClient| {
                let s = c.act(&obs, &[9.0, 9.0], 8, k, Duration::from_secs(2));
                assert_eq!(s.source, Source::Fresh, "k={k}");
                s.action.to_vec()
            };
            assert_eq!(act(block), act(spin), "k={k}");
        }
    };

    let (mut server, _err) = serve_with(dir.path(), &service, &["--wait", "spin"]);
    let mut block = ControlClient::new(&service, &[0.0, 0.0]).unwrap();
    let mut spin = ControlClient::with_wait(&service, &[0.0, 0.0], Wait::Spin).unwrap();
    run(&mut block, &mut spin);
    let asked = std::time::Instant::now();
    unsafe { libc::kill(server.id() as libc::pid_t, libc::SIGTERM) };
    assert!(server.wait().unwrap().success());
    assert!(
        asked.elapsed() < Duration::from_secs(1),
        "{:?}",
        asked.elapsed()
    );

    // The same clients, once reconnected, against a blocking server of the same name.
    let (mut server, _err) = serve(dir.path(), &service);
    for c in [&mut block, &mut spin] {
        let t = std::time::Instant::now();
        while c
            .act(&[0.0, 4.0], &[9.0, 9.0], 8, 0, Duration::from_millis(5))
            .source
            != Source::Fresh
        {
            assert!(t.elapsed() < Duration::from_secs(2), "no reconnect");
        }
    }
    run(&mut block, &mut spin);
    // Ctrl-C stops it as cleanly as SIGTERM.
    unsafe { libc::kill(server.id() as libc::pid_t, libc::SIGINT) };
    assert!(server.wait().unwrap().success());
}

/// A network that gives NaN is answered `Internal`, and the server keeps
/// the cause for its operator (the wire carries only the status).
#[test]
fn an_internal_answer_keeps_its_cause_on_the_server() {
    use dpx_edge::bundle::EdgeBackend;
    use dpx_edge::ipc::Server;
    use dpx_edge::DecideError;
    let dir = tempfile::tempdir().unwrap();
    random_bundle(dir.path(), &[16], 12).unwrap();
    let mut bundle = Bundle::load(dir.path()).unwrap();
    let mut weights = bundle.weights().clone();
    for critic in &mut weights.critics {
        critic.fill(f32::NAN);
    }
    bundle.replace_weights(weights).unwrap();
    let backend = EdgeBackend::NativeF32
        .build(&bundle, Isa::detect())
        .unwrap();
    let service = unique_service("internal");
    let mut server = Server::new(&service, &bundle.manifest, backend, Wait::Block).unwrap();
    assert_eq!(server.internal_errors().count, 0);
    std::thread::scope(|s| {
        let asked = s.spawn(|| {
            let mut client = Client::connect(&service, Duration::from_secs(5)).unwrap();
            let req =
                DecisionRequest::new(1, &[1.0, 2.0], &[3.0, 4.0], 4, Selection::Critic, 0).unwrap();
            client.decide(&req, Duration::from_secs(5)).unwrap()
        });
        while !asked.is_finished() {
            server.answer_pending().unwrap();
        }
        assert_eq!(asked.join().unwrap().status(), Status::Internal);
    });
    let internal = server.internal_errors();
    assert_eq!(internal.count, 1);
    assert_eq!(internal.last, Some(DecideError::NonFiniteOutput));
}
