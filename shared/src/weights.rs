//! The native weights file: flat f32 parameters per network in the layout
//! [`crate::NetSpec`] documents, postcard-encoded. Decoding allocates, so it
//! happens once at bundle load, never per decision.

use serde::{Deserialize, Serialize};
use std::vec::Vec;

/// Parameters of the proposer and each critic member.
#[derive(Serialize, Deserialize, Debug, Clone, PartialEq)]
pub struct NativeWeights {
    /// Proposer parameters (`manifest.proposer.param_count()` values).
    pub proposer: Vec<f32>,
    /// One parameter vector per critic member.
    pub critics: Vec<Vec<f32>>,
}
