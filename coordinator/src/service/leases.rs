//! The lease table: every submitted batch's jobs, which are waiting, which are leased to which worker until
//! when, and the results so far. It is the single source of truth for exactly-once accounting: a result is
//! accepted only for a live lease held by the worker that returns it, after which the lease is gone, so a
//! late or duplicated result (for a lease that expired and was re-issued) is dropped.
//!
//! Plain data, no locking or clocks of its own: the [`super::scheduler`] wraps it in a mutex and passes the
//! current time in, which keeps every rule here unit-testable.

use std::collections::{HashMap, VecDeque};
use std::time::{Duration, Instant};

use gprl_core::{FailureKind, JobFailure};

use super::envs::EnvKey;
use super::quorum::{self, Check, Party, Vote};
use gprl_engine::eval::ucb::admissible;
use gprl_engine::eval::{EpisodeJob, EpisodeResult, EvalError};

pub(crate) use super::quorum::WorkerNo;
/// A batch's number.
pub(crate) type BatchId = u64;

/// A job of a batch.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
struct JobRef {
    /// The batch the job belongs to.
    batch: BatchId,
    /// The job's index in its batch, which is also where its result is stored.
    index: usize,
}

/// One submitted batch, kept in [`LeaseBook::batches`] from [`LeaseBook::submit`] until [`LeaseBook::take`]
/// returns it (once finished) or [`LeaseBook::abandon`] drops it. The per-job vectors all have one entry per job.
struct BatchState {
    /// The environment every job of the batch runs in.
    env: EnvKey,
    /// The jobs, in submission order.
    jobs: Vec<EpisodeJob>,
    /// Each job's result, `Some` once accepted and never overwritten (a second result is dropped).
    results: Vec<Option<EpisodeResult>>,
    /// Each job's failed attempts so far (missing programs do not count); a retryable failure is re-queued only
    /// while this count, that failure included, stays below the book's `max_attempts`.
    attempts: Vec<u32>,
    /// The worker the job last failed on, which it should not go back to while others can run it.
    avoid: Vec<Option<WorkerNo>>,
    /// How many jobs still lack a result; the batch is done when it reaches 0.
    remaining: usize,
    /// The worker whose result was accepted for each job (so a worker proven faulty has its results redone).
    by: Vec<Option<WorkerNo>>,
    /// Replication state of each job sampled for verification (see [`Check`]).
    check: Vec<Check>,
    /// Why the batch failed, once it has (a job failed for good, or the batch was abandoned): its queued jobs and
    /// leases are gone, later results are dropped, and [`LeaseBook::take`] returns this error.
    failure: Option<EvalError>,
    /// Each job's rare outcome held for confirmation (see [`Rare`]), `None` when there is none.
    rare: Vec<Option<Rare>>,
}

/// A rare outcome of a job — a non-retryable failure, or a return no statistic admits (NaN, ±inf, beyond
/// ±1e100) — held until a second session confirms it (another party's when verification is on; a referee's
/// counts at once): one session's word alone never fails a run or invalidates a policy. Honest runs have few, so
/// confirming them costs little. Cleared by an accepted result.
#[derive(Clone, Debug)]
struct Rare {
    /// The session that reported it.
    worker: WorkerNo,
    /// The party behind that session.
    party: Party,
    /// What it was: only the same kind confirms it.
    kind: RareKind,
}

/// The kinds of [`Rare`] outcome.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum RareKind {
    /// A non-retryable failure.
    Failure,
    /// A return no statistic admits.
    Inadmissible,
}

/// A job handed to one worker, live in [`LeaseBook::leases`] until its result is returned, the worker is
/// revoked, the deadline passes or its batch fails.
struct Lease {
    /// The job leased.
    job: JobRef,
    /// The worker session holding the lease, the only one whose result for it is accepted.
    worker: WorkerNo,
    /// The party behind that session, whose result the job's quorum counts.
    party: Party,
    /// When it was granted: its age is what stall detection measures, and a result's age is how long an episode
    /// took on that worker, queueing there included.
    granted: Instant,
    /// When [`LeaseBook::expire`] re-queues the job if no result came (granted as now plus the lease timeout).
    deadline: Instant,
    /// Granted while no other session could run the job's environment: a rare outcome of this lease is
    /// confirmed by nobody else (unless verification asks for another party).
    alone: bool,
}

/// A job leased to a worker.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) struct Grant {
    /// The lease id the result must quote.
    pub lease_id: u64,
    /// The batch of the job.
    pub batch: BatchId,
    /// The job's index in its batch.
    pub index: usize,
}

/// What became of a returned result.
#[derive(Clone, Debug, PartialEq, Eq)]
pub(crate) enum Completion {
    /// Recorded; `batch_done` when it was the batch's last missing result.
    Accepted {
        /// The batch now has all its results.
        batch_done: bool,
    },
    /// Not a live lease of this worker (late, duplicated or forged): ignored.
    Dropped,
    /// The job failed retryably and goes back to the queue for another attempt, on another worker if one
    /// can run it.
    Retried {
        /// Attempts made so far (the failed one included).
        attempts: u32,
        /// What went wrong, `KIND error: MESSAGE`.
        message: String,
    },
    /// The worker lacks the program: the job goes back to the queue and the program must be sent again.
    MissingProgram {
        /// The program's hash.
        hash: String,
    },
    /// The job failed for good, and with it its batch.
    BatchFailed,
    /// A rare outcome (a non-retryable failure, a return no statistic admits) is held until another session
    /// confirms it: the job went back to the queue.
    Confirming {
        /// What was reported, for the log.
        message: String,
    },
    /// The result is held until another party's confirms it (verification): the job went back to the queue.
    Verifying,
    /// The job's results disagree; it went back to the queue for a referee or a further credential.
    Disputed,
    /// The job's quorum decided and proved sessions wrong: each of `proven` returned a result that a referee or
    /// two distinct credentials contradict. The decided result was accepted; the scheduler quarantines those
    /// sessions and redoes their results ([`LeaseBook::redo`]).
    Faulty {
        /// The sessions proven wrong, each with what differed, for the log.
        proven: Vec<(WorkerNo, String)>,
        /// The batch now has all its results.
        batch_done: bool,
    },
}

/// The table's history counters (the engine's plain data, reported in the workers' gauges).
pub use gprl_engine::eval::LeaseCounts as BookStats;

/// The lease table.
pub(crate) struct LeaseBook {
    /// Most attempts per job before a retryable failure fails its batch (at least 1).
    max_attempts: u32,
    /// Fraction of jobs replicated before their result counts (0: none): see [`quorum`].
    verify_fraction: f64,
    /// The id the next lease gets; starts at 1 and is never reused, so a re-issued job has a new lease id and
    /// the old lease's late result is dropped.
    next_lease: u64,
    /// The id the next submitted batch gets; starts at 1.
    next_batch: BatchId,
    /// Every batch submitted and not yet taken or abandoned, finished and failed ones included.
    batches: HashMap<BatchId, BatchState>,
    /// For each environment, the jobs waiting for a worker: new ones at the back, re-queued ones at the front;
    /// [`LeaseBook::grant`] skips any entry whose batch is gone, failed or already has that result.
    pending: HashMap<EnvKey, VecDeque<JobRef>>,
    /// The live leases by lease id; a result is accepted only for an id found here and held by its sender,
    /// and the lease is removed as soon as that worker returns a result for it.
    leases: HashMap<u64, Lease>,
    /// For each worker, how many of `leases` it holds (entries at 0 are removed): kept with every insertion and
    /// removal of a lease, so a fair share can bound what a worker holds.
    held: HashMap<WorkerNo, usize>,
    /// For each environment, the jobs of unfailed batches still lacking a result (queued or leased): raised by
    /// `submit`, lowered by each accepted result and by a batch's remaining jobs when it fails.
    open: HashMap<EnvKey, usize>,
    /// The history counters.
    stats: BookStats,
    /// For each program hash, how many jobs of the batches held here run it: the programs the coordinator has
    /// and may send, which a worker's list of cached programs is checked against.
    programs: HashMap<String, usize>,
}

/// Whether a session `worker` of `party` can confirm the rare outcome `held` (none held: anything goes): a
/// referee always; with verification on (`verify`) only another party; else another session, or the same one
/// when no other can run the job (`!others_can_run`).
fn confirms(held: Option<&Rare>, worker: WorkerNo, party: &Party, verify: bool, others_can_run: bool) -> bool {
    match held {
        None => true,
        Some(_) if *party == Party::Referee => true,
        Some(r) if verify => r.party != *party,
        Some(r) => r.worker != worker || !others_can_run,
    }
}

/// The error that fails a batch for good because of `job`, after `attempts` attempts.
fn job_failed(job: &EpisodeJob, attempts: u32, message: String) -> EvalError {
    EvalError::JobFailed {
        policy_hash: job.policy.hash().to_string(),
        seed: job.seed,
        attempts,
        message,
    }
}

/// How many queued jobs a worker skips over looking for one it did not fail on.
const MAX_SKIP: usize = 64;

impl LeaseBook {
    /// An empty table; a job is tried at most `max_attempts` times (at least once).
    pub(crate) fn new(max_attempts: u32) -> LeaseBook {
        LeaseBook {
            max_attempts: max_attempts.max(1),
            verify_fraction: 0.0,
            next_lease: 1,
            next_batch: 1,
            batches: HashMap::new(),
            pending: HashMap::new(),
            leases: HashMap::new(),
            held: HashMap::new(),
            open: HashMap::new(),
            stats: BookStats::default(),
            programs: HashMap::new(),
        }
    }

    /// Replicates `fraction` (0 to 1) of the jobs before their results count (see [`quorum`]).
    pub(crate) fn set_verify_fraction(&mut self, fraction: f64) {
        self.verify_fraction = fraction.clamp(0.0, 1.0);
    }

    /// Puts back in the queue every job of an unfinished batch whose accepted result came from `worker`
    /// (proven faulty); returns how many. Results of batches already taken by the evaluator are beyond reach.
    pub(crate) fn redo(&mut self, worker: WorkerNo) -> usize {
        let mut again = Vec::new();
        for (&id, batch) in &mut self.batches {
            if batch.failure.is_some() {
                continue;
            }
            for index in 0..batch.jobs.len() {
                if batch.by[index] == Some(worker) && batch.results[index].is_some() {
                    batch.results[index] = None;
                    batch.by[index] = None;
                    batch.check[index] = Check::default();
                    batch.remaining += 1;
                    again.push((batch.env.clone(), JobRef { batch: id, index }));
                }
            }
        }
        for (env, job) in &again {
            *self.open.entry(env.clone()).or_default() += 1;
            self.requeue(env.clone(), *job);
        }
        again.len()
    }

    /// Leases `worker` holds now.
    pub(crate) fn held_by(&self, worker: WorkerNo) -> usize {
        self.held.get(&worker).copied().unwrap_or(0)
    }

    fn release(&mut self, worker: WorkerNo) {
        if let Some(n) = self.held.get_mut(&worker) {
            *n -= 1;
            if *n == 0 {
                self.held.remove(&worker);
            }
        }
    }

    /// Queues a batch of jobs for `env` and returns its id.
    pub(crate) fn submit(&mut self, env: EnvKey, jobs: Vec<EpisodeJob>) -> BatchId {
        let id = self.next_batch;
        self.next_batch += 1;
        let n = jobs.len();
        for job in &jobs {
            *self.programs.entry(job.policy.hash().to_string()).or_default() += 1;
        }
        let queue = self.pending.entry(env.clone()).or_default();
        queue.extend((0..n).map(|index| JobRef { batch: id, index }));
        *self.open.entry(env.clone()).or_default() += n;
        self.batches.insert(
            id,
            BatchState {
                env,
                jobs,
                results: vec![None; n],
                attempts: vec![0; n],
                avoid: vec![None; n],
                remaining: n,
                by: vec![None; n],
                check: vec![Check::default(); n],
                failure: None,
                rare: vec![None; n],
            },
        );
        self.stats.batches += 1;
        id
    }

    /// The environment and the job of the live lease `lease_id`, if `worker` holds it, and when it was granted.
    pub(crate) fn leased_job(&self, worker: WorkerNo, lease_id: u64) -> Option<(&EnvKey, &EpisodeJob, Instant)> {
        let lease = self.leases.get(&lease_id).filter(|l| l.worker == worker)?;
        let batch = self.batches.get(&lease.job.batch)?;
        Some((&batch.env, batch.jobs.get(lease.job.index)?, lease.granted))
    }

    /// The workers holding a lease granted more than `limit` before `now`, each once, with how old its oldest
    /// lease is.
    pub(crate) fn stalled(&self, now: Instant, limit: Duration) -> Vec<(WorkerNo, Duration)> {
        let mut oldest: HashMap<WorkerNo, Duration> = HashMap::new();
        for lease in self.leases.values() {
            let age = now.saturating_duration_since(lease.granted);
            if age > limit {
                let entry = oldest.entry(lease.worker).or_default();
                *entry = (*entry).max(age);
            }
        }
        let mut out: Vec<_> = oldest.into_iter().collect();
        out.sort_unstable_by_key(|&(worker, _)| worker);
        out
    }

    /// Jobs of `env` not finished yet (queued or leased).
    pub(crate) fn open_jobs(&self, env: &EnvKey) -> usize {
        self.open.get(env).copied().unwrap_or(0)
    }

    /// Jobs of `env` waiting for a worker.
    pub(crate) fn queued(&self, env: &EnvKey) -> usize {
        self.pending.get(env).map_or(0, VecDeque::len)
    }

    /// Jobs waiting for a worker, all environments together.
    pub(crate) fn queued_total(&self) -> usize {
        self.pending.values().map(VecDeque::len).sum()
    }

    /// Leases outstanding.
    pub(crate) fn outstanding(&self) -> usize {
        self.leases.len()
    }

    /// The history counters.
    pub(crate) fn stats(&self) -> BookStats {
        self.stats
    }

    /// Queued jobs of `env` under verification that no party among `parties` can help decide ([`Check::wants`];
    /// `referee`: a referee can run `env`): they wait for another party to connect.
    pub(crate) fn unverifiable(&self, env: &EnvKey, parties: &[Party], referee: bool) -> usize {
        let Some(queue) = self.pending.get(env) else { return 0 };
        queue
            .iter()
            .filter(|j| {
                self.batches.get(&j.batch).is_some_and(|b| {
                    b.failure.is_none()
                        && b.results[j.index].is_none()
                        && !parties.iter().any(|p| {
                            b.check[j.index].wants(p, referee) && confirms(b.rare[j.index].as_ref(), 0, p, true, true)
                        })
                })
            })
            .count()
    }

    /// Leases up to `max` queued jobs of `env` to `worker`, of `party`, from `granted` until `deadline`. Jobs that last failed on
    /// this worker are passed over when `others_can_run` (another worker can run `env`); jobs under verification
    /// whose quorum `party` cannot help ([`Check::wants`]; `referee`: a referee can run `env`) are never leased
    /// to it, so a party alone cannot spin on replicas that do not count.
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn grant(
        &mut self,
        worker: WorkerNo,
        party: &Party,
        env: &EnvKey,
        max: usize,
        (granted, deadline): (Instant, Instant),
        others_can_run: bool,
        referee: bool,
    ) -> Vec<Grant> {
        let mut out = Vec::new();
        let Some(queue) = self.pending.get_mut(env) else {
            return out;
        };
        let mut skipped = Vec::new();
        while out.len() < max {
            let Some(job) = queue.pop_front() else { break };
            let Some(batch) = self.batches.get(&job.batch) else {
                continue;
            };
            if batch.failure.is_some() || batch.results[job.index].is_some() {
                continue;
            }
            let rare = batch.rare[job.index].as_ref();
            if !batch.check[job.index].wants(party, referee)
                || !confirms(rare, worker, party, self.verify_fraction > 0.0, others_can_run)
            {
                // Never this party's, however far the queue is searched: once MAX_SKIP such jobs are passed over,
                // this grant ends (bounded work per grant), and the job keeps its place.
                if skipped.len() < MAX_SKIP {
                    skipped.push(job);
                    continue;
                }
                queue.push_front(job);
                break;
            }
            if others_can_run && batch.avoid[job.index] == Some(worker) && skipped.len() < MAX_SKIP {
                skipped.push(job);
                continue;
            }
            let lease_id = self.next_lease;
            self.next_lease += 1;
            let (party, alone) = (party.clone(), !others_can_run);
            self.leases.insert(
                lease_id,
                Lease {
                    job,
                    worker,
                    party,
                    granted,
                    deadline,
                    alone,
                },
            );
            *self.held.entry(worker).or_default() += 1;
            out.push(Grant {
                lease_id,
                batch: job.batch,
                index: job.index,
            });
        }
        for job in skipped.into_iter().rev() {
            queue.push_front(job);
        }
        out
    }

    /// The job behind a grant.
    pub(crate) fn job(&self, batch: BatchId, index: usize) -> Option<&EpisodeJob> {
        self.batches.get(&batch).and_then(|b| b.jobs.get(index))
    }

    /// Records the outcome of lease `lease_id` returned by `worker`.
    pub(crate) fn complete(
        &mut self,
        worker: WorkerNo,
        lease_id: u64,
        outcome: Result<EpisodeResult, JobFailure>,
    ) -> Completion {
        let Some((job, party, alone)) = self.end_lease(worker, lease_id) else {
            self.stats.dropped += 1;
            return Completion::Dropped;
        };
        match outcome {
            // A replicated job's quorum confirms whatever it returned; others confirm a rare return here.
            Ok(result)
                if !admissible(result.episode_return)
                    && !self.sampled(job)
                    && self.hold_rare(worker, &party, job, alone, RareKind::Inadmissible) =>
            {
                Completion::Confirming {
                    message: format!(
                        "it returned {} in {} steps, a return no statistic admits",
                        result.episode_return, result.steps
                    ),
                }
            }
            Ok(result) => self.returned(worker, &party, job, result),
            Err(failure) if failure.kind == FailureKind::MissingProgram => {
                let hash = self.batches[&job.batch].jobs[job.index].policy.hash().to_string();
                self.requeue_job(job);
                Completion::MissingProgram { hash }
            }
            Err(failure) => self.failed(worker, &party, job, failure, alone),
        }
    }

    /// Whether `job` is replicated for verification.
    fn sampled(&self, job: JobRef) -> bool {
        quorum::sampled(&self.batches[&job.batch].jobs[job.index], self.verify_fraction)
    }

    /// Whether the rare outcome of `kind` that `worker` (of `party`) reported for `job` must wait for
    /// confirmation: true when it is held (recorded unless one of its kind is, and the job re-queued for another
    /// session), false when it is confirmed and counts — a referee reported it, it confirms the same kind of
    /// outcome another session or party reported, or the lease was granted `alone` (no other session could run
    /// it: a lone worker's word is all there is) without verification.
    fn hold_rare(&mut self, worker: WorkerNo, party: &Party, job: JobRef, alone: bool, kind: RareKind) -> bool {
        let verify = self.verify_fraction > 0.0;
        let batch = self.batches.get_mut(&job.batch).expect("end_lease found the batch");
        let confirmed = match &batch.rare[job.index] {
            _ if *party == Party::Referee => true,
            Some(held) if held.kind == kind => confirms(Some(held), worker, party, verify, !alone),
            Some(_) => false,
            None => alone && !verify,
        };
        if confirmed {
            batch.rare[job.index] = None;
            return false;
        }
        if batch.rare[job.index].as_ref().is_none_or(|held| held.kind != kind) {
            batch.rare[job.index] = Some(Rare {
                worker,
                party: party.clone(),
                kind,
            });
        }
        batch.avoid[job.index] = Some(worker);
        self.requeue_job(job);
        true
    }

    /// Removes lease `lease_id` if `worker` holds it and returns its job, if that job still wants a result (its
    /// batch is there, unfailed, and the job has none yet).
    fn end_lease(&mut self, worker: WorkerNo, lease_id: u64) -> Option<(JobRef, Party, bool)> {
        if self.leases.get(&lease_id)?.worker != worker {
            return None;
        }
        let lease = self.leases.remove(&lease_id)?;
        self.release(lease.worker);
        let batch = self.batches.get(&lease.job.batch)?;
        let open = batch.failure.is_none() && batch.results[lease.job.index].is_none();
        open.then_some((lease.job, lease.party, lease.alone))
    }

    /// A result for `job` from `worker`, of `party`: accepted at once, or, for a job sampled for verification,
    /// put to the job's quorum ([`quorum::Check`]) and accepted only once it decides.
    fn returned(&mut self, worker: WorkerNo, party: &Party, job: JobRef, result: EpisodeResult) -> Completion {
        let batch = self.batches.get_mut(&job.batch).expect("end_lease found the batch");
        if !quorum::sampled(&batch.jobs[job.index], self.verify_fraction) {
            return self.accept(worker, job, result, Vec::new());
        }
        match batch.check[job.index].vote(worker, party, &result) {
            Vote::Held { first } => {
                if first {
                    batch.avoid[job.index] = Some(worker);
                    self.stats.verifications += 1;
                }
                self.requeue_job(job);
                Completion::Verifying
            }
            Vote::Disputed { new } => {
                if new {
                    batch.avoid[job.index] = Some(worker);
                    self.stats.mismatches += 1;
                }
                self.requeue_job(job);
                Completion::Disputed
            }
            Vote::Decided { faulty } => {
                let episode = &batch.jobs[job.index];
                let proven = faulty
                    .iter()
                    .map(|(w, wrong)| (*w, quorum::evidence(episode, wrong, &result, party)))
                    .collect();
                self.accept(worker, job, result, proven)
            }
            Vote::Irreproducible(returns) => {
                let attempts = returns.len() as u32;
                let error = job_failed(&batch.jobs[job.index], attempts, quorum::irreproducible(&returns));
                self.fail_batch(job.batch, error);
                Completion::BatchFailed
            }
        }
    }

    /// Stores `result` as `job`'s, returned by `worker`; `proven` are the sessions the decision proved wrong,
    /// with the evidence.
    fn accept(
        &mut self,
        worker: WorkerNo,
        job: JobRef,
        result: EpisodeResult,
        proven: Vec<(WorkerNo, String)>,
    ) -> Completion {
        let batch = self.batches.get_mut(&job.batch).expect("end_lease found the batch");
        batch.results[job.index] = Some(result);
        batch.by[job.index] = Some(worker);
        batch.rare[job.index] = None;
        batch.remaining -= 1;
        self.stats.accepted += 1;
        if let Some(open) = self.open.get_mut(&batch.env) {
            *open = open.saturating_sub(1);
        }
        let batch_done = batch.remaining == 0;
        if proven.is_empty() {
            Completion::Accepted { batch_done }
        } else {
            Completion::Faulty { proven, batch_done }
        }
    }

    /// A failed attempt of `job` on `worker`: re-queued while retryable and attempts remain, else its batch fails.
    fn failed(&mut self, worker: WorkerNo, party: &Party, job: JobRef, failure: JobFailure, alone: bool) -> Completion {
        self.stats.failed_jobs += 1;
        let batch = self.batches.get_mut(&job.batch).expect("end_lease found the batch");
        batch.attempts[job.index] += 1;
        let attempts = batch.attempts[job.index];
        let message = format!("{} error: {}", failure.kind.as_str(), failure.message);
        if failure.retryable && attempts < self.max_attempts {
            batch.avoid[job.index] = Some(worker);
            self.requeue_job(job);
            self.stats.retried += 1;
            return Completion::Retried { attempts, message };
        }
        if !failure.retryable && self.hold_rare(worker, party, job, alone, RareKind::Failure) {
            return Completion::Confirming { message };
        }
        let batch = self.batches.get_mut(&job.batch).expect("end_lease found the batch");
        let error = job_failed(&batch.jobs[job.index], attempts, message);
        self.fail_batch(job.batch, error);
        Completion::BatchFailed
    }

    /// Puts `job` back at the front of its environment's queue.
    fn requeue_job(&mut self, job: JobRef) {
        let env = self.batches[&job.batch].env.clone();
        self.requeue(env, job);
    }

    fn requeue(&mut self, env: EnvKey, job: JobRef) {
        self.pending.entry(env).or_default().push_front(job);
        self.stats.requeued += 1;
    }

    /// Puts every lease of `worker` back in the queue (the worker is gone); returns how many.
    pub(crate) fn revoke(&mut self, worker: WorkerNo) -> usize {
        let ids: Vec<u64> = self
            .leases
            .iter()
            .filter(|(_, l)| l.worker == worker)
            .map(|(&id, _)| id)
            .collect();
        self.requeue_leases(&ids)
    }

    /// Puts every lease whose deadline has passed back in the queue; returns how many.
    pub(crate) fn expire(&mut self, now: Instant) -> usize {
        let ids: Vec<u64> = self
            .leases
            .iter()
            .filter(|(_, l)| l.deadline <= now)
            .map(|(&id, _)| id)
            .collect();
        self.requeue_leases(&ids)
    }

    fn requeue_leases(&mut self, ids: &[u64]) -> usize {
        // Lowest lease first, each pushed to the front: the queue then starts with the highest, and the
        // order among re-queued jobs does not matter for results (each is stored at its own index).
        let mut n = 0;
        let mut sorted = ids.to_vec();
        sorted.sort_unstable();
        for id in sorted {
            let Some(lease) = self.leases.remove(&id) else { continue };
            self.release(lease.worker);
            if let Some(batch) = self.batches.get(&lease.job.batch)
                && batch.failure.is_none()
                && batch.results[lease.job.index].is_none()
            {
                let env = batch.env.clone();
                self.requeue(env, lease.job);
                n += 1;
            }
        }
        n
    }

    /// True when `batch` has all its results or has failed (or is unknown).
    pub(crate) fn is_finished(&self, batch: BatchId) -> bool {
        self.batches
            .get(&batch)
            .is_none_or(|b| b.remaining == 0 || b.failure.is_some())
    }

    /// The environment of a batch.
    pub(crate) fn batch_env(&self, batch: BatchId) -> Option<&EnvKey> {
        self.batches.get(&batch).map(|b| &b.env)
    }

    /// Removes a finished batch and returns its results in job order, or its failure. `None` while running.
    pub(crate) fn take(&mut self, batch: BatchId) -> Option<Result<Vec<EpisodeResult>, EvalError>> {
        if !self.is_finished(batch) {
            return None;
        }
        let state = self.remove_batch(batch)?;
        if let Some(e) = state.failure {
            return Some(Err(e));
        }
        Some(Ok(state
            .results
            .into_iter()
            .map(|r| r.expect("remaining == 0 means every result is set"))
            .collect()))
    }

    /// Removes batch `id` and forgets its programs.
    fn remove_batch(&mut self, id: BatchId) -> Option<BatchState> {
        let state = self.batches.remove(&id)?;
        for job in &state.jobs {
            if let Some(n) = self.programs.get_mut(job.policy.hash()) {
                *n -= 1;
                if *n == 0 {
                    self.programs.remove(job.policy.hash());
                }
            }
        }
        Some(state)
    }

    /// Whether a job held here runs the program with this hash (one the coordinator has and may send).
    pub(crate) fn knows_program(&self, hash: &str) -> bool {
        self.programs.contains_key(hash)
    }

    /// Fails a batch: its queued jobs are dropped and its leases revoked (their results will be ignored).
    pub(crate) fn fail_batch(&mut self, batch_id: BatchId, error: EvalError) {
        let Some(batch) = self.batches.get_mut(&batch_id) else {
            return;
        };
        if batch.failure.is_some() {
            return;
        }
        batch.failure = Some(error);
        let incomplete = batch.remaining;
        let env = batch.env.clone();
        if let Some(open) = self.open.get_mut(&env) {
            *open = open.saturating_sub(incomplete);
        }
        if let Some(queue) = self.pending.get_mut(&env) {
            queue.retain(|j| j.batch != batch_id);
        }
        let gone: Vec<WorkerNo> = self
            .leases
            .values()
            .filter(|l| l.job.batch == batch_id)
            .map(|l| l.worker)
            .collect();
        for w in gone {
            self.release(w);
        }
        self.leases.retain(|_, l| l.job.batch != batch_id);
    }

    /// Removes a batch whatever its state (the evaluator gave up on it).
    pub(crate) fn abandon(&mut self, batch_id: BatchId) {
        self.fail_batch(batch_id, EvalError::Interrupted("batch abandoned".into()));
        self.remove_batch(batch_id);
    }
}

#[cfg(test)]
mod tests {
    use std::sync::Arc;

    use super::*;
    use gprl_engine::eval::PolicyCode;

    fn key() -> EnvKey {
        EnvKey {
            id: "CartPole-v1".into(),
            implementation: "gprl-native".into(),
            version: "1".into(),
        }
    }

    fn jobs(n: usize) -> Vec<EpisodeJob> {
        let policy = Arc::new(PolicyCode::new(vec![1, 2, 3]));
        (0..n)
            .map(|i| EpisodeJob {
                policy: Arc::clone(&policy),
                seed: i as u64,
                descriptor_indices: vec![],
            })
            .collect()
    }

    fn result(v: f64) -> Result<EpisodeResult, JobFailure> {
        Ok(EpisodeResult {
            episode_return: v,
            steps: 1,
            descriptor: vec![],
        })
    }

    fn failure(retryable: bool) -> Result<EpisodeResult, JobFailure> {
        Err(JobFailure {
            kind: FailureKind::Env,
            message: "simulator crashed".into(),
            retryable,
        })
    }

    /// Worker `n`'s party: a credential of its own.
    fn party(n: WorkerNo) -> Party {
        Party::Named(format!("worker-{n}"))
    }

    fn later() -> Instant {
        Instant::now() + Duration::from_secs(60)
    }

    #[test]
    fn results_come_back_in_job_order_whoever_runs_them() {
        let mut book = LeaseBook::new(3);
        let b = book.submit(key(), jobs(4));
        let g1 = book.grant(1, &party(1), &key(), 2, (Instant::now(), later()), true, false);
        let g2 = book.grant(2, &party(2), &key(), 10, (Instant::now(), later()), true, false);
        assert_eq!((g1.len(), g2.len()), (2, 2));
        // Worker 2 finishes first, in reverse order.
        for g in g2.iter().rev().chain(g1.iter()) {
            let w = if g1.contains(g) { 1 } else { 2 };
            book.complete(w, g.lease_id, result(g.index as f64));
        }
        let out = book.take(b).expect("finished").expect("ok");
        let returns: Vec<f64> = out.iter().map(|r| r.episode_return).collect();
        assert_eq!(returns, vec![0.0, 1.0, 2.0, 3.0]);
        assert_eq!(book.stats().accepted, 4);
    }

    #[test]
    fn a_lost_workers_leases_are_requeued_and_its_late_results_dropped() {
        let mut book = LeaseBook::new(3);
        let b = book.submit(key(), jobs(2));
        let lost = book.grant(1, &party(1), &key(), 2, (Instant::now(), later()), true, false);
        assert_eq!(book.revoke(1), 2);
        assert_eq!(book.queued(&key()), 2);
        let again = book.grant(2, &party(2), &key(), 2, (Instant::now(), later()), true, false);
        // The lost worker's late results, and a duplicate, are all dropped.
        for g in &lost {
            assert_eq!(book.complete(1, g.lease_id, result(99.0)), Completion::Dropped);
        }
        for g in &again {
            assert!(matches!(
                book.complete(2, g.lease_id, result(1.0)),
                Completion::Accepted { .. }
            ));
            assert_eq!(book.complete(2, g.lease_id, result(5.0)), Completion::Dropped);
        }
        let out = book.take(b).expect("finished").expect("ok");
        assert!(out.iter().all(|r| r.episode_return == 1.0));
        let stats = book.stats();
        assert_eq!((stats.accepted, stats.requeued, stats.dropped), (2, 2, 4));
    }

    fn returned(v: f64) -> Result<EpisodeResult, JobFailure> {
        Ok(EpisodeResult {
            episode_return: v,
            steps: 3,
            descriptor: vec![],
        })
    }

    #[test]
    fn a_verified_result_counts_once_two_workers_agree_and_a_third_settles_a_dispute() {
        let mut book = LeaseBook::new(3);
        book.set_verify_fraction(1.0);
        let b = book.submit(key(), jobs(2));
        // Job 0: workers 1 and 2 agree.
        let g = book.grant(1, &party(1), &key(), 1, (Instant::now(), later()), true, false)[0];
        assert_eq!(book.complete(1, g.lease_id, returned(5.0)), Completion::Verifying);
        // Worker 1 is passed over for the replica while another worker exists.
        let r = book.grant(2, &party(2), &key(), 2, (Instant::now(), later()), true, false);
        let replica = r.iter().find(|x| x.index == g.index).expect("the replica is queued");
        assert_eq!(
            book.complete(2, replica.lease_id, returned(5.0)),
            Completion::Accepted { batch_done: false }
        );
        // Job 1: worker 2 lies (7.0), worker 1 says 6.0, worker 3 settles it for worker 1.
        let other = r.iter().find(|x| x.index != g.index).expect("job 1");
        assert_eq!(book.complete(2, other.lease_id, returned(7.0)), Completion::Verifying);
        let again = book.grant(1, &party(1), &key(), 1, (Instant::now(), later()), true, false)[0];
        assert_eq!(book.complete(1, again.lease_id, returned(6.0)), Completion::Disputed);
        let third = book.grant(3, &party(3), &key(), 1, (Instant::now(), later()), true, false)[0];
        match book.complete(3, third.lease_id, returned(6.0)) {
            Completion::Faulty { proven, batch_done } => {
                assert!(batch_done);
                let [(faulty, evidence)] = &proven[..] else {
                    panic!("{proven:?}")
                };
                assert_eq!(*faulty, 2);
                assert!(
                    evidence.contains("returned 7 in 3 steps, two workers of distinct credentials 6"),
                    "{evidence}"
                );
            }
            other => panic!("{other:?}"),
        }
        // The liar's accepted result (job 0's replica) is redone.
        assert_eq!(book.redo(2), 1);
        assert_eq!(book.queued(&key()), 1);
        let redo = book.grant(3, &party(3), &key(), 1, (Instant::now(), later()), true, false)[0];
        assert_eq!(book.complete(3, redo.lease_id, returned(5.0)), Completion::Verifying);
        let last = book.grant(1, &party(1), &key(), 1, (Instant::now(), later()), true, false)[0];
        book.complete(1, last.lease_id, returned(5.0));
        let results = book.take(b).expect("done").expect("ok");
        let means: Vec<f64> = results.iter().map(|r| r.episode_return).collect();
        assert_eq!(means, vec![5.0, 6.0]);
        assert_eq!((book.stats().verifications, book.stats().mismatches), (3, 1));
    }

    #[test]
    fn a_party_is_never_leased_a_replica_it_cannot_confirm_and_the_referee_decides() {
        let mut book = LeaseBook::new(3);
        book.set_verify_fraction(1.0);
        let b = book.submit(key(), jobs(1));
        // Two sessions without a credential are one party: the second is not given the first one's replica, on
        // any number of asks, while a referee exists or not.
        let g = book.grant(1, &Party::Anonymous, &key(), 1, (Instant::now(), later()), true, true)[0];
        assert_eq!(book.complete(1, g.lease_id, returned(9.0)), Completion::Verifying);
        for referee in [false, true] {
            for _ in 0..3 {
                assert!(
                    book.grant(
                        2,
                        &Party::Anonymous,
                        &key(),
                        8,
                        (Instant::now(), later()),
                        true,
                        referee
                    )
                    .is_empty()
                );
            }
        }
        assert_eq!(book.unverifiable(&key(), &[Party::Anonymous], false), 1);
        assert_eq!(book.unverifiable(&key(), &[Party::Anonymous, Party::Referee], true), 0);
        assert_eq!(book.stats().verifications, 1);
        // The referee runs it and contradicts the first session, which is proven wrong.
        let r = book.grant(3, &Party::Referee, &key(), 8, (Instant::now(), later()), true, true);
        assert_eq!(r.len(), 1);
        match book.complete(3, r[0].lease_id, returned(5.0)) {
            Completion::Faulty { proven, batch_done } => {
                assert!(batch_done);
                assert_eq!(proven.len(), 1);
                assert_eq!(proven[0].0, 1);
                assert!(proven[0].1.contains("a trusted referee 5"), "{}", proven[0].1);
            }
            other => panic!("{other:?}"),
        }
        let results = book.take(b).expect("done").expect("ok");
        assert_eq!(results[0].episode_return, 5.0);
    }

    #[test]
    fn three_different_results_fail_the_batch_naming_the_episode() {
        let mut book = LeaseBook::new(3);
        book.set_verify_fraction(1.0);
        let b = book.submit(key(), jobs(1));
        for (worker, v, want) in [
            (1, 1.0, Completion::Verifying),
            (2, 2.0, Completion::Disputed),
            (3, 3.0, Completion::BatchFailed),
        ] {
            let g = book.grant(
                worker,
                &party(worker),
                &key(),
                1,
                (Instant::now(), later()),
                true,
                false,
            )[0];
            assert_eq!(book.complete(worker, g.lease_id, returned(v)), want);
        }
        let err = book.take(b).expect("done").expect_err("failed").to_string();
        assert!(err.contains("not reproducible"), "{err}");
    }

    #[test]
    fn a_worker_stalls_by_the_age_of_its_oldest_lease() {
        let mut book = LeaseBook::new(3);
        book.submit(key(), jobs(3));
        let t0 = Instant::now();
        let limit = Duration::from_secs(10);
        book.grant(1, &party(1), &key(), 2, (t0, later()), true, false);
        book.grant(
            2,
            &party(2),
            &key(),
            1,
            (t0 + Duration::from_secs(5), later()),
            true,
            false,
        );
        assert!(book.stalled(t0 + limit, limit).is_empty());
        assert_eq!(
            book.stalled(t0 + Duration::from_secs(12), limit),
            vec![(1, Duration::from_secs(12))]
        );
        let both = book.stalled(t0 + Duration::from_secs(16), limit);
        assert_eq!(both.iter().map(|&(w, _)| w).collect::<Vec<_>>(), vec![1, 2]);
    }

    #[test]
    fn the_book_knows_the_programs_of_the_batches_it_holds_and_forgets_them_with_the_batch() {
        let mut book = LeaseBook::new(3);
        let hash = jobs(1)[0].policy.hash().to_string();
        assert!(!book.knows_program(&hash));
        let a = book.submit(key(), jobs(2));
        let b = book.submit(key(), jobs(1));
        assert!(book.knows_program(&hash) && !book.knows_program("made-up"));
        book.abandon(a);
        assert!(book.knows_program(&hash), "batch b still runs it");
        let g = book.grant(1, &party(1), &key(), 1, (Instant::now(), later()), true, false)[0];
        book.complete(1, g.lease_id, result(1.0));
        book.take(b).expect("done").expect("ok");
        assert!(!book.knows_program(&hash));
    }

    #[test]
    fn expired_leases_are_requeued() {
        let mut book = LeaseBook::new(3);
        book.submit(key(), jobs(1));
        let now = Instant::now();
        book.grant(1, &party(1), &key(), 1, (now, now), true, false);
        assert_eq!(book.expire(now - Duration::from_secs(1)), 0);
        assert_eq!(book.expire(now), 1);
        assert_eq!(book.queued(&key()), 1);
    }

    #[test]
    fn retryable_failures_go_elsewhere_then_fail_the_batch_after_max_attempts() {
        let mut book = LeaseBook::new(2);
        let b = book.submit(key(), jobs(2));
        let g = book.grant(1, &party(1), &key(), 1, (Instant::now(), later()), true, false)[0];
        assert_eq!(
            book.complete(1, g.lease_id, failure(true)),
            Completion::Retried {
                attempts: 1,
                message: "env error: simulator crashed".into()
            }
        );
        assert_eq!((book.stats().retried, book.stats().failed_jobs), (1, 1));
        // Worker 1 is passed over for the job it failed, while another worker exists.
        let other = book.grant(1, &party(1), &key(), 1, (Instant::now(), later()), true, false)[0];
        assert_ne!(other.index, g.index);
        let retry = book.grant(2, &party(2), &key(), 1, (Instant::now(), later()), true, false)[0];
        assert_eq!(retry.index, g.index);
        assert_eq!(book.complete(2, retry.lease_id, failure(true)), Completion::BatchFailed);
        // The other lease is revoked with the batch: its result is dropped.
        assert_eq!(book.complete(1, other.lease_id, result(1.0)), Completion::Dropped);
        match book.take(b) {
            Some(Err(EvalError::JobFailed {
                attempts,
                message,
                seed,
                ..
            })) => {
                assert_eq!((attempts, seed), (2, g.index as u64));
                assert!(message.contains("simulator crashed"), "{message}");
            }
            other => panic!("expected a failed batch, got {other:?}"),
        }
        assert_eq!(book.open_jobs(&key()), 0);
        // The last failure failed the batch: it was not retried.
        assert_eq!((book.stats().retried, book.stats().failed_jobs), (1, 2));
    }

    #[test]
    fn non_retryable_failures_fail_at_once_and_missing_programs_do_not_count() {
        let mut book = LeaseBook::new(5);
        let b = book.submit(key(), jobs(1));
        let g = book.grant(1, &party(1), &key(), 1, (Instant::now(), later()), false, false)[0];
        let missing = Err(JobFailure {
            kind: FailureKind::MissingProgram,
            message: "gone".into(),
            retryable: true,
        });
        assert!(matches!(
            book.complete(1, g.lease_id, missing),
            Completion::MissingProgram { .. }
        ));
        let g = book.grant(1, &party(1), &key(), 1, (Instant::now(), later()), false, false)[0];
        assert_eq!(book.complete(1, g.lease_id, failure(false)), Completion::BatchFailed);
        assert!(matches!(
            book.take(b),
            Some(Err(EvalError::JobFailed { attempts: 1, .. }))
        ));
    }

    #[test]
    fn a_rare_outcome_of_one_session_runs_again_elsewhere_and_a_result_there_counts() {
        let mut book = LeaseBook::new(3);
        let b = book.submit(key(), jobs(2));
        let anon = Party::Anonymous;
        let g = book.grant(1, &anon, &key(), 2, (Instant::now(), later()), true, false);
        // A non-retryable error and a NaN return from one session: neither counts yet.
        assert!(matches!(
            book.complete(1, g[0].lease_id, failure(false)),
            Completion::Confirming { .. }
        ));
        assert!(matches!(
            book.complete(1, g[1].lease_id, returned(f64::NAN)),
            Completion::Confirming { .. }
        ));
        assert!(!book.is_finished(b));
        // They are not given back to the session that reported them while another can run them.
        assert!(
            book.grant(1, &anon, &key(), 2, (Instant::now(), later()), true, false)
                .is_empty()
        );
        let again = book.grant(2, &anon, &key(), 2, (Instant::now(), later()), true, false);
        assert_eq!(again.len(), 2);
        for g in &again {
            assert!(matches!(
                book.complete(2, g.lease_id, returned(4.0)),
                Completion::Accepted { .. }
            ));
        }
        let out = book.take(b).expect("done").expect("ok");
        assert!(out.iter().all(|r| r.episode_return == 4.0));
    }

    #[test]
    fn a_confirmed_rare_outcome_counts_and_a_lone_session_or_a_referee_is_believed_at_once() {
        let mut book = LeaseBook::new(3);
        let anon = Party::Anonymous;
        // A second session confirms: the error fails the batch, the NaN return is the policy's result.
        let failing = book.submit(key(), jobs(1));
        let g = book.grant(1, &anon, &key(), 1, (Instant::now(), later()), true, false)[0];
        assert!(matches!(
            book.complete(1, g.lease_id, failure(false)),
            Completion::Confirming { .. }
        ));
        let g = book.grant(2, &anon, &key(), 1, (Instant::now(), later()), true, false)[0];
        assert_eq!(book.complete(2, g.lease_id, failure(false)), Completion::BatchFailed);
        assert!(matches!(
            book.take(failing),
            Some(Err(EvalError::JobFailed { attempts: 2, .. }))
        ));
        let nan = book.submit(key(), jobs(1));
        let g = book.grant(1, &anon, &key(), 1, (Instant::now(), later()), true, false)[0];
        assert!(matches!(
            book.complete(1, g.lease_id, returned(f64::NAN)),
            Completion::Confirming { .. }
        ));
        let g = book.grant(2, &anon, &key(), 1, (Instant::now(), later()), true, false)[0];
        assert!(matches!(
            book.complete(2, g.lease_id, returned(f64::NAN)),
            Completion::Accepted { .. }
        ));
        assert!(book.take(nan).expect("done").expect("ok")[0].episode_return.is_nan());
        // No other session can run it, or a referee reports it: believed at once.
        for (party, others) in [(anon.clone(), false), (Party::Referee, true)] {
            let b = book.submit(key(), jobs(1));
            let g = book.grant(1, &party, &key(), 1, (Instant::now(), later()), others, false)[0];
            assert_eq!(book.complete(1, g.lease_id, failure(false)), Completion::BatchFailed);
            assert!(book.take(b).expect("done").is_err());
        }
    }

    #[test]
    fn with_verification_a_rare_outcome_needs_another_party() {
        let mut book = LeaseBook::new(3);
        book.set_verify_fraction(1.0);
        let b = book.submit(key(), jobs(1));
        let g = book.grant(1, &Party::Anonymous, &key(), 1, (Instant::now(), later()), true, false)[0];
        assert!(matches!(
            book.complete(1, g.lease_id, failure(false)),
            Completion::Confirming { .. }
        ));
        // Another session without a credential is the same party: it is not given the job.
        assert!(
            book.grant(2, &Party::Anonymous, &key(), 1, (Instant::now(), later()), true, false)
                .is_empty()
        );
        assert_eq!(book.unverifiable(&key(), &[Party::Anonymous], false), 1);
        let g = book.grant(3, &party(3), &key(), 1, (Instant::now(), later()), true, false)[0];
        assert_eq!(book.complete(3, g.lease_id, failure(false)), Completion::BatchFailed);
        assert!(book.take(b).expect("done").is_err());
    }

    #[test]
    fn a_worker_cannot_complete_another_workers_lease() {
        let mut book = LeaseBook::new(1);
        book.submit(key(), jobs(1));
        let g = book.grant(1, &party(1), &key(), 1, (Instant::now(), later()), true, false)[0];
        assert_eq!(book.complete(2, g.lease_id, result(1.0)), Completion::Dropped);
        assert!(matches!(
            book.complete(1, g.lease_id, result(1.0)),
            Completion::Accepted { batch_done: true }
        ));
    }
}
