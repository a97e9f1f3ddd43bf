//! `gprl bench`: the whole evolution loop of a preset, timed.

use std::process::ExitCode;

use anyhow::{Result, bail};
use clap::Args;

use super::evaluator::{EvaluatorArgs, env_impl_flag, evaluator_options};
use crate::console::outln;
use crate::distributed::EnvRequest;
use crate::output::RunDir;
use crate::placement::evaluator_for;
use crate::session::{self, StopFlag, TrainOutcome};
use gprl_engine::config::{AUTO_IMPLEMENTATION, RunConfig};
use gprl_engine::progress::Silent;

/// Python reference cost of one simulated step of CartPole-v1 (DEAP 1.4.4 + gymnasium 1.4.0 in one process, the
/// paper's stack: 500 generations in 180 s), measured on 2026-12-13 on the project's 2-core machine; see
/// docs/results.md. It is a figure of that machine, not of the one `gprl bench` runs on.
pub const PYTHON_US_PER_STEP: f64 = 17.8;

/// Where [`PYTHON_US_PER_STEP`] comes from, as `gprl bench` prints it.
const REFERENCE_SOURCE: &str = "DEAP + gymnasium CartPole-v1 loop measured 2026-12-13 on the project's 2-core \
                                machine, not on this one (docs/results.md); measure it here with \
                                scripts/baseline/deap_cartpole.py and pass its us_per_env_step_incl_policy as \
                                --python-us-per-step";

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
    /// The Python reference's µs per simulated step measured on this machine
    /// (`scripts/baseline/deap_cartpole.py`'s `us_per_env_step_incl_policy`), instead of the recorded figure.
    #[arg(long, value_name = "US")]
    pub python_us_per_step: Option<f64>,
    /// The evaluator.
    #[command(flatten)]
    pub evaluator: EvaluatorArgs,
}

/// `gprl bench`: a whole training run of the preset (selection, variation, compilation, simulation,
/// checkpoints) in a temporary directory; reports training steps per second and the ratio to the Python
/// reference.
pub(super) fn run(a: BenchArgs) -> Result<ExitCode> {
    if let Some(us) = a.python_us_per_step
        && !(us.is_finite() && us > 0.0)
    {
        bail!("--python-us-per-step must be a positive number of microseconds, got {us}");
    }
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
    let outcome = session::train(&cfg, &env, evaluator.as_ref(), &dir, &stop, &mut Silent);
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
        "{:.3e} steps/s = {:.4} µs per simulated step (whole loop)",
        r.train_steps as f64 / r.train_wall_seconds,
        us_per_step
    );
    outln!("{}", reference_line(&cfg.env.id, us_per_step, a.python_us_per_step));
    outln!(
        "chosen policy: {} (complexity {}, training mean {:.2})",
        summary.policy.formula,
        summary.policy.complexity,
        summary.policy.train_mean
    );
    Ok(ExitCode::SUCCESS)
}

/// The comparison with the Python reference: measured here when `measured` is given, else the recorded figure
/// with where it comes from; none for an environment other than CartPole-v1, which the reference does not run.
fn reference_line(env: &str, us_per_step: f64, measured: Option<f64>) -> String {
    if env != "CartPole-v1" {
        return format!("no Python reference for {env} (the recorded one is of CartPole-v1)");
    }
    match measured {
        Some(us) => format!(
            "Python reference {us} µs/step (given with --python-us-per-step) → {:.0}×",
            us / us_per_step
        ),
        None => format!(
            "recorded Python reference {PYTHON_US_PER_STEP} µs/step → {:.0}× ({REFERENCE_SOURCE})",
            PYTHON_US_PER_STEP / us_per_step
        ),
    }
}
