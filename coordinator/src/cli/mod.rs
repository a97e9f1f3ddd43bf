//! The `gprl` command: `train`, `eval`, `show`, `bench` and `export`, one module each. Thin: it parses flags into
//! typed options ([`evaluator_options`]), builds the configuration, asks [`crate::placement::evaluator_for`]
//! where episodes run, and calls the engine ([`crate::session`]). Nothing below this module sees a clap type.
//! This file holds the parser's top level, the dispatch and the few helpers several commands share.

mod bench;
mod credential;
mod eval;
mod evaluator;
mod export;
mod show;
mod train;

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{Context, Result};
use clap::{Parser, Subcommand};

pub use bench::{BenchArgs, PYTHON_US_PER_STEP};
pub use credential::CredentialArgs;
pub use eval::{EvalArgs, Evaluation, evaluate};
pub use evaluator::{DistributedArgs, EvaluatorArgs, evaluator_options};
pub use export::ExportArgs;
pub use show::ShowArgs;
pub use train::{Ended, Host, TrainArgs, run_hosted};

use evaluator::generated_token;

use crate::console::errln;
use crate::output::policy::PolicyFile;
use crate::output::read_json;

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

/// Entry point of the `gprl` binary.
pub fn main() -> ExitCode {
    ExitCode::from(main_with(std::env::args_os()))
}

/// The `gprl` command with these arguments (the first is the program's name), as the binary runs it, returning
/// its exit status: 0, 1 with the error on stderr, 130 for a run stopped by Ctrl-C (clap exits 2 itself on a
/// bad command line). The Python package's `gprl` entry point calls this.
pub fn main_with<I, T>(args: I) -> u8
where
    I: IntoIterator<Item = T>,
    T: Into<std::ffi::OsString> + Clone,
{
    init_tracing();
    let cli = Cli::parse_from(args);
    // Every command but `train` has one way to succeed.
    let done = |r: Result<ExitCode>| r.map(|_| 0);
    let result = match cli.command {
        Command::Train(a) => train::run_hosted(a, Host::terminal()).map(|ended| match ended {
            Ended::Stopped { signalled: true, .. } => 130,
            _ => 0,
        }),
        Command::Eval(a) => done(eval::run(a)),
        Command::Show(a) => done(show::run(a)),
        Command::Bench(a) => done(bench::run(a)),
        Command::Export(a) => done(export::run(a)),
        Command::Credential(a) => done(credential::run(a)),
    };
    match result {
        Ok(code) => code,
        Err(e) => {
            errln!("error: {e:#}");
            1
        }
    }
}

/// Logs to stderr, filtered by `RUST_LOG` (default: warnings); a second call keeps the first's.
pub fn init_tracing() {
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("warn"));
    // Colour escapes only for a terminal: logs redirected to a file or a pipe stay plain text.
    let _ = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
        .try_init();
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
