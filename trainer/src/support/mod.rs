//! The support diagnostic (`dpx diagnose support`): how often a policy's
//! actions leave the behavior policy's BC95 region, the paper's measure of
//! how far a coupled actor drifts out of the dataset's support.
//!
//! At each anchor (an observation and a goal ahead on its trajectory, drawn
//! from the dataset) the frozen BC proposer's actions for 1000 reference
//! noises fit the anchor's [`region::Region`]; each policy's own actions
//! there (one candidate per decision, fresh noises) are counted outside or
//! not. The BC bundle itself, on fresh noises, is the control: about 5% by
//! construction.

pub mod region;

use crate::data::sampler::{GoalMix, Sampler};
use crate::data::Dataset;
use crate::eval::LocalDecider;
use crate::plot;
use crate::policy::CandleBackend;
use anyhow::{Context, Result};
use dpx_edge::bundle::Bundle;
use dpx_shared::Selection;
use rand::SeedableRng;
use region::Region;
use serde::Serialize;
use std::path::{Path, PathBuf};

/// Reference noises per anchor: half fit the region, half calibrate it.
pub const REFERENCES: usize = 1000;
/// Noise keys of a policy's own actions start here, far from the references'.
const FRESH_KEYS: u64 = 1 << 32;

/// What to diagnose.
#[derive(Debug, Clone)]
pub struct SupportConfig {
    /// The dataset the anchors come from.
    pub data: PathBuf,
    /// The frozen BC proposer's bundle.
    pub bc: PathBuf,
    /// The policies' bundles (each one's proposer, one candidate per decision).
    pub policies: Vec<PathBuf>,
    /// Anchor states.
    pub anchors: usize,
    /// Each policy's actions per anchor.
    pub samples: usize,
    /// Seed of the anchors' draw.
    pub seed: u64,
    /// Output folder: `support.json` and `support.png`.
    pub out: PathBuf,
}

/// `support.json`.
#[derive(Debug, Clone, Serialize)]
pub struct SupportResults {
    /// The command that made it.
    pub command: String,
    /// The CPU it ran on.
    pub cpu: String,
    /// The BC bundle.
    pub bc: String,
    /// The anchors, raw observation and goal.
    pub anchors: Vec<Anchor>,
    /// Reference actions per anchor.
    pub references: usize,
    /// Each policy's actions per anchor.
    pub samples: usize,
    /// The BC control first, then each policy.
    pub rows: Vec<SupportRow>,
}

/// One anchor state.
#[derive(Debug, Clone, Serialize)]
pub struct Anchor {
    /// Observation.
    pub obs: Vec<f32>,
    /// Goal.
    pub goal: Vec<f32>,
}

/// One policy's outside-BC95 rates.
#[derive(Debug, Clone, Serialize)]
pub struct SupportRow {
    /// The policy's bundle (its folder's name).
    pub policy: String,
    /// Share of its actions outside BC95, over every anchor.
    pub outside: f64,
    /// Per anchor.
    pub per_anchor: Vec<f64>,
}

/// A bundle's proposer, deciding one candidate at a time on the host, if
/// its widths are `data`'s.
fn sampler(dir: &Path, data: &Dataset) -> Result<LocalDecider<CandleBackend>> {
    let b = Bundle::load(dir).with_context(|| format!("loading {}", dir.display()))?;
    let m = &b.manifest;
    anyhow::ensure!(
        (m.obs_dim as usize, m.action_dim as usize) == (data.obs_dim, data.action_dim),
        "{} decides on observations of {} and actions of {}, the dataset has {} and {}",
        dir.display(),
        m.obs_dim,
        m.action_dim,
        data.obs_dim,
        data.action_dim
    );
    LocalDecider::new(m, CandleBackend::from_bundle(&b)?)
}

/// The actions of `policy` at an anchor for noise keys `keys`, row-major.
fn actions(
    policy: &mut LocalDecider<CandleBackend>,
    a: &Anchor,
    keys: impl Iterator<Item = u64>,
) -> Result<Vec<f32>> {
    let mut out = Vec::new();
    for key in keys {
        let d = policy.decision(&a.obs, &a.goal, 1, Selection::Critic, key)?;
        out.extend_from_slice(d.action());
    }
    Ok(out)
}

/// Runs the diagnostic: writes `support.json` and `support.png` to `out`.
pub fn run(cfg: &SupportConfig) -> Result<SupportResults> {
    anyhow::ensure!(cfg.anchors >= 1, "give at least one anchor");
    anyhow::ensure!(
        cfg.samples >= 1,
        "give each policy at least one action per anchor"
    );
    let data = Dataset::load(&cfg.data)?;
    let s = Sampler::new(&data, 0.99);
    let mut rng = rand::rngs::StdRng::seed_from_u64(cfg.seed);
    let anchors: Vec<Anchor> = (0..cfg.anchors)
        .map(|_| {
            let i = s.start(&mut rng);
            let g = s.goal(i, GoalMix::ACTOR, &mut rng);
            Anchor {
                obs: data.obs(i).to_vec(),
                goal: data.obs(g).to_vec(),
            }
        })
        .collect();
    let label = |p: &Path| {
        p.file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_else(|| p.display().to_string())
    };
    // Every bundle is loaded (and its widths checked) before the long work.
    let mut bc = sampler(&cfg.bc, &data)?;
    let mut policies = Vec::new();
    for p in &cfg.policies {
        policies.push((label(p), sampler(p, &data)?));
    }
    let dim = data.action_dim;
    let bar = crate::train::progress(
        None,
        (cfg.anchors * (1 + cfg.policies.len())) as u64,
        "support",
    );
    let mut regions = Vec::new();
    for a in &anchors {
        let reference = actions(&mut bc, a, 0..REFERENCES as u64)?;
        regions.push(Region::fit(&reference, dim)?);
    }
    let mut rows = Vec::new();
    let mut clouds = Vec::new();
    let fresh = || FRESH_KEYS..FRESH_KEYS + cfg.samples as u64;
    let control = (format!("{} (control)", label(&cfg.bc)), bc);
    for (name, mut policy) in std::iter::once(control).chain(policies) {
        let mut per_anchor = Vec::new();
        let mut cloud = Vec::new();
        for (a, r) in anchors.iter().zip(&regions) {
            let acts = actions(&mut policy, a, fresh())?;
            let outside = acts.chunks_exact(dim).filter(|x| r.outside(x)).count();
            per_anchor.push(outside as f64 / cfg.samples as f64);
            cloud.push(
                acts.chunks_exact(dim)
                    .map(|x| r.project(x))
                    .collect::<Vec<_>>(),
            );
            bar.inc(1);
        }
        let outside = per_anchor.iter().sum::<f64>() / per_anchor.len() as f64;
        rows.push(SupportRow {
            policy: name,
            outside,
            per_anchor,
        });
        clouds.push(cloud);
    }
    bar.finish_and_clear();
    let results = SupportResults {
        command: dpx_host::machine::command(),
        cpu: dpx_host::machine::cpu(),
        bc: cfg.bc.display().to_string(),
        anchors,
        references: REFERENCES,
        samples: cfg.samples,
        rows,
    };
    std::fs::create_dir_all(&cfg.out)?;
    std::fs::write(
        cfg.out.join("support.json"),
        serde_json::to_string_pretty(&results)? + "\n",
    )?;
    let panels: Vec<plot::SupportPanel> = regions
        .iter()
        .enumerate()
        .map(|(k, r)| plot::SupportPanel {
            title: format!("anchor {k}"),
            region: r,
            clouds: results
                .rows
                .iter()
                .zip(&clouds)
                .map(|(row, c)| {
                    (
                        format!("{} {:.0}%", row.policy, 100.0 * row.per_anchor[k]),
                        c[k].clone(),
                    )
                })
                .collect(),
        })
        .collect();
    plot::support(
        &cfg.out.join("support.png"),
        "outside BC95, per anchor",
        &panels,
    )?;
    Ok(results)
}
