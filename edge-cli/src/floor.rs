//! The core's multiply-add floor, timed beside the decisions: a loop of
//! nothing but the multiply-adds a kernel path is built on, for as many
//! multiply-adds as one decision makes. Its time is what no kernel using
//! those instructions can beat on this core at this moment, so a backend's
//! time over it is how far that backend is from the core's limit.
//!
//! - f32: VFMADD231PS on 12 independent ymm accumulators (8 lanes each),
//!   enough to cover the FMA latency on every AVX2 core.
//! - int8: VPMADDUBSW then VPMADDWD (32 u8 x i8 products summed into eight
//!   i32 lanes) and VPADDD, on 8 independent accumulators: the cheapest
//!   exact int8 multiply-add AVX2 has.
//!
//! Written in inline assembly because the operands are loop-invariant
//! registers: the compiler would hoist or fold the intrinsics, and the point
//! is the exact instruction mix, with no loads.

/// A multiply-add loop that stands for one class of kernel.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Floor {
    /// AVX2 FMA, the f32 paths' instruction.
    F32Fma,
    /// AVX2 VPMADDUBSW + VPMADDWD, the int8 paths' instructions.
    Int8Madd,
}

impl Floor {
    /// Its name in reports.
    pub const fn name(self) -> &'static str {
        match self {
            Self::F32Fma => "floor-f32-fma",
            Self::Int8Madd => "floor-int8-madd",
        }
    }

    /// Whether it stands for the backends running the int8 models.
    pub const fn int8(self) -> bool {
        matches!(self, Self::Int8Madd)
    }

    /// The floor that stands for a backend running the int8 models or the
    /// f32 ones.
    pub const fn of(int8: bool) -> Self {
        if int8 {
            Self::Int8Madd
        } else {
            Self::F32Fma
        }
    }

    /// The floors this CPU can run (AVX2 and FMA on x86_64; none elsewhere).
    pub fn available() -> Vec<Self> {
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma")
        {
            return vec![Self::F32Fma, Self::Int8Madd];
        }
        Vec::new()
    }

    /// Multiply-adds one pass of its loop makes.
    const fn macs_per_pass(self) -> u64 {
        match self {
            Self::F32Fma => 12 * 8,
            Self::Int8Madd => 8 * 32,
        }
    }

    /// Runs at least `macs` multiply-adds of its loop.
    pub fn run(self, macs: u64) {
        let passes = macs.div_ceil(self.macs_per_pass()).max(1);
        #[cfg(target_arch = "x86_64")]
        // SAFETY: `available` offers a floor only where the CPU has AVX2 and
        // FMA, and the loops touch registers only.
        unsafe {
            match self {
                Self::F32Fma => fma_loop(passes),
                Self::Int8Madd => madd_loop(passes),
            }
        }
        #[cfg(not(target_arch = "x86_64"))]
        let _ = passes;
    }
}

/// `passes` x 12 VFMADD231PS.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn fma_loop(passes: u64) {
    unsafe {
        std::arch::asm!(
            "vxorps ymm12, ymm12, ymm12",
            "vxorps ymm13, ymm13, ymm13",
            "2:",
            "vfmadd231ps ymm0, ymm12, ymm13",
            "vfmadd231ps ymm1, ymm12, ymm13",
            "vfmadd231ps ymm2, ymm12, ymm13",
            "vfmadd231ps ymm3, ymm12, ymm13",
            "vfmadd231ps ymm4, ymm12, ymm13",
            "vfmadd231ps ymm5, ymm12, ymm13",
            "vfmadd231ps ymm6, ymm12, ymm13",
            "vfmadd231ps ymm7, ymm12, ymm13",
            "vfmadd231ps ymm8, ymm12, ymm13",
            "vfmadd231ps ymm9, ymm12, ymm13",
            "vfmadd231ps ymm10, ymm12, ymm13",
            "vfmadd231ps ymm11, ymm12, ymm13",
            "dec {n}",
            "jnz 2b",
            n = inout(reg) passes => _,
            out("ymm0") _, out("ymm1") _, out("ymm2") _, out("ymm3") _,
            out("ymm4") _, out("ymm5") _, out("ymm6") _, out("ymm7") _,
            out("ymm8") _, out("ymm9") _, out("ymm10") _, out("ymm11") _,
            out("ymm12") _, out("ymm13") _,
            options(nostack, nomem),
        );
    }
}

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
            "dec {n}",
            "jnz 2b",
            n = inout(reg) passes => _,
            out("ymm0") _, out("ymm1") _, out("ymm2") _, out("ymm3") _,
            out("ymm4") _, out("ymm5") _, out("ymm6") _, out("ymm7") _,
            out("ymm8") _, out("ymm9") _, out("ymm10") _, out("ymm11") _,
            out("ymm12") _, out("ymm13") _, out("ymm15") _,
            options(nostack, nomem),
        );
    }
}
