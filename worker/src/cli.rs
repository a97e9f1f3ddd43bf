//! The `gprl-worker` command line: one subcommand per job (`conformance`, `run`, `envs`; more are added as
//! [`Command`] variants). The binary's `main` only calls [`main`].

use anyhow::{Context, Result, bail};
use clap::{Args, Parser, Subcommand};
use gprl_core::bytecode::{Limits, Program, Vm};
use gprl_core::conformance::{self, Tolerances};
use gprl_core::envs::{self, ActionSpace};
use gprl_core::episode::{check_fits, run_episode};
use gprl_core::rng::derive_seed;
use std::path::PathBuf;
use std::process::ExitCode;

/// gprl's worker: runs policy bytecode on gymnasium-exact native environments.
#[derive(Debug, Parser)]
#[command(name = "gprl-worker", version, about)]
pub struct Cli {
    /// What to do; without a subcommand, `--coordinator URL` connects to a coordinator and works for it.
    #[command(subcommand)]
    pub command: Option<Command>,
    /// The connect mode's options (`--coordinator`, `--slots`, `--token-file`, `--tls-ca`, …).
    #[command(flatten)]
    pub connect: crate::remote::cli::ConnectArgs,
}

/// The subcommands.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// Replay gymnasium traces against the native environments; exits non-zero if any trace fails.
    Conformance(ConformanceArgs),
    /// Run a bytecode policy on a native environment and print its returns.
    Run(RunArgs),
    /// List the native environments and their spaces.
    Envs,
    /// Print a bytecode program as text, one instruction per line.
    Disasm(DisasmArgs),
}

/// Arguments of `gprl-worker disasm`.
#[derive(Debug, Args)]
pub struct DisasmArgs {
    /// The program: raw bytecode, its hex (as in `proto/testdata/vm_vectors.json`), or a run's `policy.json`.
    #[arg(value_name = "FILE")]
    pub file: PathBuf,
    /// Name the inputs after this native environment's observations (and check that the program fits it).
    #[arg(long)]
    pub env: Option<String>,
}

/// Arguments of `gprl-worker conformance`.
#[derive(Debug, Args)]
pub struct ConformanceArgs {
    /// Largest allowed absolute deviation of next state and reward.
    #[arg(long, default_value_t = Tolerances::default().state)]
    pub tol: f64,
    /// Largest allowed absolute deviation of the observation.
    #[arg(long = "obs-tol", default_value_t = Tolerances::default().obs)]
    pub obs_tol: f64,
    /// Trace files (JSON Lines, from `py-worker/tools/record_traces.py`).
    #[arg(required = true, value_name = "TRACE.jsonl")]
    pub traces: Vec<PathBuf>,
}

/// Arguments of `gprl-worker run`.
#[derive(Debug, Args)]
pub struct RunArgs {
    /// The native environment id, e.g. `CartPole-v1` (default: the one a `policy.json` names).
    #[arg(long)]
    pub env: Option<String>,
    /// The policy: raw bytecode, its hex, or a run's `policy.json`.
    #[arg(long)]
    pub policy: PathBuf,
    /// Number of episodes.
    #[arg(long, default_value_t = 10)]
    pub episodes: u32,
    /// Base seed: episode `i` starts from seed `derive_seed([seed, i])`.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
}

/// Parses the command line, runs the subcommand and reports errors on stderr.
pub fn main() -> ExitCode {
    let cli = Cli::parse();
    let outcome = match cli.command {
        Some(command) => dispatch(command),
        None => crate::remote::cli::connect_command(&cli.connect),
    };
    match outcome {
        Ok(code) => code,
        Err(e) => {
            eprintln!("gprl-worker: error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

/// Runs one subcommand.
pub fn dispatch(command: Command) -> Result<ExitCode> {
    match command {
        Command::Conformance(args) => conformance_command(&args),
        Command::Run(args) => run_command(&args),
        Command::Envs => envs_command(),
        Command::Disasm(args) => disasm_command(&args),
    }
}

/// `disasm`: decode the file (raw bytes, or hex text) and print the hash and the disassembly.
fn disasm_command(args: &DisasmArgs) -> Result<ExitCode> {
    let bytes = read_policy_bytes(&args.file)?;
    let program =
        Program::decode(&bytes, &Limits::default()).with_context(|| format!("decoding {}", args.file.display()))?;
    let names = match &args.env {
        Some(id) => {
            let env = envs::make(id)?;
            check_fits(&program, env.spec()).with_context(|| format!("{} does not fit {id}", args.file.display()))?;
            Some(env.spec().obs_names.clone())
        }
        None => None,
    };
    println!("; sha256 {}", gprl_core::bytecode::validate::program_hash(&bytes));
    let text = gprl_core::bytecode::disassemble(&program, names.as_deref());
    println!("{}", text.trim_end());
    Ok(ExitCode::SUCCESS)
}

/// Reads a policy file in any of the forms gprl writes: raw bytecode, its hex, or a JSON object with a
/// `bytecode` hex field (a run's `policy.json`). Raw bytecode starts with the magic; anything else is tried as
/// JSON, then as hex, and if both fail the decoder reports the bad magic of the raw bytes.
fn read_policy_bytes(path: &std::path::Path) -> Result<Vec<u8>> {
    let raw = std::fs::read(path).with_context(|| format!("reading policy {}", path.display()))?;
    if raw.starts_with(&gprl_core::bytecode::MAGIC) {
        return Ok(raw);
    }
    let Ok(text) = std::str::from_utf8(&raw) else {
        return Ok(raw);
    };
    if text.trim_start().starts_with('{') {
        let value: serde_json::Value =
            serde_json::from_str(text).with_context(|| format!("parsing {} as JSON", path.display()))?;
        let hex_text = value["bytecode"]
            .as_str()
            .with_context(|| format!("{}: no \"bytecode\" string field", path.display()))?;
        return hex::decode(hex_text.trim())
            .with_context(|| format!("{}: the \"bytecode\" field is not hex", path.display()));
    }
    Ok(hex::decode(text.trim()).unwrap_or(raw))
}

/// The environment id a run's `policy.json` names (`env.id`), for `run` without `--env`.
fn policy_env(path: &std::path::Path) -> Result<String> {
    let text = std::fs::read_to_string(path).ok();
    let value: Option<serde_json::Value> = text.and_then(|t| serde_json::from_str(&t).ok());
    match value.as_ref().and_then(|v| v["env"]["id"].as_str()) {
        Some(id) => Ok(id.to_string()),
        None => bail!(
            "{} names no environment (only a run's policy.json does): give one with --env",
            path.display()
        ),
    }
}

/// `conformance`: one line per trace, failure if any trace fails.
fn conformance_command(args: &ConformanceArgs) -> Result<ExitCode> {
    for (name, value) in [("--tol", args.tol), ("--obs-tol", args.obs_tol)] {
        if value.is_nan() || value < 0.0 {
            bail!("{name} must be a non-negative number, got {value}");
        }
    }
    let tolerances = Tolerances {
        state: args.tol,
        obs: args.obs_tol,
    };
    let mut all_passed = true;
    for path in &args.traces {
        let report = conformance::check_trace_file(path, tolerances)?;
        println!("{report}");
        all_passed &= report.passed();
    }
    Ok(if all_passed {
        ExitCode::SUCCESS
    } else {
        ExitCode::FAILURE
    })
}

/// `run`: decode and check the policy, run the episodes, print mean ± std and each return.
fn run_command(args: &RunArgs) -> Result<ExitCode> {
    if args.episodes == 0 {
        bail!("--episodes must be at least 1");
    }
    let bytes = read_policy_bytes(&args.policy)?;
    let id = match &args.env {
        Some(id) => id.clone(),
        None => policy_env(&args.policy)?,
    };
    let mut env = envs::make(&id)?;
    let program = Program::decode(&bytes, &Limits::default())
        .with_context(|| format!("decoding policy {}", args.policy.display()))?;
    check_fits(&program, env.spec()).with_context(|| format!("policy {} does not fit {id}", args.policy.display()))?;
    let mut vm = Vm::new(&program);
    let mut returns = Vec::with_capacity(args.episodes as usize);
    let mut steps = Vec::with_capacity(args.episodes as usize);
    for i in 0..args.episodes {
        let outcome = run_episode(&mut vm, env.as_mut(), derive_seed(&[args.seed, u64::from(i)]), &[]);
        returns.push(outcome.episode_return);
        steps.push(outcome.steps);
    }
    let n = returns.len() as f64;
    let mean = returns.iter().sum::<f64>() / n;
    // Population standard deviation, as numpy's default `std`.
    let std = (returns.iter().map(|r| (r - mean) * (r - mean)).sum::<f64>() / n).sqrt();
    println!(
        "{} on {}: mean return {mean:.4} ± {std:.4} over {} episodes (seed {})",
        args.policy.display(),
        env.spec(),
        returns.len(),
        args.seed
    );
    for (i, (r, s)) in returns.iter().zip(&steps).enumerate() {
        println!("episode {i}: return {r} in {s} steps");
    }
    Ok(ExitCode::SUCCESS)
}

/// `envs`: one block per native environment.
fn envs_command() -> Result<ExitCode> {
    for spec in envs::native_specs() {
        println!("{spec}");
        println!("  observation: {}", spec.obs_names.join(", "));
        match &spec.action {
            ActionSpace::Discrete { n, names } => println!("  action: discrete {n}: {}", names.join(", ")),
            ActionSpace::Box { low, high, names } => {
                let dims: Vec<String> = names
                    .iter()
                    .zip(low.iter().zip(high))
                    .map(|(name, (lo, hi))| format!("{name} [{lo}, {hi}]"))
                    .collect();
                println!("  action: box: {}", dims.join(", "));
            }
        }
        println!("  max episode steps: {}", spec.max_episode_steps);
    }
    Ok(ExitCode::SUCCESS)
}
