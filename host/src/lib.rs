//! What dpx's command-line tools, benches and tests need from the host
//! operating system, and a robot program does not: a crate of its own so
//! that `dpx-edge`'s library stays what a robot links.
//!
//! - [`process`]: child processes (a `dpx-edge serve`, an echo peer) stopped
//!   when their owner goes;
//! - [`allocations`]: a counting global allocator, to show that a decision
//!   allocates nothing;
//! - [`affinity`]: pinning threads to CPUs;
//! - [`realtime`]: running them under `SCHED_FIFO`;
//! - [`machine`]: the CPU's name, which every results file records;
//! - [`exit`] and [`numbers`]: how commands end and the numbers they take;
//! - [`paths`]: which kernel paths a test run exercised.
#![deny(missing_docs)]

pub mod affinity;
pub mod allocations;
pub mod exit;
pub mod machine;
pub mod numbers;
pub mod paths;
pub mod process;
pub mod realtime;

pub use process::StopOnDrop;
