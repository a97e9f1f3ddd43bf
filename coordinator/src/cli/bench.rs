//! `gprl bench`: the whole evolution loop of a preset, timed.

use std::process::ExitCode;

use anyhow::{Result, bail};
use clap::Args;

use super::evaluator::{EvaluatorArgs, env_impl_flag, evaluator_options};
use crate::config::{AUTO_IMPLEMENTATION, RunConfig};
use crate::console::outln;
use crate::distributed::EnvRequest;
use crate::evolve::{self, StopFlag, TrainOutcome};
use crate::output::RunDir;
use crate::placement::evaluator_for;
use crate::progress::Silent;

/// Python reference cost of one simulated step on this project's 2-core machine (DEAP + gymnasium in one
/// process, `scripts/baseline/deap_cartpole.py`; see docs/results.md).
pub const PYTHON_US_PER_STEP: f64 = 17.8;

/// `gprl bench`.
#[derive(Debug, Args)]
pub struct BenchArgs {
    /// Environment whose preset runs.
    #[arg(long, default_value = "CartPole-v1")]
    pub env: String,
    /// Generations (default: the preset's).
    #[arg(long)]
    pub generations: Option<u32>,
    /// The run seed.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// The evaluator.
    #[command(flatten)]
    pub evaluator: EvaluatorArgs,
}

/// `gprl bench`: a whole training run of the preset (selection, variation, compilation, simulation,
/// checkpoints) in a temporary directory; reports training steps per second and the ratio to the Python
/// reference.
pub(super) fn run(a: BenchArgs) -> Result<ExitCode> {
    let mut cfg = RunConfig::build(Some(&a.env), None, Some(a.seed))?;
    if let Some(g) = a.generations {
        cfg.evolution.generations = g;
    }
    // The test phase is not part of the loop being measured.
    cfg.test.episodes = 1;
    let request = EnvRequest::Configured {
        id: &cfg.env.id,
        implementation: env_impl_flag(&a.evaluator)?.unwrap_or(AUTO_IMPLEMENTATION),
    };
    let (env, evaluator) = evaluator_for(&evaluator_options(&a.evaluator, None)?, request, &StopFlag::new())?;
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos());
    let tmp = std::env::temp_dir().join(format!("gprl-bench-{}-{nanos}", std::process::id()));
    let dir = RunDir::new(&tmp);
    let stop = StopFlag::new();
    let outcome = evolve::train(&cfg, &env, evaluator.as_ref(), &dir, &stop, &mut Silent);
    let _ = std::fs::remove_dir_all(&tmp);
    let TrainOutcome::Finished(summary) = outcome? else {
        bail!("the benchmark run was stopped");
    };
    let r = &summary.run;
    let us_per_step = r.train_wall_seconds / r.train_steps as f64 * 1e6;
    outln!(
        "{} preset, seed {}, {} generations, {}: {} episodes, {} steps in {:.2} s",
        cfg.env.id,
        cfg.seed,
        cfg.evolution.generations,
        r.evaluator,
        r.train_episodes,
        r.train_steps,
        r.train_wall_seconds
    );
    outln!(
        "{:.3e} steps/s = {:.4} µs per simulated step (whole loop); Python reference {PYTHON_US_PER_STEP} µs/step → {:.0}×",
        r.train_steps as f64 / r.train_wall_seconds,
        us_per_step,
        PYTHON_US_PER_STEP / us_per_step
    );
    outln!(
        "chosen policy: {} (complexity {}, training mean {:.2})",
        summary.policy.formula,
        summary.policy.complexity,
        summary.policy.train_mean
    );
    Ok(ExitCode::SUCCESS)
}
