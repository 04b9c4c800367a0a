//! A critic's networks trained outside dpx, taken into a dpx checkpoint so
//! that `dpx export` bundles them like its own and `dpx-edge` reranks with
//! them. This is how another implementation of the same loss
//! (`scripts/iql_reference.py`) reranks through the same edge as dpx's:
//! the comparison then tells a defect of dpx's training from the limits of
//! its budget.
//!
//! The file is JSON, [`ForeignCritic`]: one flat parameter vector per
//! ensemble member in dpx's layout ([`dpx_shared::manifest::LayerShape`]:
//! each layer's weight `[input][output]` row-major, its bias, then for a
//! hidden layer LayerNorm's gamma and beta), the observation
//! standardization it was trained with, and its steps. Everything else (the
//! critic's kind and shape, its recipe, its dataset) comes from a dpx run
//! of the same shape (`--like`), which the networks must fit.

use crate::train::{Checkpoint, NetParams, Role, LAST_CHECKPOINT};
use anyhow::{bail, ensure, Context, Result};
use serde::Deserialize;
use std::path::Path;

/// What an imported critic's file holds.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ForeignCritic {
    /// Each member's parameters in dpx's flat layout.
    pub members: Vec<Vec<f32>>,
    /// Per-dimension mean of the observations it was trained on.
    pub obs_mean: Vec<f32>,
    /// Per-dimension deviation (floored as dpx floors it).
    pub obs_std: Vec<f32>,
    /// Gradient steps it was trained for.
    pub step: u64,
}

/// How far, in the dimension's deviation, the foreign standardization may
/// lie from the dpx run's. NumPy's float32 reductions over a million rows
/// differ from dpx's by up to about 1.5e-4 of it (measured on
/// pointmaze-medium-navigate); statistics of other data differ by more.
const STATS_TOLERANCE: f32 = 1e-3;

/// Reads a [`ForeignCritic`] file.
pub fn read(path: &Path) -> Result<ForeignCritic> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    serde_json::from_str(&text).with_context(|| {
        format!(
            "{} is not an imported critic's JSON (members, obs_mean, obs_std, step)",
            path.display()
        )
    })
}

/// The checkpoint of `like` (a dpx critic) with `foreign`'s networks.
///
/// Refused, saying why: a `like` that is not a critic, another member
/// count, a member whose parameters do not fill `like`'s shape, a non-finite
/// parameter, or a standardization other than `like`'s beyond
/// [`STATS_TOLERANCE`]. The checkpoint keeps `like`'s standardization,
/// which the bundle's proposer shares; the foreign networks see inputs
/// standardized by statistics that agree with their own to that tolerance.
pub fn critic(like: &Checkpoint, foreign: ForeignCritic) -> Result<Checkpoint> {
    let Role::Critic(_) = like.role else {
        bail!("--like must be a critic's run, not a proposer's or an actor's");
    };
    ensure!(
        foreign.members.len() == like.nets.len(),
        "it has {} members where the dpx critic has {}",
        foreign.members.len(),
        like.nets.len()
    );
    let mut nets = Vec::with_capacity(like.nets.len());
    for (m, (params, net)) in foreign.members.into_iter().zip(&like.nets).enumerate() {
        ensure!(
            params.len() == net.spec.param_count(),
            "member {m} has {} parameters where the dpx critic's shape ({} inputs, hidden {:?}, {} output) has {}",
            params.len(),
            net.spec.input,
            net.spec.hidden.as_slice(),
            net.spec.output,
            net.spec.param_count()
        );
        if let Some(i) = params.iter().position(|p| !p.is_finite()) {
            bail!("member {m}'s parameter {i} is not finite");
        }
        nets.push(NetParams {
            spec: net.spec.clone(),
            params,
        });
    }
    let norm = &like.normalizer;
    ensure!(
        foreign.obs_mean.len() == norm.mean.len() && foreign.obs_std.len() == norm.std.len(),
        "its standardization has {} means and {} deviations where the dataset has {} dimensions",
        foreign.obs_mean.len(),
        foreign.obs_std.len(),
        norm.mean.len()
    );
    for d in 0..norm.mean.len() {
        let (mean, std) = (foreign.obs_mean[d], foreign.obs_std[d]);
        let within = |a: f32, b: f32| (a - b).abs() <= STATS_TOLERANCE * norm.std[d];
        // A NaN is within nothing.
        if !(within(mean, norm.mean[d]) && within(std, norm.std[d])) {
            bail!(
                "dimension {d}: mean {mean} and deviation {std} where the dpx run's dataset has {} and {}: \
                 it was not trained on that dataset",
                norm.mean[d],
                norm.std[d]
            );
        }
    }
    Ok(Checkpoint {
        step: foreign.step,
        nets,
        ..like.clone()
    })
}

/// Imports the critic of file `params` beside the dpx critic `like` (a
/// checkpoint or run folder) into run folder `out`, as its last checkpoint.
pub fn critic_file(params: &Path, like: &Path, out: &Path) -> Result<Checkpoint> {
    let like = Checkpoint::load(like)?;
    let ckpt =
        critic(&like, read(params)?).with_context(|| format!("importing {}", params.display()))?;
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    ckpt.save(&out.join(LAST_CHECKPOINT))?;
    Ok(ckpt)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::train::{engine::Engine, Normalizer, RunConfig};
    use dpx_shared::{CriticKind, NetSpec};

    fn like() -> Checkpoint {
        let spec = NetSpec {
            input: 6,
            hidden: heapless::Vec::from_slice(&[4]).unwrap(),
            output: 1,
            layer_norm_eps: 1e-6,
        };
        let net = NetParams {
            params: vec![0.5; spec.param_count()],
            spec,
        };
        Checkpoint {
            role: Role::Critic(CriticKind::Iql),
            step: 10,
            nets: vec![net.clone(), net],
            normalizer: Normalizer {
                mean: vec![1.0, -2.0],
                std: vec![0.5, 3.0],
            },
            dataset: "d.npz".into(),
            dataset_sha256: "00".into(),
            config: RunConfig::new(10, vec![4], 0, Engine::DEFAULT),
        }
    }

    fn foreign(like: &Checkpoint) -> ForeignCritic {
        let count = like.nets[0].params.len();
        ForeignCritic {
            members: vec![(0..count).map(|i| i as f32).collect(), vec![-1.0; count]],
            obs_mean: vec![1.0 + 1e-6, -2.0],
            obs_std: vec![0.5, 3.0 - 1e-5],
            step: 32,
        }
    }

    #[test]
    fn the_foreign_networks_replace_the_runs_and_the_rest_is_kept() {
        let like = like();
        let f = foreign(&like);
        let want = f.members.clone();
        let got = critic(&like, f).unwrap();
        assert_eq!(got.nets[0].params, want[0]);
        assert_eq!(got.nets[1].params, want[1]);
        assert_eq!(got.step, 32);
        assert_eq!(got.nets[0].spec, like.nets[0].spec);
        assert_eq!(got.normalizer, like.normalizer);
        assert_eq!(got.role, like.role);
        got.check().unwrap();
    }

    #[test]
    fn what_does_not_fit_the_run_is_refused_saying_why() {
        let like = like();
        let refusal = |edit: &dyn Fn(&mut ForeignCritic)| {
            let mut f = foreign(&like);
            edit(&mut f);
            critic(&like, f).unwrap_err().to_string()
        };
        assert!(
            refusal(&|f| f.members.truncate(1)).contains("1 members where the dpx critic has 2")
        );
        assert!(refusal(&|f| f.members[1].pop().map(drop).unwrap()).contains("member 1 has"));
        assert!(refusal(&|f| f.members[0][3] = f32::NAN).contains("parameter 3 is not finite"));
        assert!(refusal(&|f| f.obs_mean.push(0.0)).contains("3 means"));
        assert!(refusal(&|f| f.obs_mean[1] = -1.9).contains("dimension 1"));
        assert!(refusal(&|f| f.obs_std[0] = f32::NAN).contains("dimension 0"));
        let proposer = Checkpoint {
            role: Role::Proposer,
            ..like.clone()
        };
        let err = critic(&proposer, foreign(&like)).unwrap_err().to_string();
        assert!(err.contains("critic's run"), "{err}");
    }

    #[test]
    fn a_file_that_is_not_one_says_what_it_should_hold() {
        let dir = tempfile::tempdir().unwrap();
        let bad = dir.path().join("bad.json");
        std::fs::write(&bad, r#"{"members": [[1.0]], "obs_mean": [NaN]}"#).unwrap();
        let err = format!("{:#}", read(&bad).unwrap_err());
        assert!(err.contains("members, obs_mean, obs_std, step"), "{err}");
        let missing = format!("{:#}", read(&dir.path().join("none.json")).unwrap_err());
        assert!(missing.contains("reading"), "{missing}");
    }
}
