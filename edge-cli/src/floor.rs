//! The core's multiply-add floor, timed beside the decisions: a loop of
//! nothing but the multiply-adds a kernel path is built on, for as many
//! multiply-adds as one decision makes. Its time is what no kernel using
//! those instructions can beat on this core at this moment, so a backend's
//! time over the fastest floor of its precision is how far that backend is
//! from the core's limit.
//!
//! One floor per multiply-add instruction a kernel path has, wherever the
//! CPU has it:
//! - f32: VFMADD231PS on 12 independent accumulators, ymm (AVX2 FMA) and
//!   zmm (AVX-512 F): enough to cover the FMA latency on every x86 core.
//! - int8, AVX2: VPMADDUBSW then VPMADDWD (32 u8 x i8 products summed into
//!   eight i32 lanes) and VPADDD, on 8 independent accumulators: the
//!   cheapest exact int8 multiply-add AVX2 has.
//! - int8, VNNI: VPDPBUSD on 12 independent accumulators, in its 256-bit
//!   VEX form (AVX-VNNI) and its 512-bit EVEX form (AVX-512 VNNI).
//!
//! Written in inline assembly because the operands are loop-invariant
//! registers: the compiler would hoist or fold the intrinsics, and the point
//! is the exact instruction mix, with no loads. Each loop ends with
//! VZEROUPPER, as compiled AVX code does: upper register halves left dirty
//! slow down the legacy-SSE code that runs next (the portable path, timed in
//! the same rounds) several times over on Zen 5.

use dpx_edge::kernel::IsaKind;

/// A multiply-add loop that stands for one class of kernel.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Floor {
    /// AVX2 FMA, the f32 instruction of the `avx2` and `avxvnni` paths.
    F32Fma,
    /// AVX-512 FMA, the f32 instruction of the `avx512vnni` and `amx` paths.
    F32Fma512,
    /// AVX2 VPMADDUBSW + VPMADDWD, the `avx2` path's int8 instructions.
    Int8Madd,
    /// VEX VPDPBUSD on ymm, the `avxvnni` path's int8 instruction.
    Int8Vpdpbusd256,
    /// EVEX VPDPBUSD on zmm, the `avx512vnni` path's int8 instruction.
    Int8Vpdpbusd512,
}

impl Floor {
    /// Its name in reports.
    pub const fn name(self) -> &'static str {
        match self {
            Self::F32Fma => "floor-f32-fma",
            Self::F32Fma512 => "floor-f32-fma512",
            Self::Int8Madd => "floor-int8-madd",
            Self::Int8Vpdpbusd256 => "floor-int8-vpdpbusd256",
            Self::Int8Vpdpbusd512 => "floor-int8-vpdpbusd512",
        }
    }

    /// Whether it stands for the backends running the int8 models.
    pub const fn int8(self) -> bool {
        !matches!(self, Self::F32Fma | Self::F32Fma512)
    }

    /// The floor of the instruction that `kind`'s matmuls in that precision
    /// are built on; `None` where this module has no loop for it (the
    /// portable and aarch64 paths, AMX's tiles).
    pub const fn of_path(kind: IsaKind, int8: bool) -> Option<Self> {
        match (kind, int8) {
            (IsaKind::Avx2 | IsaKind::AvxVnni, false) => Some(Self::F32Fma),
            (IsaKind::Avx512Vnni | IsaKind::Amx, false) => Some(Self::F32Fma512),
            (IsaKind::Avx2, true) => Some(Self::Int8Madd),
            (IsaKind::AvxVnni, true) => Some(Self::Int8Vpdpbusd256),
            (IsaKind::Avx512Vnni, true) => Some(Self::Int8Vpdpbusd512),
            _ => None,
        }
    }

    /// The floors this CPU can run: those of the x86_64 instructions it has
    /// from AVX2 and FMA up (none elsewhere, where no x86 feature is
    /// detected).
    pub fn available() -> Vec<Self> {
        let f = dpx_cpu::Features::detect();
        [
            (Self::F32Fma, f.avx2_fma),
            (Self::F32Fma512, f.avx512),
            (Self::Int8Madd, f.avx2_fma),
            (Self::Int8Vpdpbusd256, f.avx_vnni),
            (Self::Int8Vpdpbusd512, f.avx512_vnni),
        ]
        .into_iter()
        .filter_map(|(floor, has)| has.then_some(floor))
        .collect()
    }

    /// Multiply-adds one pass of its loop makes.
    const fn macs_per_pass(self) -> u64 {
        match self {
            Self::F32Fma => 12 * 8,
            Self::F32Fma512 => 12 * 16,
            Self::Int8Madd => 8 * 32,
            Self::Int8Vpdpbusd256 => 12 * 32,
            Self::Int8Vpdpbusd512 => 12 * 64,
        }
    }

    /// Runs at least `macs` multiply-adds of its loop.
    pub fn run(self, macs: u64) {
        let passes = macs.div_ceil(self.macs_per_pass()).max(1);
        #[cfg(target_arch = "x86_64")]
        // SAFETY: `available` offers a floor only where the CPU has its
        // instructions, and the loops touch registers only.
        unsafe {
            match self {
                Self::F32Fma => fma256_loop(passes),
                Self::F32Fma512 => fma512_loop(passes),
                Self::Int8Madd => madd_loop(passes),
                Self::Int8Vpdpbusd256 => vpdpbusd256_loop(passes),
                Self::Int8Vpdpbusd512 => vpdpbusd512_loop(passes),
            }
        }
        #[cfg(not(target_arch = "x86_64"))]
        let _ = passes;
    }
}

/// An `unsafe fn NAME(passes)` that runs `passes` x 12 of `OP acc, x, y` on
/// the 12 accumulators `R0` ... `R11`, with `R12` and `R13` zeroed by `ZERO`
/// (zeros, so that no FMA meets a denormal). The C ABI's clobbers cover every
/// vector register the loop writes.
macro_rules! twelve_accumulators {
    ($(#[$doc:meta])* $name:ident, $feature:literal, $zero:literal, $op:literal, $r:literal) => {
        $(#[$doc])*
        #[cfg(target_arch = "x86_64")]
        #[target_feature(enable = $feature)]
        unsafe fn $name(passes: u64) {
            unsafe {
                std::arch::asm!(
                    concat!($zero, " ", $r, "12, ", $r, "12, ", $r, "12"),
                    concat!($zero, " ", $r, "13, ", $r, "13, ", $r, "13"),
                    "2:",
                    concat!($op, " ", $r, "0, ", $r, "12, ", $r, "13"),
                    concat!($op, " ", $r, "1, ", $r, "12, ", $r, "13"),
                    concat!($op, " ", $r, "2, ", $r, "12, ", $r, "13"),
                    concat!($op, " ", $r, "3, ", $r, "12, ", $r, "13"),
                    concat!($op, " ", $r, "4, ", $r, "12, ", $r, "13"),
                    concat!($op, " ", $r, "5, ", $r, "12, ", $r, "13"),
                    concat!($op, " ", $r, "6, ", $r, "12, ", $r, "13"),
                    concat!($op, " ", $r, "7, ", $r, "12, ", $r, "13"),
                    concat!($op, " ", $r, "8, ", $r, "12, ", $r, "13"),
                    concat!($op, " ", $r, "9, ", $r, "12, ", $r, "13"),
                    concat!($op, " ", $r, "10, ", $r, "12, ", $r, "13"),
                    concat!($op, " ", $r, "11, ", $r, "12, ", $r, "13"),
                    "dec rcx",
                    "jnz 2b",
                    "vzeroupper",
                    inout("rcx") passes => _,
                    clobber_abi("C"),
                    options(nostack, nomem),
                );
            }
        }
    };
}

twelve_accumulators!(
    /// `passes` x 12 VFMADD231PS on ymm.
    fma256_loop, "avx2,fma", "vxorps", "vfmadd231ps", "ymm"
);
twelve_accumulators!(
    /// `passes` x 12 VFMADD231PS on zmm.
    fma512_loop, "avx512f", "vpxord", "vfmadd231ps", "zmm"
);
twelve_accumulators!(
    /// `passes` x 12 VPDPBUSD on ymm, VEX-encoded (the `{vex}` prefix keeps
    /// the assembler from the EVEX form a CPU without AVX-512 lacks).
    vpdpbusd256_loop, "avx2,avxvnni", "vpxor", "{{vex}} vpdpbusd", "ymm"
);
twelve_accumulators!(
    /// `passes` x 12 VPDPBUSD on zmm.
    vpdpbusd512_loop, "avx512f,avx512vnni", "vpxord", "vpdpbusd", "zmm"
);

/// `passes` x 8 (VPMADDUBSW, VPMADDWD, VPADDD).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn madd_loop(passes: u64) {
    unsafe {
        std::arch::asm!(
            "vpxor ymm12, ymm12, ymm12",
            "vpxor ymm13, ymm13, ymm13",
            "vpcmpeqw ymm15, ymm15, ymm15",
            "vpsrlw ymm15, ymm15, 15",
            "2:",
            "vpmaddubsw ymm8, ymm12, ymm13",
            "vpmaddubsw ymm9, ymm12, ymm13",
            "vpmaddubsw ymm10, ymm12, ymm13",
            "vpmaddubsw ymm11, ymm12, ymm13",
            "vpmaddwd ymm8, ymm8, ymm15",
            "vpmaddwd ymm9, ymm9, ymm15",
            "vpmaddwd ymm10, ymm10, ymm15",
            "vpmaddwd ymm11, ymm11, ymm15",
            "vpaddd ymm0, ymm0, ymm8",
            "vpaddd ymm1, ymm1, ymm9",
            "vpaddd ymm2, ymm2, ymm10",
            "vpaddd ymm3, ymm3, ymm11",
            "vpmaddubsw ymm8, ymm12, ymm13",
            "vpmaddubsw ymm9, ymm12, ymm13",
            "vpmaddubsw ymm10, ymm12, ymm13",
            "vpmaddubsw ymm11, ymm12, ymm13",
            "vpmaddwd ymm8, ymm8, ymm15",
            "vpmaddwd ymm9, ymm9, ymm15",
            "vpmaddwd ymm10, ymm10, ymm15",
            "vpmaddwd ymm11, ymm11, ymm15",
            "vpaddd ymm4, ymm4, ymm8",
            "vpaddd ymm5, ymm5, ymm9",
            "vpaddd ymm6, ymm6, ymm10",
            "vpaddd ymm7, ymm7, ymm11",
            "dec rcx",
            "jnz 2b",
            "vzeroupper",
            inout("rcx") passes => _,
            clobber_abi("C"),
            options(nostack, nomem),
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every floor this CPU offers runs: its encoding is one the CPU takes
    /// (a wrong one dies of SIGILL here, not in a user's bench).
    #[test]
    fn every_available_floor_runs() {
        let floors = Floor::available();
        eprintln!(
            "floors on this CPU: {:?}",
            floors.iter().map(|f| f.name()).collect::<Vec<_>>()
        );
        for f in floors {
            f.run(1 << 20);
        }
    }
}
