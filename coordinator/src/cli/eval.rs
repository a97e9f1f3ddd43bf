//! `gprl eval`: a saved policy re-tested on fresh episodes, in batches, on the evaluator the flags choose.

use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;
use std::time::Instant;

use anyhow::{Context, Result, bail};
use clap::Args;
use gprl_core::bytecode::{Limits, Program};

use super::evaluator::{EvaluatorArgs, env_impl_flag, evaluator_options};
use super::{invalid_note, verified_policy};
use crate::console::outln;
use crate::distributed::EnvRequest;
use crate::placement::{PlacementError, evaluator_for, spec_differences, worker_command};
use crate::session::StopFlag;
use gprl_engine::eval::ucb::ReturnStats;
use gprl_engine::eval::{EpisodeJob, PolicyCode};
use gprl_engine::seeds;

/// `gprl eval`.
#[derive(Debug, Args)]
pub struct EvalArgs {
    /// The policy file written by `gprl train`, or its run directory.
    pub policy: PathBuf,
    /// Number of episodes.
    #[arg(long, default_value_t = 1000)]
    pub episodes: u64,
    /// Seed of the episode stream (default: the one `gprl train` tested with, which reproduces
    /// `test_mean` when the episode count is the same).
    #[arg(long)]
    pub seed: Option<u64>,
    /// The evaluator.
    #[command(flatten)]
    pub evaluator: EvaluatorArgs,
}

/// Episodes `gprl eval` hands the evaluator at once: the jobs of a long evaluation are made batch by batch, so
/// `--episodes 1000000000000` costs time, not memory.
const EVAL_BATCH: u64 = 10_000;

/// What [`evaluate`] measured.
#[derive(Clone, Debug)]
pub struct Evaluation {
    /// The returns' mean, spread and rejected count.
    pub stats: ReturnStats,
    /// Steps simulated.
    pub steps: u64,
    /// Wall time of the episodes.
    pub seconds: f64,
}

/// `episodes` fresh episodes of policy `policy_id` (whose validated bytecode is `bytes`) on `evaluator`: episode
/// `i` runs with `seeds::test_seed(seed, policy_id, i)`, so a policy file's own `test_seed` and `test_episodes`
/// reproduce its `test_mean`. Jobs are made [`EVAL_BATCH`] at a time.
pub fn evaluate(
    policy_id: u64,
    bytes: Vec<u8>,
    env: &gprl_core::envs::EnvSpec,
    evaluator: &dyn gprl_engine::eval::Evaluator,
    episodes: u64,
    seed: u64,
) -> Result<Evaluation> {
    let code = Arc::new(PolicyCode::new(bytes));
    let t0 = Instant::now();
    let (mut stats, mut steps) = (ReturnStats::default(), 0u64);
    let mut start = 0;
    while start < episodes {
        let end = start.saturating_add(EVAL_BATCH).min(episodes);
        let jobs: Vec<EpisodeJob> = (start..end)
            .map(|i| EpisodeJob {
                policy: code.clone(),
                seed: seeds::test_seed(seed, policy_id, i),
                descriptor_indices: Vec::new(),
            })
            .collect();
        for r in evaluator.evaluate(env, &jobs)? {
            stats.push(r.episode_return);
            steps = steps.saturating_add(r.steps);
        }
        start = end;
    }
    Ok(Evaluation {
        stats,
        steps,
        seconds: t0.elapsed().as_secs_f64(),
    })
}

/// `gprl eval`.
pub(super) fn run(a: EvalArgs) -> Result<ExitCode> {
    // A run directory stands for its policy, as with `show` and `export`.
    let path = if a.policy.is_dir() {
        a.policy.join("policy.json")
    } else {
        a.policy.clone()
    };
    let a = EvalArgs { policy: path, ..a };
    let (policy, bytes) = verified_policy(&a.policy)?;
    let program = Program::decode(&bytes, &Limits::default())
        .with_context(|| format!("{}: invalid bytecode", a.policy.display()))?;
    gprl_core::episode::check_fits(&program, &policy.env).with_context(|| format!("{}", a.policy.display()))?;
    if a.episodes == 0 {
        bail!("--episodes must be at least 1");
    }
    env_impl_flag(&a.evaluator)?;
    let opts = evaluator_options(&a.evaluator, None)?;
    // Distributed: the cluster is told the exact spec, so only workers registering the policy's environment
    // (id, implementation, version and spaces) get its episodes. Embedded: gprl's native copy must be it.
    let hint = || {
        format!(
            "evaluate it on workers that register it: gprl eval {} --listen HOST:PORT --local-workers 0, and start \
             `{} --coordinator http://HOST:PORT`",
            a.policy.display(),
            worker_command(&policy.env.implementation)
        )
    };
    let (env, evaluator) = match evaluator_for(&opts, EnvRequest::Known(&policy.env), &StopFlag::new()) {
        Ok(placed) => placed,
        Err(PlacementError::NativeDiffers { wanted, native }) => bail!(
            "{}: the policy was trained on {wanted} but this gprl's native {} differs in {}; {}",
            a.policy.display(),
            native.id,
            spec_differences(&wanted, &native),
            hint()
        ),
        Err(PlacementError::NotNative { .. }) => bail!(
            "{}: the policy was trained on {}, which gprl has no native copy of; {}",
            a.policy.display(),
            policy.env,
            hint()
        ),
        Err(e) => return Err(e.into()),
    };
    let seed = a.seed.unwrap_or(policy.test_seed);
    let e = evaluate(policy.id, bytes, &env, evaluator.as_ref(), a.episodes, seed)?;
    let (stats, steps) = (e.stats, e.steps);
    // Verified above: this is the formula of the bytecode that ran.
    outln!("{}", policy.formula);
    outln!(
        "{}: {:.2} ± {:.2} over {} episodes{} (seed {seed}; {steps} steps in {:.2} s)",
        env.id,
        stats.mean,
        stats.std(),
        stats.episodes(),
        invalid_note(stats.rejected),
        e.seconds
    );
    if a.seed.is_none_or(|s| s == policy.test_seed) && a.episodes == policy.test_episodes {
        let same = stats.mean == policy.test_mean && stats.rejected == policy.test_invalid_episodes;
        outln!(
            "recorded test mean {:.2}: {}",
            policy.test_mean,
            if same { "reproduced exactly" } else { "DIFFERENT" }
        );
    }
    Ok(ExitCode::SUCCESS)
}
