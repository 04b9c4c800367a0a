//! Native MLP kernels on borrowed weights and caller-owned scratch: [`f32`]
//! and [`int8`], sharing the GELU and LayerNorm of [`act`].
//!
//! Written by hand because the edge runs without std or an allocator, and no
//! well-kept no_std crate runs an MLP on borrowed weights, let alone an int8
//! matmul: tract and onnxruntime need std and allocate on every run.
//!
//! The portable paths are the baseline and build for any target. On x86_64
//! [`x86`] overrides the int8 matmul with AVX-512 VNNI, AVX-VNNI or AVX2 (and
//! compiles the rest for those features), [`amx`] with AMX tiles, and
//! [`x86_f32`] the f32 matmul with AVX2 or AVX-512 FMA; on aarch64
//! [`aarch64`] overrides the f32 matmul with NEON FMA and the int8 one with
//! SDOT or SMMLA. The [`Isa`] chosen once at start says which path runs,
//! and `DPX_KERNEL` forces one (`portable`, `avx2`, `avxvnni`,
//! `avx512vnni`, `amx`, `neon`, `dotprod`, `i8mm`) so that paths can be
//! compared on one machine.

#[cfg(target_arch = "aarch64")]
pub mod aarch64;
pub mod act;
#[cfg(target_arch = "x86_64")]
pub mod amx;
pub mod f32;
pub mod int8;
pub mod quant;
#[cfg(target_arch = "x86_64")]
pub mod x86;
#[cfg(target_arch = "x86_64")]
pub mod x86_f32;

pub use self::f32::mlp_forward;

/// Why a kernel refused its networks or buffers.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum KernelError {
    /// The batch or a width exceeds the buffers' or the network's capacity.
    Capacity,
    /// The layers do not chain, or a slice does not have its spec's length.
    Params,
    /// An int8 weight is -128 or a weight scale is not a positive number:
    /// the kernels' symmetric grid is [-127, 127] (AVX2's VPSIGNB would wrap
    /// -128, so the ISA paths would disagree).
    Int8Range,
}

/// An instruction set path of the int8 kernel.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum IsaKind {
    /// Plain Rust, any target.
    Portable,
    /// VPMADDUBSW int8 matmul, FMA f32 matmul and AVX2 + FMA GELU/LayerNorm
    /// (x86_64).
    Avx2,
    /// 256-bit VEX VPDPBUSD int8 matmul, otherwise as [`Self::Avx2`]
    /// (x86_64 with AVX-VNNI: Intel Core from Alder Lake on, AMD Zen 5).
    AvxVnni,
    /// VPDPBUSD int8 matmul, AVX-512 FMA f32 matmul and AVX-512
    /// GELU/LayerNorm (x86_64).
    Avx512Vnni,
    /// AMX tile int8 matmul, otherwise as [`Self::Avx512Vnni`] (x86_64;
    /// Linux grants the tile state on detection).
    Amx,
    /// NEON FMA f32 matmul, the portable int8 matmul (aarch64).
    Neon,
    /// SDOT int8 matmul, otherwise as [`Self::Neon`] (aarch64 with
    /// `dotprod`: Cortex-A75 and later, Neoverse N1 and later).
    Dotprod,
    /// SMMLA int8 matmul, otherwise as [`Self::Neon`] (aarch64 with `i8mm`:
    /// Cortex-A710 and later, Neoverse V1 and later).
    I8mm,
}

impl IsaKind {
    /// Every path, slowest first within each architecture.
    pub const ALL: [IsaKind; 8] = [
        IsaKind::Portable,
        IsaKind::Avx2,
        IsaKind::AvxVnni,
        IsaKind::Avx512Vnni,
        IsaKind::Amx,
        IsaKind::Neon,
        IsaKind::Dotprod,
        IsaKind::I8mm,
    ];

    /// Short name, as `DPX_KERNEL` takes it.
    pub const fn name(self) -> &'static str {
        match self {
            Self::Portable => "portable",
            Self::Avx2 => "avx2",
            Self::AvxVnni => "avxvnni",
            Self::Avx512Vnni => "avx512vnni",
            Self::Amx => "amx",
            Self::Neon => "neon",
            Self::Dotprod => "dotprod",
            Self::I8mm => "i8mm",
        }
    }
}

/// A path the running CPU is known to support: only [`Isa::portable`] and
/// (with std) detection make one, so that a kernel never executes an
/// instruction the CPU lacks.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Isa(IsaKind);

impl Isa {
    /// The portable path.
    pub const fn portable() -> Self {
        Self(IsaKind::Portable)
    }

    /// Uses `kind` without checking the CPU.
    ///
    /// # Safety
    /// The CPU must support `kind`'s instructions (a bare-metal build that
    /// knows its chip), and for AMX the tile state must be enabled.
    pub const unsafe fn assume(kind: IsaKind) -> Self {
        Self(kind)
    }

    /// Which path this is.
    pub const fn kind(self) -> IsaKind {
        self.0
    }

    /// `kind` if this CPU supports it ([`dpx_cpu::Features::detect`]).
    #[cfg(feature = "std")]
    pub fn if_supported(kind: IsaKind) -> Option<Self> {
        let cpu = dpx_cpu::Features::detect();
        let ok = match kind {
            IsaKind::Portable => true,
            #[cfg(target_arch = "x86_64")]
            IsaKind::Avx2 => cpu.avx2_fma,
            #[cfg(target_arch = "x86_64")]
            IsaKind::AvxVnni => cpu.avx_vnni,
            // AVX2 and FMA too: the f32 kernel runs its AVX2 matmul on this path.
            #[cfg(target_arch = "x86_64")]
            IsaKind::Avx512Vnni => cpu.avx2_fma && cpu.avx512_vnni,
            #[cfg(target_arch = "x86_64")]
            IsaKind::Amx => {
                cpu.avx2_fma && cpu.avx512_vnni && cpu.amx_int8 && dpx_cpu::request_amx_tile_state()
            }
            #[cfg(target_arch = "aarch64")]
            IsaKind::Neon => cpu.neon,
            #[cfg(target_arch = "aarch64")]
            IsaKind::Dotprod => cpu.neon && cpu.dotprod,
            #[cfg(target_arch = "aarch64")]
            IsaKind::I8mm => cpu.neon && cpu.i8mm,
            _ => false,
        };
        ok.then_some(Self(kind))
    }

    /// The fastest supported path, or the one `DPX_KERNEL` names (an unknown
    /// or unsupported name falls back to the fastest, with a warning).
    #[cfg(feature = "std")]
    pub fn detect() -> Self {
        let best = || {
            IsaKind::ALL
                .iter()
                .rev()
                .find_map(|&k| Self::if_supported(k))
                .unwrap_or(Self::portable())
        };
        match std::env::var("DPX_KERNEL") {
            Ok(name) => {
                let forced = IsaKind::ALL
                    .iter()
                    .find(|k| k.name() == name)
                    .and_then(|&k| Self::if_supported(k));
                forced.unwrap_or_else(|| {
                    std::eprintln!(
                        "dpx: DPX_KERNEL={name} is not a supported path here; using the fastest"
                    );
                    best()
                })
            }
            Err(_) => best(),
        }
    }
}
