//! A run's whole state between two steps: every network's parameters and
//! Adam moments, the random streams, the Q-learning bank, the steps taken.
//! Each checkpoint writes it beside the checkpoint ([`RESUME_FILE`]), and a
//! run started again in the same directory with the same settings takes it
//! up and goes on as if it had never stopped: the same batches, the same
//! updates, the same final networks, to the bit.
//!
//! Only the fused backend exposes its optimizer's moments; a candle run
//! writes no state and starts over.

use anyhow::{Context, Result};
use serde::{Deserialize, Serialize};
use std::path::Path;

/// The random stream every trainer draws from: the generator behind
/// `rand::rngs::StdRng` (ChaCha with 12 rounds, seeded the same way, the
/// same stream), named so that its position can be saved and restored.
pub type TrainRng = rand_chacha::ChaCha12Rng;

/// File name of a run's resumable state, rewritten at each checkpoint and
/// removed when the run finishes.
pub const RESUME_FILE: &str = "checkpoint-resume.postcard";

/// One ensemble's parameters and optimizer moments.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct NetState {
    /// Every member's parameters, `[E][param_count]`.
    pub params: Vec<f32>,
    /// Adam's state; none for a target network.
    pub adam: Option<dpx_mlp::AdamState>,
}

/// The Q-learning bank's transitions and candidates.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BankState {
    /// Start rows.
    pub starts: Vec<u64>,
    /// Goal rows.
    pub goals: Vec<u64>,
    /// `[transition][K'][action]`.
    pub actions: Vec<f32>,
    /// The next slot to replace.
    pub oldest: u64,
}

/// A trainer's state after `step` steps.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct TrainerState {
    /// Steps taken.
    pub step: u64,
    /// The networks, in the trainer's own order.
    pub nets: Vec<NetState>,
    /// The random streams, in the trainer's own order.
    pub rngs: Vec<TrainRng>,
    /// The Q-learning critic's bank.
    pub bank: Option<BankState>,
}

/// What [`RESUME_FILE`] holds: the state and what it belongs to.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct RunState {
    /// The run's settings as its `config.json` has them; a run with other
    /// settings does not take this state up.
    pub config: String,
    /// The dataset's SHA-256: nor does a run on another dataset.
    pub dataset_sha256: String,
    /// Seconds of training the state took, over every resumption.
    pub seconds: f64,
    /// The trainer's state.
    pub trainer: TrainerState,
}

impl RunState {
    /// Writes the state to `dir`, through a temporary file renamed into
    /// place, so that a run killed while writing keeps the previous state.
    pub fn save(&self, dir: &Path) -> Result<()> {
        let tmp = dir.join(format!("{RESUME_FILE}.tmp"));
        std::fs::write(&tmp, postcard::to_allocvec(self)?)
            .with_context(|| format!("writing {}", tmp.display()))?;
        std::fs::rename(&tmp, dir.join(RESUME_FILE))
            .with_context(|| format!("renaming {} into place", tmp.display()))
    }

    /// The state in `dir`, if there is one for a run with `config` on the
    /// dataset of `dataset_sha256`. A file that does not read as a state is
    /// refused, not passed over, so that a damaged state is never silently
    /// trained over.
    pub fn load(dir: &Path, config: &str, dataset_sha256: &str) -> Result<Option<Self>> {
        let file = dir.join(RESUME_FILE);
        let bytes = match std::fs::read(&file) {
            Ok(b) => b,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
            Err(e) => return Err(e).with_context(|| format!("reading {}", file.display())),
        };
        let state: Self = postcard::from_bytes(&bytes).with_context(|| {
            format!(
                "{} is not a dpx run state (remove it to train from the start)",
                file.display()
            )
        })?;
        Ok((state.config == config && state.dataset_sha256 == dataset_sha256).then_some(state))
    }

    /// Removes the state of a finished run.
    pub fn remove(dir: &Path) -> Result<()> {
        match std::fs::remove_file(dir.join(RESUME_FILE)) {
            Err(e) if e.kind() != std::io::ErrorKind::NotFound => {
                Err(e).with_context(|| format!("removing {}", dir.join(RESUME_FILE).display()))
            }
            _ => Ok(()),
        }
    }
}

/// Takes the next state of an ordered list, or says which one is missing.
pub(super) fn next<'a, T>(items: &mut impl Iterator<Item = &'a T>, what: &str) -> Result<&'a T> {
    items
        .next()
        .with_context(|| format!("the run state lacks {what}"))
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    /// The trainers' stream is `StdRng`'s: runs recorded with it draw the
    /// same batches now.
    #[test]
    fn the_training_stream_is_std_rngs() {
        for seed in [0, 7, 0x5eed_c417] {
            let mut a = rand::rngs::StdRng::seed_from_u64(seed);
            let mut b = TrainRng::seed_from_u64(seed);
            for _ in 0..1000 {
                assert_eq!(a.next_u64(), b.next_u64());
            }
        }
    }

    /// A stream saved mid-block and read back goes on with the same numbers.
    #[test]
    fn a_saved_stream_goes_on_where_it_was() {
        let mut rng = TrainRng::seed_from_u64(3);
        for _ in 0..37 {
            rng.next_u32();
        }
        let bytes = postcard::to_allocvec(&rng).unwrap();
        let mut back: TrainRng = postcard::from_bytes(&bytes).unwrap();
        for _ in 0..100 {
            assert_eq!(rng.next_u64(), back.next_u64());
        }
    }

    /// A state belongs to its settings; a damaged file is an error.
    #[test]
    fn a_state_is_taken_up_only_by_its_settings() {
        let dir = tempfile::tempdir().unwrap();
        assert!(RunState::load(dir.path(), "{}", "ab").unwrap().is_none());
        let state = RunState {
            config: "{\"steps\": 10}".into(),
            dataset_sha256: "ab".into(),
            seconds: 2.5,
            trainer: TrainerState {
                step: 4,
                nets: vec![],
                rngs: vec![TrainRng::seed_from_u64(1)],
                bank: None,
            },
        };
        state.save(dir.path()).unwrap();
        let back = RunState::load(dir.path(), &state.config, "ab")
            .unwrap()
            .unwrap();
        assert_eq!((back.trainer.step, back.seconds), (4, 2.5));
        assert!(RunState::load(dir.path(), "{\"steps\": 20}", "ab")
            .unwrap()
            .is_none());
        assert!(RunState::load(dir.path(), &state.config, "cd")
            .unwrap()
            .is_none());
        let file = dir.path().join(RESUME_FILE);
        let bytes = std::fs::read(&file).unwrap();
        std::fs::write(&file, &bytes[..bytes.len() / 2]).unwrap();
        let err = RunState::load(dir.path(), &state.config, "ab").unwrap_err();
        assert!(
            format!("{err:#}").contains("not a dpx run state"),
            "{err:#}"
        );
        RunState::remove(dir.path()).unwrap();
        RunState::remove(dir.path()).unwrap();
        assert!(RunState::load(dir.path(), &state.config, "ab")
            .unwrap()
            .is_none());
    }
}
