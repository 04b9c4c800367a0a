//! A `dpx-edge serve` child process, stopped when dropped.

use std::process::Child;

/// Stops the served process on drop (SIGTERM, so that it cleans up its
/// shared memory, then waits for it).
pub struct Served(pub Child);

impl Drop for Served {
    fn drop(&mut self) {
        // SAFETY: kill(2) on our own child's pid has no memory effects.
        unsafe { libc::kill(self.0.id() as libc::pid_t, libc::SIGTERM) };
        let _ = self.0.wait();
    }
}
