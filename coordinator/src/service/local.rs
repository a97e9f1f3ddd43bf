//! In-process workers: OS threads (never async tasks) that take jobs from the same lease table as remote
//! workers, without gRPC, and run them with the worker crate's [`JobRunner`], so a job gives the same result
//! whether it runs here or on a remote `gprl-worker`.

use std::sync::Arc;
use std::thread::JoinHandle;

use gprl_core::{Catalog, JobRunner};

use super::scheduler::{Registration, Scheduler, WorkerKind};
use super::status::ServiceError;

/// Jobs a local thread takes at a time (small: taking is cheap here, and small takes balance best).
const LOCAL_CHUNK: usize = 4;

/// Registers `n` local worker threads for the native environments (and the test ones in `catalog`) and
/// starts them; they exit when the scheduler finishes.
pub(crate) fn spawn(
    scheduler: &Arc<Scheduler>,
    n: usize,
    catalog: &Arc<Catalog>,
) -> Result<Vec<JoinHandle<()>>, ServiceError> {
    let mut handles = Vec::with_capacity(n);
    for i in 0..n {
        let registered = scheduler.register(Registration {
            kind: WorkerKind::Local,
            name: format!("local-{i}"),
            slots: 1,
            envs: catalog.specs(),
            previous_id: None,
            unavailable: Vec::new(),
            credential: String::new(),
        })?;
        let scheduler = Arc::clone(scheduler);
        let catalog = Arc::clone(catalog);
        let spawned = std::thread::Builder::new()
            .name(format!("gprl-local-{i}"))
            .spawn(move || run(&scheduler, &registered.worker_id, JobRunner::new(catalog)));
        match spawned {
            Ok(h) => handles.push(h),
            Err(e) => {
                return Err(ServiceError::InvalidArgument(format!(
                    "cannot start local worker thread {i}: {e}"
                )));
            }
        }
    }
    Ok(handles)
}

/// A local slot's loop: take jobs, run them (the programs are the coordinator's own `PolicyCode`s, decoded
/// once however many slots run them), report, until the scheduler finishes.
fn run(scheduler: &Scheduler, worker_id: &str, mut runner: JobRunner) {
    let mut results = Vec::new();
    while let Some(answer) = scheduler.local_take(worker_id, LOCAL_CHUNK) {
        results.clear();
        for job in &answer.jobs {
            let env = &answer.envs[job.env_index as usize];
            let outcome = runner.run(&job.policy, env, job.seed, &job.descriptor_indices);
            results.push((job.lease_id, outcome));
        }
        if scheduler
            .poll_once(worker_id, std::mem::take(&mut results), 0, &[])
            .is_err()
        {
            return;
        }
    }
}
