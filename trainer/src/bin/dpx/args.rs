//! Command-line values more than one command takes, and what they map to
//! in the library.

use clap::{Args, ValueEnum};
use dpx_shared::{CriticKind, Selection};
use dpx_trainer::recipe::Method;
use dpx_trainer::train::engine::{Backend, Engine, Precision};
use dpx_trainer::train::loss::TransitiveLoss;
use dpx_trainer::train::LrSchedule;

/// How networks are trained.
#[derive(Args, Clone)]
pub struct EngineArgs {
    /// Training backend.
    #[arg(long, value_enum, default_value_t = BackendArg::Fused)]
    backend: BackendArg,
    /// Matmul precision of the fused backend (candle is f32). bf16 is not
    /// the default until it is shown to learn as well as f32.
    #[arg(long, value_enum, default_value_t = PrecisionArg::F32)]
    precision: PrecisionArg,
}

impl EngineArgs {
    pub fn engine(&self) -> Engine {
        match self.backend {
            BackendArg::Candle => Engine::CANDLE,
            BackendArg::Fused => Engine {
                backend: Backend::Fused,
                precision: match self.precision {
                    PrecisionArg::Auto => Engine::fastest_for_this_cpu().precision,
                    PrecisionArg::F32 => Precision::F32,
                    PrecisionArg::Bf16 => Precision::Bf16,
                },
            },
        }
    }
}

#[derive(Clone, Copy, ValueEnum)]
enum BackendArg {
    /// dpx's fused CPU kernels (dpx-mlp): the fast one.
    Fused,
    /// candle, the reference implementation.
    Candle,
}

#[derive(Clone, Copy, ValueEnum)]
enum PrecisionArg {
    /// bf16 matmuls where the CPU has AMX or AVX-512 BF16, f32 elsewhere.
    Auto,
    /// f32 matmuls.
    F32,
    /// bf16 matmuls with f32 sums and f32 master weights (slow without AMX).
    Bf16,
}

#[derive(Clone, Copy, ValueEnum)]
pub enum LrScheduleArg {
    /// The same rate at every step.
    Constant,
    /// Half a cosine from the rate down to zero at the last step.
    Cosine,
}

impl From<LrScheduleArg> for LrSchedule {
    fn from(s: LrScheduleArg) -> Self {
        match s {
            LrScheduleArg::Constant => Self::Constant,
            LrScheduleArg::Cosine => Self::Cosine,
        }
    }
}

#[derive(Clone, Copy, ValueEnum)]
pub enum TransitiveLossArg {
    /// TRL's binary cross-entropy against gamma^d.
    Bce,
    /// Squared error of log Q against log gamma^d.
    LogDistance,
}

impl From<TransitiveLossArg> for TransitiveLoss {
    fn from(l: TransitiveLossArg) -> Self {
        match l {
            TransitiveLossArg::Bce => TransitiveLoss::Bce,
            TransitiveLossArg::LogDistance => TransitiveLoss::LogDistance,
        }
    }
}

#[derive(Clone, Copy, ValueEnum)]
pub enum CriticArg {
    /// Transitive RL (long horizons without long bootstrap chains).
    Transitive,
    /// Implicit Q-learning.
    Iql,
    /// Q-learning, backed up through the frozen proposer's candidates.
    QLearning,
}

impl From<CriticArg> for CriticKind {
    fn from(c: CriticArg) -> Self {
        match c {
            CriticArg::Transitive => CriticKind::Transitive,
            CriticArg::Iql => CriticKind::Iql,
            CriticArg::QLearning => CriticKind::QLearning,
        }
    }
}

/// A column of the paper's table (`dpx bench learn --methods`).
#[derive(Clone, Copy, ValueEnum)]
pub enum MethodArg {
    /// The frozen flow-matching proposer alone (N = 1).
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

impl From<MethodArg> for Method {
    fn from(m: MethodArg) -> Self {
        match m {
            MethodArg::FmBc => Method::FmBc,
            MethodArg::FmIql => Method::FmIql,
            MethodArg::TrlRpg => Method::TrlRpg,
            MethodArg::RerankIql => Method::RerankIql,
            MethodArg::RerankTransitive => Method::RerankTransitive,
            MethodArg::RerankQLearning => Method::RerankQLearning,
        }
    }
}

#[derive(Clone, Copy, ValueEnum)]
pub enum SelectArg {
    /// The critic's best candidate.
    Critic,
    /// A uniform pick (the control).
    Random,
}

impl From<SelectArg> for Selection {
    fn from(s: SelectArg) -> Self {
        match s {
            SelectArg::Critic => Selection::Critic,
            SelectArg::Random => Selection::Random,
        }
    }
}

/// A goal mixture of exactly four shares.
pub fn goals(flag: &str, shares: Vec<f64>) -> anyhow::Result<[f64; 4]> {
    shares.try_into().map_err(|g: Vec<f64>| {
        anyhow::anyhow!(
            "{flag} takes 4 shares (current, geometric, trajectory, random), got {}",
            g.len()
        )
    })
}

/// The candidates of one decision, as `--n` takes them: 1 to the wire's
/// largest N.
pub fn candidates(s: &str) -> Result<usize, String> {
    let n = dpx_host::numbers::count(s)?;
    let max = dpx_shared::wire::MAX_N;
    if n <= max {
        Ok(n)
    } else {
        Err(format!(
            "must be at most {max} (the decision's largest N), got {n}"
        ))
    }
}
