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

use anyhow::{Context, Result, bail};
use clap::Args;
use gprl_core::Catalog;
use gprl_core::envs::{EnvSpec, NATIVE_IMPLEMENTATION};

use crate::config::{AUTO_IMPLEMENTATION, check_implementation};
use crate::evaluator::{EpisodeJob, EpisodeResult, EvalError, Evaluator};
use crate::evolve::StopFlag;
use crate::service::{Auth, EnvKey, EnvQuery, Scheduler, SchedulerConfig, Snapshot, TlsIdentity};

/// `--heartbeat-ms` when not given.
pub const DEFAULT_HEARTBEAT_MS: u64 = 1000;
/// `--worker-wait` when not given (seconds).
pub const DEFAULT_WORKER_WAIT_S: f64 = 600.0;

/// Flags of `gprl train` (and `eval`, `bench`) that turn on distributed evaluation.
#[derive(Debug, Clone, Args)]
pub struct DistributedArgs {
    /// Accept remote workers on this address, e.g. `0.0.0.0:50051` (port 0 picks a free port; the address is
    /// printed as `listening on HOST:PORT`).
    #[arg(long, value_name = "HOST:PORT")]
    pub listen: Option<String>,
    /// In-process worker threads next to the remote workers (default: the number of cores; 0: remote only).
    #[arg(long, value_name = "N")]
    pub local_workers: Option<usize>,
    /// Require workers to present the token in this file.
    #[arg(long, value_name = "FILE")]
    pub token_file: Option<PathBuf>,
    /// Serve TLS with this certificate chain (PEM); needs --tls-key.
    #[arg(long, value_name = "FILE", requires = "tls_key")]
    pub tls_cert: Option<PathBuf>,
    /// The TLS private key (PEM); needs --tls-cert.
    #[arg(long, value_name = "FILE", requires = "tls_cert")]
    pub tls_key: Option<PathBuf>,
    /// Serve Prometheus metrics at http://HOST:PORT/metrics.
    #[arg(long, value_name = "HOST:PORT")]
    pub metrics: Option<String>,
    /// Also write the listening port to this file (for scripts and tests).
    #[arg(long, value_name = "FILE")]
    pub port_file: Option<PathBuf>,
    /// Which implementation of the environment to run: auto (native if gprl has one), gprl-native,
    /// gymnasium or gprl-test (overrides the config's env.implementation; default auto).
    #[arg(long, value_name = "IMPL")]
    pub env_impl: Option<String>,
    /// Workers must poll this often (ms); one silent for three periods loses its leases.
    #[arg(long, value_name = "MS", default_value_t = DEFAULT_HEARTBEAT_MS)]
    pub heartbeat_ms: u64,
    /// Seconds to wait for a worker that can run the environment before failing the run.
    #[arg(long, value_name = "SECONDS", default_value_t = DEFAULT_WORKER_WAIT_S)]
    pub worker_wait: f64,
    /// Local workers also offer the gprl-test environments (benchmarks).
    #[arg(long, hide = true)]
    pub test_envs: bool,
}

impl DistributedArgs {
    /// True when the distributed evaluator is asked for.
    pub fn enabled(&self) -> bool {
        self.listen.is_some()
    }
}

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

struct ClusterInner {
    runtime: Option<tokio::runtime::Runtime>,
    scheduler: Arc<Scheduler>,
    local: std::sync::Mutex<Vec<JoinHandle<()>>>,
    stop_server: tokio::sync::watch::Sender<bool>,
    server: std::sync::Mutex<Option<tokio::task::JoinHandle<()>>>,
    addr: Option<SocketAddr>,
    metrics_addr: Option<SocketAddr>,
    no_worker_timeout: Duration,
    stop: std::sync::Mutex<Option<StopFlag>>,
}

/// The running distributed evaluation: server, scheduler and local workers.
#[derive(Clone)]
pub struct Cluster {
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
        let catalog = Arc::new(if opts.test_envs {
            gprl_core::test_envs::add_to(Catalog::native(), 0)
        } else {
            Catalog::native()
        });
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
    pub fn metrics_addr(&self) -> Option<SocketAddr> {
        self.inner.metrics_addr
    }

    /// The scheduler.
    pub fn scheduler(&self) -> &Arc<Scheduler> {
        &self.inner.scheduler
    }

    /// An evaluator handle on this cluster.
    pub fn evaluator(&self) -> DistributedEvaluator {
        DistributedEvaluator { cluster: self.clone() }
    }

    /// Makes batches give up (as interrupted) once `stop` is set, e.g. by a signal handler.
    pub fn watch_stop(&self, stop: &StopFlag) {
        *self.inner.stop.lock().unwrap_or_else(|e| e.into_inner()) = Some(stop.clone());
    }

    /// Waits until a worker registered an environment answering `query` and returns its spec.
    pub fn wait_for_env(
        &self,
        query: &EnvQuery,
        timeout: Duration,
        on_waiting: &mut dyn FnMut(),
    ) -> Result<EnvSpec, EvalError> {
        let spec = self.inner.scheduler.wait_for_env(query, timeout, on_waiting)?;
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
    cluster: Cluster,
}

impl DistributedEvaluator {
    /// The cluster behind this evaluator.
    pub fn cluster(&self) -> &Cluster {
        &self.cluster
    }
}

impl Evaluator for DistributedEvaluator {
    fn evaluate(&self, env: &EnvSpec, jobs: &[EpisodeJob]) -> Result<Vec<EpisodeResult>, EvalError> {
        if jobs.is_empty() {
            return Ok(Vec::new());
        }
        let inner = &self.cluster.inner;
        let key = EnvKey::of(env);
        let span = tracing::info_span!("batch", env = %key, jobs = jobs.len());
        let _entered = span.enter();
        let started = std::time::Instant::now();
        let id = inner.scheduler.submit(key, jobs.to_vec())?;
        let stop = inner.stop.lock().unwrap_or_else(|e| e.into_inner()).clone();
        let stopped = || stop.as_ref().is_some_and(StopFlag::is_stopped);
        let result = inner
            .scheduler
            .wait_batch(id, inner.no_worker_timeout, &stopped, &mut |env| {
                eprintln!(
                    "gprl: waiting for a worker that can run {env} (start one with: gprl-worker --coordinator URL)"
                );
            });
        tracing::debug!(
            elapsed_ms = started.elapsed().as_secs_f64() * 1e3,
            ok = result.is_ok(),
            "batch done"
        );
        result
    }

    fn describe(&self) -> String {
        let s = self.cluster.snapshot();
        let workers = s.remote_workers + s.local_workers;
        format!(
            "{workers} worker{} ({} remote), {} slots",
            if workers == 1 { "" } else { "s" },
            s.remote_workers,
            s.slots
        )
    }

    fn live_status(&self) -> Option<String> {
        // Workers join and leave during a run: the count at each generation is the one worth showing.
        Some(self.describe())
    }
}

/// Reads a PEM file.
fn read_pem(path: &std::path::Path, what: &str) -> Result<Vec<u8>> {
    std::fs::read(path).with_context(|| format!("reading {what} {}", path.display()))
}

/// Parses `HOST:PORT` (resolving names like `localhost`).
fn parse_addr(flag: &str, s: &str) -> Result<SocketAddr> {
    use std::net::ToSocketAddrs;
    s.to_socket_addrs()
        .with_context(|| format!("{flag} `{s}` is not HOST:PORT"))?
        .next()
        .with_context(|| format!("{flag} `{s}` resolves to no address"))
}

/// Starts a cluster from the command-line flags, announces its address, and resolves the environment the
/// run evaluates: a native one from gprl's registry (`--env-impl auto` or `gprl-native`), otherwise the spec
/// the first worker registering `env_id` sends (waiting for it, saying so on the terminal).
/// With `known` (a resumed run's checkpointed spec), that spec is used and workers must match it exactly.
/// Local workers default to `threads`, else the number of cores.
pub fn start_from_args(
    args: &DistributedArgs,
    threads: Option<usize>,
    env_id: &str,
    known: Option<&EnvSpec>,
    stop: &StopFlag,
) -> Result<(EnvSpec, Arc<dyn Evaluator>)> {
    let listen = parse_addr("--listen", args.listen.as_deref().unwrap_or("0.0.0.0:50051"))?;
    if args.heartbeat_ms < 20 {
        bail!("--heartbeat-ms must be at least 20, got {}", args.heartbeat_ms);
    }
    if !(args.worker_wait.is_finite() && args.worker_wait > 0.0) {
        bail!(
            "--worker-wait must be a positive number of seconds, got {}",
            args.worker_wait
        );
    }
    let mut opts = ClusterOptions::listening(listen);
    opts.local_workers = args
        .local_workers
        .or(threads)
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
    opts.token = args
        .token_file
        .as_deref()
        .map(gprl_proto::token::read_token_file)
        .transpose()?;
    if let (Some(cert), Some(key)) = (&args.tls_cert, &args.tls_key) {
        opts.tls = Some(TlsIdentity {
            cert_pem: read_pem(cert, "TLS certificate")?,
            key_pem: read_pem(key, "TLS key")?,
        });
    }
    opts.metrics = args
        .metrics
        .as_deref()
        .map(|m| parse_addr("--metrics", m))
        .transpose()?;
    opts.scheduler = SchedulerConfig::with_heartbeat(Duration::from_millis(args.heartbeat_ms));
    opts.no_worker_timeout = Duration::from_secs_f64(args.worker_wait);
    opts.test_envs = args.test_envs;
    let implementation = args.env_impl.as_deref().unwrap_or(AUTO_IMPLEMENTATION);
    check_implementation(implementation).map_err(|m| anyhow::anyhow!("--env-impl {implementation}: {m}"))?;
    let query = EnvQuery {
        id: env_id.to_string(),
        implementation: (implementation != AUTO_IMPLEMENTATION).then(|| implementation.to_string()),
    };
    let native = gprl_core::envs::make(env_id).ok().map(|e| e.spec().clone());
    let native_wanted = query
        .implementation
        .as_deref()
        .is_none_or(|i| i == NATIVE_IMPLEMENTATION);
    let cluster = Cluster::start(opts).context("starting the coordinator service")?;
    cluster.watch_stop(stop);
    let scheduler = cluster.scheduler();
    scheduler.set_run_envs(vec![query.clone()]);
    if let Some(addr) = cluster.local_addr() {
        // A machine-readable line: tests and scripts read the port from it.
        eprintln!("listening on {addr}");
        if let Some(path) = &args.port_file {
            std::fs::write(path, format!("{}\n", addr.port()))
                .with_context(|| format!("writing {}", path.display()))?;
        }
    }
    if let Some(m) = cluster.metrics_addr() {
        eprintln!("metrics on http://{m}/metrics");
    }
    let spec = match (known, native) {
        (Some(spec), _) => {
            scheduler.know(spec).map_err(anyhow::Error::from)?;
            scheduler.set_run_key(EnvKey::of(spec));
            spec.clone()
        }
        (None, Some(spec)) if native_wanted => {
            scheduler.set_run_key(EnvKey::of(&spec));
            spec
        }
        (None, _) if query.implementation.as_deref() == Some(NATIVE_IMPLEMENTATION) => {
            bail!("{env_id} has no native implementation in gprl; use --env-impl auto or gymnasium")
        }
        (None, _) => {
            let timeout = Duration::from_secs_f64(args.worker_wait);
            let spec = cluster
                .wait_for_env(&query, timeout, &mut || {
                    eprintln!("gprl: waiting for a worker to register {query} (its spec comes from the worker)");
                })
                .map_err(anyhow::Error::from)?;
            eprintln!(
                "gprl: running {spec}: {} observations, {} action(s)",
                spec.obs_dim(),
                spec.action.len()
            );
            spec
        }
    };
    Ok((spec, Arc::new(cluster.evaluator())))
}

/// Resolves when the process receives SIGINT or (on Unix) SIGTERM; false if signals cannot be watched.
pub async fn stop_signal() -> bool {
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
