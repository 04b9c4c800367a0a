//! Host/edge parity: deciders on the same contexts and the same candidate
//! noise, compared pair by pair: how often they pick the same candidate, how
//! far their actions and values are apart, and what a different pick costs
//! as the reference (host f32) critic sees it.

use crate::data::Dataset;
use crate::env::PointMaze;
use crate::eval::{evaluate, Choice, Decider, EvalConfig, EvalResult, LocalDecider};
use crate::export::quantize::dequantize_net;
use crate::export::Contexts;
use crate::policy::CandleBackend;
use anyhow::Result;
use dpx_edge::bundle::EdgeBackend;
use dpx_edge::bundle::{Bundle, MAX_WIDTH};
use dpx_edge::kernel::f32::PackedParamsBuf;
use dpx_edge::kernel::Isa;
use dpx_edge::{Backend, BackendError, NativeBackend};
use dpx_shared::wire::MAX_N;
use dpx_shared::Selection;
use rand::{RngExt, SeedableRng};
use serde::Serialize;

/// `count` contexts from `data`, reproducible from `seed`: a random row's
/// observation, and a random row's observation as the goal.
pub fn sample_contexts(data: &Dataset, count: usize, seed: u64) -> Contexts {
    let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
    let mut pick = || data.valid[rng.random_range(0..data.valid.len())];
    let mut ctx = Contexts::default();
    for _ in 0..count {
        ctx.obs.push(data.obs(pick()).to_vec());
        ctx.goals.push(data.obs(pick()).to_vec());
    }
    ctx
}

/// One decider's critic-selected decisions on every context (noise stream =
/// context index), with the reference critic's value of each chosen action.
#[derive(Debug, Clone)]
pub struct Picks {
    /// The decider's name.
    pub name: String,
    /// Its decision per context.
    pub choices: Vec<Choice>,
    /// The reference critic's value of each chosen action.
    pub values: Vec<f32>,
}

impl Picks {
    /// Runs `d` on `ctx` with `n` candidates, then scores its actions with
    /// `reference` (for the reference's own picks: [`decide_all`], then
    /// [`Picks::valued`]).
    pub fn record<B: Backend>(
        name: &str,
        d: &mut dyn Decider,
        reference: &mut LocalDecider<B>,
        ctx: &Contexts,
        n: usize,
    ) -> Result<Self> {
        let choices = decide_all(d, ctx, n, Selection::Critic)?;
        Self::valued(name, choices, reference, ctx)
    }

    /// Scores already made `choices` with `reference`.
    pub fn valued<B: Backend>(
        name: &str,
        choices: Vec<Choice>,
        reference: &mut LocalDecider<B>,
        ctx: &Contexts,
    ) -> Result<Self> {
        let values = ctx
            .obs
            .iter()
            .zip(&ctx.goals)
            .zip(&choices)
            .map(|((o, g), c)| reference.value(o, g, &c.action))
            .collect::<Result<_>>()?;
        Ok(Self {
            name: name.into(),
            choices,
            values,
        })
    }
}

/// `d`'s decision on every context among `n` candidates.
pub fn decide_all(
    d: &mut dyn Decider,
    ctx: &Contexts,
    n: usize,
    select: Selection,
) -> Result<Vec<Choice>> {
    ctx.obs
        .iter()
        .zip(&ctx.goals)
        .enumerate()
        .map(|(k, (o, g))| d.decide(o, g, n, select, k as u64))
        .collect()
}

/// How two deciders compare.
#[derive(Debug, Clone, Serialize)]
pub struct PairReport {
    /// First decider.
    pub a: String,
    /// Second decider.
    pub b: String,
    /// Contexts compared.
    pub contexts: usize,
    /// Fraction of contexts where both chose the same candidate.
    pub same_pick: f64,
    /// Largest absolute difference of an action entry where both chose the
    /// same candidate (where they did not, the actions are different candidates).
    pub max_action_diff: f64,
    /// Largest difference between the two deciders' own values of their
    /// picks (min over critic members), where both chose the same candidate;
    /// NaN when one of them picks without its critic.
    pub max_q_diff: f64,
    /// Mean over contexts of the reference critic's value of `a`'s action
    /// minus its value of `b`'s action: what choosing like `b` costs, as
    /// the reference sees it (0 where they pick alike).
    pub regret_mean: f64,
}

/// Compares two recorded deciders context by context.
pub fn pair(a: &Picks, b: &Picks) -> PairReport {
    let (mut same, mut max_action, mut max_q, mut regret) = (0usize, 0f64, 0f64, 0f64);
    for k in 0..a.choices.len() {
        let (x, y) = (&a.choices[k], &b.choices[k]);
        if x.chosen == y.chosen {
            same += 1;
            for (u, v) in x.action.iter().zip(&y.action) {
                max_action = max_action.max((u - v).abs() as f64);
            }
            // NaN (a decider that did not ask its critic) stays NaN.
            let d = (x.score - y.score).abs() as f64;
            max_q = if d > max_q || d.is_nan() { d } else { max_q };
        }
        regret += (a.values[k] - b.values[k]) as f64;
    }
    let count = a.choices.len().max(1) as f64;
    PairReport {
        a: a.name.clone(),
        b: b.name.clone(),
        contexts: a.choices.len(),
        same_pick: same as f64 / count,
        max_action_diff: max_action,
        max_q_diff: max_q,
        regret_mean: regret / count,
    }
}

/// Every pair of `picks`, in order: (0, 1), (0, 2), ..., (1, 2), ...
pub fn all_pairs(picks: &[Picks]) -> Vec<PairReport> {
    let mut out = Vec::new();
    for (i, a) in picks.iter().enumerate() {
        for b in &picks[i + 1..] {
            out.push(pair(a, b));
        }
    }
    out
}

/// Name of the reference backend, the trainer's own networks in candle.
pub const HOST: &str = "host-f32";

/// What [`record_backends`] returns.
#[derive(Debug, Clone)]
pub struct Recorded {
    /// The host reference first, then every edge backend the bundle has files for.
    pub backends: Vec<Picks>,
    /// `random-pick` (the host's candidates, a uniform pick: the regret
    /// that no critic at all costs) and, with int8 files, `int8-proposer`
    /// (native int8 proposer, native f32 critic), `int8-critic` (the other
    /// way round) and `int8-critic-weights` (f32 everywhere but the critic's
    /// weights, which are what its int8 weights stand for), which tell whose
    /// quantization, and which part of it, moves the picks.
    pub split: Vec<Picks>,
}

/// Records the host f32 reference (candle), every edge backend the bundle
/// has files for, and the split int8 backends on `ctx`; `progress` is
/// called once per backend.
pub fn record_backends(
    bundle: &Bundle,
    ctx: &Contexts,
    n: usize,
    isa: Isa,
    mut progress: impl FnMut(&str),
) -> Result<Recorded> {
    let m = &bundle.manifest;
    let mut host = LocalDecider::new(m, CandleBackend::from_bundle(bundle)?)?;
    progress(HOST);
    let choices = decide_all(&mut host, ctx, n, Selection::Critic)?;
    let mut backends = vec![Picks::valued(HOST, choices, &mut host, ctx)?];
    let random = decide_all(&mut host, ctx, n, Selection::Random)?;
    let mut split = vec![Picks::valued("random-pick", random, &mut host, ctx)?];
    for e in EdgeBackend::ALL {
        if e.is_int8() && !bundle.has_int8() {
            continue;
        }
        progress(e.name());
        let mut d = LocalDecider::new(m, e.build(bundle, isa)?)?;
        backends.push(Picks::record(e.name(), &mut d, &mut host, ctx, n)?);
    }
    if let Some(q) = bundle.int8_weights()? {
        let (f32, int8) = (EdgeBackend::NativeF32, EdgeBackend::NativeInt8);
        for (name, p, c) in [("int8-proposer", int8, f32), ("int8-critic", f32, int8)] {
            progress(name);
            let backend = Split {
                proposer: p.build(bundle, isa)?,
                critic: c.build(bundle, isa)?,
            };
            let mut d = LocalDecider::new(m, backend)?;
            split.push(Picks::record(name, &mut d, &mut host, ctx, n)?);
        }
        let name = "int8-critic-weights";
        progress(name);
        let cspec = &m.critic.net;
        let critics: Vec<Vec<f32>> = bundle
            .weights()
            .critics
            .iter()
            .zip(&q.critics)
            .map(|(p, layers)| dequantize_net(cspec, p, layers))
            .collect();
        let packed = |spec, params: &[f32]| {
            PackedParamsBuf::new(spec, params).map_err(|_| BackendError::Params)
        };
        let proposer = packed(&m.proposer, &bundle.weights().proposer)?;
        let critics = critics
            .iter()
            .map(|c| packed(cspec, c))
            .collect::<Result<Vec<_>, _>>()?;
        let members: Vec<_> = critics.iter().map(|c| c.view()).collect();
        let backend = NativeBackend::<MAX_N, MAX_WIDTH>::new_boxed(
            isa,
            &m.proposer,
            proposer.view(),
            cspec,
            &members,
        )?;
        let mut d = LocalDecider::new(m, backend)?;
        split.push(Picks::record(name, &mut d, &mut host, ctx, n)?);
    }
    Ok(Recorded { backends, split })
}

/// One backend's proposer with another's critic.
struct Split<'b> {
    proposer: Box<dyn Backend + 'b>,
    critic: Box<dyn Backend + 'b>,
}

impl Backend for Split<'_> {
    fn velocity(&mut self, inputs: &[f32], n: usize, out: &mut [f32]) -> Result<(), BackendError> {
        self.proposer.velocity(inputs, n, out)
    }

    fn critic(&mut self, inputs: &[f32], n: usize, out: &mut [f32]) -> Result<(), BackendError> {
        self.critic.critic(inputs, n, out)
    }
}

/// Success in the built-in environment, native f32 and native int8 on the
/// same episodes.
#[derive(Debug, Clone, Serialize)]
pub struct SuccessReport {
    /// Mean success, native f32.
    pub f32: f64,
    /// Mean success, native int8 (absent without int8 files).
    pub int8: Option<f64>,
    /// Episodes per backend.
    pub episodes: usize,
    /// Success per task.
    pub per_task: PerTaskByBackend,
}

/// Success per task of each backend.
#[derive(Debug, Clone, Serialize)]
pub struct PerTaskByBackend {
    /// Native f32.
    pub f32: Vec<f64>,
    /// Native int8.
    pub int8: Option<Vec<f64>>,
}

/// Runs `dpx eval`'s protocol with native f32 and, if the bundle has it,
/// native int8; `progress` is called once per episode.
pub fn success(
    bundle: &Bundle,
    maze: &PointMaze,
    n: usize,
    cfg: &EvalConfig,
    isa: Isa,
    mut progress: impl FnMut(),
) -> Result<SuccessReport> {
    let mut run = |e: EdgeBackend| -> Result<EvalResult> {
        let mut d = LocalDecider::new(&bundle.manifest, e.build(bundle, isa)?)?;
        evaluate(maze, &mut d, n, Selection::Critic, cfg, &mut progress)
    };
    let f32 = run(EdgeBackend::NativeF32)?;
    let int8 = if bundle.has_int8() {
        Some(run(EdgeBackend::NativeInt8)?)
    } else {
        None
    };
    Ok(SuccessReport {
        f32: f32.success,
        int8: int8.as_ref().map(|r| r.success),
        episodes: f32.episodes,
        per_task: PerTaskByBackend {
            f32: f32.per_task,
            int8: int8.map(|r| r.per_task),
        },
    })
}

/// What `dpx parity --json` prints.
#[derive(Debug, Clone, Serialize)]
pub struct ParityReport {
    /// The command that ran.
    pub command: String,
    /// The CPU it ran on.
    pub cpu: String,
    /// Bundle folder.
    pub bundle: String,
    /// Contexts compared.
    pub contexts: usize,
    /// Candidates per decision.
    pub n: usize,
    /// The native int8 kernel path that ran.
    pub native_int8_path: &'static str,
    /// Every pair of backends.
    pub pairs: Vec<PairReport>,
    /// The host reference against each split row of [`Recorded::split`].
    pub split: Vec<PairReport>,
    /// Success in the built-in environment, when asked for.
    pub success: Option<SuccessReport>,
}

impl ParityReport {
    /// Pairs up what [`record_backends`] recorded.
    pub fn new(
        bundle: &Bundle,
        n: usize,
        isa: Isa,
        recorded: &Recorded,
        success: Option<SuccessReport>,
    ) -> Self {
        let host = &recorded.backends[0];
        Self {
            command: dpx_host::machine::command(),
            cpu: dpx_host::machine::cpu(),
            bundle: bundle.dir.display().to_string(),
            contexts: host.choices.len(),
            n,
            native_int8_path: isa.kind().name(),
            pairs: all_pairs(&recorded.backends),
            split: recorded.split.iter().map(|s| pair(host, s)).collect(),
            success,
        }
    }
}
