//! The candidate-noise generator: host and edge draw the *same* N starting
//! noises for a decision, so parity tests can compare the chosen index, not
//! only statistics.
//!
//! Counter-based use of ChaCha8 (`rand_chacha`): the bundle's seed picks the
//! key, the request's `noise_key` picks the stream, so any decision can be
//! reproduced on its own, in any order, on any side. Normals come from
//! Box-Muller in `libm` single precision, which is software and therefore
//! bit-identical on every target.

use rand_chacha::rand_core::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Word offset at which the random-selection index is drawn, far past any
/// candidate noise, so that the pick does not depend on how many normals were drawn.
const PICK_WORD_POS: u128 = 1 << 64;

/// Seeded generator of candidate noise and random picks.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct CandidateNoise {
    seed: u64,
}

impl CandidateNoise {
    /// A generator for a bundle's noise seed.
    pub const fn new(seed: u64) -> Self {
        Self { seed }
    }

    fn stream(&self, key: u64) -> ChaCha8Rng {
        let mut rng = ChaCha8Rng::seed_from_u64(self.seed);
        rng.set_stream(key);
        rng
    }

    /// Fills `out` with standard normals for decision `key`
    /// (candidate-major: candidate i owns `out[i*A..(i+1)*A]`).
    /// The first values do not depend on `out.len()`.
    pub fn fill_normal(&self, key: u64, out: &mut [f32]) {
        let mut rng = self.stream(key);
        for pair in out.chunks_mut(2) {
            // u1 in (0, 1] so that ln(u1) is finite; 24 bits fill an f32 mantissa.
            let u1 = ((rng.next_u32() >> 8) + 1) as f32 * (1.0 / 16_777_216.0);
            let u2 = (rng.next_u32() >> 8) as f32 * (1.0 / 16_777_216.0);
            let r = libm::sqrtf(-2.0 * libm::logf(u1));
            let theta = 2.0 * core::f32::consts::PI * u2;
            pair[0] = r * libm::cosf(theta);
            if let Some(second) = pair.get_mut(1) {
                *second = r * libm::sinf(theta);
            }
        }
    }

    /// A uniform index in `0..n` for the random-selection control of decision `key`.
    pub fn random_index(&self, key: u64, n: usize) -> usize {
        if n <= 1 {
            return 0;
        }
        let mut rng = self.stream(key);
        rng.set_word_pos(PICK_WORD_POS);
        // Multiply-shift: bias is below 2^-32 * n, irrelevant for n <= 2^16.
        (((rng.next_u64() >> 32) * n as u64) >> 32) as usize
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn same_key_same_noise_and_prefix_stable() {
        let g = CandidateNoise::new(7);
        let (mut a, mut b) = ([0f32; 32], [0f32; 6]);
        g.fill_normal(3, &mut a);
        g.fill_normal(3, &mut b);
        assert_eq!(&a[..6], &b[..]);
        let mut c = [0f32; 32];
        g.fill_normal(4, &mut c);
        assert_ne!(a, c);
    }

    #[test]
    fn normals_have_unit_moments() {
        let g = CandidateNoise::new(1);
        let mut v = [0f32; 20_000];
        g.fill_normal(0, &mut v);
        let mean = v.iter().sum::<f32>() / v.len() as f32;
        let var = v.iter().map(|x| (x - mean) * (x - mean)).sum::<f32>() / v.len() as f32;
        assert!(mean.abs() < 0.03, "mean {mean}");
        assert!((var - 1.0).abs() < 0.05, "var {var}");
    }

    #[test]
    fn random_index_is_uniform_and_in_range() {
        let g = CandidateNoise::new(2);
        let mut counts = [0u32; 16];
        for k in 0..16_000 {
            counts[g.random_index(k, 16)] += 1;
        }
        assert!(
            counts.iter().all(|&c| (800..1200).contains(&c)),
            "{counts:?}"
        );
        assert_eq!(g.random_index(5, 1), 0);
    }
}
