//! A dpx decision on a Cortex-M4F with no operating system and no heap.
//!
//! The committed pointmaze bundle is embedded in flash. At start the
//! firmware checks each file against the manifest's SHA-256, reads the
//! weights in place (`dpx_shared::weights::view`), packs the int8 networks
//! into static buffers, and then decides on 100 fixed contexts and noise
//! keys. Every decision is printed over semihosting with its context, as
//! the bits of each value, so that the host can decide on the same context
//! and compare (`scripts/test_cortex_m.sh`); the last line is the memory
//! footprint. Built for QEMU's MPS2 AN386 board: `cargo run --release`.
#![no_std]
#![no_main]

mod footprint;

use cortex_m_rt::entry;
use cortex_m_semihosting::{debug, hprint, hprintln};
use dpx_edge::kernel::int8::{pack_into, packed_size, QNet};
use dpx_edge::kernel::Isa;
use dpx_edge::{NativeInt8Backend, Reranker};
use dpx_shared::manifest::{FileRole, Sha256, MAX_DIM, MAX_ENSEMBLE};
use dpx_shared::weights::view::{F32s, Int8LayerView, Int8WeightsView, NativeWeightsView};
use dpx_shared::{CandidateNoise, Manifest, NetSpec, Selection};
use panic_semihosting as _;
use static_cell::{ConstStaticCell, StaticCell};

/// Candidates per decision (the bundle's default N) and the widest layer.
const N: usize = 16;
const WIDTH: usize = 256;
/// Decisions the host checks.
const CONTEXTS: u64 = 100;
/// Noise seed of the contexts, apart from the bundle's candidate noise.
const CONTEXT_SEED: u64 = 0x00c0_47e4;

static MANIFEST: &[u8] = include_bytes!("../../models/pointmaze-medium/manifest.bin");
static WEIGHTS: &[u8] = include_bytes!("../../models/pointmaze-medium/weights.postcard");
static INT8: &[u8] = include_bytes!("../../models/pointmaze-medium/weights.int8.postcard");

/// Storage of the packed int8 networks, proposer first: the embedded
/// bundle's `packed_size`s summed (proposer 7-256-256-256-2, two critic
/// members 6-128-128-128-1), so that none is left over; the start refuses
/// a bundle that needs more.
const PACKED_I8S: usize = 141_312 + 2 * 37_888;
const PACKED_I32S: usize = 800 + 2 * 416;
const PACKED_F32S: usize = 3_136 + 2 * 1_600;

struct Packed {
    i8s: [i8; PACKED_I8S],
    i32s: [i32; PACKED_I32S],
    f32s: [f32; PACKED_F32S],
}

static PACKED: ConstStaticCell<Packed> = ConstStaticCell::new(Packed {
    i8s: [0; PACKED_I8S],
    i32s: [0; PACKED_I32S],
    f32s: [0.0; PACKED_F32S],
});
static BACKEND: StaticCell<NativeInt8Backend<'static, N, WIDTH>> = StaticCell::new();
static RERANKER: StaticCell<Reranker<N>> = StaticCell::new();

#[entry]
fn main() -> ! {
    footprint::paint_stack();
    let code = match start().and_then(decide) {
        Ok(()) => debug::EXIT_SUCCESS,
        Err(e) => {
            hprintln!("error: {}", e);
            debug::EXIT_FAILURE
        }
    };
    debug::exit(code);
    loop {}
}

/// What the decisions run on, in statics.
struct Started {
    manifest: &'static Manifest,
    backend: &'static mut NativeInt8Backend<'static, N, WIDTH>,
    reranker: &'static mut Reranker<N>,
    packed_bytes: usize,
    stack_bytes: usize,
}

static STARTED_MANIFEST: StaticCell<Manifest> = StaticCell::new();

/// Verifies and decodes the embedded bundle and packs its networks. Not
/// inlined, so that its frame (the backend and reranker are built on the
/// stack before they move into their statics) is gone before the decisions.
#[inline(never)]
fn start() -> Result<Started, Error> {
    let manifest = Manifest::from_postcard(MANIFEST).map_err(Error::Manifest)?;
    let manifest = STARTED_MANIFEST.try_init(manifest).ok_or(Error::Started)?;
    for (role, bytes) in [
        (FileRole::NativeWeights, WEIGHTS),
        (FileRole::Int8Weights, INT8),
    ] {
        let entry = manifest.file(role).map_err(Error::Manifest)?;
        if entry.bytes != bytes.len() as u64 || entry.sha256 != Sha256::of(bytes) {
            return Err(Error::Checksum(role));
        }
    }
    let native = NativeWeightsView::decode(WEIGHTS).map_err(Error::Weights)?;
    let int8 = Int8WeightsView::decode(INT8).map_err(Error::Weights)?;
    let scales = manifest.int8.as_ref().ok_or(Error::NotInt8)?;
    if native.critics.len() != int8.critics.len()
        || int8.critics.len() != scales.critic_scales.len()
    {
        return Err(Error::Members);
    }

    let Packed { i8s, i32s, f32s } = PACKED.take();
    let mut storage = Storage {
        i8s,
        i32s,
        f32s,
        used: 0,
    };
    let proposer = storage.pack(
        &manifest.proposer,
        native.proposer,
        &int8.proposer,
        &scales.proposer_scales,
    )?;
    // The proposer holds the places of members the bundle does not have.
    let mut critics = [proposer; MAX_ENSEMBLE];
    let members = native
        .critics
        .iter()
        .zip(&int8.critics)
        .zip(&scales.critic_scales);
    for (slot, ((params, layers), act_scales)) in critics.iter_mut().zip(members) {
        *slot = storage.pack(&manifest.critic.net, *params, layers, act_scales)?;
    }
    let critics = &critics[..int8.critics.len()];
    let backend =
        NativeInt8Backend::new(Isa::portable(), proposer, critics).map_err(Error::Backend)?;
    let reranker = Reranker::new(manifest).map_err(Error::Manifest)?;
    Ok(Started {
        manifest,
        backend: BACKEND.try_init(backend).ok_or(Error::Started)?,
        reranker: RERANKER.try_init(reranker).ok_or(Error::Started)?,
        packed_bytes: storage.used,
        stack_bytes: footprint::stack_high_water(),
    })
}

/// The decisions on fixed contexts, printed; then the footprint, with the
/// decisions' stack apart from the start's.
#[inline(never)]
fn decide(s: Started) -> Result<(), Error> {
    footprint::paint_stack();
    let (od, gd) = (s.manifest.obs_dim as usize, s.manifest.goal_dim as usize);
    let norm = &s.manifest.normalization;
    let contexts = CandidateNoise::new(CONTEXT_SEED);
    for key in 0..CONTEXTS {
        // A context around the dataset's: mean + std * a standard normal.
        let mut z = [0f32; 2 * MAX_DIM];
        contexts.fill_normal(key, &mut z[..od + gd]);
        let (mut obs, mut goal) = ([0f32; MAX_DIM], [0f32; MAX_DIM]);
        for i in 0..od {
            obs[i] = norm.obs_mean[i] + norm.obs_std[i] * z[i];
        }
        for i in 0..gd {
            goal[i] = norm.goal_mean[i] + norm.goal_std[i] * z[od + i];
        }
        let (obs, goal) = (&obs[..od], &goal[..gd]);
        let d = s
            .reranker
            .decide(s.backend, obs, goal, N, Selection::Critic, key)
            .map_err(Error::Decide)?;
        hprint!(
            "decision key={} n={} chosen={} score={:08x}",
            key,
            d.n,
            d.chosen,
            d.score.to_bits()
        );
        print_bits(" action=", d.action());
        print_bits(" obs=", obs);
        print_bits(" goal=", goal);
        hprintln!();
    }
    let bundle_bytes = WEIGHTS.len() + INT8.len() + MANIFEST.len();
    footprint::report(bundle_bytes, s.packed_bytes, s.stack_bytes);
    Ok(())
}

fn print_bits(label: &str, values: &[f32]) {
    hprint!("{}", label);
    for (i, v) in values.iter().enumerate() {
        hprint!("{}{:08x}", if i == 0 { "" } else { "," }, v.to_bits());
    }
}

/// What is left of the packed networks' static buffers.
struct Storage {
    i8s: &'static mut [i8],
    i32s: &'static mut [i32],
    f32s: &'static mut [f32],
    /// Bytes packed so far.
    used: usize,
}

impl Storage {
    /// Packs one network into the front of what is left.
    fn pack(
        &mut self,
        spec: &NetSpec,
        params: F32s<'_>,
        layers: &[Int8LayerView<'_>],
        act_scales: &[f32],
    ) -> Result<QNet<'static>, Error> {
        let need = packed_size(spec);
        let (i8s, rest_i8s) = core::mem::take(&mut self.i8s)
            .split_at_mut_checked(need.i8s)
            .ok_or(Error::Capacity)?;
        let (i32s, rest_i32s) = core::mem::take(&mut self.i32s)
            .split_at_mut_checked(need.i32s)
            .ok_or(Error::Capacity)?;
        let (f32s, rest_f32s) = core::mem::take(&mut self.f32s)
            .split_at_mut_checked(need.f32s)
            .ok_or(Error::Capacity)?;
        (self.i8s, self.i32s, self.f32s) = (rest_i8s, rest_i32s, rest_f32s);
        self.used += need.i8s + 4 * need.i32s + 4 * need.f32s;
        pack_into(spec, params, layers, act_scales, i8s, i32s, f32s).map_err(Error::Kernel)
    }
}

/// Why the firmware stopped.
enum Error {
    Manifest(dpx_shared::ManifestError),
    Checksum(FileRole),
    Weights(dpx_shared::weights::view::ViewError),
    NotInt8,
    Members,
    Capacity,
    Kernel(dpx_edge::kernel::KernelError),
    Backend(dpx_edge::BackendError),
    Decide(dpx_edge::DecideError),
    Started,
}

impl core::fmt::Display for Error {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            Self::Manifest(e) => write!(f, "manifest: {e}"),
            Self::Checksum(role) => {
                write!(f, "the {role:?} file is not the one the manifest signs")
            }
            Self::Weights(e) => write!(f, "weights: {e}"),
            Self::NotInt8 => write!(f, "the bundle has no int8 networks"),
            Self::Members => write!(
                f,
                "the weights files and manifest disagree on the critic members"
            ),
            Self::Capacity => write!(f, "the packed networks do not fit the static buffers"),
            Self::Kernel(e) => write!(f, "packing: {e:?}"),
            Self::Backend(e) => write!(f, "backend: {e}"),
            Self::Decide(e) => write!(f, "decision: {e}"),
            Self::Started => write!(f, "started twice"),
        }
    }
}
