//! The interface between evolution and simulation: a batch of episode jobs in, their results out, in job
//! order. The embedded evaluator (threads in this process) and the distributed one (remote workers over
//! gRPC) both implement it, so the evolution code never knows which one runs its episodes.

use std::sync::Arc;

use gprl_core::envs::EnvSpec;

pub use gprl_core::PolicyCode;
pub use gprl_core::episode::EpisodeResult;

/// One episode to simulate.
#[derive(Clone, Debug, PartialEq)]
pub struct EpisodeJob {
    /// The policy, shared by all its jobs.
    pub policy: Arc<PolicyCode>,
    /// The episode seed, assigned by the coordinator.
    pub seed: u64,
    /// Observation indices whose mean absolute value is returned as the behaviour descriptor.
    pub descriptor_indices: Vec<u32>,
}

/// Why a batch could not be evaluated. The run stops with this message; it never hangs.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum EvalError {
    /// A job failed on every attempt (bad bytecode, an environment error).
    #[error("policy {policy_hash} failed on seed {seed} after {attempts} attempt(s): {message}")]
    JobFailed {
        policy_hash: String,
        seed: u64,
        attempts: u32,
        message: String,
    },
    /// The environment cannot be run by this evaluator.
    #[error("environment {env}: {message}")]
    Environment { env: String, message: String },
    /// The evaluator was shut down (e.g. SIGINT) before the batch finished.
    #[error("evaluation interrupted: {0}")]
    Interrupted(String),
}

/// Runs batches of episodes. Implementations must return exactly one result per job, in job order, and
/// the result of a job must depend only on (bytecode, environment, seed).
pub trait Evaluator: Send + Sync {
    /// Simulates every job of the batch in `env` and returns their results in job order. Blocks until done.
    fn evaluate(&self, env: &EnvSpec, jobs: &[EpisodeJob]) -> Result<Vec<EpisodeResult>, EvalError>;

    /// A short description for progress lines, e.g. `2 threads` or `3 workers, 24 slots`.
    fn describe(&self) -> String;

    /// Live figures worth repeating on every generation's progress line, e.g. `3 workers (2 remote), 24
    /// slots` for remote workers that come and go; `None` (the default) when nothing changes during a run.
    fn live_status(&self) -> Option<String> {
        None
    }
}
