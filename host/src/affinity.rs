//! Pinning threads to CPUs. A spinning server (`dpx-edge serve --wait spin`)
//! keeps its core busy; when the scheduler wakes the control loop on that
//! same core, the loop waits for the spinner's time slice (milliseconds).
//! Pinning each to its own core, as a robot's real-time setup does, removes
//! that wait.

use std::io;

/// Pins the calling thread to CPU `cpu` (threads it starts later inherit it).
pub fn pin_current_thread(cpu: usize) -> io::Result<()> {
    let online = online_cpus();
    if cpu >= online || cpu >= libc::CPU_SETSIZE as usize {
        return Err(io::Error::new(
            io::ErrorKind::InvalidInput,
            std::format!("CPU {cpu} does not exist: this machine has CPUs 0..{online}"),
        ));
    }
    set(&[cpu])
}

/// Lets the calling thread run on every CPU again.
pub fn unpin_current_thread() -> io::Result<()> {
    let all: std::vec::Vec<usize> = (0..online_cpus().min(libc::CPU_SETSIZE as usize)).collect();
    set(&all)
}

fn online_cpus() -> usize {
    // SAFETY: sysconf has no preconditions.
    let n = unsafe { libc::sysconf(libc::_SC_NPROCESSORS_ONLN) };
    n.max(1) as usize
}

fn set(cpus: &[usize]) -> io::Result<()> {
    // SAFETY: cpu_set_t is plain bits, all-zero is the empty set; CPU_SET
    // is given indices below CPU_SETSIZE; sched_setaffinity reads `size` bytes
    // of `set`, and pid 0 means the calling thread.
    unsafe {
        let mut set: libc::cpu_set_t = core::mem::zeroed();
        for &c in cpus {
            libc::CPU_SET(c, &mut set);
        }
        if libc::sched_setaffinity(0, core::mem::size_of::<libc::cpu_set_t>(), &set) != 0 {
            return Err(io::Error::last_os_error());
        }
    }
    Ok(())
}
