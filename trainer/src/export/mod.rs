//! `dpx export`: the manifest for two checkpoints, and the bundle written
//! from them (f32 ONNX, native weights, and with `--quant int8` the int8
//! ONNX and weights calibrated on dataset contexts). The edge only reads
//! bundles ([`dpx_edge::bundle`]); everything that makes one lives here:
//! [`quantize`] calibrates the int8 form, [`onnx`] writes the graphs,
//! [`writer`] the files and their manifest, [`synth`] untrained bundles of
//! any size.

pub mod onnx;
pub mod quantize;
pub mod synth;
pub mod writer;

use crate::data::Dataset;
use crate::parity::sample_contexts;
use crate::train::{Checkpoint, DataSource, Role};
use anyhow::{bail, Result};
use dpx_edge::bundle::BundleError;
use dpx_edge::kernel::quant::WEIGHT_MAX;
use dpx_shared::manifest::{
    CriticSpec, Manifest, Normalization, Provenance, Sha256, SCHEMA_VERSION,
};
use dpx_shared::weights::NativeWeights;
use dpx_shared::ManifestError;
pub use quantize::Contexts;
use std::path::Path;
use std::path::PathBuf;

/// Why a bundle could not be written.
#[derive(Debug, thiserror::Error)]
pub enum ExportError {
    /// A file could not be written.
    #[error("cannot write {path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// The manifest to write does not validate.
    #[error("{path}: {source}")]
    Manifest {
        /// The manifest file.
        path: PathBuf,
        /// What is wrong.
        source: ManifestError,
    },
    /// What was asked for cannot make a bundle (sizes, names, calibration).
    #[error("invalid bundle: {reason}")]
    Invalid {
        /// What is wrong.
        reason: String,
    },
    /// The bundle written does not load back as the edge loads it.
    #[error("the written bundle does not load: {0}")]
    Reload(#[from] BundleError),
}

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

/// What int8 activation scales are calibrated on.
pub struct Int8Calibration {
    /// The contexts.
    pub contexts: Contexts,
    /// Where they came from, recorded in the manifest.
    pub source: String,
    /// Seed of the context draw and the candidate noise.
    pub seed: u64,
    /// Largest weight magnitude: [`WEIGHT_MAX`], or
    /// [`dpx_edge::kernel::quant::NARROW_WEIGHT_MAX`] for bundles whose
    /// every layer the AVX2 path multiplies without VPSIGNB.
    pub weight_max: f32,
}

impl Int8Calibration {
    /// `count` contexts drawn from the dataset `checkpoint` was trained on;
    /// refuses any other dataset.
    pub fn from_dataset(
        data: &Dataset,
        source: &DataSource,
        checkpoint: &Checkpoint,
        count: usize,
        seed: u64,
    ) -> Result<Self> {
        if source.sha256 != checkpoint.dataset_sha256 {
            bail!(
                "calibration dataset {} is not the one the checkpoints were trained on ({})",
                source.name,
                checkpoint.dataset
            );
        }
        Ok(Self {
            contexts: sample_contexts(data, count, seed),
            source: source.name.clone(),
            seed,
            weight_max: WEIGHT_MAX,
        })
    }

    /// The same calibration, quantizing weights to at most `weight_max`.
    pub fn with_weight_max(self, weight_max: f32) -> Self {
        Self { weight_max, ..self }
    }
}

/// Contexts `dpx export --quant int8` calibrates on by default.
pub const CALIBRATION_CONTEXTS: usize = 256;

fn heap_str<const N: usize>(s: &str) -> Result<heapless::String<N>> {
    heapless::String::try_from(s).map_err(|_| anyhow::anyhow!("'{s}' is longer than {N} bytes"))
}

fn heap_vec<const N: usize>(v: &[f32]) -> Result<heapless::Vec<f32, N>> {
    heapless::Vec::from_slice(v)
        .map_err(|_| anyhow::anyhow!("{} values exceed the capacity {N}", v.len()))
}

fn parse_sha(hex: &str) -> Result<Sha256> {
    let bad = || anyhow::anyhow!("the dataset's SHA-256 {hex:?} is not 64 hex digits");
    if hex.len() != 64 || !hex.is_ascii() {
        return Err(bad());
    }
    let mut out = [0u8; 32];
    for (i, b) in out.iter_mut().enumerate() {
        *b = u8::from_str_radix(&hex[2 * i..2 * i + 2], 16).map_err(|_| bad())?;
    }
    Ok(Sha256(out))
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
    match proposer.role {
        Role::Proposer => {}
        Role::OneStepActor if opts.flow_steps == 1 => {}
        Role::OneStepActor => bail!(
            "a one-step actor (TRL-RPG's) takes exactly one Euler step: export it with --flow-steps 1, not {}",
            opts.flow_steps
        ),
        Role::Critic(_) => bail!("the proposer checkpoint holds a {:?}", proposer.role),
    }
    if proposer.dataset_sha256 != critic.dataset_sha256 || proposer.normalizer != critic.normalizer
    {
        bail!(
            "proposer ({}) and critic ({}) were trained on different datasets",
            proposer.dataset,
            critic.dataset
        );
    }
    proposer.check()?;
    critic.check()?;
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
        int8: None,
        files: heapless::Vec::new(),
        provenance: Provenance {
            dataset: heap_str(&proposer.dataset)?,
            dataset_sha256: parse_sha(&proposer.dataset_sha256)?,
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

/// Writes the bundle into `dir` (int8 models too when `int8` is given) and
/// returns its manifest.
pub fn export(
    proposer: &Checkpoint,
    critic: &Checkpoint,
    opts: &ExportOptions,
    int8: Option<&Int8Calibration>,
    dir: &Path,
) -> Result<Manifest> {
    let m = manifest_for(proposer, critic, opts)?;
    let weights = NativeWeights {
        proposer: proposer.nets[0].params.clone(),
        critics: critic.nets.iter().map(|n| n.params.clone()).collect(),
    };
    let quantized = match int8 {
        None => None,
        Some(c) => Some(quantize::quantize(
            &m,
            &weights,
            &c.contexts,
            m.default_n as usize,
            c.weight_max,
            &c.source,
            c.seed,
        )?),
    };
    Ok(writer::write(dir, m, &weights, quantized)?)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_dataset_hash_that_is_not_64_hex_digits_is_refused() {
        assert_eq!(parse_sha(&"0F".repeat(32)).unwrap().0, [0x0f; 32]);
        let odd = format!("{}é", "0".repeat(62));
        for bad in [
            String::new(),
            "0f".repeat(31),
            "0f".repeat(33),
            format!("{}zz", "0f".repeat(31)),
            odd,
        ] {
            let err = parse_sha(&bad).unwrap_err().to_string();
            assert!(err.contains("not 64 hex digits"), "{bad:?}: {err}");
        }
    }
}
