//! The server's recent decision times per N, to answer [`Status::WouldMiss`]
//! before computing a decision that cannot meet its deadline (by the
//! fastest of them: refuse only what surely misses), and to pick the most
//! candidates that can ([`FIT_DEADLINE`]; by their upper quartile: pick
//! what nearly always fits).
//!
//! [`Status::WouldMiss`]: dpx_shared::wire::Status::WouldMiss
//! [`FIT_DEADLINE`]: dpx_shared::wire::FIT_DEADLINE

use dpx_shared::wire::MAX_N;

/// Decision times kept per N.
const SAMPLES: usize = 8;

/// Refusals in a row (or requests fitted below their N) after which the
/// server tries anyway, so that a server that got fast again finds out.
const PROBE_EVERY: u32 = 16;

/// The last [`SAMPLES`] decision times of each N.
pub(super) struct ComputeTimes {
    recent: [[u64; SAMPLES]; MAX_N + 1],
    next: [usize; MAX_N + 1],
    refusals: [u32; MAX_N + 1],
    fitted_below: u32,
}

impl ComputeTimes {
    pub(super) const fn new() -> Self {
        Self {
            recent: [[0; SAMPLES]; MAX_N + 1],
            next: [0; MAX_N + 1],
            refusals: [0; MAX_N + 1],
            fitted_below: 0,
        }
    }

    /// The fastest recent decision at `n`, if there was one.
    fn fastest(&self, n: usize) -> Option<u64> {
        self.recent[n].iter().copied().filter(|&t| t > 0).min()
    }

    /// Whether a decision at `n` cannot finish in `left` nanoseconds, as far
    /// as the recent ones tell (never before the first one): the fastest of
    /// them, so that one preempted decision does not refuse the ones after.
    pub(super) fn would_miss(&mut self, n: usize, left: u64) -> bool {
        let miss = self.fastest(n).is_some_and(|t| t > left);
        if miss {
            self.refusals[n] += 1;
            if self.refusals[n] % PROBE_EVERY == 0 {
                return false;
            }
        }
        miss
    }

    /// The upper quartile of the recent decisions at `n`, if there were
    /// any: what a decision there takes but now and then, one preempted
    /// decision not counting.
    fn typical(&self, n: usize) -> Option<u64> {
        let mut t = self.recent[n];
        t.sort_unstable();
        let timed = &t[t.iter().position(|&v| v > 0)?..];
        Some(timed[timed.len() * 3 / 4])
    }

    /// The expected time of a decision at `n`: its own [`Self::typical`]
    /// time, else the nearest timed N's scaled by `n` (a decision's work
    /// grows with its candidates), else nothing is known.
    fn estimate(&self, n: usize) -> Option<u64> {
        if let Some(t) = self.typical(n) {
            return Some(t);
        }
        (1..=MAX_N)
            .filter_map(|k| Some((k, self.typical(k)?)))
            .min_by_key(|&(k, _)| k.abs_diff(n))
            .map(|(k, t)| t * n as u64 / k as u64)
    }

    /// The most candidates, at most `n`, whose decision is expected to finish
    /// in `left` nanoseconds; an N nothing is known of is expected to. None
    /// when not even one candidate would, which is refused as
    /// [`ComputeTimes::would_miss`] refuses. Every [`PROBE_EVERY`]th request
    /// fitted below `n` gets one candidate more than fits.
    pub(super) fn fit(&mut self, n: usize, left: u64) -> Option<usize> {
        let fits = (1..=n)
            .rev()
            .find(|&m| self.estimate(m).is_none_or(|t| t <= left));
        match fits {
            Some(m) if m == n => Some(m),
            Some(m) => {
                self.fitted_below += 1;
                let probe = self.fitted_below % PROBE_EVERY == 0;
                Some(if probe { m + 1 } else { m })
            }
            None => (!self.would_miss(1, left)).then_some(1),
        }
    }

    /// Records a decision at `n` that took `ns`.
    pub(super) fn record(&mut self, n: usize, ns: u64) {
        self.recent[n][self.next[n]] = ns.max(1);
        self.next[n] = (self.next[n] + 1) % SAMPLES;
        self.refusals[n] = 0;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::vec::Vec;

    /// Times linear in N: 100 us per candidate.
    fn timed(ns: &[usize]) -> ComputeTimes {
        let mut c = ComputeTimes::new();
        for &n in ns {
            c.record(n, 100_000 * n as u64);
        }
        c
    }

    #[test]
    fn the_most_candidates_that_fit_are_chosen() {
        let mut c = timed(&[1, 4, 8, 16]);
        // 1 ms left fits 10 candidates at 100 us each.
        assert_eq!(c.fit(16, 1_000_000), Some(10));
        assert_eq!(c.fit(8, 1_000_000), Some(8), "all asked for fit");
        assert_eq!(c.fit(16, 2_000_000), Some(16));
        // Nothing is known yet: everything is expected to fit.
        assert_eq!(ComputeTimes::new().fit(64, 1), Some(64));
    }

    #[test]
    fn an_untimed_n_is_estimated_from_the_nearest_timed_one() {
        let c = timed(&[16]);
        assert_eq!(c.estimate(8), Some(800_000));
        assert_eq!(c.estimate(32), Some(3_200_000));
        let c = timed(&[2, 32]);
        assert_eq!(c.estimate(4), Some(400_000), "from 2, the nearer");
    }

    #[test]
    fn the_typical_time_passes_over_a_preempted_decision() {
        let mut c = ComputeTimes::new();
        for ns in [100, 5_000, 120, 110, 105, 115, 130, 125] {
            c.record(8, ns);
        }
        assert_eq!(c.typical(8), Some(130));
        assert_eq!(c.fastest(8), Some(100));
        assert_eq!(c.typical(9), None);
    }

    #[test]
    fn too_little_time_for_one_candidate_is_refused_and_probed() {
        let mut c = timed(&[1, 16]);
        let answers: Vec<_> = (0..PROBE_EVERY).map(|_| c.fit(16, 50_000)).collect();
        assert!(answers[..PROBE_EVERY as usize - 1]
            .iter()
            .all(Option::is_none));
        assert_eq!(answers[PROBE_EVERY as usize - 1], Some(1), "the probe");
    }

    #[test]
    fn a_fitted_request_now_and_then_tries_one_more() {
        let mut c = timed(&[1, 16]);
        let ns: Vec<_> = (0..PROBE_EVERY)
            .map(|_| c.fit(16, 1_000_000).unwrap())
            .collect();
        assert!(
            ns[..PROBE_EVERY as usize - 1].iter().all(|&n| n == 10),
            "{ns:?}"
        );
        assert_eq!(ns[PROBE_EVERY as usize - 1], 11);
    }
}
