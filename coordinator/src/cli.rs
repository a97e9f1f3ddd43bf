//! The `gprl` command: `train`, `eval`, `show`, `bench` and `export`. Thin: it parses flags into typed options
//! ([`evaluator_options`]), builds the configuration, asks [`crate::placement::evaluator_for`] where episodes
//! run, and calls the engine ([`crate::session`]). Nothing below this module sees a clap type.

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

use anyhow::{Context, Result, anyhow, bail};
use clap::{Args, Parser, Subcommand};
use gprl_core::bytecode::{Limits, Program};

use crate::distributed::{ClusterOptions, DEFAULT_HEARTBEAT_MS, DEFAULT_WORKER_WAIT_S, DistributedOptions, EnvRequest};
use crate::output::front::FrontFile;
use crate::output::policy::PolicyFile;
use crate::output::run_info::RunInfo;
use crate::output::tensorboard::TensorBoardLog;
use crate::output::{RunDir, read_json};
use crate::placement::{EvaluatorOptions, PlacementError, evaluator_for, spec_differences, worker_command};
use crate::progress;
use crate::service::identity::CredentialKey;
use crate::service::{SchedulerConfig, TlsIdentity};
use crate::session::{self, RunSummary, StopFlag, TrainOutcome};
use gprl_engine::checkpoint::CHECKPOINT_FILE;
use gprl_engine::config::{AUTO_IMPLEMENTATION, RunConfig, check_implementation};
use gprl_engine::eval::ucb::ReturnStats;
use gprl_engine::eval::{EpisodeJob, PolicyCode};
use gprl_engine::genome::GenomeKind;
use gprl_engine::progress::{GenerationReport, Progress, RunStart, Silent};
use gprl_engine::seeds;

/// Python reference cost of one simulated step on this project's 2-core machine (DEAP + gymnasium in one
/// process, `scripts/baseline/deap_cartpole.py`; see docs/results.md).
pub const PYTHON_US_PER_STEP: f64 = 17.8;

/// gprl: explainable reinforcement learning by multi-objective genetic programming.
#[derive(Debug, Parser)]
#[command(name = "gprl", version, about)]
pub struct Cli {
    /// What to do.
    #[command(subcommand)]
    pub command: Command,
}

/// The subcommands.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// Evolve a symbolic policy for an environment.
    Train(TrainArgs),
    /// Re-test a saved policy (`policy.json`) on fresh episodes.
    Eval(EvalArgs),
    /// Print a run's Pareto front and chosen policy.
    Show(ShowArgs),
    /// Measure simulated steps per second of the whole evolution loop.
    Bench(BenchArgs),
    /// Write a policy as a standalone Python, C or Rust function (or its formula as LaTeX); `--check` runs
    /// the code and proves it computes the VM's actions.
    Export(ExportArgs),
    /// Issue a worker's credential: its identity when the coordinator verifies results (`--verify-fraction`).
    Credential(CredentialArgs),
}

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
}

/// The typed options of the evaluator flags: addresses parsed, files read, ranges checked, each error naming
/// its flag. `token_dir` is where a generated worker token is kept (the run directory, so a resumed run keeps
/// its workers' token); `None` puts it in the system's temporary directory.
pub fn evaluator_options(args: &EvaluatorArgs, token_dir: Option<&Path>) -> Result<EvaluatorOptions> {
    let d = &args.distributed;
    let distributed = match &d.listen {
        None => None,
        Some(listen) => {
            let mut cluster = ClusterOptions::listening(parse_addr("--listen", listen)?);
            if d.heartbeat_ms < 20 {
                bail!("--heartbeat-ms must be at least 20, got {}", d.heartbeat_ms);
            }
            if !(d.worker_wait.is_finite() && d.worker_wait > 0.0) {
                bail!(
                    "--worker-wait must be a positive number of seconds, got {}",
                    d.worker_wait
                );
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
                eprintln!(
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
            cluster.no_worker_timeout = std::time::Duration::from_secs_f64(d.worker_wait);
            cluster.test_envs = d.test_envs;
            Some(DistributedOptions {
                cluster,
                port_file: d.port_file.clone(),
                events: None,
            })
        }
    };
    Ok(EvaluatorOptions {
        threads: args.threads,
        distributed,
    })
}

/// The file name of a generated worker token.
const GENERATED_TOKEN: &str = "worker-token";

/// The worker token kept in `dir` (the run directory) or, without one, in the temporary directory: read back
/// when it exists (a resumed run keeps its token, so its workers reconnect), else 32 random bytes from the OS,
/// in hex, written readable by the owner only.
fn generated_token(dir: Option<&Path>) -> Result<(String, PathBuf)> {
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
fn create_secret_file(path: &Path, what: &str) -> Result<String> {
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

/// `gprl credential`: prints worker `name`'s credential under the key in `--key`, creating the key first when
/// the file does not exist.
fn credential(a: &CredentialArgs) -> Result<ExitCode> {
    let key = if a.key.exists() {
        gprl_proto::token::read_token_file(&a.key).context("--key")?
    } else {
        let key = create_secret_file(&a.key, "the credential key")?;
        eprintln!(
            "created the credential key {} (give it to the coordinator as --credential-key; keep it secret)",
            a.key.display()
        );
        key
    };
    let credential = CredentialKey::new(key.into_bytes()).issue(&a.name, a.trusted)?;
    println!("{credential}");
    eprintln!("save this line in a file on the worker's machine and start it with gprl-worker --credential-file FILE");
    Ok(ExitCode::SUCCESS)
}

/// Reads a PEM file.
fn read_pem(path: &Path, what: &str) -> Result<Vec<u8>> {
    std::fs::read(path).with_context(|| format!("reading {what} {}", path.display()))
}

/// Parses `HOST:PORT` (resolving names like `localhost`).
fn parse_addr(flag: &str, s: &str) -> Result<std::net::SocketAddr> {
    use std::net::ToSocketAddrs;
    s.to_socket_addrs()
        .with_context(|| format!("{flag} `{s}` is not HOST:PORT"))?
        .next()
        .with_context(|| format!("{flag} `{s}` resolves to no address"))
}

/// `--env-impl`, checked: it overrides the configuration's `env.implementation`.
fn env_impl_flag(args: &EvaluatorArgs) -> Result<Option<&str>> {
    match args.distributed.env_impl.as_deref() {
        None => Ok(None),
        Some(implementation) => {
            check_implementation(implementation).map_err(|m| anyhow!("--env-impl {implementation}: {m}"))?;
            Ok(Some(implementation))
        }
    }
}

/// `gprl train`.
#[derive(Debug, Args)]
pub struct TrainArgs {
    /// Gymnasium id of the environment, e.g. CartPole-v1 (or env.id in the config file).
    #[arg(long)]
    pub env: Option<String>,
    /// A TOML file with settings merged over the environment's preset.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// The run seed (overrides the config file's).
    #[arg(long)]
    pub seed: Option<u64>,
    /// The genome: tree (tree GP, the default) or linear (linear GP, with its own preset); overrides the config
    /// file's genome.kind.
    #[arg(long, value_parser = ["tree", "linear"])]
    pub genome: Option<String>,
    /// The run directory (default runs/<env>-<seed>).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Print the effective configuration as TOML and exit.
    #[arg(long)]
    pub print_config: bool,
    /// Continue the checkpointed run in this directory.
    #[arg(long, conflicts_with_all = ["env", "config", "seed", "genome", "out", "print_config"])]
    pub resume: Option<PathBuf>,
    /// The run's total generations (overrides evolution.generations). With --resume: take a stopped or
    /// finished run on to this many generations, or end a stopped one at a generation it has reached; the
    /// result is the run started with this total (see docs/runs.md).
    #[arg(long, value_name = "N")]
    pub generations: Option<u32>,
    /// Stop (with a valid checkpoint) after this generation completes (for testing resume).
    #[arg(long, hide = true)]
    pub stop_after_generations: Option<u32>,
    /// Write no TensorBoard event files (by default each session adds one to the run directory's tb/).
    #[arg(long)]
    pub no_tensorboard: bool,
    /// Serve a live page of the run at http://HOST:PORT/ (port 0 picks a free port; the address is printed as
    /// `page on http://HOST:PORT/`). An address other than loopback requires the run's token (see docs/runs.md).
    #[arg(long, value_name = "HOST:PORT")]
    pub http: Option<String>,
    /// The evaluator.
    #[command(flatten)]
    pub evaluator: EvaluatorArgs,
}

/// `gprl eval`.
#[derive(Debug, Args)]
pub struct EvalArgs {
    /// The policy file written by `gprl train`.
    pub policy: PathBuf,
    /// Number of episodes.
    #[arg(long, default_value_t = 1000)]
    pub episodes: u64,
    /// Seed of the episode stream (default: the one `gprl train` tested with, which reproduces
    /// `test_mean` when the episode count is the same).
    #[arg(long)]
    pub seed: Option<u64>,
    /// The evaluator.
    #[command(flatten)]
    pub evaluator: EvaluatorArgs,
}

/// `gprl show`.
#[derive(Debug, Args)]
pub struct ShowArgs {
    /// A run directory.
    pub dir: PathBuf,
    /// Serve the run's page at http://HOST:PORT/ until Ctrl-C instead of printing (finished or interrupted runs).
    #[arg(long, value_name = "HOST:PORT")]
    pub http: Option<String>,
}

/// `gprl credential`.
#[derive(Debug, Args)]
pub struct CredentialArgs {
    /// The worker's identity (1 to 64 letters, digits, '.', '_' or '-'), named in the coordinator's log.
    pub name: String,
    /// The coordinator's credential key (`gprl train --credential-key FILE`); created, readable by its owner
    /// only, when it does not exist.
    #[arg(long, value_name = "FILE")]
    pub key: PathBuf,
    /// Make the worker a trusted referee: its result alone settles a replicated episode. Only for a machine as
    /// trustworthy as the coordinator's own.
    #[arg(long)]
    pub trusted: bool,
}

/// `gprl bench`.
#[derive(Debug, Args)]
pub struct BenchArgs {
    /// Environment whose preset runs.
    #[arg(long, default_value = "CartPole-v1")]
    pub env: String,
    /// Generations (default: the preset's).
    #[arg(long)]
    pub generations: Option<u32>,
    /// The run seed.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// The evaluator.
    #[command(flatten)]
    pub evaluator: EvaluatorArgs,
}

/// `gprl export`.
#[derive(Debug, Args)]
pub struct ExportArgs {
    /// The policy file written by `gprl train`, or its run directory.
    pub policy: PathBuf,
    /// The language: python, c, rust or latex (with `--check`: only this one; default all code languages).
    #[arg(long)]
    pub lang: Option<String>,
    /// The formula as LaTeX (the same as `--lang latex`).
    #[arg(long, conflicts_with = "lang")]
    pub latex: bool,
    /// Write to this file instead of standard output (with `--check`: write it, then check it).
    #[arg(short, long)]
    pub output: Option<PathBuf>,
    /// Run the exported code with the installed toolchains and compare every action with the VM's.
    #[arg(long)]
    pub check: bool,
    /// With `--check`: check this file (in the language of `--lang` or its extension) instead of a fresh export.
    #[arg(long, requires = "check", conflicts_with = "output")]
    pub code: Option<PathBuf>,
    /// With `--check`: observations taken from episodes (more are added: scaled and special values).
    #[arg(long, default_value_t = crate::export::check::DEFAULT_OBSERVATIONS)]
    pub observations: usize,
}

/// Entry point of the `gprl` binary.
pub fn main() -> ExitCode {
    init_tracing();
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Train(a) => train(a),
        Command::Eval(a) => eval(a),
        Command::Show(a) => show(a),
        Command::Bench(a) => bench(a),
        Command::Export(a) => export(a),
        Command::Credential(a) => credential(&a),
    };
    match result {
        Ok(code) => code,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

/// Logs to stderr, filtered by `RUST_LOG` (default: warnings).
fn init_tracing() {
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("warn"));
    // Colour escapes only for a terminal: logs redirected to a file or a pipe stay plain text.
    let _ = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
        .try_init();
}

/// Sets `stop` on the first Ctrl-C (the run checkpoints and stops at the next batch) and exits on the
/// second. Returns the flag that records whether a signal arrived.
fn install_sigint(stop: &StopFlag) -> Arc<AtomicBool> {
    let got = Arc::new(AtomicBool::new(false));
    let (flag, got2) = (stop.clone(), got.clone());
    let spawned = std::thread::Builder::new().name("gprl-sigint".into()).spawn(move || {
        let Ok(rt) = tokio::runtime::Builder::new_current_thread().enable_all().build() else {
            return;
        };
        rt.block_on(async move {
            if crate::distributed::stop_signal().await {
                got2.store(true, Ordering::SeqCst);
                flag.stop();
                eprintln!("\ninterrupted: stopping after the current batch (Ctrl-C again to quit now)");
                if tokio::signal::ctrl_c().await.is_ok() {
                    std::process::exit(130);
                }
            }
        });
    });
    if let Err(e) = spawned {
        tracing::warn!("cannot watch for Ctrl-C: {e}");
    }
    got
}

/// Stops the run after a given generation (the hidden `--stop-after-generations`).
struct StopAfter {
    /// Where events go.
    inner: Box<dyn Progress>,
    /// The generation after which to stop.
    after: u32,
    /// The flag to set.
    stop: StopFlag,
}

impl Progress for StopAfter {
    fn start(&mut self, s: &RunStart) {
        self.inner.start(s);
    }

    fn generation(&mut self, r: &GenerationReport) {
        self.inner.generation(r);
        if r.generation >= self.after {
            self.stop.stop();
        }
    }

    fn message(&mut self, text: &str) {
        self.inner.message(text);
    }

    fn warning(&mut self, text: &str) {
        self.inner.warning(text);
    }

    fn finish(&mut self) {
        self.inner.finish();
    }

    fn wants_detail(&self) -> bool {
        self.inner.wants_detail()
    }

    fn detail(&mut self, detail: &gprl_engine::progress::GenerationDetail) {
        self.inner.detail(detail);
    }

    fn checkpoint_written(&mut self, generation: u32) -> Option<gprl_engine::progress::Written> {
        self.inner.checkpoint_written(generation)
    }
}

/// The token a page on `http` requires: none on loopback, else `--token-file`'s or the run's generated one.
fn page_token(http: &std::net::SocketAddr, token_file: Option<&Path>, dir: &Path) -> Result<Option<(String, PathBuf)>> {
    if http.ip().is_loopback() {
        return Ok(None);
    }
    match token_file {
        Some(file) => Ok(Some((gprl_proto::token::read_token_file(file)?, file.to_path_buf()))),
        None => generated_token(Some(dir)).map(Some),
    }
}

/// Starts the run's live view in `dir`: `events.jsonl` always, the page with `--http`, worker events from the
/// cluster `opts` will start; `progress` is wrapped to feed it. `/metrics` moves to the page's server when
/// `--metrics` names the same address.
fn live_view(
    a: &TrainArgs,
    dir: &RunDir,
    opts: &mut EvaluatorOptions,
    progress: Box<dyn Progress>,
) -> Result<(crate::web::Live, Box<dyn Progress>)> {
    let http = a.http.as_deref().map(|h| parse_addr("--http", h)).transpose()?;
    let mut live_opts = crate::web::LiveOptions {
        dir: Some(dir.path.clone()),
        http,
        ..crate::web::LiveOptions::default()
    };
    if let Some(addr) = &http {
        let token = page_token(addr, a.evaluator.distributed.token_file.as_deref(), &dir.path)?;
        if let Some((token, path)) = token {
            eprintln!(
                "--http {addr} is reachable from other machines: the page needs the run's token, in {}; open                  http://HOST:{}/?token=TOKEN once (a cookie keeps it)",
                path.display(),
                addr.port()
            );
            live_opts.token = Some(token);
        }
        if let Some(d) = &mut opts.distributed
            && d.cluster.metrics == Some(*addr)
        {
            d.cluster.metrics = None;
            live_opts.metrics = true;
        }
    }
    let live = crate::web::Live::start(live_opts)?;
    if let Some(addr) = live.addr() {
        // A machine-readable line: tests and scripts read the address from it.
        eprintln!("page on http://{addr}/");
    }
    if let Some(d) = &mut opts.distributed {
        d.events = Some(live.worker_sink());
    }
    let progress: Box<dyn Progress> = Box::new(live.progress(progress));
    Ok((live, progress))
}

/// Records how a training call ended in the live view.
fn record_end(live: &crate::web::Live, outcome: &Result<TrainOutcome, session::TrainError>) {
    use crate::web::RunEnd;
    live.ended(match outcome {
        Ok(TrainOutcome::Finished(s)) => RunEnd::Finished {
            policy: s.policy.id,
            test_mean: s.policy.test_mean,
        },
        Ok(TrainOutcome::Stopped { generation }) => RunEnd::Stopped(*generation),
        Err(e) => RunEnd::Failed(e.to_string()),
    });
}

/// `progress`, with each generation also logged to `dir/tb/` unless `off` (`--no-tensorboard`).
fn with_tensorboard(progress: Box<dyn Progress>, dir: &RunDir, off: bool) -> Box<dyn Progress> {
    if off {
        progress
    } else {
        Box::new(TensorBoardLog::new(&dir.path, progress))
    }
}

/// `gprl train`.
fn train(a: TrainArgs) -> Result<ExitCode> {
    let stop = StopFlag::new();
    let progress: Box<dyn Progress> = progress::for_stdout();
    // The live view wraps the reporter; the stop after a generation wraps both.
    let with_stop = |progress: Box<dyn Progress>| -> Box<dyn Progress> {
        match a.stop_after_generations {
            Some(after) => Box::new(StopAfter {
                inner: progress,
                after,
                stop: stop.clone(),
            }),
            None => progress,
        }
    };
    let (outcome, dir, _live) = if let Some(resume) = &a.resume {
        // Locked first: a second resume of the directory stops here, naming the first, before it starts a
        // service or waits for workers.
        let dir = RunDir::new(resume).locked(false)?;
        let mut ck = crate::output::checkpoint::load(&dir)?;
        if let Some(n) = a.generations {
            let finished = session::is_finished(&dir, &ck);
            let previous = ck
                .set_generations(n)
                .map_err(|problem| anyhow!("--generations {n} for {}: {problem}", dir.path.display()))?;
            if n != previous {
                // Saved at once: the run's total is the new one from here on, whether or not a generation follows
                // (a run ended where it stopped commits none).
                crate::output::checkpoint::save(&ck, &dir)?;
                println!(
                    "{}: {previous} → {n} generations{}",
                    dir.path.display(),
                    if finished && n > ck.generation {
                        " (the finished run goes on; its final files are replaced when it finishes)"
                    } else {
                        ""
                    }
                );
            }
        }
        if session::is_finished(&dir, &ck) {
            // Nothing left to do: the outputs stay as the run wrote them.
            println!(
                "{} is a finished run ({} generations of {}); nothing to resume (see it with: gprl show {})",
                dir.path.display(),
                ck.generation,
                ck.env.id,
                dir.path.display()
            );
            return Ok(ExitCode::SUCCESS);
        }
        let mut opts = evaluator_options(&a.evaluator, Some(&dir.path))?;
        let (live, progress) = live_view(&a, &dir, &mut opts, progress)?;
        let progress = with_stop(progress);
        let (_, evaluator) = evaluator_for(&opts, EnvRequest::Known(&ck.env), &stop)?;
        live.set_evaluator(evaluator.clone());
        let signalled = install_sigint(&stop);
        let mut progress = with_tensorboard(progress, &dir, a.no_tensorboard);
        let outcome = session::resume_from(ck, &dir, evaluator.as_ref(), &stop, progress.as_mut());
        record_end(&live, &outcome);
        ((outcome?, signalled), dir, live)
    } else {
        // The parser admits only the names `from_name` knows.
        let genome = a.genome.as_deref().and_then(GenomeKind::from_name);
        let mut cfg = session::load_config(a.env.as_deref(), genome, a.config.as_deref(), a.seed)?;
        if let Some(n) = a.generations {
            cfg.evolution.generations = n;
            cfg.validate()?;
        }
        // The flag overrides the file's env.implementation; the result is what runs, prints and is saved.
        if let Some(implementation) = env_impl_flag(&a.evaluator)? {
            cfg.env.implementation = implementation.to_string();
        }
        if a.print_config {
            print!("{}", cfg.to_toml()?);
            return Ok(ExitCode::SUCCESS);
        }
        // The configuration is valid: now the directory may be created, and locked before anything else waits.
        let dir = a
            .out
            .clone()
            .map_or_else(|| RunDir::default_for(&cfg.env.id, cfg.seed), RunDir::new)
            .locked(true)?;
        let request = EnvRequest::Configured {
            id: &cfg.env.id,
            implementation: &cfg.env.implementation,
        };
        let mut opts = evaluator_options(&a.evaluator, Some(&dir.path))?;
        let (live, progress) = live_view(&a, &dir, &mut opts, progress)?;
        let progress = with_stop(progress);
        let (env, evaluator) = evaluator_for(&opts, request, &stop)?;
        live.set_evaluator(evaluator.clone());
        let signalled = install_sigint(&stop);
        let mut progress = with_tensorboard(progress, &dir, a.no_tensorboard);
        let outcome = session::train(&cfg, &env, evaluator.as_ref(), &dir, &stop, progress.as_mut());
        record_end(&live, &outcome);
        ((outcome?, signalled), dir, live)
    };
    let (outcome, signalled) = outcome;
    match outcome {
        TrainOutcome::Finished(summary) => {
            print_summary(&summary, &dir.path);
            Ok(ExitCode::SUCCESS)
        }
        TrainOutcome::Stopped { generation } => {
            match generation {
                Some(g) => println!(
                    "stopped after generation {g}; continue with: {}",
                    resume_command(&dir.path, &a.evaluator)
                ),
                None => println!("stopped before the initial population was evaluated; nothing to resume"),
            }
            Ok(if signalled.load(Ordering::SeqCst) {
                ExitCode::from(130)
            } else {
                ExitCode::SUCCESS
            })
        }
    }
}

/// The command that continues a stopped run: `gprl train --resume DIR` with the evaluator flags this run was
/// started with, so that a distributed run resumes distributed (without `--listen` it would quietly resume
/// on in-process workers, and its remote workers would wait for nothing).
fn resume_command(dir: &Path, e: &EvaluatorArgs) -> String {
    let d = &e.distributed;
    let mut flags: Vec<(&str, String)> = Vec::new();
    if let Some(threads) = e.threads {
        flags.push(("threads", threads.to_string()));
    }
    if let Some(listen) = &d.listen {
        flags.push(("listen", listen.clone()));
    }
    if let Some(n) = d.local_workers {
        flags.push(("local-workers", n.to_string()));
    }
    let files = [
        ("token-file", &d.token_file),
        ("credential-key", &d.credential_key),
        ("tls-cert", &d.tls_cert),
        ("tls-key", &d.tls_key),
        ("port-file", &d.port_file),
    ];
    for (flag, file) in files {
        if let Some(file) = file {
            flags.push((flag, file.display().to_string()));
        }
    }
    if let Some(metrics) = &d.metrics {
        flags.push(("metrics", metrics.clone()));
    }
    if d.insecure {
        flags.push(("insecure", String::new()));
    }
    if d.verify_fraction > 0.0 {
        flags.push(("verify-fraction", d.verify_fraction.to_string()));
    }
    if d.heartbeat_ms != DEFAULT_HEARTBEAT_MS {
        flags.push(("heartbeat-ms", d.heartbeat_ms.to_string()));
    }
    if d.worker_wait != DEFAULT_WORKER_WAIT_S {
        flags.push(("worker-wait", d.worker_wait.to_string()));
    }
    let mut command = format!("gprl train --resume {}", dir.display());
    for (flag, value) in flags {
        if value.is_empty() {
            command.push_str(&format!(" --{flag}"));
        } else {
            command.push_str(&format!(" --{flag} {value}"));
        }
    }
    command
}

/// The final summary on the terminal.
fn print_summary(s: &RunSummary, dir: &Path) {
    let p = &s.policy;
    let r = &s.run;
    println!(
        "{} seed {}: {} generations, {} episodes, {} steps in {:.1} s ({}, {:.2e} steps/s)",
        r.env, r.seed, r.generations, r.episodes, r.steps, r.wall_seconds, r.evaluator, r.steps_per_second
    );
    println!(
        "chosen policy #{} (complexity {}, features: {}; training mean {:.2} over {} episodes):",
        p.id,
        p.complexity,
        if p.features.is_empty() {
            "none".to_string()
        } else {
            p.features.join(", ")
        },
        p.train_mean,
        p.train_evaluations
    );
    for line in p.formula.lines() {
        println!("    {line}");
    }
    println!(
        "test: {:.2} ± {:.2} over {} fresh episodes{}",
        p.test_mean,
        p.test_std,
        p.test_episodes,
        invalid_note(p.test_invalid_episodes)
    );
    if let Some(line) = crate::output::report::means_line(p) {
        println!("{line}");
    }
    if r.invalid_policies > 0 {
        println!(
            "{} policies were dropped as invalid ({} episodes returned NaN, an infinity or beyond ±1e100)",
            r.invalid_policies, r.invalid_episodes
        );
    }
    let members: usize = s.front.front.iter().map(|e| 1 + e.duplicates).sum();
    println!(
        "Pareto front: {} distinct policies ({members} members); outputs in {}",
        s.front.front.len(),
        dir.display()
    );
}

/// `(k of them NaN, infinite or beyond ±1e100, not in the mean)` for `k` > 0 rejected returns, else nothing.
fn invalid_note(k: u64) -> String {
    if k == 0 {
        String::new()
    } else {
        format!(" ({k} of them NaN, infinite or beyond ±1e100, not in the mean)")
    }
}

/// Reads the policy file at `path` and checks it against its genome ([`PolicyFile::verify`]); returns it with
/// the bytecode to run.
fn verified_policy(path: &Path) -> Result<(PolicyFile, Vec<u8>)> {
    let policy: PolicyFile = read_json(path)?;
    let bytes = policy
        .verify()
        .with_context(|| format!("{}: the policy does not match itself", path.display()))?;
    Ok((policy, bytes))
}

/// Episodes `gprl eval` hands the evaluator at once: the jobs of a long evaluation are made batch by batch, so
/// `--episodes 1000000000000` costs time, not memory.
const EVAL_BATCH: u64 = 10_000;

/// `gprl eval`.
fn eval(a: EvalArgs) -> Result<ExitCode> {
    let (policy, bytes) = verified_policy(&a.policy)?;
    let program = Program::decode(&bytes, &Limits::default())
        .with_context(|| format!("{}: invalid bytecode", a.policy.display()))?;
    gprl_core::episode::check_fits(&program, &policy.env).with_context(|| format!("{}", a.policy.display()))?;
    if a.episodes == 0 {
        bail!("--episodes must be at least 1");
    }
    env_impl_flag(&a.evaluator)?;
    let opts = evaluator_options(&a.evaluator, None)?;
    // Distributed: the cluster is told the exact spec, so only workers registering the policy's environment
    // (id, implementation, version and spaces) get its episodes. Embedded: gprl's native copy must be it.
    let hint = || {
        format!(
            "evaluate it on workers that register it: gprl eval {} --listen HOST:PORT --local-workers 0, and start \
             `{} --coordinator http://HOST:PORT`",
            a.policy.display(),
            worker_command(&policy.env.implementation)
        )
    };
    let (env, evaluator) = match evaluator_for(&opts, EnvRequest::Known(&policy.env), &StopFlag::new()) {
        Ok(placed) => placed,
        Err(PlacementError::NativeDiffers { wanted, native }) => bail!(
            "{}: the policy was trained on {wanted} but this gprl's native {} differs in {}; {}",
            a.policy.display(),
            native.id,
            spec_differences(&wanted, &native),
            hint()
        ),
        Err(PlacementError::NotNative { .. }) => bail!(
            "{}: the policy was trained on {}, which gprl has no native copy of; {}",
            a.policy.display(),
            policy.env,
            hint()
        ),
        Err(e) => return Err(e.into()),
    };
    let code = Arc::new(PolicyCode::new(bytes));
    let seed = a.seed.unwrap_or(policy.test_seed);
    let t0 = Instant::now();
    let (mut stats, mut steps) = (ReturnStats::default(), 0u64);
    let mut start = 0;
    while start < a.episodes {
        let end = start.saturating_add(EVAL_BATCH).min(a.episodes);
        let jobs: Vec<EpisodeJob> = (start..end)
            .map(|i| EpisodeJob {
                policy: code.clone(),
                seed: seeds::test_seed(seed, policy.id, i),
                descriptor_indices: Vec::new(),
            })
            .collect();
        for r in evaluator.evaluate(&env, &jobs)? {
            stats.push(r.episode_return);
            steps = steps.saturating_add(r.steps);
        }
        start = end;
    }
    // Verified above: this is the formula of the bytecode that ran.
    println!("{}", policy.formula);
    println!(
        "{}: {:.2} ± {:.2} over {} episodes{} (seed {seed}; {steps} steps in {:.2} s)",
        env.id,
        stats.mean,
        stats.std(),
        stats.episodes(),
        invalid_note(stats.rejected),
        t0.elapsed().as_secs_f64()
    );
    if a.seed.is_none_or(|s| s == policy.test_seed) && a.episodes == policy.test_episodes {
        let same = stats.mean == policy.test_mean && stats.rejected == policy.test_invalid_episodes;
        println!(
            "recorded test mean {:.2}: {}",
            policy.test_mean,
            if same { "reproduced exactly" } else { "DIFFERENT" }
        );
    }
    Ok(ExitCode::SUCCESS)
}

/// Why `dir` has no results to show: not a directory, not a run, or a run that has not finished.
fn not_shown(dir: &RunDir) -> anyhow::Error {
    let shown = dir.path.display();
    if !dir.path.is_dir() {
        return anyhow!("{shown}: no such directory");
    }
    if dir.file(CHECKPOINT_FILE).exists() {
        return match crate::output::checkpoint::load(dir) {
            Ok(ck) => anyhow!(
                "run not finished (generation {} of {}); resume with `gprl train --resume {shown}`",
                ck.generation,
                ck.config.evolution.generations
            ),
            Err(e) => anyhow!("run not finished, and {e}"),
        };
    }
    if dir.file("config.toml").exists() {
        return anyhow!(
            "run not finished (stopped before the initial population was evaluated, so nothing to resume); start it \
             again with `gprl train --config {} --out {shown}`",
            dir.file("config.toml").display()
        );
    }
    anyhow!("{shown} is not a gprl run directory (no config.toml / checkpoint.json)")
}

/// `gprl show`.
fn show(a: ShowArgs) -> Result<ExitCode> {
    let dir = RunDir::new(&a.dir);
    if let Some(http) = &a.http {
        let addr = parse_addr("--http", http)?;
        let token = page_token(&addr, None, &dir.path)?;
        if let Some((_, path)) = &token {
            eprintln!(
                "--http {addr} is reachable from other machines: the page needs the run's token, in {}; open                  http://HOST:{}/?token=TOKEN once (a cookie keeps it)",
                path.display(),
                addr.port()
            );
        }
        crate::web::show(&dir.path, addr, token.map(|(t, _)| t), |addr| {
            eprintln!("page on http://{addr}/ (Ctrl-C to stop)");
        })?;
        return Ok(ExitCode::SUCCESS);
    }
    if !(dir.file("front.json").exists() && dir.file("policy.json").exists()) {
        return Err(not_shown(&dir));
    }
    let front: FrontFile = dir.read_json("front.json")?;
    let (policy, _) = verified_policy(&dir.file("policy.json"))?;
    // A finished run taken further (`--resume --generations`) keeps its earlier end's files until it ends again.
    if let Ok(ck) = crate::output::checkpoint::load(&dir)
        && ck.config.evolution.generations != front.generations
    {
        println!(
            "note: the run now goes to {} generations (at generation {}; resume with `gprl train --resume {}`); \
             below is its earlier end after {}",
            ck.config.evolution.generations,
            ck.generation,
            dir.path.display(),
            front.generations
        );
    }
    println!(
        "{} seed {} after {} generations",
        front.env, front.seed, front.generations
    );
    println!(
        "{:>10} {:>12} {:>10} {:>6} {:>10} {:>5}  formula",
        "id", "mean", "std", "evals", "complexity", "dups"
    );
    for e in &front.front {
        let formula = e.formula.replace('\n', "; ");
        let mark = if e.chosen { "*" } else { " " };
        println!(
            "{mark}{:>9} {:>12.2} {:>10.2} {:>6} {:>10} {:>5}  {formula}",
            e.id, e.mean, e.std, e.evaluations, e.complexity, e.duplicates
        );
    }
    if front.front.iter().any(|e| e.duplicates > 0) {
        println!("(dups: other front members with the same simplified bytecode, so the same policy, listed once)");
    }
    println!();
    println!(
        "chosen (*): #{} complexity {}, features: {}",
        policy.id,
        policy.complexity,
        policy.features.join(", ")
    );
    for line in policy.formula.lines() {
        println!("    {line}");
    }
    println!(
        "test: {:.2} ± {:.2} over {} episodes{}",
        policy.test_mean,
        policy.test_std,
        policy.test_episodes,
        invalid_note(policy.test_invalid_episodes)
    );
    if let Ok(run) = dir.read_json::<RunInfo>("run.json") {
        println!(
            "run: {} episodes, {} steps, {:.1} s ({})",
            run.episodes, run.steps, run.wall_seconds, run.evaluator
        );
    }
    Ok(ExitCode::SUCCESS)
}

/// `gprl bench`: a whole training run of the preset (selection, variation, compilation, simulation,
/// checkpoints) in a temporary directory; reports training steps per second and the ratio to the Python
/// reference.
fn bench(a: BenchArgs) -> Result<ExitCode> {
    let mut cfg = RunConfig::build(Some(&a.env), None, Some(a.seed))?;
    if let Some(g) = a.generations {
        cfg.evolution.generations = g;
    }
    // The test phase is not part of the loop being measured.
    cfg.test.episodes = 1;
    let request = EnvRequest::Configured {
        id: &cfg.env.id,
        implementation: env_impl_flag(&a.evaluator)?.unwrap_or(AUTO_IMPLEMENTATION),
    };
    let (env, evaluator) = evaluator_for(&evaluator_options(&a.evaluator, None)?, request, &StopFlag::new())?;
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos());
    let tmp = std::env::temp_dir().join(format!("gprl-bench-{}-{nanos}", std::process::id()));
    let dir = RunDir::new(&tmp);
    let stop = StopFlag::new();
    let outcome = session::train(&cfg, &env, evaluator.as_ref(), &dir, &stop, &mut Silent);
    let _ = std::fs::remove_dir_all(&tmp);
    let TrainOutcome::Finished(summary) = outcome? else {
        bail!("the benchmark run was stopped");
    };
    let r = &summary.run;
    let us_per_step = r.train_wall_seconds / r.train_steps as f64 * 1e6;
    println!(
        "{} preset, seed {}, {} generations, {}: {} episodes, {} steps in {:.2} s",
        cfg.env.id,
        cfg.seed,
        cfg.evolution.generations,
        r.evaluator,
        r.train_episodes,
        r.train_steps,
        r.train_wall_seconds
    );
    println!(
        "{:.3e} steps/s = {:.4} µs per simulated step (whole loop); Python reference {PYTHON_US_PER_STEP} µs/step → {:.0}×",
        r.train_steps as f64 / r.train_wall_seconds,
        us_per_step,
        PYTHON_US_PER_STEP / us_per_step
    );
    println!(
        "chosen policy: {} (complexity {}, training mean {:.2})",
        summary.policy.formula, summary.policy.complexity, summary.policy.train_mean
    );
    Ok(ExitCode::SUCCESS)
}

/// `gprl export`: the code (or LaTeX) on standard output or in `-o FILE`; with `--check`, the report of each
/// language and failure unless every language checked gave identical actions.
fn export(a: ExportArgs) -> Result<ExitCode> {
    use crate::export::{self, Lang, check};
    let lang: Option<Lang> = if a.latex {
        Some(Lang::Latex)
    } else {
        a.lang.as_deref().map(str::parse).transpose()?
    };
    let x = export::load(&a.policy).with_context(|| format!("{}", a.policy.display()))?;
    if !a.check {
        let lang = lang.ok_or_else(|| anyhow!("--lang is required: python, c, rust or latex (or --check)"))?;
        let text = export::export(&x, lang)?;
        match &a.output {
            Some(path) => std::fs::write(path, text).with_context(|| format!("cannot write {}", path.display()))?,
            None => print!("{text}"),
        }
        return Ok(ExitCode::SUCCESS);
    }
    if lang == Some(Lang::Latex) {
        bail!("--check runs code: LaTeX is a formula (check python, c or rust)");
    }
    if a.observations == 0 {
        bail!("--observations must be at least 1");
    }
    // The file to check, when it is not a fresh export: --code, or -o once written.
    let given: Option<(PathBuf, Lang)> = match (&a.code, &a.output) {
        (Some(path), _) | (None, Some(path)) => {
            let by_extension = path
                .extension()
                .and_then(|e| e.to_str())
                .and_then(|e| e.parse::<Lang>().ok());
            let l = lang.or(by_extension).ok_or_else(|| {
                anyhow!(
                    "{}: say which language it is with --lang (python, c or rust)",
                    path.display()
                )
            })?;
            if l == Lang::Latex {
                bail!("{}: --check runs code, not LaTeX", path.display());
            }
            if a.code.is_none() {
                std::fs::write(path, export::export(&x, l)?)
                    .with_context(|| format!("cannot write {}", path.display()))?;
            }
            Some((path.clone(), l))
        }
        (None, None) => None,
    };
    let langs: Vec<Lang> = match (&given, lang) {
        (Some((_, l)), _) => vec![*l],
        (None, Some(l)) => vec![l],
        (None, None) => export::CODE_LANGS.to_vec(),
    };
    let obs = check::observations(&x, a.observations);
    println!("{}: {} observations ({})", x.env.id, obs.rows.len(), obs.source);
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos());
    let work = std::env::temp_dir().join(format!("gprl-export-check-{}-{nanos}", std::process::id()));
    let (mut checked, mut failed) = (0, 0);
    for l in langs {
        let code = match &given {
            Some((path, _)) => {
                std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?
            }
            None => export::export(&x, l)?,
        };
        let outcome = check::check(&x, l, &code, &obs, &work.join(l.name()));
        println!("{l} ({}): {outcome}", check::tool(l));
        match outcome {
            check::Outcome::Skipped(_) => {}
            o if o.passed() => checked += 1,
            _ => failed += 1,
        }
    }
    let _ = std::fs::remove_dir_all(&work);
    if failed > 0 {
        bail!("{failed} language(s) did not compute the VM's actions");
    }
    if checked == 0 {
        bail!("no toolchain found (python3, cc, rustc): nothing was checked");
    }
    Ok(ExitCode::SUCCESS)
}
