//! What the CPU can do, detected once per process: the one place that both
//! the training kernels (`dpx-mlp`) and the edge's kernels (`dpx-edge`) ask,
//! so that neither reaches into the other for it. Each crate maps these
//! [`Features`] to the paths it has and keeps its own knob that caps them.
//!
//! `#![no_std]`: without the `std` feature nothing is detected
//! ([`Features::NONE`]) and a bare-metal build names its chip's features
//! itself.
#![no_std]
#![deny(missing_docs)]

#[cfg(feature = "std")]
extern crate std;

/// Instruction-set extensions dpx's kernels have paths for.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Features {
    /// AVX2 and FMA (x86_64).
    pub avx2_fma: bool,
    /// AVX-VNNI with AVX2 and FMA: VPDPBUSD in its 256-bit VEX form, which
    /// Intel's Core chips from Alder Lake on have without AVX-512 (x86_64).
    pub avx_vnni: bool,
    /// AVX-512 F, BW and VL (x86_64).
    pub avx512: bool,
    /// AVX-512 VNNI, VPDPBUSD (x86_64).
    pub avx512_vnni: bool,
    /// AVX-512 BF16, VDPBF16PS (x86_64).
    pub avx512_bf16: bool,
    /// AMX-TILE with AMX-INT8 (x86_64); usable only once the OS grants the
    /// tile state ([`request_amx_tile_state`]).
    pub amx_int8: bool,
    /// AMX-TILE with AMX-BF16 (x86_64); likewise.
    pub amx_bf16: bool,
    /// Advanced SIMD with FMA (aarch64; every aarch64 Linux CPU has it).
    pub neon: bool,
    /// SDOT, the int8 dot product of ARMv8.2 (aarch64, `dotprod`).
    pub dotprod: bool,
    /// SMMLA, the int8 matrix multiply-accumulate of ARMv8.6 (aarch64, `i8mm`).
    pub i8mm: bool,
}

impl Features {
    /// Nothing beyond the target's baseline.
    pub const NONE: Self = Self {
        avx2_fma: false,
        avx_vnni: false,
        avx512: false,
        avx512_vnni: false,
        avx512_bf16: false,
        amx_int8: false,
        amx_bf16: false,
        neon: false,
        dotprod: false,
        i8mm: false,
    };

    /// What this CPU has, detected on the first call and remembered.
    #[cfg(feature = "std")]
    pub fn detect() -> Self {
        static DETECTED: std::sync::OnceLock<Features> = std::sync::OnceLock::new();
        *DETECTED.get_or_init(detect_now)
    }
}

#[cfg(all(feature = "std", target_arch = "x86_64"))]
fn detect_now() -> Features {
    use std::is_x86_feature_detected as has;
    // CPUID leaf 7, EDX: AMX-BF16 (22), AMX-TILE (24), AMX-INT8 (25);
    // `is_x86_feature_detected!` takes no AMX names on stable Rust.
    let edx = core::arch::x86_64::__cpuid_count(7, 0).edx;
    let bit = |b: u32| edx & (1 << b) != 0;
    let avx512 = has!("avx512f") && has!("avx512bw") && has!("avx512vl");
    let avx2_fma = has!("avx2") && has!("fma");
    Features {
        avx2_fma,
        avx_vnni: avx2_fma && has!("avxvnni"),
        avx512,
        avx512_vnni: avx512 && has!("avx512vnni"),
        avx512_bf16: avx512 && has!("avx512bf16"),
        amx_int8: bit(24) && bit(25),
        amx_bf16: bit(24) && bit(22),
        ..Features::NONE
    }
}

#[cfg(all(feature = "std", target_arch = "aarch64"))]
fn detect_now() -> Features {
    use std::arch::is_aarch64_feature_detected as has;
    let neon = has!("neon");
    Features {
        neon,
        dotprod: neon && has!("dotprod"),
        i8mm: neon && has!("i8mm"),
        ..Features::NONE
    }
}

#[cfg(all(
    feature = "std",
    not(any(target_arch = "x86_64", target_arch = "aarch64"))
))]
fn detect_now() -> Features {
    Features::NONE
}

/// Asks Linux, once per process, for the AMX tile data state, which a
/// process must hold before its first tile instruction; false where the
/// kernel refuses, the CPU has no AMX, or the OS is not Linux.
#[cfg(feature = "std")]
pub fn request_amx_tile_state() -> bool {
    static GRANTED: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
    *GRANTED.get_or_init(|| {
        let f = Features::detect();
        (f.amx_int8 || f.amx_bf16) && arch_prctl_tile_data()
    })
}

#[cfg(all(feature = "std", target_arch = "x86_64", target_os = "linux"))]
fn arch_prctl_tile_data() -> bool {
    // From arch/x86/include/uapi/asm/prctl.h and the xstate numbering; the
    // libc crate does not carry them.
    const ARCH_REQ_XCOMP_PERM: libc::c_long = 0x1023;
    const XFEATURE_XTILEDATA: libc::c_long = 18;
    // SAFETY: arch_prctl with these arguments only changes this process's
    // permitted xstate features.
    unsafe {
        libc::syscall(
            libc::SYS_arch_prctl,
            ARCH_REQ_XCOMP_PERM,
            XFEATURE_XTILEDATA,
        ) == 0
    }
}

#[cfg(all(feature = "std", not(all(target_arch = "x86_64", target_os = "linux"))))]
fn arch_prctl_tile_data() -> bool {
    false
}

#[cfg(all(test, feature = "std"))]
mod tests {
    use super::*;

    #[test]
    fn the_extensions_imply_their_bases() {
        let f = Features::detect();
        // AVX-512 and AVX-VNNI imply AVX2 and FMA here; AVX-512 VNNI and BF16
        // imply AVX-512.
        assert!(!(f.avx512 || f.avx_vnni) || f.avx2_fma, "{f:?}");
        assert!(!(f.avx512_vnni || f.avx512_bf16) || f.avx512, "{f:?}");
        assert!(!(f.dotprod || f.i8mm) || f.neon, "{f:?}");
        // Each architecture detects only its own extensions.
        let x86 = f.avx2_fma || f.avx_vnni || f.avx512 || f.amx_int8 || f.amx_bf16;
        assert!(!(x86 && f.neon), "{f:?}");
        #[cfg(target_arch = "aarch64")]
        assert!(f.neon, "every aarch64 Linux CPU has Advanced SIMD");
        assert_eq!(Features::detect(), f, "detection is remembered");
        if !(f.amx_int8 || f.amx_bf16) {
            assert!(!request_amx_tile_state());
        }
    }
}
