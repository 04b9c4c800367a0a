//! The unit tests' global allocator counts allocations per thread (the
//! edge's [`CountingAllocator`]), so that a test can assert that a training
//! step allocates nothing.

pub use dpx_host::allocations::thread_allocations as allocations;
use dpx_host::allocations::CountingAllocator;

#[global_allocator]
static GLOBAL: CountingAllocator = CountingAllocator;
