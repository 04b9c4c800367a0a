//! Two trainings at a time, one per core: how `dpx quickstart` and `dpx
//! bench learn` train a [`Recipe`](crate::recipe::Recipe). One lane trains
//! the proposer, then the critics that back up through it (Q-learning);
//! the other lane trains every other critic meanwhile. A training is
//! single-threaded, and on 2 cores two of them side by side finish sooner
//! than one with both threads.

use crate::train::Checkpoint;
use anyhow::Result;
use dpx_shared::CriticKind;

/// Trains the proposer with `proposer` and critic `k` of `kinds` with
/// `critic(k, proposer)` (the proposer's checkpoint is given to the critics
/// that need it), in two lanes; returns the proposer and the critics in
/// the order of `kinds`.
pub fn train<P, C>(
    kinds: &[CriticKind],
    proposer: P,
    critic: C,
) -> Result<(Checkpoint, Vec<Checkpoint>)>
where
    P: FnOnce() -> Result<Checkpoint>,
    C: Fn(usize, Option<&Checkpoint>) -> Result<Checkpoint> + Sync,
{
    let (after, beside): (Vec<usize>, Vec<usize>) =
        (0..kinds.len()).partition(|&k| needs_proposer(kinds[k]));
    let critic = &critic;
    let (p, mut done) = std::thread::scope(|s| -> Result<_> {
        let lane = s.spawn(move || -> Result<Vec<(usize, Checkpoint)>> {
            beside
                .into_iter()
                .map(|k| Ok((k, critic(k, None)?)))
                .collect()
        });
        let first = (|| -> Result<_> {
            let p = proposer()?;
            let mut done = Vec::new();
            for k in after {
                done.push((k, critic(k, Some(&p))?));
            }
            Ok((p, done))
        })();
        let other = lane.join().expect("a training lane panicked");
        let (p, mut done) = first?;
        done.extend(other?);
        Ok((p, done))
    })?;
    done.sort_by_key(|(k, _)| *k);
    Ok((p, done.into_iter().map(|(_, c)| c).collect()))
}

/// Whether a critic of `kind` trains on the proposer's candidates.
pub fn needs_proposer(kind: CriticKind) -> bool {
    kind == CriticKind::QLearning
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::train::engine::Engine;
    use crate::train::{Checkpoint, Normalizer, Role, RunConfig};
    use std::sync::Mutex;

    fn checkpoint(step: u64) -> Checkpoint {
        Checkpoint {
            role: Role::Proposer,
            step,
            nets: vec![],
            normalizer: Normalizer {
                mean: vec![],
                std: vec![],
            },
            dataset: "none".into(),
            dataset_sha256: String::new(),
            config: RunConfig::new(1, vec![1], 0, Engine::CANDLE),
        }
    }

    #[test]
    fn q_learning_waits_for_the_proposer_and_the_rest_run_beside_it() {
        use CriticKind::*;
        let kinds = [Transitive, QLearning, Iql];
        let log = Mutex::new(Vec::new());
        let (p, critics) = train(
            &kinds,
            || {
                log.lock().unwrap().push("proposer".to_string());
                Ok(checkpoint(100))
            },
            |k, proposer| {
                assert_eq!(proposer.is_some(), kinds[k] == QLearning, "critic {k}");
                if let Some(p) = proposer {
                    assert_eq!(p.step, 100);
                    assert!(log.lock().unwrap().contains(&"proposer".to_string()));
                }
                log.lock().unwrap().push(format!("critic {k}"));
                Ok(checkpoint(k as u64))
            },
        )
        .unwrap();
        assert_eq!(p.step, 100);
        let steps: Vec<u64> = critics.iter().map(|c| c.step).collect();
        assert_eq!(steps, [0, 1, 2], "in the order of the kinds");
        assert_eq!(log.lock().unwrap().len(), 4);
    }

    #[test]
    fn a_failed_lane_fails_the_whole() {
        let err = train(
            &[CriticKind::Iql],
            || Ok(checkpoint(1)),
            |_, _| anyhow::bail!("out of disk"),
        )
        .unwrap_err();
        assert!(err.to_string().contains("out of disk"));
    }
}
