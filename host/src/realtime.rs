//! Real-time scheduling for the serving thread and the control loop. Under
//! the default policy a busy core's other tasks (a kernel worker, a shell,
//! a training at low priority) take time slices of milliseconds from a
//! thread that has to answer within one period; `SCHED_FIFO`, as robot
//! controllers run, lets it preempt them all the moment it wakes.
//!
//! A `SCHED_FIFO` thread that never sleeps meets the kernel's real-time
//! throttling instead (`kernel.sched_rt_runtime_us`: by default 950 ms of
//! every second), which stops it for the rest of each second: so a
//! real-time thread should block between requests, or the throttling be
//! off ([`throttling`]).

use std::io;
use std::ops::RangeInclusive;

/// The `SCHED_FIFO` priorities Linux has.
pub const PRIORITIES: RangeInclusive<u8> = 1..=99;

/// A `SCHED_FIFO` priority from the command line, for clap.
pub fn parse_priority(s: &str) -> Result<u8, String> {
    match s.parse::<u8>() {
        Ok(p) if PRIORITIES.contains(&p) => Ok(p),
        _ => Err(std::format!(
            "must be a SCHED_FIFO priority, {} to {}, got '{s}'",
            PRIORITIES.start(),
            PRIORITIES.end()
        )),
    }
}

/// Runs the calling thread under `SCHED_FIFO` at `priority` (threads it
/// starts later inherit it).
pub fn run_fifo(priority: u8) -> io::Result<()> {
    set_policy(libc::SCHED_FIFO, priority, "SCHED_FIFO")
}

/// Runs the calling thread under the default policy again.
pub fn run_default() -> io::Result<()> {
    set_policy(libc::SCHED_OTHER, 0, "SCHED_OTHER")
}

fn set_policy(policy: libc::c_int, priority: u8, name: &str) -> io::Result<()> {
    if policy == libc::SCHED_FIFO && !PRIORITIES.contains(&priority) {
        return Err(io::Error::new(
            io::ErrorKind::InvalidInput,
            std::format!(
                "SCHED_FIFO priority {priority} is outside {}..={}",
                PRIORITIES.start(),
                PRIORITIES.end()
            ),
        ));
    }
    let param = libc::sched_param {
        sched_priority: priority.into(),
    };
    // SAFETY: `param` is a valid sched_param; pid 0 is the calling thread.
    if unsafe { libc::sched_setscheduler(0, policy, &param) } != 0 {
        let e = io::Error::last_os_error();
        return Err(match e.raw_os_error() {
            Some(libc::EPERM) => io::Error::new(
                io::ErrorKind::PermissionDenied,
                std::format!(
                    "{name} needs CAP_SYS_NICE or a real-time priority limit \
                     (`ulimit -r`, `rtprio` in /etc/security/limits.conf) of at least {priority}"
                ),
            ),
            _ => e,
        });
    }
    Ok(())
}

/// Refuses to make a thread that never sleeps real-time while the kernel's
/// throttling would stop it for the rest of every second.
pub fn check_spinning() -> io::Result<()> {
    match throttling() {
        Some(share) => Err(io::Error::new(
            io::ErrorKind::InvalidInput,
            std::format!(
                "a SCHED_FIFO thread that spins is stopped by the kernel's real-time \
                 throttling for {:.0}% of every second (kernel.sched_rt_runtime_us): \
                 wait by blocking, or turn the throttling off \
                 (sysctl kernel.sched_rt_runtime_us=-1)",
                (1.0 - share) * 100.0
            ),
        )),
        None => Ok(()),
    }
}

/// The kernel's real-time throttling: `Some(share)` of each period that
/// real-time threads may run (0.95 by default), `None` when it is off
/// (`sched_rt_runtime_us` is -1 or the whole period) or cannot be read.
pub fn throttling() -> Option<f64> {
    let read = |name: &str| -> Option<f64> {
        std::fs::read_to_string(std::format!("/proc/sys/kernel/{name}"))
            .ok()?
            .trim()
            .parse()
            .ok()
    };
    run_share(read("sched_rt_runtime_us")?, read("sched_rt_period_us")?)
}

/// The share of `period` that a `runtime` of real-time threads lets them
/// run, `None` where nothing is stopped: a negative runtime turns the
/// throttling off, and one as long as the period stops no thread.
fn run_share(runtime: f64, period: f64) -> Option<f64> {
    (runtime >= 0.0 && period > 0.0 && runtime < period).then(|| runtime / period)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn throttling_counts_only_where_it_stops_a_thread() {
        assert_eq!(run_share(950_000.0, 1_000_000.0), Some(0.95));
        assert_eq!(run_share(0.0, 1_000_000.0), Some(0.0));
        assert_eq!(run_share(-1.0, 1_000_000.0), None);
        assert_eq!(run_share(1_000_000.0, 1_000_000.0), None);
        assert_eq!(run_share(1_000_000.0, 0.0), None);
    }

    #[test]
    fn a_priority_outside_linux_range_is_refused() {
        for p in [0, 100, 255] {
            let e = run_fifo(p).unwrap_err();
            assert_eq!(e.kind(), io::ErrorKind::InvalidInput, "{p}: {e}");
        }
    }

    #[test]
    fn priorities_parse_within_linux_range_only() {
        assert_eq!(parse_priority("1"), Ok(1));
        assert_eq!(parse_priority("99"), Ok(99));
        for bad in ["0", "100", "-1", "50.5", "", "high"] {
            assert!(parse_priority(bad).is_err(), "{bad:?}");
        }
    }

    #[test]
    fn a_thread_goes_real_time_and_back_or_says_why_not() {
        // Its own thread, so that the test harness's threads keep their policy.
        std::thread::spawn(|| match run_fifo(1) {
            Ok(()) => {
                // SAFETY: no preconditions; 0 is the calling thread.
                assert_eq!(unsafe { libc::sched_getscheduler(0) }, libc::SCHED_FIFO);
                run_default().unwrap();
                assert_eq!(unsafe { libc::sched_getscheduler(0) }, libc::SCHED_OTHER);
            }
            Err(e) => {
                assert_eq!(e.kind(), io::ErrorKind::PermissionDenied, "{e}");
                eprintln!("SKIPPED: SCHED_FIFO not permitted here ({e})");
            }
        })
        .join()
        .unwrap();
    }
}
