//! The training session: the engine's run ([`gprl_engine::run::Engine`]) in a run directory. It checks what a
//! run needs before it writes anything, takes the directory's lock ([`crate::output::lock`]), which it holds
//! until its last file is written, writes `config.toml`, stores each generation's checkpoint (with `history.csv`
//! and the search's grid files) on a writer thread while the next generation runs, and writes the report after
//! the pick and the test. [`train`] and [`resume`] are library calls that simulate only through an
//! [`Evaluator`], so embedded threads and remote workers are interchangeable; a run is a pure function of its
//! configuration (seed included).

use std::path::Path;
use std::time::{Duration, Instant};

use gprl_core::envs::EnvSpec;
use gprl_engine::checkpoint::{CHECKPOINT_FILE, Checkpoint};
use gprl_engine::config::{ConfigError, RunConfig};
use gprl_engine::dispatch::{self, RunVisitor};
use gprl_engine::eval::Evaluator;
use gprl_engine::genome::{Genome, GenomeKind, Shape};
use gprl_engine::progress::Progress;
use gprl_engine::run::{Context, Engine, Finished, Halt, RunError, Step};
pub use gprl_engine::run::{MAX_INITIAL_BYTES, StopFlag};
use gprl_engine::search::{Grid, Search};

use crate::output::checkpoint::{self as ck_file, CheckpointFileError};
use crate::output::front::FrontFile;
use crate::output::policy::PolicyFile;
use crate::output::report::{self, RunTotals, TestResult, TimeEnd};
use crate::output::run_info::RunInfo;
use crate::output::{self, BackgroundWriter, OutputError, PendingFile, RunDir};

/// How a training call ended.
#[derive(Clone, Debug, PartialEq)]
pub enum TrainOutcome {
    /// All generations ran, the policy was chosen and tested, and every output was written.
    Finished(Box<RunSummary>),
    /// The stop flag was set; the checkpoint holds the last completed generation (`None`: not even the
    /// initial population was completed).
    Stopped {
        /// The last completed generation.
        generation: Option<u32>,
    },
}

/// What a finished run produced (the same data as its output files).
#[derive(Clone, Debug, PartialEq)]
pub struct RunSummary {
    /// `policy.json`.
    pub policy: PolicyFile,
    /// `front.json`.
    pub front: FrontFile,
    /// `run.json`.
    pub run: RunInfo,
}

/// Why training failed.
#[derive(Debug, thiserror::Error)]
pub enum TrainError {
    /// The engine cannot go on (configuration, evaluator, environment, no valid policy, …).
    #[error(transparent)]
    Run(RunError),
    /// A file could not be written or read.
    #[error(transparent)]
    Output(#[from] OutputError),
    /// The checkpoint cannot be resumed.
    #[error(transparent)]
    Checkpoint(#[from] CheckpointFileError),
    /// The output directory already holds a run.
    #[error("{0} already holds a run (checkpoint.json): resume it with --resume or choose another --out")]
    Exists(String),
}

impl TrainError {
    /// The engine's error about the run in `dir` (a checkpoint's problem names its file).
    fn of(e: RunError, dir: &RunDir) -> TrainError {
        match e {
            RunError::Checkpoint(c) => TrainError::Checkpoint(CheckpointFileError::of(dir, c)),
            e => TrainError::Run(e),
        }
    }
}

impl From<ConfigError> for TrainError {
    fn from(e: ConfigError) -> TrainError {
        TrainError::Run(e.into())
    }
}

/// The configuration of a run: the preset of `env` (or of the file's `env.id`) for `genome`, with the file at
/// `path`, the seed and the budget layered over it (`RunConfig::build_with`, which this reads the file for).
pub fn load_config(
    env: Option<&str>,
    genome: Option<GenomeKind>,
    path: Option<&Path>,
    seed: Option<u64>,
    budget: Option<u64>,
) -> Result<RunConfig, ConfigError> {
    let file = path.map(read_config).transpose()?;
    let file = file.as_ref().map(|(name, text)| (name.as_str(), text.as_str()));
    RunConfig::build_with(env, genome, file, seed, budget)
}

/// The configuration file at `path`: its display name (for errors) and its text.
fn read_config(path: &Path) -> Result<(String, String), ConfigError> {
    let name = path.display().to_string();
    match std::fs::read_to_string(path) {
        Ok(text) => Ok((name, text)),
        Err(error) => Err(ConfigError::Read { path: name, error }),
    }
}

/// One `--set KEY=VALUE`: a configuration key and its value, the value as TOML (`50`, `0.5`, `"knee"`), or as a
/// string when it is not TOML (`--set env.implementation=gymnasium`).
#[derive(Clone, Debug, PartialEq)]
pub struct Setting {
    /// The key, its section first (`evolution.mu`).
    pub key: String,
    /// The value as TOML text.
    pub value: String,
}

/// Why a `--set` cannot be read.
#[derive(Debug, thiserror::Error)]
pub enum SettingError {
    /// No `=`, or nothing before it.
    #[error("--set {0}: expected KEY=VALUE, e.g. --set evolution.mu=50")]
    Form(String),
    /// The key is not a dotted TOML key.
    #[error("--set {text}: `{key}` is not a configuration key (SECTION.KEY, e.g. evolution.mu)")]
    Key {
        /// What was given.
        text: String,
        /// The key part.
        key: String,
    },
}

impl std::str::FromStr for Setting {
    type Err = SettingError;

    fn from_str(text: &str) -> Result<Setting, SettingError> {
        let (key, value) = text
            .split_once('=')
            .ok_or_else(|| SettingError::Form(text.to_string()))?;
        let key = key.trim();
        let well_formed = !key.is_empty()
            && key
                .split('.')
                .all(|part| !part.is_empty() && part.chars().all(|c| c.is_ascii_alphanumeric() || c == '_'));
        if !well_formed {
            return Err(SettingError::Key {
                text: text.to_string(),
                key: key.to_string(),
            });
        }
        let value = value.trim();
        // A TOML value as written, else the text as a string (a bare word is not TOML).
        let value = if format!("v = {value}").parse::<toml::Table>().is_ok() {
            value.to_string()
        } else {
            toml::Value::String(value.to_string()).to_string()
        };
        Ok(Setting {
            key: key.to_string(),
            value,
        })
    }
}

/// [`load_config`] with `settings` (`--set`) layered over the file: each setting is checked on its own first,
/// so that an unknown key or a wrong type is named as the user wrote it, then the file's table and the
/// settings are merged and built as one layer. Without settings it is [`load_config`] exactly.
pub fn load_config_with(
    env: Option<&str>,
    genome: Option<GenomeKind>,
    path: Option<&Path>,
    seed: Option<u64>,
    budget: Option<u64>,
    settings: &[Setting],
) -> Result<RunConfig, ConfigError> {
    if settings.is_empty() {
        return load_config(env, genome, path, seed, budget);
    }
    let mut table = toml::Table::new();
    let mut name = String::new();
    if let Some(p) = path {
        let (file, text) = read_config(p)?;
        // The file alone first: its own errors point at its own lines.
        RunConfig::build_with(env, genome, Some((&file, &text)), seed, budget)?;
        table = text.parse::<toml::Table>().map_err(|e| ConfigError::Toml {
            path: file.clone(),
            error: Box::new(e),
        })?;
        name = format!("{file} with ");
    }
    // The preset a setting is checked against alone: `--env`, or else the file's `env.id`.
    let file_env = table.get("env").and_then(|e| e.get("id")).and_then(|v| v.as_str());
    let env_id = env.or(file_env).map(str::to_string);
    let mut layers = Vec::with_capacity(settings.len());
    for s in settings {
        let line = format!("{} = {}", s.key, s.value);
        let label = format!("--set {}={}", s.key, s.value);
        let over = line.parse::<toml::Table>().map_err(|e| ConfigError::Toml {
            path: label.clone(),
            error: Box::new(e),
        })?;
        layers.push((label, line, over));
    }
    name.push_str("--set");
    let build = |skip: Option<usize>| {
        let mut all = table.clone();
        for (i, (_, _, over)) in layers.iter().enumerate() {
            if Some(i) != skip {
                gprl_engine::config::merge_tables(&mut all, over.clone());
            }
        }
        let text = toml::to_string(&all).map_err(ConfigError::Serialize)?;
        RunConfig::build_with(env, genome, Some((&name, &text)), seed, budget)
    };
    // The settings are checked together, since one may need another (`tuning.members` needs
    // `validation.episodes`). When they fail, the one whose removal mends them is named with its own error
    // where it has one alone, so the message points at what the user typed.
    let combined = match build(None) {
        Ok(cfg) => return Ok(cfg),
        Err(e) => e,
    };
    for (i, (label, line, _)) in layers.iter().enumerate() {
        if build(Some(i)).is_ok() {
            RunConfig::build_for(env_id.as_deref(), genome, Some((label, line)), seed)?;
            break;
        }
    }
    Err(combined)
}

/// Trains from scratch in `dir` (which must not hold a checkpoint yet).
pub fn train(
    cfg: &RunConfig,
    env: &EnvSpec,
    evaluator: &dyn Evaluator,
    dir: &RunDir,
    stop: &StopFlag,
    progress: &mut dyn Progress,
) -> Result<TrainOutcome, TrainError> {
    train_within(cfg, env, evaluator, dir, stop, progress, None)
}

/// [`train`] with this session's training limited to `time` of wall clock (`gprl train --time`): when the
/// next generation would end past it (judged by the last one's duration), the run ends at its last completed
/// generation G ([`Engine::end_here`]), and the pick and test follow as for a run of G generations. The
/// result is that run's, byte for byte; `run.json` says the limit and the generations planned.
pub fn train_within(
    cfg: &RunConfig,
    env: &EnvSpec,
    evaluator: &dyn Evaluator,
    dir: &RunDir,
    stop: &StopFlag,
    progress: &mut dyn Progress,
    time: Option<Duration>,
) -> Result<TrainOutcome, TrainError> {
    let session = Session::new(dir, evaluator, stop, progress, true, time);
    dispatch::fresh(cfg, env, session).map_err(|e| TrainError::of(e, dir))?
}

/// The files a finished run writes after its last generation, in the order they are written.
pub const FINAL_OUTPUTS: [&str; 5] = ["front.json", "front.csv", "policy.json", "run.json", "pareto.svg"];

/// Whether the run checkpointed in `dir` as `ck` has finished: every generation ran and every final output
/// was written (a run stopped between its last generation and its test has not).
pub fn is_finished(dir: &RunDir, ck: &Checkpoint) -> bool {
    let total = ck.config.evolution.generations;
    ck.generation >= total
        && FINAL_OUTPUTS.iter().all(|f| dir.file(f).exists())
        // And they are this total's: a run taken further or ended earlier (`--resume --generations`) keeps the
        // files of its earlier end until it finishes again.
        && dir
            .read_json::<FrontFile>("front.json")
            .is_ok_and(|front| front.generations == total)
}

/// Continues the run checkpointed in `dir` to the same final result an uninterrupted run gives.
pub fn resume(
    dir: &RunDir,
    evaluator: &dyn Evaluator,
    stop: &StopFlag,
    progress: &mut dyn Progress,
) -> Result<TrainOutcome, TrainError> {
    resume_from(ck_file::load(dir)?, dir, evaluator, stop, progress)
}

/// As [`resume`], from an already loaded checkpoint (the caller may have looked at its environment to
/// choose an evaluator).
pub fn resume_from(
    ck: Checkpoint,
    dir: &RunDir,
    evaluator: &dyn Evaluator,
    stop: &StopFlag,
    progress: &mut dyn Progress,
) -> Result<TrainOutcome, TrainError> {
    resume_within(ck, dir, evaluator, stop, progress, None)
}

/// [`resume_from`] with this session's training limited to `time` of wall clock (see [`train_within`]).
pub fn resume_within(
    ck: Checkpoint,
    dir: &RunDir,
    evaluator: &dyn Evaluator,
    stop: &StopFlag,
    progress: &mut dyn Progress,
    time: Option<Duration>,
) -> Result<TrainOutcome, TrainError> {
    ck.config.validate()?;
    // A checkpoint the caller did not load with `load` is checked too: it must not panic a run.
    ck.check().map_err(|problem| {
        TrainError::of(
            gprl_engine::checkpoint::CheckpointError::Inconsistent { problem }.into(),
            dir,
        )
    })?;
    // Said before the lock is taken.
    dispatch::check_genome(&ck).map_err(|e| TrainError::of(e.into(), dir))?;
    let dir = &dir.locked(false)?;
    let session = Session::new(dir, evaluator, stop, progress, false, time);
    dispatch::restored(ck, session).map_err(|e| TrainError::of(e, dir))?
}

/// A run in its directory: what [`train`] and [`resume_from`] hand the engine's dispatch.
struct Session<'a> {
    /// The run directory.
    dir: &'a RunDir,
    /// The evaluator, stop flag and progress.
    ctx: Context<'a>,
    /// A fresh run (the directory is locked and checked here) rather than a resumed one (locked by the caller).
    fresh: bool,
    /// The wall-clock limit on this session's training (`gprl train --time`), if any.
    time: Option<Duration>,
}

impl<'a> Session<'a> {
    /// A session in `dir` simulating through `evaluator`, of a fresh run or a resumed one.
    fn new(
        dir: &'a RunDir,
        evaluator: &'a dyn Evaluator,
        stop: &'a StopFlag,
        progress: &'a mut dyn Progress,
        fresh: bool,
        time: Option<Duration>,
    ) -> Session<'a> {
        let ctx = Context {
            evaluator,
            stop,
            progress,
        };
        Session { dir, ctx, fresh, time }
    }
}

impl RunVisitor for Session<'_> {
    type Output = Result<TrainOutcome, TrainError>;

    fn visit<G: Genome, S: Search<G>>(mut self, mut engine: Engine<G, S>) -> Self::Output {
        let locked;
        let dir = if self.fresh {
            // Locked before the checkpoint is looked for: a run in progress that has not checkpointed yet is in use.
            locked = self.dir.locked(true)?;
            if locked.file(CHECKPOINT_FILE).exists() {
                return Err(TrainError::Exists(locked.path.display().to_string()));
            }
            &locked
        } else {
            self.dir
        };
        dir.write("config.toml", engine.config().to_toml()?.as_bytes())?;
        let mut writer = BackgroundWriter::new();
        engine.begin(&mut self.ctx);
        let outcome = drive(&mut engine, &mut self.ctx, dir, &mut writer, self.time);
        // The last checkpoint must be on disk before the caller may resume from it.
        let written = writer.wait();
        self.ctx.progress.finish();
        let outcome = outcome?;
        written?;
        Ok(outcome)
    }
}

/// Runs the remaining generations, storing each checkpoint, then picks, tests and writes the outputs. With a
/// `time` limit, the run ends early where the next generation would end past it ([`train_within`]).
fn drive<G: Genome, S: Search<G>>(
    engine: &mut Engine<G, S>,
    ctx: &mut Context<'_>,
    dir: &RunDir,
    writer: &mut BackgroundWriter,
    time: Option<Duration>,
) -> Result<TrainOutcome, TrainError> {
    let stopped = |engine: &Engine<G, S>| TrainOutcome::Stopped {
        generation: engine.generation(),
    };
    let started = Instant::now();
    let mut planned_generations = None;
    loop {
        let t0 = Instant::now();
        match engine.step(ctx) {
            Ok(Step::Committed(ck)) => {
                let stopping = ctx.stop.is_stopped();
                let planned = engine.config().evolution.generations;
                // Past the limit, the run ends at this generation: its checkpoint is stored as ended, once.
                let ended = match time {
                    Some(limit)
                        if !stopping
                            && started.elapsed() + t0.elapsed() > limit
                            && engine.generation().is_some_and(|g| g < planned) =>
                    {
                        // A MAP-Elites run cannot end inside its grid phase: it goes on until it may end.
                        engine.end_here().ok()
                    }
                    _ => None,
                };
                store(ended.as_ref().unwrap_or(&ck), engine.grid(), dir, writer, ctx)?;
                if stopping {
                    return Ok(stopped(engine));
                }
                if let (Some(ended), Some(limit)) = (ended, time) {
                    // The directory is then the G-generation run's, its configuration included.
                    dir.write("config.toml", engine.config().to_toml()?.as_bytes())?;
                    let g = ended.generation;
                    ctx.progress.message(&format!(
                        "time limit of {limit:?} reached: the run ends at generation {g} of the {planned} planned, \
                         as the {g}-generation run does (`gprl train --resume DIR --generations N` takes it further)"
                    ));
                    planned_generations = Some(planned);
                    break;
                }
            }
            Ok(Step::Done) => break,
            Err(Halt::Stop) => return Ok(stopped(engine)),
            Err(Halt::Error(e)) => return Err(TrainError::of(e, dir)),
        }
    }
    match engine.finish(ctx) {
        Ok(finished) => Ok(TrainOutcome::Finished(Box::new(write_report(
            engine,
            finished,
            dir,
            writer,
            ctx,
            time.map(|limit| TimeEnd {
                limit_seconds: limit.as_secs_f64(),
                planned_generations,
            }),
        )?))),
        Err(Halt::Stop) => Ok(stopped(engine)),
        Err(Halt::Error(e)) => Err(TrainError::of(e, dir)),
    }
}

/// Queues a generation's checkpoint, `history.csv` and the search's grid files for writing; serialisation
/// happens on the writer thread.
fn store<G: Genome>(
    ck: &Checkpoint,
    grid: Option<Grid<G>>,
    dir: &RunDir,
    writer: &mut BackgroundWriter,
    ctx: &mut Context<'_>,
) -> Result<(), OutputError> {
    let ck = ck.clone();
    let dir = dir.clone();
    if let Some(written) = ctx.progress.checkpoint_written(ck.generation) {
        writer.then(written);
    }
    writer.submit(Box::new(move || {
        let mut files = vec![
            PendingFile {
                path: dir.file(CHECKPOINT_FILE),
                bytes: ck_file::bytes(&ck, &dir)?,
                sync: true,
            },
            // Derived from the checkpoint's history: no need to pay for a device flush.
            PendingFile {
                path: dir.file("history.csv"),
                bytes: output::history::render(&ck.history).into_bytes(),
                sync: false,
            },
        ];
        if let Some(grid) = grid {
            files.extend(grid_files(&grid, &ck.env, ck.generation, None, &dir)?);
        }
        Ok(files)
    }))
}

/// The grid's files (`archive.json`, and `archive.svg` once the run has chosen).
fn grid_files<G: Genome>(
    grid: &Grid<G>,
    env: &EnvSpec,
    generation: u32,
    chosen: Option<u64>,
    dir: &RunDir,
) -> Result<Vec<PendingFile>, OutputError> {
    output::archive::files(grid, env, &Shape::of(env), generation, chosen)
        .into_iter()
        .map(|(name, bytes)| {
            let path = dir.file(name);
            let bytes = bytes.map_err(|problem| OutputError::Unwritable {
                path: path.display().to_string(),
                problem,
            })?;
            Ok(PendingFile {
                path,
                bytes,
                sync: false,
            })
        })
        .collect()
}

/// Writes the report of a finished run (and the search's final grid files).
fn write_report<G: Genome, S: Search<G>>(
    engine: &Engine<G, S>,
    f: Finished<G>,
    dir: &RunDir,
    writer: &mut BackgroundWriter,
    ctx: &mut Context<'_>,
    time: Option<TimeEnd>,
) -> Result<RunSummary, TrainError> {
    let env = engine.env();
    let totals = RunTotals {
        run: f.totals,
        evaluator: ctx.evaluator.describe(),
        time,
    };
    let report = report::assemble(
        engine.config(),
        env,
        &f.members,
        &f.chosen,
        TestResult {
            stats: f.test,
            steps: f.test_steps,
        },
        &totals,
        f.finalists.as_ref().map(|fin| report::Validation {
            finalists: &fin.members,
            stats: &fin.validation,
            tuned_from: &fin.tuned_from,
        }),
    )
    .map_err(|u| {
        TrainError::Run(RunError::Compile {
            id: u.id,
            env: env.id.clone(),
            error: u.error,
        })
    })?;
    // Before the report: a run whose report files exist has its search's files too. After the writer's last
    // checkpoint, which must not replace them with its own.
    if let Some(grid) = engine.grid() {
        writer.wait()?;
        let generation = engine.generation().unwrap_or(0);
        for file in grid_files(&grid, env, generation, Some(f.in_grid), dir)? {
            output::write_atomic_with(&file.path, &file.bytes, false)?;
        }
    }
    report::write(dir, &report)?;
    Ok(RunSummary {
        policy: report.policy,
        front: report.front,
        run: report.run,
    })
}
