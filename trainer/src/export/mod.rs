//! `dpx export`: a bundle folder holding the manifest (postcard for the edge,
//! JSON for people), the f32 ONNX graphs of proposer and critic, and the
//! native weights, every file listed with its size and SHA-256.

pub mod onnx;

use crate::train::{Checkpoint, Role};
use anyhow::{bail, Context, Result};
use dpx_edge::bundle::{sha256, MANIFEST_BIN, MANIFEST_JSON};
use dpx_shared::manifest::{
    CriticSpec, FileEntry, FileRole, Manifest, Normalization, Provenance, Sha256, SCHEMA_VERSION,
};
use dpx_shared::weights::NativeWeights;
use std::path::Path;

/// Settings that are chosen at export, not in training.
#[derive(Debug, Clone)]
pub struct ExportOptions {
    /// Environment name recorded in the manifest.
    pub env: String,
    /// N used when a request does not choose.
    pub default_n: u32,
    /// Euler steps K.
    pub flow_steps: u32,
    /// Seed of the candidate noise.
    pub noise_seed: u64,
}

fn heap_str<const N: usize>(s: &str) -> Result<heapless::String<N>> {
    heapless::String::try_from(s).map_err(|_| anyhow::anyhow!("'{s}' is longer than {N} bytes"))
}

fn heap_vec<const N: usize>(v: &[f32]) -> Result<heapless::Vec<f32, N>> {
    heapless::Vec::from_slice(v)
        .map_err(|_| anyhow::anyhow!("{} values exceed the capacity {N}", v.len()))
}

fn parse_sha(hex: &str) -> Sha256 {
    let mut out = [0u8; 32];
    for (i, b) in out.iter_mut().enumerate() {
        *b = hex
            .get(2 * i..2 * i + 2)
            .and_then(|h| u8::from_str_radix(h, 16).ok())
            .unwrap_or(0);
    }
    Sha256(out)
}

/// The manifest for a proposer and a critic checkpoint, without files.
pub fn manifest_for(
    proposer: &Checkpoint,
    critic: &Checkpoint,
    opts: &ExportOptions,
) -> Result<Manifest> {
    let Role::Critic(kind) = critic.role else {
        bail!("the critic checkpoint holds a {:?}", critic.role)
    };
    if proposer.role != Role::Proposer {
        bail!("the proposer checkpoint holds a {:?}", proposer.role);
    }
    if proposer.dataset_sha256 != critic.dataset_sha256 || proposer.normalizer != critic.normalizer
    {
        bail!(
            "proposer ({}) and critic ({}) were trained on different datasets",
            proposer.dataset,
            critic.dataset
        );
    }
    let pspec = proposer.nets[0].spec.clone();
    let cspec = critic.nets[0].spec.clone();
    let obs_dim = proposer.normalizer.mean.len() as u32;
    let action_dim = pspec.output;
    let norm = &proposer.normalizer;
    let m = Manifest {
        schema_version: SCHEMA_VERSION,
        env: heap_str(&opts.env)?,
        obs_dim,
        goal_dim: obs_dim,
        action_dim,
        proposer: pspec,
        critic: CriticSpec {
            kind,
            ensemble: critic.nets.len() as u32,
            net: cspec,
        },
        flow_steps: opts.flow_steps,
        default_n: opts.default_n,
        noise_seed: opts.noise_seed,
        normalization: Normalization {
            obs_mean: heap_vec(&norm.mean)?,
            obs_std: heap_vec(&norm.std)?,
            goal_mean: heap_vec(&norm.mean)?,
            goal_std: heap_vec(&norm.std)?,
        },
        files: heapless::Vec::new(),
        provenance: Provenance {
            dataset: heap_str(&proposer.dataset)?,
            dataset_sha256: parse_sha(&proposer.dataset_sha256),
            seed: proposer.config.seed,
            proposer_steps: proposer.step,
            critic_steps: critic.step,
            dpx_version: heap_str(env!("CARGO_PKG_VERSION"))?,
        },
    };
    m.validate_shapes()
        .map_err(|e| anyhow::anyhow!("checkpoints do not make a valid bundle: {e}"))?;
    Ok(m)
}

/// Writes the bundle into `dir` and returns its manifest.
pub fn export(
    proposer: &Checkpoint,
    critic: &Checkpoint,
    opts: &ExportOptions,
    dir: &Path,
) -> Result<Manifest> {
    let mut m = manifest_for(proposer, critic, opts)?;
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let members: Vec<&[f32]> = critic.nets.iter().map(|n| n.params.as_slice()).collect();
    let weights = NativeWeights {
        proposer: proposer.nets[0].params.clone(),
        critics: critic.nets.iter().map(|n| n.params.clone()).collect(),
    };
    let files = [
        (
            FileRole::ProposerOnnx,
            "proposer.onnx",
            onnx::proposer(&m.proposer, &proposer.nets[0].params),
        ),
        (
            FileRole::CriticOnnx,
            "critic.onnx",
            onnx::critic(&m.critic.net, &members),
        ),
        (
            FileRole::NativeWeights,
            "weights.postcard",
            postcard::to_allocvec(&weights)?,
        ),
    ];
    for (role, name, bytes) in files {
        std::fs::write(dir.join(name), &bytes).with_context(|| format!("writing {name}"))?;
        let entry = FileEntry {
            role,
            name: heap_str(name)?,
            bytes: bytes.len() as u64,
            sha256: sha256(&bytes),
        };
        m.files
            .push(entry)
            .map_err(|_| anyhow::anyhow!("too many files"))?;
    }
    m.validate().map_err(|e| anyhow::anyhow!("{e}"))?;
    std::fs::write(dir.join(MANIFEST_BIN), postcard::to_allocvec(&m)?)?;
    std::fs::write(dir.join(MANIFEST_JSON), serde_json::to_string_pretty(&m)?)?;
    Ok(m)
}
