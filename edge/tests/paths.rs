//! Every kernel path this CPU has makes the committed bundle's decisions as
//! the portable path does: the int8 paths bit for bit (pick, action, value),
//! the f32 paths up to an FMA's rounding. Run natively and, in CI, under
//! qemu for aarch64 with and without `dotprod` and `i8mm`.

use dpx_edge::bundle::{Bundle, EdgeBackend};
use dpx_edge::kernel::{Isa, IsaKind};
use dpx_edge::Reranker;
use dpx_shared::wire::MAX_N;
use dpx_shared::{CandidateNoise, Selection};

fn committed_bundle() -> Bundle {
    Bundle::load(
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../models/pointmaze-medium"),
    )
    .unwrap()
}

/// 24 contexts spread over the maze and a little beyond it (few enough for
/// an emulated CPU, where a decision takes a hundred times longer).
fn contexts() -> Vec<([f32; 2], [f32; 2])> {
    let noise = CandidateNoise::new(7);
    (0..24)
        .map(|k| {
            let mut v = [0f32; 4];
            noise.fill_normal(k, &mut v);
            let at = |x: f32| 10.0 + 7.0 * x;
            ([at(v[0]), at(v[1])], [at(v[2]), at(v[3])])
        })
        .collect()
}

/// (chosen, action, value) of every context at N = 1 and 16 on `which`
/// running on `isa`.
fn decide_all(b: &Bundle, which: EdgeBackend, isa: Isa) -> Vec<(usize, Vec<f32>, f32)> {
    let mut backend = which.build(b, isa).unwrap();
    let mut r = Box::new(Reranker::<MAX_N>::new(&b.manifest).unwrap());
    let mut out = Vec::new();
    for (k, (obs, goal)) in contexts().iter().enumerate() {
        for n in [1, 16] {
            let d = r
                .decide(&mut backend, obs, goal, n, Selection::Critic, k as u64)
                .unwrap();
            out.push((d.chosen, d.action().to_vec(), d.score));
        }
    }
    out
}

fn paths() -> Vec<Isa> {
    IsaKind::ALL
        .into_iter()
        .filter(|&k| k != IsaKind::Portable)
        .filter_map(Isa::if_supported)
        .collect()
}

#[test]
fn every_int8_path_decides_as_the_portable_one_to_the_bit() {
    let b = committed_bundle();
    let want = decide_all(&b, EdgeBackend::NativeInt8, Isa::portable());
    for isa in paths() {
        let got = decide_all(&b, EdgeBackend::NativeInt8, isa);
        for (k, (g, w)) in got.iter().zip(&want).enumerate() {
            assert_eq!(
                g.0,
                w.0,
                "{}: decision {k} picked another candidate",
                isa.kind().name()
            );
            assert_eq!(g.1, w.1, "{}: decision {k}'s action", isa.kind().name());
            assert_eq!(
                g.2.to_bits(),
                w.2.to_bits(),
                "{}: decision {k}'s value",
                isa.kind().name()
            );
        }
        dpx_host::paths::ran("edge int8 bundle decisions", isa.kind().name());
    }
}

#[test]
fn every_f32_path_decides_as_the_portable_one_up_to_rounding() {
    let b = committed_bundle();
    let want = decide_all(&b, EdgeBackend::NativeF32, Isa::portable());
    for isa in paths() {
        let got = decide_all(&b, EdgeBackend::NativeF32, isa);
        let same: Vec<_> = got.iter().zip(&want).filter(|(g, w)| g.0 == w.0).collect();
        // Two candidates within an FMA's rounding of each other may swap.
        assert!(
            same.len() * 100 >= got.len() * 99,
            "{}: {} of {} picks alike",
            isa.kind().name(),
            same.len(),
            got.len()
        );
        for (g, w) in same {
            for (a, b) in g.1.iter().zip(&w.1) {
                assert!(
                    (a - b).abs() <= 1e-4,
                    "{}: action {a} against {b}",
                    isa.kind().name()
                );
            }
        }
        dpx_host::paths::ran("edge f32 bundle decisions", isa.kind().name());
    }
}
