//! The portable bf16 matmul: the definition the AMX kernel is tested
//! against, and the path of CPUs without bf16 instructions.

use super::Packed;
use crate::bf16::from_bf16;

/// `c = a b` on packed operands, f32 products and sums (bounds checked by
/// [`super::bf16`]).
pub fn matmul(m: usize, n: usize, p: Packed<'_>, c: &mut [f32], ldc: usize) {
    for i in 0..m {
        let acc = &mut c[i * ldc..i * ldc + n];
        acc.fill(0.0);
        let a = &p.a[i * p.lda..i * p.lda + p.kp];
        for (q, pair) in a.chunks_exact(2).enumerate() {
            let (a0, a1) = (from_bf16(pair[0]), from_bf16(pair[1]));
            if a0 == 0.0 && a1 == 0.0 {
                continue;
            }
            let b = &p.b[q * p.np * 2..q * p.np * 2 + 2 * n];
            for (s, bb) in acc.iter_mut().zip(b.chunks_exact(2)) {
                *s += a0 * from_bf16(bb[0]) + a1 * from_bf16(bb[1]);
            }
        }
    }
}
