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

#[cfg(test)]
mod tests {
    use super::*;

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
