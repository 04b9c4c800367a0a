//! The decision: N candidates drawn from the shared noise, integrated through
//! the proposer's flow, ranked by the critic ([`reranker`]), on any
//! [`backend`] that computes the two networks.

pub mod backend;
pub mod reranker;
