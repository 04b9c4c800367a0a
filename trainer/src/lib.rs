//! dpx host side: datasets, built-in environments, training of the proposer
//! and critics, the host reference policy, bundle export, evaluation. The
//! `dpx` binary (`src/bin/dpx/`) is a thin front over these modules, one
//! module per command.

pub mod bench;
pub mod data;
pub mod env;
pub mod eval;
pub mod export;
pub mod import;
pub mod lanes;
pub mod learn;
pub mod nets;
pub mod parity;
pub mod plot;
pub mod policy;
pub mod quickstart;
pub mod recipe;
pub mod served;
pub mod support;
#[cfg(test)]
mod testing;
pub mod train;

/// Makes candle's matrix products single-threaded. Measured on this 2-core
/// machine, one thread is faster than two; training runs that should use both
/// cores run in parallel instead.
pub fn single_threaded_math() {
    if std::env::var_os("RAYON_NUM_THREADS").is_none() {
        // Called first thing in main, before any thread exists.
        unsafe { std::env::set_var("RAYON_NUM_THREADS", "1") };
    }
}
