//! The portable bf16 matmul: the definition the AMX kernel is tested
//! against, and the path of CPUs without bf16 instructions.

use super::Packed;
use crate::bf16::unpair;

/// `c = a b` on packed operands, f32 products and sums (bounds checked by
/// [`super::bf16`]).
pub fn matmul(m: usize, n: usize, p: Packed<'_>, c: &mut [f32], ldc: usize) {
    for i in 0..m {
        let acc = &mut c[i * ldc..i * ldc + n];
        acc.fill(0.0);
        for (q, &pa) in p.a[i * p.lda..i * p.lda + p.kp / 2].iter().enumerate() {
            let (a0, a1) = unpair(pa);
            if a0 == 0.0 && a1 == 0.0 {
                continue;
            }
            for (s, &pb) in acc.iter_mut().zip(&p.b[q * p.np..q * p.np + n]) {
                let (b0, b1) = unpair(pb);
                *s += a0 * b0 + a1 * b1;
            }
        }
    }
}
