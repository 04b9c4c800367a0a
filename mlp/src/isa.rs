//! What the CPU can do, detected once, and the one knob that overrides it.
//!
//! Two choices are made here: the SIMD level the elementwise kernels are
//! compiled for (the same Rust source, built three times by
//! [`multiversion!`]), and which bf16 matmul runs (AMX tiles, AVX-512
//! VDPBF16PS, or the portable reference). The f32 matmul is the `gemm`
//! crate's, which dispatches on its own.
//! `DPX_MLP_KERNEL=portable|avx2|avx512|avx512bf16|amx` caps the detection
//! so that paths can be compared on one machine.

use crate::net::Precision;
use std::sync::OnceLock;

/// The SIMD level of the elementwise kernels.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum Simd {
    /// Whatever the target's baseline is.
    Portable,
    /// AVX2 and FMA (x86_64).
    Avx2,
    /// AVX-512 F, BW, VL (x86_64).
    Avx512,
}

/// The bf16 matmul with f32 accumulation.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Bf16Matmul {
    /// Plain Rust on the packed operands: the reference, and the path of
    /// CPUs without bf16 instructions (slower than f32 there).
    Portable,
    /// VDPBF16PS (AVX-512 BF16: AMD Zen 4, Intel Cooper Lake and later).
    Avx512Bf16,
    /// TDPBF16PS on AMX tiles (Intel Sapphire Rapids and later).
    Amx,
}

/// The kernels this process runs. Only [`Kernels::detect`] and
/// [`Kernels::portable`] make one, so that no kernel executes an
/// instruction the CPU lacks.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Kernels {
    simd: Simd,
    bf16: Bf16Matmul,
}

impl Kernels {
    /// Plain Rust everywhere.
    pub const fn portable() -> Self {
        Self {
            simd: Simd::Portable,
            bf16: Bf16Matmul::Portable,
        }
    }

    /// The best the CPU supports, capped by `DPX_MLP_KERNEL`; detected once
    /// per process (asking Linux for the AMX tile state on the way).
    pub fn detect() -> Self {
        static DETECTED: OnceLock<Kernels> = OnceLock::new();
        *DETECTED.get_or_init(|| {
            let cap = std::env::var("DPX_MLP_KERNEL").ok();
            Self::detect_capped(cap.as_deref())
        })
    }

    fn detect_capped(cap: Option<&str>) -> Self {
        let cap = match cap {
            None => Cap::ALL,
            Some(name) => Cap::named(name).unwrap_or_else(|| {
                eprintln!(
                    "DPX_MLP_KERNEL={name} is not one of {}; ignoring it",
                    Cap::NAMES.join(", ")
                );
                Cap::ALL
            }),
        };
        Self::choose(
            cap,
            dpx_cpu::Features::detect(),
            dpx_cpu::request_amx_tile_state,
        )
    }

    /// The best kernels of a CPU with `cpu`, at most `cap`; `tiles` asks
    /// for the AMX tile state, only where AMX would be chosen.
    fn choose(cap: Cap, cpu: dpx_cpu::Features, tiles: impl FnOnce() -> bool) -> Self {
        let mut k = Self::portable();
        if cap >= Cap(1) && cpu.avx2_fma {
            k.simd = Simd::Avx2;
        }
        if cap >= Cap(2) && cpu.avx512 && cpu.avx2_fma {
            k.simd = Simd::Avx512;
        }
        if cap >= Cap(3) && k.simd == Simd::Avx512 && cpu.avx512_bf16 {
            k.bf16 = Bf16Matmul::Avx512Bf16;
        }
        if cap >= Cap(4) && k.simd == Simd::Avx512 && cpu.amx_bf16 && tiles() {
            k.bf16 = Bf16Matmul::Amx;
        }
        k
    }

    /// The elementwise kernels' SIMD level.
    pub const fn simd(self) -> Simd {
        self.simd
    }

    /// The bf16 matmul.
    pub const fn bf16(self) -> Bf16Matmul {
        self.bf16
    }

    /// Whether bf16 matmuls run on bf16 hardware (otherwise they are slower than f32).
    pub const fn has_fast_bf16(self) -> bool {
        !matches!(self.bf16, Bf16Matmul::Portable)
    }

    /// These kernels with the bf16 matmul capped at `bf16` (for tests and
    /// benchmarks that compare paths; a cap never adds an instruction set).
    pub fn with_bf16_at_most(self, bf16: Bf16Matmul) -> Self {
        let bf16 = match (self.bf16, bf16) {
            (have, Bf16Matmul::Amx) => have,
            (Bf16Matmul::Amx | Bf16Matmul::Avx512Bf16, Bf16Matmul::Avx512Bf16)
                if dpx_cpu::Features::detect().avx512_bf16 =>
            {
                Bf16Matmul::Avx512Bf16
            }
            _ => Bf16Matmul::Portable,
        };
        Self { bf16, ..self }
    }

    /// Short description of the kernels a run at `precision` uses, for
    /// logs and benchmark output (f32 matmuls go through the `gemm` crate).
    pub fn describe(self, precision: Precision) -> String {
        let simd = match self.simd {
            Simd::Portable => "portable",
            Simd::Avx2 => "AVX2",
            Simd::Avx512 => "AVX-512",
        };
        let matmul = match (precision, self.bf16) {
            (Precision::F32, _) => "gemm f32",
            (Precision::Bf16, Bf16Matmul::Portable) => "portable bf16",
            (Precision::Bf16, Bf16Matmul::Avx512Bf16) => "AVX-512 BF16",
            (Precision::Bf16, Bf16Matmul::Amx) => "AMX bf16",
        };
        format!("{simd} elementwise, {matmul} matmul")
    }
}

/// `DPX_MLP_KERNEL`'s cap: the rank of the fastest path it admits.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
struct Cap(u8);

impl Cap {
    /// The knob's names, slowest first; a name's rank is its position.
    const NAMES: [&'static str; 5] = ["portable", "avx2", "avx512", "avx512bf16", "amx"];
    const ALL: Self = Self(4);

    fn named(name: &str) -> Option<Self> {
        Self::NAMES
            .iter()
            .position(|&n| n == name)
            .map(|r| Self(r as u8))
    }
}

/// Defines `fn name(simd: Simd, args...) -> ret` that runs one body compiled
/// for the given SIMD level: the body is inlined into an AVX-512 and an AVX2
/// copy with those target features, and a portable one.
macro_rules! multiversion {
    ($(#[$meta:meta])* $vis:vis fn $name:ident($($arg:ident : $ty:ty),* $(,)?) $(-> $ret:ty)? $body:block) => {
        $(#[$meta])*
        $vis fn $name(simd: $crate::isa::Simd, $($arg: $ty),*) $(-> $ret)? {
            #[inline(always)]
            fn body($($arg: $ty),*) $(-> $ret)? $body
            #[cfg(target_arch = "x86_64")]
            #[target_feature(enable = "avx512f,avx512bw,avx512vl,avx2,fma")]
            unsafe fn avx512($($arg: $ty),*) $(-> $ret)? { body($($arg),*) }
            #[cfg(target_arch = "x86_64")]
            #[target_feature(enable = "avx2,fma")]
            unsafe fn avx2($($arg: $ty),*) $(-> $ret)? { body($($arg),*) }
            match simd {
                // SAFETY: a Simd level above Portable comes only from
                // detection on this CPU (Kernels::detect).
                #[cfg(target_arch = "x86_64")]
                $crate::isa::Simd::Avx512 => unsafe { avx512($($arg),*) },
                #[cfg(target_arch = "x86_64")]
                $crate::isa::Simd::Avx2 => unsafe { avx2($($arg),*) },
                _ => body($($arg),*),
            }
        }
    };
}
pub(crate) use multiversion;

#[cfg(test)]
mod tests {
    use super::*;

    use dpx_cpu::Features;

    const EVERYTHING: Features = Features {
        avx2_fma: true,
        avx512: true,
        avx512_vnni: true,
        avx512_bf16: true,
        amx_int8: true,
        amx_bf16: true,
        ..Features::NONE
    };

    fn choose(cap: &str, cpu: Features, tiles: bool) -> Kernels {
        Kernels::choose(Cap::named(cap).unwrap(), cpu, || tiles)
    }

    #[test]
    fn each_cap_stops_at_its_path() {
        let at = |cap| {
            let k = choose(cap, EVERYTHING, true);
            (k.simd(), k.bf16())
        };
        use Bf16Matmul as B;
        assert_eq!(at("portable"), (Simd::Portable, B::Portable));
        assert_eq!(at("avx2"), (Simd::Avx2, B::Portable));
        assert_eq!(at("avx512"), (Simd::Avx512, B::Portable));
        assert_eq!(at("avx512bf16"), (Simd::Avx512, B::Avx512Bf16));
        assert_eq!(at("amx"), (Simd::Avx512, B::Amx));
        assert_eq!(Cap::named("sse2"), None);
    }

    #[test]
    fn a_missing_feature_is_never_chosen() {
        // Without AVX-512 no AVX-512 bf16 matmul, even where the bit is set.
        let avx2_only = Features {
            avx512: false,
            ..EVERYTHING
        };
        let k = choose("amx", avx2_only, true);
        assert_eq!((k.simd(), k.bf16()), (Simd::Avx2, Bf16Matmul::Portable));
        // AMX refused by the OS: the AVX-512 BF16 matmul instead.
        let k = choose("amx", EVERYTHING, false);
        assert_eq!(k.bf16(), Bf16Matmul::Avx512Bf16);
        assert_eq!(choose("amx", Features::NONE, true), Kernels::portable());
    }

    #[test]
    fn the_tile_state_is_asked_for_only_when_amx_would_run() {
        let asked = std::cell::Cell::new(false);
        let ask = || {
            asked.set(true);
            true
        };
        Kernels::choose(Cap::named("avx512bf16").unwrap(), EVERYTHING, ask);
        assert!(!asked.get());
        Kernels::choose(Cap::ALL, EVERYTHING, ask);
        assert!(asked.get());
    }
}
