//! A `dpx-edge serve` child process, stopped when dropped, or when the
//! process that started it dies.

use std::process::{Child, Command};

/// Stops the served process on drop (SIGTERM, so that it cleans up its
/// shared memory, then waits for it).
pub struct Served(Child);

impl Served {
    /// Spawns `cmd`. On Linux the child also gets SIGTERM when the thread
    /// that spawned it ends, so a trainer killed by a signal (which runs no
    /// destructors) leaves no server behind: keep a `Served` on the thread
    /// that made it.
    pub fn spawn(cmd: &mut Command) -> std::io::Result<Self> {
        #[cfg(target_os = "linux")]
        {
            use std::os::unix::process::CommandExt;
            // SAFETY: prctl(2) is async-signal-safe and touches no memory
            // of the parent; it runs in the child between fork and exec.
            unsafe {
                cmd.pre_exec(|| {
                    if libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGTERM) == 0 {
                        Ok(())
                    } else {
                        Err(std::io::Error::last_os_error())
                    }
                });
            }
        }
        cmd.spawn().map(Self)
    }
}

impl Drop for Served {
    fn drop(&mut self) {
        // SAFETY: kill(2) on our own child's pid has no memory effects.
        unsafe { libc::kill(self.0.id() as libc::pid_t, libc::SIGTERM) };
        let _ = self.0.wait();
    }
}
