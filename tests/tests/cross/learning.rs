//! Short training runs that must have learned something specific: toward a
//! goal 25 steps ahead on its trajectory, the proposer, FM-IQL's actor
//! (trained beside its IQL critic) and TRL-RPG's one-step actor (beside the
//! transitive critic) head where the maze's oracle heads, and
//! the transitive and Q-learning critics (the latter backed up through that
//! proposer's candidates) rank the oracle's direction above the opposite
//! one; the support diagnostic finds BC's own actions inside its BC95
//! region about 95% of the time.

use dpx_shared::{CriticKind, Selection};
use dpx_trainer::data::Dataset;
use dpx_trainer::env::PointMaze;
use dpx_trainer::eval::LocalDecider;
use dpx_trainer::export::{export, manifest_for, ExportOptions};
use dpx_trainer::policy::CandleBackend;
use dpx_trainer::support::{self, SupportConfig};
use dpx_trainer::train::critic::CriticConfig;
use dpx_trainer::train::engine::Engine;
use dpx_trainer::train::{self, Checkpoint, DataSource, RunConfig};
use rand::{RngExt, SeedableRng};

/// Unit vector from `s` toward the oracle's next cell for goal `g`.
fn oracle_dir(maze: &PointMaze, s: &[f32], g: &[f32]) -> [f32; 2] {
    let xy = [s[0] as f64, s[1] as f64];
    let sub = maze.oracle_subgoal(xy, [g[0] as f64, g[1] as f64]);
    let d = [(sub[0] - xy[0]) as f32, (sub[1] - xy[1]) as f32];
    let n = (d[0] * d[0] + d[1] * d[1]).sqrt().max(1e-6);
    [d[0] / n, d[1] / n]
}

#[test]
fn proposer_follows_the_oracle_and_critic_prefers_it() {
    let maze = PointMaze::new("pointmaze-medium").unwrap();
    let dir = tempfile::tempdir().unwrap();
    let data_path = dir.path().join("d.npz");
    super::small_dataset(200, 501, 1).save(&data_path).unwrap();
    let data = Dataset::load(&data_path).unwrap();
    let src = DataSource::of(&data_path).unwrap();
    let cfg = RunConfig {
        lr: 1e-3,
        tau: 0.05,
        checkpoint_every: 4000,
        ..RunConfig::new(4000, vec![64, 64], 0, Engine::DEFAULT)
    };
    let proposer = train::proposer::train(&data, &src, &cfg, &dir.path().join("p"), None).unwrap();
    // With TRL-RPG's actor beside it, which leaves the critic as it is alone.
    let trl = CriticConfig {
        trl_rpg_lambda: Some(1.0),
        ..CriticConfig::default_for(CriticKind::Transitive)
    };
    let critic =
        train::critic::train(&data, &src, &cfg, &trl, None, &dir.path().join("c"), None).unwrap();
    let rpg = Checkpoint::load(&dir.path().join("c/actor/checkpoint.postcard")).unwrap();
    assert!(
        dir.path().join("c/checkpoint.postcard").exists()
            && dir.path().join("p/metrics.jsonl").exists()
    );
    let q = CriticConfig::default_for(CriticKind::QLearning);
    let q_critic = train::critic::train(
        &data,
        &src,
        &cfg,
        &q,
        Some(&proposer),
        &dir.path().join("q"),
        None,
    )
    .unwrap();

    // IQL over 4-step targets, which the rank check below asks to learn
    // the oracle's direction as the one-step critics do.
    let iql_4 = CriticConfig {
        n_step: 4,
        ..CriticConfig::default_for(CriticKind::Iql)
    };
    let iql_4 = train::critic::train(
        &data,
        &src,
        &cfg,
        &iql_4,
        None,
        &dir.path().join("iql-4"),
        None,
    )
    .unwrap();

    let fm_iql = CriticConfig {
        fm_iql_alpha: Some(2.5),
        ..CriticConfig::default_for(CriticKind::Iql)
    };
    let iql_dir = dir.path().join("iql");
    let iql = train::critic::train(&data, &src, &cfg, &fm_iql, None, &iql_dir, None).unwrap();
    let actor = Checkpoint::load(&iql_dir.join("actor/checkpoint.postcard")).unwrap();

    let options = ExportOptions {
        env: "pointmaze-medium".into(),
        default_n: 16,
        flow_steps: 10,
        noise_seed: 0,
    };
    let m = manifest_for(&proposer, &critic, &options).unwrap();
    let mut rng = rand::rngs::StdRng::seed_from_u64(4);
    let trials = 300;
    let mut data_cos = 0f32;
    let mut contexts = Vec::new();
    for _ in 0..trials {
        let i = data.valid[rng.random_range(0..data.valid.len())];
        let j = (i + 25).min(data.final_index[i]);
        let (s, g) = (data.obs(i).to_vec(), data.obs(j).to_vec());
        let dir = oracle_dir(&maze, &s, &g);
        data_cos += cosine(data.action(i), &dir);
        contexts.push((s, g, dir));
    }
    // The noisy dataset itself reaches about 0.6; an untrained proposer about 0.
    let data_cos = data_cos / trials as f32;
    let actor_m = manifest_for(&actor, &iql, &options).unwrap();
    let one_step = ExportOptions {
        flow_steps: 1,
        ..options.clone()
    };
    assert!(
        manifest_for(&rpg, &critic, &options).is_err(),
        "a one-step actor run as a 10-step flow"
    );
    let rpg_m = manifest_for(&rpg, &critic, &one_step).unwrap();
    let runs = [
        ("proposer", &proposer, &critic, &m),
        ("FM-IQL actor", &actor, &iql, &actor_m),
        ("TRL-RPG actor", &rpg, &critic, &rpg_m),
    ];
    let mut cosines = Vec::new();
    for (name, p, c, m) in runs {
        let cos = follows_the_oracle(m, CandleBackend::new(p, c).unwrap(), &contexts);
        eprintln!("the {name}'s mean cosine to the oracle {cos:.3} (dataset {data_cos:.3})");
        assert!(
            cos > 0.2 && cos > 0.4 * data_cos,
            "the {name} does not follow the oracle: mean cosine {cos} (data {data_cos})"
        );
        cosines.push(cos);
    }
    // The advantage weights pick the dataset's better actions to clone.
    assert!(
        cosines[1] > cosines[0] + 0.1,
        "FM-IQL's actor follows the oracle no better than BC: {cosines:?}"
    );
    // The critic's gradient at the actor's own action leads it past BC.
    assert!(
        cosines[2] > cosines[0] + 0.1,
        "TRL-RPG's actor follows the oracle no better than BC: {cosines:?}"
    );

    // The support diagnostic: BC on fresh noise leaves its own BC95 region
    // about 5% of the time (by construction). (FM-IQL's actor here clones
    // BC's densest actions, toward the oracle, so it stays inside as often.)
    let (bc_bundle, actor_bundle) = (dir.path().join("bc"), dir.path().join("fm-iql"));
    export(&proposer, &critic, &options, None, &bc_bundle).unwrap();
    export(&actor, &iql, &options, None, &actor_bundle).unwrap();
    let out = dir.path().join("support");
    let r = support::run(&SupportConfig {
        data: data_path.clone(),
        bc: bc_bundle,
        policies: vec![actor_bundle],
        anchors: 4,
        samples: 250,
        seed: 0,
        out: out.clone(),
    })
    .unwrap();
    let (control, coupled) = (r.rows[0].outside, r.rows[1].outside);
    eprintln!("outside BC95: BC {control:.3}, FM-IQL {coupled:.3}");
    assert!(
        (0.01..0.12).contains(&control),
        "BC's own actions: {control}"
    );
    assert!((0.0..=1.0).contains(&coupled) && r.rows[1].per_anchor.len() == 4);
    let png = std::fs::read(out.join("support.png")).unwrap();
    assert!(png.starts_with(b"\x89PNG") && png.len() > 10_000);
    assert!(out.join("support.json").exists());
    for (name, c) in [
        ("transitive", &critic),
        ("Q-learning", &q_critic),
        ("4-step IQL", &iql_4),
    ] {
        let pref = prefers_the_oracle(&m, CandleBackend::new(&proposer, c).unwrap(), &contexts);
        eprintln!(
            "the {name} critic prefers the oracle's direction in {:.1}%",
            100.0 * pref
        );
        assert!(
            pref > 0.75,
            "the {name} critic does not rank the oracle's direction first: {pref}"
        );
    }
}

fn cosine(a: &[f32], dir: &[f32; 2]) -> f32 {
    (a[0] * dir[0] + a[1] * dir[1]) / (a[0] * a[0] + a[1] * a[1]).sqrt().max(1e-6)
}

/// The mean cosine between a policy's action (one candidate, N = 1) and the
/// oracle's direction, over `(observation, goal, oracle direction)` contexts.
fn follows_the_oracle(
    m: &dpx_shared::Manifest,
    backend: CandleBackend,
    contexts: &[(Vec<f32>, Vec<f32>, [f32; 2])],
) -> f32 {
    let mut policy = LocalDecider::new(m, backend).unwrap();
    let total: f32 = contexts
        .iter()
        .enumerate()
        .map(|(k, (s, g, dir))| {
            let d = policy
                .decision(s, g, 1, Selection::Critic, k as u64)
                .unwrap();
            cosine(d.action(), dir)
        })
        .sum();
    total / contexts.len() as f32
}

/// How often the critic scores the oracle's direction above its opposite,
/// over `(observation, goal, oracle direction)` contexts.
fn prefers_the_oracle(
    m: &dpx_shared::Manifest,
    mut backend: CandleBackend,
    contexts: &[(Vec<f32>, Vec<f32>, [f32; 2])],
) -> f32 {
    let mut prefers = 0;
    for (s, g, dir) in contexts {
        let mut rows = Vec::new();
        for sign in [1.0f32, -1.0] {
            let n = &m.normalization;
            let (mut s_std, mut g_std) = (vec![0f32; s.len()], vec![0f32; g.len()]);
            dpx_shared::standardize(s, &n.obs_mean, &n.obs_std, &mut s_std);
            dpx_shared::standardize(g, &n.goal_mean, &n.goal_std, &mut g_std);
            rows.extend(s_std.into_iter().chain(g_std));
            rows.extend([sign * dir[0], sign * dir[1]]);
        }
        let mut q = [0f32; 4];
        dpx_edge::Backend::critic(&mut backend, &rows, 2, &mut q).unwrap();
        prefers += (q[0].min(q[1]) > q[2].min(q[3])) as usize;
    }
    prefers as f32 / contexts.len() as f32
}
