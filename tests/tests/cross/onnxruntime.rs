//! The exported ONNX graphs run in onnxruntime (Python, the version
//! scripts/requirements.txt pins), and compute what the native kernels
//! compute: the int8 graphs to the bit, the f32 ones to float rounding.

use dpx_edge::bundle::Bundle;
use dpx_edge::bundle::EdgeBackend;
use dpx_edge::kernel::Isa;
use dpx_shared::manifest::FileRole;
use dpx_tests::random_bundle;
use std::path::Path;
use std::process::Command;

/// `rows` rows of `x` through `model` in onnxruntime.
fn onnxruntime(model: &Path, x: &[f32], rows: usize, dir: &Path) -> Vec<f32> {
    let (input, output) = (dir.join("x.f32"), dir.join("y.f32"));
    let bytes: Vec<u8> = x.iter().flat_map(|v| v.to_le_bytes()).collect();
    std::fs::write(&input, bytes).unwrap();
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("../scripts/ort_run.py");
    let out = Command::new(dpx_tests::python())
        .arg(&script)
        .args([model, &input, &output])
        .args(["--rows", &rows.to_string()])
        .output()
        .expect("python runs");
    assert!(
        out.status.success(),
        "onnxruntime on {} failed (pip install -r scripts/requirements.txt?): {}",
        model.display(),
        String::from_utf8_lossy(&out.stderr)
    );
    std::fs::read(&output)
        .unwrap()
        .chunks_exact(4)
        .map(|b| f32::from_le_bytes(b.try_into().unwrap()))
        .collect()
}

fn max_diff(a: &[f32], b: &[f32]) -> f32 {
    assert_eq!(a.len(), b.len());
    a.iter()
        .zip(b)
        .map(|(u, v)| (u - v).abs())
        .fold(0.0, f32::max)
}

#[test]
fn onnxruntime_runs_every_graph_as_the_native_kernels_do() {
    let dir = tempfile::tempdir().unwrap();
    random_bundle(dir.path(), &[64, 64], 5).unwrap();
    let b = Bundle::load(dir.path()).unwrap();
    let n = 64;
    let row = |k: usize, w: usize| ((k * 37 + w * 11) % 41) as f32 / 20.0 - 1.0;
    let px: Vec<f32> = (0..n * 7).map(|k| row(k, 7)).collect();
    let cx: Vec<f32> = (0..n * 6).map(|k| row(k, 6)).collect();
    for (backend, proposer, critic, tol) in [
        (
            EdgeBackend::NativeInt8,
            FileRole::ProposerInt8Onnx,
            FileRole::CriticInt8Onnx,
            0.0,
        ),
        (
            EdgeBackend::NativeF32,
            FileRole::ProposerOnnx,
            FileRole::CriticOnnx,
            1e-5,
        ),
    ] {
        let mut native = backend.build(&b, Isa::detect()).unwrap();
        let mut v = vec![0f32; n * 2];
        native.velocity(&px, n, &mut v).unwrap();
        let mut q = vec![0f32; n * 2];
        native.critic(&cx, n, &mut q).unwrap();
        let ort_v = onnxruntime(&b.onnx(proposer).unwrap().0, &px, n, dir.path());
        let ort_q = onnxruntime(&b.onnx(critic).unwrap().0, &cx, n, dir.path());
        let (dv, dq) = (max_diff(&v, &ort_v), max_diff(&q, &ort_q));
        eprintln!("{}: velocity {dv:e}, q {dq:e}", backend.name());
        assert!(dv <= tol && dq <= tol, "{}: {dv} {dq}", backend.name());
        assert!(v.iter().any(|x| *x != 0.0) && q.iter().any(|x| *x != 0.0));
    }
}
