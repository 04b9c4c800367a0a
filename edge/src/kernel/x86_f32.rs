//! The x86_64 overrides of the native f32 kernel: the matmul in 6 x 16
//! register tiles of AVX2 FMA ([`forward_avx2`]) or 12 x 32 tiles of AVX-512
//! FMA ([`forward_avx512`]), and the layer loop (GELU, LayerNorm) compiled
//! for the same features, which is where those get their vector width.
//!
//! Unlike the int8 paths, this one does not equal the portable path to the
//! bit: an FMA rounds once where the portable kernel rounds the product and
//! then the sum. Both sum the inputs in the same order and are held to
//! [`super::f32::linear_reference`] with the same tolerance; GELU and
//! LayerNorm are the same IEEE operations on both (no FMA contraction: Rust
//! never fuses a separate multiply and add).

use super::f32::{forward_with, panel, PANEL};
use core::arch::x86_64::*;
use dpx_shared::manifest::{LayerShape, NetSpec};

/// Rows of one AVX2 tile: 6 rows x 2 vectors = 12 ymm accumulators, leaving
/// the other 4 of the 16 registers for the two weight vectors and the
/// broadcast.
const ROWS: usize = 6;
/// Columns of one AVX2 tile, two 8-lane vectors: one weight panel.
const COLS: usize = PANEL;
/// Rows of one AVX-512 tile: 12 rows x 2 vectors = 24 zmm accumulators of 32.
const ROWS_512: usize = 12;
/// Columns of one AVX-512 tile, two 16-lane vectors: two weight panels.
const COLS_512: usize = 2 * PANEL;

/// [`super::f32::mlp_forward`] on the AVX2 + FMA matmul.
///
/// # Safety
/// The CPU must have AVX2 and FMA.
#[target_feature(enable = "avx2,fma")]
pub unsafe fn forward_avx2(
    spec: &NetSpec,
    params: &[f32],
    input: &[f32],
    n: usize,
    out: &mut [f32],
    a: &mut [f32],
    b: &mut [f32],
) {
    // SAFETY: same features as this function.
    forward_with(
        |l, p, x, n, y| unsafe { linear_avx2(l, p, x, n, y) },
        spec,
        params,
        input,
        n,
        out,
        a,
        b,
    )
}

/// `y[r] = x[r] @ W + b` for `n` rows, like [`super::f32::linear`]: for each
/// weight panel (32 KB at input width 512, read front to back), every 6-row
/// tile. A ragged last panel uses masked loads and stores, so no column is
/// ever computed twice or outside the layer.
///
/// # Safety
/// The CPU must have AVX2 and FMA.
#[target_feature(enable = "avx2,fma")]
pub(crate) unsafe fn linear_avx2(
    layer: &LayerShape,
    params: &[f32],
    x: &[f32],
    n: usize,
    y: &mut [f32],
) {
    let (iw, ow) = (layer.input, layer.output);
    // Bounds checked once here; the tiles index inside these slices.
    let (w, b) = (&params[layer.weights()], &params[layer.bias()]);
    let x = &x[..n * iw];
    let y = &mut y[..n * ow];
    let t = Tiles {
        w: w.as_ptr(),
        b: b.as_ptr(),
        x: x.as_ptr(),
        y: y.as_mut_ptr(),
        iw,
        ow,
    };
    for c0 in (0..ow).step_by(COLS) {
        let (start, cols) = panel(iw, ow, c0);
        let p = Panel { start, cols };
        for (r0, rows) in row_tiles(n, ROWS) {
            // SAFETY: rows r0..r0 + rows are inside x and y; the panel's
            // iw x cols weights inside w, columns c0..c0 + cols inside b and
            // y, and the masks keep every access there.
            unsafe {
                if cols == COLS {
                    t.rows::<false>(rows, r0, c0, p, [FULL; 2]);
                } else {
                    t.rows::<true>(rows, r0, c0, p, column_masks(cols));
                }
            }
        }
    }
}

/// `(first row, rows)` of each tile of at most `max` rows, the rows split
/// evenly over the fewest tiles (32 rows, 6 at most: 6 6 5 5 5 5, not 6 x 5
/// and 2): a thin tile has too few accumulators to hide the FMA latency.
fn row_tiles(n: usize, max: usize) -> impl Iterator<Item = (usize, usize)> {
    let tiles = n.div_ceil(max);
    let (base, extra) = (n / tiles.max(1), n % tiles.max(1));
    (0..tiles).map(move |k| (k * base + k.min(extra), base + usize::from(k < extra)))
}

/// All eight lanes.
const FULL: __m256i = unsafe { core::mem::transmute([-1i32; 8]) };

/// The lane masks of a strip of `cols < 16` columns, one per vector.
#[inline(always)]
fn column_masks(cols: usize) -> [__m256i; 2] {
    let lane = |k: usize| if k < cols { -1i32 } else { 0 };
    let m: [[i32; 8]; 2] = core::array::from_fn(|v| core::array::from_fn(|k| lane(8 * v + k)));
    // SAFETY: [i32; 8] and __m256i have the same size, any bits are valid.
    m.map(|m| unsafe { core::mem::transmute::<[i32; 8], __m256i>(m) })
}

/// One weight panel of a layer: where it starts in the layer's weight and
/// its width (the stride of its rows).
#[derive(Clone, Copy)]
struct Panel {
    start: usize,
    cols: usize,
}

/// The raw operands of one [`linear_avx2`] call.
struct Tiles {
    w: *const f32,
    b: *const f32,
    x: *const f32,
    y: *mut f32,
    iw: usize,
    ow: usize,
}

impl Tiles {
    /// One tile of `rows <= 6` rows, with the row count a constant.
    #[inline(always)]
    unsafe fn rows<const MASKED: bool>(
        &self,
        rows: usize,
        r0: usize,
        c0: usize,
        p: Panel,
        m: [__m256i; 2],
    ) {
        unsafe {
            match rows {
                6 => self.tile::<6, MASKED>(r0, c0, p, m),
                5 => self.tile::<5, MASKED>(r0, c0, p, m),
                4 => self.tile::<4, MASKED>(r0, c0, p, m),
                3 => self.tile::<3, MASKED>(r0, c0, p, m),
                2 => self.tile::<2, MASKED>(r0, c0, p, m),
                _ => self.tile::<1, MASKED>(r0, c0, p, m),
            }
        }
    }

    /// The `R x 16` output tile at row `r0`, column `c0` (panel `p`): its
    /// accumulators stay in registers while the loop walks the input
    /// dimension.
    #[inline(always)]
    unsafe fn tile<const R: usize, const MASKED: bool>(
        &self,
        r0: usize,
        c0: usize,
        p: Panel,
        m: [__m256i; 2],
    ) {
        unsafe {
            let mut acc = [[_mm256_setzero_ps(); 2]; R];
            let panel = self.w.add(p.start);
            for i in 0..self.iw {
                let wp = panel.add(i * p.cols);
                let w0 = load::<MASKED>(wp, m[0]);
                // wrapping_add: in a ragged strip of at most 8 columns this
                // points past the weights, and the all-zero mask reads nothing.
                let w1 = load::<MASKED>(wp.wrapping_add(8), m[1]);
                for (r, acc) in acc.iter_mut().enumerate() {
                    let a = _mm256_broadcast_ss(&*self.x.add((r0 + r) * self.iw + i));
                    acc[0] = _mm256_fmadd_ps(a, w0, acc[0]);
                    acc[1] = _mm256_fmadd_ps(a, w1, acc[1]);
                }
            }
            for (v, &mask) in m.iter().enumerate() {
                let c = c0 + 8 * v;
                let bias = load::<MASKED>(self.b.wrapping_add(c), mask);
                for (r, acc) in acc.iter().enumerate() {
                    let dst = self.y.wrapping_add((r0 + r) * self.ow + c);
                    let v = _mm256_add_ps(acc[v], bias);
                    if MASKED {
                        _mm256_maskstore_ps(dst, mask, v);
                    } else {
                        _mm256_storeu_ps(dst, v);
                    }
                }
            }
        }
    }
}

/// Eight floats at `p`, or the lanes of `mask` (zero elsewhere).
#[inline(always)]
unsafe fn load<const MASKED: bool>(p: *const f32, mask: __m256i) -> __m256 {
    unsafe {
        if MASKED {
            _mm256_maskload_ps(p, mask)
        } else {
            _mm256_loadu_ps(p)
        }
    }
}

/// [`super::f32::mlp_forward`] on the AVX-512 matmul.
///
/// # Safety
/// The CPU must have AVX-512 F, AVX2 and FMA.
#[target_feature(enable = "avx512f,avx2,fma")]
pub unsafe fn forward_avx512(
    spec: &NetSpec,
    params: &[f32],
    input: &[f32],
    n: usize,
    out: &mut [f32],
    a: &mut [f32],
    b: &mut [f32],
) {
    // SAFETY: same features as this function.
    forward_with(
        |l, p, x, n, y| unsafe { linear_avx512(l, p, x, n, y) },
        spec,
        params,
        input,
        n,
        out,
        a,
        b,
    )
}

/// [`linear_avx2`] in 12 x 32 tiles of 16-lane FMA; every strip is masked
/// (a full mask costs nothing on AVX-512).
///
/// # Safety
/// The CPU must have AVX-512 F.
#[target_feature(enable = "avx512f")]
pub(crate) unsafe fn linear_avx512(
    layer: &LayerShape,
    params: &[f32],
    x: &[f32],
    n: usize,
    y: &mut [f32],
) {
    let (iw, ow) = (layer.input, layer.output);
    let (w, b) = (&params[layer.weights()], &params[layer.bias()]);
    let x = &x[..n * iw];
    let y = &mut y[..n * ow];
    let t = Tiles {
        w: w.as_ptr(),
        b: b.as_ptr(),
        x: x.as_ptr(),
        y: y.as_mut_ptr(),
        iw,
        ow,
    };
    for c0 in (0..ow).step_by(COLS_512) {
        // Its two panels; the second is empty (zero columns, never read)
        // where the layer ends within the first.
        let first = panel(iw, ow, c0);
        let second = (c0 + PANEL < ow).then(|| panel(iw, ow, c0 + PANEL));
        let p = [first, second.unwrap_or((first.0, 0))].map(|(start, cols)| Panel { start, cols });
        let lanes = |cols: usize| ((1u32 << cols) - 1) as __mmask16;
        let m = [lanes(p[0].cols), lanes(p[1].cols)];
        for (r0, rows) in row_tiles(n, ROWS_512) {
            // SAFETY: rows r0..r0 + rows are inside x and y; the masks keep
            // every access inside the two panels of w and their columns of
            // b and y.
            unsafe {
                match rows {
                    12 => t.tile_512::<12>(r0, c0, p, m),
                    11 => t.tile_512::<11>(r0, c0, p, m),
                    10 => t.tile_512::<10>(r0, c0, p, m),
                    9 => t.tile_512::<9>(r0, c0, p, m),
                    8 => t.tile_512::<8>(r0, c0, p, m),
                    7 => t.tile_512::<7>(r0, c0, p, m),
                    6 => t.tile_512::<6>(r0, c0, p, m),
                    5 => t.tile_512::<5>(r0, c0, p, m),
                    4 => t.tile_512::<4>(r0, c0, p, m),
                    3 => t.tile_512::<3>(r0, c0, p, m),
                    2 => t.tile_512::<2>(r0, c0, p, m),
                    _ => t.tile_512::<1>(r0, c0, p, m),
                }
            }
        }
    }
}

impl Tiles {
    /// The `R x 32` output tile at row `r0`, column `c0`, panels `p`, lanes `m`.
    #[inline(always)]
    unsafe fn tile_512<const R: usize>(
        &self,
        r0: usize,
        c0: usize,
        p: [Panel; 2],
        m: [__mmask16; 2],
    ) {
        unsafe {
            let mut acc = [[_mm512_setzero_ps(); 2]; R];
            let panels = p.map(|p| self.w.wrapping_add(p.start));
            for i in 0..self.iw {
                let w0 = _mm512_maskz_loadu_ps(m[0], panels[0].add(i * p[0].cols));
                // wrapping_add: an empty second panel points anywhere, and
                // its all-zero mask reads nothing.
                let w1 = _mm512_maskz_loadu_ps(m[1], panels[1].wrapping_add(i * p[1].cols));
                for (r, acc) in acc.iter_mut().enumerate() {
                    let a = _mm512_set1_ps(*self.x.add((r0 + r) * self.iw + i));
                    acc[0] = _mm512_fmadd_ps(a, w0, acc[0]);
                    acc[1] = _mm512_fmadd_ps(a, w1, acc[1]);
                }
            }
            for (v, &mask) in m.iter().enumerate() {
                let c = c0 + 16 * v;
                let bias = _mm512_maskz_loadu_ps(mask, self.b.wrapping_add(c));
                for (r, acc) in acc.iter().enumerate() {
                    let dst = self.y.wrapping_add((r0 + r) * self.ow + c);
                    _mm512_mask_storeu_ps(dst, mask, _mm512_add_ps(acc[v], bias));
                }
            }
        }
    }
}
