//! `gprl train`: a new run or `--resume`, with its live view, TensorBoard log, Ctrl-C handling and the final
//! summary on the terminal.

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use anyhow::{Result, anyhow, bail};
use clap::Args;

use super::evaluator::{EvaluatorArgs, env_impl_flag, evaluator_options, parse_addr};
use super::{invalid_note, page_token};
use crate::console::{errln, outln, outp};
use crate::distributed::{DEFAULT_HEARTBEAT_MS, DEFAULT_WORKER_WAIT_S, EnvRequest};
use crate::output::RunDir;
use crate::output::tensorboard::TensorBoardLog;
use crate::placement::{EvaluatorOptions, evaluator_for};
use crate::progress;
use crate::session::{self, RunSummary, Setting, StopFlag, TrainOutcome};
use gprl_engine::genome::GenomeKind;
use gprl_engine::progress::{GenerationReport, Progress, RunStart};

/// `gprl train`.
#[derive(Debug, Args)]
pub struct TrainArgs {
    /// Gymnasium id of the environment, e.g. CartPole-v1 (or env.id in the config file).
    #[arg(long)]
    pub env: Option<String>,
    /// A TOML file with settings merged over the environment's preset.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Set a configuration key over the preset and --config: SECTION.KEY=VALUE with the value in TOML
    /// (`--set evolution.mu=50`, `--set pick.rule='"knee"'`; a bare word is a string); repeatable.
    #[arg(long = "set", value_name = "KEY=VALUE", conflicts_with = "resume")]
    pub set: Vec<Setting>,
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
    /// Spend at most N episodes (training, validation and tuning; the final test is apart): the run gets the
    /// most generations that fit (sets [budget] episodes; see docs/runs.md).
    #[arg(long, value_name = "N", conflicts_with_all = ["generations", "resume"])]
    pub episodes: Option<u64>,
    /// Limit this session's training to a wall-clock time (90s, 30m, 2h; a bare number is seconds): the run
    /// ends at the last generation that fits, then picks and tests as a run of that many generations, with the
    /// same result (see docs/runs.md). The pick and test come after the limit.
    #[arg(long, value_name = "DURATION", value_parser = parse_duration)]
    pub time: Option<Duration>,
    /// Stop (with a valid checkpoint) after this generation completes (for testing resume).
    #[arg(long, hide = true)]
    pub stop_after_generations: Option<u32>,
    /// Print no line per generation (the start, messages and the final summary still print).
    #[arg(long, short)]
    pub quiet: bool,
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

/// `--time`'s value: a positive number of seconds, minutes or hours (`90`, `90s`, `30m`, `1.5h`).
fn parse_duration(text: &str) -> Result<Duration, String> {
    let t = text.trim();
    // The unit is the trailing run of letters (so an exponent, as in 1e3, stays with the number).
    let split = t.trim_end_matches(|c: char| c.is_ascii_alphabetic()).len();
    let (number, unit) = match t.split_at(split) {
        (n, "") => (n, "s"),
        other => other,
    };
    let scale = match unit {
        "s" => 1.0,
        "m" => 60.0,
        "h" => 3600.0,
        _ => return Err(format!("{text:?} has the unit {unit:?}; give s, m or h (90s, 30m, 2h)")),
    };
    match number.trim().parse::<f64>() {
        Ok(x) if x.is_finite() && x > 0.0 && x * scale <= 1e9 => Ok(Duration::from_secs_f64(x * scale)),
        Ok(_) => Err(format!("{text:?} is not a time more than 0 (and at most 1e9 s)")),
        Err(_) => Err(format!("{text:?} is not a duration such as 90s, 30m or 2h")),
    }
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
                errln!("\ninterrupted: stopping after the current batch (Ctrl-C again to quit now)");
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
    let mut token_file = None;
    if let Some(addr) = &http {
        let token = page_token(addr, a.evaluator.distributed.token_file.as_deref(), &dir.path)?;
        if let Some((token, path)) = token {
            token_file = Some(path);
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
    // Said once the page listens: `--http 0.0.0.0:0` has its port only then.
    if let (Some(path), Some(addr)) = (&token_file, live.addr()) {
        errln!(
            "--http {addr} is reachable from other machines: the page needs the run's token, in {}; open \
             http://HOST:{}/?token=TOKEN once (a cookie keeps it)",
            path.display(),
            addr.port()
        );
    }
    if let Some(addr) = live.addr() {
        // A machine-readable line: tests and scripts read the address from it.
        errln!("page on http://{addr}/");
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

/// Who runs `gprl train` and how it reports: the `gprl` binary on a terminal ([`Host::terminal`]), or a host
/// that handles interrupts itself and redirects the console ([`crate::console::redirect`]): the Python package.
#[derive(Clone, Debug)]
pub struct Host {
    /// Set (by the host, or by a signal when `signals`) to stop the run with a checkpoint at its next batch.
    pub stop: StopFlag,
    /// Whether the first Ctrl-C or SIGTERM sets `stop` and the second exits the process (the binary's way).
    pub signals: bool,
    /// Whether each generation's line is the run's status ([`crate::console::Stream::Status`]), redrawn in
    /// place by the host, rather than a bar or a line of its own.
    pub status_line: bool,
}

impl Host {
    /// The `gprl` binary's: signals stop the run, progress as a bar or lines.
    pub fn terminal() -> Host {
        Host {
            stop: StopFlag::new(),
            signals: true,
            status_line: false,
        }
    }
}

/// How `gprl train` ended, for its host.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Ended {
    /// `--print-config` printed the configuration; nothing ran.
    Printed,
    /// The run in this directory has finished (now, or before: a resumed finished run does nothing).
    Finished(PathBuf),
    /// The run stopped before its end.
    Stopped {
        /// Its directory.
        dir: PathBuf,
        /// The last completed generation (`None`: nothing to resume).
        generation: Option<u32>,
        /// Whether a signal stopped it (the binary exits 130).
        signalled: bool,
    },
}

/// `gprl train` for `host`: the same run, files and lines as the binary's.
pub fn run_hosted(a: TrainArgs, host: Host) -> Result<Ended> {
    let stop = host.stop.clone();
    let progress: Box<dyn Progress> = if a.quiet {
        Box::new(progress::Quiet)
    } else if host.status_line {
        Box::new(progress::StatusLine)
    } else {
        progress::for_stdout()
    };
    let watch = |stop: &StopFlag| {
        if host.signals {
            install_sigint(stop)
        } else {
            Arc::new(AtomicBool::new(false))
        }
    };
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
    // The pick's evaluation floor, for the summary's note when the chosen policy is off the front.
    let min_evaluations;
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
                outln!(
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
            outln!(
                "{} is a finished run ({} generations of {}); nothing to resume (see it with: gprl show {})",
                dir.path.display(),
                ck.generation,
                ck.env.id,
                dir.path.display()
            );
            return Ok(Ended::Finished(dir.path.clone()));
        }
        let mut opts = evaluator_options(&a.evaluator, Some(&dir.path))?;
        let (live, progress) = live_view(&a, &dir, &mut opts, progress)?;
        let progress = with_stop(progress);
        let (_, evaluator) = match evaluator_for(&opts, EnvRequest::Known(&ck.env), &stop) {
            Ok(placed) => placed,
            // Stopped while waiting for workers: the run stays where its checkpoint is.
            Err(_) if stop.is_stopped() => return Ok(stopped_waiting(&dir, Some(ck.generation))),
            Err(e) => return Err(e.into()),
        };
        live.set_evaluator(evaluator.clone());
        let signalled = watch(&stop);
        let mut progress = with_tensorboard(progress, &dir, a.no_tensorboard);
        min_evaluations = ck.config.pick.min_evaluations;
        let outcome = session::resume_within(ck, &dir, evaluator.as_ref(), &stop, progress.as_mut(), a.time);
        record_end(&live, &outcome);
        ((outcome?, signalled), dir, live)
    } else {
        // The parser admits only the names `from_name` knows.
        let genome = a.genome.as_deref().and_then(GenomeKind::from_name);
        if a.episodes == Some(0) {
            bail!("--episodes must be at least 1 (leave it out for no budget)");
        }
        // The budget chooses the preset (presets per budget), so it goes in with the file, not after it.
        let mut cfg = session::load_config_with(
            a.env.as_deref(),
            genome,
            a.config.as_deref(),
            a.seed,
            a.episodes,
            &a.set,
        )?;
        if let Some(n) = a.generations {
            cfg.evolution.generations = n;
            cfg.validate()?;
        }
        // The flag overrides the file's env.implementation; the result is what runs, prints and is saved.
        if let Some(implementation) = env_impl_flag(&a.evaluator)? {
            cfg.env.implementation = implementation.to_string();
        }
        if a.print_config {
            outp!("{}", cfg.to_toml()?);
            return Ok(Ended::Printed);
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
        if opts.distributed.is_some()
            && let Some(meant) = gprl_core::envs::close_native_id(&cfg.env.id)
        {
            // Embedded, placement refuses the id with the same hint; distributed, the run would wait for workers
            // that register it, so the likely typo is said before that wait.
            errln!(
                "note: {} is not one of gprl's native environments; did you mean {meant}? The run waits for \
                 workers that register {}",
                cfg.env.id,
                cfg.env.id
            );
        }
        let (env, evaluator) = match evaluator_for(&opts, request, &stop) {
            Ok(placed) => placed,
            Err(_) if stop.is_stopped() => return Ok(stopped_waiting(&dir, None)),
            Err(e) => return Err(e.into()),
        };
        live.set_evaluator(evaluator.clone());
        let signalled = watch(&stop);
        let mut progress = with_tensorboard(progress, &dir, a.no_tensorboard);
        min_evaluations = cfg.pick.min_evaluations;
        let outcome = session::train_within(&cfg, &env, evaluator.as_ref(), &dir, &stop, progress.as_mut(), a.time);
        record_end(&live, &outcome);
        ((outcome?, signalled), dir, live)
    };
    let (outcome, signalled) = outcome;
    match outcome {
        TrainOutcome::Finished(summary) => {
            print_summary(&summary, &dir.path, min_evaluations);
            Ok(Ended::Finished(dir.path.clone()))
        }
        TrainOutcome::Stopped { generation } => {
            match generation {
                Some(g) => outln!(
                    "stopped after generation {g}; continue with: {}",
                    resume_command(&dir.path, &a.evaluator)
                ),
                None => outln!("stopped before the initial population was evaluated; nothing to resume"),
            }
            Ok(Ended::Stopped {
                dir: dir.path.clone(),
                generation,
                signalled: signalled.load(Ordering::SeqCst),
            })
        }
    }
}

/// A run stopped (by its host or a signal) while it waited for workers, before anything ran.
fn stopped_waiting(dir: &RunDir, generation: Option<u32>) -> Ended {
    outln!("stopped while waiting for workers");
    Ended::Stopped {
        dir: dir.path.clone(),
        generation,
        signalled: false,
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
    // Quoted for a POSIX shell where needed (a path with a space pasted bare would be two arguments).
    let quote = |s: &str| shlex::try_quote(s).map_or_else(|_| s.to_string(), |q| q.into_owned());
    let mut command = format!("gprl train --resume {}", quote(&dir.display().to_string()));
    for (flag, value) in flags {
        if value.is_empty() {
            command.push_str(&format!(" --{flag}"));
        } else {
            command.push_str(&format!(" --{flag} {}", quote(&value)));
        }
    }
    command
}

/// The final summary on the terminal.
fn print_summary(s: &RunSummary, dir: &Path, min_evaluations: f64) {
    let p = &s.policy;
    let r = &s.run;
    outln!(
        "{} seed {}: {} generations, {} episodes, {} steps in {:.1} s ({}, {:.2e} steps/s)",
        r.env,
        r.seed,
        r.generations,
        r.episodes,
        r.steps,
        r.wall_seconds,
        r.evaluator,
        r.steps_per_second
    );
    outln!(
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
        outln!("    {line}");
    }
    print_readable(&p.formula, &p.bytecode, &p.env);
    outln!(
        "test: {:.2} ± {:.2} over {} fresh episodes{}",
        p.test_mean,
        p.test_std,
        p.test_episodes,
        invalid_note(p.test_invalid_episodes)
    );
    if let Some(line) = crate::output::report::means_line(p) {
        outln!("{line}");
    }
    if r.invalid_policies > 0 {
        outln!(
            "{} policies were dropped as invalid ({} episodes returned NaN, an infinity or beyond ±1e100)",
            r.invalid_policies,
            r.invalid_episodes
        );
    }
    let members: usize = s.front.front.iter().map(|e| 1 + e.duplicates).sum();
    outln!(
        "Pareto front: {} distinct policies ({members} members); outputs in {}",
        s.front.front.len(),
        dir.display()
    );
    if crate::output::report::chosen_off_front(p.id, &s.front) {
        outln!("note: {}", crate::output::report::off_front_note(Some(min_evaluations)));
    }
}

/// The readable form of a policy under its exact formula ([`crate::export::readable`]), when it reads
/// differently.
pub(super) fn print_readable(formula: &str, bytecode: &str, env: &gprl_core::envs::EnvSpec) {
    if let Some(r) = crate::export::readable::of_bytecode(bytecode, env) {
        let lines = crate::export::readable::lines_under(formula, &r);
        for line in &lines {
            outln!("    {line}");
        }
        if !lines.is_empty() && !r.exact {
            outln!("    (≈: like terms combined and constants folded, so it may round differently from the bytecode)");
        }
    }
}
