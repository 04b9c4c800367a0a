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
//!   backend on it (tract's with the `tract` feature);
//! - [`ipc`] (`ipc`): the iceoryx2 service, its clients and the control-loop
//!   client.
//!
//! The core (`kernel`, `decision`) is `#![no_std]`. The default features
//! (`std`, `ipc`) are what a robot program links; `tract` adds the tract
//! backends, `clap` the command-line values of [`clap_values`]. The
//! `dpx-edge` binary is the `dpx-edge-cli` crate.
#![no_std]
#![deny(missing_docs)]

#[cfg(feature = "std")]
extern crate std;

pub mod decision;
pub mod kernel;

#[cfg(feature = "std")]
pub mod bundle;
#[cfg(feature = "clap")]
pub mod clap_values;
#[cfg(feature = "ipc")]
pub mod ipc;

pub use decision::backend::{Backend, BackendError, NativeBackend, NativeInt8Backend};
pub use decision::reranker::{DecideError, Decision, MemberCombine, Reranker};
