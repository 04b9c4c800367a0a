//! Adam and the Polyak target update, in place over every member's flat
//! parameters: one vectorized pass each, no temporaries.

use crate::isa::multiversion;
use crate::net::{Mlp, MlpError};

/// Adam's settings; the defaults are PyTorch's and candle's.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AdamConfig {
    /// Learning rate.
    pub lr: f32,
    /// First-moment decay.
    pub beta1: f32,
    /// Second-moment decay.
    pub beta2: f32,
    /// Denominator floor.
    pub eps: f32,
}

impl AdamConfig {
    /// Adam at learning rate `lr`, betas (0.9, 0.999), eps 1e-8.
    pub fn with_lr(lr: f32) -> Self {
        Self {
            lr,
            beta1: 0.9,
            beta2: 0.999,
            eps: 1e-8,
        }
    }
}

/// What Adam carries from step to step, for a run to stop and resume
/// exactly where it was.
#[derive(Debug, Clone, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct AdamState {
    /// Steps taken (the bias corrections' exponent).
    pub step: u32,
    /// First moments, one per parameter of every member.
    pub m: Vec<f32>,
    /// Second moments.
    pub v: Vec<f32>,
}

/// Adam's moments for one [`Mlp`] (no weight decay).
pub struct Adam {
    cfg: AdamConfig,
    step: u32,
    m: Vec<f32>,
    v: Vec<f32>,
}

impl Adam {
    /// Zero moments for `net`'s parameters.
    pub fn new(net: &Mlp, cfg: AdamConfig) -> Self {
        let n = net.members() * net.spec().param_count();
        Self {
            cfg,
            step: 0,
            m: vec![0.0; n],
            v: vec![0.0; n],
        }
    }

    /// Sets the learning rate of the steps that follow (a schedule's).
    pub fn set_lr(&mut self, lr: f32) {
        self.cfg.lr = lr;
    }

    /// Steps taken.
    pub fn steps(&self) -> u32 {
        self.step
    }

    /// The moments and step count.
    pub fn state(&self) -> AdamState {
        AdamState {
            step: self.step,
            m: self.m.clone(),
            v: self.v.clone(),
        }
    }

    /// Takes up `state`, which must be of a network of this one's size.
    pub fn restore(&mut self, state: &AdamState) -> Result<(), MlpError> {
        for (what, got) in [
            ("Adam's first moments", &state.m),
            ("Adam's second moments", &state.v),
        ] {
            if got.len() != self.m.len() {
                return Err(MlpError::Size {
                    what,
                    got: got.len(),
                    expected: self.m.len(),
                });
            }
        }
        self.step = state.step;
        self.m.copy_from_slice(&state.m);
        self.v.copy_from_slice(&state.v);
        Ok(())
    }

    /// One update of `net` with its gradients from the last backward pass.
    pub fn step(&mut self, net: &mut Mlp) {
        self.step += 1;
        let c = self.cfg;
        // Bias corrections in f64, as candle computes them, then folded into
        // one step size and one epsilon: p -= lr_t m / (sqrt(v) + eps_t) is
        // lr m_hat / (sqrt(v_hat) + eps) exactly in real arithmetic.
        let t = self.step as i32;
        let c1 = 1.0 - (c.beta1 as f64).powi(t);
        let c2 = 1.0 - (c.beta2 as f64).powi(t);
        let lr_t = (c.lr as f64 * c2.sqrt() / c1) as f32;
        let eps_t = (c.eps as f64 * c2.sqrt()) as f32;
        let simd = net.kernels().simd();
        let (p, g) = net.params_and_grads();
        adam_update(
            simd,
            p,
            g,
            &mut self.m,
            &mut self.v,
            c.beta1,
            c.beta2,
            lr_t,
            eps_t,
        );
    }
}

multiversion! {
    #[allow(clippy::too_many_arguments)]
    fn adam_update(p: &mut [f32], g: &[f32], m: &mut [f32], v: &mut [f32], b1: f32, b2: f32, lr_t: f32, eps_t: f32) {
        for (((p, &g), m), v) in p.iter_mut().zip(g).zip(m.iter_mut()).zip(v.iter_mut()) {
            *m = b1 * *m + (1.0 - b1) * g;
            *v = b2 * *v + (1.0 - b2) * g * g;
            *p -= lr_t * *m / (v.sqrt() + eps_t);
        }
    }
}

/// `target <- (1 - tau) target + tau online`, member by member (the two
/// must have the same spec and member count).
pub fn polyak(target: &mut Mlp, online: &Mlp, tau: f32) {
    assert!(
        target.spec() == online.spec() && target.members() == online.members(),
        "a target network must have its online network's shape"
    );
    let simd = target.kernels().simd();
    let n = online.spec().param_count();
    for (e, d) in target.params_mut().chunks_exact_mut(n).enumerate() {
        mix(simd, d, online.params(e), tau);
    }
}

multiversion! {
    fn mix(d: &mut [f32], s: &[f32], tau: f32) {
        for (d, &s) in d.iter_mut().zip(s) {
            *d += tau * (s - *d);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::net::Precision;
    use crate::Kernels;
    use dpx_shared::NetSpec;

    #[test]
    fn adam_follows_its_definition() {
        let spec = NetSpec::new(3, &[4], 2).unwrap();
        let p0 = crate::testing::values(spec.param_count(), 1);
        let mut net = Mlp::new(spec.clone(), &[&p0], Precision::F32, Kernels::detect()).unwrap();
        let cfg = AdamConfig::with_lr(1e-2);
        let mut adam = Adam::new(&net, cfg);
        let x = crate::testing::values(5 * 3, 2);
        let (mut m, mut v, mut p) = (
            vec![0f64; p0.len()],
            vec![0f64; p0.len()],
            p0.iter().map(|&x| x as f64).collect::<Vec<_>>(),
        );
        for t in 1..=3 {
            net.forward_train(&x, 5).unwrap();
            net.backward(&crate::testing::values(10, 3 + t)).unwrap();
            let g: Vec<f64> = net.grads(0).iter().map(|&x| x as f64).collect();
            adam.step(&mut net);
            for i in 0..p.len() {
                m[i] = 0.9 * m[i] + 0.1 * g[i];
                v[i] = 0.999 * v[i] + 0.001 * g[i] * g[i];
                let mh = m[i] / (1.0 - 0.9f64.powi(t as i32));
                let vh = v[i] / (1.0 - 0.999f64.powi(t as i32));
                p[i] -= 1e-2 * mh / (vh.sqrt() + 1e-8);
            }
            for (a, b) in net.params(0).iter().zip(&p) {
                assert!((*a as f64 - b).abs() < 1e-6, "step {t}: {a} vs {b}");
            }
        }
    }

    /// A network and an optimizer restored from another pair's parameters
    /// and state step on as that pair does; a state or parameters of
    /// another size are refused, leaving both as they were.
    #[test]
    fn a_restored_optimizer_steps_on_as_the_original() {
        let spec = NetSpec::new(3, &[4], 2).unwrap();
        let p0 = crate::testing::values(spec.param_count(), 1);
        let new =
            |p: &[f32]| Mlp::new(spec.clone(), &[p], Precision::F32, Kernels::detect()).unwrap();
        let (x, d) = (
            crate::testing::values(5 * 3, 2),
            crate::testing::values(10, 3),
        );
        let step = |net: &mut Mlp, adam: &mut Adam| {
            net.forward_train(&x, 5).unwrap();
            net.backward(&d).unwrap();
            adam.step(net);
        };
        let mut a = new(&p0);
        let mut adam_a = Adam::new(&a, AdamConfig::with_lr(1e-2));
        step(&mut a, &mut adam_a);
        let mut b = new(&crate::testing::values(spec.param_count(), 9));
        let mut adam_b = Adam::new(&b, AdamConfig::with_lr(1e-2));
        b.set_params(a.all_params()).unwrap();
        adam_b.restore(&adam_a.state()).unwrap();
        step(&mut a, &mut adam_a);
        step(&mut b, &mut adam_b);
        assert_eq!(a.all_params(), b.all_params());
        assert_eq!(adam_a.state(), adam_b.state());

        let short = AdamState {
            m: vec![0.0; 3],
            ..adam_a.state()
        };
        let before = adam_b.state();
        assert!(matches!(adam_b.restore(&short), Err(MlpError::Size { .. })));
        assert_eq!(adam_b.state(), before);
        assert!(matches!(
            b.set_params(&[1.0; 3]),
            Err(MlpError::Size { .. })
        ));
        assert_eq!(b.all_params(), a.all_params());
    }

    #[test]
    fn polyak_mixes_in_place() {
        let spec = NetSpec::new(2, &[3], 1).unwrap();
        let (a, b) = (
            crate::testing::values(spec.param_count(), 5),
            crate::testing::values(spec.param_count(), 6),
        );
        let online = Mlp::new(spec.clone(), &[&a, &b], Precision::F32, Kernels::detect()).unwrap();
        let mut target = Mlp::new(spec, &[&b, &a], Precision::F32, Kernels::detect()).unwrap();
        polyak(&mut target, &online, 0.25);
        for i in 0..a.len() {
            assert!((target.params(0)[i] - (0.75 * b[i] + 0.25 * a[i])).abs() < 1e-6);
            assert!((target.params(1)[i] - (0.75 * a[i] + 0.25 * b[i])).abs() < 1e-6);
        }
    }
}
