//! The evaluator flags every command that simulates shares (`--threads`, and `--listen` with the flags of
//! distributed evaluation), turned into typed [`EvaluatorOptions`], and the address and token helpers they need.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, anyhow, bail};
use clap::Args;

use crate::console::errln;
use crate::distributed::{ClusterOptions, DEFAULT_HEARTBEAT_MS, DEFAULT_WORKER_WAIT_S, DistributedOptions};
use crate::placement::EvaluatorOptions;
use crate::service::identity::CredentialKey;
use crate::service::{PipeOptions, SchedulerConfig, TlsIdentity};
use gprl_engine::config::check_implementation;

/// Where episodes run. Other evaluators (remote workers) add their flags here.
#[derive(Debug, Clone, Args)]
pub struct EvaluatorArgs {
    /// Evaluation threads (default: the number of cores).
    #[arg(long)]
    pub threads: Option<usize>,
    /// Distributed evaluation (`--listen`, `--local-workers`, `--token-file`, `--tls-*`, `--metrics`).
    #[command(flatten)]
    pub distributed: DistributedArgs,
}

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
    /// Require workers to present the token in this file. Without it, a --listen address other than loopback
    /// gets a generated token (saved in the run directory and printed with the worker command), unless
    /// --insecure is given.
    #[arg(long, value_name = "FILE")]
    pub token_file: Option<PathBuf>,
    /// Accept workers without a token although --listen is reachable from other machines.
    #[arg(long, conflicts_with = "token_file")]
    pub insecure: bool,
    /// Replicate this fraction of the episodes (0 to 1): a result counts once the coordinator's own slots or a
    /// trusted credential return it, or workers of two distinct credentials agree bit for bit; a session it
    /// contradicts is quarantined. Sessions without a credential are one party and never confirm each other.
    #[arg(long, value_name = "F", default_value_t = 0.0)]
    pub verify_fraction: f64,
    /// Check worker credentials (`gprl credential --key FILE`) with the key in this file: each credential is
    /// one party for --verify-fraction.
    #[arg(long, value_name = "FILE")]
    pub credential_key: Option<PathBuf>,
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
    /// Python workers started and fed by this coordinator (`--python-workers`, `--python`, `--py-*`).
    #[command(flatten)]
    pub python: PythonArgs,
}

/// Flags of the Python simulation processes a coordinator starts itself.
#[derive(Debug, Clone, Args)]
pub struct PythonArgs {
    /// Start N Python simulation processes (`python -m gprl_py_worker.pipe`) and feed them over pipes, for an
    /// environment gymnasium provides (an id gprl has no native copy of, or --env-impl gymnasium); no port
    /// is opened for them. With --listen, remote workers join them.
    #[arg(long, value_name = "N", default_value_t = 0)]
    pub python_workers: usize,
    /// The Python interpreter of --python-workers; it must have gprl-py-worker (or the gprl package) installed.
    #[arg(long, value_name = "PATH", default_value = "python3")]
    pub python: String,
    /// A module the Python workers import first, e.g. one that registers environments (repeatable).
    #[arg(long = "py-import", value_name = "MODULE")]
    pub py_import: Vec<String>,
    /// An environment the Python workers register from a pickled factory, as `gprl-py-worker --env-factory`
    /// (repeatable; the gprl package writes these files).
    #[arg(long = "py-env-factory", value_name = "ID=FILE")]
    pub py_env_factory: Vec<String>,
    /// Directories the Python workers put first on their module path, separated as in PYTHONPATH
    /// (repeatable).
    #[arg(long = "py-path", value_name = "DIRS")]
    pub py_path: Vec<String>,
}

/// The typed options of the evaluator flags: addresses parsed, files read, ranges checked, each error naming
/// its flag. `token_dir` is where a generated worker token is kept (the run directory, so a resumed run keeps
/// its workers' token); `None` puts it in the system's temporary directory.
pub fn evaluator_options(args: &EvaluatorArgs, token_dir: Option<&Path>) -> Result<EvaluatorOptions> {
    let d = &args.distributed;
    let python = python_options(&d.python, d.listen.is_none())?;
    let mut cluster = match &d.listen {
        None if python.is_some() => {
            // Only the coordinator's own Python processes (and --local-workers, if given): no server at all.
            let mut cluster = ClusterOptions::unlistening();
            cluster.local_workers = d.local_workers.unwrap_or(0);
            cluster
        }
        None => {
            return Ok(EvaluatorOptions {
                threads: args.threads,
                distributed: None,
            });
        }
        Some(listen) => {
            let mut cluster = ClusterOptions::listening(parse_addr("--listen", listen)?);
            if d.heartbeat_ms < 20 {
                bail!("--heartbeat-ms must be at least 20, got {}", d.heartbeat_ms);
            }
            cluster.local_workers = d
                .local_workers
                .or(args.threads)
                .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
            cluster.token = d
                .token_file
                .as_deref()
                .map(gprl_proto::token::read_token_file)
                .transpose()?;
            if cluster.token.is_none() && !d.insecure && cluster.listen.is_some_and(|a| !a.ip().is_loopback()) {
                // Safe by default: an address other machines reach is not open to any client that finds it.
                let (token, path) = generated_token(token_dir)?;
                errln!(
                    "--listen {listen} is reachable from other machines and no --token-file was given, so workers \
                     must present the token in {} (generated for this run; --insecure accepts any worker). Copy \
                     that file to each worker's machine and start it with:\n  gprl-worker --coordinator \
                     http://THIS_HOST:PORT --token-file {}",
                    path.display(),
                    path.file_name()
                        .map_or_else(|| path.display().to_string(), |n| n.to_string_lossy().into_owned())
                );
                cluster.token = Some(token);
            }
            if let (Some(cert), Some(key)) = (&d.tls_cert, &d.tls_key) {
                cluster.tls = Some(TlsIdentity {
                    cert_pem: read_pem(cert, "TLS certificate")?,
                    key_pem: read_pem(key, "TLS key")?,
                });
            }
            cluster.metrics = d.metrics.as_deref().map(|m| parse_addr("--metrics", m)).transpose()?;
            cluster.scheduler = SchedulerConfig::with_heartbeat(std::time::Duration::from_millis(d.heartbeat_ms));
            if !(0.0..=1.0).contains(&d.verify_fraction) {
                bail!("--verify-fraction must be between 0 and 1, got {}", d.verify_fraction);
            }
            cluster.scheduler.verify_fraction = d.verify_fraction;
            cluster.scheduler.credential_key = d
                .credential_key
                .as_deref()
                .map(|path| {
                    gprl_proto::token::read_token_file(path)
                        .map(|key| CredentialKey::new(key.into_bytes()))
                        .context("--credential-key")
                })
                .transpose()?;
            cluster
        }
    };
    cluster.no_worker_timeout = worker_wait(d.worker_wait)?;
    cluster.test_envs = d.test_envs;
    Ok(EvaluatorOptions {
        threads: args.threads,
        distributed: Some(DistributedOptions {
            cluster,
            port_file: d.port_file.clone(),
            events: None,
            python,
        }),
    })
}

/// `--worker-wait`, checked.
fn worker_wait(seconds: f64) -> Result<std::time::Duration> {
    if !(seconds.is_finite() && seconds > 0.0) {
        bail!("--worker-wait must be a positive number of seconds, got {seconds}");
    }
    Ok(std::time::Duration::from_secs_f64(seconds))
}

/// The Python processes of `--python-workers`, checked (`None` for 0); `alone` when no remote worker can join.
fn python_options(p: &PythonArgs, alone: bool) -> Result<Option<PipeOptions>> {
    let given = !(p.py_import.is_empty() && p.py_env_factory.is_empty() && p.py_path.is_empty());
    if p.python_workers == 0 {
        if given {
            bail!("--py-import, --py-env-factory and --py-path apply to --python-workers N, which is not given");
        }
        return Ok(None);
    }
    if p.python.trim().is_empty() {
        bail!("--python must name an interpreter");
    }
    let mut args = Vec::new();
    for m in &p.py_import {
        args.extend(["--import".to_string(), m.clone()]);
    }
    for f in &p.py_env_factory {
        if !f
            .split_once('=')
            .is_some_and(|(id, file)| !id.is_empty() && !file.is_empty())
        {
            bail!("--py-env-factory `{f}` is not ID=FILE");
        }
        args.extend(["--env-factory".to_string(), f.clone()]);
    }
    for dirs in &p.py_path {
        args.extend(["--path".to_string(), dirs.clone()]);
    }
    Ok(Some(PipeOptions {
        procs: p.python_workers,
        python: p.python.clone(),
        args,
        alone,
    }))
}

/// The file name of a generated worker token.
const GENERATED_TOKEN: &str = "worker-token";

/// The worker token kept in `dir` (the run directory) or, without one, in the temporary directory: read back
/// when it exists (a resumed run keeps its token, so its workers reconnect), else 32 random bytes from the OS,
/// in hex, written readable by the owner only.
pub(super) fn generated_token(dir: Option<&Path>) -> Result<(String, PathBuf)> {
    let path = match dir {
        Some(d) => d.join(GENERATED_TOKEN),
        None => std::env::temp_dir().join(format!("gprl-{}-{GENERATED_TOKEN}", std::process::id())),
    };
    if path.is_file() {
        return Ok((gprl_proto::token::read_token_file(&path)?, path));
    }
    let token = create_secret_file(&path, "the generated worker token")
        .context("give a token with --token-file, or accept any worker with --insecure")?;
    Ok((token, path))
}

/// Writes 32 random bytes from the OS, in hex, to the new file `path`, readable by its owner only, and returns
/// them; `what` names the secret in errors.
pub(super) fn create_secret_file(path: &Path, what: &str) -> Result<String> {
    let mut bytes = [0u8; 32];
    {
        use std::io::Read;
        std::fs::File::open("/dev/urandom")
            .and_then(|mut f| f.read_exact(&mut bytes))
            .with_context(|| format!("reading /dev/urandom for {what}"))?;
    }
    let secret = hex::encode(bytes);
    let mut options = std::fs::OpenOptions::new();
    options.write(true).create_new(true);
    #[cfg(unix)]
    {
        use std::os::unix::fs::OpenOptionsExt;
        options.mode(0o600);
    }
    let mut file = options
        .open(path)
        .with_context(|| format!("writing {what} to {}", path.display()))?;
    std::io::Write::write_all(&mut file, format!("{secret}\n").as_bytes())
        .with_context(|| format!("writing {what} to {}", path.display()))?;
    Ok(secret)
}

/// Reads a PEM file.
fn read_pem(path: &Path, what: &str) -> Result<Vec<u8>> {
    std::fs::read(path).with_context(|| format!("reading {what} {}", path.display()))
}

/// Parses `HOST:PORT` (resolving names like `localhost`).
pub(super) fn parse_addr(flag: &str, s: &str) -> Result<std::net::SocketAddr> {
    use std::net::ToSocketAddrs;
    s.to_socket_addrs()
        .with_context(|| format!("{flag} `{s}` is not HOST:PORT"))?
        .next()
        .with_context(|| format!("{flag} `{s}` resolves to no address"))
}

/// `--env-impl`, checked: it overrides the configuration's `env.implementation`.
pub(super) fn env_impl_flag(args: &EvaluatorArgs) -> Result<Option<&str>> {
    match args.distributed.env_impl.as_deref() {
        None => Ok(None),
        Some(implementation) => {
            check_implementation(implementation).map_err(|m| anyhow!("--env-impl {implementation}: {m}"))?;
            Ok(Some(implementation))
        }
    }
}
