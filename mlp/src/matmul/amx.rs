//! The bf16 matmul on AMX tiles (Intel Sapphire Rapids and later).
//! TDPBF16PS adds a 16 x 32 bf16 tile times a 32 x 16 one (stored as 16 rows
//! of pairs, the layout of [`crate::bf16::pack_pairs`]) into 16 x 16 f32
//! sums: 16k flops per instruction, about ten times an AVX-512 FMA's work
//! per cycle on one core.
//!
//! Stable Rust has no AMX intrinsics, so the tile instructions are inline
//! assembly with the tile registers named in the text; nothing else in the
//! program uses them.

use super::Packed;
use core::arch::asm;

/// Rows of a tile.
const TILE_ROWS: usize = 16;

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
            c.rows[t] = TILE_ROWS as u8;
            c.colsb[t] = 64;
        }
        c
    }
}

/// `c = a b` (see [`super::bf16`]). Per block of up to 32 rows one tile
/// configuration; per strip of 32 columns, every K step is two A and two B
/// tile loads and four TDPBF16PS into four accumulator tiles, which are
/// stored once to a local block and copied into `c`.
///
/// # Safety
/// The CPU must have AMX-BF16 and the OS must have granted the tile state
/// (`Kernels::detect` checks both); the bounds are those
/// [`super::bf16`] asserts.
pub unsafe fn matmul(m: usize, n: usize, p: Packed<'_>, c: &mut [f32], ldc: usize) {
    let steps = p.kp / 32;
    let (a_stride, b_stride) = (p.lda * 2, p.np * 4);
    let mut acc = [[0f32; 32]; 32];
    let mut r0 = 0;
    while r0 < m {
        let m0 = (m - r0).min(TILE_ROWS);
        let m1 = (m - r0 - m0).min(TILE_ROWS);
        let cfg = TileConfig::new(m0, m1);
        let a0 = p.a[r0 * p.lda..].as_ptr();
        let a1 = if m1 > 0 {
            p.a[(r0 + m0) * p.lda..].as_ptr()
        } else {
            a0
        };
        // SAFETY (every block below): the configuration describes each tile
        // used, tiles of 0 rows are never touched; A loads read rows
        // r0..r0 + m0 + m1 < m, bytes < 2 kp of each; B loads read pairs
        // < kp / 2, columns c0..c0 + 32 <= np (c0 + 16 when only one half
        // is left); the stores write `acc`.
        unsafe {
            asm!("ldtilecfg [{}]", in(reg) &cfg, options(nostack, readonly));
            let mut c0 = 0;
            while c0 < n {
                let two = c0 + TILE_ROWS < n;
                let b = p.b.as_ptr().add(c0 * 2);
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
                for s in 0..steps {
                    let bs = b.add(s * TILE_ROWS * p.np * 2);
                    asm!(
                        "tileloadd tmm6, [{b} + {sb} * 1]",
                        "tileloadd tmm4, [{a} + {sa} * 1]",
                        "tdpbf16ps tmm0, tmm4, tmm6",
                        b = in(reg) bs,
                        sb = in(reg) b_stride,
                        a = in(reg) a0.add(s * 32),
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
                            a = in(reg) a1.add(s * 32),
                            sa = in(reg) a_stride,
                            options(nostack, readonly),
                        );
                        if two {
                            asm!("tdpbf16ps tmm3, tmm5, tmm7", options(nostack, nomem));
                        }
                    }
                }
                let out = acc.as_mut_ptr() as *mut u8;
                let row_bytes = 32 * 4;
                asm!(
                    "tilestored [{c} + {s} * 1], tmm0",
                    c = in(reg) out,
                    s = in(reg) row_bytes,
                    options(nostack),
                );
                if two {
                    asm!(
                        "tilestored [{c} + {s} * 1 + 64], tmm1",
                        c = in(reg) out,
                        s = in(reg) row_bytes,
                        options(nostack),
                    );
                }
                if m1 > 0 {
                    asm!(
                        "tilestored [{c} + {s} * 1], tmm2",
                        c = in(reg) out.add(TILE_ROWS * row_bytes),
                        s = in(reg) row_bytes,
                        options(nostack),
                    );
                    if two {
                        asm!(
                            "tilestored [{c} + {s} * 1 + 64], tmm3",
                            c = in(reg) out.add(TILE_ROWS * row_bytes),
                            s = in(reg) row_bytes,
                            options(nostack),
                        );
                    }
                }
                let cols = (n - c0).min(32);
                for (r, sums) in acc.iter().enumerate().take(m0 + m1) {
                    let row = (r0 + r) * ldc + c0;
                    c[row..row + cols].copy_from_slice(&sums[..cols]);
                }
                c0 += 32;
            }
        }
        r0 += m0 + m1;
    }
    // SAFETY: returns the tiles to their initial state; no tile is live.
    unsafe { asm!("tilerelease", options(nostack, nomem)) };
}
