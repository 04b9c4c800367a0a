//! The Cortex-M firmware's decisions (`firmware/`, run under
//! qemu-system-arm) are the host's native int8 decisions on the same
//! contexts and noise keys, bit for bit: pick, value and action, on the
//! portable path and on the fastest this CPU has.

use dpx_edge::bundle::Bundle;
use dpx_edge::kernel::Isa;
use dpx_edge::Reranker;
use dpx_shared::Selection;

/// One decision as the firmware printed it, values as their bits.
#[derive(Debug, PartialEq)]
struct Printed {
    key: u64,
    n: usize,
    chosen: usize,
    score: u32,
    action: Vec<u32>,
    obs: Vec<u32>,
    goal: Vec<u32>,
}

fn parse(line: &str) -> Printed {
    let field = |name: &str| {
        line.split(' ')
            .find_map(|f| f.strip_prefix(name)?.strip_prefix('='))
            .unwrap_or_else(|| panic!("no {name} in {line:?}"))
    };
    let number = |name| field(name).parse().unwrap();
    let bits = |name| {
        field(name)
            .split(',')
            .map(|h| u32::from_str_radix(h, 16).unwrap())
            .collect::<Vec<u32>>()
    };
    Printed {
        key: number("key") as u64,
        n: number("n"),
        chosen: number("chosen"),
        score: bits("score")[0],
        action: bits("action"),
        obs: bits("obs"),
        goal: bits("goal"),
    }
}

fn floats(bits: &[u32]) -> Vec<f32> {
    bits.iter().map(|&b| f32::from_bits(b)).collect()
}

#[test]
#[ignore = "needs the firmware's output from qemu-system-arm: scripts/test_cortex_m.sh runs it"]
fn the_firmware_decides_as_the_host_to_the_bit() {
    let log =
        std::env::var("DPX_CORTEX_M_LOG").expect("DPX_CORTEX_M_LOG names the firmware's output");
    let text = std::fs::read_to_string(&log).unwrap();
    let printed: Vec<Printed> = text
        .lines()
        .filter(|l| l.starts_with("decision "))
        .map(parse)
        .collect();
    assert!(
        text.lines().any(|l| l.starts_with("footprint {")),
        "the firmware did not finish:\n{text}"
    );
    assert_eq!(printed.len(), 100, "{text}");

    let bundle = Bundle::load(
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../models/pointmaze-medium"),
    )
    .unwrap();
    for isa in [Isa::portable(), Isa::detect()] {
        let mut backend = bundle.native_int8_backend::<16, 256>(isa).unwrap();
        let mut reranker = Box::new(Reranker::<16>::new(&bundle.manifest).unwrap());
        for p in &printed {
            let (obs, goal) = (floats(&p.obs), floats(&p.goal));
            let d = reranker
                .decide(&mut backend, &obs, &goal, p.n, Selection::Critic, p.key)
                .unwrap();
            let host = Printed {
                chosen: d.chosen,
                score: d.score.to_bits(),
                action: d.action().iter().map(|v| v.to_bits()).collect(),
                obs: p.obs.clone(),
                goal: p.goal.clone(),
                ..*p
            };
            assert_eq!(&host, p, "key {} on {}", p.key, isa.kind().name());
        }
    }
    // The contexts are not all alike: the picks spread over the candidates.
    let mut picks: Vec<usize> = printed.iter().map(|p| p.chosen).collect();
    picks.sort();
    picks.dedup();
    assert!(picks.len() >= 8, "{picks:?}");
}
