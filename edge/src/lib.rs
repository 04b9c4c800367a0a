//! The edge side of dpx: the fixed-N reranked decision, allocation-free.
//! It reads bundles and never writes them (that is the trainer's `export`).
//!
//! One folder per layer, each pointing only down:
//! - [`kernel`]: one MLP (f32 or int8) on borrowed weights and caller-owned
//!   scratch, SIMD paths dispatched at run time beside the portable
//!   reference, and the int8 formulas ([`kernel::quant`]);
//! - [`decision`]: the [`Backend`] trait over proposer and critic, and the
//!   [`Reranker`], which draws N candidates from the shared noise,
//!   integrates the flow and picks the best;
//! - [`bundle`] (`std`): loading and verifying a bundle, and building a
//!   backend on it, tract's among them (`tract`);
//! - [`ipc`] (`ipc`): the iceoryx2 service, its clients and the control-loop
//!   client;
//! - `cli` (`ipc` and `tract`): those types as command-line values.
//!
//! The core (`kernel`, `decision`) is `#![no_std]`.
#![no_std]
#![deny(missing_docs)]

#[cfg(feature = "std")]
extern crate std;

pub mod decision;
pub mod kernel;

#[cfg(feature = "std")]
pub mod bundle;
#[cfg(all(feature = "ipc", feature = "tract"))]
pub mod cli;
#[cfg(feature = "ipc")]
pub mod ipc;

pub use decision::backend::{Backend, BackendError, NativeBackend, NativeInt8Backend};
pub use decision::reranker::{DecideError, Decision, MemberCombine, Reranker};
