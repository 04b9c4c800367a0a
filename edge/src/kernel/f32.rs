//! The native f32 MLP: Linear -> exact GELU -> LayerNorm per hidden layer,
//! plain Linear last, on parameters [`pack_into`] put in the kernels' panel
//! layout once at load. [`linear`] is portable Rust that the compiler
//! vectorizes, `x86_f32` overrides it with AVX2 or AVX-512 FMA and `aarch64`
//! with NEON FMA, and [`linear_reference`] is the plain definition, on the
//! flat layout that [`dpx_shared::NetSpec`] documents, that all are tested
//! against.

use super::act::gelu_layer_norm;
#[cfg(any(target_arch = "x86_64", target_arch = "aarch64"))]
use super::IsaKind;
use super::{Isa, KernelError};
use dpx_shared::manifest::{LayerShape, NetSpec};

/// Most rows of one register tile of [`linear`]; its columns are one panel.
/// Two rows of a 16-wide panel are 8 accumulators of 4 lanes, which with
/// the panel row and the broadcast input fit x86-64's 16 SSE registers;
/// more rows spill accumulators to the stack, so that every add of the
/// inner loop goes through memory.
const TILE_ROWS: usize = 2;

/// `y[r] = x[r] @ W + b` for `n` rows, `params` in the panel layout.
///
/// Works on output tiles of up to 2 rows, one weight panel wide, whose
/// accumulators stay in registers while the inner loop walks the input
/// dimension, so each weight row is loaded once per tile instead of once
/// per row.
pub fn linear(layer: &LayerShape, params: &[f32], x: &[f32], n: usize, y: &mut [f32]) {
    let (iw, ow) = (layer.input, layer.output);
    let (w, b) = (&params[layer.weights()], &params[layer.bias()]);
    let x = &x[..n * iw];
    let y = &mut y[..n * ow];
    for o in (0..ow).step_by(PANEL) {
        let (start, cols) = panel(iw, ow, o);
        let p = &w[start..start + iw * cols];
        let mut r = 0;
        while r < n {
            let rows = (n - r).min(TILE_ROWS);
            match (rows, cols == PANEL) {
                (2, true) => tile::<2>(p, b, x, y, iw, ow, r, o),
                (_, true) => tile::<1>(p, b, x, y, iw, ow, r, o),
                (_, false) => edge_tile(p, b, x, y, iw, ow, r, o, rows, cols),
            }
            r += rows;
        }
    }
}

/// A full tile of panel `p` with compile-time bounds, so the accumulators
/// live in registers.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn tile<const R: usize>(
    p: &[f32],
    b: &[f32],
    x: &[f32],
    y: &mut [f32],
    iw: usize,
    ow: usize,
    r: usize,
    o: usize,
) {
    let mut acc = [[0f32; PANEL]; R];
    for (i, wr) in p.chunks_exact(PANEL).enumerate() {
        let wr: &[f32; PANEL] = wr.try_into().expect("a panel row is PANEL wide");
        for (rr, acc_row) in acc.iter_mut().enumerate() {
            let a = x[(r + rr) * iw + i];
            for c in 0..PANEL {
                acc_row[c] += a * wr[c];
            }
        }
    }
    for (rr, acc_row) in acc.iter().enumerate() {
        let yr = &mut y[(r + rr) * ow + o..(r + rr) * ow + o + PANEL];
        for c in 0..PANEL {
            yr[c] = acc_row[c] + b[o + c];
        }
    }
}

/// The ragged border of the output (`cols` columns of panel `p`), with the
/// same summation order as [`tile`].
#[allow(clippy::too_many_arguments)]
fn edge_tile(
    p: &[f32],
    b: &[f32],
    x: &[f32],
    y: &mut [f32],
    iw: usize,
    ow: usize,
    r: usize,
    o: usize,
    rows: usize,
    cols: usize,
) {
    for rr in r..r + rows {
        for c in 0..cols {
            let mut acc = 0f32;
            for i in 0..iw {
                acc += x[rr * iw + i] * p[i * cols + c];
            }
            y[rr * ow + o + c] = acc + b[o + c];
        }
    }
}

/// The plain definition, kept beside the tiled kernel for tests to compare against.
pub fn linear_reference(layer: &LayerShape, params: &[f32], x: &[f32], n: usize, y: &mut [f32]) {
    let (iw, ow) = (layer.input, layer.output);
    let (w, b) = (&params[layer.weights()], &params[layer.bias()]);
    for r in 0..n {
        for c in 0..ow {
            let mut acc = 0f64;
            for i in 0..iw {
                acc += x[r * iw + i] as f64 * w[i * ow + c] as f64;
            }
            y[r * ow + c] = (acc + b[c] as f64) as f32;
        }
    }
}

/// Columns of one weight panel of the packed layout.
pub const PANEL: usize = 16;

/// Where the panel of columns `c0..` starts in a layer's packed weight, and
/// how many columns it has (`PANEL`, fewer in a ragged last panel).
///
/// The packed layout is [`NetSpec`]'s flat one with each layer's `[input]
/// [output]` weight cut into panels of [`PANEL`] columns, each stored `[input]
/// [panel columns]`: a kernel's tile walks one panel front to back instead
/// of reading 64 bytes per weight row at a stride of the whole row, which
/// the hardware prefetchers follow far better (the latency page has the
/// AVX2 path's time against the core's floor). Every other range (bias,
/// LayerNorm) is where the flat layout has it, and the length is the same.
#[inline(always)]
pub(crate) fn panel(input: usize, output: usize, c0: usize) -> (usize, usize) {
    (c0 * input, (output - c0).min(PANEL))
}

/// A network's parameters in the panel layout, borrowed; made only by
/// [`pack_into`], so a flat vector cannot reach the kernels by mistake.
#[derive(Debug, Clone, Copy)]
pub struct PackedParams<'p>(&'p [f32]);

impl<'p> PackedParams<'p> {
    /// The packed values.
    pub fn as_slice(&self) -> &'p [f32] {
        self.0
    }
}

/// Writes `params` (flat layout, `spec.param_count()` values) into `out` (as
/// long) in the panel layout the kernels read.
pub fn pack_into<'o>(
    spec: &NetSpec,
    params: &[f32],
    out: &'o mut [f32],
) -> Result<PackedParams<'o>, KernelError> {
    if params.len() != spec.param_count() || out.len() != params.len() {
        return Err(KernelError::Params);
    }
    out.copy_from_slice(params);
    for l in spec.layers() {
        let (src, dst) = (&params[l.weights()], &mut out[l.weights()]);
        for c0 in (0..l.output).step_by(PANEL) {
            let (start, cols) = panel(l.input, l.output, c0);
            for (i, row) in dst[start..start + l.input * cols]
                .chunks_exact_mut(cols)
                .enumerate()
            {
                row.copy_from_slice(&src[i * l.output + c0..][..cols]);
            }
        }
    }
    Ok(PackedParams(out))
}

#[cfg(feature = "std")]
pub use owned::PackedParamsBuf;

#[cfg(feature = "std")]
mod owned {
    use super::{pack_into, KernelError, PackedParams};
    use dpx_shared::NetSpec;
    use std::vec::Vec;

    /// A network's parameters packed into storage of their own, once at
    /// bundle load ([`pack_into`] on allocated storage).
    #[derive(Debug, Clone)]
    pub struct PackedParamsBuf(Vec<f32>);

    impl PackedParamsBuf {
        /// Packs `params` (flat layout) for `spec`.
        pub fn new(spec: &NetSpec, params: &[f32]) -> Result<Self, KernelError> {
            let mut out = std::vec![0.0; params.len()];
            pack_into(spec, params, &mut out)?;
            Ok(Self(out))
        }

        /// The borrowed view the kernels run on.
        pub fn view(&self) -> PackedParams<'_> {
            PackedParams(&self.0)
        }
    }
}

/// Runs the whole network (its parameters packed) on `n` rows of `input`,
/// writing `n * output` values to `out`, on `isa`'s matmul (the AVX2 path: AVX2 + FMA; the AVX-512 VNNI
/// and AMX paths: AVX-512 F). `a` and `b` are scratch of at least
/// `n * max hidden width` each; hidden activations ping-pong between them.
#[allow(clippy::too_many_arguments)]
pub fn mlp_forward(
    isa: Isa,
    spec: &NetSpec,
    params: PackedParams,
    input: &[f32],
    n: usize,
    out: &mut [f32],
    a: &mut [f32],
    b: &mut [f32],
) {
    let params = params.as_slice();
    match isa.kind() {
        // SAFETY: an `Isa` of these kinds exists only where the CPU has
        // their features (AVX2 and FMA on every one, see `Isa::if_supported`).
        #[cfg(target_arch = "x86_64")]
        IsaKind::Avx2 | IsaKind::AvxVnni => unsafe {
            super::x86_f32::forward_avx2(spec, params, input, n, out, a, b)
        },
        #[cfg(target_arch = "x86_64")]
        IsaKind::Avx512Vnni | IsaKind::Amx => unsafe {
            super::x86_f32::forward_avx512(spec, params, input, n, out, a, b)
        },
        #[cfg(target_arch = "aarch64")]
        IsaKind::Neon | IsaKind::Dotprod | IsaKind::I8mm => {
            super::aarch64::forward_neon(spec, params, input, n, out, a, b)
        }
        _ => forward_with(linear, spec, params, input, n, out, a, b),
    }
}

/// One layer of a packed network, `y[r] = x[r] @ W + b` on `n` rows, on
/// `isa`'s matmul (as [`mlp_forward`] picks it) and nothing else: the part
/// of a forward pass that the multiply-add floor stands for, which
/// benchmarks time alone and the tests hold every path to.
pub fn linear_on(
    isa: Isa,
    layer: &LayerShape,
    params: PackedParams,
    x: &[f32],
    n: usize,
    y: &mut [f32],
) -> Result<(), KernelError> {
    let p = params.as_slice();
    let end = layer.weights().end.max(layer.bias().end);
    if p.len() < end || x.len() < n * layer.input || y.len() < n * layer.output {
        return Err(KernelError::Capacity);
    }
    match isa.kind() {
        // SAFETY: as in `mlp_forward`; the lengths were checked above.
        #[cfg(target_arch = "x86_64")]
        IsaKind::Avx2 | IsaKind::AvxVnni => unsafe {
            super::x86_f32::linear_avx2(layer, p, x, n, y)
        },
        #[cfg(target_arch = "x86_64")]
        IsaKind::Avx512Vnni | IsaKind::Amx => unsafe {
            super::x86_f32::linear_avx512(layer, p, x, n, y)
        },
        #[cfg(target_arch = "aarch64")]
        IsaKind::Neon | IsaKind::Dotprod | IsaKind::I8mm => {
            super::aarch64::linear_neon(layer, p, x, n, y)
        }
        _ => linear(layer, p, x, n, y),
    }
    Ok(())
}

/// The layer loop, generic over the matmul so that each ISA path inlines its
/// own and compiles GELU and LayerNorm with its target features.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
pub(crate) fn forward_with(
    linear: impl Fn(&LayerShape, &[f32], &[f32], usize, &mut [f32]),
    spec: &NetSpec,
    params: &[f32],
    input: &[f32],
    n: usize,
    out: &mut [f32],
    a: &mut [f32],
    b: &mut [f32],
) {
    let (mut src, mut dst) = (a, b);
    let mut first = true;
    for layer in spec.layers() {
        let x: &[f32] = if first {
            &input[..n * layer.input]
        } else {
            &src[..n * layer.input]
        };
        if layer.hidden {
            let y = &mut dst[..n * layer.output];
            linear(&layer, params, x, n, y);
            gelu_layer_norm(
                y,
                layer.output,
                &params[layer.gamma()],
                &params[layer.beta()],
                spec.layer_norm_eps,
            );
            core::mem::swap(&mut src, &mut dst);
        } else {
            linear(&layer, params, x, n, &mut out[..n * layer.output]);
        }
        first = false;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kernel::IsaKind;
    use dpx_shared::NetSpec;
    use proptest::strategy::Strategy;

    /// Deterministic values in [-1, 1).
    fn values(n: usize, mul: usize, m: usize) -> std::vec::Vec<f32> {
        (0..n)
            .map(|k| (k * mul % m) as f32 / (m / 2) as f32 - 1.0)
            .collect()
    }

    /// The f32 matmul path of every kind this CPU has, by name, one per
    /// distinct matmul; records which ran and which it has not
    /// ([`dpx_host::paths`]).
    fn linears() -> std::vec::Vec<(&'static str, Isa)> {
        const KERNEL: &str = "edge f32 matmul";
        #[cfg(target_arch = "x86_64")]
        let simd = [("avx2", IsaKind::Avx2), ("avx512", IsaKind::Avx512Vnni)];
        #[cfg(target_arch = "aarch64")]
        let simd = [("neon", IsaKind::Neon)];
        #[cfg(not(any(target_arch = "x86_64", target_arch = "aarch64")))]
        let simd: [(&str, IsaKind); 0] = [];
        let mut paths = std::vec![("portable", Isa::portable())];
        for (name, kind) in simd {
            match Isa::if_supported(kind) {
                Some(isa) => paths.push((name, isa)),
                None => dpx_host::paths::skipped(KERNEL, name),
            }
        }
        for (name, _) in &paths {
            dpx_host::paths::ran(KERNEL, name);
        }
        paths
    }

    #[test]
    fn every_linear_path_matches_the_reference_on_ragged_shapes() {
        for (i, o, n) in [
            (7, 256, 16),
            (6, 33, 5),
            (3, 16, 4),
            (130, 17, 9),
            (2, 2, 1),
            (512, 8, 32),
            (66, 512, 13),
            (512, 1, 7),
            (1, 24, 6),
            (4, 20, 0),
        ] {
            let spec = NetSpec::new(i, &[], o).unwrap();
            let layer = spec.layers().next().unwrap();
            let params = values(spec.param_count(), 7919, 1000);
            let packed = PackedParamsBuf::new(&spec, &params).unwrap();
            let x = values(n * i, 104_729, 997);
            let mut r = std::vec![0f32; n * o];
            linear_reference(&layer, &params, &x, n, &mut r);
            for (name, isa) in linears() {
                // One guard value past the output, which no path may touch.
                let mut y = std::vec![f32::NAN; n * o + 1];
                linear_on(isa, &layer, packed.view(), &x, n, &mut y).unwrap();
                assert!(
                    y[n * o].is_nan(),
                    "{name} {i}x{o} n={n} wrote past its output"
                );
                for (a, b) in y.iter().zip(&r) {
                    assert!(
                        (a - b).abs() <= 1e-5 * (1.0 + b.abs()) * (i as f32).sqrt(),
                        "{name} {i}x{o} n={n}: {a} vs {b}"
                    );
                }
            }
        }
    }

    /// An f32 of any magnitude the kernels may meet: ordinary, large (whose
    /// products still fit f32), subnormal, signed zeros.
    fn any_finite() -> impl proptest::strategy::Strategy<Value = f32> {
        use proptest::prelude::*;
        prop_oneof![
            6 => -1.0f32..1.0,
            1 => -1e15f32..1e15,
            1 => prop_oneof![Just(1e-40f32), Just(-1e-42), Just(f32::MIN_POSITIVE)],
            1 => prop_oneof![Just(0.0f32), Just(-0.0)],
        ]
    }

    /// An input value: [`any_finite`], now and then NaN or an infinity.
    fn any_input() -> impl proptest::strategy::Strategy<Value = f32> {
        use proptest::prelude::*;
        prop_oneof![
            40 => any_finite(),
            1 => prop_oneof![Just(f32::NAN), Just(f32::INFINITY), Just(f32::NEG_INFINITY)],
        ]
    }

    proptest::proptest! {
        #![proptest_config(proptest::test_runner::Config::with_cases(64))]
        /// Each output against the reference within the rounding bound of a
        /// sum of `i + 1` terms in any order (FMA or not); NaN and infinities
        /// wherever the reference has them, whatever the order.
        #[test]
        fn every_linear_path_matches_the_reference_on_random_shapes_and_values(
            (i, o, n, params, x) in (1usize..=300, 1usize..=300, 0usize..=40).prop_flat_map(|(i, o, n)| {
                use proptest::prelude::*;
                (
                    Just(i),
                    Just(o),
                    Just(n),
                    proptest::collection::vec(any_finite(), (i + 1) * o),
                    proptest::collection::vec(any_input(), n * i),
                )
            })
        ) {
            let spec = NetSpec::new(i, &[], o).unwrap();
            let layer = spec.layers().next().unwrap();
            let mut r = std::vec![0f32; n * o];
            linear_reference(&layer, &params, &x, n, &mut r);
            let (w, b) = (&params[layer.weights()], &params[layer.bias()]);
            let packed = PackedParamsBuf::new(&spec, &params).unwrap();
            for (name, isa) in linears() {
                let mut y = std::vec![f32::NAN; n * o + 1];
                linear_on(isa, &layer, packed.view(), &x, n, &mut y).unwrap();
                proptest::prop_assert!(y[n * o].is_nan(), "{} wrote past its output", name);
                for row in 0..n {
                    for c in 0..o {
                        let (a, want) = (y[row * o + c], r[row * o + c]);
                        if !want.is_finite() {
                            proptest::prop_assert!(
                                a == want || (a.is_nan() && want.is_nan()),
                                "{} {}x{} n={} at {},{}: {} vs {}", name, i, o, n, row, c, a, want
                            );
                            continue;
                        }
                        let mass: f64 = (0..i)
                            .map(|k| (x[row * i + k] as f64 * w[k * o + c] as f64).abs())
                            .sum::<f64>()
                            + (b[c] as f64).abs();
                        let bound = 2.0 * f32::EPSILON as f64 * (i + 1) as f64 * mass + 1e-37;
                        proptest::prop_assert!(
                            ((a as f64) - (want as f64)).abs() <= bound,
                            "{} {}x{} n={} at {},{}: {} vs {} (bound {})", name, i, o, n, row, c, a, want, bound
                        );
                    }
                }
            }
        }
    }

    #[test]
    fn packing_moves_each_weight_to_its_panel_and_nothing_else() {
        let spec = NetSpec::new(5, &[37], 3).unwrap();
        let params: std::vec::Vec<f32> = (0..spec.param_count()).map(|k| k as f32).collect();
        let mut out = std::vec![0.0; params.len()];
        let packed = pack_into(&spec, &params, &mut out).unwrap().as_slice();
        for l in spec.layers() {
            for i in 0..l.input {
                for c in 0..l.output {
                    let (start, cols) = panel(l.input, l.output, c / PANEL * PANEL);
                    let at = l.offset + start + i * cols + c % PANEL;
                    assert_eq!(packed[at], params[l.offset + i * l.output + c], "{i},{c}");
                }
            }
            for r in [l.bias(), l.gamma(), l.beta()] {
                assert_eq!(packed[r.clone()], params[r]);
            }
        }
        let mut sorted = packed.to_vec();
        sorted.sort_by(f32::total_cmp);
        assert_eq!(sorted, params, "a permutation");
        let mut short = std::vec![0.0; params.len() - 1];
        assert_eq!(
            pack_into(&spec, &params, &mut short).err(),
            Some(KernelError::Params)
        );
        assert_eq!(
            pack_into(&spec, &params[1..], &mut out).err(),
            Some(KernelError::Params)
        );
    }

    #[test]
    fn every_path_runs_the_same_network() {
        let spec = NetSpec::new(29 + 29 + 8, &[512, 512, 512], 1).unwrap();
        let params = values(spec.param_count(), 7919, 1000)
            .iter()
            .map(|v| v * 0.1)
            .collect::<std::vec::Vec<f32>>();
        let packed = PackedParamsBuf::new(&spec, &params).unwrap();
        let n: usize = 32;
        let x = values(n * spec.input as usize, 104_729, 997);
        let run = |isa: Isa| {
            let (mut a, mut b) = (std::vec![0f32; n * 512], std::vec![0f32; n * 512]);
            let mut out = std::vec![0f32; n];
            mlp_forward(isa, &spec, packed.view(), &x, n, &mut out, &mut a, &mut b);
            out
        };
        let base = run(Isa::portable());
        assert!(base.iter().all(|v| v.is_finite()) && base.iter().any(|v| *v != 0.0));
        for kind in IsaKind::ALL {
            match Isa::if_supported(kind) {
                Some(isa) => {
                    for (a, b) in run(isa).iter().zip(&base) {
                        assert!(
                            (a - b).abs() <= 1e-4 * (1.0 + b.abs()),
                            "{kind:?}: {a} vs {b}"
                        );
                    }
                    dpx_host::paths::ran("edge f32 network", kind.name());
                }
                None => dpx_host::paths::skipped("edge f32 network", kind.name()),
            }
        }
    }
}
