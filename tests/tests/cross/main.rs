//! Cross-crate tests in one binary (each test binary links candle, tract and
//! iceoryx2, so there is only one).

mod bad_input;
mod ipc;
mod learning;
mod onnxruntime;
mod parity;
mod python;
mod roundtrip;

use dpx_trainer::data::gen::{generate, GenConfig};
use dpx_trainer::data::Dataset;
use dpx_trainer::env::PointMaze;

/// A small navigate dataset in the medium maze.
pub fn small_dataset(episodes: usize, len: usize, seed: u64) -> Dataset {
    let maze = PointMaze::new("pointmaze-medium").unwrap();
    generate(
        &maze,
        &GenConfig {
            episodes,
            episode_len: len,
            noise: 0.5,
            seed,
        },
        || {},
    )
    .unwrap()
}
