//! Offline datasets in OGBench's format: loading with checks, generation for
//! the built-in environments, and goal sampling for training.

pub mod dataset;
pub mod gen;
pub mod sampler;

pub use dataset::{Dataset, DatasetError};
