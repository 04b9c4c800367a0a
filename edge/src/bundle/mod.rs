//! Loading an exported bundle folder: the postcard manifest, checked against
//! this build's schema and capacities, then every file it lists read once
//! and checked for size and SHA-256. Everything is decoded from those
//! checked bytes, the ONNX graphs too (tract reads them from memory), so a
//! file replaced during the load cannot slip in unchecked; int8 weights are
//! packed for the int8 kernel once, here.

pub mod edge_backend;
#[cfg(feature = "tract")]
pub mod tract_backend;

pub use edge_backend::{EdgeBackend, LoadedBackend};

use crate::decision::backend::{BackendError, NativeBackend, NativeInt8Backend};
use crate::kernel::f32::{PackedParams, PackedParamsBuf};
use crate::kernel::int8::{PackedNet, QNet};
use crate::kernel::{Isa, KernelError};
use dpx_shared::manifest::{FileEntry, FileRole, Manifest, ManifestError, Sha256};
use dpx_shared::weights::{Int8Weights, NativeWeights};
use std::path::{Path, PathBuf};
use std::string::String;
use std::sync::Arc;
use std::vec::Vec;

/// Widest layer the std tools (`dpx-edge`, `dpx eval`) size their native
/// backend for; a bare-metal build picks its own `W`.
pub const MAX_WIDTH: usize = 1024;

/// File name of the postcard manifest the edge reads.
pub const MANIFEST_BIN: &str = "manifest.bin";
/// File name of the JSON copy of the manifest, for people.
pub const MANIFEST_JSON: &str = "manifest.json";

/// Why a bundle could not be loaded.
#[derive(Debug, thiserror::Error)]
pub enum BundleError {
    /// A file could not be read.
    #[error("cannot read {path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// The manifest is malformed or does not fit this build.
    #[error("{path}: {source}")]
    Manifest {
        /// The manifest file.
        path: PathBuf,
        /// What is wrong.
        source: ManifestError,
    },
    /// A file's size or checksum differs from the manifest (truncated, swapped or edited).
    #[error("{path}: expected {expected_bytes} bytes with sha256 {expected}, found {found_bytes} bytes with sha256 {found}")]
    Checksum {
        /// The file.
        path: PathBuf,
        /// Size the manifest lists.
        expected_bytes: u64,
        /// Size on disk.
        found_bytes: u64,
        /// Checksum the manifest lists.
        expected: Sha256,
        /// Checksum of the file on disk.
        found: Sha256,
    },
    /// The native weights do not decode or do not fit the manifest's networks.
    #[error("{path}: {reason}")]
    Weights {
        /// The weights file.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
    /// The manifest lists a file role more than once.
    #[error("the manifest lists {role:?} more than once")]
    DuplicateFile {
        /// The role listed twice.
        role: FileRole,
    },
    /// The bundle has no file of a role that the backend asked for needs.
    #[error("the bundle has no {role:?} file")]
    MissingFile {
        /// The role.
        role: FileRole,
    },
    /// The networks do not fit the backend asked for (its capacity, or an
    /// int8 weight off the kernels' grid).
    #[error("the networks do not fit the backend: {0}")]
    Backend(BackendError),
    /// This build of dpx-edge lacks the backend asked for.
    #[error("{backend} is not in this build: enable dpx-edge's '{feature}' feature")]
    NotBuilt {
        /// The backend's name.
        backend: &'static str,
        /// The feature that builds it.
        feature: &'static str,
    },
    /// The bundle has no int8 models.
    #[error("{dir}: the bundle has no int8 models (export it with --quant int8)")]
    NoInt8 {
        /// The bundle folder.
        dir: PathBuf,
    },
}

/// A verified bundle: manifest plus decoded native weights.
#[derive(Debug, Clone)]
pub struct Bundle {
    /// The folder it was loaded from.
    pub dir: PathBuf,
    /// The manifest.
    pub manifest: Manifest,
    /// Native weights, lengths checked against the manifest.
    weights: NativeWeights,
    /// The same weights packed for the native f32 kernels.
    f32: PackedF32,
    /// The int8 networks packed for the kernel, when the bundle has them.
    int8: Option<PackedInt8>,
    /// The ONNX files' checked bytes, by role.
    onnx: Vec<(FileRole, Arc<[u8]>)>,
}

/// Packed f32 proposer and critic members.
#[derive(Debug, Clone)]
struct PackedF32 {
    proposer: PackedParamsBuf,
    critics: Vec<PackedParamsBuf>,
}

impl PackedF32 {
    fn new(manifest: &Manifest, weights: &NativeWeights) -> Result<Self, KernelError> {
        Ok(Self {
            proposer: PackedParamsBuf::new(&manifest.proposer, &weights.proposer)?,
            critics: weights
                .critics
                .iter()
                .map(|c| PackedParamsBuf::new(&manifest.critic.net, c))
                .collect::<Result<_, _>>()?,
        })
    }
}

/// Packed int8 proposer and critic members.
#[derive(Debug, Clone)]
struct PackedInt8 {
    proposer: PackedNet,
    critics: Vec<PackedNet>,
}

impl Bundle {
    /// Loads and verifies the bundle in `dir`.
    pub fn load(dir: impl AsRef<Path>) -> Result<Self, BundleError> {
        let dir = dir.as_ref().to_path_buf();
        let mpath = dir.join(MANIFEST_BIN);
        let bytes = read(&mpath)?;
        let manifest = Manifest::from_postcard(&bytes).map_err(|source| BundleError::Manifest {
            path: mpath.clone(),
            source,
        })?;
        // Each file read once; only these checked bytes are decoded below.
        let mut verified = manifest
            .files
            .iter()
            .map(|entry| Ok((entry.role, read_verified(&dir, entry)?)))
            .collect::<Result<Vec<_>, BundleError>>()?;
        let mut take = |role: FileRole| {
            let entry = manifest
                .file(role)
                .map_err(|source| BundleError::Manifest {
                    path: mpath.clone(),
                    source,
                })?;
            let k = verified
                .iter()
                .position(|(r, _)| *r == role)
                .ok_or(BundleError::DuplicateFile { role })?;
            Ok::<_, BundleError>((dir.join(entry.name.as_str()), verified.swap_remove(k).1))
        };
        let (wpath, wbytes) = take(FileRole::NativeWeights)?;
        let weights: NativeWeights =
            postcard::from_bytes(&wbytes).map_err(|e| BundleError::Weights {
                path: wpath.clone(),
                reason: std::format!("not postcard NativeWeights: {e}"),
            })?;
        let bad = |reason: String| BundleError::Weights {
            path: wpath.clone(),
            reason,
        };
        if weights.proposer.len() != manifest.proposer.param_count() {
            return Err(bad(std::format!(
                "proposer has {} parameters, manifest says {}",
                weights.proposer.len(),
                manifest.proposer.param_count()
            )));
        }
        if weights.critics.len() != manifest.critic.ensemble as usize {
            return Err(bad(std::format!(
                "{} critic members, manifest says {}",
                weights.critics.len(),
                manifest.critic.ensemble
            )));
        }
        if weights
            .critics
            .iter()
            .any(|c| c.len() != manifest.critic.net.param_count())
        {
            return Err(bad(std::format!(
                "a critic member does not have {} parameters",
                manifest.critic.net.param_count()
            )));
        }
        if !weights
            .proposer
            .iter()
            .chain(weights.critics.iter().flatten())
            .all(|w| w.is_finite())
        {
            return Err(bad("weights hold NaN or Inf".into()));
        }
        let int8 = match &manifest.int8 {
            None => None,
            Some(spec) => {
                let (qpath, qbytes) = take(FileRole::Int8Weights)?;
                let q = decode_int8(&qpath, &qbytes)?;
                let bad = |what: &str| {
                    BundleError::Weights {
                    path: qpath.clone(),
                    reason: std::format!("{what} does not fit the manifest's network, its scales or its float weights"),
                }
                };
                if q.critics.len() != weights.critics.len() {
                    return Err(bad("the critic member count"));
                }
                let proposer = PackedNet::new(
                    &manifest.proposer,
                    &weights.proposer,
                    &q.proposer,
                    &spec.proposer_scales,
                )
                .map_err(|_| bad("the proposer"))?;
                let critics = q
                    .critics
                    .iter()
                    .zip(&weights.critics)
                    .zip(&spec.critic_scales)
                    .map(|((layers, params), scales)| {
                        PackedNet::new(&manifest.critic.net, params, layers, scales)
                            .map_err(|_| bad("a critic member"))
                    })
                    .collect::<Result<Vec<_>, _>>()?;
                if !q
                    .proposer
                    .iter()
                    .chain(q.critics.iter().flatten())
                    .all(|l| l.scale.iter().all(|s| s.is_finite() && *s > 0.0))
                {
                    return Err(bad("a weight scale (zero or not finite)"));
                }
                Some(PackedInt8 { proposer, critics })
            }
        };
        let onnx = verified
            .into_iter()
            .map(|(role, bytes)| (role, Arc::from(bytes)))
            .collect();
        let f32 = PackedF32::new(&manifest, &weights)
            .map_err(|e| BundleError::Backend(BackendError::from(e)))?;
        Ok(Self {
            dir,
            manifest,
            weights,
            f32,
            int8,
            onnx,
        })
    }

    /// The native weights, as the weights file holds them.
    pub fn weights(&self) -> &NativeWeights {
        &self.weights
    }

    /// Replaces the native weights and packs them again for the native f32
    /// backend (the int8 networks keep the biases they were packed with).
    /// Values are not checked: this is how a test makes a network fail at
    /// run time, which a weights file checked at load cannot.
    pub fn replace_weights(&mut self, weights: NativeWeights) -> Result<(), BundleError> {
        self.f32 = PackedF32::new(&self.manifest, &weights)
            .map_err(|e| BundleError::Backend(BackendError::from(e)))?;
        self.weights = weights;
        Ok(())
    }

    /// The int8 weights as written (not packed), when the bundle has them,
    /// read from the file again (and checked against the manifest again) for
    /// reports: a served bundle keeps only the packed ones.
    pub fn int8_weights(&self) -> Result<Option<Int8Weights>, BundleError> {
        if self.int8.is_none() {
            return Ok(None);
        }
        let entry = self
            .manifest
            .file(FileRole::Int8Weights)
            .map_err(|source| BundleError::Manifest {
                path: self.dir.join(MANIFEST_BIN),
                source,
            })?;
        let bytes = read_verified(&self.dir, entry)?;
        decode_int8(&self.dir.join(entry.name.as_str()), &bytes).map(Some)
    }

    /// Whether the bundle carries int8 models.
    pub fn has_int8(&self) -> bool {
        self.int8.is_some()
    }

    /// The checked bytes of the ONNX file with `role`, and its path (for
    /// messages); `None` for a role that is not an ONNX file of this bundle.
    pub fn onnx(&self, role: FileRole) -> Option<(PathBuf, &[u8])> {
        let (_, bytes) = self.onnx.iter().find(|(r, _)| *r == role)?;
        let name = self.manifest.file(role).ok()?.name.as_str();
        Some((self.dir.join(name), bytes))
    }

    /// The proposer's and each critic member's parameters, packed for the
    /// native f32 kernels (their specs are the manifest's).
    pub fn f32_nets(&self) -> (PackedParams<'_>, Vec<PackedParams<'_>>) {
        let critics = self.f32.critics.iter().map(|c| c.view()).collect();
        (self.f32.proposer.view(), critics)
    }

    /// The native f32 backend on this bundle's weights, for up to `N` rows of
    /// width `W`, its matmul on `isa`.
    pub fn native_backend<const N: usize, const W: usize>(
        &self,
        isa: Isa,
    ) -> Result<std::boxed::Box<NativeBackend<'_, N, W>>, BackendError> {
        let m = &self.manifest;
        let (proposer, critics) = self.f32_nets();
        NativeBackend::new_boxed(isa, &m.proposer, proposer, &m.critic.net, &critics)
    }
}

impl Bundle {
    /// The native int8 backend on this bundle's packed networks, for up to
    /// `N` rows of padded width `W`, on the kernel path `isa`.
    pub fn native_int8_backend<const N: usize, const W: usize>(
        &self,
        isa: Isa,
    ) -> Result<std::boxed::Box<NativeInt8Backend<'_, N, W>>, BundleError> {
        let (proposer, critics) = self.int8_nets()?;
        NativeInt8Backend::new_boxed(isa, proposer, &critics).map_err(BundleError::Backend)
    }

    /// The proposer and each critic member, packed for the int8 kernel.
    pub fn int8_nets(&self) -> Result<(QNet<'_>, Vec<QNet<'_>>), BundleError> {
        let q = self.int8.as_ref().ok_or_else(|| BundleError::NoInt8 {
            dir: self.dir.clone(),
        })?;
        let invalid = |e| BundleError::Backend(BackendError::from(e));
        let critics = q
            .critics
            .iter()
            .map(|c| c.view())
            .collect::<Result<_, _>>()
            .map_err(invalid)?;
        Ok((q.proposer.view().map_err(invalid)?, critics))
    }
}

/// The file of `entry` in `dir`, if its size and SHA-256 are the manifest's.
fn read_verified(dir: &Path, entry: &FileEntry) -> Result<Vec<u8>, BundleError> {
    let path = dir.join(entry.name.as_str());
    let data = read(&path)?;
    let found = Sha256::of(&data);
    if data.len() as u64 != entry.bytes || found != entry.sha256 {
        return Err(BundleError::Checksum {
            path,
            expected_bytes: entry.bytes,
            found_bytes: data.len() as u64,
            expected: entry.sha256,
            found,
        });
    }
    Ok(data)
}

fn decode_int8(path: &Path, bytes: &[u8]) -> Result<Int8Weights, BundleError> {
    postcard::from_bytes(bytes).map_err(|e| BundleError::Weights {
        path: path.to_path_buf(),
        reason: std::format!("not postcard Int8Weights: {e}"),
    })
}

fn read(path: &Path) -> Result<Vec<u8>, BundleError> {
    std::fs::read(path).map_err(|source| BundleError::Io {
        path: path.to_path_buf(),
        source,
    })
}
