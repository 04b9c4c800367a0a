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
        let rank = |name: &str| match name {
            "portable" => Some(0),
            "avx2" => Some(1),
            "avx512" => Some(2),
            "avx512bf16" => Some(3),
            "amx" => Some(4),
            _ => None,
        };
        let cap = match cap {
            None => 4,
            Some(name) => rank(name).unwrap_or_else(|| {
                eprintln!(
                    "DPX_MLP_KERNEL={name} is not one of portable, avx2, avx512, avx512bf16, amx; ignoring it"
                );
                4
            }),
        };
        let mut k = Self::portable();
        #[cfg(target_arch = "x86_64")]
        {
            if cap >= 1 && is_x86_feature_detected!("avx2") && is_x86_feature_detected!("fma") {
                k.simd = Simd::Avx2;
            }
            if cap >= 2
                && is_x86_feature_detected!("avx512f")
                && is_x86_feature_detected!("avx512bw")
                && is_x86_feature_detected!("avx512vl")
            {
                k.simd = Simd::Avx512;
            }
            if cap >= 3 && k.simd == Simd::Avx512 && cpu_has_avx512_bf16() {
                k.bf16 = Bf16Matmul::Avx512Bf16;
            }
            if cap >= 4 && k.simd == Simd::Avx512 && cpu_has_amx_bf16() && tile_state_granted() {
                k.bf16 = Bf16Matmul::Amx;
            }
        }
        let _ = cap;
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
                if cpu_has_avx512_bf16() =>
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

/// Whether CPUID reports AMX-TILE and AMX-BF16 (leaf 7, EDX bits 24 and
/// 22); `is_x86_feature_detected!` does not take AMX names on stable Rust.
#[cfg(target_arch = "x86_64")]
fn cpu_has_amx_bf16() -> bool {
    let edx = core::arch::x86_64::__cpuid_count(7, 0).edx;
    edx & (1 << 24) != 0 && edx & (1 << 22) != 0
}

fn cpu_has_avx512_bf16() -> bool {
    #[cfg(target_arch = "x86_64")]
    return is_x86_feature_detected!("avx512f") && is_x86_feature_detected!("avx512bf16");
    #[cfg(not(target_arch = "x86_64"))]
    return false;
}

#[cfg(all(target_arch = "x86_64", target_os = "linux"))]
fn tile_state_granted() -> bool {
    dpx_edge::kernel::amx::request_tile_state()
}

#[cfg(all(target_arch = "x86_64", not(target_os = "linux")))]
fn tile_state_granted() -> bool {
    false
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

    #[test]
    fn the_knob_caps_detection() {
        assert_eq!(
            Kernels::detect_capped(Some("portable")),
            Kernels::portable()
        );
        let avx2 = Kernels::detect_capped(Some("avx2"));
        assert!(avx2.simd() <= Simd::Avx2 && avx2.bf16() == Bf16Matmul::Portable);
        let full = Kernels::detect_capped(None);
        assert!(full.simd() >= avx2.simd());
    }
}
