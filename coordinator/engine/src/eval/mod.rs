//! The interface between evolution and simulation: a batch of episode jobs in, their results out, in job
//! order. The embedded evaluator (threads in this process) and the distributed one (remote workers over
//! gRPC) both implement it, so the evolution code never knows which one runs its episodes.
//!
//! Beside the contract: the bandit ([`ucb`]), the budget schedule ([`schedule`]), what a generation spends
//! ([`Spend`]) and the workers' gauges as plain data ([`WorkerGauges`]), which an evaluator with a scheduler
//! reports for the live page and the metrics endpoint.

pub mod schedule;
pub mod ucb;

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

/// A submitted batch whose results are still to be collected with [`Evaluator::wait`].
#[derive(Debug)]
#[must_use = "a submitted batch's results must be waited for"]
pub struct Ticket(TicketState);

/// What a [`Ticket`] stands for.
#[derive(Debug)]
enum TicketState {
    /// The batch already ran (evaluators that do not pipeline): its outcome.
    Ready(Result<Vec<EpisodeResult>, EvalError>),
    /// A batch an evaluator is running, by its own id.
    Running(u64),
}

impl Ticket {
    /// A ticket for a batch that already ran.
    pub fn ready(outcome: Result<Vec<EpisodeResult>, EvalError>) -> Ticket {
        Ticket(TicketState::Ready(outcome))
    }

    /// A ticket for batch `id` of the evaluator that issues it.
    pub fn running(id: u64) -> Ticket {
        Ticket(TicketState::Running(id))
    }

    /// The outcome of a batch that already ran, or the id of a running one.
    pub fn into_state(self) -> Result<Result<Vec<EpisodeResult>, EvalError>, u64> {
        match self.0 {
            TicketState::Ready(outcome) => Ok(outcome),
            TicketState::Running(id) => Err(id),
        }
    }
}

/// Runs batches of episodes. Implementations must return exactly one result per job, in job order, and
/// the result of a job must depend only on (bytecode, environment, seed).
///
/// A batch is either evaluated at once ([`Evaluator::evaluate`]) or submitted ([`Evaluator::submit`]) and
/// collected later ([`Evaluator::wait`]), so that several batches can be in flight: `evaluate` is `wait` after
/// `submit`. Each ticket is waited for exactly once; the pipelined bandit waits for them in submission order.
/// An evaluator that does not pipeline keeps the defaults, which run the batch inside `submit`.
pub trait Evaluator: Send + Sync {
    /// Simulates every job of the batch in `env` and returns their results in job order. Blocks until done.
    fn evaluate(&self, env: &EnvSpec, jobs: &[EpisodeJob]) -> Result<Vec<EpisodeResult>, EvalError>;

    /// Starts simulating the batch and returns its ticket, without waiting for the results.
    fn submit(&self, env: &EnvSpec, jobs: Vec<EpisodeJob>) -> Result<Ticket, EvalError> {
        Ok(Ticket::ready(self.evaluate(env, &jobs)))
    }

    /// The results of a submitted batch, in job order. Blocks until done.
    fn wait(&self, ticket: Ticket) -> Result<Vec<EpisodeResult>, EvalError> {
        match ticket.into_state() {
            Ok(outcome) => outcome,
            Err(id) => Err(EvalError::Interrupted(format!(
                "ticket {id} was issued by another evaluator"
            ))),
        }
    }

    /// Slots that can simulate at once right now, when the evaluator knows (remote workers come and go).
    fn slots(&self) -> Option<usize> {
        None
    }

    /// A short description for progress lines, e.g. `2 threads` or `3 workers, 24 slots`.
    fn describe(&self) -> String;

    /// Live figures worth repeating on every generation's progress line, e.g. `3 workers (2 remote), 24
    /// slots` for remote workers that come and go; `None` (the default) when nothing changes during a run.
    fn live_status(&self) -> Option<String> {
        None
    }

    /// How busy the slots have been since the evaluator started, when it knows (`None`, the default, when it
    /// does not). Only ever read for reports; it never influences a result.
    fn occupancy(&self) -> Option<Occupancy> {
        None
    }

    /// The workers' gauges and counters (connected, slots, leases, losses), for the live page; `None` (the
    /// default) for an evaluator without a scheduler.
    fn workers(&self) -> Option<WorkerGauges> {
        None
    }

    /// When the evaluator first had a slot to run episodes on, if it has had one (remote workers only: when the
    /// first registered); `None` (the default) for one that always has. The session's rates count from it, so
    /// a wait for the first worker does not read as slowness. Only ever read for reports.
    fn ready_since(&self) -> Option<std::time::Instant> {
        None
    }
}

/// Slot-seconds an evaluator offered and spent simulating, each summed since it started: the busy share of an
/// interval is the ratio of the two counts' growth over it ([`Occupancy::busy_share_since`]).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Occupancy {
    /// Seconds × slots spent running episodes.
    pub busy_slot_seconds: f64,
    /// Seconds × slots there were.
    pub slot_seconds: f64,
}

impl Occupancy {
    /// The busy share of the slots between `earlier` and `self`, in [0, 1]; `None` when no slot-time passed.
    pub fn busy_share_since(&self, earlier: &Occupancy) -> Option<f64> {
        let offered = self.slot_seconds - earlier.slot_seconds;
        let busy = self.busy_slot_seconds - earlier.busy_slot_seconds;
        (offered > 0.0 && busy.is_finite()).then(|| (busy / offered).clamp(0.0, 1.0))
    }
}

/// The `[evaluation]` section: how a generation's episodes are spent beyond the bandit's own settings (`[ucb]`).
/// Every option is off by default, and a run with all of them off is the run it always was.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EvaluationConfig {
    /// Offspring whose bytecode equals a policy the search holds, or an earlier offspring of the same
    /// generation, are culled before they are evaluated: an episode is a pure function of (bytecode,
    /// environment, seed), so such an offspring is a policy already there, and its first episodes would be
    /// spent on a copy.
    pub cull_duplicates: bool,
    /// Common random numbers in training: the j-th episode a policy plays in generation g has the seed
    /// [`crate::seeds::common_train_seed`]`(run seed, g, j)` whatever the policy, so the policies of one
    /// generation are compared on the same initial states (paired), and the states rotate with the
    /// generation, so the population never adapts to one fixed set of them. Off: each policy draws its own
    /// ([`crate::seeds::train_seed`]).
    pub common_seeds: bool,
}

impl EvaluationConfig {
    /// Whether every option is off (then the configuration file leaves the section out).
    pub fn is_off(&self) -> bool {
        *self == EvaluationConfig::default()
    }
}

/// The workers' gauges and counters as an evaluator with a scheduler reports them (the coordinator's service
/// fills them; the live page and the metrics endpoint read them). Plain data: reading them never steers a run.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct WorkerGauges {
    /// Remote workers connected.
    pub remote_workers: usize,
    /// Local worker threads.
    pub local_workers: usize,
    /// Slots of all workers.
    pub slots: u64,
    /// Leases outstanding.
    pub leases_outstanding: usize,
    /// Jobs waiting for a worker.
    pub jobs_queued: usize,
    /// Episodes per second over the last few seconds.
    pub episodes_per_second: f64,
    /// The lease table's history counters.
    pub book: LeaseCounts,
    /// Remote workers lost (heartbeat missed or replaced).
    pub workers_lost: u64,
    /// Registrations refused.
    pub registrations_refused: u64,
    /// Sessions quarantined for failing jobs in a row.
    pub workers_quarantined: u64,
    /// Times a session's leases were re-queued because it made no progress.
    pub workers_stalled: u64,
}

/// The lease table's history counters, since the evaluator started.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct LeaseCounts {
    /// Results accepted (each episode counted once).
    pub accepted: u64,
    /// Leases put back in the queue (worker lost, lease expired, retryable failure).
    pub requeued: u64,
    /// Results ignored because their lease was no longer live.
    pub dropped: u64,
    /// Job attempts that failed.
    pub failed_jobs: u64,
    /// Failed job attempts put back in the queue to be run again (retryable failures).
    pub retried: u64,
    /// Batches submitted.
    pub batches: u64,
    /// Results held for verification (another party's run of the same episode was asked for).
    pub verifications: u64,
    /// Replicated episodes on which two workers disagreed.
    pub mismatches: u64,
}

/// What a phase of a run spent through the evaluator: the one shape of an episodes/steps/batches count (a
/// generation's bandit, offspring tuning, validation, final tuning, a run's totals).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct Spend {
    /// Episodes simulated.
    pub episodes: u64,
    /// Environment steps they took.
    pub steps: u64,
    /// Evaluator batches they were sent in.
    pub batches: u64,
}

impl Spend {
    /// Adds `other` (saturating: the counts are sums of workers' numbers and must never wrap).
    pub(crate) fn add(&mut self, other: Spend) {
        self.episodes = self.episodes.saturating_add(other.episodes);
        self.steps = self.steps.saturating_add(other.steps);
        self.batches = self.batches.saturating_add(other.batches);
    }

    /// The returns of `results` (one candidate's episodes), counting their episodes and steps as spent.
    pub(crate) fn played(&mut self, results: &[EpisodeResult]) -> ucb::ReturnStats {
        let mut st = ucb::ReturnStats::default();
        for r in results {
            st.push(r.episode_return);
            self.episodes += 1;
            self.steps = self.steps.saturating_add(r.steps);
        }
        st
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn at(busy: f64, offered: f64) -> Occupancy {
        Occupancy {
            busy_slot_seconds: busy,
            slot_seconds: offered,
        }
    }

    #[test]
    fn the_busy_share_is_the_growth_of_busy_time_over_the_growth_of_slot_time() {
        // 3 of the 4 slot-seconds that passed were busy.
        assert_eq!(at(5.0, 10.0).busy_share_since(&at(2.0, 6.0)), Some(0.75));
        // No slot-time passed: no share (not 0, not NaN).
        assert_eq!(at(5.0, 10.0).busy_share_since(&at(5.0, 10.0)), None);
        // Rounding of the two sums never leaves [0, 1].
        assert_eq!(at(5.0 + 1e-9, 6.0).busy_share_since(&at(0.0, 1.0)), Some(1.0));
        assert_eq!(at(1.0 - 1e-9, 2.0).busy_share_since(&at(1.0, 1.0)), Some(0.0));
    }
}
