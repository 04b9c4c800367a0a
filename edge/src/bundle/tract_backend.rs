//! tract-onnx backend: runs the bundle's exported ONNX graphs. Each batch
//! size gets its own plan with concrete shapes (built on first use), since
//! tract optimizes much better without symbolic dimensions.

use crate::bundle::{Bundle, BundleError};
use crate::decision::backend::{Backend, BackendError};
use dpx_shared::FileRole;
use std::collections::HashMap;
use std::sync::Arc;
use std::vec;
use tract_onnx::prelude::*;

struct Graph {
    model: InferenceModel,
    input: usize,
    output: usize,
    plans: HashMap<usize, Arc<TypedRunnableModel>>,
}

impl Graph {
    /// The graph of `role` in `bundle`, from the bytes it checked.
    fn load(
        bundle: &Bundle,
        role: FileRole,
        input: usize,
        output: usize,
    ) -> Result<Self, BundleError> {
        let (path, mut bytes) = bundle.onnx(role).ok_or(BundleError::MissingFile { role })?;
        let model =
            tract_onnx::onnx()
                .model_for_read(&mut bytes)
                .map_err(|e| BundleError::Weights {
                    path,
                    reason: std::format!("tract cannot read the ONNX graph: {e}"),
                })?;
        Ok(Self {
            model,
            input,
            output,
            plans: HashMap::new(),
        })
    }

    fn plan(&mut self, n: usize) -> TractResult<Arc<TypedRunnableModel>> {
        if let Some(p) = self.plans.get(&n) {
            return Ok(p.clone());
        }
        let plan = self
            .model
            .clone()
            .with_input_fact(0, f32::fact([n, self.input]).into())?
            .into_optimized()?
            .into_runnable()?;
        self.plans.insert(n, plan.clone());
        Ok(plan)
    }

    fn run(&mut self, inputs: &[f32], n: usize, out: &mut [f32]) -> TractResult<()> {
        let plan = self.plan(n)?;
        let x = Tensor::from_shape(&[n, self.input], &inputs[..n * self.input])?;
        let y = plan.run(tvec!(x.into_tvalue()))?;
        let y = y[0].to_plain_array_view::<f32>()?;
        let y = y
            .as_slice()
            .ok_or_else(|| anyhow::anyhow!("output is not contiguous"))?;
        anyhow::ensure!(
            y.len() == n * self.output,
            "output has {} values, expected {}",
            y.len(),
            n * self.output
        );
        out[..y.len()].copy_from_slice(y);
        Ok(())
    }
}

/// Which of the bundle's graphs to run.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Precision {
    /// `proposer.onnx` and `critic.onnx`.
    F32,
    /// The int8 graphs (integer matmuls).
    Int8,
}

/// The bundle's ONNX graphs run by tract.
pub struct TractBackend {
    proposer: Graph,
    critic: Graph,
}

impl TractBackend {
    /// Loads the bundle's f32 or int8 ONNX graphs.
    pub fn new(bundle: &Bundle, precision: Precision) -> Result<Self, BundleError> {
        let m = &bundle.manifest;
        let (p, c) = match precision {
            Precision::F32 => (FileRole::ProposerOnnx, FileRole::CriticOnnx),
            Precision::Int8 if bundle.has_int8() => {
                (FileRole::ProposerInt8Onnx, FileRole::CriticInt8Onnx)
            }
            Precision::Int8 => {
                return Err(BundleError::NoInt8 {
                    dir: bundle.dir.clone(),
                })
            }
        };
        let proposer = Graph::load(bundle, p, m.proposer.input as usize, m.action_dim as usize)?;
        let critic = Graph::load(
            bundle,
            c,
            m.critic.net.input as usize,
            m.critic.ensemble as usize,
        )?;
        Ok(Self { proposer, critic })
    }
}

impl Backend for TractBackend {
    fn velocity(&mut self, inputs: &[f32], n: usize, out: &mut [f32]) -> Result<(), BackendError> {
        self.proposer
            .run(inputs, n, out)
            .map_err(|_| BackendError::Engine)
    }

    fn critic(&mut self, inputs: &[f32], n: usize, out: &mut [f32]) -> Result<(), BackendError> {
        self.critic
            .run(inputs, n, out)
            .map_err(|_| BackendError::Engine)
    }
}
