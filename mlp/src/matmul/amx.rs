//! The bf16 matmul on AMX tiles (Intel Sapphire Rapids and later).
//! TDPBF16PS adds a 16 x 32 bf16 tile of `A` times a 32 x 16 one of `B`
//! (16 rows of pairs, the layout of [`crate::bf16`]) into 16 x 16 f32 sums:
//! 16k flops per instruction, about ten times an AVX-512 FMA's work per
//! cycle on one core.
//!
//! Stable Rust has no AMX intrinsics, so the tile instructions are inline
//! assembly with the tile registers named in the text; nothing else in the
//! program uses them.

use super::Packed;
use core::arch::asm;

/// Rows of a tile, and columns of an f32 one.
const TILE: usize = 16;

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
    /// A block of `m0 + m1` rows (`m0 <= 16`, `m1 <= 16`, `m1` may be 0):
    /// tmm0, tmm1 sum rows 0..m0 of a strip's two 16-column halves, tmm2,
    /// tmm3 rows 16..16 + m1; tmm4, tmm5 hold their rows of A, tmm6, tmm7
    /// the two halves of B for one K step of 32.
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
            c.rows[t] = TILE as u8;
            c.colsb[t] = 64;
        }
        c
    }
}

/// Stores tile register `$t` at `$ptr`, rows `$stride` bytes apart.
macro_rules! store_tile {
    ($t:literal, $ptr:expr, $stride:expr) => {
        asm!(
            concat!("tilestored [{c} + {s} * 1], tmm", $t),
            c = in(reg) $ptr,
            s = in(reg) $stride,
            options(nostack),
        )
    };
}

/// `c = a b` (see [`super::bf16`]). Blocks of 32 rows, strips of 32
/// columns: every K step of a block and strip is two A and two B tile loads
/// and four TDPBF16PS into four accumulator tiles. Strips are the outer loop,
/// so that a strip of B (32 KB at K = 512) stays in L1 while the row blocks
/// of A stream past it. Whole blocks share one tile configuration, the last
/// partial block has its own.
///
/// # Safety
/// The CPU must have AMX-BF16 and the OS must have granted the tile state
/// (`Kernels::detect` checks both); the bounds are those
/// [`super::bf16`] asserts.
pub unsafe fn matmul(m: usize, n: usize, p: Packed<'_>, c: &mut [f32], ldc: usize) {
    let whole = m / (2 * TILE) * 2 * TILE;
    // SAFETY: as this function's.
    unsafe {
        if whole > 0 {
            let cfg = TileConfig::new(TILE, TILE);
            asm!("ldtilecfg [{}]", in(reg) &cfg, options(nostack, readonly));
            for r0 in (0..whole).step_by(2 * TILE) {
                for c0 in (0..n).step_by(2 * TILE) {
                    block(r0, TILE, TILE, c0, n, p, c, ldc);
                }
            }
        }
        if whole < m {
            let m0 = (m - whole).min(TILE);
            let m1 = m - whole - m0;
            let cfg = TileConfig::new(m0, m1);
            asm!("ldtilecfg [{}]", in(reg) &cfg, options(nostack, readonly));
            for c0 in (0..n).step_by(2 * TILE) {
                block(whole, m0, m1, c0, n, p, c, ldc);
            }
        }
        // Returns the tiles to their initial state; no tile is live.
        asm!("tilerelease", options(nostack, nomem));
    }
}

/// Rows `r0..r0 + m0 + m1`, columns `c0..c0 + 32` (fewer at the right
/// edge), under the configuration `TileConfig::new(m0, m1)`.
///
/// # Safety
/// As [`matmul`], with that configuration loaded.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
unsafe fn block(
    r0: usize,
    m0: usize,
    m1: usize,
    c0: usize,
    n: usize,
    p: Packed<'_>,
    c: &mut [f32],
    ldc: usize,
) {
    let two = c0 + TILE < n;
    let (a_stride, b_stride) = (p.lda * 4, p.np * 4);
    let a0 = p.a.as_ptr().add(r0 * p.lda);
    let a1 = a0.add(m0 * p.lda);
    let b = p.b.as_ptr().add(c0);
    // SAFETY (every block below): the configuration describes each tile
    // used, tiles of 0 rows are never touched; A loads read rows
    // r0..r0 + m0 + m1 < m, pairs < kp / 2 of each; B loads read pairs
    // < kp / 2, columns c0..c0 + 32 <= np (c0 + 16 when only one half is
    // left).
    unsafe {
        asm!("tilezero tmm0", options(nostack, nomem));
        if two {
            asm!("tilezero tmm1", options(nostack, nomem));
        }
        if m1 > 0 {
            asm!("tilezero tmm2", options(nostack, nomem));
            if two {
                asm!("tilezero tmm3", options(nostack, nomem));
            }
        }
        for s in 0..p.kp / 32 {
            let bs = b.add(s * TILE * p.np);
            asm!(
                "tileloadd tmm6, [{b} + {sb} * 1]",
                "tileloadd tmm4, [{a} + {sa} * 1]",
                "tdpbf16ps tmm0, tmm4, tmm6",
                b = in(reg) bs,
                sb = in(reg) b_stride,
                a = in(reg) a0.add(s * TILE),
                sa = in(reg) a_stride,
                options(nostack, readonly),
            );
            if two {
                asm!(
                    "tileloadd tmm7, [{b} + {sb} * 1 + 64]",
                    "tdpbf16ps tmm1, tmm4, tmm7",
                    b = in(reg) bs,
                    sb = in(reg) b_stride,
                    options(nostack, readonly),
                );
            }
            if m1 > 0 {
                asm!(
                    "tileloadd tmm5, [{a} + {sa} * 1]",
                    "tdpbf16ps tmm2, tmm5, tmm6",
                    a = in(reg) a1.add(s * TILE),
                    sa = in(reg) a_stride,
                    options(nostack, readonly),
                );
                if two {
                    asm!("tdpbf16ps tmm3, tmm5, tmm7", options(nostack, nomem));
                }
            }
        }
        // Each sum tile goes straight into c when it lies wholly inside,
        // through a local tile otherwise.
        let mut edge = [[0f32; TILE]; TILE];
        for (t, half, row0, rows) in [
            (0, 0, 0, m0),
            (1, 1, 0, m0),
            (2, 0, TILE, m1),
            (3, 1, TILE, m1),
        ] {
            let col = c0 + half * TILE;
            if rows == 0 || col >= n {
                continue;
            }
            let width = (n - col).min(TILE);
            let (dst, stride) = if width == TILE {
                (c.as_mut_ptr().add((r0 + row0) * ldc + col), ldc * 4)
            } else {
                (edge.as_mut_ptr() as *mut f32, TILE * 4)
            };
            match t {
                0 => store_tile!("0", dst, stride),
                1 => store_tile!("1", dst, stride),
                2 => store_tile!("2", dst, stride),
                _ => store_tile!("3", dst, stride),
            }
            if width < TILE {
                for (r, sums) in edge.iter().enumerate().take(rows) {
                    let at = (r0 + row0 + r) * ldc + col;
                    c[at..at + width].copy_from_slice(&sums[..width]);
                }
            }
        }
    }
}
