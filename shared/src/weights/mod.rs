//! The native weights files: flat f32 parameters per network in the layout
//! [`crate::NetSpec`] documents, and for int8 bundles the quantized weights,
//! postcard-encoded. The containers here (`std`) own what they decode, once
//! at bundle load, never per decision; [`view`] reads the same files
//! without an allocator, borrowing from their bytes.

#[cfg(feature = "std")]
use serde::{Deserialize, Serialize};
#[cfg(feature = "std")]
use std::vec::Vec;

pub mod view;

/// Parameters of the proposer and each critic member.
#[cfg(feature = "std")]
#[derive(Serialize, Deserialize, Debug, Clone, PartialEq)]
pub struct NativeWeights {
    /// Proposer parameters (`manifest.proposer.param_count()` values).
    pub proposer: Vec<f32>,
    /// One parameter vector per critic member.
    pub critics: Vec<Vec<f32>>,
}

/// One linear layer's int8 weights: symmetric, one scale per output channel,
/// so that `w[i][o] * smooth[i] ~ weight[i * out + o] * scale[o]`.
#[cfg(feature = "std")]
#[derive(Serialize, Deserialize, Debug, Clone, PartialEq)]
pub struct Int8Layer {
    /// `[in][out]` row-major, values in `-127..=127`.
    pub weight: Vec<i8>,
    /// Per output channel.
    pub scale: Vec<f32>,
    /// Per input channel, the divisor of this layer's int8 input (the
    /// previous LayerNorm's gamma and beta are divided by it, the weight rows
    /// multiplied), so that channels of different ranges quantize alike;
    /// empty for the first layer, whose input is not a LayerNorm's.
    pub smooth: Vec<f32>,
}

/// The int8 weights of the proposer and each critic member, layer by layer
/// (biases and LayerNorm parameters stay in [`NativeWeights`]).
#[cfg(feature = "std")]
#[derive(Serialize, Deserialize, Debug, Clone, PartialEq)]
pub struct Int8Weights {
    /// Proposer layers, first to last.
    pub proposer: Vec<Int8Layer>,
    /// Layers of each critic member.
    pub critics: Vec<Vec<Int8Layer>>,
}
