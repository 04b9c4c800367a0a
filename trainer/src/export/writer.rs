//! Writing a bundle: the f32 and int8 ONNX graphs, the native weights, the
//! int8 weights and the manifest that lists them, each file checksummed.
//! The format's reader is [`dpx_edge::bundle`]; the writer loads what it
//! wrote back through it, so a bundle that leaves here is one the edge takes.

use super::onnx::{self, Int8Net};
use super::ExportError;
use dpx_edge::bundle::{Bundle, MANIFEST_BIN, MANIFEST_JSON};
use dpx_shared::manifest::{FileEntry, FileRole, Int8Spec, Manifest, Sha256};
use dpx_shared::weights::{Int8Weights, NativeWeights};
use std::path::Path;

/// Writes the bundle into `dir`: every file of `manifest` (whose `files` list
/// is filled here), int8 files when `int8` is given. Returns the manifest
/// written, after loading the bundle back as the edge would.
pub fn write(
    dir: &Path,
    mut manifest: Manifest,
    weights: &NativeWeights,
    int8: Option<(Int8Spec, Int8Weights)>,
) -> Result<Manifest, ExportError> {
    let io = |path: &Path| {
        let path = path.to_path_buf();
        move |source| ExportError::Io { path, source }
    };
    std::fs::create_dir_all(dir).map_err(io(dir))?;
    let members: Vec<&[f32]> = weights.critics.iter().map(|c| c.as_slice()).collect();
    let mut files = vec![
        (
            FileRole::ProposerOnnx,
            "proposer.onnx",
            onnx::proposer(&manifest.proposer, &weights.proposer, None),
        ),
        (
            FileRole::CriticOnnx,
            "critic.onnx",
            onnx::critic(&manifest.critic.net, &members, None),
        ),
        (
            FileRole::NativeWeights,
            "weights.postcard",
            encode(weights)?,
        ),
    ];
    manifest.int8 = None;
    if let Some((spec, q)) = int8 {
        let pnet = Int8Net {
            layers: &q.proposer,
            act_scales: &spec.proposer_scales,
        };
        let cnets: Vec<Int8Net> = q
            .critics
            .iter()
            .zip(&spec.critic_scales)
            .map(|(layers, s)| Int8Net {
                layers,
                act_scales: s,
            })
            .collect();
        files.push((
            FileRole::ProposerInt8Onnx,
            "proposer.int8.onnx",
            onnx::proposer(&manifest.proposer, &weights.proposer, Some(pnet)),
        ));
        files.push((
            FileRole::CriticInt8Onnx,
            "critic.int8.onnx",
            onnx::critic(&manifest.critic.net, &members, Some(&cnets)),
        ));
        files.push((FileRole::Int8Weights, "weights.int8.postcard", encode(&q)?));
        manifest.int8 = Some(spec);
    }
    manifest.files.clear();
    for (role, name, bytes) in files {
        let path = dir.join(name);
        std::fs::write(&path, &bytes).map_err(io(&path))?;
        let entry = FileEntry {
            role,
            name: heapless::String::try_from(name).map_err(|_| ExportError::Invalid {
                reason: "file name too long".into(),
            })?,
            bytes: bytes.len() as u64,
            sha256: Sha256::of(&bytes),
        };
        manifest
            .files
            .push(entry)
            .map_err(|_| ExportError::Invalid {
                reason: "more files than MAX_FILES".into(),
            })?;
    }
    let mpath = dir.join(MANIFEST_BIN);
    manifest
        .validate()
        .map_err(|source| ExportError::Manifest {
            path: mpath.clone(),
            source,
        })?;
    let bin = postcard::to_allocvec(&manifest).map_err(|e| ExportError::Invalid {
        reason: format!("{e}"),
    })?;
    std::fs::write(&mpath, bin).map_err(io(&mpath))?;
    let jpath = dir.join(MANIFEST_JSON);
    let json = serde_json::to_string_pretty(&manifest).map_err(|e| ExportError::Invalid {
        reason: format!("{e}"),
    })?;
    std::fs::write(&jpath, json).map_err(io(&jpath))?;
    Ok(Bundle::load(dir)?.manifest)
}

fn encode<T: serde::Serialize>(v: &T) -> Result<Vec<u8>, ExportError> {
    postcard::to_allocvec(v).map_err(|e| ExportError::Invalid {
        reason: format!("{e}"),
    })
}
