//! The AMX override of the int8 matmul (Intel Sapphire Rapids and later):
//! TDPBUSD multiplies a 16 x 64 u8 tile by a 64 x 16 i8 tile into 16 x 16
//! i32 sums, exact like VPDPBUSD and sixteen times its work per
//! instruction. The packed layout of [`crate::kernel::quant::pack`] is
//! already the one TDPBUSD wants for the weights: a weight tile is 16
//! consecutive groups of four inputs, 16 columns wide, one row per group,
//! [`GROUP_STRIDE`] bytes apart.
//!
//! Stable Rust has no AMX intrinsics, so the tile instructions are inline
//! assembly with the tile registers named in the text; nothing else in the
//! program uses them. The GELU, LayerNorm and dequantization around the
//! matmul are the AVX-512 ones of [`super::x86`], so the results are the
//! other paths' bit for bit.

use super::int8::{forward_with, QLayer, QNet};
use super::x86::{dequantize_16, matmul_vnni};
// A packed strip's 32 columns are two 16-column accumulator tiles.
use crate::kernel::quant::{packed_index, padded_input, padded_output, GROUP_STRIDE, STRIP};
use core::arch::asm;

/// Rows of a tile, and groups of four inputs in one K step (64 bytes).
const TILE_ROWS: usize = 16;

/// Rows of one block: two tiles of 16, which share each weight tile load.
const BLOCK_ROWS: usize = 2 * TILE_ROWS;

/// Fewer rows than this go to the VPDPBUSD matmul: a tile pass costs its
/// weight loads whatever its rows, and VNNI was faster at 8 rows and slower
/// at 12 (`dpx-edge bench --n 8,12,16 --backends native-int8 --kernels
/// amx,avx512vnni` on the paper-size bundle, before this threshold).
const AMX_MIN_ROWS: usize = 12;

/// The 64-byte operand of LDTILECFG (palette 1).
#[repr(C, align(64))]
struct TileConfig {
    palette: u8,
    start_row: u8,
    reserved: [u8; 14],
    /// Bytes per row of each tile register.
    colsb: [u16; 16],
    /// Rows of each tile register.
    rows: [u8; 16],
}

impl TileConfig {
    /// Tiles for a block of `m0 + m1` rows (`m0 <= 16`, `m1 <= 16`, `m1`
    /// may be 0): tmm0, tmm1 accumulate rows 0..m0 of the two 16-column
    /// halves and tmm2, tmm3 rows 16..16 + m1; tmm4, tmm5 hold their
    /// activations, tmm6, tmm7 the two halves of one weight step.
    fn new(m0: usize, m1: usize) -> Self {
        let mut c = Self {
            palette: 1,
            start_row: 0,
            reserved: [0; 14],
            colsb: [0; 16],
            rows: [0; 16],
        };
        for (t, rows) in [(0, m0), (1, m0), (2, m1), (3, m1), (4, m0), (5, m1)] {
            c.rows[t] = rows as u8;
            c.colsb[t] = if rows > 0 { 64 } else { 0 };
        }
        for t in [6, 7] {
            c.rows[t] = TILE_ROWS as u8;
            c.colsb[t] = 64;
        }
        c
    }
}

/// # Safety
/// The CPU must have AMX-INT8 and AVX-512 F, BW and VNNI, and the OS must
/// have granted the tile state to this process ([`super::Isa`] checks both);
/// the slices must have the lengths [`super::int8::forward`] checks.
#[target_feature(enable = "avx512f,avx512bw,avx512vnni,avx2,fma")]
pub unsafe fn forward_amx(
    net: &QNet,
    input: &[f32],
    n: usize,
    out: &mut [f32],
    act: &mut [u8],
    y: &mut [f32],
) {
    // SAFETY: same requirements as this function.
    forward_with(
        |l, a, n, y| unsafe {
            if n >= AMX_MIN_ROWS {
                matmul_amx(l, a, n, y)
            } else {
                matmul_vnni(l, a, n, y)
            }
        },
        net,
        input,
        n,
        out,
        act,
        y,
    )
}

/// The int8 matmul of one layer on `n` packed u8 rows (any `n`; the forward
/// pass sends it 8 or more). Per block of up to 32 rows, one tile
/// configuration; per 32-column strip, every full K step of 64 inputs is two
/// weight tile loads and four TDPBUSD. The remaining inputs (fewer than 64:
/// the ragged first layer) are added with VPDPBUSD to the stored sums before
/// they are dequantized.
///
/// # Safety
/// As [`forward_amx`].
#[target_feature(enable = "avx512f,avx512bw,avx512vnni")]
pub(crate) unsafe fn matmul_amx(l: &QLayer, act: &[u8], n: usize, y: &mut [f32]) {
    use core::arch::x86_64::*;
    let (ip, op) = (padded_input(l.input), padded_output(l.output));
    assert!(act.len() >= n * ip && y.len() >= n * op && l.packed.len() >= ip * op);
    let groups = ip / 4;
    let steps = groups / TILE_ROWS;
    let w_stride = GROUP_STRIDE;
    // The sums of one block and strip, as TILESTORED writes them.
    let mut acc = [[0i32; STRIP]; BLOCK_ROWS];
    let mut r0 = 0;
    while r0 < n {
        let m0 = (n - r0).min(TILE_ROWS);
        let m1 = (n - r0 - m0).min(TILE_ROWS);
        let cfg = TileConfig::new(m0, m1);
        let a0 = act[r0 * ip..].as_ptr();
        let a1 = act[(r0 + m0) * ip..].as_ptr();
        // SAFETY (every block below): the configuration describes each tile
        // used, tiles of 0 rows are never touched; each load reads its rows
        // of 64 bytes at its stride inside act (rows r0..r0 + m0 + m1,
        // bytes < 64 * steps <= ip) or the packed weights (groups
        // < 16 * steps, columns c0..c0 + 32 <= op); the stores write `acc`.
        unsafe {
            asm!("ldtilecfg [{}]", in(reg) &cfg, options(nostack, readonly));
            for c0 in (0..op).step_by(STRIP) {
                let w = l.packed.as_ptr().add(packed_index(ip, 0, c0));
                asm!("tilezero tmm0", "tilezero tmm1", options(nostack, nomem));
                if m1 > 0 {
                    asm!("tilezero tmm2", "tilezero tmm3", options(nostack, nomem));
                }
                for s in 0..steps {
                    asm!(
                        "tileloadd tmm6, [{w} + {sw} * 1]",
                        "tileloadd tmm7, [{w} + {sw} * 1 + 64]",
                        "tileloadd tmm4, [{a} + {sa} * 1]",
                        "tdpbusd tmm0, tmm4, tmm6",
                        "tdpbusd tmm1, tmm4, tmm7",
                        w = in(reg) w.add(s * TILE_ROWS * w_stride),
                        a = in(reg) a0.add(s * 64),
                        sw = in(reg) w_stride,
                        sa = in(reg) ip,
                        options(nostack, readonly),
                    );
                    if m1 > 0 {
                        asm!(
                            "tileloadd tmm5, [{a} + {sa} * 1]",
                            "tdpbusd tmm2, tmm5, tmm6",
                            "tdpbusd tmm3, tmm5, tmm7",
                            a = in(reg) a1.add(s * 64),
                            sa = in(reg) ip,
                            options(nostack, readonly),
                        );
                    }
                }
                let row_bytes = STRIP * 4;
                let c = acc.as_mut_ptr() as *mut u8;
                asm!(
                    "tilestored [{c} + {s} * 1], tmm0",
                    "tilestored [{c} + {s} * 1 + 64], tmm1",
                    c = in(reg) c,
                    s = in(reg) row_bytes,
                    options(nostack),
                );
                if m1 > 0 {
                    asm!(
                        "tilestored [{c} + {s} * 1], tmm2",
                        "tilestored [{c} + {s} * 1 + 64], tmm3",
                        c = in(reg) c.add(TILE_ROWS * row_bytes),
                        s = in(reg) row_bytes,
                        options(nostack),
                    );
                }
                for (r, sums) in acc.iter().enumerate().take(m0 + m1) {
                    let mut v0 = _mm512_loadu_si512(sums.as_ptr() as *const __m512i);
                    let mut v1 = _mm512_loadu_si512(sums.as_ptr().add(16) as *const __m512i);
                    let x = act.as_ptr().add((r0 + r) * ip);
                    for g in TILE_ROWS * steps..groups {
                        let a = _mm512_set1_epi32((x.add(4 * g) as *const i32).read_unaligned());
                        let wg = w.add(g * w_stride);
                        v0 = _mm512_dpbusd_epi32(v0, a, _mm512_loadu_si512(wg as *const __m512i));
                        v1 = _mm512_dpbusd_epi32(
                            v1,
                            a,
                            _mm512_loadu_si512(wg.add(64) as *const __m512i),
                        );
                    }
                    let dst = y.as_mut_ptr().add((r0 + r) * op + c0);
                    dequantize_16(l, v0, c0, dst);
                    dequantize_16(l, v1, c0 + 16, dst.add(16));
                }
            }
        }
        r0 += m0 + m1;
    }
    // SAFETY: returns the tiles to their initial state; no tile is live.
    unsafe { asm!("tilerelease", options(nostack, nomem)) };
}
