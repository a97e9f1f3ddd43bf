//! The distributed evaluator: batches go to a lease table served over gRPC to remote `gprl-worker`s (and
//! taken by in-process worker threads), and come back in job order. It implements the same [`Evaluator`]
//! interface as the embedded one, so the evolution code does not know where its episodes ran.
//!
//! A [`Cluster`] owns the async runtime (the gRPC server, the heartbeat reaper, the metrics endpoint), the
//! local worker threads and the scheduler; [`DistributedEvaluator`] is its handle for the evolution thread,
//! whose `evaluate` blocks on the scheduler and never runs on the runtime. Dropping the last handle ends the
//! run: workers are told to shut down (bounded wait), then the server stops.

use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::Duration;

use gprl_core::envs::{EnvSpec, NATIVE_IMPLEMENTATION};

use crate::console::errln;
use crate::service::{
    Auth, EnvKey, EnvQuery, PipeOptions, Scheduler, SchedulerConfig, Snapshot, TlsIdentity, WorkerEventSink,
};
use gprl_engine::config::AUTO_IMPLEMENTATION;
use gprl_engine::eval::{EpisodeJob, EpisodeResult, EvalError, Evaluator, Occupancy, Ticket};
use gprl_engine::run::StopFlag;

/// `--heartbeat-ms` when not given.
pub(crate) const DEFAULT_HEARTBEAT_MS: u64 = 1000;
/// How long a run waits, once one Python process described its environment, for the others to.
const PYTHON_SETTLE: Duration = Duration::from_secs(30);
/// `--worker-wait` when not given (seconds).
pub(crate) const DEFAULT_WORKER_WAIT_S: f64 = 600.0;

/// Everything a [`Cluster`] needs.
#[derive(Clone, Debug)]
pub struct ClusterOptions {
    /// Where to accept workers (`None`: local workers only).
    pub listen: Option<SocketAddr>,
    /// In-process worker threads.
    pub local_workers: usize,
    /// The shared token, if any.
    pub token: Option<String>,
    /// TLS certificate and key, if any.
    pub tls: Option<TlsIdentity>,
    /// Where to serve metrics, if anywhere.
    pub metrics: Option<SocketAddr>,
    /// Scheduler timing.
    pub scheduler: SchedulerConfig,
    /// How long a batch may wait for a capable worker.
    pub no_worker_timeout: Duration,
    /// Local workers offer the gprl-test environments.
    pub test_envs: bool,
    /// Async runtime threads for the server.
    pub runtime_threads: usize,
}

impl ClusterOptions {
    /// Remote-only options listening on `listen`.
    pub fn listening(listen: SocketAddr) -> ClusterOptions {
        ClusterOptions {
            listen: Some(listen),
            ..ClusterOptions::unlistening()
        }
    }

    /// Options of a cluster without a server and without workers yet (its slots are added to it: local
    /// threads, Python processes).
    pub fn unlistening() -> ClusterOptions {
        ClusterOptions {
            listen: None,
            local_workers: 0,
            token: None,
            tls: None,
            metrics: None,
            scheduler: SchedulerConfig::default(),
            no_worker_timeout: Duration::from_secs(600),
            test_envs: false,
            runtime_threads: 2,
        }
    }
}

/// Why a cluster could not start.
#[derive(Debug, thiserror::Error)]
pub enum ClusterError {
    /// The async runtime could not start.
    #[error("cannot start the async runtime: {0}")]
    Runtime(std::io::Error),
    /// An address could not be bound.
    #[error("cannot listen on {addr}: {source}")]
    Bind {
        /// The address.
        addr: SocketAddr,
        /// The OS error.
        source: std::io::Error,
    },
    /// Local workers could not start.
    #[error("cannot start local workers: {0}")]
    Local(String),
}

/// What every handle of one [`Cluster`] shares; its `Drop` ends the run (scheduler finished, workers told,
/// server stopped, runtime shut down, local threads joined). The mutexes only give interior mutability behind
/// the shared `Arc`; `stop` is the only one locked outside `Drop`, briefly, so nothing calls for an `RwLock`.
struct ClusterInner {
    /// The async runtime running the gRPC server, the reaper and the metrics endpoint; `Some` until `Drop` takes
    /// it to shut it down.
    runtime: Option<tokio::runtime::Runtime>,
    /// The scheduler shared with the server, the metrics endpoint and the local worker threads.
    scheduler: Arc<Scheduler>,
    /// The local worker threads, drained and joined by `Drop` once the scheduler has finished.
    local: std::sync::Mutex<Vec<JoinHandle<()>>>,
    /// Sending `true` resolves the shutdown future of the server task and the metrics endpoint (done by `Drop`).
    stop_server: tokio::sync::watch::Sender<bool>,
    /// The task serving gRPC (or, with no listen address, only sampling the episode rate); taken by `Drop`,
    /// which waits up to 2 s for it.
    server: std::sync::Mutex<Option<tokio::task::JoinHandle<()>>>,
    /// The address the gRPC server is bound to (the actual port when 0 was asked for); `None` without one.
    addr: Option<SocketAddr>,
    /// The address the metrics endpoint is bound to, if it was started.
    metrics_addr: Option<SocketAddr>,
    /// How long a batch may wait for a connected worker that can run its environment before it fails.
    no_worker_timeout: Duration,
    /// The flag set by [`Cluster::watch_stop`]; each `evaluate` clones it before waiting and gives up once it
    /// is set.
    stop: std::sync::Mutex<Option<StopFlag>>,
}

/// The running distributed evaluation: server, scheduler and local workers.
#[derive(Clone)]
pub struct Cluster {
    /// The shared state; the run ends when the last clone (of a cluster or an evaluator) drops it.
    inner: Arc<ClusterInner>,
}

impl Cluster {
    /// Binds the addresses, starts the server, the reaper, the metrics endpoint and the local workers.
    pub fn start(opts: ClusterOptions) -> Result<Cluster, ClusterError> {
        let runtime = tokio::runtime::Builder::new_multi_thread()
            .worker_threads(opts.runtime_threads.max(1))
            .thread_name("gprl-rpc")
            .enable_all()
            .build()
            .map_err(ClusterError::Runtime)?;
        let catalog = Arc::new(gprl_core::test_envs::catalog(opts.test_envs, 0));
        let scheduler = Scheduler::new(opts.scheduler.clone(), catalog.specs());
        let (stop_tx, stop_rx) = tokio::sync::watch::channel(false);
        let shutdown = |mut rx: tokio::sync::watch::Receiver<bool>| async move {
            while !*rx.borrow() {
                if rx.changed().await.is_err() {
                    return;
                }
            }
        };
        let mut addr = None;
        let server;
        if let Some(listen) = opts.listen {
            let listener = runtime
                .block_on(tokio::net::TcpListener::bind(listen))
                .map_err(|source| ClusterError::Bind { addr: listen, source })?;
            addr = listener.local_addr().ok();
            let (sched, auth, tls, stop) = (
                Arc::clone(&scheduler),
                Auth::new(opts.token.clone()),
                opts.tls.clone(),
                stop_rx.clone(),
            );
            server = Some(runtime.spawn(async move {
                if let Err(e) = crate::service::run(listener, sched, auth, tls, shutdown(stop)).await {
                    tracing::error!("{e}");
                }
            }));
        } else {
            // No gRPC server: the reaper still samples the episode rate.
            let sched = Arc::clone(&scheduler);
            let stop = stop_rx.clone();
            server = Some(runtime.spawn(async move {
                let mut tick = tokio::time::interval(Duration::from_millis(250));
                let stopped = shutdown(stop);
                tokio::pin!(stopped);
                loop {
                    tokio::select! {
                        () = &mut stopped => return,
                        _ = tick.tick() => sched.reap(std::time::Instant::now()),
                    }
                }
            }));
        }
        let mut metrics_addr = None;
        if let Some(m) = opts.metrics {
            // The endpoint has no token: say so where it is open to other machines.
            if !m.ip().is_loopback() {
                tracing::warn!(
                    "--metrics {m} serves this run's metrics (workers, rates, refused registrations) without a \
                     token to anyone who can reach it; bind it to 127.0.0.1 or keep the port behind a firewall"
                );
            }
            let listener = runtime
                .block_on(tokio::net::TcpListener::bind(m))
                .map_err(|source| ClusterError::Bind { addr: m, source })?;
            metrics_addr = listener.local_addr().ok();
            let (sched, stop) = (Arc::clone(&scheduler), stop_rx.clone());
            runtime.spawn(crate::service::metrics::serve(listener, sched, shutdown(stop)));
        }
        let local = crate::service::local::spawn(&scheduler, opts.local_workers, &catalog)
            .map_err(|e| ClusterError::Local(e.to_string()))?;
        Ok(Cluster {
            inner: Arc::new(ClusterInner {
                runtime: Some(runtime),
                scheduler,
                local: std::sync::Mutex::new(local),
                stop_server: stop_tx,
                server: std::sync::Mutex::new(server),
                addr,
                metrics_addr,
                no_worker_timeout: opts.no_worker_timeout,
                stop: std::sync::Mutex::new(None),
            }),
        })
    }

    /// The address the gRPC server listens on.
    pub fn local_addr(&self) -> Option<SocketAddr> {
        self.inner.addr
    }

    /// The address the metrics endpoint listens on.
    pub(crate) fn metrics_addr(&self) -> Option<SocketAddr> {
        self.inner.metrics_addr
    }

    /// The scheduler.
    pub fn scheduler(&self) -> &Arc<Scheduler> {
        &self.inner.scheduler
    }

    /// Starts the Python simulation processes of `python`, one local slot each ([`crate::service::pipe`]);
    /// call it once the run's environments are set, which each child is told first.
    pub(crate) fn start_python(
        &self,
        python: &PipeOptions,
    ) -> Result<Arc<crate::service::pipe::Settled>, ClusterError> {
        let (handles, settled) = crate::service::pipe::spawn(&self.inner.scheduler, python)
            .map_err(|e| ClusterError::Local(e.to_string()))?;
        self.inner
            .local
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .extend(handles);
        Ok(settled)
    }

    /// An evaluator handle on this cluster.
    pub fn evaluator(&self) -> DistributedEvaluator {
        DistributedEvaluator { cluster: self.clone() }
    }

    /// Makes batches and the wait for a worker ([`Cluster::wait_for_env`]) give up (as interrupted) once `stop`
    /// is set, e.g. by a signal handler.
    pub(crate) fn watch_stop(&self, stop: &StopFlag) {
        *self.inner.stop.lock().unwrap_or_else(|e| e.into_inner()) = Some(stop.clone());
    }

    /// Waits until a worker registered an environment answering `query` and returns its spec.
    pub(crate) fn wait_for_env(
        &self,
        query: &EnvQuery,
        timeout: Duration,
        on_waiting: &mut dyn FnMut(),
    ) -> Result<EnvSpec, EvalError> {
        // The flag of `watch_stop` ends the wait as it ends a batch.
        let stop = self.inner.stop.lock().unwrap_or_else(|e| e.into_inner()).clone();
        let stopped = || stop.as_ref().is_some_and(StopFlag::is_stopped);
        let spec = self
            .inner
            .scheduler
            .wait_for_env(query, timeout, on_waiting, &stopped)?;
        self.inner.scheduler.set_run_key(EnvKey::of(&spec));
        Ok(spec)
    }

    /// A snapshot of the scheduler's counters.
    pub fn snapshot(&self) -> Snapshot {
        self.inner.scheduler.snapshot()
    }
}

impl Drop for ClusterInner {
    fn drop(&mut self) {
        // End the run: every worker hears `shutdown` on its next poll (bounded wait), then the server stops.
        self.scheduler.finish();
        let retried = self.scheduler.snapshot().book.retried;
        if retried > 0 {
            tracing::warn!("{retried} failed job attempt(s) were retried during the run");
        }
        let grace = self.scheduler.config().heartbeat + Duration::from_millis(500);
        self.scheduler.wait_workers_told(grace);
        let _ = self.stop_server.send(true);
        if let Some(rt) = self.runtime.take() {
            if let Some(server) = self.server.lock().unwrap_or_else(|e| e.into_inner()).take() {
                let _ = rt.block_on(async { tokio::time::timeout(Duration::from_secs(2), server).await });
            }
            rt.shutdown_timeout(Duration::from_secs(1));
        }
        for h in self.local.lock().unwrap_or_else(|e| e.into_inner()).drain(..) {
            // Local threads exit once the scheduler finished; a panic in one has already been reported.
            let _ = h.join();
        }
    }
}

/// The [`Evaluator`] over a [`Cluster`].
#[derive(Clone)]
pub struct DistributedEvaluator {
    /// The cluster whose scheduler runs this evaluator's batches; it keeps the run alive.
    cluster: Cluster,
}

impl Evaluator for DistributedEvaluator {
    fn evaluate(&self, env: &EnvSpec, jobs: &[EpisodeJob]) -> Result<Vec<EpisodeResult>, EvalError> {
        let ticket = self.submit(env, jobs.to_vec())?;
        self.wait(ticket)
    }

    fn submit(&self, env: &EnvSpec, jobs: Vec<EpisodeJob>) -> Result<Ticket, EvalError> {
        if jobs.is_empty() {
            return Ok(Ticket::ready(Ok(Vec::new())));
        }
        let key = EnvKey::of(env);
        let n = jobs.len();
        let id = self.cluster.inner.scheduler.submit(key.clone(), jobs)?;
        tracing::debug!(batch = id, env = %key, jobs = n, "batch submitted");
        Ok(Ticket::running(id))
    }

    fn wait(&self, ticket: Ticket) -> Result<Vec<EpisodeResult>, EvalError> {
        let id = match ticket.into_state() {
            Ok(outcome) => return outcome,
            Err(id) => id,
        };
        let inner = &self.cluster.inner;
        let span = tracing::info_span!("batch", id);
        let _entered = span.enter();
        let started = std::time::Instant::now();
        let stop = inner.stop.lock().unwrap_or_else(|e| e.into_inner()).clone();
        let stopped = || stop.as_ref().is_some_and(StopFlag::is_stopped);
        let result = inner
            .scheduler
            .wait_batch(id, inner.no_worker_timeout, &stopped, &mut |env| {
                errln!("gprl: waiting for a worker that can run {env} (start one with: gprl-worker --coordinator URL)");
            });
        tracing::debug!(
            elapsed_ms = started.elapsed().as_secs_f64() * 1e3,
            ok = result.is_ok(),
            "batch done"
        );
        result
    }

    fn slots(&self) -> Option<usize> {
        Some(self.cluster.snapshot().slots as usize)
    }

    fn describe(&self) -> String {
        let s = self.cluster.snapshot();
        let workers = s.remote_workers + s.local_workers;
        format!(
            "{workers} worker{} ({} remote), {} slot{}",
            if workers == 1 { "" } else { "s" },
            s.remote_workers,
            s.slots,
            if s.slots == 1 { "" } else { "s" }
        )
    }

    fn live_status(&self) -> Option<String> {
        // Workers join and leave during a run: the count at each generation is the one worth showing.
        Some(self.describe())
    }

    /// The scheduler's estimate from the leases its sessions hold ([`crate::service::Scheduler::occupancy`]).
    fn occupancy(&self) -> Option<Occupancy> {
        Some(self.cluster.inner.scheduler.occupancy())
    }

    fn ready_since(&self) -> Option<std::time::Instant> {
        self.cluster.inner.scheduler.first_slot()
    }

    fn workers(&self) -> Option<Snapshot> {
        Some(self.cluster.snapshot())
    }
}

/// Where a run's environment comes from.
#[derive(Clone, Copy, Debug)]
pub enum EnvRequest<'a> {
    /// A configured id and implementation ([`AUTO_IMPLEMENTATION`]: gprl's native copy if it has one, else
    /// whatever a worker registers for the id).
    Configured {
        /// The gymnasium id.
        id: &'a str,
        /// One of [`gprl_engine::config::ENV_IMPLEMENTATIONS`].
        implementation: &'a str,
    },
    /// An exact spec (a resumed run's, a saved policy's): only workers registering it get its episodes.
    Known(&'a EnvSpec),
}

/// A distributed run's options: the cluster's, and how the run waits for its workers.
#[derive(Clone, Debug)]
pub struct DistributedOptions {
    /// The cluster (listen address, local workers, token, TLS, metrics, timing).
    pub cluster: ClusterOptions,
    /// Also write the listening port to this file (for scripts and tests).
    pub port_file: Option<PathBuf>,
    /// Where worker events go (the run's `events.jsonl`), if anywhere.
    pub events: Option<WorkerEventSink>,
    /// Python simulation processes this coordinator starts and feeds over pipes (`--python-workers`), if any.
    pub python: Option<PipeOptions>,
}

/// Why a distributed run could not start.
#[derive(Debug, thiserror::Error)]
pub enum DistributedError {
    /// The cluster did not start.
    #[error("starting the coordinator service: {0}")]
    Cluster(#[from] ClusterError),
    /// The port file could not be written.
    #[error("writing {path}: {error}")]
    PortFile {
        /// The file.
        path: String,
        /// The I/O error.
        error: std::io::Error,
    },
    /// Only Python workers, for an environment that resolves to gprl's native copy.
    #[error(
        "{0} runs on gprl's native copy, which --python-workers do not run: add --env-impl gymnasium to run \
         gymnasium's on them, or leave out --python-workers"
    )]
    PythonNative(String),
    /// Native evaluation was asked for an environment gprl has no native copy of.
    #[error("{0} has no native implementation in gprl; use --env-impl auto or gymnasium")]
    NoNative(String),
    /// The known spec conflicts with one the cluster already holds.
    #[error(transparent)]
    Service(#[from] crate::service::ServiceError),
    /// No worker registered the environment in time (or the run was stopped while waiting).
    #[error(transparent)]
    Wait(#[from] EvalError),
}

/// Starts a cluster, announces its address, and resolves the environment the run evaluates: for a
/// configured id, a native one from gprl's registry (`auto` or `gprl-native`), otherwise the spec the first
/// worker registering the id sends (waiting for it, saying so on the terminal); a known spec is used as it
/// is, and workers must match it exactly.
pub(crate) fn start_run(
    opts: DistributedOptions,
    env: EnvRequest<'_>,
    stop: &StopFlag,
) -> Result<(EnvSpec, Arc<dyn Evaluator>), DistributedError> {
    let worker_wait = opts.cluster.no_worker_timeout;
    // Only the coordinator's Python processes can run this run's episodes.
    let python_only = opts.python.is_some() && opts.cluster.listen.is_none() && opts.cluster.local_workers == 0;
    let query = match env {
        EnvRequest::Configured { id, implementation } => EnvQuery {
            id: id.to_string(),
            implementation: (implementation != AUTO_IMPLEMENTATION).then(|| implementation.to_string()),
        },
        EnvRequest::Known(spec) => EnvQuery {
            id: spec.id.clone(),
            implementation: Some(spec.implementation.clone()),
        },
    };
    let native = gprl_core::envs::make(&query.id).ok().map(|e| e.spec().clone());
    let native_wanted = query
        .implementation
        .as_deref()
        .is_none_or(|i| i == NATIVE_IMPLEMENTATION);
    let cluster = Cluster::start(opts.cluster)?;
    cluster.watch_stop(stop);
    let scheduler = cluster.scheduler();
    if let Some(sink) = opts.events {
        scheduler.set_event_sink(sink);
    }
    scheduler.set_run_envs(vec![query.clone()]);
    // After the run's environments are set: each child is told them first.
    let python = opts
        .python
        .as_ref()
        .map(|p| cluster.start_python(p).map(|s| (p.procs, s)))
        .transpose()?;
    if let Some(addr) = cluster.local_addr() {
        // A machine-readable line: tests and scripts read the port from it.
        errln!("listening on {addr}");
        if let Some(path) = &opts.port_file {
            std::fs::write(path, format!("{}\n", addr.port())).map_err(|error| DistributedError::PortFile {
                path: path.display().to_string(),
                error,
            })?;
        }
    }
    if let Some(m) = cluster.metrics_addr() {
        errln!("metrics on http://{m}/metrics");
    }
    let spec = match (env, native) {
        (EnvRequest::Known(spec), _) => {
            scheduler.know(spec)?;
            scheduler.set_run_key(EnvKey::of(spec));
            spec.clone()
        }
        (_, Some(spec)) if native_wanted => {
            if python_only {
                return Err(DistributedError::PythonNative(spec.id.clone()));
            }
            scheduler.set_run_key(EnvKey::of(&spec));
            spec
        }
        _ if query.implementation.as_deref() == Some(NATIVE_IMPLEMENTATION) => {
            return Err(DistributedError::NoNative(query.id.clone()));
        }
        _ => {
            let spec = cluster.wait_for_env(&query, worker_wait, &mut || {
                errln!("gprl: waiting for a worker to register {query} (its spec comes from the worker)");
            })?;
            errln!(
                "gprl: running {spec}: {} observations, {} action(s)",
                spec.obs_dim(),
                spec.action.len()
            );
            spec
        }
    };
    if let Some((procs, settled)) = python {
        // The processes start together; the run starts with all of them (their start-up is not the run's), or
        // without those that take longer than this to describe the environment.
        settled.wait(procs, PYTHON_SETTLE);
    }
    Ok((spec, Arc::new(cluster.evaluator())))
}

/// Resolves when the process receives SIGINT or (on Unix) SIGTERM; false if signals cannot be watched.
pub(crate) async fn stop_signal() -> bool {
    #[cfg(unix)]
    {
        let Ok(mut term) = tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()) else {
            return tokio::signal::ctrl_c().await.is_ok();
        };
        tokio::select! {
            r = tokio::signal::ctrl_c() => r.is_ok(),
            r = term.recv() => r.is_some(),
        }
    }
    #[cfg(not(unix))]
    {
        tokio::signal::ctrl_c().await.is_ok()
    }
}
