//! CPU training of dpx's networks: small MLPs (Linear -> exact GELU ->
//! LayerNorm blocks, a plain Linear last) in ensembles of one or two
//! members that share their input, at batches of a few hundred rows.
//!
//! At these sizes a general framework spends most of a step on per-op
//! overhead, allocation and unfused elementwise passes, not on flops. Here a
//! block's bias, GELU and LayerNorm are one pass per row forward and one
//! backward ([`rows`]); every buffer lives in the [`Mlp`] and is reused;
//! the matmuls are the `gemm` crate's in f32, or bf16 with f32 sums on AMX
//! tiles ([`matmul`]); Adam and Polyak averaging update in place ([`adam`]).
//!
//! The same source is compiled for AVX-512, AVX2 and the portable baseline
//! and chosen at run time ([`Kernels::detect`]).

#![deny(missing_docs)]

pub mod adam;
pub mod bf16;
mod isa;
mod math;
pub mod matmul;
mod net;
mod rows;
#[cfg(test)]
mod testing;

pub use adam::{polyak, Adam, AdamConfig, AdamState};
pub use isa::{Bf16Matmul, Kernels, Simd};
pub use math::{exp, sigmoid};
pub use net::{Mlp, MlpError, Precision};
