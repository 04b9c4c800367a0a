//! The BC95 region of one anchor state, as the paper's appendix builds it:
//! the first half of the behavior policy's reference actions fit a 2-D PCA
//! and a Gaussian KDE on its plane (Scott's bandwidth, full covariance);
//! the other half calibrate a split-conformal threshold on the score
//! `-log density`. An action is outside BC95 when its conformal p-value is
//! at most 0.05, that is when its score exceeds the
//! `ceil((n + 1) * 0.95)`-th smallest calibration score.

use anyhow::{ensure, Result};
use nalgebra::{DMatrix, SymmetricEigen};

/// The conformal miscoverage: BC95 holds 95% of the behavior policy's actions.
pub const ALPHA: f64 = 0.05;

/// A fitted region.
#[derive(Debug, Clone)]
pub struct Region {
    dim: usize,
    mean: Vec<f64>,
    /// The two principal axes, unit vectors of `dim` entries.
    axes: [Vec<f64>; 2],
    /// The fit half, projected.
    points: Vec<[f64; 2]>,
    /// Inverse of the kernel's covariance.
    inv_h: [[f64; 2]; 2],
    /// `log` of the kernel's normalization, `-log(2 pi sqrt(det H))`.
    log_norm: f64,
    /// Scores above it are outside.
    pub threshold: f64,
}

impl Region {
    /// Fits the region to `actions` (`rows x dim`, row-major): the first
    /// half fit, the second half calibrate.
    pub fn fit(actions: &[f32], dim: usize) -> Result<Self> {
        ensure!(
            dim >= 2,
            "the region lives on a 2-D plane: actions need 2 dimensions, got {dim}"
        );
        ensure!(
            actions.len() % dim == 0 && actions.iter().all(|a| a.is_finite()),
            "reference actions must be finite rows of {dim}"
        );
        let rows = actions.len() / dim;
        ensure!(
            rows >= 20,
            "a region needs at least 20 reference actions, got {rows}"
        );
        let (fit, calibrate) = actions.split_at(rows / 2 * dim);
        let n = (fit.len() / dim) as f64;
        let row = |k: usize| fit[k * dim..(k + 1) * dim].iter().map(|&v| v as f64);

        let mut mean = vec![0.0; dim];
        for k in 0..fit.len() / dim {
            for (m, v) in mean.iter_mut().zip(row(k)) {
                *m += v / n;
            }
        }
        let mut cov = DMatrix::<f64>::zeros(dim, dim);
        for k in 0..fit.len() / dim {
            let x: Vec<f64> = row(k).zip(&mean).map(|(v, m)| v - m).collect();
            for i in 0..dim {
                for j in 0..dim {
                    cov[(i, j)] += x[i] * x[j] / (n - 1.0);
                }
            }
        }
        let eig = SymmetricEigen::new(cov);
        let mut order: Vec<usize> = (0..dim).collect();
        order.sort_by(|&a, &b| eig.eigenvalues[b].total_cmp(&eig.eigenvalues[a]));
        let axis = |k: usize| {
            eig.eigenvectors
                .column(order[k])
                .iter()
                .copied()
                .collect::<Vec<f64>>()
        };
        let axes = [axis(0), axis(1)];

        let mut region = Self {
            dim,
            mean,
            axes,
            points: Vec::new(),
            inv_h: [[0.0; 2]; 2],
            log_norm: 0.0,
            threshold: f64::INFINITY,
        };
        region.points = fit.chunks_exact(dim).map(|a| region.project(a)).collect();
        // Scott's factor n^(-1 / (d + 4)) on the plane (d = 2) scales the
        // points' covariance into the kernel's: H = n^(-1/3) * cov.
        let c = covariance(&region.points);
        let f = n.powf(-1.0 / 3.0);
        let h = [[c[0][0] * f, c[0][1] * f], [c[1][0] * f, c[1][1] * f]];
        let det = h[0][0] * h[1][1] - h[0][1] * h[1][0];
        ensure!(
            det > 0.0 && det.is_finite(),
            "the reference actions span less than a plane: they cannot fit a density"
        );
        region.inv_h = [
            [h[1][1] / det, -h[0][1] / det],
            [-h[1][0] / det, h[0][0] / det],
        ];
        region.log_norm = -(2.0 * std::f64::consts::PI * det.sqrt()).ln();
        let scores: Vec<f64> = calibrate
            .chunks_exact(dim)
            .map(|a| region.score(a))
            .collect();
        region.threshold = conformal_threshold(&scores, ALPHA);
        Ok(region)
    }

    /// `action`'s coordinates on the region's plane.
    pub fn project(&self, action: &[f32]) -> [f64; 2] {
        let centred = action.iter().zip(&self.mean).map(|(&a, m)| a as f64 - m);
        let mut p = [0.0; 2];
        for (d, c) in centred.enumerate().take(self.dim) {
            p[0] += c * self.axes[0][d];
            p[1] += c * self.axes[1][d];
        }
        p
    }

    /// `-log` of the KDE's density at `action`'s projection.
    pub fn score(&self, action: &[f32]) -> f64 {
        self.score_at(self.project(action))
    }

    /// `-log` of the KDE's density at a point of the plane.
    pub fn score_at(&self, x: [f64; 2]) -> f64 {
        let m = &self.inv_h;
        // log-sum-exp over the kernels, so far points do not underflow to -inf.
        let exponents: Vec<f64> = self
            .points
            .iter()
            .map(|p| {
                let (a, b) = (x[0] - p[0], x[1] - p[1]);
                -0.5 * (a * (m[0][0] * a + m[0][1] * b) + b * (m[1][0] * a + m[1][1] * b))
            })
            .collect();
        let top = exponents.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        let sum: f64 = exponents.iter().map(|e| (e - top).exp()).sum();
        -(self.log_norm + top + (sum / self.points.len() as f64).ln())
    }

    /// Whether `action` lies outside BC95.
    pub fn outside(&self, action: &[f32]) -> bool {
        self.score(action) > self.threshold
    }

    /// The fit half's points on the plane.
    pub fn points(&self) -> &[[f64; 2]] {
        &self.points
    }
}

fn covariance(points: &[[f64; 2]]) -> [[f64; 2]; 2] {
    let n = points.len() as f64;
    let m = points
        .iter()
        .fold([0.0; 2], |s, p| [s[0] + p[0] / n, s[1] + p[1] / n]);
    let mut c = [[0.0; 2]; 2];
    for p in points {
        let d = [p[0] - m[0], p[1] - m[1]];
        for i in 0..2 {
            for j in 0..2 {
                c[i][j] += d[i] * d[j] / (n - 1.0);
            }
        }
    }
    c
}

/// The split-conformal threshold of calibration `scores` at miscoverage
/// `alpha`: the `ceil((n + 1) (1 - alpha))`-th smallest (the largest where
/// that exceeds n). A new score's p-value `(1 + #{s_i >= s}) / (n + 1)` is
/// at most `alpha` exactly when the score exceeds it.
pub fn conformal_threshold(scores: &[f64], alpha: f64) -> f64 {
    let mut s = scores.to_vec();
    s.sort_by(f64::total_cmp);
    let n = s.len();
    let k = (((n + 1) as f64) * (1.0 - alpha)).ceil() as usize;
    s[k.clamp(1, n) - 1]
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_distr::{Distribution, StandardNormal};

    /// 500 calibration scores give the 476th smallest, and a score is
    /// above it exactly when its conformal p-value is at most 0.05.
    #[test]
    fn the_threshold_is_the_conformal_quantile() {
        let scores: Vec<f64> = (0..500).map(|k| ((k * 7919) % 500) as f64).collect();
        assert_eq!(conformal_threshold(&scores, 0.05), 475.0);
        let p_value = |s: f64| (1 + scores.iter().filter(|&&c| c >= s).count()) as f64 / 501.0;
        for s in [400.0, 474.5, 475.0, 475.5, 476.0, 480.0, 499.0, 600.0] {
            assert_eq!(s > 475.0, p_value(s) <= 0.05, "score {s}, p {}", p_value(s));
        }
        // Few scores: the largest.
        assert_eq!(conformal_threshold(&[3.0, 1.0, 2.0], 0.05), 3.0);
    }

    /// `rows` actions of 5 dimensions around `centre`, with spreads of
    /// 1, 0.6, 0.3, 0.1, 0.1.
    fn actions(rows: usize, centre: [f32; 5], rng: &mut impl rand::Rng) -> Vec<f32> {
        let spread = [1.0, 0.6, 0.3, 0.1, 0.1];
        (0..rows * 5)
            .map(|k| {
                let z: f32 = StandardNormal.sample(rng);
                centre[k % 5] + spread[k % 5] * z
            })
            .collect()
    }

    fn outside_rate(r: &Region, a: &[f32]) -> f64 {
        let rows = a.len() / 5;
        a.chunks_exact(5).filter(|x| r.outside(x)).count() as f64 / rows as f64
    }

    /// A synthetic case with known outside rates: actions from the
    /// behavior policy itself fall outside about 5% of the time, actions
    /// far along its main axis always, and a 30% mixture of those about
    /// 0.3 + 0.7 x 0.05.
    #[test]
    fn outside_rates_match_a_synthetic_case() {
        let mut rng = rand::rngs::StdRng::seed_from_u64(11);
        let r = Region::fit(&actions(1000, [0.0; 5], &mut rng), 5).unwrap();
        // The main axis is the first coordinate's.
        assert!(r.axes[0][0].abs() > 0.99, "{:?}", r.axes[0]);
        let same = outside_rate(&r, &actions(4000, [0.0; 5], &mut rng));
        assert!((0.025..0.08).contains(&same), "same policy: {same}");
        let far = outside_rate(&r, &actions(1000, [6.0, 0.0, 0.0, 0.0, 0.0], &mut rng));
        assert_eq!(far, 1.0);
        let mut mixed = actions(2800, [0.0; 5], &mut rng);
        mixed.extend(actions(1200, [6.0, 0.0, 0.0, 0.0, 0.0], &mut rng));
        let mixed = outside_rate(&r, &mixed);
        assert!(
            (0.3 + 0.7 * 0.025..0.3 + 0.7 * 0.08).contains(&mixed),
            "mixture: {mixed}"
        );
    }

    #[test]
    fn degenerate_reference_actions_are_refused() {
        assert!(Region::fit(&[0.5; 5 * 100], 5).is_err());
        assert!(Region::fit(&[0.5; 10], 5).is_err());
        assert!(Region::fit(&[f32::NAN; 5 * 100], 5).is_err());
        assert!(Region::fit(&[0.5; 100], 1).is_err());
    }
}
