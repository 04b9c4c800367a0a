//! Offline datasets in OGBench's format: loading with checks ([`dpx_data`],
//! a crate of its own so that its fuzz target needs nothing else),
//! generation for the built-in environments, and goal sampling for training.

pub mod gen;
pub mod sampler;

pub use dpx_data::{Dataset, DatasetError, DatasetSummary, NpzWriter};
