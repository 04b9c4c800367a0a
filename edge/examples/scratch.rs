use dpx_edge::kernel::int8::{forward, PackedNet};
use dpx_edge::kernel::{Isa, IsaKind};
use dpx_edge::quant::*;
use dpx_shared::weights::Int8Layer;
use dpx_shared::NetSpec;
fn main() {
    ln_bench();
    let spec = NetSpec::new(67, &[512, 512, 512], 8).unwrap();
    let params: Vec<f32> = (0..spec.param_count()).map(|k| ((k * 7919 % 1000) as f32 / 500.0 - 1.0) * 0.05).collect();
    let int8: Vec<Int8Layer> = spec.layers().map(|s| {
        let w = &params[s.offset..s.offset + s.input * s.output];
        let scale: Vec<f32> = (0..s.output).map(|o| weight_scale((0..s.input).map(|i| w[i * s.output + o].abs()).fold(0.0, f32::max))).collect();
        Int8Layer { weight: (0..w.len()).map(|k| quantize_weight(w[k], scale[k % s.output])).collect(), scale }
    }).collect();
    let p = PackedNet::new(&spec, &params, &int8, &[0.02, 0.03, 0.03, 0.03]).unwrap();
    let net = p.view().unwrap();
    let n = 32;
    let input: Vec<f32> = (0..n * 67).map(|k| (k % 13) as f32 / 6.0 - 1.0).collect();
    let (mut out, mut act, mut y) = (vec![0f32; n * 8], vec![0u8; n * 1024], vec![0f32; n * 1024]);
    for kind in [IsaKind::Avx512Vnni] {
        let isa = Isa::if_supported(kind).unwrap();
        let t = std::time::Instant::now();
        let reps = 20000;
        for _ in 0..reps { forward(isa, &net, &input, n, &mut out, &mut act, &mut y).unwrap(); }
        println!("{kind:?}: {:.1} us per forward", t.elapsed().as_secs_f64() * 1e6 / reps as f64);
    }
}
#[allow(dead_code)]
#[target_feature(enable = "avx512f,avx512bw,avx512vnni,avx2,fma")]
unsafe fn ln_only(y: &mut [f32], act: &mut [u8], g: &[f32], b: &[f32]) {
    for r in 0..32 {
        let row = &mut y[r * 512..(r + 1) * 512];
        dpx_edge::kernel::act::gelu_layer_norm_row(row, g, b, 1e-6);
        dpx_edge::kernel::int8::quantize_row(row, 30.0, &mut act[r * 512..(r + 1) * 512]);
    }
}
#[allow(dead_code)]
#[target_feature(enable = "avx512f,avx512bw,avx512vnni,avx2,fma")]
unsafe fn gelu_only(y: &mut [f32]) {
    for v in y.iter_mut() { *v = dpx_edge::kernel::act::gelu(*v); }
}
pub fn ln_bench() {
    let mut y: Vec<f32> = (0..32 * 512).map(|k| (k % 17) as f32 / 8.0 - 1.0).collect();
    let mut act = vec![0u8; 32 * 512];
    let g = vec![1.0f32; 512];
    let b = vec![0.0f32; 512];
    let t = std::time::Instant::now();
    for _ in 0..20000 { unsafe { ln_only(&mut y, &mut act, &g, &b) }; }
    println!("ln+quant 32x512: {:.2} us", t.elapsed().as_secs_f64() * 1e6 / 20000.0);
    let t = std::time::Instant::now();
    for _ in 0..20000 { unsafe { gelu_only(&mut y) }; }
    println!("gelu 32x512: {:.2} us", t.elapsed().as_secs_f64() * 1e6 / 20000.0);
}
