//! Types that the dpx trainer (host) and edge (robot) both compile against, so
//! that the two sides cannot drift apart: the bundle [`manifest`], the IPC
//! [`wire`] types, the seeded candidate [`noise`] generator, and the exact
//! [`gelu`] that training, export and the edge's kernels all compute.
//!
//! `#![no_std]` and allocation-free by default (the weights files decode
//! into borrowed [`weights::view`]s); the `std` feature adds the owning
//! [`weights`] containers, the `ipc` feature the iceoryx2
//! `ZeroCopySend` derives on the wire types.
#![no_std]
#![deny(missing_docs)]

#[cfg(feature = "std")]
extern crate std;

pub mod gelu;
pub mod manifest;
pub mod noise;
pub mod weights;
pub mod wire;

pub use manifest::{
    standardize, CriticKind, FileEntry, FileRole, Int8Spec, Manifest, ManifestError, NetSpec,
    DEFAULT_FLOW_STEPS,
};
pub use noise::CandidateNoise;
pub use wire::{DecisionRequest, DecisionResponse, Selection, Status};
