//! x86_64 overrides of the int8 kernel. [`forward_avx512vnni`] multiplies
//! with VPDPBUSD (u8 x i8, four products per i32 lane, exact) on 512 bits,
//! [`forward_avxvnni`] with its 256-bit VEX form; [`forward_avx2`] with
//! VPMADDUBSW, on the u8 activations where a layer's weights are within 64
//! and on their distance from the zero point elsewhere (exact either way,
//! see [`matmul_avx2`]). Every entry point (and [`super::amx`]'s) compiles
//! the shared layer loop, GELU and LayerNorm for its target features, which
//! is where the vectorized GELU gets its width.
//!
//! The results equal the portable path's bit for bit: the integer sums are
//! exact, the dequantization is the same multiply-then-add, and the f32
//! parts keep their operation order whatever the vector width.

use super::int8::{forward_with, QLayer, QNet};
use crate::kernel::quant::{packed_index, padded_input, padded_output};
use core::arch::x86_64::*;

/// Rows of one register tile: 8 rows x 32 columns = 16 zmm accumulators,
/// leaving registers for the two weight vectors and the broadcast.
const ROWS: usize = 8;

/// # Safety
/// The CPU must have AVX-512 F, BW and VNNI; the slices must have the
/// lengths [`super::int8::forward`] checks.
#[target_feature(enable = "avx512f,avx512bw,avx512vnni,avx2,fma")]
pub unsafe fn forward_avx512vnni(
    net: &QNet,
    input: &[f32],
    n: usize,
    out: &mut [f32],
    act: &mut [u8],
    y: &mut [f32],
) {
    // SAFETY: same features as this function; lengths checked by the caller.
    forward_with(
        |l, a, n, y| unsafe { matmul_vnni(l, a, n, y) },
        net,
        input,
        n,
        out,
        act,
        y,
    )
}

/// # Safety
/// The CPU must have AVX2 and FMA.
#[target_feature(enable = "avx2,fma")]
pub unsafe fn forward_avx2(
    net: &QNet,
    input: &[f32],
    n: usize,
    out: &mut [f32],
    act: &mut [u8],
    y: &mut [f32],
) {
    // SAFETY: same features as this function; lengths checked by the caller.
    forward_with(
        |l, a, n, y| unsafe { matmul_avx2(l, a, n, y) },
        net,
        input,
        n,
        out,
        act,
        y,
    )
}

/// # Safety
/// The CPU must have AVX2, FMA and AVX-VNNI.
#[target_feature(enable = "avx2,fma,avxvnni")]
pub unsafe fn forward_avxvnni(
    net: &QNet,
    input: &[f32],
    n: usize,
    out: &mut [f32],
    act: &mut [u8],
    y: &mut [f32],
) {
    // SAFETY: same features as this function; lengths checked by the caller.
    forward_with(
        |l, a, n, y| unsafe { matmul_avxvnni(l, a, n, y) },
        net,
        input,
        n,
        out,
        act,
        y,
    )
}

/// Rows of one 256-bit tile: 2 rows x 32 columns = 8 ymm accumulators,
/// leaving registers for the broadcasts and the weights (3 rows ran no
/// faster on AVX2; the AVX-VNNI path takes the same tile).
const TILE_256_ROWS: usize = 2;

/// The int8 matmul of one layer on `n` packed u8 rows, with AVX2 only.
///
/// VPMADDUBSW multiplies u8 by i8 and sums pairs into i16, saturating.
/// On a narrow layer ([`QLayer::narrow`]: every weight within 64) no pair
/// sum can leave i16, so it multiplies the u8 activations directly and the
/// zero point comes out with the correction, as on the VNNI path. On a
/// full-range layer (2 x 255 x 127 > 32767) it multiplies the activation's
/// signed distance from the zero point instead: `a = x - 128` in
/// -128..=127, as `|a|` (u8) times `w` carrying `a`'s sign (VPSIGNB), which
/// is `a * w` exactly and whose pair sums stay within 2 x 128 x 127: one
/// instruction more per 32 products. `a` and `|a|` are staged per tile
/// ([`stage_signed`]), 32 bytes per instruction, so that the inner loop only
/// broadcasts them. VPMADDWD then sums the pairs into i32.
/// Either way the sums are the other paths' `acc - correction`, so the same
/// integers dequantize to the same bits.
#[target_feature(enable = "avx2")]
pub(crate) unsafe fn matmul_avx2(l: &QLayer, act: &[u8], n: usize, y: &mut [f32]) {
    // SAFETY: AVX2, as this function; the tiles index only what
    // `for_each_tile_256` asserts is there.
    unsafe {
        if l.narrow {
            for_each_tile_256::<Narrow>(l, act, n, y)
        } else {
            for_each_tile_256::<FullRange>(l, act, n, y)
        }
    }
}

/// The int8 matmul of one layer on `n` packed u8 rows with the 256-bit
/// VPDPBUSD of AVX-VNNI: four u8 x i8 products summed into each i32 lane
/// without saturating, so every layer multiplies its u8 activations
/// directly, whatever its weights, and the zero point leaves with the
/// correction, as on the AVX-512 VNNI path.
#[target_feature(enable = "avx2,avxvnni")]
pub(crate) unsafe fn matmul_avxvnni(l: &QLayer, act: &[u8], n: usize, y: &mut [f32]) {
    // SAFETY: AVX2 and AVX-VNNI, as this function.
    unsafe { for_each_tile_256::<VexDpbusd>(l, act, n, y) }
}

/// How a 256-bit tile sums a row's activation quad times a group of four
/// weights into each column's i32 lane.
trait Products256 {
    /// Whether it multiplies the activations' signed distance from the zero
    /// point (`a = u - 128`, staged with `|a|` by [`stage_signed`]) rather
    /// than the u8 activations, whose sums then hold the zero point's share
    /// and leave it with the layer's correction.
    const SIGNED: bool;

    /// `acc` plus the products of one activation quad (broadcast) with 32
    /// columns' weight groups `w`: the u8 quad `x` itself, or where
    /// [`Self::SIGNED`] its distance `x = a` as i8 and `magnitude = |a|`.
    ///
    /// # Safety
    /// The CPU must have the instructions the implementation uses.
    unsafe fn add(acc: __m256i, x: __m256i, magnitude: __m256i, w: __m256i) -> __m256i;
}

/// VPMADDUBSW on the u8 activations, for weights within 64 (AVX2).
struct Narrow;
/// VPMADDUBSW on the activations' distance from the zero point (AVX2).
struct FullRange;
/// VEX VPDPBUSD on the u8 activations (AVX-VNNI).
struct VexDpbusd;

impl Products256 for Narrow {
    const SIGNED: bool = false;
    #[inline(always)]
    unsafe fn add(acc: __m256i, u: __m256i, _: __m256i, w: __m256i) -> __m256i {
        unsafe {
            let pairs = _mm256_maddubs_epi16(u, w);
            _mm256_add_epi32(acc, _mm256_madd_epi16(pairs, _mm256_set1_epi16(1)))
        }
    }
}

impl Products256 for FullRange {
    const SIGNED: bool = true;
    #[inline(always)]
    unsafe fn add(acc: __m256i, a: __m256i, magnitude: __m256i, w: __m256i) -> __m256i {
        unsafe {
            let pairs = _mm256_maddubs_epi16(magnitude, _mm256_sign_epi8(w, a));
            _mm256_add_epi32(acc, _mm256_madd_epi16(pairs, _mm256_set1_epi16(1)))
        }
    }
}

impl Products256 for VexDpbusd {
    const SIGNED: bool = false;
    #[inline(always)]
    unsafe fn add(acc: __m256i, u: __m256i, _: __m256i, w: __m256i) -> __m256i {
        unsafe { _mm256_dpbusd_avx_epi32(acc, u, w) }
    }
}

/// Every tile of [`TILE_256_ROWS`] rows and 32 columns of one layer's
/// matmul, summed as `P` says.
///
/// # Safety
/// The CPU must have AVX2 and what `P` uses.
#[inline(always)]
unsafe fn for_each_tile_256<P: Products256>(l: &QLayer, act: &[u8], n: usize, y: &mut [f32]) {
    let (ip, op) = (padded_input(l.input), padded_output(l.output));
    assert!(act.len() >= n * ip && y.len() >= n * op && l.packed.len() >= ip * op);
    // Where P is signed, each tile stages its rows' `a` and `|a|` here, one
    // buffer for the whole layer rather than one cleared per tile.
    let mut staged = [[[0u8; STAGE]; 2]; TILE_256_ROWS];
    let s = &mut staged;
    // A loop, not a closure: a closure would be compiled without the
    // caller's target features wherever it is not inlined, and its
    // intrinsics would become calls.
    for (r0, rows, c0, cols) in tiles(n, l.output, TILE_256_ROWS) {
        // SAFETY: rows r0..r0 + rows and columns c0..c0 + 32 are inside act,
        // y and the packed weights (asserted above).
        unsafe {
            match (rows, cols.div_ceil(8)) {
                (2, 1) => tile_256::<2, 1, P>(l, act, y, s, ip, op, r0, c0),
                (2, 2) => tile_256::<2, 2, P>(l, act, y, s, ip, op, r0, c0),
                (2, 3) => tile_256::<2, 3, P>(l, act, y, s, ip, op, r0, c0),
                (2, _) => tile_256::<2, 4, P>(l, act, y, s, ip, op, r0, c0),
                (_, 1) => tile_256::<1, 1, P>(l, act, y, s, ip, op, r0, c0),
                (_, 2) => tile_256::<1, 2, P>(l, act, y, s, ip, op, r0, c0),
                (_, 3) => tile_256::<1, 3, P>(l, act, y, s, ip, op, r0, c0),
                _ => tile_256::<1, 4, P>(l, act, y, s, ip, op, r0, c0),
            }
        }
    }
}

/// `(r0, rows, c0, cols)` of every tile of at most `max_rows` rows and one
/// 32-column strip, of which the layer's `output` columns leave `cols`
/// (fewer in a ragged last strip, whose other columns have zero weights and
/// need not be summed), a strip at a time, so that a strip's weights stay in
/// L1 while every row passes.
fn tiles(
    n: usize,
    output: usize,
    max_rows: usize,
) -> impl Iterator<Item = (usize, usize, usize, usize)> {
    (0..output).step_by(32).flat_map(move |c0| {
        let cols = (output - c0).min(32);
        (0..n)
            .step_by(max_rows)
            .map(move |r0| (r0, (n - r0).min(max_rows), c0, cols))
    })
}

/// Input bytes of one row that a signed tile stages at a time: 512 bytes of
/// stack per row for `a` and `|a|`, in L1 beside the weight strip.
const STAGE: usize = 256;

/// One `R x 32` output tile of a 256-bit matmul, summed as `P` says, of
/// which the first `V` vectors of 8 columns are summed and the rest (zero
/// weights, zero scale and bias) stored as the zeros they dequantize to.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
unsafe fn tile_256<const R: usize, const V: usize, P: Products256>(
    l: &QLayer,
    act: &[u8],
    y: &mut [f32],
    staged: &mut [[[u8; STAGE]; 2]; TILE_256_ROWS],
    ip: usize,
    op: usize,
    r0: usize,
    c0: usize,
) {
    unsafe {
        let mut acc = [[_mm256_setzero_si256(); V]; R];
        // [row][a, |a|][byte]; written and read only where P is signed.
        let staged = &mut staged[..R];
        let w = l.packed.as_ptr();
        let x = act.as_ptr().add(r0 * ip);
        for b0 in (0..ip).step_by(STAGE) {
            let len = STAGE.min(ip - b0);
            if P::SIGNED {
                for (r, staged) in staged.iter_mut().enumerate() {
                    stage_signed(&act[(r0 + r) * ip + b0..][..len], staged);
                }
            }
            for g in 0..len / 4 {
                let wp = w.add(packed_index(ip, b0 / 4 + g, c0));
                for (r, acc) in acc.iter_mut().enumerate() {
                    let (x, magnitude) = if P::SIGNED {
                        let [a, m] = &staged[r];
                        (quad(a.as_ptr().add(4 * g)), quad(m.as_ptr().add(4 * g)))
                    } else {
                        let u = quad(x.add(r * ip + b0 + 4 * g));
                        (u, u)
                    };
                    for (v, acc) in acc.iter_mut().enumerate() {
                        let wv = _mm256_loadu_si256(wp.add(32 * v) as *const __m256i);
                        *acc = P::add(*acc, x, magnitude, wv);
                    }
                }
            }
        }
        for (r, acc) in acc.iter().enumerate() {
            for (v, &a) in acc.iter().enumerate() {
                let c = c0 + 8 * v;
                let a = if P::SIGNED {
                    a
                } else {
                    let corr = _mm256_loadu_si256(l.correction.as_ptr().add(c) as *const __m256i);
                    _mm256_sub_epi32(a, corr)
                };
                store_dequantized_8(l, a, c, y.as_mut_ptr().add((r0 + r) * op + c));
            }
            for v in V..4 {
                let dst = y.as_mut_ptr().add((r0 + r) * op + c0 + 8 * v);
                _mm256_storeu_ps(dst, _mm256_setzero_ps());
            }
        }
    }
}

/// The four bytes at `p`, broadcast to every 32-bit lane (a function, not a
/// closure, so that it always inlines with the tile's target features).
///
/// # Safety
/// AVX; four readable bytes at `p`.
#[inline(always)]
unsafe fn quad(p: *const u8) -> __m256i {
    unsafe { _mm256_set1_epi32((p as *const i32).read_unaligned()) }
}

/// `a = u - 128` (as i8: `u ^ 0x80`) and `|a|` of a row's bytes `u`, into
/// the first `u.len()` bytes of `staged[0]` and `staged[1]`: once per tile
/// and block, in 32-byte vectors (the compiler's, with the tile's features),
/// where the inner loop would spend two instructions per broadcast quad.
#[inline(always)]
fn stage_signed(u: &[u8], staged: &mut [[u8; STAGE]; 2]) {
    let [a, m] = staged;
    for ((a, m), &u) in a.iter_mut().zip(m.iter_mut()).zip(u) {
        let d = (u ^ 0x80) as i8;
        *a = d as u8;
        *m = d.unsigned_abs();
    }
}

/// `int8::dequantize` of 8 accumulators of columns `c..c + 8`, the
/// correction already out, into `dst`.
///
/// # Safety
/// AVX; columns `c..c + 8` inside the layer's padded output, 8 writable
/// floats at `dst`.
#[inline(always)]
unsafe fn store_dequantized_8(l: &QLayer, acc: __m256i, c: usize, dst: *mut f32) {
    unsafe {
        let f = _mm256_mul_ps(
            _mm256_cvtepi32_ps(acc),
            _mm256_loadu_ps(l.out_scale.as_ptr().add(c)),
        );
        let f = _mm256_add_ps(f, _mm256_loadu_ps(l.bias.as_ptr().add(c)));
        _mm256_storeu_ps(dst, f);
    }
}

/// The int8 matmul of one layer on `n` packed u8 rows: for each 32-column
/// strip (16 KB of weights at width 512, which stays in L1), every 8-row tile.
#[target_feature(enable = "avx512f,avx512bw,avx512vnni")]
pub(crate) unsafe fn matmul_vnni(l: &QLayer, act: &[u8], n: usize, y: &mut [f32]) {
    let (ip, op) = (padded_input(l.input), padded_output(l.output));
    assert!(act.len() >= n * ip && y.len() >= n * op && l.packed.len() >= ip * op);
    for (r0, rows, c0, cols) in tiles(n, l.output, ROWS) {
        // SAFETY: rows r0..r0 + rows and columns c0..c0 + 32 are inside act,
        // y and the packed weights (asserted above).
        unsafe {
            if cols > 16 {
                tile_vnni_rows::<2>(rows, l, act, y, ip, op, r0, c0)
            } else {
                tile_vnni_rows::<1>(rows, l, act, y, ip, op, r0, c0)
            }
        }
    }
}

/// [`tile_vnni`] with the row count a constant.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
unsafe fn tile_vnni_rows<const H: usize>(
    rows: usize,
    l: &QLayer,
    act: &[u8],
    y: &mut [f32],
    ip: usize,
    op: usize,
    r0: usize,
    c0: usize,
) {
    unsafe {
        match rows {
            8 => tile_vnni::<8, H>(l, act, y, ip, op, r0, c0),
            7 => tile_vnni::<7, H>(l, act, y, ip, op, r0, c0),
            6 => tile_vnni::<6, H>(l, act, y, ip, op, r0, c0),
            5 => tile_vnni::<5, H>(l, act, y, ip, op, r0, c0),
            4 => tile_vnni::<4, H>(l, act, y, ip, op, r0, c0),
            3 => tile_vnni::<3, H>(l, act, y, ip, op, r0, c0),
            2 => tile_vnni::<2, H>(l, act, y, ip, op, r0, c0),
            _ => tile_vnni::<1, H>(l, act, y, ip, op, r0, c0),
        }
    }
}

/// One `R x 32` output tile of [`matmul_vnni`], of which the first `H`
/// halves of 16 columns are summed and the other (zero weights, scale and
/// bias) stored as the zeros it dequantizes to.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
unsafe fn tile_vnni<const R: usize, const H: usize>(
    l: &QLayer,
    act: &[u8],
    y: &mut [f32],
    ip: usize,
    op: usize,
    r0: usize,
    c0: usize,
) {
    unsafe {
        let mut acc = [[_mm512_setzero_si512(); H]; R];
        let w = l.packed.as_ptr();
        let x = act.as_ptr().add(r0 * ip);
        for g in 0..ip / 4 {
            let wp = w.add(packed_index(ip, g, c0));
            // A loop, not `array::from_fn`: its closure would lose the target features.
            let mut wh = [_mm512_setzero_si512(); H];
            for (h, w) in wh.iter_mut().enumerate() {
                *w = _mm512_loadu_si512(wp.add(64 * h) as *const __m512i);
            }
            for (r, acc) in acc.iter_mut().enumerate() {
                let a = _mm512_set1_epi32((x.add(r * ip + 4 * g) as *const i32).read_unaligned());
                for (acc, &w) in acc.iter_mut().zip(&wh) {
                    *acc = _mm512_dpbusd_epi32(*acc, a, w);
                }
            }
        }
        for (r, acc) in acc.iter().enumerate() {
            for (h, &a) in acc.iter().enumerate() {
                let c = c0 + 16 * h;
                dequantize_16(l, a, c, y.as_mut_ptr().add((r0 + r) * op + c));
            }
            for h in H..2 {
                let dst = y.as_mut_ptr().add((r0 + r) * op + c0 + 16 * h);
                _mm512_storeu_ps(dst, _mm512_setzero_ps());
            }
        }
    }
}

/// `int8::dequantize` of 16 accumulators of columns `c..c + 16`, into `dst`.
///
/// # Safety
/// AVX-512 F; columns `c..c + 16` inside the layer's padded output, 16
/// writable floats at `dst`.
#[inline(always)]
pub(crate) unsafe fn dequantize_16(l: &QLayer, acc: __m512i, c: usize, dst: *mut f32) {
    unsafe {
        let corr = _mm512_loadu_si512(l.correction.as_ptr().add(c) as *const __m512i);
        let v = _mm512_cvtepi32_ps(_mm512_sub_epi32(acc, corr));
        let v = _mm512_mul_ps(v, _mm512_loadu_ps(l.out_scale.as_ptr().add(c)));
        let v = _mm512_add_ps(v, _mm512_loadu_ps(l.bias.as_ptr().add(c)));
        _mm512_storeu_ps(dst, v);
    }
}
