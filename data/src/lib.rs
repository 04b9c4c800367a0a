//! OGBench-format `.npz` datasets: `observations` f32 (M, S), `actions` f32
//! (M, A), `terminals` bool or f32 (M,) with 1 on each episode's last row;
//! extra keys (`qpos`, `qvel`, `button_states`, ...) are allowed and ignored.
//!
//! Read in OGBench's compact form: a row is a valid start when it is not an
//! episode's last row, and its next observation is the following row. Any
//! row of an episode can be a goal, its last one included: that observation
//! is where the last valid row's action led.

use npyz::{TypeChar, WriterBuilder};
use serde::Serialize;
use std::io::{BufReader, BufWriter, Write};
use std::path::{Path, PathBuf};
use zip::result::ZipError;

/// Why a dataset file was refused.
#[derive(Debug, thiserror::Error)]
pub enum DatasetError {
    /// The file cannot be opened or is not a zip archive.
    #[error("{path}: cannot read as .npz: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
    /// A required array is absent.
    #[error(
        "{path}: missing array '{key}' (an OGBench dataset has observations, actions, terminals)"
    )]
    MissingKey {
        /// The file.
        path: PathBuf,
        /// The array name.
        key: &'static str,
    },
    /// An array has a dtype the loader does not accept.
    #[error("{path}: '{key}' has dtype {found}, expected {expected}")]
    WrongDtype {
        /// The file.
        path: PathBuf,
        /// The array name.
        key: &'static str,
        /// What was found.
        found: String,
        /// What is accepted.
        expected: &'static str,
    },
    /// Array shapes disagree or have the wrong rank.
    #[error("{path}: {problem}")]
    Shape {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        problem: String,
    },
    /// An array's `.npy` entry is malformed in a way that reading it as
    /// written would cost gigabytes (found by `fuzz/fuzz_targets/npz.rs`).
    #[error("{path}: '{key}' is not a well-formed .npy array: {problem}")]
    Malformed {
        /// The file.
        path: PathBuf,
        /// The array name.
        key: &'static str,
        /// What is wrong.
        problem: String,
    },
    /// An array holds NaN or Inf.
    #[error("{path}: '{key}' holds a non-finite value at row {row}")]
    NonFinite {
        /// The file.
        path: PathBuf,
        /// The array name.
        key: &'static str,
        /// The first bad row.
        row: usize,
    },
    /// No row can start a transition.
    #[error("{path}: no valid transitions (every row is an episode end)")]
    NoTransitions {
        /// The file.
        path: PathBuf,
    },
}

/// A loaded dataset with its episode structure.
#[derive(Debug, Clone)]
pub struct Dataset {
    /// Observation width.
    pub obs_dim: usize,
    /// Action width.
    pub action_dim: usize,
    /// Observations, row-major (rows x obs_dim).
    pub observations: Vec<f32>,
    /// Actions, row-major (rows x action_dim).
    pub actions: Vec<f32>,
    /// 1 on each episode's last row.
    pub terminals: Vec<bool>,
    /// For each row, the last row of its episode (the latest goal a start
    /// in that episode can have).
    pub final_index: Vec<usize>,
    /// Rows that can start a transition.
    pub valid: Vec<usize>,
}

/// What `dpx data inspect` reports.
#[derive(Debug, Serialize)]
pub struct DatasetSummary {
    /// The file.
    pub path: String,
    /// Number of rows.
    pub rows: usize,
    /// Number of episodes.
    pub episodes: usize,
    /// Number of valid transitions.
    pub transitions: usize,
    /// Observation width.
    pub obs_dim: usize,
    /// Action width.
    pub action_dim: usize,
    /// Shortest and longest episode.
    pub episode_len: [usize; 2],
    /// Per-dimension observation min and max.
    pub obs_range: Vec<[f32; 2]>,
    /// Fraction of action entries at +-1 (clipped).
    pub action_clip_fraction: f64,
    /// Problems that do not prevent loading.
    pub warnings: Vec<String>,
}

impl Dataset {
    /// Builds a dataset from arrays, checking what a file would be checked for.
    pub fn from_arrays(
        path: &Path,
        obs_dim: usize,
        observations: Vec<f32>,
        action_dim: usize,
        actions: Vec<f32>,
        terminals: Vec<bool>,
    ) -> Result<Self, DatasetError> {
        let shape = |problem: String| DatasetError::Shape {
            path: path.to_path_buf(),
            problem,
        };
        if obs_dim == 0 || action_dim == 0 {
            return Err(shape(
                "observations and actions must be 2-D with non-zero width".into(),
            ));
        }
        let rows = observations.len() / obs_dim;
        if actions.len() / action_dim != rows || terminals.len() != rows {
            return Err(shape(format!(
                "row counts differ: observations {rows}, actions {}, terminals {}",
                actions.len() / action_dim,
                terminals.len()
            )));
        }
        for (key, data, w) in [
            ("observations", &observations, obs_dim),
            ("actions", &actions, action_dim),
        ] {
            if let Some(i) = data.iter().position(|v| !v.is_finite()) {
                return Err(DatasetError::NonFinite {
                    path: path.to_path_buf(),
                    key,
                    row: i / w,
                });
            }
        }
        // A dataset cut mid-episode still ends its last episode at the last row.
        let mut final_index = vec![0; rows];
        let mut end = rows.saturating_sub(1);
        for i in (0..rows).rev() {
            if terminals[i] {
                end = i;
            }
            final_index[i] = end;
        }
        let valid: Vec<usize> = (0..rows)
            .filter(|&i| !terminals[i] && i + 1 < rows)
            .collect();
        if valid.is_empty() {
            return Err(DatasetError::NoTransitions {
                path: path.to_path_buf(),
            });
        }
        Ok(Self {
            obs_dim,
            action_dim,
            observations,
            actions,
            terminals,
            final_index,
            valid,
        })
    }

    /// Loads and checks an OGBench-format `.npz`.
    pub fn load(path: impl AsRef<Path>) -> Result<Self, DatasetError> {
        let path = path.as_ref();
        let io = |source| DatasetError::Io {
            path: path.to_path_buf(),
            source,
        };
        let file = std::fs::File::open(path).map_err(io)?;
        let mut npz = zip::ZipArchive::new(BufReader::new(file)).map_err(|e| io(zip_io(e)))?;
        let (obs, obs_shape) = read_f32(&mut npz, path, "observations")?;
        let (act, act_shape) = read_f32(&mut npz, path, "actions")?;
        let terminals = read_flags(&mut npz, path, "terminals")?;
        let shape = |problem: String| DatasetError::Shape {
            path: path.to_path_buf(),
            problem,
        };
        if obs_shape.len() != 2 || act_shape.len() != 2 {
            return Err(shape(format!(
                "observations {obs_shape:?} and actions {act_shape:?} must be 2-D"
            )));
        }
        Self::from_arrays(
            path,
            obs_shape[1] as usize,
            obs,
            act_shape[1] as usize,
            act,
            terminals,
        )
    }

    /// Writes the dataset as OGBench-format `.npz` (f32 arrays).
    pub fn save(&self, path: impl AsRef<Path>) -> std::io::Result<()> {
        let rows = self.rows() as u64;
        let mut npz = NpzWriter::create(path)?;
        for (key, data, w) in [
            ("observations", &self.observations, self.obs_dim),
            ("actions", &self.actions, self.action_dim),
        ] {
            npz.array(key, &[rows, w as u64], data.iter().copied())?;
        }
        let terminals = self.terminals.iter().map(|&t| t as u8 as f32);
        npz.array("terminals", &[rows], terminals)?;
        npz.finish()
    }

    /// Number of rows.
    pub fn rows(&self) -> usize {
        self.terminals.len()
    }

    /// Observation of row `i`.
    pub fn obs(&self, i: usize) -> &[f32] {
        &self.observations[i * self.obs_dim..(i + 1) * self.obs_dim]
    }

    /// Action of row `i`.
    pub fn action(&self, i: usize) -> &[f32] {
        &self.actions[i * self.action_dim..(i + 1) * self.action_dim]
    }

    /// Per-dimension mean and standard deviation of the observations (std floored at 1e-3).
    pub fn obs_stats(&self) -> (Vec<f32>, Vec<f32>) {
        let d = self.obs_dim;
        let n = self.rows() as f64;
        let mut mean = vec![0f64; d];
        let mut sq = vec![0f64; d];
        for row in self.observations.chunks_exact(d) {
            for k in 0..d {
                mean[k] += row[k] as f64;
                sq[k] += (row[k] as f64).powi(2);
            }
        }
        let mean: Vec<f64> = mean.iter().map(|m| m / n).collect();
        let std = sq
            .iter()
            .zip(&mean)
            .map(|(s, m)| ((s / n - m * m).max(0.0).sqrt().max(1e-3)) as f32)
            .collect();
        (mean.iter().map(|&m| m as f32).collect(), std)
    }

    /// A report for people and machines.
    pub fn summary(&self, path: &Path) -> DatasetSummary {
        let mut lens = Vec::new();
        let mut start = 0;
        for i in 0..self.rows() {
            if self.terminals[i] || i + 1 == self.rows() {
                lens.push(i + 1 - start);
                start = i + 1;
            }
        }
        let mut warnings = Vec::new();
        if !self.terminals.last().copied().unwrap_or(true) {
            warnings.push(
                "the last row is not marked terminal: the last episode may be truncated".into(),
            );
        }
        let mut range = vec![[f32::INFINITY, f32::NEG_INFINITY]; self.obs_dim];
        for row in self.observations.chunks_exact(self.obs_dim) {
            for (r, v) in range.iter_mut().zip(row) {
                r[0] = r[0].min(*v);
                r[1] = r[1].max(*v);
            }
        }
        let clipped = self.actions.iter().filter(|a| a.abs() >= 1.0).count();
        if self.actions.iter().any(|a| a.abs() > 1.0) {
            warnings.push("some actions lie outside [-1, 1]".into());
        }
        DatasetSummary {
            path: path.display().to_string(),
            rows: self.rows(),
            episodes: lens.len(),
            transitions: self.valid.len(),
            obs_dim: self.obs_dim,
            action_dim: self.action_dim,
            episode_len: [
                lens.iter().copied().min().unwrap_or(0),
                lens.iter().copied().max().unwrap_or(0),
            ],
            obs_range: range,
            action_clip_fraction: clipped as f64 / self.actions.len().max(1) as f64,
            warnings,
        }
    }
}

/// Writes `.npz` archives as `numpy.savez_compressed` does: one deflated
/// `KEY.npy` entry per array.
pub struct NpzWriter {
    zip: zip::ZipWriter<BufWriter<std::fs::File>>,
}

impl NpzWriter {
    /// Starts the archive at `path` (replacing any file there).
    pub fn create(path: impl AsRef<Path>) -> std::io::Result<Self> {
        let file = BufWriter::new(std::fs::File::create(path)?);
        Ok(Self {
            zip: zip::ZipWriter::new(file),
        })
    }

    /// Adds array `key` of `shape` (row-major), its dtype `T`'s own.
    pub fn array<T: npyz::AutoSerialize>(
        &mut self,
        key: &str,
        shape: &[u64],
        data: impl IntoIterator<Item = T>,
    ) -> std::io::Result<()> {
        let options = zip::write::SimpleFileOptions::default()
            .compression_method(zip::CompressionMethod::Deflated);
        self.zip
            .start_file(format!("{key}.npy"), options)
            .map_err(zip_io)?;
        let mut w = npyz::WriteOptions::new()
            .default_dtype()
            .shape(shape)
            .writer(&mut self.zip)
            .begin_nd()?;
        w.extend(data)?;
        w.finish()
    }

    /// Writes the archive's directory: without it the file is not an archive.
    pub fn finish(self) -> std::io::Result<()> {
        self.zip.finish().map_err(zip_io)?.flush()
    }
}

/// zip's error as the I/O error it wraps, or as invalid data.
fn zip_io(e: ZipError) -> std::io::Error {
    match e {
        ZipError::Io(e) => e,
        e => std::io::Error::new(std::io::ErrorKind::InvalidData, e),
    }
}

type Archive = zip::ZipArchive<BufReader<std::fs::File>>;

/// The largest `.npy` header accepted: NumPy's own limit (`numpy.lib.format`,
/// since 1.24), far above any real header. npyz allocates the length a
/// header declares before reading it, so a 1 kB file could ask for 4 GB.
const MAX_NPY_HEADER: u64 = 10_000;

/// Refuses the entry of array `key` when its `.npy` header declares more
/// than [`MAX_NPY_HEADER`] bytes; a missing or unreadable entry is left to
/// [`array`] to report.
fn check_header(npz: &mut Archive, path: &Path, key: &'static str) -> Result<(), DatasetError> {
    use std::io::Read;
    let Ok(entry) = npz.by_name(&format!("{key}.npy")) else {
        return Ok(());
    };
    // Magic (6 bytes), version (2), header length (u16 in version 1, u32 after).
    let mut head = Vec::with_capacity(12);
    entry
        .take(12)
        .read_to_end(&mut head)
        .map_err(|source| DatasetError::Io {
            path: path.to_path_buf(),
            source,
        })?;
    let len = match head.as_slice() {
        [0x93, b'N', b'U', b'M', b'P', b'Y', 1, _, a, b, ..] => u16::from_le_bytes([*a, *b]) as u64,
        [0x93, b'N', b'U', b'M', b'P', b'Y', _, _, a, b, c, d] => {
            u32::from_le_bytes([*a, *b, *c, *d]) as u64
        }
        _ => return Ok(()),
    };
    if len > MAX_NPY_HEADER {
        return Err(DatasetError::Malformed {
            path: path.to_path_buf(),
            key,
            problem: format!("its header declares {len} bytes (at most {MAX_NPY_HEADER})"),
        });
    }
    Ok(())
}

/// Every element of `arr`, in a vector that grows with what is actually
/// read: npyz's `into_vec` reserves what the header's shape declares first,
/// which a few bytes can set to terabytes.
fn read_all<T: npyz::Deserialize>(
    arr: npyz::NpyFile<impl std::io::Read>,
) -> std::io::Result<Vec<T>> {
    let mut out = Vec::new();
    let data = arr
        .data::<T>()
        .map_err(|e| std::io::Error::new(std::io::ErrorKind::InvalidData, e))?;
    for x in data {
        out.push(x?);
    }
    Ok(out)
}

/// The array `key`, or the error that names what is missing.
fn array<'a>(
    npz: &'a mut Archive,
    path: &Path,
    key: &'static str,
) -> Result<npyz::NpyFile<impl std::io::Read + 'a>, DatasetError> {
    let io = |source| DatasetError::Io {
        path: path.to_path_buf(),
        source,
    };
    check_header(npz, path, key)?;
    match npz.by_name(&format!("{key}.npy")) {
        Ok(entry) => npyz::NpyFile::new(entry).map_err(io),
        Err(ZipError::FileNotFound) => Err(DatasetError::MissingKey {
            path: path.to_path_buf(),
            key,
        }),
        Err(e) => Err(io(zip_io(e))),
    }
}

fn read_f32(
    npz: &mut Archive,
    path: &Path,
    key: &'static str,
) -> Result<(Vec<f32>, Vec<u64>), DatasetError> {
    let io = |source| DatasetError::Io {
        path: path.to_path_buf(),
        source,
    };
    let arr = array(npz, path, key)?;
    let dtype = arr.dtype();
    let ok = matches!(&dtype, npyz::DType::Plain(t) if t.type_char() == TypeChar::Float && t.size_field() == 4);
    if !ok {
        return Err(DatasetError::WrongDtype {
            path: path.to_path_buf(),
            key,
            found: dtype.descr(),
            expected: "float32",
        });
    }
    let shape = arr.shape().to_vec();
    Ok((read_all::<f32>(arr).map_err(io)?, shape))
}

fn read_flags(
    npz: &mut Archive,
    path: &Path,
    key: &'static str,
) -> Result<Vec<bool>, DatasetError> {
    let io = |source| DatasetError::Io {
        path: path.to_path_buf(),
        source,
    };
    let arr = array(npz, path, key)?;
    let dtype = arr.dtype();
    let wrong = || DatasetError::WrongDtype {
        path: path.to_path_buf(),
        key,
        found: dtype.descr(),
        expected: "bool or float32",
    };
    let npyz::DType::Plain(t) = &dtype else {
        return Err(wrong());
    };
    if arr.shape().len() != 1 {
        return Err(DatasetError::Shape {
            path: path.to_path_buf(),
            problem: format!("'{key}' has shape {:?}, expected 1-D", arr.shape()),
        });
    }
    match (t.type_char(), t.size_field()) {
        (TypeChar::Bool, _) => read_all::<bool>(arr).map_err(io),
        (TypeChar::Float, 4) => {
            let v = read_all::<f32>(arr).map_err(io)?;
            Ok(v.into_iter().map(|x| x > 0.5).collect())
        }
        _ => Err(wrong()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_header_that_declares_gigabytes_is_refused_before_it_is_read() {
        // A 998-byte archive found by the npz fuzz target: its actions
        // header declares 2.3 GB, which npyz would have allocated.
        let bytes = include_bytes!("../../fuzz/regressions/npz/header-declares-2gb");
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("bad.npz");
        std::fs::write(&path, bytes).unwrap();
        match Dataset::load(&path) {
            Err(DatasetError::Malformed { key, problem, .. }) => {
                assert_eq!(key, "actions");
                assert!(problem.contains("at most 10000"), "{problem}");
            }
            other => panic!("expected Malformed, got {other:?}"),
        }
    }
}
