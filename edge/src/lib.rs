//! The edge side of dpx: the fixed-N reranked decision, allocation-free.
//!
//! Layers point down: [`quant`] states the int8 formulas; [`kernel`] computes
//! one MLP (f32 or int8) with borrowed weights and caller-owned scratch;
//! [`backend`] puts proposer and critic behind one
//! trait; [`reranker`] draws N candidates from the shared noise, integrates
//! the flow and picks the best. The core is `#![no_std]`; the `std` feature
//! adds bundle loading, `tract` the tract-onnx backend,
//! `ipc` the iceoryx2 service and client, and [`control`] the client for
//! control loops.
#![no_std]
#![deny(missing_docs)]

#[cfg(feature = "std")]
extern crate std;

pub mod decision;
pub mod kernel;

#[cfg(feature = "std")]
pub mod bundle;
#[cfg(feature = "ipc")]
pub mod ipc;

pub use decision::backend::{Backend, BackendError, NativeBackend, NativeInt8Backend};
pub use decision::reranker::{DecideError, Decision, Reranker};
