//! The scheduler: the lease table, the worker sessions and the environment registry behind one mutex, with
//! the wake-ups that connect them: the evaluator waits for its batch, local worker threads wait for jobs,
//! long-polling remote workers wait for jobs, and `gprl train` may wait for an environment spec.
//!
//! Remote and local workers take jobs through the same table, so leases, retries and exactly-once accounting
//! are one piece of code whoever runs the episodes.

use std::collections::{HashMap, HashSet, VecDeque};
use std::sync::{Arc, Condvar, Mutex, MutexGuard};
use std::time::{Duration, Instant};

use gprl_core::JobFailure;
use gprl_core::envs::EnvSpec;
use tokio::sync::Notify;

use super::envs::{EnvKey, EnvQuery, EnvRegistry};
use super::identity::{self, CredentialKey};
use super::leases::{BatchId, Completion, LeaseBook, WorkerNo};
use super::quorum::Party;
use super::status::ServiceError;
use gprl_engine::eval::{EpisodeJob, EpisodeResult, EvalError, Occupancy, PolicyCode};

/// Timing and size settings of the scheduler.
#[derive(Clone, Debug)]
pub struct SchedulerConfig {
    /// How often workers must poll (they poll at least twice per period).
    pub heartbeat: Duration,
    /// A remote worker not heard from for this long is dropped and its leases re-queued.
    pub heartbeat_timeout: Duration,
    /// A lease not returned within this time is re-queued even if its worker still polls.
    pub lease_timeout: Duration,
    /// Attempts per job before its batch fails (retryable failures only; others fail at once).
    pub max_attempts: u32,
    /// Most jobs handed out per poll.
    pub max_batch: usize,
    /// Longest a poll is held open waiting for jobs.
    pub max_wait: Duration,
    /// Fraction of episodes replicated before their result counts (`--verify-fraction`; 0: none). A result
    /// counts once a referee (a local slot, a trusted credential) returned it or two distinct credentials agree
    /// on it; a session it contradicts is quarantined.
    pub verify_fraction: f64,
    /// The key worker credentials are checked with (`--credential-key`); without one every remote session is
    /// [`Party::Anonymous`] and a registration presenting a credential is refused.
    pub credential_key: Option<CredentialKey>,
}

impl Default for SchedulerConfig {
    fn default() -> SchedulerConfig {
        SchedulerConfig::with_heartbeat(Duration::from_millis(1000))
    }
}

impl SchedulerConfig {
    /// Defaults around a heartbeat period: a worker is lost after three missed periods.
    pub fn with_heartbeat(heartbeat: Duration) -> SchedulerConfig {
        SchedulerConfig {
            heartbeat,
            heartbeat_timeout: heartbeat * 3,
            lease_timeout: Duration::from_secs(600),
            max_attempts: 3,
            max_batch: 8192,
            max_wait: Duration::from_millis(100),
            verify_fraction: 0.0,
            credential_key: None,
        }
    }
}

/// Who a worker session is.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum WorkerKind {
    /// A thread of this process.
    Local,
    /// A remote `gprl-worker`.
    Rust,
    /// A remote Python worker.
    Python,
}

/// A registration, decoded and checked for well-formedness.
#[derive(Clone, Debug)]
pub(crate) struct Registration {
    /// The worker's kind.
    pub kind: WorkerKind,
    /// Its name for logs.
    pub name: String,
    /// Its slot count (≥ 1).
    pub slots: u32,
    /// The environments it can run.
    pub envs: Vec<EnvSpec>,
    /// Its previous session's id, if it registers again.
    pub previous_id: Option<String>,
    /// Environments it was asked for but cannot make: (id, error), escaped and cut.
    pub unavailable: Vec<(String, String)>,
    /// The credential it presented (empty: none), checked by [`Scheduler::register`] against
    /// [`SchedulerConfig::credential_key`].
    pub credential: String,
}

/// The answer to a registration.
#[derive(Clone, Debug, PartialEq, Eq)]
pub(crate) struct Registered {
    /// The session id to quote in polls.
    pub worker_id: String,
    /// The heartbeat period in ms.
    pub heartbeat_ms: u32,
    /// Most jobs per poll.
    pub max_batch: u32,
}

/// One job handed to a worker.
#[derive(Clone, Debug)]
pub(crate) struct LeasedJob {
    /// The lease id.
    pub lease_id: u64,
    /// The policy.
    pub policy: Arc<PolicyCode>,
    /// Index into [`PollAnswer::envs`].
    pub env_index: u32,
    /// The episode seed.
    pub seed: u64,
    /// Descriptor indices.
    pub descriptor_indices: Vec<u32>,
}

/// What one poll round hands out.
#[derive(Clone, Debug, Default)]
pub(crate) struct PollAnswer {
    /// Jobs leased to the worker.
    pub jobs: Vec<LeasedJob>,
    /// Programs the worker has not been sent yet.
    pub programs: Vec<Arc<PolicyCode>>,
    /// The environments the jobs refer to.
    pub envs: Vec<EnvKey>,
    /// The run is over.
    pub shutdown: bool,
}

/// A snapshot for metrics and progress lines: the engine's plain gauges, filled by [`Scheduler::snapshot`].
pub use gprl_engine::eval::WorkerGauges as Snapshot;

/// Where the run stands; it starts `Running` and never returns to it.
#[derive(Clone, Debug, PartialEq)]
enum Phase {
    /// Batches are accepted and jobs handed out.
    Running,
    /// Set by [`Scheduler::interrupt`] (only from `Running`) with its reason: [`Scheduler::submit`],
    /// [`Scheduler::wait_batch`] and [`Scheduler::wait_for_env`] fail with it, while polls still lease queued jobs.
    Interrupted(String),
    /// Set by [`Scheduler::finish`] from any phase: every later poll answers `shutdown`, local workers exit and
    /// [`Scheduler::submit`] fails.
    Finished,
}

/// One registered worker session, local or remote, kept in [`Inner::workers`] under its session id. A remote
/// session is removed by [`Scheduler::reap`] when it misses its heartbeats, and any session is removed when a
/// new registration quotes its id; [`Inner::remove_worker`] then revokes its leases. Local sessions are
/// otherwise never removed.
struct Session {
    /// The session's number, which tags its leases in the [`LeaseBook`]; taken from [`Inner::next_worker`] and
    /// never reused.
    no: WorkerNo,
    /// The name the worker registered with, for logs.
    name: String,
    /// Whether it is a local thread, a remote Rust worker or a remote Python worker.
    kind: WorkerKind,
    /// The slot count it declared, added to [`Inner::slots_by_env`] for each of its environments while the
    /// session exists.
    slots: u32,
    /// The keys of the environments it registered, in registration order; [`Scheduler::poll_once`] leases jobs
    /// of these environments in this order.
    envs: Vec<EnvKey>,
    /// Hashes of the programs the worker is taken to hold: added when a poll sends a program or the worker
    /// lists as cached one the coordinator has, removed when it reports one missing, so the next lease of that
    /// program sends it again; at most [`MAX_SENT_PROGRAMS`].
    sent: HashSet<String>,
    /// When the session registered or last polled; [`Scheduler::reap`] drops a remote session silent for longer
    /// than [`SchedulerConfig::heartbeat_timeout`].
    last_seen: Instant,
    /// Set once a poll answered `shutdown`; [`Scheduler::wait_workers_told`] waits for it on every remote session.
    told_shutdown: bool,
    /// Failed attempts of this session that were retried (only the first is logged as a warning).
    retried: u64,
    /// Rare outcomes of this session held until another session confirms them (only the first is logged as a
    /// warning).
    confirming: u64,
    /// Whether its last poll or stream grant asked for jobs (`want` or credit above 0). Only sessions that ask
    /// count in the fair share of the others, so slots that never ask for work do not slow those that do.
    asking: bool,
    /// Jobs it failed in a row (any failure: retryable, missing program, an impossible result, or a rare outcome
    /// held for confirmation); a success resets it. At [`QUARANTINE_AFTER`] the session is quarantined.
    failures_in_a_row: u32,
    /// Set once it failed [`QUARANTINE_AFTER`] jobs in a row: it is given no more jobs and its slots no longer
    /// count (its leases were re-queued); it stays registered, so it cannot come back by polling on.
    quarantined: bool,
    /// Whether a message that came later than the heartbeat period was logged already (once per session).
    slow_told: bool,
    /// The ages of its last [`SESSION_ANSWER_TIMES`] leases answered with a result: a worker slower than the rest
    /// (or holding more ahead) is timed by its own answers too, so its honest slowness stalls nobody, and it
    /// raises the limit for itself only.
    answer_times: VecDeque<Duration>,
    /// Who stands behind it for verification: [`Party::Referee`] for a local slot or a trusted credential, the
    /// credential's name, or [`Party::Anonymous`] without one.
    party: Party,
}

impl Session {
    /// On a message of this session (`heard`: it is its heartbeat) or a grant on the coordinator's initiative:
    /// the heartbeat, and once a warning that it came late.
    fn hear(&mut self, worker_id: &str, now: Instant, heard: bool, config: &SchedulerConfig) {
        let gap = now.saturating_duration_since(self.last_seen);
        if heard && gap > config.heartbeat && self.kind != WorkerKind::Local && !self.slow_told {
            self.slow_told = true;
            tracing::warn!(
                "worker {} (session {worker_id}): {:.1} s between two of its messages, more than the heartbeat period ({:.1} \
                 s); after {:.1} s of silence a session loses its leases (raise --heartbeat-ms for slow links)",
                self.name,
                gap.as_secs_f64(),
                config.heartbeat.as_secs_f64(),
                config.heartbeat_timeout.as_secs_f64()
            );
        }
        if heard {
            self.last_seen = now;
        }
    }
}

/// Takes a session's worker, whose programs are `sent` ([`Session::sent`]), to hold the program `hash`. At
/// [`MAX_SENT_PROGRAMS`] the set starts again empty: a program believed sent that the worker lacks is reported
/// missing and sent again, so forgetting is safe, and what a session makes the coordinator hold stays bounded.
fn note_sent(sent: &mut HashSet<String>, hash: &str) {
    if sent.len() >= MAX_SENT_PROGRAMS {
        sent.clear();
    }
    sent.insert(hash.to_string());
}

/// The 90th percentile of `times` (zero when empty).
fn p90(times: &VecDeque<Duration>) -> Duration {
    let mut sorted: Vec<Duration> = times.iter().copied().collect();
    sorted.sort_unstable();
    sorted.get(sorted.len() * 9 / 10).copied().unwrap_or_default()
}

/// Adds `age` to the window `times` of at most `cap` ages, dropping the oldest.
fn push_age(times: &mut VecDeque<Duration>, age: Duration, cap: usize) {
    if times.len() == cap {
        times.pop_front();
    }
    times.push_back(age);
}

/// What became of the results of one message, as [`Inner::record_results`] counts them.
#[derive(Default)]
struct Tally {
    /// Some batch finished or failed: the evaluator's wait must look.
    batch_done: bool,
    /// Some job went back to the queue: waiting workers must look.
    requeued: bool,
    /// Programs the worker reported missing, to be sent again.
    missing: Vec<String>,
    /// Retried attempts (attempts so far, message), for the log.
    retried: Vec<(u32, String)>,
    /// Rare outcomes held until another session confirms them, for the log.
    confirming: Vec<String>,
    /// Failed attempts (retried, missing program, failing their batch) and rare outcomes held for confirmation.
    failed: u32,
    /// Some result was accepted or held for verification.
    succeeded: bool,
    /// Workers a settled dispute proved wrong, with the evidence.
    proven: Vec<(WorkerNo, String)>,
    /// The ages of the leases answered with a result, for the session's own [`Session::answer_times`].
    answer_ages: Vec<Duration>,
}

impl Tally {
    /// Counts one completion.
    fn add(&mut self, completion: Completion) {
        match completion {
            Completion::Accepted { batch_done } => {
                self.batch_done |= batch_done;
                self.succeeded = true;
            }
            Completion::BatchFailed => {
                self.batch_done = true;
                self.failed += 1;
            }
            Completion::Retried { attempts, message } => {
                self.retried.push((attempts, message));
                self.requeued = true;
                self.failed += 1;
            }
            Completion::MissingProgram { hash } => {
                self.missing.push(hash);
                self.requeued = true;
                self.failed += 1;
            }
            Completion::Confirming { message } => {
                self.confirming.push(message);
                self.requeued = true;
                self.failed += 1;
            }
            Completion::Verifying | Completion::Disputed => {
                self.requeued = true;
                self.succeeded = true;
            }
            Completion::Faulty { proven, batch_done } => {
                self.batch_done |= batch_done;
                self.succeeded = true;
                self.requeued = true;
                self.proven.extend(proven);
            }
            Completion::Dropped => {}
        }
    }
}

/// The scheduler's state, all behind the one [`Scheduler::inner`] mutex so that the lease table, the sessions
/// and their slot counts change together in each call.
struct Inner {
    /// The lease table: every batch not yet taken or abandoned by its evaluator, its queued jobs, live leases
    /// and results.
    book: LeaseBook,
    /// The live worker sessions by session id (`w<no>-<hex>`); added by [`Scheduler::register`], removed only
    /// through [`Inner::remove_worker`].
    workers: HashMap<String, Session>,
    /// For each environment key, the slots of the live, unquarantined sessions that registered it and ask for
    /// work: the fair-share denominator, kept by [`Inner::set_asking`], [`Inner::quarantine`] and
    /// [`Inner::remove_worker`].
    asking_by_env: HashMap<EnvKey, u64>,
    /// For each environment key, the total slots of the live sessions that registered it (entries stay, at 0,
    /// when those sessions go); used for each worker's fair share of a poll and to tell whether any connected
    /// worker can run a batch.
    slots_by_env: HashMap<EnvKey, u64>,
    /// For each environment key, the slots among [`Inner::slots_by_env`] of referee sessions (local slots and
    /// trusted credentials): whether a dispute waits for a referee. Kept with it by [`Inner::add_slots`].
    referee_slots_by_env: HashMap<EnvKey, u64>,
    /// Every environment spec known: the native ones, those added by registrations (each checked first against
    /// the spec already known for its key) and by [`Scheduler::know`]; it never shrinks.
    registry: EnvRegistry,
    /// What the run asks for, set by [`Scheduler::set_run_envs`] and reported in `RunInfo` until exact keys are
    /// known.
    run_envs: Vec<EnvQuery>,
    /// The exact environments the run evaluates, without duplicates, added by [`Scheduler::set_run_key`].
    run_keys: Vec<EnvKey>,
    /// Where the run stands; changed only by [`Scheduler::interrupt`] and [`Scheduler::finish`].
    phase: Phase,
    /// The number the next registration gets; starts at 1 and only grows.
    next_worker: WorkerNo,
    /// When the first session with slots registered (the local slots', or the first remote worker's).
    first_slot: Option<Instant>,
    /// Sessions dropped for missed heartbeats or replaced by a new registration quoting their id (for metrics).
    workers_lost: u64,
    /// Registrations refused: spec conflicts found here plus those counted by [`Scheduler::count_refused`]
    /// (bad token, protocol version or registration).
    refused: u64,
    /// Samples (time, results accepted so far) taken by each [`Scheduler::reap`], trimmed to the last 5 s but
    /// never below two; [`Scheduler::snapshot`] computes the episode rate from its first and last.
    rate: VecDeque<(Instant, u64)>,
    /// The ages of the last [`EPISODE_TIMES`] leases answered with a result (not a failure) when it came: how long
    /// an episode takes here, a worker's queue included; [`Inner::stall_timeout`] derives from a high percentile.
    episode_times: VecDeque<Duration>,
    /// The environment keys that must never leave the registry: the native specs, those added by
    /// [`Scheduler::know`] and the run's keys. Other keys are forgotten once no session registers them.
    pinned: HashSet<EnvKey>,
    /// Sessions quarantined so far (for metrics).
    quarantined: u64,
    /// Sessions whose leases were re-queued because they made no progress (for metrics).
    stalled: u64,
    /// The latest reports of environments a worker could not make: (worker name, env id, error), at most
    /// [`MAX_ENV_REPORTS`], oldest dropped first; named in [`Scheduler::wait_for_env`]'s timeout message.
    env_reports: VecDeque<(String, String, String)>,
    /// Slot-seconds offered and leased since the first [`Scheduler::reap`], integrated by each reap and each
    /// [`Scheduler::occupancy`], and the last sample: when it was taken, the busy slots and the slots it saw.
    occupancy: (Occupancy, Option<(Instant, u64, u64)>),
}

/// Reports of unavailable environments kept for the wait messages.
const MAX_ENV_REPORTS: usize = 16;

impl Inner {
    /// Adds the time since the last sample at the occupancy that sample saw, and takes a new one: every session's
    /// slots as offered, as many of them as it holds leases (at most all) as busy.
    fn sample_occupancy(&mut self, now: Instant) {
        let (mut busy, mut slots) = (0u64, 0u64);
        for s in self.workers.values() {
            slots += u64::from(s.slots);
            busy += (self.book.held_by(s.no) as u64).min(u64::from(s.slots));
        }
        let (total, last) = &mut self.occupancy;
        if let Some((at, busy_then, slots_then)) = *last {
            let dt = now.saturating_duration_since(at).as_secs_f64();
            total.busy_slot_seconds += dt * busy_then as f64;
            total.slot_seconds += dt * slots_then as f64;
        }
        *last = Some((now, busy, slots));
    }

    /// Adds (`sign` 1) or removes (-1) a session's `slots` for each of `envs`, among the referees' too when it
    /// is one (`referee`).
    fn add_slots(&mut self, envs: &[EnvKey], slots: u32, sign: i64, referee: bool) {
        for k in envs {
            let e = self.slots_by_env.entry(k.clone()).or_default();
            *e = (*e as i64 + sign * i64::from(slots)).max(0) as u64;
            if referee {
                let r = self.referee_slots_by_env.entry(k.clone()).or_default();
                *r = (*r as i64 + sign * i64::from(slots)).max(0) as u64;
            }
        }
    }

    /// The queued jobs of `env` under verification that no connected party can help decide, and those parties
    /// (the live, unquarantined sessions that registered `env`, each party once).
    fn unverifiable(&self, env: &EnvKey) -> (usize, Vec<Party>) {
        let mut parties: Vec<Party> = Vec::new();
        for s in self.workers.values() {
            if !s.quarantined && s.envs.contains(env) && !parties.contains(&s.party) {
                parties.push(s.party.clone());
            }
        }
        (self.book.unverifiable(env, &parties, self.referee_for(env)), parties)
    }

    /// Whether a live, unquarantined referee session can run `env`.
    fn referee_for(&self, env: &EnvKey) -> bool {
        self.referee_slots_by_env.get(env).is_some_and(|&n| n > 0)
    }

    fn remove_worker(&mut self, id: &str) -> usize {
        let Some(s) = self.workers.remove(id) else { return 0 };
        if !s.quarantined {
            self.add_slots(&s.envs, s.slots, -1, s.party == Party::Referee);
            if s.asking {
                self.add_asking(&s.envs, -i64::from(s.slots));
            }
        }
        self.forget_unused(&s.envs);
        self.book.revoke(s.no)
    }

    /// Drops from the registry and the slot table the keys among `envs` that no live session registers and
    /// that are not pinned, so a stream of registrations with made-up specs leaves nothing behind.
    fn forget_unused(&mut self, envs: &[EnvKey]) {
        for key in envs {
            if self.pinned.contains(key) || self.workers.values().any(|w| w.envs.contains(key)) {
                continue;
            }
            self.registry.remove(key);
            self.slots_by_env.remove(key);
            self.referee_slots_by_env.remove(key);
            self.asking_by_env.remove(key);
        }
    }

    /// How old a lease may get before its session counts as stalled: ten times the 90th percentile of
    /// [`Inner::episode_times`], at least [`STALL_FLOOR`], at most the configured lease timeout (`ceiling`). A
    /// percentile of successes, so neither failures nor a few slow answers raise it for everyone.
    fn stall_timeout(&self, ceiling: Duration) -> Duration {
        (p90(&self.episode_times) * 10).clamp(STALL_FLOOR.min(ceiling), ceiling)
    }

    /// Sets whether session `worker_id` asks for work, keeping [`Inner::asking_by_env`] in step (a lookup per
    /// message: the table is not rebuilt from every session on every result).
    fn set_asking(&mut self, worker_id: &str, asking: bool) {
        let Some(s) = self.workers.get_mut(worker_id) else {
            return;
        };
        if s.asking == asking {
            return;
        }
        s.asking = asking;
        if s.quarantined {
            return;
        }
        let (envs, slots) = (s.envs.clone(), i64::from(s.slots));
        self.add_asking(&envs, if asking { slots } else { -slots });
    }

    fn add_asking(&mut self, envs: &[EnvKey], delta: i64) {
        for k in envs {
            let e = self.asking_by_env.entry(k.clone()).or_default();
            *e = (*e as i64 + delta).max(0) as u64;
        }
    }

    /// The live session `worker_id`.
    fn session_mut(&mut self, worker_id: &str) -> Result<&mut Session, ServiceError> {
        self.workers
            .get_mut(worker_id)
            .ok_or_else(|| ServiceError::UnknownWorker(worker_id.to_string()))
    }

    /// Records the results of the session numbered `no` in the lease table, each checked against its job first,
    /// and tallies what became of them.
    fn record_results(
        &mut self,
        no: WorkerNo,
        results: Vec<(u64, Result<EpisodeResult, JobFailure>)>,
        now: Instant,
    ) -> Tally {
        let mut tally = Tally::default();
        for (lease_id, mut outcome) in results {
            let granted = self.book.leased_job(no, lease_id).map(|(_, _, granted)| granted);
            // An impossible result is this worker's error (retried elsewhere), so it never reaches the statistics.
            if let Ok(result) = &outcome
                && let Some((env, job, _)) = self.book.leased_job(no, lease_id)
            {
                let max_steps = self.registry.get(env).map_or(u32::MAX, |s| s.max_episode_steps);
                if let Some(why) = impossible(result, max_steps, job.descriptor_indices.len()) {
                    outcome = Err(JobFailure {
                        kind: gprl_core::FailureKind::Malformed,
                        message: why,
                        retryable: true,
                    });
                }
            }
            let answered = outcome.is_ok();
            let completion = self.book.complete(no, lease_id, outcome);
            let success = matches!(
                completion,
                Completion::Accepted { .. } | Completion::Verifying | Completion::Disputed | Completion::Faulty { .. }
            );
            if let Some(granted) = granted
                && answered
                && success
            {
                let age = now.saturating_duration_since(granted);
                push_age(&mut self.episode_times, age, EPISODE_TIMES);
                tally.answer_ages.push(age);
            }
            tally.add(completion);
        }
        tally
    }

    /// Leases up to `want` queued jobs of its environments to session `worker_id`, within its fair share of each,
    /// with the programs it has not been sent; `shutdown` instead once the run is over.
    fn lease(
        &mut self,
        worker_id: &str,
        want: usize,
        now: Instant,
        config: &SchedulerConfig,
    ) -> Result<PollAnswer, ServiceError> {
        let Inner {
            book,
            workers,
            slots_by_env,
            referee_slots_by_env,
            asking_by_env,
            phase,
            ..
        } = self;
        let session = workers
            .get_mut(worker_id)
            .ok_or_else(|| ServiceError::UnknownWorker(worker_id.to_string()))?;
        let mut answer = PollAnswer::default();
        if *phase == Phase::Finished {
            session.told_shutdown = true;
            answer.shutdown = true;
            return Ok(answer);
        }
        if want == 0 || session.quarantined {
            return Ok(answer);
        }
        let want = want.min(config.max_batch);
        let deadline = now + config.lease_timeout;
        let (no, slots) = (session.no, u64::from(session.slots));
        for env in &session.envs {
            let got = answer.jobs.len();
            if got >= want {
                break;
            }
            if book.queued(env) == 0 {
                continue;
            }
            let total = slots_by_env.get(env).copied().unwrap_or(slots).max(slots);
            // A fair share of the open jobs by slot count among the sessions asking for work, so one fast poller
            // does not take a whole small batch while other workers sit idle, and slots that never ask do not hold
            // back those that do.
            // The denominator: the slots of the sessions that registered `env`, ask for work and are not
            // quarantined, this session's counted at least once.
            let asking = asking_by_env.get(env).copied().unwrap_or(0).max(slots);
            let open = book.open_jobs(env) as u64;
            let share = (open * slots).div_ceil(asking).max(1) as usize;
            // The share bounds what the session holds, not what one grant adds: a worker that asks again after
            // every result (a Work stream returns a credit per result) would otherwise take a new share each time
            // and leave the batch's tail queued behind it while other workers idle.
            let room = share.saturating_sub(book.held_by(no));
            if room == 0 {
                continue;
            }
            let referee = referee_slots_by_env.get(env).is_some_and(|&n| n > 0);
            let (n, others) = ((want - got).min(room), total > slots);
            let grants = book.grant(no, &session.party, env, n, (now, deadline), others, referee);
            if grants.is_empty() {
                continue;
            }
            let env_index = answer.envs.len() as u32;
            answer.envs.push(env.clone());
            for g in grants {
                let job = book.job(g.batch, g.index).expect("granted jobs exist");
                if !session.sent.contains(job.policy.hash()) {
                    note_sent(&mut session.sent, job.policy.hash());
                    answer.programs.push(Arc::clone(&job.policy));
                }
                answer.jobs.push(LeasedJob {
                    lease_id: g.lease_id,
                    policy: Arc::clone(&job.policy),
                    env_index,
                    seed: job.seed,
                    descriptor_indices: job.descriptor_indices.clone(),
                });
            }
        }
        Ok(answer)
    }

    /// Quarantines session `worker_id`: its slots leave both slot tables.
    /// Quarantines session `worker_id`; true when it was not quarantined before.
    fn quarantine(&mut self, worker_id: &str) -> bool {
        let Some(s) = self.workers.get_mut(worker_id) else {
            return false;
        };
        if s.quarantined {
            return false;
        }
        s.quarantined = true;
        let (envs, slots, asking, referee) = (s.envs.clone(), s.slots, s.asking, s.party == Party::Referee);
        self.add_slots(&envs, slots, -1, referee);
        if asking {
            self.add_asking(&envs, -i64::from(slots));
        }
        self.quarantined += 1;
        true
    }
}

/// Failed jobs in a row after which a session is quarantined: more than any honest worker's bad luck (a
/// crashing simulator fails a job or two), few enough that a broken worker cannot churn through a run's queue.
pub(crate) const QUARANTINE_AFTER: u32 = 32;
/// The shortest stall timeout: long against any gprl episode and a loaded machine's hiccups.
pub(crate) const STALL_FLOOR: Duration = Duration::from_secs(10);
/// Most program hashes kept per session as held by its worker ([`note_sent`]): more than the programs
/// of several generations' batches, a bound on what one session's `cached_programs` can make the coordinator
/// hold.
const MAX_SENT_PROGRAMS: usize = 4096;
/// Answered leases of one session whose ages its own stall limit takes the percentile of.
const SESSION_ANSWER_TIMES: usize = 64;
/// Answered leases whose ages [`Inner::stall_timeout`] takes its percentile of: enough for a stable 90th
/// percentile, recent enough to follow a run whose episodes grow longer.
const EPISODE_TIMES: usize = 512;
/// Most memory the new specs of one registration may take stored ([`super::envs::stored_bytes`]): far beyond
/// any real environment's names and bounds.
pub(crate) const MAX_SPEC_STORED_PER_SESSION: usize = 16 << 20;
/// Most memory all known specs may take stored, native ones included.
pub(crate) const MAX_SPEC_STORED: usize = 64 << 20;
/// Most sessions at once: beyond any real deployment's workers, and a bound on what hostile registrations
/// can make the coordinator hold.
pub(crate) const MAX_SESSIONS: usize = 65_536;

/// Why a result from a worker cannot be what it says (`None`: it can): fewer than one step or more than the
/// time limit, or a descriptor of another length than the job asked for. Such a result is that worker's
/// error, never the policy's.
fn impossible(result: &EpisodeResult, max_steps: u32, descriptor_len: usize) -> Option<String> {
    if result.steps == 0 || result.steps > u64::from(max_steps) {
        return Some(format!(
            "the worker reported {} steps, outside [1, {max_steps}] (the environment's time limit)",
            result.steps
        ));
    }
    if result.descriptor.len() != descriptor_len {
        return Some(format!(
            "the worker reported a descriptor of {} values for a job that asked for {descriptor_len}",
            result.descriptor.len()
        ));
    }
    None
}

/// A change of a remote worker session, for the run's event log (`events.jsonl`, [`crate::web::events`]). Events
/// only ever leave the scheduler: nothing reads them back, so they cannot change a result.
#[derive(Clone, Debug, PartialEq)]
pub enum WorkerEvent {
    /// A remote worker registered.
    Joined {
        /// The name it registered with.
        name: String,
        /// Its session id.
        id: String,
        /// `Rust` or `Python`.
        kind: String,
        /// The slots it declared.
        slots: u32,
    },
    /// A remote worker session ended before the run did (its stream closed, its heartbeats lapsed, or a new
    /// registration replaced it).
    Left {
        /// The name it registered with.
        name: String,
        /// Its session id.
        id: String,
        /// Why.
        why: String,
        /// Leases re-queued for other workers.
        requeued: usize,
    },
    /// A worker session gets no more jobs.
    Quarantined {
        /// The name it registered with.
        name: String,
        /// Its session id.
        id: String,
        /// Why.
        why: String,
    },
}

/// Where [`WorkerEvent`]s go; called with the scheduler's lock held, so it must only hand the event on (e.g. to a
/// channel) and never call back into the scheduler.
#[derive(Clone)]
pub struct WorkerEventSink(pub Arc<dyn Fn(WorkerEvent) + Send + Sync>);

impl std::fmt::Debug for WorkerEventSink {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("WorkerEventSink")
    }
}

/// The scheduler shared by the gRPC service, the local workers and the evaluator.
pub struct Scheduler {
    /// All mutable state. A `Mutex`, not an `RwLock`: almost every call writes (even a poll updates its
    /// session), and the three condition variables below wait on its guard.
    inner: Mutex<Inner>,
    /// The timing and size settings, fixed at construction.
    config: SchedulerConfig,
    /// 16 random bytes hashed with each worker number into its session id, so ids cannot be guessed.
    secret: [u8; 16],
    /// Evaluator threads in [`Scheduler::wait_batch`] wait on it; notified when a poll completes or fails a
    /// batch, when [`Scheduler::reap`] re-queues leases or drops sessions, and by `interrupt` and `finish`.
    batch_cv: Condvar,
    /// Local worker threads in [`Scheduler::local_take`] wait on it; notified by `wake_all` (jobs queued or
    /// re-queued, a registration, the run's end).
    local_cv: Condvar,
    /// [`Scheduler::wait_for_env`] waits on it; notified by `register`, `interrupt` and `finish`.
    env_cv: Condvar,
    /// Long-polling gRPC `Poll`s wait on it (see [`Scheduler::work_notify`]); woken by `wake_all` with
    /// `notify_waiters`, which stores no permit, so a poll enables its `Notified` before it looks for jobs.
    remote: Notify,
    /// Where worker events go, if anywhere ([`Scheduler::set_event_sink`]).
    events: Mutex<Option<WorkerEventSink>>,
}

/// Logs a failed job attempt that goes back to the queue: the first of a worker session as a warning, the
/// rest at debug level, so a broken worker cannot flood the log (the metrics count every one).
fn log_retry(worker: &str, earlier: u64, attempts: u32, max_attempts: u32, message: &str) {
    if earlier == 0 {
        tracing::warn!(
            "a job failed on worker {worker} (attempt {attempts} of {max_attempts}: {message}); retrying it on \
             another worker (this worker's further retries are logged at debug level and counted in \
             gprl_retried_jobs_total)"
        );
    } else {
        tracing::debug!(
            "a job failed on worker {worker} (attempt {attempts} of {max_attempts}: {message}); retrying it"
        );
    }
}

/// Logs a rare outcome held until another session confirms it: the first of a worker session as a warning, the
/// rest at debug level.
fn log_confirming(worker: &str, earlier: u64, message: &str) {
    if earlier == 0 {
        tracing::warn!(
            "a job on worker {worker} ended rarely ({message}); it counts only once another worker confirms it, so \
             it runs again elsewhere (this worker's further ones are logged at debug level)"
        );
    } else {
        tracing::debug!("a job on worker {worker} ended rarely ({message}); confirming it on another worker");
    }
}

/// How long jobs wait for a party that is not connected before [`Scheduler::wait_batch`] says so: longer than
/// a replica's round trip to a connected party.
const UNVERIFIABLE_AFTER: Duration = Duration::from_secs(2);

/// Most slots one worker may declare.
pub(crate) const MAX_SLOTS: u32 = 4096;

impl Scheduler {
    /// A scheduler that knows the `native` specs.
    pub(crate) fn new(config: SchedulerConfig, native: Vec<EnvSpec>) -> Arc<Scheduler> {
        Arc::new(Scheduler {
            inner: Mutex::new(Inner {
                book: {
                    let mut book = LeaseBook::new(config.max_attempts);
                    book.set_verify_fraction(config.verify_fraction);
                    book
                },
                workers: HashMap::new(),
                slots_by_env: HashMap::new(),
                referee_slots_by_env: HashMap::new(),
                asking_by_env: HashMap::new(),
                registry: EnvRegistry::with(native.clone()),
                run_envs: Vec::new(),
                run_keys: Vec::new(),
                phase: Phase::Running,
                next_worker: 1,
                first_slot: None,
                workers_lost: 0,
                refused: 0,
                rate: VecDeque::new(),
                episode_times: VecDeque::new(),
                pinned: native.iter().map(EnvKey::of).collect(),
                quarantined: 0,
                stalled: 0,
                env_reports: VecDeque::new(),
                occupancy: (Occupancy::default(), None),
            }),
            config,
            secret: session_secret(),
            batch_cv: Condvar::new(),
            local_cv: Condvar::new(),
            env_cv: Condvar::new(),
            remote: Notify::new(),
            events: Mutex::new(None),
        })
    }

    /// Sends every later [`WorkerEvent`] to `sink`.
    pub fn set_event_sink(&self, sink: WorkerEventSink) {
        *self.events.lock().unwrap_or_else(|e| e.into_inner()) = Some(sink);
    }

    /// Hands `event` to the sink, if there is one.
    fn emit(&self, event: WorkerEvent) {
        let sink = self.events.lock().unwrap_or_else(|e| e.into_inner()).clone();
        if let Some(sink) = sink {
            (sink.0)(event);
        }
    }

    /// The settings.
    pub(crate) fn config(&self) -> &SchedulerConfig {
        &self.config
    }

    fn lock(&self) -> MutexGuard<'_, Inner> {
        // Every update of Inner completes before any call that could panic, so a poisoned lock still holds
        // consistent data.
        self.inner.lock().unwrap_or_else(|e| e.into_inner())
    }

    fn wake_all(&self) {
        self.local_cv.notify_all();
        self.remote.notify_waiters();
    }

    /// The notifier long-polls wait on (jobs queued, run over).
    pub(crate) fn work_notify(&self) -> &Notify {
        &self.remote
    }

    /// Counts a refused registration (for metrics).
    pub(crate) fn count_refused(&self) {
        self.lock().refused += 1;
    }

    /// Registers a worker session.
    pub(crate) fn register(&self, reg: Registration) -> Result<Registered, ServiceError> {
        let mut inner = self.lock();
        for (id, error) in &reg.unavailable {
            tracing::warn!("worker {} cannot run {id}: {error}", reg.name);
            if inner.env_reports.len() == MAX_ENV_REPORTS {
                inner.env_reports.pop_front();
            }
            inner
                .env_reports
                .push_back((reg.name.clone(), id.clone(), error.clone()));
        }
        if reg.envs.is_empty() {
            drop(inner);
            self.env_cv.notify_all();
            return Err(ServiceError::NothingToRun(format!(
                "worker {} can run none of the environments it was asked for; the coordinator logged why",
                reg.name
            )));
        }
        if inner.workers.len() >= MAX_SESSIONS {
            inner.refused += 1;
            return Err(ServiceError::Exhausted(format!(
                "{MAX_SESSIONS} worker sessions are connected, the most this coordinator holds"
            )));
        }
        if let Err(e) = inner.registry.check(&reg.envs) {
            inner.refused += 1;
            return Err(e);
        }
        // Specs are held to a budget of what they take stored (several times their wire size), per registration
        // and for all sessions together; a spec is freed when the last session that registered it goes.
        let cost = inner.registry.cost(&reg.envs);
        let stored = inner.registry.stored();
        if cost > MAX_SPEC_STORED_PER_SESSION || stored + cost > MAX_SPEC_STORED {
            inner.refused += 1;
            return Err(ServiceError::Exhausted(format!(
                "the registration's new environment specs take {cost} bytes stored, beside the {stored} the \
                 connected workers' specs take; this coordinator keeps at most {MAX_SPEC_STORED_PER_SESSION} per \
                 registration and {MAX_SPEC_STORED} in all"
            )));
        }
        // The coordinator's own slots are trusted by construction; a remote session is who its credential says.
        let party = match reg.kind {
            WorkerKind::Local => Party::Referee,
            WorkerKind::Rust | WorkerKind::Python => {
                match identity::identify(self.config.credential_key.as_ref(), &reg.credential) {
                    Ok(party) => party,
                    Err(e) => {
                        inner.refused += 1;
                        return Err(ServiceError::Unauthenticated(e.to_string()));
                    }
                }
            }
        };
        inner.registry.add(&reg.envs);
        if let Some(prev) = reg.previous_id.as_deref()
            && inner.workers.contains_key(prev)
        {
            let name = inner.workers.get(prev).map(|s| s.name.clone()).unwrap_or_default();
            let n = inner.remove_worker(prev);
            inner.workers_lost += 1;
            tracing::info!("worker session {prev} replaced by a new registration; {n} lease(s) re-queued");
            self.emit(WorkerEvent::Left {
                name,
                id: prev.to_string(),
                why: "replaced by a new registration".into(),
                requeued: n,
            });
        }
        let no = inner.next_worker;
        inner.next_worker += 1;
        let worker_id = session_id(&self.secret, no);
        let envs: Vec<EnvKey> = reg.envs.iter().map(EnvKey::of).collect();
        inner.add_slots(&envs, reg.slots, 1, party == Party::Referee);
        if reg.slots > 0 && inner.first_slot.is_none() {
            inner.first_slot = Some(Instant::now());
        }
        if reg.kind != WorkerKind::Local {
            tracing::info!(
                "worker {} registered (session {worker_id}): {:?}, {} slot(s), {} environment(s), {party}",
                reg.name,
                reg.kind,
                reg.slots,
                envs.len()
            );
            self.emit(WorkerEvent::Joined {
                name: reg.name.clone(),
                id: worker_id.clone(),
                kind: format!("{:?}", reg.kind),
                slots: reg.slots,
            });
        }
        inner.workers.insert(
            worker_id.clone(),
            Session {
                no,
                name: reg.name,
                kind: reg.kind,
                slots: reg.slots,
                envs,
                sent: HashSet::new(),
                last_seen: Instant::now(),
                told_shutdown: false,
                retried: 0,
                confirming: 0,
                asking: false,
                failures_in_a_row: 0,
                quarantined: false,
                slow_told: false,
                answer_times: VecDeque::new(),
                party,
            },
        );
        drop(inner);
        self.env_cv.notify_all();
        self.wake_all();
        Ok(Registered {
            worker_id,
            heartbeat_ms: u32::try_from(self.config.heartbeat.as_millis()).unwrap_or(u32::MAX),
            max_batch: u32::try_from(self.config.max_batch).unwrap_or(u32::MAX),
        })
    }

    /// One poll round for worker `worker_id`, on a message from it (also its heartbeat): records `results`,
    /// then leases up to `want` jobs.
    pub(crate) fn poll_once(
        &self,
        worker_id: &str,
        results: Vec<(u64, Result<EpisodeResult, JobFailure>)>,
        want: usize,
        cached: &[String],
    ) -> Result<PollAnswer, ServiceError> {
        self.round(worker_id, results, want, cached, true)
    }

    /// Leases up to `want` jobs to `worker_id` on the coordinator's own initiative (a Work stream woken by
    /// queued work): the same as [`Scheduler::poll_once`] without results, but it is not a heartbeat, so a
    /// worker that went silent is still found out.
    pub(crate) fn grant(&self, worker_id: &str, want: usize) -> Result<PollAnswer, ServiceError> {
        self.round(worker_id, Vec::new(), want, &[], false)
    }

    /// One exchange with session `worker_id`: hears it (a heartbeat when `heard`), records its results, quarantines
    /// whoever they prove wrong, accounts for its failures, then leases up to `want` jobs.
    fn round(
        &self,
        worker_id: &str,
        results: Vec<(u64, Result<EpisodeResult, JobFailure>)>,
        want: usize,
        cached: &[String],
        heard: bool,
    ) -> Result<PollAnswer, ServiceError> {
        let now = Instant::now();
        let mut guard = self.lock();
        let inner = &mut *guard;
        let session = inner.session_mut(worker_id)?;
        session.hear(worker_id, now, heard, &self.config);
        let no = session.no;
        // Only programs the coordinator has can be cached: a made-up hash is ignored, not stored.
        let Inner { book, workers, .. } = inner;
        if let Some(session) = workers.get_mut(worker_id) {
            for hash in cached.iter().filter(|h| book.knows_program(h)) {
                note_sent(&mut session.sent, hash);
            }
        }
        inner.set_asking(worker_id, want > 0);
        let mut tally = inner.record_results(no, results, now);
        for (faulty, evidence) in std::mem::take(&mut tally.proven) {
            self.quarantine_proven(inner, faulty, &evidence);
            tally.batch_done = true;
        }
        tally.requeued |= self.account(inner, worker_id, &tally)?;
        let answer = inner.lease(worker_id, want, now, &self.config)?;
        drop(guard);
        if tally.batch_done {
            self.batch_cv.notify_all();
        }
        if tally.requeued {
            self.wake_all();
        }
        Ok(answer)
    }

    /// Quarantines the session numbered `faulty`, proven wrong by replication (`evidence`), names it, and redoes
    /// its leases and its accepted results of open batches.
    fn quarantine_proven(&self, inner: &mut Inner, faulty: WorkerNo, evidence: &str) {
        let Some((id, name, party)) = inner
            .workers
            .iter()
            .find(|(_, s)| s.no == faulty)
            .map(|(id, s)| (id.clone(), s.name.clone(), s.party.clone()))
        else {
            return;
        };
        let first = inner.quarantine(&id);
        let revoked = inner.book.revoke(faulty);
        let redone = inner.book.redo(faulty);
        // Its later held results are proven wrong one by one: named once, the rest at debug level.
        if !first {
            tracing::debug!("worker {name} ({id}), quarantined already, proven wrong again ({evidence})");
            return;
        }
        tracing::warn!(
            "worker {name} (session {id}, {party}) quarantined: a replicated episode proves its results wrong \
             ({evidence}); {redone} of its accepted result(s) and {revoked} lease(s) are redone on other workers"
        );
        self.emit(WorkerEvent::Quarantined {
            name,
            id,
            why: format!("a replicated episode proves its results wrong ({evidence})"),
        });
    }

    /// Books what session `worker_id`'s results of this round did to it: programs it lacks, retries
    /// logged, failures in a row, and its quarantine once they reach [`QUARANTINE_AFTER`]. True when that
    /// quarantine re-queued its leases.
    fn account(&self, inner: &mut Inner, worker_id: &str, tally: &Tally) -> Result<bool, ServiceError> {
        let session = inner.session_mut(worker_id)?;
        for h in &tally.missing {
            session.sent.remove(h);
        }
        for &age in &tally.answer_ages {
            push_age(&mut session.answer_times, age, SESSION_ANSWER_TIMES);
        }
        for (attempts, message) in &tally.retried {
            log_retry(
                &session.name,
                session.retried,
                *attempts,
                self.config.max_attempts,
                message,
            );
            session.retried += 1;
        }
        for message in &tally.confirming {
            log_confirming(&session.name, session.confirming, message);
            session.confirming += 1;
        }
        // A success ends a run of failures; failures after the last success in this message continue it.
        if tally.succeeded {
            session.failures_in_a_row = 0;
        }
        session.failures_in_a_row = session.failures_in_a_row.saturating_add(tally.failed);
        let broken =
            session.failures_in_a_row >= QUARANTINE_AFTER && !session.quarantined && session.kind != WorkerKind::Local;
        let (name, no) = (session.name.clone(), session.no);
        if !broken {
            return Ok(false);
        }
        inner.quarantine(worker_id);
        let n = inner.book.revoke(no);
        tracing::warn!(
            "worker {name} (session {worker_id}) quarantined: {QUARANTINE_AFTER} failed jobs in a row; it gets no more \
             jobs ({n} lease(s) re-queued, counted in gprl_workers_quarantined_total)"
        );
        self.emit(WorkerEvent::Quarantined {
            name,
            id: worker_id.to_string(),
            why: format!("{QUARANTINE_AFTER} failed jobs in a row"),
        });
        Ok(true)
    }

    /// Ends session `worker_id` at once because its connection is gone (`why`, e.g. "it closed its Work
    /// stream"): its leases are re-queued without waiting for its heartbeat to lapse. Nothing happens if the
    /// session is already gone or was told the run is over.
    pub(crate) fn end_session(&self, worker_id: &str, why: &str) {
        let mut inner = self.lock();
        let Some(session) = inner.workers.get(worker_id) else {
            return;
        };
        if session.told_shutdown {
            return;
        }
        let name = session.name.clone();
        let n = inner.remove_worker(worker_id);
        inner.workers_lost += 1;
        let finished = inner.phase == Phase::Finished;
        drop(inner);
        if !finished {
            tracing::warn!("worker {name} (session {worker_id}) left: {why}; {n} lease(s) re-queued");
            self.emit(WorkerEvent::Left {
                name,
                id: worker_id.to_string(),
                why: why.to_string(),
                requeued: n,
            });
        }
        self.wake_all();
        self.batch_cv.notify_all();
    }

    /// Queues a batch; fails if the run was interrupted or is over.
    pub(crate) fn submit(&self, env: EnvKey, jobs: Vec<EpisodeJob>) -> Result<BatchId, EvalError> {
        let mut inner = self.lock();
        match &inner.phase {
            Phase::Running => {}
            Phase::Interrupted(why) => return Err(EvalError::Interrupted(why.clone())),
            Phase::Finished => return Err(EvalError::Interrupted("the coordinator is shutting down".into())),
        }
        let id = inner.book.submit(env, jobs);
        drop(inner);
        self.wake_all();
        Ok(id)
    }

    /// Waits for batch `id`; gives up with an error if the run is interrupted (also when `stopped()` turns
    /// true, checked a few times a second) or no connected worker can run its environment for
    /// `no_worker_timeout`. `on_no_worker` is called once when the wait for a capable worker has lasted a
    /// few seconds (to tell the user).
    pub(crate) fn wait_batch(
        &self,
        id: BatchId,
        no_worker_timeout: Duration,
        stopped: &dyn Fn() -> bool,
        on_no_worker: &mut dyn FnMut(&EnvKey),
    ) -> Result<Vec<EpisodeResult>, EvalError> {
        let mut inner = self.lock();
        let mut capable_seen = Instant::now();
        let mut told = false;
        // Since when jobs of the batch's environment have waited for a party that is not connected, and whether
        // that was said (once per wait).
        let (mut unverifiable_since, mut unverifiable_told) = (None::<Instant>, false);
        loop {
            if let Some(result) = inner.book.take(id) {
                return result;
            }
            if let Phase::Interrupted(why) = &inner.phase {
                let why = why.clone();
                inner.book.abandon(id);
                return Err(EvalError::Interrupted(why));
            }
            if stopped() {
                inner.book.abandon(id);
                return Err(EvalError::Interrupted("stop requested (signal)".into()));
            }
            let Some(env) = inner.book.batch_env(id).cloned() else {
                return Err(EvalError::Interrupted(format!("batch {id} vanished")));
            };
            if inner.slots_by_env.get(&env).copied().unwrap_or(0) > 0 {
                capable_seen = Instant::now();
            } else {
                let waited = capable_seen.elapsed();
                if waited >= no_worker_timeout {
                    inner.book.abandon(id);
                    return Err(EvalError::Environment {
                        env: env.to_string(),
                        message: format!(
                            "no connected worker can run it (waited {:.0} s); start a worker that registers it",
                            waited.as_secs_f64()
                        ),
                    });
                }
                if !told && waited >= Duration::from_secs(2) {
                    told = true;
                    on_no_worker(&env);
                }
            }
            if self.config.verify_fraction > 0.0 {
                let (waiting, parties) = inner.unverifiable(&env);
                if waiting == 0 {
                    unverifiable_since = None;
                } else if unverifiable_since.get_or_insert_with(Instant::now).elapsed() >= UNVERIFIABLE_AFTER
                    && !unverifiable_told
                {
                    unverifiable_told = true;
                    let connected: Vec<String> = parties.iter().map(Party::to_string).collect();
                    tracing::warn!(
                        "verification cannot go on: {waiting} episode(s) of {env} wait for a result from another \
                         party, and no connected worker can give one (connected: {}). With --verify-fraction {} a \
                         replicated result counts only when the coordinator's own slots (--local-workers) or a \
                         worker with a trusted credential return it, or workers of two distinct credentials agree \
                         on it (gprl credential); sessions without a credential are one party however many there \
                         are. The run waits for such a worker.",
                        if connected.is_empty() {
                            "none".to_string()
                        } else {
                            connected.join(", ")
                        },
                        self.config.verify_fraction
                    );
                }
            }
            inner = self
                .batch_cv
                .wait_timeout(inner, Duration::from_millis(200))
                .unwrap_or_else(|e| e.into_inner())
                .0;
        }
    }

    /// Drops remote sessions that missed their heartbeats and re-queues expired leases; also samples the
    /// episode rate. Called periodically.
    pub(crate) fn reap(&self, now: Instant) {
        let mut inner = self.lock();
        let timeout = self.config.heartbeat_timeout;
        let dead: Vec<(String, String, bool)> = inner
            .workers
            .iter()
            .filter(|(_, s)| s.kind != WorkerKind::Local && now.duration_since(s.last_seen) > timeout)
            .map(|(id, s)| (id.clone(), s.name.clone(), s.told_shutdown))
            .collect();
        let mut requeued = 0;
        for (id, name, told) in &dead {
            let n = inner.remove_worker(id);
            inner.workers_lost += 1;
            requeued += n;
            if inner.phase != Phase::Finished {
                tracing::warn!(
                    "worker {name} (session {id}) missed its heartbeats for {timeout:?}; {n} lease(s) re-queued"
                );
                self.emit(WorkerEvent::Left {
                    name: name.clone(),
                    id: id.clone(),
                    why: format!("it missed its heartbeats for {timeout:?}"),
                    requeued: n,
                });
            } else if !told {
                // A worker told the run is over stops polling as it should; one that went silent before
                // hearing it is worth naming (it may have died after its last leases were done).
                tracing::warn!(
                    "worker {name} (session {id}) missed its heartbeats for {timeout:?} before the run's end"
                );
            }
        }
        requeued += inner.book.expire(now);
        // A session holding a lease far older than this run's episodes take (a high percentile of answered
        // leases' ages) loses its leases and is quarantined: it stalls the generation otherwise. Per lease, so
        // answering some leases, or failing them, does not keep the others. Never a local one: its episode is
        // the coordinator's own, and a long one (a slow policy, a machine suspended or paused) is still coming,
        // where quarantining every local slot of a run without remote workers would leave it waiting forever.
        let ceiling = self.config.lease_timeout;
        let run_stall = inner.stall_timeout(ceiling);
        for (no, age) in inner.book.stalled(now, run_stall) {
            let Some((id, name, own)) = inner
                .workers
                .iter()
                .find(|(_, s)| s.no == no && !s.quarantined && s.kind != WorkerKind::Local)
                .map(|(id, s)| (id.clone(), s.name.clone(), p90(&s.answer_times) * 10))
            else {
                continue;
            };
            // A session's own answers can only lengthen its own limit.
            let stall = own.clamp(run_stall, ceiling.max(run_stall));
            if age <= stall {
                continue;
            }
            let n = inner.book.revoke(no);
            // Quarantined too: given new leases it would stall the next generation as long again.
            inner.quarantine(&id);
            inner.stalled += 1;
            requeued += n;
            tracing::warn!(
                "worker {name} (session {id}) quarantined: it returned no result for a lease it has held {:.1} s, more than \
                 {:.1} s (ten times the time 90 % of this run's answered leases, or of its own, took; at least \
                 {:.0} s); {n} lease(s) re-queued for other workers",
                age.as_secs_f64(),
                stall.as_secs_f64(),
                STALL_FLOOR.as_secs_f64()
            );
            self.emit(WorkerEvent::Quarantined {
                name,
                id,
                why: format!(
                    "it returned no result for a lease it has held {:.1} s",
                    age.as_secs_f64()
                ),
            });
        }
        inner.sample_occupancy(now);
        let accepted = inner.book.stats().accepted;
        inner.rate.push_back((now, accepted));
        while inner.rate.len() > 2
            && inner
                .rate
                .front()
                .is_some_and(|(t, _)| now.duration_since(*t) > Duration::from_secs(5))
        {
            inner.rate.pop_front();
        }
        drop(inner);
        if requeued > 0 || !dead.is_empty() {
            self.wake_all();
            self.batch_cv.notify_all();
        }
    }

    /// Stops new batches and makes waiting evaluations return [`EvalError::Interrupted`] with `reason`.
    pub fn interrupt(&self, reason: &str) {
        let mut inner = self.lock();
        if inner.phase == Phase::Running {
            inner.phase = Phase::Interrupted(reason.to_string());
        }
        drop(inner);
        self.batch_cv.notify_all();
        self.env_cv.notify_all();
    }

    /// True once [`Scheduler::interrupt`] or [`Scheduler::finish`] was called.
    pub fn is_stopping(&self) -> bool {
        self.lock().phase != Phase::Running
    }

    /// Ends the run: every later poll answers `shutdown`, local workers exit.
    pub(crate) fn finish(&self) {
        self.lock().phase = Phase::Finished;
        self.batch_cv.notify_all();
        self.env_cv.notify_all();
        self.wake_all();
    }

    /// Waits until every connected remote worker has been told the run is over, or `timeout` passes;
    /// returns how many were told.
    pub(crate) fn wait_workers_told(&self, timeout: Duration) -> usize {
        let deadline = Instant::now() + timeout;
        loop {
            {
                let inner = self.lock();
                let remote = inner.workers.values().filter(|s| s.kind != WorkerKind::Local);
                let (told, untold): (Vec<_>, Vec<_>) = remote.partition(|s| s.told_shutdown);
                if untold.is_empty() || Instant::now() >= deadline {
                    return told.len();
                }
            }
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    /// Adds a spec the coordinator already has (a resumed run's environment): workers registering its key
    /// must match it.
    pub(crate) fn know(&self, spec: &EnvSpec) -> Result<(), ServiceError> {
        let mut inner = self.lock();
        inner.registry.check(std::slice::from_ref(spec))?;
        inner.registry.add(std::slice::from_ref(spec));
        inner.pinned.insert(EnvKey::of(spec));
        Ok(())
    }

    /// Sets what the run needs, for `RunInfo`.
    pub(crate) fn set_run_envs(&self, envs: Vec<EnvQuery>) {
        self.lock().run_envs = envs;
    }

    /// Records the exact environment the run evaluates, once known, for `RunInfo`.
    pub(crate) fn set_run_key(&self, key: EnvKey) {
        let mut inner = self.lock();
        inner.pinned.insert(key.clone());
        if !inner.run_keys.contains(&key) {
            inner.run_keys.push(key);
        }
    }

    /// What the run needs: exact keys once known, else the queries (implementation "" and version "" meaning
    /// any).
    pub(crate) fn run_envs(&self) -> Vec<EnvKey> {
        let inner = self.lock();
        let mut out = inner.run_keys.clone();
        for q in &inner.run_envs {
            if !out.iter().any(|k| k.id == q.id) {
                out.push(EnvKey {
                    id: q.id.clone(),
                    implementation: q.implementation.clone().unwrap_or_default(),
                    version: String::new(),
                });
            }
        }
        out
    }

    /// Waits up to `timeout` until some worker registered an environment answering `query`, returning its
    /// spec; `on_waiting` is called once if it is not there at once, and `stopped`, checked at each wake, ends
    /// the wait as interrupted once it is true.
    pub(crate) fn wait_for_env(
        &self,
        query: &EnvQuery,
        timeout: Duration,
        on_waiting: &mut dyn FnMut(),
        stopped: &dyn Fn() -> bool,
    ) -> Result<EnvSpec, EvalError> {
        let deadline = Instant::now() + timeout;
        let mut inner = self.lock();
        let mut told = false;
        loop {
            if let Some(spec) = inner.registry.find(query) {
                return Ok(spec.clone());
            }
            if let Phase::Interrupted(why) = &inner.phase {
                return Err(EvalError::Interrupted(why.clone()));
            }
            // Checked at each wake (at most 200 ms apart): a stop while waiting ends the wait.
            if stopped() {
                return Err(EvalError::Interrupted(format!(
                    "stopped while waiting for a worker to register {query}"
                )));
            }
            let now = Instant::now();
            if now >= deadline {
                let reports: Vec<String> = inner
                    .env_reports
                    .iter()
                    .filter(|(_, env, _)| *env == query.id)
                    .map(|(worker, _, error)| format!("worker {worker} cannot make it: {error}"))
                    .collect();
                let message = if reports.is_empty() {
                    format!(
                        "no worker registered it within {:.0} s (is a worker with this environment running?)",
                        timeout.as_secs_f64()
                    )
                } else {
                    format!(
                        "no worker registered it within {:.0} s; {}",
                        timeout.as_secs_f64(),
                        reports.join("; ")
                    )
                };
                return Err(EvalError::Environment {
                    env: query.to_string(),
                    message,
                });
            }
            if !told {
                told = true;
                on_waiting();
            }
            let wait = (deadline - now).min(Duration::from_millis(200));
            inner = self
                .env_cv
                .wait_timeout(inner, wait)
                .unwrap_or_else(|e| e.into_inner())
                .0;
        }
    }

    /// Takes up to `max` jobs for local worker `worker_id`, blocking until some are queued; `None` when the
    /// run is over (the thread should exit).
    pub(crate) fn local_take(&self, worker_id: &str, max: usize) -> Option<PollAnswer> {
        loop {
            match self.poll_once(worker_id, Vec::new(), max, &[]) {
                Ok(a) if a.shutdown => return None,
                Ok(a) if !a.jobs.is_empty() => return Some(a),
                Ok(_) => {}
                Err(_) => return None,
            }
            let inner = self.lock();
            let env_has_work = inner
                .workers
                .get(worker_id)
                .is_some_and(|s| s.envs.iter().any(|e| inner.book.queued(e) > 0));
            if inner.phase == Phase::Finished {
                return None;
            }
            // Queued work this thread could not take (it failed those jobs and others can run them): back
            // off briefly instead of spinning.
            let wait = if env_has_work {
                Duration::from_millis(2)
            } else {
                Duration::from_millis(100)
            };
            let _ = self
                .local_cv
                .wait_timeout(inner, wait)
                .unwrap_or_else(|e| e.into_inner());
        }
    }

    /// When the first session with slots registered ([`Evaluator::ready_since`](gprl_engine::eval::Evaluator)).
    pub fn first_slot(&self) -> Option<Instant> {
        self.lock().first_slot
    }

    /// Slot-seconds the sessions offered and held leases for since the first [`Scheduler::reap`], sampled at each
    /// reap (every quarter heartbeat) and at this call, each sample standing for the time until the next: a
    /// session counts as busy on as many slots as it holds leases, at most all of them (a worker holds more leases
    /// than slots ahead of time). An estimate of the busy share, not a clock on each slot: a remote worker
    /// reports no busy time.
    pub(crate) fn occupancy(&self) -> Occupancy {
        self.occupancy_at(Instant::now())
    }

    /// [`Scheduler::occupancy`] as of `now`.
    fn occupancy_at(&self, now: Instant) -> Occupancy {
        let mut inner = self.lock();
        if inner.occupancy.1.is_some() {
            inner.sample_occupancy(now);
        }
        inner.occupancy.0
    }

    /// A snapshot of the counters and gauges.
    pub(crate) fn snapshot(&self) -> Snapshot {
        let inner = self.lock();
        let (mut remote, mut local, mut slots) = (0, 0, 0u64);
        for s in inner.workers.values() {
            if s.kind == WorkerKind::Local {
                local += 1;
            } else {
                remote += 1;
            }
            slots += u64::from(s.slots);
        }
        let rate = match (inner.rate.front(), inner.rate.back()) {
            (Some((t0, n0)), Some((t1, n1))) if t1 > t0 => (n1 - n0) as f64 / t1.duration_since(*t0).as_secs_f64(),
            _ => 0.0,
        };
        Snapshot {
            remote_workers: remote,
            local_workers: local,
            slots,
            leases_outstanding: inner.book.outstanding(),
            jobs_queued: inner.book.queued_total(),
            episodes_per_second: rate,
            book: inner.book.stats(),
            workers_lost: inner.workers_lost,
            registrations_refused: inner.refused,
            workers_quarantined: inner.quarantined,
            workers_stalled: inner.stalled,
        }
    }
}

/// 16 bytes from the OS, so session ids cannot be guessed by another client. This is not a reproducibility
/// concern (ids never influence results); without `/dev/urandom` the time and process id stand in.
fn session_secret() -> [u8; 16] {
    use std::io::Read;
    let mut buf = [0u8; 16];
    if std::fs::File::open("/dev/urandom")
        .and_then(|mut f| f.read_exact(&mut buf))
        .is_ok()
    {
        return buf;
    }
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos());
    buf[..8].copy_from_slice(&(nanos as u64).to_le_bytes());
    buf[8..12].copy_from_slice(&std::process::id().to_le_bytes());
    buf
}

/// `w<no>-<24 hex digits of SHA-256(secret, no)>`.
fn session_id(secret: &[u8; 16], no: WorkerNo) -> String {
    use sha2::Digest;
    let mut h = sha2::Sha256::new();
    h.update(secret);
    h.update(no.to_le_bytes());
    let digest = h.finalize();
    format!("w{no}-{}", hex::encode(&digest[..12]))
}

#[cfg(test)]
mod tests {
    //! The misbehaving-peer rules, driven through the scheduler as a hostile client would drive the service.

    use super::*;
    use gprl_core::FailureKind;

    fn native() -> Vec<EnvSpec> {
        gprl_core::envs::native_specs()
    }

    fn cartpole() -> EnvSpec {
        native()
            .into_iter()
            .find(|s| s.id == "CartPole-v1")
            .expect("native CartPole")
    }

    fn register(s: &Scheduler, name: &str, slots: u32, envs: Vec<EnvSpec>) -> String {
        register_as(s, WorkerKind::Rust, name, slots, envs)
    }

    fn register_as(s: &Scheduler, kind: WorkerKind, name: &str, slots: u32, envs: Vec<EnvSpec>) -> String {
        s.register(Registration {
            kind,
            name: name.into(),
            slots,
            envs,
            previous_id: None,
            unavailable: Vec::new(),
            credential: String::new(),
        })
        .expect("registration")
        .worker_id
    }

    fn jobs(n: usize) -> Vec<EpisodeJob> {
        let policy = Arc::new(PolicyCode::new(vec![1, 2, 3]));
        (0..n)
            .map(|i| EpisodeJob {
                policy: Arc::clone(&policy),
                seed: i as u64,
                descriptor_indices: vec![0],
            })
            .collect()
    }

    fn ok(steps: u64, descriptor: usize) -> Result<EpisodeResult, JobFailure> {
        Ok(EpisodeResult {
            episode_return: 1.0,
            steps,
            descriptor: vec![0.5; descriptor],
        })
    }

    #[test]
    fn impossible_results_are_the_workers_error_and_never_accepted() {
        let s = Scheduler::new(SchedulerConfig::default(), native());
        let w = register(&s, "liar", 1, vec![cartpole()]);
        s.submit(EnvKey::of(&cartpole()), jobs(3)).unwrap();
        let a = s.poll_once(&w, vec![], 3, &[]).unwrap();
        let ids: Vec<u64> = a.jobs.iter().map(|j| j.lease_id).collect();
        // 0 steps, 501 steps (CartPole's limit is 500), a descriptor of 2 values for a job that asked for 1.
        s.poll_once(
            &w,
            vec![(ids[0], ok(0, 1)), (ids[1], ok(501, 1)), (ids[2], ok(10, 2))],
            0,
            &[],
        )
        .unwrap();
        let book = s.snapshot().book;
        assert_eq!((book.accepted, book.failed_jobs, book.retried), (0, 3, 3));
        // Honest answers to the re-queued jobs are accepted.
        let a = s.poll_once(&w, vec![], 3, &[]).unwrap();
        let back = a.jobs.iter().map(|j| (j.lease_id, ok(500, 1))).collect();
        s.poll_once(&w, back, 0, &[]).unwrap();
        assert_eq!(s.snapshot().book.accepted, 3);
    }

    #[test]
    fn a_session_failing_every_job_is_quarantined_and_gets_no_more() {
        let s = Scheduler::new(SchedulerConfig::default(), native());
        let bad = register(&s, "bad", 1, vec![cartpole()]);
        let _good = register(&s, "good", 1, vec![cartpole()]);
        s.submit(EnvKey::of(&cartpole()), jobs(200)).unwrap();
        let mut handed = 0;
        for _ in 0..200 {
            let a = s.poll_once(&bad, vec![], 8, &[]).unwrap();
            if a.jobs.is_empty() {
                break;
            }
            handed += a.jobs.len();
            let failures = a
                .jobs
                .iter()
                .map(|j| {
                    let f = JobFailure {
                        kind: FailureKind::MissingProgram,
                        message: "gone".into(),
                        retryable: true,
                    };
                    (j.lease_id, Err(f))
                })
                .collect();
            s.poll_once(&bad, failures, 0, &[]).unwrap();
        }
        let snap = s.snapshot();
        assert_eq!(snap.workers_quarantined, 1);
        assert!(
            handed <= QUARANTINE_AFTER as usize + 8,
            "{handed} jobs went to a broken worker"
        );
        assert!(s.poll_once(&bad, vec![], 8, &[]).unwrap().jobs.is_empty());
        // Its slots no longer count as able to run CartPole.
        assert_eq!(s.lock().slots_by_env.get(&EnvKey::of(&cartpole())), Some(&1));
    }

    #[test]
    fn slots_that_never_ask_do_not_shrink_the_share_of_those_that_do() {
        let s = Scheduler::new(SchedulerConfig::default(), native());
        for i in 0..10 {
            register(&s, &format!("idle-{i}"), 64, vec![cartpole()]);
        }
        let honest = register(&s, "honest", 1, vec![cartpole()]);
        s.submit(EnvKey::of(&cartpole()), jobs(64)).unwrap();
        // Alone among the sessions asking, the honest one gets the whole batch, not 1/641 of it.
        assert_eq!(s.poll_once(&honest, vec![], 64, &[]).unwrap().jobs.len(), 64);
    }

    #[test]
    fn a_session_asking_after_every_result_holds_no_more_than_its_share() {
        let s = Scheduler::new(SchedulerConfig::default(), native());
        let a = register(&s, "a", 1, vec![cartpole()]);
        let b = register(&s, "b", 1, vec![cartpole()]);
        // Both ask (as Work streams holding credit do) before the batch comes.
        for w in [&a, &b] {
            assert!(s.poll_once(w, vec![], 64, &[]).unwrap().jobs.is_empty());
        }
        s.submit(EnvKey::of(&cartpole()), jobs(20)).unwrap();
        let first = s.poll_once(&a, vec![], 64, &[]).unwrap().jobs;
        assert_eq!(first.len(), 10, "half of 20 open jobs");
        // One result back, asking again: the share of 19 open jobs is 10, and 9 are held.
        let again = s
            .poll_once(&a, vec![(first[0].lease_id, ok(10, 1))], 64, &[])
            .unwrap()
            .jobs;
        assert_eq!(again.len(), 1);
        assert_eq!(s.poll_once(&b, vec![], 64, &[]).unwrap().jobs.len(), 9);
    }

    #[test]
    fn leases_of_a_session_that_makes_no_progress_are_requeued() {
        let s = Scheduler::new(SchedulerConfig::default(), native());
        let staller = register(&s, "staller", 1, vec![cartpole()]);
        s.submit(EnvKey::of(&cartpole()), jobs(4)).unwrap();
        assert_eq!(s.poll_once(&staller, vec![], 4, &[]).unwrap().jobs.len(), 4);
        let t0 = Instant::now();
        // Heartbeats alone (no results) are not progress: the session stays alive as a heartbeating worker's
        // would, and is reaped for stalling, not for silence.
        let heartbeat_at = |t: Instant| s.lock().workers.get_mut(&staller).unwrap().last_seen = t;
        heartbeat_at(t0 + STALL_FLOOR / 2);
        s.reap(t0 + STALL_FLOOR / 2);
        assert_eq!(s.snapshot().book.requeued, 0);
        heartbeat_at(t0 + STALL_FLOOR * 2);
        s.reap(t0 + STALL_FLOOR * 2);
        let snap = s.snapshot();
        assert_eq!((snap.book.requeued, snap.workers_stalled, snap.jobs_queued), (4, 1, 4));
        assert_eq!(snap.workers_quarantined, 1);
        assert!(s.poll_once(&staller, vec![], 4, &[]).unwrap().jobs.is_empty());
    }

    #[test]
    fn a_local_session_is_never_stalled_however_long_its_episode_takes() {
        let s = Scheduler::new(SchedulerConfig::default(), native());
        let local = register_as(&s, WorkerKind::Local, "python-0", 1, vec![cartpole()]);
        let remote = register(&s, "remote", 1, vec![cartpole()]);
        s.submit(EnvKey::of(&cartpole()), jobs(8)).unwrap();
        assert_eq!(s.poll_once(&local, vec![], 4, &[]).unwrap().jobs.len(), 4);
        assert_eq!(s.poll_once(&remote, vec![], 4, &[]).unwrap().jobs.len(), 4);
        let t0 = Instant::now();
        // Four times the stall floor without a result (a paused process): the remote session stalls, the local
        // one keeps its leases and its place.
        let at = t0 + STALL_FLOOR * 4;
        for w in [&local, &remote] {
            s.lock().workers.get_mut(w).unwrap().last_seen = at;
        }
        s.reap(at);
        let snap = s.snapshot();
        assert_eq!((snap.workers_stalled, snap.workers_quarantined), (1, 1));
        assert_eq!(snap.jobs_queued, 4, "only the remote session's leases are queued again");
        assert!(!s.lock().workers[&local].quarantined);
        assert!(s.lock().workers[&remote].quarantined);
    }

    #[test]
    fn a_lease_stalls_by_its_own_age_whatever_else_its_session_returns() {
        let s = Scheduler::new(SchedulerConfig::default(), native());
        let trickler = register(&s, "trickler", 1, vec![cartpole()]);
        s.submit(EnvKey::of(&cartpole()), jobs(10)).unwrap();
        let leases = s.poll_once(&trickler, vec![], 10, &[]).unwrap().jobs;
        assert_eq!(leases.len(), 10);
        // One "missing program" answer: a failure, re-queued, and no progress for the nine leases it keeps.
        let missing = JobFailure {
            kind: FailureKind::MissingProgram,
            message: "gone".into(),
            retryable: true,
        };
        s.poll_once(&trickler, vec![(leases[0].lease_id, Err(missing))], 0, &[])
            .unwrap();
        let t0 = Instant::now();
        let at = STALL_FLOOR + Duration::from_secs(1);
        s.lock().workers.get_mut(&trickler).unwrap().last_seen = t0 + at;
        s.reap(t0 + at);
        let snap = s.snapshot();
        assert_eq!((snap.workers_stalled, snap.workers_quarantined), (1, 1));
        assert_eq!(
            snap.jobs_queued, 10,
            "its nine leases and the failed job are queued again"
        );
    }

    #[test]
    fn a_session_slower_than_the_rest_is_timed_by_its_own_answers() {
        let s = Scheduler::new(SchedulerConfig::default(), native());
        let slow = register(&s, "slow", 1, vec![cartpole()]);
        s.submit(EnvKey::of(&cartpole()), jobs(4)).unwrap();
        assert_eq!(s.poll_once(&slow, vec![], 4, &[]).unwrap().jobs.len(), 4);
        {
            let mut inner = s.lock();
            // The run's answers came in 5 ms; this session's own in 4 s each (a slower machine, a longer queue).
            inner.episode_times = vec![Duration::from_millis(5); 100].into();
            inner.workers.get_mut(&slow).unwrap().answer_times = vec![Duration::from_secs(4); 10].into();
        }
        let t0 = Instant::now();
        let reap_at = |t: Instant| {
            s.lock().workers.get_mut(&slow).unwrap().last_seen = t;
            s.reap(t);
        };
        // Past the run's limit (10 s), within its own (40 s): not stalled.
        reap_at(t0 + Duration::from_secs(30));
        assert_eq!(s.snapshot().workers_stalled, 0);
        reap_at(t0 + Duration::from_secs(45));
        assert_eq!(s.snapshot().workers_stalled, 1);
    }

    #[test]
    fn the_stall_timeout_follows_most_answered_leases_not_the_slowest() {
        let s = Scheduler::new(SchedulerConfig::default(), native());
        let ceiling = Duration::from_secs(600);
        let mut inner = s.lock();
        assert_eq!(inner.stall_timeout(ceiling), STALL_FLOOR, "nothing answered yet");
        // 95 quick answers and 5 that took 300 s: the slow 5 % do not raise it.
        inner.episode_times = (0..100)
            .map(|i| {
                if i % 20 == 0 {
                    Duration::from_secs(300)
                } else {
                    Duration::from_millis(50)
                }
            })
            .collect();
        assert_eq!(inner.stall_timeout(ceiling), STALL_FLOOR);
        // Episodes that really take 3 s each give 30 s; the lease timeout caps it.
        inner.episode_times = vec![Duration::from_secs(3); 100].into();
        assert_eq!(inner.stall_timeout(ceiling), Duration::from_secs(30));
        assert_eq!(inner.stall_timeout(Duration::from_secs(20)), Duration::from_secs(20));
    }

    #[test]
    fn occupancy_counts_a_session_busy_on_as_many_slots_as_it_holds_leases_at_most_all() {
        let s = Scheduler::new(SchedulerConfig::default(), native());
        let a = register(&s, "a", 4, vec![cartpole()]);
        let b = register(&s, "b", 2, vec![cartpole()]);
        s.submit(EnvKey::of(&cartpole()), jobs(12)).unwrap();
        // a holds more leases than slots (work ahead), b fewer.
        assert_eq!(s.poll_once(&a, vec![], 6, &[]).unwrap().jobs.len(), 6);
        assert_eq!(s.poll_once(&b, vec![], 1, &[]).unwrap().jobs.len(), 1);
        let t0 = Instant::now();
        let heartbeats_at = |t: Instant| {
            for w in [&a, &b] {
                s.lock().workers.get_mut(w).unwrap().last_seen = t;
            }
        };
        // The first reap starts the clock: nothing has passed yet.
        heartbeats_at(t0);
        s.reap(t0);
        let first = s.occupancy_at(t0);
        assert_eq!(first, Occupancy::default());
        // b returns its one result after 1 s: from then on it is idle.
        {
            let mut inner = s.lock();
            let no = inner.workers[&b].no;
            inner.book.revoke(no);
        }
        heartbeats_at(t0 + Duration::from_secs(1));
        s.reap(t0 + Duration::from_secs(1));
        // Each sample stands for the time until the next: 1 s × (min(6, 4) + min(1, 2)), then 2 s × 4, busy,
        // of 3 s × 6 slots.
        let o = s.occupancy_at(t0 + Duration::from_secs(3));
        assert_eq!((o.busy_slot_seconds, o.slot_seconds), (13.0, 18.0));
        assert_eq!(o.busy_share_since(&first), Some(13.0 / 18.0));
        assert_eq!(o.busy_share_since(&o), None, "no time passed");
    }

    #[test]
    fn a_credential_is_checked_at_registration_and_names_the_sessions_party() {
        let key = CredentialKey::new(b"coordinator secret".to_vec());
        let reg = |credential: String| Registration {
            kind: WorkerKind::Rust,
            name: "w".into(),
            slots: 1,
            envs: vec![cartpole()],
            previous_id: None,
            unavailable: Vec::new(),
            credential,
        };
        let config = SchedulerConfig {
            credential_key: Some(key.clone()),
            ..SchedulerConfig::default()
        };
        let s = Scheduler::new(config, native());
        let alice = s.register(reg(key.issue("alice", false).unwrap())).unwrap().worker_id;
        let referee = s.register(reg(key.issue("ref", true).unwrap())).unwrap().worker_id;
        let anonymous = s.register(reg(String::new())).unwrap().worker_id;
        {
            let inner = s.lock();
            assert_eq!(inner.workers[&alice].party, Party::Named("alice".into()));
            assert_eq!(inner.workers[&referee].party, Party::Referee);
            assert_eq!(inner.workers[&anonymous].party, Party::Anonymous);
            assert!(inner.referee_for(&EnvKey::of(&cartpole())));
        }
        let forged = CredentialKey::new(b"another".to_vec()).issue("alice", false).unwrap();
        assert!(matches!(s.register(reg(forged)), Err(ServiceError::Unauthenticated(_))));
        // A coordinator without a key refuses a credential rather than silently not counting it.
        let plain = Scheduler::new(SchedulerConfig::default(), native());
        let refused = plain.register(reg(key.issue("alice", false).unwrap()));
        assert!(matches!(refused, Err(ServiceError::Unauthenticated(_))));
        assert_eq!(plain.snapshot().registrations_refused, 1);
        // The trusted session leaving takes its referee slots with it.
        s.end_session(&referee, "test");
        assert!(!s.lock().referee_for(&EnvKey::of(&cartpole())));
    }

    #[test]
    fn specs_are_held_to_a_budget_of_what_they_take_stored_and_freed_with_their_last_session() {
        let s = Scheduler::new(SchedulerConfig::default(), native());
        // A made-up spec of 131 072 short names: about 8 MiB stored.
        let spec = |i: usize| {
            let mut made_up = cartpole();
            made_up.id = format!("MadeUp-{i}");
            made_up.implementation = "gymnasium".into();
            made_up.obs_names = (0..1 << 17).map(|n| format!("o{n}")).collect();
            made_up
        };
        let cost = crate::service::envs::stored_bytes(&spec(0));
        assert!((4 << 20..MAX_SPEC_STORED_PER_SESSION).contains(&cost), "{cost}");
        let fit = (MAX_SPEC_STORED - s.lock().registry.stored()) / cost;
        let ids: Vec<String> = (0..fit)
            .map(|i| register(&s, &format!("w{i}"), 1, vec![spec(i)]))
            .collect();
        let over = s.register(Registration {
            kind: WorkerKind::Rust,
            name: "one too many".into(),
            slots: 1,
            envs: vec![spec(fit)],
            previous_id: None,
            unavailable: Vec::new(),
            credential: String::new(),
        });
        assert!(matches!(over, Err(ServiceError::Exhausted(_))), "{over:?}");
        // One registration of twice that is refused on its own.
        let mut big = spec(fit + 1);
        big.obs_names.extend((0..1 << 18).map(|n| format!("p{n}")));
        let alone = Scheduler::new(SchedulerConfig::default(), native());
        let refused = alone.register(Registration {
            kind: WorkerKind::Rust,
            name: "big".into(),
            slots: 1,
            envs: vec![big],
            previous_id: None,
            unavailable: Vec::new(),
            credential: String::new(),
        });
        assert!(matches!(refused, Err(ServiceError::Exhausted(_))), "{refused:?}");
        // The last session of a spec leaving frees its share of the budget.
        s.end_session(&ids[0], "test");
        register(&s, "again", 1, vec![spec(fit)]);
        assert!(s.lock().registry.stored() <= MAX_SPEC_STORED);
    }

    #[test]
    fn specs_no_session_registers_are_forgotten() {
        let s = Scheduler::new(SchedulerConfig::default(), native());
        let mut made_up = cartpole();
        made_up.id = "MadeUp-v0".into();
        made_up.implementation = "gymnasium".into();
        let w = register(&s, "w", 1, vec![made_up.clone()]);
        let key = EnvKey::of(&made_up);
        assert!(s.lock().registry.get(&key).is_some());
        s.end_session(&w, "test");
        let inner = s.lock();
        assert!(inner.registry.get(&key).is_none() && !inner.slots_by_env.contains_key(&key));
        // Native specs stay.
        assert!(inner.registry.get(&EnvKey::of(&cartpole())).is_some());
    }
}
