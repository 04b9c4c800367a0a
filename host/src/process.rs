//! [`StopOnDrop`]: a child process (a `dpx-edge serve`, an echo server) that
//! is stopped when its owner goes, so that a failed test, an interrupted
//! benchmark or a killed trainer leaves no server behind holding its
//! service's shared memory.

use std::ops::{Deref, DerefMut};
use std::process::{Child, Command};
use std::time::{Duration, Instant};

/// How long a child gets to exit after SIGTERM before it is killed.
const GRACE: Duration = Duration::from_secs(5);

/// A child process, sent SIGTERM when dropped (so that a server removes its
/// iceoryx2 files) and killed if it has not exited 5 seconds later.
pub struct StopOnDrop(Child);

impl StopOnDrop {
    /// Spawns `cmd`. On Linux the child also gets SIGTERM when the thread
    /// that spawned it ends, so an owner killed by a signal (which runs no
    /// destructors) leaves no child behind: keep it on the thread that made it.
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

    /// Sends SIGTERM, as SIGINT or a supervisor would ask a server to stop.
    pub fn terminate(&self) {
        // SAFETY: kill(2) on our own child's pid has no memory effects; it
        // fails harmlessly when the child has exited.
        unsafe { libc::kill(self.0.id() as libc::pid_t, libc::SIGTERM) };
    }
}

impl Deref for StopOnDrop {
    type Target = Child;
    fn deref(&self) -> &Child {
        &self.0
    }
}

impl DerefMut for StopOnDrop {
    fn deref_mut(&mut self) -> &mut Child {
        &mut self.0
    }
}

impl Drop for StopOnDrop {
    fn drop(&mut self) {
        if matches!(self.0.try_wait(), Ok(Some(_))) {
            return;
        }
        self.terminate();
        let start = Instant::now();
        while start.elapsed() < GRACE {
            if !matches!(self.0.try_wait(), Ok(None)) {
                return;
            }
            std::thread::sleep(Duration::from_millis(10));
        }
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}
