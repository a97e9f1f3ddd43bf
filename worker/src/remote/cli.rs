//! The connect mode of the `gprl-worker` command: `gprl-worker --coordinator http://HOST:PORT [--slots N]
//! [--token-file F] [--tls-ca F]`.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use anyhow::{Context, Result, bail};
use clap::Args;

use super::WorkerOptions;
use super::url::check_coordinator_url;

/// Options of the connect mode (given without a subcommand).
#[derive(Debug, Clone, Args)]
pub struct ConnectArgs {
    /// Connect to this coordinator and evaluate its jobs until the run is over, e.g. `http://10.0.0.5:50051`.
    #[arg(long, value_name = "URL")]
    pub coordinator: Option<String>,
    /// Episodes simulated at once (one thread each); default: the number of cores.
    #[arg(long, value_name = "N")]
    pub slots: Option<usize>,
    /// A file holding the run's shared token (surrounding whitespace is ignored).
    #[arg(long, value_name = "FILE")]
    pub token_file: Option<PathBuf>,
    /// A file holding this worker's credential, the line `gprl credential` printed: its identity when the
    /// coordinator verifies results (surrounding whitespace is ignored).
    #[arg(long, value_name = "FILE")]
    pub credential_file: Option<PathBuf>,
    /// PEM file of the authority that signed the coordinator's certificate (use an https:// URL).
    #[arg(long, value_name = "FILE")]
    pub tls_ca: Option<PathBuf>,
    /// The name to check the coordinator's certificate against (default: the URL's host).
    #[arg(long, value_name = "NAME")]
    pub tls_domain: Option<String>,
    /// Seconds to keep retrying an unreachable coordinator before giving up.
    #[arg(long, value_name = "SECONDS", default_value_t = 300.0)]
    pub reconnect_timeout: f64,
    /// Also offer the `gprl-test/*` environments (for tests and benchmarks).
    #[arg(long)]
    pub test_envs: bool,
    /// The name shown in the coordinator's logs (default: HOST:PID).
    #[arg(long, value_name = "NAME")]
    pub name: Option<String>,
    /// Fail the first N test-environment episodes with a retryable error (tests of the coordinator's retries).
    #[arg(long, value_name = "N", default_value_t = 0, hide = true, requires = "test_envs")]
    pub flaky_test_episodes: u32,
}

/// Reads a token file: its contents without surrounding whitespace, which must not be empty.
pub fn read_token(path: &std::path::Path) -> Result<String> {
    Ok(gprl_proto::token::read_token_file(path)?)
}

/// Turns the arguments into worker options (reading the token and CA files).
pub fn options(args: &ConnectArgs) -> Result<WorkerOptions> {
    let Some(url) = &args.coordinator else {
        bail!("no subcommand given: pass one (see --help), or --coordinator URL to work for a coordinator");
    };
    // A malformed URL is reported before anything else happens (nothing is printed as if it connected).
    check_coordinator_url(url)?;
    let mut opts = WorkerOptions::new(url.clone());
    if let Some(slots) = args.slots {
        if slots == 0 || slots > 4096 {
            bail!("--slots must be between 1 and 4096, got {slots}");
        }
        opts.slots = slots;
    }
    if let Some(path) = &args.token_file {
        opts.token = Some(read_token(path)?);
    }
    if let Some(path) = &args.credential_file {
        opts.credential = Some(read_token(path).context("--credential-file")?);
    }
    if let Some(path) = &args.tls_ca {
        opts.tls_ca_pem =
            Some(std::fs::read(path).with_context(|| format!("reading CA certificate {}", path.display()))?);
    }
    opts.tls_domain = args.tls_domain.clone();
    if !(args.reconnect_timeout.is_finite() && args.reconnect_timeout >= 0.0) {
        bail!(
            "--reconnect-timeout must be a non-negative number of seconds, got {}",
            args.reconnect_timeout
        );
    }
    opts.reconnect_timeout = Duration::from_secs_f64(args.reconnect_timeout);
    opts.test_envs = args.test_envs;
    opts.flaky_test_episodes = args.flaky_test_episodes;
    if let Some(name) = &args.name {
        opts.name = name.clone();
    }
    Ok(opts)
}

/// Runs the connect mode: exit status 0 when the coordinator ended the run, non-zero with a message otherwise.
pub fn connect_command(args: &ConnectArgs) -> Result<ExitCode> {
    let opts = options(args)?;
    // Log lines (registration, reconnects) go to stderr; RUST_LOG refines them. Another subscriber may
    // already be installed by an embedding program, which is fine.
    let _ = tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info")),
        )
        .with_writer(std::io::stderr)
        // Colours only on a terminal: a log file or a pipe gets plain text.
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
        .try_init();
    eprintln!(
        "gprl-worker: connecting to {} with {} slot(s) as {}",
        opts.coordinator, opts.slots, opts.name
    );
    match super::run(opts) {
        Ok(report) => {
            eprintln!(
                "gprl-worker: run over; returned {} results in {} session(s)",
                report.results, report.sessions
            );
            Ok(ExitCode::SUCCESS)
        }
        Err(e) => Err(e.into()),
    }
}
