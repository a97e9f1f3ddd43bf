//! The `gprl` command: `train`, `eval`, `show` and `bench`. Thin: it parses flags, builds the
//! configuration and one evaluator ([`make_evaluator`]), and calls the engine ([`crate::evolve`]).

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

use anyhow::{Context, Result, anyhow, bail};
use clap::{Args, Parser, Subcommand};
use gprl_core::bytecode::{Limits, Program};
use gprl_core::envs::{self, EnvSpec};

use crate::checkpoint::{CHECKPOINT_FILE, Checkpoint};
use crate::config::{AUTO_IMPLEMENTATION, RunConfig, check_implementation};
use crate::embedded::EmbeddedEvaluator;
use crate::evaluator::{EpisodeJob, Evaluator, PolicyCode};
use crate::evolve::{self, RunSummary, StopFlag, TrainOutcome};
use crate::output::front::FrontFile;
use crate::output::policy::PolicyFile;
use crate::output::run_info::RunInfo;
use crate::output::{RunDir, read_json};
use crate::progress::{self, GenerationReport, Progress, RunStart, Silent};
use crate::seeds;
use crate::ucb::ReturnStats;

/// Python reference cost of one simulated step on this project's 2-core machine (DEAP + gymnasium,
/// one process; `shared/peers/README.md`).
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
}

/// Where episodes run. Other evaluators (remote workers) add their flags here.
#[derive(Debug, Clone, Args)]
pub struct EvaluatorArgs {
    /// Evaluation threads (default: the number of cores).
    #[arg(long)]
    pub threads: Option<usize>,
    /// Distributed evaluation (`--listen`, `--local-workers`, `--token-file`, `--tls-*`, `--metrics`).
    #[command(flatten)]
    pub distributed: crate::distributed::DistributedArgs,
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
    /// The run directory (default runs/<env>-<seed>).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Print the effective configuration as TOML and exit.
    #[arg(long)]
    pub print_config: bool,
    /// Continue the checkpointed run in this directory.
    #[arg(long, conflicts_with_all = ["env", "config", "seed", "out", "print_config"])]
    pub resume: Option<PathBuf>,
    /// Stop (with a valid checkpoint) after this generation completes (for testing resume).
    #[arg(long, hide = true)]
    pub stop_after_generations: Option<u32>,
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

/// The evaluator for `env`: the one place that decides where episodes run.
pub fn make_evaluator(args: &EvaluatorArgs, env: &EnvSpec) -> Result<Arc<dyn Evaluator>> {
    if args.distributed.enabled() {
        let stop = StopFlag::new();
        return Ok(crate::distributed::start_from_args(&args.distributed, args.threads, &env.id, Some(env), &stop)?.1);
    }
    if let Some(implementation) = args.distributed.env_impl.as_deref()
        && implementation != AUTO_IMPLEMENTATION
        && implementation != envs::NATIVE_IMPLEMENTATION
    {
        bail!(
            "{} implementation `{implementation}` runs only on remote workers: add --listen HOST:PORT and start \
             workers with `{} --coordinator http://HOST:PORT`",
            env.id,
            worker_command(implementation)
        );
    }
    if envs::make(&env.id).is_err() {
        return Err(not_native(&env.id));
    }
    let threads = args.threads.unwrap_or_else(EmbeddedEvaluator::default_threads);
    if threads == 0 {
        bail!("--threads must be at least 1");
    }
    Ok(Arc::new(EmbeddedEvaluator::new(threads)))
}

/// A training run's environment and evaluator: with `--listen`, a distributed cluster (which may learn the
/// spec from a registering worker); otherwise the embedded evaluator on the native environment. `known` is a
/// resumed run's checkpointed spec.
pub fn run_evaluator(
    args: &EvaluatorArgs,
    env_id: &str,
    known: Option<&EnvSpec>,
    stop: &StopFlag,
) -> Result<(EnvSpec, Arc<dyn Evaluator>)> {
    if args.distributed.enabled() {
        return crate::distributed::start_from_args(&args.distributed, args.threads, env_id, known, stop);
    }
    let env = match known {
        Some(spec) => spec.clone(),
        None => env_spec(env_id)?,
    };
    let evaluator = make_evaluator(args, &env)?;
    Ok((env, evaluator))
}

/// The spec of environment `id` (a native one); for any other id, the error says how to run it on workers.
pub fn env_spec(id: &str) -> Result<EnvSpec> {
    Ok(envs::make(id).map_err(|_| not_native(id))?.spec().clone())
}

/// The worker program that serves environments of `implementation`.
fn worker_command(implementation: &str) -> &'static str {
    if implementation == envs::NATIVE_IMPLEMENTATION || implementation == AUTO_IMPLEMENTATION {
        "gprl-worker"
    } else {
        "gprl-py-worker"
    }
}

/// The error for an environment id gprl has no native copy of: where it can run instead.
fn not_native(id: &str) -> anyhow::Error {
    anyhow!(
        "{id} is not one of gprl's native environments ({}); it runs on Python workers: add --listen HOST:PORT \
         (and --local-workers 0) and start `gprl-py-worker --coordinator http://HOST:PORT` on the machines that \
         have gymnasium",
        envs::NATIVE_IDS.join(", ")
    )
}

/// The fields in which two specs differ, with both values where they are short, e.g.
/// `implementation (gymnasium here, gprl-native there)`.
pub fn spec_differences(policy: &EnvSpec, other: &EnvSpec) -> String {
    let mut out = Vec::new();
    let mut short = |name: &str, a: &dyn std::fmt::Display, b: &dyn std::fmt::Display, differ: bool| {
        if differ {
            out.push(format!("{name} ({a} vs {b})"));
        }
    };
    short("id", &policy.id, &other.id, policy.id != other.id);
    short(
        "implementation",
        &policy.implementation,
        &other.implementation,
        policy.implementation != other.implementation,
    );
    short(
        "version",
        &policy.version,
        &other.version,
        policy.version != other.version,
    );
    short(
        "max_episode_steps",
        &policy.max_episode_steps,
        &other.max_episode_steps,
        policy.max_episode_steps != other.max_episode_steps,
    );
    if policy.obs_names != other.obs_names {
        out.push(format!(
            "obs_names ([{}] vs [{}])",
            policy.obs_names.join(", "),
            other.obs_names.join(", ")
        ));
    }
    if policy.action != other.action {
        out.push(format!("action ({:?} vs {:?})", policy.action, other.action));
    }
    out.join(", ")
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

    fn finish(&mut self) {
        self.inner.finish();
    }
}

/// `gprl train`.
fn train(a: TrainArgs) -> Result<ExitCode> {
    let stop = StopFlag::new();
    let mut progress: Box<dyn Progress> = progress::for_stdout();
    if let Some(after) = a.stop_after_generations {
        progress = Box::new(StopAfter {
            inner: progress,
            after,
            stop: stop.clone(),
        });
    }
    let (outcome, dir) = if let Some(resume) = &a.resume {
        let dir = RunDir::new(resume);
        let ck = Checkpoint::load(&dir)?;
        if evolve::is_finished(&dir, &ck) {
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
        let (_, evaluator) = run_evaluator(&a.evaluator, &ck.env.id, Some(&ck.env), &stop)?;
        let signalled = install_sigint(&stop);
        let outcome = evolve::resume_from(ck, &dir, evaluator.as_ref(), &stop, progress.as_mut())?;
        ((outcome, signalled), dir)
    } else {
        let mut cfg = RunConfig::load(a.env.as_deref(), a.config.as_deref(), a.seed)?;
        // The flag overrides the file's env.implementation; the result is what runs, prints and is saved.
        if let Some(implementation) = &a.evaluator.distributed.env_impl {
            check_implementation(implementation).map_err(|m| anyhow!("--env-impl {implementation}: {m}"))?;
            cfg.env.implementation = implementation.clone();
        }
        if a.print_config {
            print!("{}", cfg.to_toml()?);
            return Ok(ExitCode::SUCCESS);
        }
        let dir = a
            .out
            .clone()
            .map_or_else(|| RunDir::default_for(&cfg.env.id, cfg.seed), RunDir::new);
        let mut evaluator_args = a.evaluator.clone();
        evaluator_args.distributed.env_impl = Some(cfg.env.implementation.clone());
        let (env, evaluator) = run_evaluator(&evaluator_args, &cfg.env.id, None, &stop)?;
        let signalled = install_sigint(&stop);
        let outcome = evolve::train(&cfg, &env, evaluator.as_ref(), &dir, &stop, progress.as_mut())?;
        ((outcome, signalled), dir)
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
    if d.heartbeat_ms != crate::distributed::DEFAULT_HEARTBEAT_MS {
        flags.push(("heartbeat-ms", d.heartbeat_ms.to_string()));
    }
    if d.worker_wait != crate::distributed::DEFAULT_WORKER_WAIT_S {
        flags.push(("worker-wait", d.worker_wait.to_string()));
    }
    let mut command = format!("gprl train --resume {}", dir.display());
    for (flag, value) in flags {
        command.push_str(&format!(" --{flag} {value}"));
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
        "test: {:.2} ± {:.2} over {} fresh episodes",
        p.test_mean, p.test_std, p.test_episodes
    );
    let members: usize = s.front.front.iter().map(|e| 1 + e.duplicates).sum();
    println!(
        "Pareto front: {} distinct policies ({members} members); outputs in {}",
        s.front.front.len(),
        dir.display()
    );
}

/// `gprl eval`.
fn eval(a: EvalArgs) -> Result<ExitCode> {
    let policy: PolicyFile = read_json(&a.policy)?;
    let bytes =
        hex::decode(&policy.bytecode).with_context(|| format!("{}: bytecode is not hex", a.policy.display()))?;
    let program = Program::decode(&bytes, &Limits::default())
        .with_context(|| format!("{}: invalid bytecode", a.policy.display()))?;
    gprl_core::episode::check_fits(&program, &policy.env).with_context(|| format!("{}", a.policy.display()))?;
    if a.episodes == 0 {
        bail!("--episodes must be at least 1");
    }
    let (env, evaluator) = if a.evaluator.distributed.enabled() {
        // The same cluster as `gprl train --listen`, told the exact spec: only workers registering the policy's
        // environment (id, implementation, version and spaces) get its episodes.
        run_evaluator(&a.evaluator, &policy.env.id, Some(&policy.env), &StopFlag::new())?
    } else {
        let hint = format!(
            "evaluate it on workers that register it: gprl eval {} --listen HOST:PORT --local-workers 0, and start \
             `{} --coordinator http://HOST:PORT`",
            a.policy.display(),
            worker_command(&policy.env.implementation)
        );
        match envs::make(&policy.env.id).map(|e| e.spec().clone()) {
            Ok(native) if native == policy.env => {
                let evaluator = make_evaluator(&a.evaluator, &native)?;
                (native, evaluator)
            }
            Ok(native) => bail!(
                "{}: the policy was trained on {} but this gprl's native {} differs in {}; {hint}",
                a.policy.display(),
                policy.env,
                native.id,
                spec_differences(&policy.env, &native)
            ),
            Err(_) => bail!(
                "{}: the policy was trained on {}, which gprl has no native copy of; {hint}",
                a.policy.display(),
                policy.env
            ),
        }
    };
    let code = Arc::new(PolicyCode::new(bytes));
    let seed = a.seed.unwrap_or(policy.test_seed);
    let jobs: Vec<EpisodeJob> = (0..a.episodes)
        .map(|i| EpisodeJob {
            policy: code.clone(),
            seed: seeds::test_seed(seed, policy.id, i),
            descriptor_indices: Vec::new(),
        })
        .collect();
    let t0 = Instant::now();
    let results = evaluator.evaluate(&env, &jobs)?;
    let stats = ReturnStats::of(&results.iter().map(|r| r.episode_return).collect::<Vec<_>>());
    let steps: u64 = results.iter().map(|r| r.steps).sum();
    println!("{}", policy.formula);
    println!(
        "{}: {:.2} ± {:.2} over {} episodes (seed {seed}; {steps} steps in {:.2} s)",
        env.id,
        stats.mean,
        stats.std(),
        stats.n,
        t0.elapsed().as_secs_f64()
    );
    if a.seed.is_none_or(|s| s == policy.test_seed) && a.episodes == policy.test_episodes {
        let same = stats.mean == policy.test_mean;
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
        return match Checkpoint::load(dir) {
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
    if !(dir.file("front.json").exists() && dir.file("policy.json").exists()) {
        return Err(not_shown(&dir));
    }
    let front: FrontFile = dir.read_json("front.json")?;
    let policy: PolicyFile = dir.read_json("policy.json")?;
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
        "test: {:.2} ± {:.2} over {} episodes",
        policy.test_mean, policy.test_std, policy.test_episodes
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
    let env = env_spec(&cfg.env.id)?;
    let evaluator = make_evaluator(&a.evaluator, &env)?;
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos());
    let tmp = std::env::temp_dir().join(format!("gprl-bench-{}-{nanos}", std::process::id()));
    let dir = RunDir::new(&tmp);
    let stop = StopFlag::new();
    let outcome = evolve::train(&cfg, &env, evaluator.as_ref(), &dir, &stop, &mut Silent);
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
