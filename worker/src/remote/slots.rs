//! The worker's slots: `slots` blocking threads that run episode jobs, fed by the work loop and reporting
//! results back to it. Simulation never runs on the async runtime.
//!
//! Each job is tagged with the session (generation) it was leased under; when the worker registers again,
//! jobs and results of the old session are dropped, since the coordinator no longer expects them.

use std::collections::VecDeque;
use std::sync::{Arc, Condvar, Mutex, MutexGuard};
use std::thread::JoinHandle;

use gprl_proto::v1;
use tokio::sync::Notify;

use super::convert::result_to_wire;
use gprl_core::EnvKey;
use gprl_core::{Catalog, JobRunner, PolicyCode};

/// One job for a slot.
pub struct Task {
    /// The session the job was leased under.
    pub generation: u64,
    /// The lease the result quotes.
    pub lease_id: u64,
    /// The program to run.
    pub program: Arc<PolicyCode>,
    /// The environment to run it in.
    pub env: EnvKey,
    /// The episode seed.
    pub seed: u64,
    /// Observation indices of the behaviour descriptor.
    pub descriptor: Vec<u32>,
}

/// The pool's state, behind [`Shared::state`], shared by the work loop and the slot threads.
#[derive(Default)]
struct PoolState {
    /// Jobs waiting for a slot, first in first out: [`SlotPool::submit`] appends, slot threads pop from the
    /// front, [`SlotPool::clear`] and the pool's `Drop` empty it.
    queue: VecDeque<Task>,
    /// Jobs a slot thread has popped and not yet finished; raised and lowered by the slot threads under the lock.
    running: usize,
    /// Finished results with the session (generation) they were leased under, waiting for
    /// [`SlotPool::take_results`], which drains them all and keeps only the current session's.
    results: Vec<(u64, v1::JobResult)>,
    /// Set by the pool's `Drop`; a slot thread that sees it exits.
    stop: bool,
}

impl PoolState {
    /// Whether a result just pushed is worth waking the work loop for: when the pool went idle or a slot is
    /// about to run dry (the loop sends results at once then), and for the first result waiting (the loop
    /// starts its coalescing timer). Every wake-up is a thread hand-off, and on a small machine one per tiny
    /// episode would cost more than the episodes.
    fn wake_wanted(&self, slots: usize) -> bool {
        self.queue.len() + self.running == 0 || self.queue.len() < slots || self.results.len() == 1
    }
}

/// What the [`SlotPool`] handle and its slot threads share.
struct Shared {
    /// The queue, counters and results. A `Mutex`: the work loop and the slot threads both write it, reads
    /// take several fields together, and the slot threads wait on `work` with its guard.
    state: Mutex<PoolState>,
    /// Slot threads wait on it for a queued job or `stop`; notified by [`SlotPool::submit`] and the pool's `Drop`.
    work: Condvar,
    /// The async work loop awaits it in [`SlotPool::result_ready`]; notified with `notify_one` (which keeps a
    /// permit if nobody waits) by slot threads when [`PoolState::wake_wanted`] says so, and by every
    /// [`SlotPool::push_result`].
    ready: Notify,
    /// The number of slot threads, for [`PoolState::wake_wanted`].
    slots: usize,
}

impl Shared {
    fn lock(&self) -> MutexGuard<'_, PoolState> {
        // A panic while holding the lock cannot leave the state inconsistent (every update is one push or pop).
        self.state.lock().unwrap_or_else(|e| e.into_inner())
    }
}

/// How busy the pool is.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Load {
    /// Jobs waiting for a slot.
    pub queued: usize,
    /// Jobs being simulated.
    pub running: usize,
    /// Results not yet taken.
    pub ready: usize,
}

/// The slot threads and their queues.
pub struct SlotPool {
    /// The state shared with the slot threads.
    shared: Arc<Shared>,
    /// The slot threads, one per slot, joined by `Drop` after it sets `stop`.
    threads: Vec<JoinHandle<()>>,
}

impl SlotPool {
    /// Starts `slots` threads running jobs with environments from `catalog`.
    pub fn start(slots: usize, catalog: Arc<Catalog>) -> std::io::Result<SlotPool> {
        let shared = Arc::new(Shared {
            state: Mutex::new(PoolState::default()),
            work: Condvar::new(),
            ready: Notify::new(),
            slots,
        });
        let mut threads = Vec::with_capacity(slots);
        for i in 0..slots {
            let shared = Arc::clone(&shared);
            let catalog = Arc::clone(&catalog);
            let handle = std::thread::Builder::new()
                .name(format!("gprl-slot-{i}"))
                .spawn(move || slot_loop(&shared, JobRunner::new(catalog)))?;
            threads.push(handle);
        }
        Ok(SlotPool { shared, threads })
    }

    /// Queues jobs for the slots.
    pub fn submit(&self, tasks: Vec<Task>) {
        if tasks.is_empty() {
            return;
        }
        let mut st = self.shared.lock();
        st.queue.extend(tasks);
        drop(st);
        self.shared.work.notify_all();
    }

    /// Adds a result produced without running (a job that failed before it could start).
    pub fn push_result(&self, generation: u64, result: v1::JobResult) {
        self.shared.lock().results.push((generation, result));
        self.shared.ready.notify_one();
    }

    /// Takes the finished results of session `generation`, dropping those of older sessions.
    pub fn take_results(&self, generation: u64) -> Vec<v1::JobResult> {
        let mut st = self.shared.lock();
        std::mem::take(&mut st.results)
            .into_iter()
            .filter(|(g, _)| *g == generation)
            .map(|(_, r)| r)
            .collect()
    }

    /// Drops queued jobs and finished results (the session they belong to is gone).
    pub fn clear(&self) {
        let mut st = self.shared.lock();
        st.queue.clear();
        st.results.clear();
    }

    /// Current queue lengths.
    pub fn load(&self) -> Load {
        let st = self.shared.lock();
        Load {
            queued: st.queue.len(),
            running: st.running,
            ready: st.results.len(),
        }
    }

    /// Resolves when a result worth sending was added (see `PoolState::wake_wanted`) since the last call, or
    /// immediately if one is pending a wake-up.
    pub async fn result_ready(&self) {
        self.shared.ready.notified().await;
    }

    /// Number of slot threads.
    pub fn slots(&self) -> usize {
        self.threads.len()
    }
}

impl Drop for SlotPool {
    fn drop(&mut self) {
        {
            let mut st = self.shared.lock();
            st.stop = true;
            st.queue.clear();
        }
        self.shared.work.notify_all();
        for t in self.threads.drain(..) {
            // A slot thread never panics (the runner catches simulator panics); join errors carry nothing.
            let _ = t.join();
        }
    }
}

fn slot_loop(shared: &Shared, mut runner: JobRunner) {
    loop {
        let task = {
            let mut st = shared.lock();
            loop {
                if st.stop {
                    return;
                }
                if let Some(t) = st.queue.pop_front() {
                    st.running += 1;
                    break t;
                }
                st = shared.work.wait(st).unwrap_or_else(|e| e.into_inner());
            }
        };
        let outcome = runner.run(&task.program, &task.env, task.seed, &task.descriptor);
        let result = result_to_wire(task.lease_id, outcome);
        let wake = {
            let mut st = shared.lock();
            st.running -= 1;
            st.results.push((task.generation, result));
            st.wake_wanted(shared.slots)
        };
        if wake {
            shared.ready.notify_one();
        }
    }
}
