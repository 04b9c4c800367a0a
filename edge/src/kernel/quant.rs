//! The int8 formulas, in one place for the exporter, the native int8 kernel
//! and the tests; [`dpx_shared::Int8Spec`] states them. Activations follow
//! tract's QuantizeLinear to the bit (`round_ties_even(x * (1 / s))`, uint8,
//! zero point 128), so that the native kernel and the exported graphs see the
//! same integers.

use dpx_shared::manifest::ACT_ZERO_POINT;
use dpx_shared::weights::view::F32s;

/// Largest magnitude of a quantized weight (symmetric: -127..=127).
pub const WEIGHT_MAX: f32 = 127.0;
/// Largest weight magnitude for which two u8 x i8 products always sum
/// within i16 (2 x 255 x 64 = 32,640 <= 32,767). The AVX2 path multiplies
/// such layers with VPMADDUBSW on the u8 activations directly, which
/// saturates on wider weights; the exporter quantizes onto this grid when
/// asked (half the weight resolution, the same int8 format).
pub const NARROW_WEIGHT_MAX: f32 = 64.0;
/// Largest magnitude of a quantized activation around its zero point.
pub const ACT_MAX: f32 = 127.0;

/// Adding and subtracting 1.5 * 2^23 rounds an f32 of magnitude below 2^22
/// to an integer, ties to even (the default rounding mode), in two
/// instructions that vectorize, where `rintf` is a call per value.
const ROUNDER: f32 = 12_582_912.0;

/// Round to nearest, ties to even, for `|x| < 2^22`.
#[inline(always)]
pub fn round_ties_even(x: f32) -> f32 {
    (x + ROUNDER) - ROUNDER
}

/// Scale of one weight output channel from its largest magnitude, for
/// weights quantized to at most `weight_max` in magnitude ([`WEIGHT_MAX`]
/// or [`NARROW_WEIGHT_MAX`]).
pub fn weight_scale(max_abs: f32, weight_max: f32) -> f32 {
    if max_abs > 0.0 {
        max_abs / weight_max
    } else {
        1.0
    }
}

/// Scale of an activation from the largest magnitude seen in calibration.
pub fn act_scale(max_abs: f32) -> f32 {
    if max_abs > 0.0 {
        max_abs / ACT_MAX
    } else {
        1.0
    }
}

/// `1 / s_x`, the multiplier QuantizeLinear uses.
pub fn inv_scale(act_scale: f32) -> f32 {
    1.0 / act_scale
}

/// The dequantization multiplier of output channel `o`: `s_x * s_w[o]`, the
/// same f32 product in the exported graph and the native kernel.
pub fn output_scale(act_scale: f32, weight_scale: f32) -> f32 {
    act_scale * weight_scale
}

/// Smallest channel range the smoothing assumes, as a fraction of the layer
/// input's largest channel: a channel that calibration never saw move would
/// otherwise blow its weight row up past every other one in its column.
pub const SMOOTH_FLOOR: f32 = 1e-2;

/// Smoothing divisor of one input channel from its calibrated largest
/// magnitude `max_c` and the largest of all channels `max_all`: the int8
/// input is `x_c / f_c` and the weight row `c` is multiplied by `f_c`. The
/// geometric mean of the two (SmoothQuant's alpha = 0.5) takes the square root
/// of the range ratios between channels. Dividing by `max_c` itself (alpha = 1)
/// picked like f32 a little more often on the quickstart bundle but much
/// less often on a bundle calibrated on fewer contexts: its narrow channels
/// saturate on inputs calibration did not see.
pub fn smooth_factor(max_c: f32, max_all: f32) -> f32 {
    let f = libm::sqrtf(max_c.max(max_all * SMOOTH_FLOOR) * max_all);
    if f > 0.0 {
        f
    } else {
        1.0
    }
}

/// Folds a hidden layer's input quantization into the LayerNorm that feeds
/// it: gamma and beta are divided by the layer's smoothing factors (when it
/// has them) and multiplied by `1 / s_x`, so that the LayerNorm writes the
/// int8 input in quantization units, which [`quantize_unit`] rounds. No
/// multiply is left between the LayerNorm and the rounding for a graph
/// optimizer to fold into the affine constants in another order.
pub fn fold_into_affine(gamma: &mut [f32], beta: &mut [f32], smooth: F32s<'_>, inv_scale: f32) {
    for (c, (g, b)) in gamma.iter_mut().zip(beta.iter_mut()).enumerate() {
        let f = smooth.get(c).unwrap_or(1.0);
        *g = *g / f * inv_scale;
        *b = *b / f * inv_scale;
    }
}

/// Symmetric int8 of one weight, at most `weight_max` (at most
/// [`WEIGHT_MAX`]) in magnitude.
pub fn quantize_weight(w: f32, scale: f32, weight_max: f32) -> i8 {
    let m = weight_max.min(WEIGHT_MAX);
    round_ties_even((w / scale).clamp(-m, m)) as i8
}

/// uint8 of one activation, given `inv_scale = 1 / s_x` computed in f32.
#[inline(always)]
pub fn quantize_act(x: f32, inv_scale: f32) -> u8 {
    quantize_unit(x * inv_scale)
}

/// uint8 of a value already in quantization units (`x / s_x`).
#[inline(always)]
pub fn quantize_unit(x: f32) -> u8 {
    // max/min (not clamp) map NaN to a bound, so that the value is always
    // in range for the rounding trick and the unchecked conversion below.
    // Bounding to the u8 grid before rounding gives what rounding then
    // saturating would (the bounds are integers), in two fewer instructions.
    const LOW: f32 = -(ACT_ZERO_POINT as f32);
    const HIGH: f32 = 255.0 - ACT_ZERO_POINT as f32;
    #[allow(clippy::manual_clamp)]
    let v = round_ties_even(x.max(LOW).min(HIGH));
    // SAFETY: v is an integer in [-128, 127]. The checked `as` would keep
    // the quantization loop scalar (it must handle NaN and overflow).
    let i: i32 = unsafe { v.to_int_unchecked() };
    (i + ACT_ZERO_POINT as i32) as u8
}

/// Inputs padded to a multiple of 4: one VNNI dot product takes four bytes.
pub const fn padded_input(input: usize) -> usize {
    input.div_ceil(4) * 4
}

/// Outputs padded to a multiple of [`STRIP`].
pub const fn padded_output(output: usize) -> usize {
    output.div_ceil(STRIP) * STRIP
}

/// Columns of one packed strip: one kernel tile is two 16-lane registers.
pub const STRIP: usize = 32;

/// Bytes from one input group of a packed column to the next.
pub const GROUP_STRIDE: usize = 4 * STRIP;

/// Where inputs `4g..4g + 4` of column `c` start in a layer's packed
/// weights, for a padded input width `ip`: strip `c / 32` holds its
/// columns' groups one after another, 32 columns x 4 inputs each.
pub const fn packed_index(ip: usize, g: usize, c: usize) -> usize {
    (c / STRIP) * ip * STRIP + g * GROUP_STRIDE + (c % STRIP) * 4
}

/// Length of a packed weight matrix.
pub const fn packed_len(input: usize, output: usize) -> usize {
    padded_input(input) * padded_output(output)
}

/// Packs `[in][out]` int8 weights as `[out / 32][in / 4][32][4]`
/// ([`packed_index`]): four consecutive inputs of one output column side
/// by side, what VPDPBUSD multiplies, and each 32-column strip in one
/// piece, so that a strip (16 KB at width 512) stays in L1 while every row
/// passes; with whole padded rows between groups (2 KB at width 512), a
/// strip's cache lines fell into 4 of L1's 64 sets and came from L2 on
/// every pass. Zero-padded to [`padded_input`] x [`padded_output`]; writes
/// `correction[o] = 128 * sum_i w[i][o]`, which removes the activation zero
/// point from the u8 x i8 products. `packed` and `correction` must have
/// [`packed_len`] and [`padded_output`] entries.
pub fn pack(weight: &[i8], input: usize, output: usize, packed: &mut [i8], correction: &mut [i32]) {
    let ip = padded_input(input);
    packed.fill(0);
    correction.fill(0);
    for i in 0..input {
        for o in 0..output {
            let w = weight[i * output + o];
            packed[packed_index(ip, i / 4, o) + i % 4] = w;
            correction[o] += ACT_ZERO_POINT as i32 * w as i32;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rounding_is_ties_to_even() {
        for (x, r) in [
            (0.5, 0.0),
            (1.5, 2.0),
            (2.5, 2.0),
            (-0.5, 0.0),
            (-1.5, -2.0),
            (3.49, 3.0),
        ] {
            assert_eq!(round_ties_even(x), r, "{x}");
        }
        assert_eq!(quantize_act(0.0, 10.0), 128);
        assert_eq!(quantize_act(1e9, 1.0), 255);
        assert_eq!(quantize_act(-1e9, 1.0), 0);
        assert_eq!(quantize_act(f32::NAN, 1.0), 0);
    }

    #[test]
    fn quantizing_gives_the_saturated_rounding() {
        // Round to nearest even, then saturate onto the u8 grid; NaN is 0.
        let definition = |x: f32| {
            let r = x.round_ties_even() as f64 + f64::from(ACT_ZERO_POINT);
            if x.is_nan() {
                0
            } else {
                r.clamp(0.0, 255.0) as u8
            }
        };
        let edges = [127.5, 127.499_99, 126.5, -128.5, -128.499_99, -127.5, 1e30];
        let values = (-80_000..=80_000)
            .map(|k| k as f32 * 0.005)
            .chain(edges.iter().flat_map(|&e| [e, -e]))
            .chain([f32::INFINITY, f32::NEG_INFINITY, f32::NAN]);
        for x in values {
            assert_eq!(quantize_unit(x), definition(x), "{x}");
        }
    }

    #[test]
    fn packing_keeps_every_weight_and_the_zero_point_correction() {
        let (i, o) = (6, 3);
        let w: std::vec::Vec<i8> = (0..i * o).map(|k| k as i8 - 9).collect();
        let mut p = std::vec![0i8; packed_len(i, o)];
        let mut c = std::vec![0i32; padded_output(o)];
        pack(&w, i, o, &mut p, &mut c);
        let ip = padded_input(i);
        for ii in 0..i {
            for oo in 0..o {
                let at = (oo / 32) * ip * 32 + (ii / 4) * 128 + (oo % 32) * 4 + ii % 4;
                assert_eq!(p[at], w[ii * o + oo]);
            }
        }
        // Every other entry is padding.
        assert_eq!(
            p.iter().filter(|&&v| v != 0).count(),
            w.iter().filter(|&&v| v != 0).count()
        );
        let col0: i32 = (0..i).map(|ii| w[ii * o] as i32).sum();
        assert_eq!(c[0], 128 * col0);
        assert_eq!(c[o], 0);
    }
}
