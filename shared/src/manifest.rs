//! The bundle manifest: the one place where a bundle's dimensions, network
//! shapes, flow steps, default N, normalization statistics and file checksums
//! are written down. The trainer writes it (postcard for the edge, JSON for
//! people); the edge refuses a bundle whose manifest it does not match.
//!
//! Capacities are explicit (`heapless`), so the edge can decode a manifest
//! without an allocator.

use core::fmt;
use heapless::{String, Vec};
use serde::{Deserialize, Serialize};

/// Bumped whenever a field changes meaning; the edge refuses other versions.
pub const SCHEMA_VERSION: u32 = 3;
/// Largest observation or goal dimension a bundle may have: OGBench's
/// widest state-based environments (puzzle-4x6, 115) fit.
pub const MAX_DIM: usize = 128;
/// Largest action dimension a bundle may have.
pub const MAX_ACTION: usize = 16;
/// Largest number of hidden layers in one network.
pub const MAX_LAYERS: usize = 8;
/// Largest number of files a bundle lists.
pub const MAX_FILES: usize = 8;
/// Largest critic ensemble.
pub const MAX_ENSEMBLE: usize = 4;
/// Most linear layers in one network: the hidden layers and the output layer.
pub const MAX_LINEAR: usize = MAX_LAYERS + 1;
/// Euler steps K of the proposer's flow unless a bundle says otherwise: the
/// method's 10, also what the Q-learning critic's backup samples with.
pub const DEFAULT_FLOW_STEPS: u32 = 10;
/// Most Euler steps a manifest may ask for: a decision's cost grows with
/// them, and far more than the method's 10 only stalls a server.
pub const MAX_FLOW_STEPS: u32 = 1000;
/// Zero point of every quantized activation (uint8): 128 stands for 0.0, so
/// the activation grid is symmetric like the weights'.
pub const ACT_ZERO_POINT: u8 = 128;

/// Shape of one MLP: `input -> hidden[0] -> ... -> output`.
///
/// Every hidden layer is Linear -> exact (erf) GELU -> LayerNorm; the last
/// layer is a plain Linear. The flat parameter layout, shared by the native
/// weights file and every kernel, is per layer: weight `[in][out]` row-major,
/// bias `[out]`, then for hidden layers LayerNorm gamma `[out]` and beta `[out]`.
#[derive(Serialize, Deserialize, Debug, Clone, PartialEq)]
pub struct NetSpec {
    /// Input width.
    pub input: u32,
    /// Hidden widths, first to last.
    pub hidden: Vec<u32, MAX_LAYERS>,
    /// Output width.
    pub output: u32,
    /// LayerNorm epsilon.
    pub layer_norm_eps: f32,
}

/// One linear layer of a [`NetSpec`], with where its parameters start.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct LayerShape {
    /// Input width.
    pub input: usize,
    /// Output width.
    pub output: usize,
    /// Whether GELU and LayerNorm follow (every layer but the last).
    pub hidden: bool,
    /// Offset of this layer's weight in the flat parameter vector.
    pub offset: usize,
}

/// Where a layer's parameters lie in the flat vector: the weight `[input]
/// [output]` row-major, the bias, then for hidden layers LayerNorm's gamma
/// and beta. The one place that spells out the layout; the ranges assume a
/// spec that [`NetSpec::check_widths`] accepted.
impl LayerShape {
    /// The weight, `input * output` entries, `[i][o]` at `i * output + o`.
    pub const fn weights(&self) -> core::ops::Range<usize> {
        self.offset..self.offset + self.input * self.output
    }

    /// The bias, `output` entries.
    pub const fn bias(&self) -> core::ops::Range<usize> {
        let start = self.weights().end;
        start..start + self.output
    }

    /// LayerNorm's gamma, `output` entries (empty for the last layer).
    pub const fn gamma(&self) -> core::ops::Range<usize> {
        let start = self.bias().end;
        start..start + if self.hidden { self.output } else { 0 }
    }

    /// LayerNorm's beta, as [`Self::gamma`].
    pub const fn beta(&self) -> core::ops::Range<usize> {
        let g = self.gamma();
        g.end..g.end + (g.end - g.start)
    }

    /// Number of parameters of this layer (weight, bias, LayerNorm affine),
    /// saturating at `usize::MAX`: a spec too big to address compares unequal
    /// to any real parameter count ([`NetSpec::check_widths`] refuses it).
    pub const fn param_count(&self) -> usize {
        let affine = if self.hidden {
            self.output.saturating_mul(2)
        } else {
            0
        };
        self.input
            .saturating_mul(self.output)
            .saturating_add(self.output)
            .saturating_add(affine)
    }
}

impl NetSpec {
    /// Builds a spec; fails if there are more than [`MAX_LAYERS`] hidden
    /// layers or [`Self::check_widths`] refuses the widths.
    pub fn new(input: usize, hidden: &[usize], output: usize) -> Result<Self, ManifestError> {
        let width = |w: usize| u32::try_from(w).map_err(|_| ManifestError::Width);
        let mut h = Vec::new();
        for &w in hidden {
            h.push(width(w)?)
                .map_err(|_| ManifestError::TooManyLayers)?;
        }
        let spec = Self {
            input: width(input)?,
            hidden: h,
            output: width(output)?,
            layer_norm_eps: 1e-6,
        };
        spec.check_widths()?;
        Ok(spec)
    }

    /// Every width at least 1, and a parameter count this target can address.
    pub fn check_widths(&self) -> Result<(), ManifestError> {
        let mut widths = core::iter::once(self.input)
            .chain(self.hidden.iter().copied())
            .chain(core::iter::once(self.output));
        if widths.any(|w| w == 0) {
            return Err(ManifestError::Width);
        }
        let layer = |l: LayerShape| {
            let affine = if l.hidden {
                l.output.checked_mul(2)?
            } else {
                0
            };
            l.input
                .checked_mul(l.output)?
                .checked_add(l.output)?
                .checked_add(affine)
        };
        self.layers()
            .try_fold(0usize, |total, l| total.checked_add(layer(l)?))
            .map(|_| ())
            .ok_or(ManifestError::Width)
    }

    /// The layers in order, with parameter offsets.
    pub fn layers(&self) -> impl Iterator<Item = LayerShape> + '_ {
        let widths = core::iter::once(self.input)
            .chain(self.hidden.iter().copied())
            .chain(core::iter::once(self.output));
        let mut prev = None;
        let mut offset = 0usize;
        let last = self.hidden.len();
        widths.enumerate().filter_map(move |(i, w)| {
            let out = match prev.replace(w) {
                None => return None,
                Some(inp) => LayerShape {
                    input: inp as usize,
                    output: w as usize,
                    hidden: i - 1 < last,
                    offset,
                },
            };
            offset = offset.saturating_add(out.param_count());
            Some(out)
        })
    }

    /// Total number of parameters, saturating like
    /// [`LayerShape::param_count`].
    pub fn param_count(&self) -> usize {
        self.layers()
            .fold(0usize, |t, l| t.saturating_add(l.param_count()))
    }

    /// The widest layer (input, hidden or output).
    pub fn max_width(&self) -> usize {
        let h = self.hidden.iter().copied().max().unwrap_or(0);
        h.max(self.input).max(self.output) as usize
    }
}

/// Which critic a bundle carries; decides what its output means.
#[derive(Serialize, Deserialize, Debug, Clone, Copy, PartialEq, Eq)]
pub enum CriticKind {
    /// Q-learning with proposer-sampled targets; output is Q.
    QLearning,
    /// Implicit Q-learning; output is Q.
    Iql,
    /// Transitive RL; output is the logit of Q = gamma^distance.
    Transitive,
}

/// The critic ensemble: `ensemble` networks of the same shape, aggregated by min.
#[derive(Serialize, Deserialize, Debug, Clone, PartialEq)]
pub struct CriticSpec {
    /// How the critic was trained.
    pub kind: CriticKind,
    /// Number of members (twin critic: 2).
    pub ensemble: u32,
    /// Shape of each member; input is `[obs, goal, action]`, output 1.
    pub net: NetSpec,
}

/// Standardization applied to observations and goals before the networks:
/// `(x - mean) / std`.
#[derive(Serialize, Deserialize, Debug, Clone, PartialEq)]
pub struct Normalization {
    /// Per-dimension observation mean.
    pub obs_mean: Vec<f32, MAX_DIM>,
    /// Per-dimension observation standard deviation (never zero).
    pub obs_std: Vec<f32, MAX_DIM>,
    /// Per-dimension goal mean.
    pub goal_mean: Vec<f32, MAX_DIM>,
    /// Per-dimension goal standard deviation (never zero).
    pub goal_std: Vec<f32, MAX_DIM>,
}

/// `(x - mean) / std` per dimension into `out` (as many as `x` has): the
/// one standardization that training, export and every edge backend apply,
/// written once so that their inputs agree to the bit.
pub fn standardize(x: &[f32], mean: &[f32], std: &[f32], out: &mut [f32]) {
    for (((o, v), m), s) in out.iter_mut().zip(x).zip(mean).zip(std) {
        *o = (v - m) / s;
    }
}

/// What a bundle file holds.
#[derive(Serialize, Deserialize, Debug, Clone, Copy, PartialEq, Eq)]
pub enum FileRole {
    /// f32 ONNX of the proposer velocity field.
    ProposerOnnx,
    /// f32 ONNX of the critic ensemble (output `[batch, ensemble]`).
    CriticOnnx,
    /// postcard [`crate::weights::NativeWeights`] for the native kernels.
    NativeWeights,
    /// int8 ONNX of the proposer (integer matmuls, f32 GELU and LayerNorm).
    ProposerInt8Onnx,
    /// int8 ONNX of the critic ensemble.
    CriticInt8Onnx,
    /// postcard [`crate::weights::Int8Weights`]: int8 weights and their
    /// per-channel scales (biases and LayerNorm stay in the native weights).
    Int8Weights,
}

/// A SHA-256 digest; hex in JSON, raw bytes in postcard.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Sha256(pub [u8; 32]);

impl Sha256 {
    /// The digest of `bytes`: how the exporter checksums a bundle's files,
    /// the edge verifies them, and a checkpoint names its dataset.
    pub fn of(bytes: &[u8]) -> Self {
        use sha2::Digest;
        Self(sha2::Sha256::digest(bytes).into())
    }
}

/// A file of the bundle with its checksum.
#[derive(Serialize, Deserialize, Debug, Clone, PartialEq)]
pub struct FileEntry {
    /// What the file holds.
    pub role: FileRole,
    /// File name inside the bundle folder.
    pub name: String<64>,
    /// Size in bytes.
    pub bytes: u64,
    /// SHA-256 of the whole file.
    pub sha256: Sha256,
}

/// Which contexts the activation scales of an int8 bundle were calibrated on.
#[derive(Serialize, Deserialize, Debug, Clone, PartialEq)]
pub struct Calibration {
    /// Where the contexts came from: the dataset file name, or `synthetic`.
    pub source: String<128>,
    /// Number of (observation, goal) contexts.
    pub contexts: u32,
    /// Candidates per context; every Euler step of every candidate feeds the
    /// proposer's statistics, every candidate the critic's.
    pub candidates: u32,
    /// Seed of the context draw and of the candidate noise.
    pub seed: u64,
}

/// int8 quantization of both networks.
///
/// Every linear layer computes `y = (acc as f32) * (s_x * s_w[o]) + b[o]`
/// with `acc = sum_i (q_x[i] - 128) * q_w[i][o]` in i32, where
/// `q_x = clamp(round_ties_even(x * (1 / s_x)) + 128, 0, 255)` (uint8,
/// zero point [`ACT_ZERO_POINT`]) and `q_w` is symmetric int8 per output
/// channel with scales `s_w`. GELU and LayerNorm stay f32. A hidden layer's
/// input `x` is the previous LayerNorm's output divided per channel by the
/// layer's smoothing factors (the weights carry them); the exported graphs
/// and the kernel fold both the factors and `1 / s_x` into that LayerNorm's
/// gamma and beta. The activation scales `s_x` are written here;
/// weights, `s_w` and the smoothing factors are in the
/// [`FileRole::Int8Weights`] file.
#[derive(Serialize, Deserialize, Debug, Clone, PartialEq)]
pub struct Int8Spec {
    /// Input activation scale of each proposer layer, first to last.
    pub proposer_scales: Vec<f32, MAX_LINEAR>,
    /// The same per critic member.
    pub critic_scales: Vec<Vec<f32, MAX_LINEAR>, MAX_ENSEMBLE>,
    /// What the scales were calibrated on.
    pub calibration: Calibration,
}

/// Where the bundle came from, so that a result can be traced to its run.
#[derive(Serialize, Deserialize, Debug, Clone, PartialEq)]
pub struct Provenance {
    /// Dataset file name.
    pub dataset: String<128>,
    /// SHA-256 of the dataset file.
    pub dataset_sha256: Sha256,
    /// Training seed.
    pub seed: u64,
    /// Proposer training steps.
    pub proposer_steps: u64,
    /// Critic training steps.
    pub critic_steps: u64,
    /// Version of the trainer that wrote the bundle.
    pub dpx_version: String<16>,
}

/// Everything the edge needs to know about a bundle.
#[derive(Serialize, Deserialize, Debug, Clone, PartialEq)]
pub struct Manifest {
    /// Must equal [`SCHEMA_VERSION`].
    pub schema_version: u32,
    /// Environment the bundle was trained for.
    pub env: String<32>,
    /// Observation dimension.
    pub obs_dim: u32,
    /// Goal dimension.
    pub goal_dim: u32,
    /// Action dimension; actions lie in `[-1, 1]`.
    pub action_dim: u32,
    /// Velocity field `v(s, g, x_t, t)`; input `[obs, goal, x_t, t]`.
    pub proposer: NetSpec,
    /// Critic ensemble.
    pub critic: CriticSpec,
    /// Euler steps K of the flow.
    pub flow_steps: u32,
    /// Number of candidates N when a request does not choose.
    pub default_n: u32,
    /// Seed of the candidate-noise generator (see [`crate::noise`]).
    pub noise_seed: u64,
    /// Input standardization.
    pub normalization: Normalization,
    /// int8 quantization, when the bundle carries int8 models.
    pub int8: Option<Int8Spec>,
    /// Files of the bundle with checksums.
    pub files: Vec<FileEntry, MAX_FILES>,
    /// Training provenance.
    pub provenance: Provenance,
}

/// Why a manifest was refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ManifestError {
    /// The bytes are not a postcard manifest.
    Decode,
    /// The manifest does not fit the encode buffer.
    Encode,
    /// `schema_version` is not the one this build understands.
    Schema {
        /// Version found in the bundle.
        found: u32,
    },
    /// A dimension is zero or above the compiled capacity.
    DimOutOfRange,
    /// Network input/output widths do not match the dims.
    NetShape,
    /// Normalization vectors have the wrong length or a zero/non-finite std.
    Normalization,
    /// Ensemble size is zero or above [`MAX_ENSEMBLE`].
    Ensemble,
    /// `flow_steps` is not in `1..=MAX_FLOW_STEPS`, or `default_n` not in
    /// `1..=`[`crate::wire::MAX_N`].
    Steps,
    /// More hidden layers than [`MAX_LAYERS`].
    TooManyLayers,
    /// A network width is zero or its parameters overflow this target's
    /// address space.
    Width,
    /// A required file role is missing.
    MissingFile(FileRole),
    /// int8 activation scales are missing, extra, zero or not finite.
    Quantization,
    /// A network's LayerNorm epsilon is not finite and positive.
    LayerNormEps,
}

impl fmt::Display for ManifestError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Decode => write!(f, "manifest is not valid postcard"),
            Self::Encode => write!(f, "manifest does not fit the buffer"),
            Self::Schema { found } => {
                write!(
                    f,
                    "manifest schema {found}, this build reads {SCHEMA_VERSION}"
                )
            }
            Self::DimOutOfRange => write!(
                f,
                "a dimension is zero or above capacity (obs/goal {MAX_DIM}, action {MAX_ACTION})"
            ),
            Self::NetShape => write!(f, "network widths do not match obs/goal/action dims"),
            Self::Normalization => write!(f, "normalization statistics are malformed"),
            Self::Ensemble => write!(f, "critic ensemble must have 1..={MAX_ENSEMBLE} members"),
            Self::Steps => write!(
                f,
                "flow_steps must be in 1..={MAX_FLOW_STEPS} and default_n in 1..={}",
                crate::wire::MAX_N
            ),
            Self::TooManyLayers => write!(f, "more than {MAX_LAYERS} hidden layers"),
            Self::Width => write!(
                f,
                "a network width is zero, or its parameters do not fit this target's memory"
            ),
            Self::MissingFile(r) => write!(f, "bundle lists no {r:?} file"),
            Self::Quantization => write!(
                f,
                "int8 activation scales do not match the networks or are not positive"
            ),
            Self::LayerNormEps => write!(f, "a LayerNorm epsilon is not finite and positive"),
        }
    }
}

impl core::error::Error for ManifestError {}

impl Manifest {
    /// Checks internal consistency: [`Self::validate_shapes`] and every
    /// required file listed (the int8 files when the bundle is quantized).
    pub fn validate(&self) -> Result<(), ManifestError> {
        self.validate_shapes()?;
        for role in [
            FileRole::ProposerOnnx,
            FileRole::CriticOnnx,
            FileRole::NativeWeights,
        ] {
            self.file(role)?;
        }
        if self.int8.is_some() {
            for role in [
                FileRole::ProposerInt8Onnx,
                FileRole::CriticInt8Onnx,
                FileRole::Int8Weights,
            ] {
                self.file(role)?;
            }
        }
        Ok(())
    }

    /// Checks what a decision needs: schema, dims within capacity, network
    /// shapes that fit the dims, positive LayerNorm epsilons, usable
    /// normalization, positive K and N.
    pub fn validate_shapes(&self) -> Result<(), ManifestError> {
        if self.schema_version != SCHEMA_VERSION {
            return Err(ManifestError::Schema {
                found: self.schema_version,
            });
        }
        let (o, g, a) = (
            self.obs_dim as usize,
            self.goal_dim as usize,
            self.action_dim as usize,
        );
        if o == 0 || g == 0 || a == 0 || o > MAX_DIM || g > MAX_DIM || a > MAX_ACTION {
            return Err(ManifestError::DimOutOfRange);
        }
        let p = &self.proposer;
        p.check_widths()?;
        self.critic.net.check_widths()?;
        if p.input as usize != o + g + a + 1 || p.output as usize != a {
            return Err(ManifestError::NetShape);
        }
        let c = &self.critic.net;
        if c.input as usize != o + g + a || c.output != 1 {
            return Err(ManifestError::NetShape);
        }
        // 0 divides a constant row by zero; NaN or infinity spoils every row.
        let ok_eps = |net: &NetSpec| net.layer_norm_eps.is_finite() && net.layer_norm_eps > 0.0;
        if !ok_eps(p) || !ok_eps(c) {
            return Err(ManifestError::LayerNormEps);
        }
        if self.critic.ensemble == 0 || self.critic.ensemble as usize > MAX_ENSEMBLE {
            return Err(ManifestError::Ensemble);
        }
        if !(1..=MAX_FLOW_STEPS).contains(&self.flow_steps)
            || self.default_n == 0
            || self.default_n as usize > crate::wire::MAX_N
        {
            return Err(ManifestError::Steps);
        }
        let n = &self.normalization;
        let ok_std = |v: &[f32]| v.iter().all(|s| s.is_finite() && *s > 0.0);
        let ok_mean = |v: &[f32]| v.iter().all(|m| m.is_finite());
        if n.obs_mean.len() != o
            || n.obs_std.len() != o
            || n.goal_mean.len() != g
            || n.goal_std.len() != g
            || !ok_std(&n.obs_std)
            || !ok_std(&n.goal_std)
            || !ok_mean(&n.obs_mean)
            || !ok_mean(&n.goal_mean)
        {
            return Err(ManifestError::Normalization);
        }
        if let Some(q) = &self.int8 {
            let fits = |scales: &[f32], net: &NetSpec| {
                scales.len() == net.layers().count()
                    && scales.iter().all(|s| s.is_finite() && *s > 0.0)
            };
            if !fits(&q.proposer_scales, &self.proposer)
                || q.critic_scales.len() != self.critic.ensemble as usize
                || !q.critic_scales.iter().all(|s| fits(s, c))
            {
                return Err(ManifestError::Quantization);
            }
        }
        Ok(())
    }

    /// The entry of the file with this role.
    pub fn file(&self, role: FileRole) -> Result<&FileEntry, ManifestError> {
        self.files
            .iter()
            .find(|f| f.role == role)
            .ok_or(ManifestError::MissingFile(role))
    }

    /// Encodes as postcard into `buf`, returning the used prefix.
    pub fn to_postcard<'b>(&self, buf: &'b mut [u8]) -> Result<&'b mut [u8], ManifestError> {
        postcard::to_slice(self, buf).map_err(|_| ManifestError::Encode)
    }

    /// Decodes postcard bytes and validates the result.
    pub fn from_postcard(bytes: &[u8]) -> Result<Self, ManifestError> {
        // Read the schema first so that an old bundle says "schema", not "decode".
        let (found, _) =
            postcard::take_from_bytes::<u32>(bytes).map_err(|_| ManifestError::Decode)?;
        if found != SCHEMA_VERSION {
            return Err(ManifestError::Schema { found });
        }
        let m: Self = postcard::from_bytes(bytes).map_err(|_| ManifestError::Decode)?;
        m.validate()?;
        Ok(m)
    }
}

impl Serialize for Sha256 {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        if s.is_human_readable() {
            let mut hex = [0u8; 64];
            for (i, b) in self.0.iter().enumerate() {
                hex[2 * i] = HEX[(b >> 4) as usize];
                hex[2 * i + 1] = HEX[(b & 15) as usize];
            }
            // Only ASCII hex digits were written.
            s.serialize_str(core::str::from_utf8(&hex).unwrap_or_default())
        } else {
            self.0.serialize(s)
        }
    }
}

const HEX: &[u8; 16] = b"0123456789abcdef";

impl<'de> Deserialize<'de> for Sha256 {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        use serde::de::Error;
        if d.is_human_readable() {
            let s: String<64> = String::deserialize(d)?;
            let b = s.as_bytes();
            if b.len() != 64 {
                return Err(D::Error::custom("sha256 must be 64 hex digits"));
            }
            let nib = |c: u8| match c {
                b'0'..=b'9' => Ok(c - b'0'),
                b'a'..=b'f' => Ok(c - b'a' + 10),
                _ => Err(D::Error::custom("sha256 must be lowercase hex")),
            };
            let mut out = [0u8; 32];
            for i in 0..32 {
                out[i] = nib(b[2 * i])? << 4 | nib(b[2 * i + 1])?;
            }
            Ok(Self(out))
        } else {
            Ok(Self(<[u8; 32]>::deserialize(d)?))
        }
    }
}

impl fmt::Display for Sha256 {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        for b in self.0 {
            write!(f, "{b:02x}")?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn layer_ranges_tile_the_parameter_vector() {
        let spec = NetSpec::new(3, &[5, 4], 2).unwrap();
        let mut next = 0;
        for l in spec.layers() {
            for r in [l.weights(), l.bias(), l.gamma(), l.beta()] {
                assert_eq!(r.start, next, "{l:?}");
                next = r.end;
            }
            assert_eq!(next, l.offset + l.param_count(), "{l:?}");
        }
        assert_eq!(next, spec.param_count());
        let last = spec.layers().last().unwrap();
        assert_eq!((last.bias().len(), last.gamma().len()), (2, 0));
    }

    #[test]
    fn a_width_of_zero_is_refused() {
        assert_eq!(NetSpec::new(4, &[8, 0], 2), Err(ManifestError::Width));
        assert_eq!(NetSpec::new(0, &[8], 2), Err(ManifestError::Width));
        assert_eq!(NetSpec::new(4, &[8], 0), Err(ManifestError::Width));
        let mut spec = NetSpec::new(4, &[8], 2).unwrap();
        spec.hidden[0] = 0;
        assert_eq!(spec.check_widths(), Err(ManifestError::Width));
    }

    #[test]
    fn parameters_past_the_address_space_are_refused_and_counts_saturate() {
        let huge = u32::MAX as usize;
        // Nine layers of about 2^64 weights each overflow any usize.
        let widths = [huge; MAX_LAYERS];
        assert_eq!(NetSpec::new(huge, &widths, 1), Err(ManifestError::Width));
        let spec = NetSpec {
            input: u32::MAX,
            hidden: Vec::from_slice(&widths.map(|w| w as u32)).unwrap(),
            output: 1,
            layer_norm_eps: 1e-6,
        };
        assert_eq!(spec.param_count(), usize::MAX);
        // An ordinary spec counts exactly: 4*8 + 8 + 16, then 8*2 + 2.
        assert_eq!(NetSpec::new(4, &[8], 2).unwrap().param_count(), 56 + 18);
    }

    #[test]
    fn a_width_past_u32_is_refused_not_truncated() {
        if usize::BITS > 32 {
            let over = u32::MAX as usize + 1;
            assert_eq!(NetSpec::new(4, &[over], 2), Err(ManifestError::Width));
        }
    }
}
