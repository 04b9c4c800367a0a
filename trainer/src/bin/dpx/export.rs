//! `dpx export`: a bundle (manifest, ONNX, native weights) from two
//! checkpoints, or an untrained one of a given size.

use anyhow::Result;
use clap::{Args as ClapArgs, ValueEnum};
use dpx_trainer::data::Dataset;
use dpx_trainer::export::{export, synth, ExportOptions, Int8Calibration, CALIBRATION_CONTEXTS};
use dpx_trainer::train::{Checkpoint, DataSource};
use std::path::PathBuf;

#[derive(ClapArgs)]
pub struct Args {
    /// Proposer checkpoint or run directory.
    #[arg(long, required_unless_present = "synth")]
    proposer: Option<PathBuf>,
    /// Critic checkpoint or run directory.
    #[arg(long, required_unless_present = "synth")]
    critic: Option<PathBuf>,
    /// Write an untrained bundle of this size instead, f32 and int8
    /// (calibrated on standard-normal contexts): `paper` (for `dpx-edge
    /// bench --bundle`) or `tiny` (the fuzz targets' seed).
    #[arg(long, value_enum, conflicts_with_all = ["proposer", "critic", "quant", "data"])]
    synth: Option<SynthArg>,
    /// Output bundle folder.
    #[arg(long)]
    out: PathBuf,
    /// Environment name recorded in the manifest.
    #[arg(long, default_value = "pointmaze-medium")]
    env: String,
    /// Default number of candidates N (1 to 64).
    #[arg(long, default_value_t = 16, value_parser = crate::args::candidates)]
    n: usize,
    /// Euler steps K of the flow (1 for a one-step actor: TRL-RPG's).
    #[arg(long, default_value_t = dpx_shared::DEFAULT_FLOW_STEPS as usize, value_parser = dpx_host::numbers::count)]
    flow_steps: usize,
    /// Seed of the candidate noise.
    #[arg(long, default_value_t = 0)]
    noise_seed: u64,
    /// Also write int8 models (ONNX with integer matmuls, native int8
    /// weights), activation scales calibrated on contexts from --data.
    #[arg(long, value_enum)]
    quant: Option<QuantArg>,
    /// The training dataset, to calibrate int8 activation scales on
    /// (required with --quant; must be the checkpoints' dataset).
    #[arg(long, required_if_eq("quant", "int8"))]
    data: Option<PathBuf>,
    /// Calibration contexts drawn from --data.
    #[arg(long, default_value_t = CALIBRATION_CONTEXTS, value_parser = dpx_host::numbers::count)]
    calibration_contexts: usize,
    /// Largest int8 weight magnitude, 1 to 127. At 64 or less no two
    /// products of a u8 activation and a weight sum past 16 bits, so the
    /// AVX2 path multiplies with one instruction fewer per 32 products, at
    /// half the weight resolution (the int8 format is the same; every path
    /// computes the same bits).
    #[arg(long, default_value_t = FULL_RANGE, value_parser = clap::value_parser!(u8).range(1..=FULL_RANGE as i64))]
    int8_weight_max: u8,
}

/// `--int8-weight-max`'s default and bound: the whole symmetric int8 grid.
const FULL_RANGE: u8 = dpx_edge::kernel::quant::WEIGHT_MAX as u8;

#[derive(Clone, Copy, ValueEnum)]
enum SynthArg {
    /// The paper's size: 3 x 512 proposer and twin critic, obs 29 + goal
    /// 29, action 8, K = 10.
    Paper,
    /// Obs 2 + goal 2, action 2, one hidden layer of 8: files of a few kB.
    Tiny,
}

#[derive(Clone, Copy, ValueEnum)]
enum QuantArg {
    /// Symmetric per-channel int8 weights, calibrated uint8 activations.
    Int8,
}

pub fn run(a: Args) -> Result<()> {
    let weight_max = f32::from(a.int8_weight_max);
    if a.int8_weight_max != FULL_RANGE && a.quant.is_none() && a.synth.is_none() {
        anyhow::bail!("--int8-weight-max applies to int8 models: give --quant int8 (or --synth)");
    }
    let (proposer, critic) = match (a.synth, &a.proposer, &a.critic) {
        (Some(size), _, _) => {
            let m = match size {
                SynthArg::Paper => synth::synth_paper(&a.out, a.noise_seed, weight_max)?,
                SynthArg::Tiny => synth::synth_tiny(&a.out, a.noise_seed, weight_max)?,
            };
            let hidden: Vec<_> = m
                .proposer
                .layers()
                .filter(|l| l.hidden)
                .map(|l| l.output)
                .collect();
            eprintln!(
                "wrote untrained bundle {} (obs {}, action {}, hidden {hidden:?}, N = {}, f32 + int8)",
                a.out.display(),
                m.obs_dim,
                m.action_dim,
                m.default_n
            );
            return Ok(());
        }
        (None, Some(p), Some(c)) => (Checkpoint::load(p)?, Checkpoint::load(c)?),
        _ => anyhow::bail!("give --proposer and --critic, or --synth paper"),
    };
    let calibration = match (a.quant, &a.data) {
        (Some(QuantArg::Int8), Some(path)) => Some(
            Int8Calibration::from_dataset(
                &Dataset::load(path)?,
                &DataSource::of(path)?,
                &proposer,
                a.calibration_contexts,
                a.noise_seed,
            )?
            .with_weight_max(weight_max),
        ),
        _ => None,
    };
    let options = ExportOptions {
        env: a.env,
        default_n: a.n as u32,
        flow_steps: a.flow_steps as u32,
        noise_seed: a.noise_seed,
    };
    let m = export(&proposer, &critic, &options, calibration.as_ref(), &a.out)?;
    eprintln!(
        "wrote bundle {} ({:?} critic, N = {}, K = {}{})",
        a.out.display(),
        m.critic.kind,
        m.default_n,
        m.flow_steps,
        if m.int8.is_some() {
            ", f32 + int8"
        } else {
            ", f32"
        }
    );
    Ok(())
}
