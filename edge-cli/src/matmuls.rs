//! `dpx-edge bench --matmuls`: a backend that runs a native decision's
//! matmuls on one kernel path and nothing else. The native backends also
//! spend time on GELU, LayerNorm and (int8) requantizing every hidden
//! activation, which the multiply-add floor does not count; timing the
//! matmuls alone, in the same rounds, splits a row's distance from the
//! floor into the matmul's and the rest. Its outputs are zeros, so the
//! decisions it times pick nothing meaningful.

use dpx_edge::bundle::{Bundle, BundleError};
use dpx_edge::kernel::f32::{linear_on, PackedParams};
use dpx_edge::kernel::int8::{self, QNet};
use dpx_edge::kernel::quant::{padded_input, padded_output};
use dpx_edge::kernel::Isa;
use dpx_edge::{Backend, BackendError};
use dpx_shared::wire::MAX_N;
use dpx_shared::NetSpec;

/// The networks whose layers it multiplies.
enum Nets<'b> {
    F32 {
        proposer: (&'b NetSpec, PackedParams<'b>),
        critics: Vec<(&'b NetSpec, PackedParams<'b>)>,
    },
    Int8 {
        proposer: Box<QNet<'b>>,
        critics: Vec<QNet<'b>>,
    },
}

/// The matmuls of a native backend's decision, on `isa`, with scratch for
/// [`MAX_N`] rows allocated once.
pub struct Matmuls<'b> {
    isa: Isa,
    nets: Nets<'b>,
    /// Layer input and output, f32 (the f32 networks; all zeros: an FMA
    /// takes as long on any finite value).
    x: Vec<f32>,
    y: Vec<f32>,
    /// Layer input, u8 (the int8 networks).
    act: Vec<u8>,
}

impl<'b> Matmuls<'b> {
    /// The f32 backend's matmuls (`int8` false) or the int8 backend's.
    pub fn new(bundle: &'b Bundle, int8: bool, isa: Isa) -> Result<Self, BundleError> {
        let m = &bundle.manifest;
        let nets = if int8 {
            let (proposer, critics) = bundle.int8_nets()?;
            Nets::Int8 {
                proposer: Box::new(proposer),
                critics,
            }
        } else {
            let (proposer, critics) = bundle.f32_nets();
            Nets::F32 {
                proposer: (&m.proposer, proposer),
                critics: critics.into_iter().map(|c| (&m.critic.net, c)).collect(),
            }
        };
        let widest = [&m.proposer, &m.critic.net]
            .iter()
            .flat_map(|s| s.layers())
            .map(|l| padded_input(l.input).max(padded_output(l.output)))
            .max()
            .unwrap_or(0);
        Ok(Self {
            isa,
            nets,
            x: vec![0.0; MAX_N * widest],
            y: vec![0.0; MAX_N * widest],
            act: vec![0; MAX_N * widest],
        })
    }

    /// Every layer of the proposer (`proposer`) or of each critic member.
    fn run(&mut self, proposer: bool, n: usize) -> Result<(), BackendError> {
        if n > MAX_N {
            return Err(BackendError::Capacity);
        }
        match &self.nets {
            Nets::F32 {
                proposer: p,
                critics,
            } => {
                let nets = if proposer {
                    std::slice::from_ref(p)
                } else {
                    critics
                };
                for (spec, params) in nets {
                    for layer in spec.layers() {
                        linear_on(self.isa, &layer, *params, &self.x, n, &mut self.y)?;
                    }
                }
            }
            Nets::Int8 {
                proposer: p,
                critics,
            } => {
                let nets = if proposer {
                    std::slice::from_ref(&**p)
                } else {
                    critics
                };
                for net in nets {
                    for layer in net.layers() {
                        int8::matmul(self.isa, layer, &self.act, n, &mut self.y)?;
                    }
                }
            }
        }
        Ok(())
    }
}

impl Backend for Matmuls<'_> {
    fn velocity(&mut self, _: &[f32], n: usize, out: &mut [f32]) -> Result<(), BackendError> {
        self.run(true, n)?;
        out.fill(0.0);
        Ok(())
    }

    fn critic(&mut self, _: &[f32], n: usize, out: &mut [f32]) -> Result<(), BackendError> {
        self.run(false, n)?;
        out.fill(0.0);
        Ok(())
    }
}
