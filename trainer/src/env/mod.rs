//! Built-in environments, written in Rust so that the default path runs
//! without Python. Each reproduces an OGBench environment's layout, dynamics
//! and evaluation tasks.

pub mod pointmaze;

pub use pointmaze::{PointMaze, MAZE_NAMES};
