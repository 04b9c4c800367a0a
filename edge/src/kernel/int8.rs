//! The native int8 MLP: each linear layer quantizes its input to uint8 with
//! the layer's calibrated scale, multiplies by per-channel int8 weights with
//! an exact i32 accumulator, and dequantizes with `s_x * s_w[o]` plus the f32
//! bias; GELU and LayerNorm stay f32 ([`super::act`]). The formulas are those
//! of [`crate::kernel::quant`] and of the exported int8 ONNX graphs, so the integer
//! tensors equal tract's.
//!
//! Weights are packed once ([`pack_into`], into caller-owned storage, or
//! `PackedNet` with std) into the layout the VPDPBUSD kernel reads;
//! [`matmul_reference`] is the plain definition on the unpacked weights
//! that every path is tested against.

use super::act::{gelu_stats, normalize};
use super::Isa;
#[cfg(any(target_arch = "x86_64", target_arch = "aarch64"))]
use super::IsaKind;
use super::KernelError;
use crate::kernel::quant::{
    fold_into_affine, inv_scale, output_scale, pack, packed_index, packed_len, padded_input,
    padded_output, quantize_act, quantize_unit, NARROW_WEIGHT_MAX,
};
use dpx_shared::manifest::{LayerShape, NetSpec, ACT_ZERO_POINT, MAX_LINEAR};
use dpx_shared::weights::view::{F32s, Int8LayerView};

/// One packed int8 linear layer, borrowed.
#[derive(Debug, Clone, Copy)]
pub struct QLayer<'a> {
    /// Input width.
    pub input: usize,
    /// Output width.
    pub output: usize,
    /// Whether GELU and LayerNorm follow.
    pub hidden: bool,
    /// `1 / s_x` of this layer's input, computed in f32. The kernel uses it
    /// for the first layer only: hidden layers have it folded into the
    /// previous LayerNorm ([`crate::kernel::quant::fold_into_affine`]).
    pub inv_scale: f32,
    /// Weights in the [`crate::kernel::quant::pack`] layout.
    pub packed: &'a [i8],
    /// `128 * column sum`, [`padded_output`] entries.
    pub correction: &'a [i32],
    /// Whether every weight lies within [`NARROW_WEIGHT_MAX`], so that two
    /// u8 x i8 products always sum within i16 (see
    /// [`crate::kernel::quant::NARROW_WEIGHT_MAX`]).
    pub narrow: bool,
    /// `s_x * s_w[o]`, [`padded_output`] entries (zero past `output`).
    pub out_scale: &'a [f32],
    /// Bias, [`padded_output`] entries (zero past `output`).
    pub bias: &'a [f32],
    /// LayerNorm gamma (`output` entries; empty for the last layer), with the
    /// next layer's input quantization folded in.
    pub gamma: &'a [f32],
    /// LayerNorm beta.
    pub beta: &'a [f32],
}

impl QLayer<'_> {
    const EMPTY: QLayer<'static> = QLayer {
        input: 0,
        output: 0,
        hidden: false,
        inv_scale: 1.0,
        packed: &[],
        correction: &[],
        narrow: false,
        out_scale: &[],
        bias: &[],
        gamma: &[],
        beta: &[],
    };

    fn is_consistent(&self) -> bool {
        let op = padded_output(self.output);
        let affine = if self.hidden { self.output } else { 0 };
        self.input > 0
            && self.output > 0
            && self.inv_scale.is_finite()
            && self.inv_scale > 0.0
            && self.packed.len() == packed_len(self.input, self.output)
            // A narrow flag on wider weights would saturate on AVX2.
            && (!self.narrow || is_narrow(self.packed))
            && self.correction.len() == op
            && self.out_scale.len() == op
            && self.bias.len() == op
            && self.gamma.len() == affine
            && self.beta.len() == affine
    }
}

/// A whole int8 network: up to [`MAX_LINEAR`] layers, checked once.
#[derive(Debug, Clone, Copy)]
pub struct QNet<'a> {
    layers: [QLayer<'a>; MAX_LINEAR],
    len: usize,
    eps: f32,
}

impl<'a> QNet<'a> {
    /// Checks that the layers chain, that every slice has its length and that
    /// only the last layer is not hidden.
    pub fn new(layers: &[QLayer<'a>], layer_norm_eps: f32) -> Result<Self, KernelError> {
        let n = layers.len();
        if n == 0 || n > MAX_LINEAR {
            return Err(KernelError::Capacity);
        }
        let chained = layers.windows(2).all(|w| w[0].output == w[1].input);
        let hidden_ok = layers
            .iter()
            .enumerate()
            .all(|(k, l)| l.hidden == (k + 1 < n));
        if !chained || !hidden_ok || !layers.iter().all(QLayer::is_consistent) {
            return Err(KernelError::Params);
        }
        let mut a = [QLayer::EMPTY; MAX_LINEAR];
        a[..n].copy_from_slice(layers);
        Ok(Self {
            layers: a,
            len: n,
            eps: layer_norm_eps,
        })
    }

    /// The layers, first to last.
    pub fn layers(&self) -> &[QLayer<'a>] {
        &self.layers[..self.len]
    }

    /// Input width.
    pub fn input(&self) -> usize {
        self.layers[0].input
    }

    /// Output width.
    pub fn output(&self) -> usize {
        self.layers[self.len - 1].output
    }

    /// Widest padded row of the scratch buffers.
    pub fn scratch_width(&self) -> usize {
        self.layers()
            .iter()
            .map(|l| padded_input(l.input).max(padded_output(l.output)))
            .max()
            .unwrap_or(0)
    }
}

/// Runs `net` on `n` rows of `input` (`n * net.input()` f32), writing
/// `n * net.output()` values to `out`. `act` and `y` are scratch of at least
/// `n * net.scratch_width()` entries each.
pub fn forward(
    isa: Isa,
    net: &QNet,
    input: &[f32],
    n: usize,
    out: &mut [f32],
    act: &mut [u8],
    y: &mut [f32],
) -> Result<(), KernelError> {
    let sw = net.scratch_width();
    if input.len() < n * net.input()
        || out.len() < n * net.output()
        || act.len() < n * sw
        || y.len() < n * sw
    {
        return Err(KernelError::Capacity);
    }
    match isa.kind() {
        // SAFETY: an `Isa` of these kinds exists only where the CPU has them,
        // and the lengths the kernels index with were checked above and in QNet::new.
        #[cfg(target_arch = "x86_64")]
        IsaKind::Amx => unsafe { super::amx::forward_amx(net, input, n, out, act, y) },
        #[cfg(target_arch = "x86_64")]
        IsaKind::Avx512Vnni => unsafe {
            super::x86::forward_avx512vnni(net, input, n, out, act, y)
        },
        #[cfg(target_arch = "x86_64")]
        IsaKind::AvxVnni => unsafe { super::x86::forward_avxvnni(net, input, n, out, act, y) },
        #[cfg(target_arch = "x86_64")]
        IsaKind::Avx2 => unsafe { super::x86::forward_avx2(net, input, n, out, act, y) },
        #[cfg(target_arch = "aarch64")]
        IsaKind::Dotprod => unsafe { super::aarch64::forward_dotprod(net, input, n, out, act, y) },
        #[cfg(target_arch = "aarch64")]
        IsaKind::I8mm => unsafe { super::aarch64::forward_i8mm(net, input, n, out, act, y) },
        _ => forward_with(matmul_portable, net, input, n, out, act, y),
    }
    Ok(())
}

/// One layer's matmul on `n` packed u8 rows of `act` (padded input width)
/// into `y` (`n` rows of the padded output width), on the path `isa` and
/// nothing else: the part of [`forward`] that the multiply-add floor stands
/// for, which benchmarks time alone and the tests hold every path to.
/// Only the lengths are checked here: a `narrow` flag on wider weights
/// saturates on the AVX2 path, which [`QNet::new`] refuses.
pub fn matmul(
    isa: Isa,
    l: &QLayer,
    act: &[u8],
    n: usize,
    y: &mut [f32],
) -> Result<(), KernelError> {
    let (ip, op) = (padded_input(l.input), padded_output(l.output));
    if l.packed.len() != packed_len(l.input, l.output)
        || [l.correction.len(), l.out_scale.len(), l.bias.len()] != [op; 3]
    {
        return Err(KernelError::Params);
    }
    if act.len() < n * ip || y.len() < n * op {
        return Err(KernelError::Capacity);
    }
    match isa.kind() {
        // SAFETY: as in `forward`; the lengths were checked above.
        #[cfg(target_arch = "x86_64")]
        IsaKind::Amx => unsafe { super::amx::matmul_amx(l, act, n, y) },
        #[cfg(target_arch = "x86_64")]
        IsaKind::Avx512Vnni => unsafe { super::x86::matmul_vnni(l, act, n, y) },
        #[cfg(target_arch = "x86_64")]
        IsaKind::AvxVnni => unsafe { super::x86::matmul_avxvnni(l, act, n, y) },
        #[cfg(target_arch = "x86_64")]
        IsaKind::Avx2 => unsafe { super::x86::matmul_avx2(l, act, n, y) },
        #[cfg(target_arch = "aarch64")]
        IsaKind::Dotprod => unsafe { super::aarch64::matmul_sdot(l, act, n, y) },
        #[cfg(target_arch = "aarch64")]
        IsaKind::I8mm => unsafe { super::aarch64::matmul_smmla(l, act, n, y) },
        _ => matmul_portable(l, act, n, y),
    }
    Ok(())
}

/// The layer loop, generic over the matmul so that each ISA path inlines its own.
#[inline(always)]
pub(crate) fn forward_with(
    matmul: impl Fn(&QLayer, &[u8], usize, &mut [f32]),
    net: &QNet,
    input: &[f32],
    n: usize,
    out: &mut [f32],
    act: &mut [u8],
    y: &mut [f32],
) {
    let layers = net.layers();
    let first = &layers[0];
    for r in 0..n {
        let ip = padded_input(first.input);
        quantize_row(
            &input[r * first.input..(r + 1) * first.input],
            first.inv_scale,
            &mut act[r * ip..(r + 1) * ip],
        );
    }
    for (k, l) in layers.iter().enumerate() {
        matmul(l, act, n, y);
        let op = padded_output(l.output);
        if let Some(next) = layers.get(k + 1) {
            let ip = padded_input(next.input);
            for r in 0..n {
                let row = &mut y[r * op..r * op + l.output];
                let stats = gelu_stats(row, net.eps);
                // LayerNorm and quantization in one pass: the normalized row is never stored.
                let (q, pad) = act[r * ip..(r + 1) * ip].split_at_mut(l.output);
                for (((q, v), g), b) in q.iter_mut().zip(row.iter()).zip(l.gamma).zip(l.beta) {
                    *q = quantize_unit(normalize(*v, stats, *g, *b));
                }
                pad.fill(ACT_ZERO_POINT);
            }
        } else {
            for r in 0..n {
                out[r * l.output..(r + 1) * l.output]
                    .copy_from_slice(&y[r * op..r * op + l.output]);
            }
        }
    }
}

/// Quantizes `x` into the first `x.len()` bytes of `q` and fills the padding
/// with the zero point (its weights are zero, any value would do).
#[inline(always)]
pub fn quantize_row(x: &[f32], inv_scale: f32, q: &mut [u8]) {
    let (head, pad) = q.split_at_mut(x.len());
    for (q, &v) in head.iter_mut().zip(x) {
        *q = quantize_act(v, inv_scale);
    }
    pad.fill(ACT_ZERO_POINT);
}

/// Columns of one accumulator tile; matches [`padded_output`].
const TILE: usize = 32;

/// The portable matmul: `y[r][o] = (acc - correction[o]) * out_scale[o] + bias[o]`
/// with `acc = sum_i act[r][i] * w[i][o]` over the packed weights, one row at
/// a time, 32 i32 accumulators that the compiler vectorizes.
#[inline(always)]
pub fn matmul_portable(l: &QLayer, act: &[u8], n: usize, y: &mut [f32]) {
    let (ip, op) = (padded_input(l.input), padded_output(l.output));
    for r in 0..n {
        let x = &act[r * ip..(r + 1) * ip];
        for c0 in (0..op).step_by(TILE) {
            let mut acc = [0i32; TILE];
            for (g, xs) in x.chunks_exact(4).enumerate() {
                let at = packed_index(ip, g, c0);
                let w = &l.packed[at..at + TILE * 4];
                for (a, wc) in acc.iter_mut().zip(w.chunks_exact(4)) {
                    for j in 0..4 {
                        *a += xs[j] as i32 * wc[j] as i32;
                    }
                }
            }
            let yr = &mut y[r * op + c0..r * op + c0 + TILE];
            for c in 0..TILE {
                yr[c] = dequantize(
                    acc[c],
                    l.correction[c0 + c],
                    l.out_scale[c0 + c],
                    l.bias[c0 + c],
                );
            }
        }
    }
}

/// `(acc - correction) * scale + bias`: a multiply then an add, never fused,
/// as the exported graph's Cast -> Mul -> Add computes it.
#[inline(always)]
pub fn dequantize(acc: i32, correction: i32, scale: f32, bias: f32) -> f32 {
    (acc - correction) as f32 * scale + bias
}

/// The plain definition on unpacked `[in][out]` weights and unpadded u8 rows,
/// for tests: `y[r][o] = sum_i (act[r][i] - 128) * w[i][o]` as i32.
pub fn matmul_reference(
    weight: &[i8],
    input: usize,
    output: usize,
    act: &[u8],
    n: usize,
    acc: &mut [i32],
) {
    for r in 0..n {
        for o in 0..output {
            acc[r * output + o] = (0..input)
                .map(|i| {
                    (act[r * input + i] as i32 - ACT_ZERO_POINT as i32)
                        * weight[i * output + o] as i32
                })
                .sum();
        }
    }
}

/// Whether every weight is within [`NARROW_WEIGHT_MAX`] in magnitude.
pub fn is_narrow(weights: &[i8]) -> bool {
    weights
        .iter()
        .all(|w| w.unsigned_abs() <= NARROW_WEIGHT_MAX as u8)
}

/// How much storage of each kind a packed network takes ([`packed_size`]).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct PackedSize {
    /// Packed int8 weights.
    pub i8s: usize,
    /// Zero-point corrections.
    pub i32s: usize,
    /// Output scales, biases, LayerNorm gammas and betas.
    pub f32s: usize,
}

/// Where one layer's packed buffers lie in a network's storage.
struct LayerSpan {
    packed: core::ops::Range<usize>,
    correction: core::ops::Range<usize>,
    out_scale: core::ops::Range<usize>,
    bias: core::ops::Range<usize>,
    gamma: core::ops::Range<usize>,
    beta: core::ops::Range<usize>,
}

/// Each layer of `spec` with its span, laid out one after another: the one
/// layout that packing ([`pack_into`]) and viewing ([`view_of`]) share.
fn spans(spec: &NetSpec) -> impl Iterator<Item = (LayerShape, LayerSpan)> + '_ {
    let mut at = PackedSize::default();
    spec.layers().map(move |s| {
        let op = padded_output(s.output);
        let affine = if s.hidden { s.output } else { 0 };
        let take = |at: &mut usize, n: usize| {
            *at += n;
            *at - n..*at
        };
        let span = LayerSpan {
            packed: take(&mut at.i8s, packed_len(s.input, s.output)),
            correction: take(&mut at.i32s, op),
            out_scale: take(&mut at.f32s, op),
            bias: take(&mut at.f32s, op),
            gamma: take(&mut at.f32s, affine),
            beta: take(&mut at.f32s, affine),
        };
        (s, span)
    })
}

/// The storage [`pack_into`] needs for `spec`.
pub fn packed_size(spec: &NetSpec) -> PackedSize {
    spans(spec).fold(PackedSize::default(), |_, (_, s)| PackedSize {
        i8s: s.packed.end,
        i32s: s.correction.end,
        f32s: s.beta.end,
    })
}

/// Packs one network for the int8 kernel into caller-owned storage (at
/// least [`packed_size`] of each kind; no heap, so a bare-metal build can
/// pack into static arrays): its spec, its f32 parameters (for biases and
/// LayerNorm), its int8 layers and each layer's input activation scale.
/// The weights may be read in place from a bundle's files
/// ([`dpx_shared::weights::view`]). Returns the view the kernel runs on.
pub fn pack_into<'s>(
    spec: &NetSpec,
    params: F32s<'_>,
    int8: &[Int8LayerView<'_>],
    act_scales: &[f32],
    i8s: &'s mut [i8],
    i32s: &'s mut [i32],
    f32s: &'s mut [f32],
) -> Result<QNet<'s>, KernelError> {
    let layers = spec.layers().count();
    let need = packed_size(spec);
    if params.len() != spec.param_count() || int8.len() != layers || act_scales.len() != layers {
        return Err(KernelError::Params);
    }
    if i8s.len() < need.i8s
        || i32s.len() < need.i32s
        || f32s.len() < need.f32s
        || layers > MAX_LINEAR
    {
        return Err(KernelError::Capacity);
    }
    let mut inv_scales = [0f32; MAX_LINEAR];
    let mut previous_affine: Option<(core::ops::Range<usize>, core::ops::Range<usize>)> = None;
    for (k, ((s, span), (q, &sx))) in spans(spec).zip(int8.iter().zip(act_scales)).enumerate() {
        let (i, o) = (s.input, s.output);
        // Smoothing divides a LayerNorm's output: none before the first layer.
        let smooth_ok = (q.smooth.is_empty() || (k > 0 && q.smooth.len() == i))
            && q.smooth.iter().all(|f| f.is_finite() && f > 0.0);
        if q.weight.len() != i * o
            || q.scale.len() != o
            || !smooth_ok
            || !(sx.is_finite() && sx > 0.0)
        {
            return Err(KernelError::Params);
        }
        if q.weight.contains(&i8::MIN) || !q.scale.iter().all(|w| w.is_finite() && w > 0.0) {
            return Err(KernelError::Int8Range);
        }
        pack(
            q.weight,
            i,
            o,
            &mut i8s[span.packed],
            &mut i32s[span.correction],
        );
        let out_scale = &mut f32s[span.out_scale];
        out_scale.fill(0.0);
        for (d, sw) in out_scale.iter_mut().zip(q.scale.iter()) {
            *d = output_scale(sx, sw);
        }
        let copy = |from: core::ops::Range<usize>, to: &mut [f32]| {
            let values = params.slice(from).ok_or(KernelError::Params)?;
            values.copy_to(to).map_err(|_| KernelError::Params)
        };
        let bias = &mut f32s[span.bias.clone()];
        bias.fill(0.0);
        copy(s.bias(), &mut bias[..o])?;
        copy(s.gamma(), &mut f32s[span.gamma.clone()])?;
        copy(s.beta(), &mut f32s[span.beta.clone()])?;
        inv_scales[k] = inv_scale(sx);
        // This layer's input quantization goes into the LayerNorm before it.
        if let Some((gamma, beta)) = previous_affine.take() {
            // The previous layer's gamma lies just before its beta.
            let (head, tail) = f32s.split_at_mut(beta.start);
            let beta_len = beta.len();
            fold_into_affine(
                &mut head[gamma],
                &mut tail[..beta_len],
                q.smooth,
                inv_scales[k],
            );
        }
        previous_affine = Some((span.gamma, span.beta));
    }
    view_of(spec, &inv_scales[..layers], i8s, i32s, f32s)
}

/// The kernel's view of a network that [`pack_into`] packed into this
/// storage; `inv_scales` are each layer's `1 / s_x`.
pub fn view_of<'s>(
    spec: &NetSpec,
    inv_scales: &[f32],
    i8s: &'s [i8],
    i32s: &'s [i32],
    f32s: &'s [f32],
) -> Result<QNet<'s>, KernelError> {
    let mut layers = [QLayer::EMPTY; MAX_LINEAR];
    let mut count = 0;
    for (k, (s, span)) in spans(spec).enumerate() {
        let (slot, &inv_scale) = (
            layers.get_mut(k).ok_or(KernelError::Capacity)?,
            inv_scales.get(k).ok_or(KernelError::Params)?,
        );
        let get = |v: &'s [f32], r: core::ops::Range<usize>| v.get(r).ok_or(KernelError::Capacity);
        let packed = i8s.get(span.packed).ok_or(KernelError::Capacity)?;
        *slot = QLayer {
            input: s.input,
            output: s.output,
            hidden: s.hidden,
            inv_scale,
            packed,
            correction: i32s.get(span.correction).ok_or(KernelError::Capacity)?,
            narrow: is_narrow(packed),
            out_scale: get(f32s, span.out_scale)?,
            bias: get(f32s, span.bias)?,
            gamma: get(f32s, span.gamma)?,
            beta: get(f32s, span.beta)?,
        };
        count = k + 1;
    }
    QNet::new(&layers[..count], spec.layer_norm_eps)
}

#[cfg(feature = "std")]
pub use packed::PackedNet;

#[cfg(feature = "std")]
mod packed {
    use super::super::KernelError;
    use super::{pack_into, packed_size, view_of, QNet};
    use dpx_shared::weights::view::{F32s, Int8LayerView};
    use dpx_shared::weights::Int8Layer;
    use dpx_shared::NetSpec;
    use std::vec::Vec;

    /// A network packed for the int8 kernel into storage of its own, built
    /// once at bundle load ([`pack_into`] on allocated storage).
    #[derive(Debug, Clone)]
    pub struct PackedNet {
        spec: NetSpec,
        inv_scales: Vec<f32>,
        i8s: Vec<i8>,
        i32s: Vec<i32>,
        f32s: Vec<f32>,
    }

    impl PackedNet {
        /// Packs one network from its spec, its f32 parameters (for biases
        /// and LayerNorm), its int8 layers and its activation scales.
        pub fn new(
            spec: &NetSpec,
            params: &[f32],
            int8: &[Int8Layer],
            act_scales: &[f32],
        ) -> Result<Self, KernelError> {
            let size = packed_size(spec);
            let (mut i8s, mut i32s, mut f32s) = (
                std::vec![0; size.i8s],
                std::vec![0; size.i32s],
                std::vec![0.0; size.f32s],
            );
            let views: Vec<Int8LayerView> = int8
                .iter()
                .map(|l| Int8LayerView {
                    weight: &l.weight,
                    scale: F32s::Values(&l.scale),
                    smooth: F32s::Values(&l.smooth),
                })
                .collect();
            let inv_scales = pack_into(
                spec,
                F32s::Values(params),
                &views,
                act_scales,
                &mut i8s,
                &mut i32s,
                &mut f32s,
            )?
            .layers()
            .iter()
            .map(|l| l.inv_scale)
            .collect();
            Ok(Self {
                spec: spec.clone(),
                inv_scales,
                i8s,
                i32s,
                f32s,
            })
        }

        /// The borrowed view the kernel runs on.
        pub fn view(&self) -> Result<QNet<'_>, KernelError> {
            view_of(
                &self.spec,
                &self.inv_scales,
                &self.i8s,
                &self.i32s,
                &self.f32s,
            )
        }
    }
}

#[cfg(all(test, feature = "std"))]
mod tests {
    use super::*;
    use crate::kernel::quant::{pack, quantize_weight, weight_scale, WEIGHT_MAX};
    use crate::kernel::IsaKind;
    use dpx_shared::weights::Int8Layer;
    use dpx_shared::NetSpec;
    use proptest::strategy::Strategy;
    use std::vec::Vec;

    /// A deterministic value in [-1, 1) per index.
    fn val(k: usize, salt: usize) -> f32 {
        ((k.wrapping_mul(2_654_435_761).wrapping_add(salt * 97) >> 7) % 2001) as f32 / 1000.0 - 1.0
    }

    /// Symmetric int8 layers within `weight_max`, with smoothing factors on
    /// every hidden input.
    fn int8_layers(spec: &NetSpec, params: &[f32], weight_max: f32) -> Vec<Int8Layer> {
        spec.layers()
            .enumerate()
            .map(|(k, s)| {
                let w = &params[s.weights()];
                let scale: Vec<f32> = (0..s.output)
                    .map(|o| {
                        weight_scale(
                            (0..s.input)
                                .map(|i| w[i * s.output + o].abs())
                                .fold(0.0, f32::max),
                            weight_max,
                        )
                    })
                    .collect();
                let weight = (0..s.input * s.output)
                    .map(|k| quantize_weight(w[k], scale[k % s.output], weight_max))
                    .collect();
                let smooth = if k == 0 {
                    Vec::new()
                } else {
                    (0..s.input).map(|c| 0.5 + (val(c, 5) + 1.0)).collect()
                };
                Int8Layer {
                    weight,
                    scale,
                    smooth,
                }
            })
            .collect()
    }

    /// The SIMD int8 matmul paths of this architecture the CPU has;
    /// records which ran (the portable one always does) and which it has
    /// not ([`dpx_host::paths`]).
    fn int8_paths() -> Vec<IsaKind> {
        const KERNEL: &str = "edge int8 matmul";
        dpx_host::paths::ran(KERNEL, IsaKind::Portable.name());
        let mut kinds = Vec::new();
        #[cfg(target_arch = "x86_64")]
        let simd = [
            IsaKind::Avx2,
            IsaKind::AvxVnni,
            IsaKind::Avx512Vnni,
            IsaKind::Amx,
        ];
        #[cfg(target_arch = "aarch64")]
        let simd = [IsaKind::Dotprod, IsaKind::I8mm];
        #[cfg(not(any(target_arch = "x86_64", target_arch = "aarch64")))]
        let simd: [IsaKind; 0] = [];
        for kind in simd {
            if Isa::if_supported(kind).is_some() {
                dpx_host::paths::ran(KERNEL, kind.name());
                kinds.push(kind);
            } else {
                dpx_host::paths::skipped(KERNEL, kind.name());
            }
        }
        kinds
    }

    /// Every path's matmul of `act` (`[n][i]`) by `weight` (`[i][o]`)
    /// against the plain i32 one, exactly.
    fn check_matmul(kinds: &[IsaKind], weight: &[i8], i: usize, o: usize, act: &[u8], n: usize) {
        let mut want = std::vec![0i32; n * o];
        matmul_reference(weight, i, o, act, n, &mut want);

        let (ip, op) = (padded_input(i), padded_output(o));
        let mut packed = std::vec![0i8; packed_len(i, o)];
        let mut correction = std::vec![0i32; op];
        pack(weight, i, o, &mut packed, &mut correction);
        // Unit scale and zero bias make the f32 output the integer sum itself.
        let ones = std::vec![1.0f32; op];
        let zeros = std::vec![0.0f32; op];
        let layer = QLayer {
            input: i,
            output: o,
            hidden: false,
            inv_scale: 1.0,
            packed: &packed,
            correction: &correction,
            narrow: is_narrow(&packed),
            out_scale: &ones,
            bias: &zeros,
            gamma: &[],
            beta: &[],
        };
        let mut padded = std::vec![ACT_ZERO_POINT; n * ip];
        for r in 0..n {
            padded[r * ip..r * ip + i].copy_from_slice(&act[r * i..(r + 1) * i]);
        }
        let mut y = std::vec![0f32; n * op];
        matmul_portable(&layer, &padded, n, &mut y);
        for r in 0..n {
            for c in 0..o {
                assert_eq!(
                    y[r * op + c],
                    want[r * o + c] as f32,
                    "portable {i}x{o} n={n} at {r},{c}"
                );
            }
        }
        for &kind in kinds {
            let mut v = std::vec![0f32; n * op];
            let isa = Isa::if_supported(kind).expect("int8_paths checked it");
            matmul(isa, &layer, &padded, n, &mut v).unwrap();
            assert_eq!(v, y, "{kind:?} {i}x{o} n={n}");
        }
    }

    #[test]
    fn every_path_matches_the_reference_matmul_exactly() {
        let kinds = int8_paths();
        for (i, o, n) in [
            (7, 256, 16),
            (6, 33, 5),
            (130, 17, 9),
            (512, 512, 32),
            (2, 1, 1),
            (67, 64, 13),
            (67, 64, 20),
            (260, 40, 45),
        ] {
            let act: Vec<u8> = (0..n * i)
                .map(|k| ((val(k, 2) + 1.0) * 127.5) as u8)
                .collect();
            for weight_max in [127.0, 64.0] {
                let weight: Vec<i8> = (0..i * o).map(|k| (val(k, 1) * weight_max) as i8).collect();
                check_matmul(&kinds, &weight, i, o, &act, n);
            }
        }
        // Extremes, where a u8 x i8 pair sum in i16 would saturate: pairs of
        // inputs of one sign, (127, 127) and (-127, -127), against (255, 255)
        // and (0, 0): 2 x 255 x 127 > i16::MAX. Narrow layers' extremes,
        // +-64 against 255, are the largest pair sums that fit.
        let (i, o, n) = (64, 32, 4);
        let act: Vec<u8> = (0..n * i).map(|k| [255, 255, 0, 0][k % i % 4]).collect();
        for end in [127, 64] {
            let weight: Vec<i8> = (0..i * o).map(|k| [end, -end][(k / o / 2) % 2]).collect();
            check_matmul(&kinds, &weight, i, o, &act, n);
        }
    }

    /// An int8 weight or activation: anywhere on the grid up to `end`, or
    /// at its ends (where the AVX2 path's pair sums would saturate if it
    /// took them naively).
    fn grid_i8(end: i8) -> impl proptest::strategy::Strategy<Value = i8> {
        use proptest::prelude::*;
        prop_oneof![3 => -end..=end, 1 => prop_oneof![Just(-end), Just(end), Just(0)]]
    }

    fn grid_u8() -> impl proptest::strategy::Strategy<Value = u8> {
        use proptest::prelude::*;
        prop_oneof![3 => any::<u8>(), 1 => prop_oneof![Just(0u8), Just(255), Just(ACT_ZERO_POINT)]]
    }

    proptest::proptest! {
        #![proptest_config(proptest::test_runner::Config::with_cases(64))]
        #[test]
        fn every_path_matches_the_reference_matmul_on_random_shapes(
            (i, o, n, weight, act) in (1usize..=300, 1usize..=300, 0usize..=40, proptest::bool::ANY).prop_flat_map(|(i, o, n, narrow)| {
                use proptest::prelude::*;
                (
                    Just(i),
                    Just(o),
                    Just(n),
                    proptest::collection::vec(grid_i8(if narrow { 64 } else { 127 }), i * o),
                    proptest::collection::vec(grid_u8(), n * i),
                )
            })
        ) {
            check_matmul(&int8_paths(), &weight, i, o, &act, n);
        }
    }

    #[test]
    fn every_supported_path_computes_the_same_bits() {
        let spec = NetSpec::new(67, &[512, 512, 512], 8).unwrap();
        let params: Vec<f32> = (0..spec.param_count()).map(|k| val(k, 3) * 0.08).collect();
        for weight_max in [WEIGHT_MAX, NARROW_WEIGHT_MAX] {
            let int8 = int8_layers(&spec, &params, weight_max);
            let scales = [0.02f32, 0.03, 0.035, 0.04];
            let packed = PackedNet::new(&spec, &params, &int8, &scales).unwrap();
            let net = packed.view().unwrap();
            let narrow = weight_max == NARROW_WEIGHT_MAX;
            assert!(net.layers().iter().all(|l| l.narrow == narrow));
            let n = 32;
            let input: Vec<f32> = (0..n * 67).map(|k| val(k, 4) * 2.0).collect();
            let sw = net.scratch_width();
            let run = |isa: Isa| {
                let (mut out, mut act, mut y) = (
                    std::vec![0f32; n * 8],
                    std::vec![0u8; n * sw],
                    std::vec![0f32; n * sw],
                );
                forward(isa, &net, &input, n, &mut out, &mut act, &mut y).unwrap();
                out
            };
            let base = run(Isa::portable());
            assert!(base.iter().all(|v| v.is_finite()) && base.iter().any(|v| *v != 0.0));
            for kind in IsaKind::ALL {
                match Isa::if_supported(kind) {
                    Some(isa) => {
                        assert_eq!(run(isa), base, "{kind:?} weights within {weight_max}");
                        dpx_host::paths::ran("edge int8 network", kind.name());
                    }
                    None => dpx_host::paths::skipped("edge int8 network", kind.name()),
                }
            }
        }
    }

    #[test]
    fn a_network_that_does_not_chain_is_refused() {
        let spec = NetSpec::new(6, &[16], 1).unwrap();
        let params = std::vec![0.1f32; spec.param_count()];
        let int8 = int8_layers(&spec, &params, WEIGHT_MAX);
        assert!(PackedNet::new(&spec, &params, &int8[..1], &[1.0]).is_err());
        assert!(PackedNet::new(&spec, &params, &int8, &[1.0, f32::NAN]).is_err());
        assert!(PackedNet::new(&spec, &params[1..], &int8, &[1.0, 1.0]).is_err());
        let mut first_smoothed = int8.clone();
        first_smoothed[0].smooth = std::vec![1.0; 6];
        assert!(PackedNet::new(&spec, &params, &first_smoothed, &[1.0, 1.0]).is_err());
        let mut zero_factor = int8.clone();
        zero_factor[1].smooth[3] = 0.0;
        assert!(PackedNet::new(&spec, &params, &zero_factor, &[1.0, 1.0]).is_err());
        assert!(PackedNet::new(&spec, &params, &int8, &[1.0, 1.0]).is_ok());
    }

    #[test]
    fn a_weight_off_the_symmetric_grid_is_refused() {
        let spec = NetSpec::new(6, &[16], 1).unwrap();
        let params = std::vec![0.1f32; spec.param_count()];
        let int8 = int8_layers(&spec, &params, WEIGHT_MAX);
        let mut min = int8.clone();
        min[1].weight[5] = i8::MIN;
        let mut bad_scale = int8.clone();
        bad_scale[0].scale[2] = f32::NAN;
        for bad in [min, bad_scale] {
            let err = PackedNet::new(&spec, &params, &bad, &[1.0, 1.0]).err();
            assert_eq!(err, Some(KernelError::Int8Range));
        }
        let mut edge = int8.clone();
        edge[1].weight[5] = -127;
        assert!(PackedNet::new(&spec, &params, &edge, &[1.0, 1.0]).is_ok());
    }

    #[test]
    fn a_layer_is_narrow_only_if_every_weight_is_within_64() {
        let spec = NetSpec::new(6, &[16], 1).unwrap();
        let params = std::vec![0.1f32; spec.param_count()];
        let mut int8 = int8_layers(&spec, &params, NARROW_WEIGHT_MAX);
        int8[1].weight[3] = -64;
        int8[0].weight[7] = 65;
        let packed = PackedNet::new(&spec, &params, &int8, &[1.0, 1.0]).unwrap();
        let net = packed.view().unwrap();
        assert_eq!(
            net.layers().iter().map(|l| l.narrow).collect::<Vec<_>>(),
            [false, true]
        );
        // A layer that claims to be narrow and is not is refused.
        let mut layers = net.layers().to_vec();
        layers[0].narrow = true;
        assert_eq!(QNet::new(&layers, 1e-5).err(), Some(KernelError::Params));
    }
}
