//! The embedded evaluator: native workers as a pool of OS threads inside the coordinator process (no async
//! runtime). Each thread runs jobs with its own [`JobRunner`] (the simulation core's one job runner, also
//! behind the coordinator's local slots and remote workers), which keeps the thread's environment instance
//! and VMs; a policy is decoded and validated once, in its shared [`gprl_core::PolicyCode`]. Threads take
//! jobs one at a time from a shared counter; every result is stored at its job's index, so the batch's
//! results are the same whatever the number of threads.
//!
//! Batches pipeline: [`Evaluator::submit`] hands a batch to the helper threads, which work through their
//! batches in order, and returns at once; [`Evaluator::wait`] has the calling thread run what is left of it and
//! collect the helpers' reports (keeping reports of later batches for their own wait). `evaluate` is the two in
//! a row, as before.

use std::collections::BTreeMap;
use std::panic::AssertUnwindSafe;
use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};
use std::sync::mpsc::{Receiver, RecvError, Sender, TryRecvError, channel};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use gprl_core::envs::EnvSpec;
use gprl_core::{Catalog, EnvKey, FailureKind, JobRunner};

use gprl_engine::eval::{EpisodeJob, EpisodeResult, EvalError, Evaluator, Occupancy, Ticket};

/// One batch shared by all threads.
struct Batch {
    /// Sequence number of the batch.
    seq: u64,
    /// The environment every job runs in.
    env: EnvSpec,
    /// Its key, as the job runner takes it.
    key: EnvKey,
    /// The jobs, in order.
    jobs: Vec<EpisodeJob>,
    /// Index of the next job to take.
    next: AtomicUsize,
    /// Set when a job failed, so the others stop early.
    failed: AtomicBool,
}

/// What a thread sends back: (job index, result) for each job it ran.
type Finished = Vec<(usize, Result<EpisodeResult, EvalError>)>;

/// A helper's report: the batch's sequence number (stale reports of an abandoned batch are skipped) and
/// its finished jobs.
type Report = (u64, Finished);

/// How long a thread polls a channel before it blocks on it. UCB rounds are batches of a few short episodes
/// (16 CartPole episodes take ~0.3 ms), thousands of them per run, and waking a blocked thread costs tens of
/// microseconds on a virtual machine each time, on both sides of a batch; polling for a while first keeps
/// the next batch (or the helpers' last results) from waiting for the scheduler. Longer gaps, such as the
/// selection between generations, end in a normal blocking wait, so an idle pool does not burn a core.
const SPIN_BEFORE_BLOCKING: Duration = Duration::from_micros(200);

/// `rx.recv()`, but polling for [`SPIN_BEFORE_BLOCKING`] first.
fn recv_spinning<T>(rx: &Receiver<T>) -> Result<T, RecvError> {
    let start = Instant::now();
    loop {
        // Checking the clock every few dozen polls keeps the loop cheap without overshooting the spin.
        for _ in 0..64 {
            match rx.try_recv() {
                Ok(value) => return Ok(value),
                Err(TryRecvError::Disconnected) => return Err(RecvError),
                Err(TryRecvError::Empty) => std::hint::spin_loop(),
            }
        }
        if start.elapsed() >= SPIN_BEFORE_BLOCKING {
            return rx.recv();
        }
    }
}

/// A thread's state between batches: its job runner, over the native environments.
struct WorkerState {
    /// Runs this thread's jobs, keeping its environment instance and VMs.
    runner: JobRunner,
}

impl WorkerState {
    /// A fresh state (no environment instance, no VMs yet).
    fn new(catalog: &Arc<Catalog>) -> WorkerState {
        WorkerState {
            runner: JobRunner::new(Arc::clone(catalog)),
        }
    }

    /// Runs this thread's share of `batch`.
    fn run(&mut self, batch: &Batch) -> Finished {
        let mut done = Vec::new();
        loop {
            if batch.failed.load(Ordering::Relaxed) {
                break;
            }
            let i = batch.next.fetch_add(1, Ordering::Relaxed);
            let Some(job) = batch.jobs.get(i) else { break };
            let result = self.run_job(batch, job);
            if result.is_err() {
                batch.failed.store(true, Ordering::Relaxed);
            }
            done.push((i, result));
        }
        done
    }

    /// Runs one job.
    fn run_job(&mut self, batch: &Batch, job: &EpisodeJob) -> Result<EpisodeResult, EvalError> {
        self.runner
            .run(&job.policy, &batch.key, job.seed, &job.descriptor_indices)
            .map_err(|f| match f.kind {
                FailureKind::Env => EvalError::Environment {
                    env: batch.env.id.clone(),
                    message: f.message,
                },
                _ => EvalError::JobFailed {
                    policy_hash: job.policy.hash().to_string(),
                    seed: job.seed,
                    attempts: 1,
                    message: f.message,
                },
            })
    }
}

/// The caller's side of the pool, behind one lock.
struct Inline {
    /// The calling thread's state (its job runner).
    state: WorkerState,
    /// The last batch sequence number handed out.
    seq: u64,
    /// Batches submitted and not yet waited for, by sequence number: the helpers work through them in order
    /// while the caller does other things (the pipelined bandit chooses its next rounds).
    open: BTreeMap<u64, Open>,
}

/// A submitted batch and the helper reports that arrived for it so far.
struct Open {
    /// The batch.
    batch: Arc<Batch>,
    /// How many helper threads it was sent to (each reports once).
    helpers: usize,
    /// The reports received, the caller's own added when it is waited for.
    finished: Vec<Finished>,
}

/// A pool of native evaluation threads. The calling thread simulates too, so `threads` counts it: a pool
/// of 2 is the caller plus one helper thread.
pub struct EmbeddedEvaluator {
    /// One sender per helper thread (empty with 1 thread).
    senders: Vec<Sender<Arc<Batch>>>,
    /// Where the helper threads report their finished jobs; locked for a whole batch, so batches from
    /// several callers never interleave.
    done: Mutex<Receiver<Report>>,
    /// The helper threads, joined on drop.
    handles: Vec<JoinHandle<()>>,
    /// The calling thread's job runner, the last batch sequence number, and the batches submitted but not yet
    /// waited for.
    inline: Mutex<Inline>,
    /// The environments the threads can make (the native registry, or what [`EmbeddedEvaluator::with_catalog`] got).
    catalog: Arc<Catalog>,
    /// Number of threads simulating, the caller included.
    threads: usize,
    /// Nanoseconds all threads spent running their shares of batches (for [`Evaluator::occupancy`]); two clock
    /// reads per thread and batch, never per episode.
    busy_nanos: Arc<AtomicU64>,
    /// When the pool started.
    started: Instant,
}

/// Runs `f`, adding the time it took to `busy` (in nanoseconds).
fn timed<T>(busy: &AtomicU64, f: impl FnOnce() -> T) -> T {
    let t0 = Instant::now();
    let out = f();
    busy.fetch_add(
        t0.elapsed().as_nanos().try_into().unwrap_or(u64::MAX),
        Ordering::Relaxed,
    );
    out
}

impl EmbeddedEvaluator {
    /// A pool of `threads` simulating threads (at least 1), the calling thread included.
    pub fn new(threads: usize) -> EmbeddedEvaluator {
        EmbeddedEvaluator::with_catalog(threads, Catalog::native())
    }

    /// As [`EmbeddedEvaluator::new`], running the environments of `catalog` (e.g. the native ones plus the
    /// test environments of [`gprl_core::test_envs::catalog`], for tests of the engine).
    pub fn with_catalog(threads: usize, catalog: Catalog) -> EmbeddedEvaluator {
        let threads = threads.max(1);
        let catalog = Arc::new(catalog);
        let (done_tx, done_rx) = channel::<Report>();
        let mut senders = Vec::new();
        let mut handles = Vec::new();
        let busy_nanos = Arc::new(AtomicU64::new(0));
        for t in 1..threads {
            let (tx, rx) = channel::<Arc<Batch>>();
            let done_tx = done_tx.clone();
            let catalog = Arc::clone(&catalog);
            let busy = Arc::clone(&busy_nanos);
            let handle = std::thread::Builder::new()
                .name(format!("gprl-eval-{t}"))
                .spawn(move || {
                    let mut state = WorkerState::new(&catalog);
                    while let Ok(batch) = recv_spinning(&rx) {
                        // A panic must not leave the caller waiting for this thread forever.
                        let finished = timed(&busy, || {
                            std::panic::catch_unwind(AssertUnwindSafe(|| state.run(&batch)))
                        })
                        .unwrap_or_else(|_| {
                            state = WorkerState::new(&catalog);
                            batch.failed.store(true, Ordering::Relaxed);
                            vec![(0, Err(EvalError::Interrupted("an evaluation thread panicked".into())))]
                        });
                        if done_tx.send((batch.seq, finished)).is_err() {
                            break;
                        }
                    }
                })
                .expect("spawning an evaluation thread");
            senders.push(tx);
            handles.push(handle);
        }
        EmbeddedEvaluator {
            senders,
            done: Mutex::new(done_rx),
            handles,
            inline: Mutex::new(Inline {
                state: WorkerState::new(&catalog),
                seq: 0,
                open: BTreeMap::new(),
            }),
            catalog,
            threads,
            busy_nanos,
            started: Instant::now(),
        }
    }

    /// The number of available cores (the default thread count).
    pub(crate) fn default_threads() -> usize {
        std::thread::available_parallelism().map_or(1, |n| n.get())
    }
}

impl Evaluator for EmbeddedEvaluator {
    fn evaluate(&self, env: &EnvSpec, jobs: &[EpisodeJob]) -> Result<Vec<EpisodeResult>, EvalError> {
        let ticket = self.submit(env, jobs.to_vec())?;
        self.wait(ticket)
    }

    /// Hands the batch to the helper threads (which start at once) and returns; the calling thread joins in
    /// when it waits for the ticket.
    fn submit(&self, env: &EnvSpec, jobs: Vec<EpisodeJob>) -> Result<Ticket, EvalError> {
        let poisoned = || EvalError::Interrupted("an evaluation thread panicked".into());
        let key = EnvKey::of(env);
        // The catalog's spec must be the batch's in full, not only in its key (a spec from another build).
        match self.catalog.spec(&key) {
            Some(native) if native == env => {}
            Some(native) => {
                return Err(EvalError::Environment {
                    env: env.id.clone(),
                    message: format!("the native environment is {native} but the batch asks for {env}"),
                });
            }
            None => {
                return Err(EvalError::Environment {
                    env: env.id.clone(),
                    message: format!("{env} is not one of gprl's native environments"),
                });
            }
        }
        let mut inline = self.inline.lock().map_err(|_| poisoned())?;
        inline.seq += 1;
        let seq = inline.seq;
        // Helpers only for batches with work to share: a one-job batch runs on the caller alone.
        let helpers = self.senders.len().min(jobs.len().saturating_sub(1));
        let batch = Arc::new(Batch {
            seq,
            env: env.clone(),
            key,
            jobs,
            next: AtomicUsize::new(0),
            failed: AtomicBool::new(false),
        });
        for tx in &self.senders[..helpers] {
            tx.send(batch.clone())
                .map_err(|_| EvalError::Interrupted("an evaluation thread has stopped".into()))?;
        }
        inline.open.insert(
            seq,
            Open {
                batch,
                helpers,
                finished: Vec::with_capacity(helpers + 1),
            },
        );
        Ok(Ticket::running(seq))
    }

    /// Runs what is left of the batch on the calling thread, then collects the helpers' reports.
    fn wait(&self, ticket: Ticket) -> Result<Vec<EpisodeResult>, EvalError> {
        let seq = match ticket.into_state() {
            Ok(outcome) => return outcome,
            Err(seq) => seq,
        };
        let poisoned = || EvalError::Interrupted("an evaluation thread panicked".into());
        let done = self.done.lock().map_err(|_| poisoned())?;
        let mut inline = self.inline.lock().map_err(|_| poisoned())?;
        let Some(mut open) = inline.open.remove(&seq) else {
            return Err(EvalError::Interrupted(format!(
                "batch {seq} is not waiting to be collected"
            )));
        };
        // Tickets are waited for in order: an older batch still open was abandoned (its caller stopped on an
        // error); its late reports are dropped.
        inline.open.retain(|&s, _| s > seq);
        let own = timed(&self.busy_nanos, || inline.state.run(&open.batch));
        open.finished.push(own);
        while open.finished.len() <= open.helpers {
            let (from, jobs) =
                recv_spinning(&done).map_err(|_| EvalError::Interrupted("an evaluation thread has stopped".into()))?;
            if from == seq {
                open.finished.push(jobs);
            } else if let Some(other) = inline.open.get_mut(&from) {
                other.finished.push(jobs);
            }
        }
        let n = open.batch.jobs.len();
        let mut slots: Vec<Option<Result<EpisodeResult, EvalError>>> = vec![None; n];
        for (i, r) in open.finished.into_iter().flatten() {
            slots[i] = Some(r);
        }
        // The first failure in job order, so the reported error depends as little as possible on timing.
        if let Some(err) = slots.iter().flatten().find_map(|r| r.as_ref().err()) {
            return Err(err.clone());
        }
        slots
            .into_iter()
            .map(|s| s.expect("without a failure every job ran"))
            .collect::<Result<Vec<_>, _>>()
    }

    /// The threads' time in batches against their number × the pool's age: the time a thread waits for work
    /// (the engine selecting, a thread done with its share of a batch before the others) is idle.
    fn occupancy(&self) -> Option<Occupancy> {
        Some(Occupancy {
            busy_slot_seconds: self.busy_nanos.load(Ordering::Relaxed) as f64 * 1e-9,
            slot_seconds: self.threads as f64 * self.started.elapsed().as_secs_f64(),
        })
    }

    fn describe(&self) -> String {
        if self.threads == 1 {
            "1 thread".to_string()
        } else {
            format!("{} threads", self.threads)
        }
    }
}

impl Drop for EmbeddedEvaluator {
    fn drop(&mut self) {
        // Closing the channels ends each thread's loop.
        self.senders.clear();
        for h in self.handles.drain(..) {
            let _ = h.join();
        }
    }
}
