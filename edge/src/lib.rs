//! The edge side of dpx: the fixed-N reranked decision, allocation-free.
//!
//! Layers point down: [`quant`] states the int8 formulas; [`kernel`] computes
//! one MLP (f32 or int8) with borrowed weights and caller-owned scratch;
//! [`backend`] puts proposer and critic behind one
//! trait; [`reranker`] draws N candidates from the shared noise, integrates
//! the flow and picks the best. The core is `#![no_std]`; the `std` feature
//! adds bundle loading, `tract` the tract-onnx backend and bundle writing,
//! `ipc` the iceoryx2 service and client, and [`control`] the client for
//! control loops.
#![no_std]
#![deny(missing_docs)]

#[cfg(feature = "std")]
extern crate std;

pub mod backend;
pub mod kernel;
pub mod quant;
pub mod reranker;

#[cfg(feature = "ipc")]
pub mod affinity;
#[cfg(feature = "tract")]
pub mod backends;
#[cfg(feature = "tract")]
pub mod bench;
#[cfg(feature = "ipc")]
pub mod bench_ipc;
#[cfg(feature = "std")]
pub mod bundle;
#[cfg(feature = "ipc")]
pub mod control;
#[cfg(feature = "tract")]
pub mod export;
#[cfg(feature = "ipc")]
pub mod ipc;
#[cfg(feature = "tract")]
pub mod onnx;
#[cfg(feature = "ipc")]
pub mod recycled;
#[cfg(feature = "tract")]
pub mod tract_backend;

pub use backend::{Backend, BackendError, NativeBackend, NativeInt8Backend};
pub use reranker::{DecideError, Decision, Reranker};
