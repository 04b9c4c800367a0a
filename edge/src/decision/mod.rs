//! The decision: N candidates drawn from the shared noise, integrated through
//! the proposer's flow, ranked by the critic ([`reranker`]), on any
//! [`backend`] that computes the two networks; [`bench`](mod@bench) times it and
//! [`allocations`] counts what it allocates (nothing).

#[cfg(feature = "std")]
pub mod allocations;
pub mod backend;
pub mod reranker;

#[cfg(feature = "tract")]
pub mod bench;
