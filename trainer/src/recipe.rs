//! What to train: the proposer's run and each critic's run and settings, as
//! one value. `dpx quickstart` and `dpx bench learn` each start from their
//! recipe here, take their command line's changes on top, and train it
//! with [`crate::lanes`]; docs/method.md ("Recipes") gives each recipe's
//! values and why they differ.

use crate::train::critic::CriticConfig;
use crate::train::engine::{Backend, Engine, Precision};
use crate::train::loss::TransitiveLoss;
use crate::train::RunConfig;
use dpx_shared::CriticKind;

/// A proposer and the critics trained with it.
#[derive(Debug, Clone)]
pub struct Recipe {
    /// The proposer's run.
    pub proposer: RunConfig,
    /// The critics, each with its own run (its steps, width, rate).
    pub critics: Vec<CriticRecipe>,
}

/// One critic of a recipe.
#[derive(Debug, Clone)]
pub struct CriticRecipe {
    /// Its run.
    pub run: RunConfig,
    /// Its settings.
    pub config: CriticConfig,
}

impl Recipe {
    /// The quickstart's recipe on `engine`, with a `kind` critic: a budget
    /// of about 15 minutes of training on two threads, one per network, so
    /// it depends on what this engine does in that time. The proposer is
    /// done well within it (BC success stops rising long before); the
    /// critic is the bottleneck. With bf16 matmuls it gets a 3 x 512
    /// network, which ranked the easy tasks right more steadily than
    /// 3 x 256 at any step count tried; in f32 on an AVX2 core a 3 x 512
    /// critic makes about a ninth of the steps AMX bf16 makes, so it gets
    /// 3 x 256, and the recipe measured best for it among the critic
    /// variants (log-distance loss, twice the learning rate, two fifths
    /// random goals each the nearest of 16 rows to the start). That recipe
    /// was never run with bf16 matmuls, which keep theirs.
    pub fn quickstart(engine: Engine, kind: CriticKind, seed: u64) -> Self {
        let bf16 = engine.backend == Backend::Fused && engine.precision == Precision::Bf16;
        let proposer = RunConfig::new(100_000, vec![256; 3], seed, engine);
        let mut config = CriticConfig::default_for(kind);
        let run = if bf16 {
            config.goals = HALF_GEOMETRIC_HALF_TRAJECTORY;
            config.transitive_loss = TransitiveLoss::Bce;
            RunConfig::new(75_000, vec![512; 3], seed, engine)
        } else {
            config.goals = [0.0, 0.3, 0.3, 0.4];
            config.transitive_loss = TransitiveLoss::LogDistance;
            config.random_goal_candidates = 16;
            RunConfig {
                lr: 6e-4,
                ..RunConfig::new(64_000, vec![256; 3], seed, engine)
            }
        };
        Self {
            proposer,
            critics: vec![CriticRecipe { run, config }],
        }
    }

    /// `dpx bench learn`'s recipe on `engine` for the `kinds` critics: the
    /// settings its committed results ran with, so that they rerun to the
    /// episode. Each critic its method's defaults for 32,000 steps of a
    /// 3 x 256 network; the transitive one with half geometric, half
    /// trajectory goals and the cross-entropy loss. Seeds are each run's.
    pub fn bench_learn(engine: Engine, kinds: &[CriticKind]) -> Self {
        let critics = kinds
            .iter()
            .map(|&kind| {
                let mut config = CriticConfig::default_for(kind);
                if kind == CriticKind::Transitive {
                    config.goals = HALF_GEOMETRIC_HALF_TRAJECTORY;
                }
                CriticRecipe {
                    run: RunConfig::new(32_000, vec![256; 3], 0, engine),
                    config,
                }
            })
            .collect();
        Self {
            proposer: RunConfig::new(100_000, vec![256; 3], 0, engine),
            critics,
        }
    }

    /// The same recipe with every run's seed `seed`.
    pub fn with_seed(&self, seed: u64) -> Self {
        let mut r = self.clone();
        r.proposer.seed = seed;
        for c in &mut r.critics {
            c.run.seed = seed;
        }
        r
    }
}

/// Half geometric, half uniform-trajectory goals: farther pairs than the
/// method's geometric-only default, measured better for the far tasks with
/// the cross-entropy critic (`scripts/compare-critics.sh`).
pub const HALF_GEOMETRIC_HALF_TRAJECTORY: [f64; 4] = [0.0, 0.5, 0.5, 0.0];

/// A column of the paper's table, as `dpx bench learn --methods` names it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Method {
    /// The frozen proposer alone (N = 1).
    FmBc,
    /// FM-IQL's coupled actor, alone and reranked by its IQL critic.
    FmIql,
    /// TRL-RPG's coupled actor, alone and reranked by its transitive critic.
    TrlRpg,
    /// The proposer reranked by the IQL critic.
    RerankIql,
    /// The proposer reranked by the transitive critic.
    RerankTransitive,
    /// The proposer reranked by the Q-learning critic.
    RerankQLearning,
}

/// FM-IQL's alpha on each of the paper's manipulation environments
/// (cube-double, scene, puzzle-4x4), and so on every other.
pub const PAPER_FM_IQL_ALPHA: f64 = 2.5;

/// TRL-RPG's lambda as the paper sets it for `env`: 2 on puzzle-4x4, 1 on
/// cube-double and scene. Where the paper gives none, the puzzles take
/// puzzle-4x4's and every other environment cube-double's.
pub fn paper_trl_rpg_lambda(env: &str) -> f64 {
    if env.starts_with("puzzle-") {
        2.0
    } else {
        1.0
    }
}

/// What `methods` train on `env`: the critics (in `dpx bench learn`'s
/// order), FM-IQL's alpha and TRL-RPG's lambda (the paper's unless given).
/// A coupled rival trains beside its critic, so that critic's rerank comes
/// with it; FM-BC comes with every run. A weight given for a rival not
/// asked for is refused.
pub fn for_methods(
    methods: &[Method],
    env: &str,
    alpha: Option<f64>,
    lambda: Option<f64>,
) -> anyhow::Result<(Vec<CriticKind>, Option<f64>, Option<f64>)> {
    let has = |m| methods.contains(&m);
    anyhow::ensure!(
        alpha.is_none() || has(Method::FmIql),
        "--fm-iql-alpha is FM-IQL's weight: add fm-iql to --methods"
    );
    anyhow::ensure!(
        lambda.is_none() || has(Method::TrlRpg),
        "--trl-rpg-lambda is TRL-RPG's weight: add trl-rpg to --methods"
    );
    let kinds = [
        (
            CriticKind::Transitive,
            has(Method::RerankTransitive) || has(Method::TrlRpg),
        ),
        (
            CriticKind::Iql,
            has(Method::RerankIql) || has(Method::FmIql),
        ),
        (CriticKind::QLearning, has(Method::RerankQLearning)),
    ];
    let kinds = kinds
        .iter()
        .filter(|(_, on)| *on)
        .map(|(k, _)| *k)
        .collect();
    let alpha = has(Method::FmIql).then(|| alpha.unwrap_or(PAPER_FM_IQL_ALPHA));
    let lambda = has(Method::TrlRpg).then(|| lambda.unwrap_or(paper_trl_rpg_lambda(env)));
    Ok((kinds, alpha, lambda))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn methods_train_what_their_columns_need_with_the_papers_weights() {
        use Method::*;
        let all = [
            FmBc,
            FmIql,
            TrlRpg,
            RerankIql,
            RerankTransitive,
            RerankQLearning,
        ];
        let (kinds, alpha, lambda) = for_methods(&all, "puzzle-4x4-play-v0", None, None).unwrap();
        assert_eq!(
            kinds,
            [
                CriticKind::Transitive,
                CriticKind::Iql,
                CriticKind::QLearning
            ]
        );
        assert_eq!((alpha, lambda), (Some(2.5), Some(2.0)));
        let (_, _, lambda) = for_methods(&all, "cube-double-play-v0", None, None).unwrap();
        assert_eq!(lambda, Some(1.0));
        let (kinds, alpha, lambda) =
            for_methods(&[FmBc, TrlRpg], "scene-play-v0", None, Some(0.5)).unwrap();
        assert_eq!(
            (kinds, alpha, lambda),
            (vec![CriticKind::Transitive], None, Some(0.5))
        );
        let (kinds, ..) = for_methods(&[FmBc], "scene-play-v0", None, None).unwrap();
        assert!(kinds.is_empty());
        let err = for_methods(&[RerankIql], "scene-play-v0", Some(1.0), None).unwrap_err();
        assert!(err.to_string().contains("add fm-iql"), "{err}");
        let err = for_methods(&[RerankTransitive], "scene-play-v0", None, Some(1.0)).unwrap_err();
        assert!(err.to_string().contains("add trl-rpg"), "{err}");
    }

    #[test]
    fn each_engine_gets_its_measured_quickstart_critic() {
        let f32 = Recipe::quickstart(Engine::DEFAULT, CriticKind::Transitive, 3);
        let c = &f32.critics[0];
        assert_eq!(
            (c.run.steps, c.run.hidden.as_slice()),
            (64_000, &[256; 3][..])
        );
        assert_eq!((c.run.lr, c.config.random_goal_candidates), (6e-4, 16));
        assert_eq!(c.config.transitive_loss, TransitiveLoss::LogDistance);
        assert_eq!((f32.proposer.seed, c.run.seed), (3, 3));
        let bf16 = Engine {
            backend: Backend::Fused,
            precision: Precision::Bf16,
        };
        let c = &Recipe::quickstart(bf16, CriticKind::Transitive, 0).critics[0];
        assert_eq!(
            (c.run.steps, c.run.hidden[0], c.run.lr),
            (75_000, 512, 3e-4)
        );
        assert_eq!(c.config.goals, HALF_GEOMETRIC_HALF_TRAJECTORY);
        // candle is f32 whatever the precision flag says.
        let candle = Recipe::quickstart(Engine::CANDLE, CriticKind::Transitive, 0);
        assert_eq!(candle.critics[0].run.steps, 64_000);
    }

    #[test]
    fn bench_learn_keeps_the_method_defaults_but_for_the_transitive_goals() {
        let kinds = [CriticKind::Transitive, CriticKind::Iql];
        let r = Recipe::bench_learn(Engine::DEFAULT, &kinds).with_seed(7);
        assert_eq!(r.critics[0].config.goals, HALF_GEOMETRIC_HALF_TRAJECTORY);
        assert_eq!(
            r.critics[1].config.goals,
            CriticConfig::default_for(CriticKind::Iql).goals
        );
        assert!(r
            .critics
            .iter()
            .all(|c| c.run.seed == 7 && c.run.steps == 32_000));
        assert_eq!(r.proposer.seed, 7);
    }
}
