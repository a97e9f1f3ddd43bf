//! The training session: the generation loop that drives a search ([`crate::search`]) over a genome
//! ([`crate::genome`]) with the UCB bandit's evaluation, checkpointed after every generation, then the pick
//! of the returned policy, its test on fresh episodes and the report ([`crate::output::report`]). It is a
//! library call ([`train`], [`resume`]) that simulates only through an [`Evaluator`], so embedded threads
//! and remote workers are interchangeable, and a run is a pure function of its configuration (seed
//! included).
//!
//! Generation 0 is the search's initial population; generations 1..=G each add the search's offspring,
//! evaluate the pool it names with the bandit, and tell the search the results. With the preset search,
//! (μ+λ) NSGA-II over tree teams, that is the paper's algorithm.
//!
//! After a generation's evaluation, policies with a rejected return (NaN, infinite, beyond ±1e100: invalid, see
//! [`crate::ucb`]) are dropped before the search is told the results, so a search only ever sees finite
//! statistics, and the counts go to the checkpoint and `run.json`. A generation that leaves the search with
//! no member is an error ([`TrainError::NoValidPolicy`]). Before anything is written, [`train`] checks the
//! configuration, the environment's spec (it must be writable to the run's files) and the initial population's
//! size against [`MAX_INITIAL_BYTES`], and takes the run directory's lock ([`crate::output::lock`]), which the
//! session holds until its last file is written.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

use gprl_core::envs::EnvSpec;
use gprl_core::rng::PortableRng;

use crate::checkpoint::{self as ck_file, CHECKPOINT_FILE, CHECKPOINT_FORMAT, Checkpoint, CheckpointError};
use crate::config::{ConfigError, RunConfig, Selection};
use crate::evaluator::{EpisodeJob, EpisodeResult, EvalError, Evaluator, Occupancy, PolicyCode, Ticket};
use crate::final_pick;
use crate::genome::{Genome, GenomeKind, Shape};
use crate::linear::LinearProgram;
use crate::nsga2;
use crate::output::front::FrontFile;
use crate::output::history::HistoryRow;
use crate::output::policy::PolicyFile;
use crate::output::report::{self, RunTotals, TestResult};
use crate::output::run_info::RunInfo;
use crate::output::{self, BackgroundWriter, OutputError, PendingFile, RunDir};
use crate::pick::{self, Candidate, PickError};
use crate::population::{Individual, objectives};
use crate::progress::{GenerationReport, Progress, RunStart};
use crate::search::map_elites::{self, MapElites};
use crate::search::nsga2::MuPlusLambda;
use crate::search::tournament::MuPlusLambdaTournament;
use crate::search::{Breeding, FileContext, Search, SearchFile};
use crate::seeds;
use crate::tree::Team;
use crate::tune;
use crate::ucb::{self, Arm, ReturnStats};
use crate::validate::Spend;

/// Test episodes per evaluator batch (the stop flag is checked between batches).
const TEST_BATCH: usize = 250;

/// Most bytes the initial population's genomes may take by [`Genome::random_size_bound`] (μ of them): a
/// configuration past it is refused before the run writes anything, instead of aborting on a failed allocation.
pub const MAX_INITIAL_BYTES: u64 = 2 << 30;

/// A shared flag that asks the engine to stop at the next batch boundary (e.g. on SIGINT). The last
/// completed generation's checkpoint stays valid, so `--resume` continues from there.
#[derive(Clone, Debug, Default)]
pub struct StopFlag(Arc<AtomicBool>);

impl StopFlag {
    /// A flag that is not set.
    pub fn new() -> StopFlag {
        StopFlag::default()
    }

    /// Asks the engine to stop.
    pub fn stop(&self) {
        self.0.store(true, Ordering::SeqCst);
    }

    /// Whether a stop was asked for.
    pub fn is_stopped(&self) -> bool {
        self.0.load(Ordering::SeqCst)
    }

    /// The underlying atomic (for signal handlers).
    pub fn as_atomic(&self) -> Arc<AtomicBool> {
        self.0.clone()
    }
}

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
    /// The configuration is invalid.
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// The evaluator failed.
    #[error(transparent)]
    Eval(#[from] EvalError),
    /// A file could not be written or read.
    #[error(transparent)]
    Output(#[from] OutputError),
    /// The checkpoint cannot be resumed.
    #[error(transparent)]
    Checkpoint(#[from] CheckpointError),
    /// A genome did not compile (a bug in its operators, or an environment they cannot serve).
    #[error("policy {id} does not compile for {env}: {error}")]
    Compile {
        /// The policy.
        id: u64,
        /// The environment.
        env: String,
        /// Why.
        error: String,
    },
    /// No policy could be chosen.
    #[error(transparent)]
    Pick(#[from] PickError),
    /// The environment spec does not match the configuration or the checkpoint.
    #[error("environment mismatch: {0}")]
    EnvMismatch(String),
    /// The output directory already holds a run.
    #[error("{0} already holds a run (checkpoint.json): resume it with --resume or choose another --out")]
    Exists(String),
    /// A generation left the search without a member: every policy it held was invalid.
    #[error(
        "every policy of generation {generation} is invalid ({invalid} dropped this generation: an episode return \
         was NaN, infinite or beyond ±1e100), so nothing is left to evolve; the environment's rewards are not \
         numbers for these policies (see docs/runs.md)"
    )]
    NoValidPolicy {
        /// The generation.
        generation: u32,
        /// Policies dropped in it.
        invalid: u64,
    },
    /// The environment's spec cannot be written to the run's files.
    #[error("environment {0}")]
    UnsupportedEnv(String),
    /// The evaluator returned the wrong number of results.
    #[error("the evaluator returned {got} results for {expected} jobs")]
    ResultCount {
        /// Results received.
        got: usize,
        /// Jobs sent.
        expected: usize,
    },
}

/// Internal: why a generation did not complete.
enum Halt {
    /// The stop flag was set.
    Stop,
    /// A real error.
    Error(TrainError),
}

impl From<TrainError> for Halt {
    fn from(e: TrainError) -> Halt {
        Halt::Error(e)
    }
}

impl From<EvalError> for Halt {
    fn from(e: EvalError) -> Halt {
        Halt::Error(e.into())
    }
}

impl From<OutputError> for Halt {
    fn from(e: OutputError) -> Halt {
        Halt::Error(e.into())
    }
}

impl From<PickError> for Halt {
    fn from(e: PickError) -> Halt {
        Halt::Error(e.into())
    }
}

/// The engine's state between generations (what a checkpoint holds).
struct State<G, S> {
    /// Last completed generation.
    generation: Option<u32>,
    /// Next policy id.
    next_id: u64,
    /// The evolution RNG.
    rng: PortableRng,
    /// The search, holding its members.
    search: S,
    /// Training episodes so far.
    episodes: u64,
    /// Training steps so far.
    steps: u64,
    /// Evaluator batches so far.
    batches: u64,
    /// Training wall seconds of earlier sessions.
    wall_before: f64,
    /// Sessions including this one.
    sessions: u32,
    /// Policies dropped as invalid so far.
    invalid_policies: u64,
    /// Training episodes with a rejected return so far.
    invalid_episodes: u64,
    /// History rows so far.
    history: Vec<HistoryRow>,
    /// The genome type (the search holds the genomes).
    genome: std::marker::PhantomData<G>,
}

/// Everything a session works with.
struct Engine<'a, G, S> {
    /// The configuration.
    cfg: RunConfig,
    /// The environment.
    env: EnvSpec,
    /// The shape of every policy.
    shape: Shape,
    /// Where episodes run.
    evaluator: &'a dyn Evaluator,
    /// The run directory.
    dir: &'a RunDir,
    /// The stop request.
    stop: &'a StopFlag,
    /// Progress events.
    progress: &'a mut dyn Progress,
    /// The state.
    state: State<G, S>,
    /// When this session started.
    started: Instant,
    /// Episodes and steps of this session (for rates).
    session: (u64, u64),
    /// Writes checkpoints and the history while the next generation runs.
    writer: BackgroundWriter,
    /// Set once the session said that the lag leaves slots idle (it says so once).
    warned_idle: AtomicBool,
    /// Set once the session said that invalid policies were dropped (it says so once; run.json counts them).
    warned_invalid: bool,
    /// The evaluator's occupancy when the last generation was reported (the session's start at first), for the
    /// next report's utilisation.
    occupancy: Option<Occupancy>,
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
    cfg.validate()?;
    if env.id != cfg.env.id {
        return Err(TrainError::EnvMismatch(format!(
            "the configuration is for {} but the environment is {}",
            cfg.env.id, env.id
        )));
    }
    ck_file::check_env(env).map_err(TrainError::UnsupportedEnv)?;
    if cfg.evolution.selection == Selection::MapElites {
        map_elites::run_config(cfg, env)?;
    }
    match cfg.genome.kind {
        GenomeKind::Tree => train_genome::<Team>(cfg, env, evaluator, dir, stop, progress),
        GenomeKind::Linear => train_genome::<LinearProgram>(cfg, env, evaluator, dir, stop, progress),
    }
}

/// [`train`] for a known genome: the search is the configuration's `evolution.selection`.
fn train_genome<G: Genome>(
    cfg: &RunConfig,
    env: &EnvSpec,
    evaluator: &dyn Evaluator,
    dir: &RunDir,
    stop: &StopFlag,
    progress: &mut dyn Progress,
) -> Result<TrainOutcome, TrainError> {
    check_initial_size::<G>(cfg, env)?;
    // Locked before the checkpoint is looked for: a run in progress that has not checkpointed yet is in use.
    let dir = &dir.locked(true)?;
    if dir.file(CHECKPOINT_FILE).exists() {
        return Err(TrainError::Exists(dir.path.display().to_string()));
    }
    dir.write("config.toml", cfg.to_toml()?.as_bytes())?;
    match cfg.evolution.selection {
        Selection::Nsga2 => start(
            cfg,
            env,
            evaluator,
            dir,
            stop,
            progress,
            MuPlusLambda::<G>::new(&cfg.evolution),
        ),
        Selection::Tournament => start(
            cfg,
            env,
            evaluator,
            dir,
            stop,
            progress,
            MuPlusLambdaTournament::<G>::new(&cfg.evolution),
        ),
        Selection::MapElites => {
            let m = map_elites::run_config(cfg, env)?;
            start(
                cfg,
                env,
                evaluator,
                dir,
                stop,
                progress,
                MapElites::<G>::new(&cfg.evolution, m),
            )
        }
    }
}

/// Starts generation 0 of a fresh run with `search`.
fn start<G: Genome, S: Search<G>>(
    cfg: &RunConfig,
    env: &EnvSpec,
    evaluator: &dyn Evaluator,
    dir: &RunDir,
    stop: &StopFlag,
    progress: &mut dyn Progress,
    search: S,
) -> Result<TrainOutcome, TrainError> {
    let state = State {
        generation: None,
        next_id: 0,
        rng: seeds::evolution_rng(cfg.seed),
        search,
        episodes: 0,
        steps: 0,
        batches: 0,
        wall_before: 0.0,
        sessions: 1,
        invalid_policies: 0,
        invalid_episodes: 0,
        history: Vec::new(),
        genome: std::marker::PhantomData,
    };
    Engine::new(cfg.clone(), env.clone(), evaluator, dir, stop, progress, state).run()
}

/// Refuses a configuration whose initial population could take more than [`MAX_INITIAL_BYTES`] for `env`.
fn check_initial_size<G: Genome>(cfg: &RunConfig, env: &EnvSpec) -> Result<(), ConfigError> {
    let each = G::random_size_bound(&Shape::of(env), cfg);
    // MAP-Elites starts from its own number of random policies.
    let mu = match (&cfg.map_elites, cfg.evolution.selection) {
        (Some(m), Selection::MapElites) => m.initial.max(cfg.evolution.mu),
        _ => cfg.evolution.mu,
    };
    let total = each.saturating_mul(mu as u64);
    if total <= MAX_INITIAL_BYTES {
        return Ok(());
    }
    let gb = |b: u64| b as f64 / 1e9;
    Err(ConfigError::Invalid {
        key: "evolution.mu",
        value: mu.to_string(),
        message: format!(
            "{mu} initial {} genomes for {} could take up to {:.1} GB ({:.3} GB each at most, from the genome's \
             own settings: for tree GP tree.init_depth_max and tree.function_set, for linear GP \
             linear.init_length_max), more than the {:.1} GB a run may start with; lower evolution.mu or the initial \
             size",
            G::KIND.as_str(),
            env.id,
            gb(total),
            gb(each),
            gb(MAX_INITIAL_BYTES)
        ),
    })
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
    resume_from(Checkpoint::load(dir)?, dir, evaluator, stop, progress)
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
    ck.config.validate()?;
    // A checkpoint the caller did not load with `Checkpoint::load` is checked too: it must not panic a run.
    ck.check().map_err(|problem| CheckpointError::Inconsistent {
        path: dir.file(CHECKPOINT_FILE).display().to_string(),
        problem,
    })?;
    if ck.genome != ck.config.genome.kind {
        return Err(CheckpointError::Inconsistent {
            path: dir.file(CHECKPOINT_FILE).display().to_string(),
            problem: format!(
                "its members are {} genomes but its configuration's genome.kind is {}",
                ck.genome.as_str(),
                ck.config.genome.kind.as_str()
            ),
        }
        .into());
    }
    let dir = &dir.locked(false)?;
    match ck.genome {
        GenomeKind::Tree => resume_genome::<Team>(ck, dir, evaluator, stop, progress),
        GenomeKind::Linear => resume_genome::<LinearProgram>(ck, dir, evaluator, stop, progress),
    }
}

/// [`resume_from`] for a known genome: the search is the configuration's `evolution.selection`.
fn resume_genome<G: Genome>(
    ck: Checkpoint,
    dir: &RunDir,
    evaluator: &dyn Evaluator,
    stop: &StopFlag,
    progress: &mut dyn Progress,
) -> Result<TrainOutcome, TrainError> {
    let e = ck.config.evolution.clone();
    match e.selection {
        Selection::Nsga2 => resume_with::<G, _>(ck, MuPlusLambda::new(&e), dir, evaluator, stop, progress),
        Selection::Tournament => {
            resume_with::<G, _>(ck, MuPlusLambdaTournament::new(&e), dir, evaluator, stop, progress)
        }
        Selection::MapElites => {
            let search = MapElites::new(&e, map_elites::run_config(&ck.config, &ck.env)?);
            resume_with::<G, _>(ck, search, dir, evaluator, stop, progress)
        }
    }
}

/// [`resume_from`] for a known genome and search.
fn resume_with<G: Genome, S: Search<G>>(
    ck: Checkpoint,
    mut search: S,
    dir: &RunDir,
    evaluator: &dyn Evaluator,
    stop: &StopFlag,
    progress: &mut dyn Progress,
) -> Result<TrainOutcome, TrainError> {
    let shape = Shape::of(&ck.env);
    let mut members = Vec::with_capacity(ck.population.len());
    for saved in ck.population {
        let id = saved.id;
        members.push(
            Individual::<G>::restore(saved, &shape).map_err(|error| TrainError::Compile {
                id,
                env: ck.env.id.clone(),
                error,
            })?,
        );
    }
    let mut archive = None;
    for saved in ck.archive.into_iter().flatten() {
        let id = saved.id;
        archive
            .get_or_insert_with(Vec::new)
            .push(
                Individual::<G>::restore(saved, &shape).map_err(|error| TrainError::Compile {
                    id,
                    env: ck.env.id.clone(),
                    error,
                })?,
            );
    }
    search
        .restore_at(ck.generation, members, archive)
        .map_err(|problem| CheckpointError::Inconsistent {
            path: dir.file(CHECKPOINT_FILE).display().to_string(),
            problem,
        })?;
    let state = State {
        generation: Some(ck.generation),
        next_id: ck.next_id,
        rng: ck.rng,
        search,
        episodes: ck.episodes,
        steps: ck.steps,
        batches: ck.batches,
        wall_before: ck.wall_seconds,
        sessions: ck.sessions.saturating_add(1),
        invalid_policies: ck.invalid_policies,
        invalid_episodes: ck.invalid_episodes,
        history: ck.history,
        genome: std::marker::PhantomData,
    };
    dir.write("config.toml", ck.config.to_toml()?.as_bytes())?;
    Engine::new(ck.config, ck.env, evaluator, dir, stop, progress, state).run()
}

/// The result of one completed generation, before it is committed.
struct Generation<S> {
    /// The search after the generation.
    search: S,
    /// The RNG after the generation.
    rng: PortableRng,
    /// The next id after the generation.
    next_id: u64,
    /// Episodes, steps and batches spent.
    spend: (u64, u64, u64),
    /// Policies dropped as invalid, and their rejected episodes.
    invalid: (u64, u64),
    /// Episodes each policy of the pool got, as (id, episodes), for the live page.
    spread: Vec<(u64, u64)>,
}

impl<'a, G: Genome, S: Search<G>> Engine<'a, G, S> {
    /// An engine over `state`.
    fn new(
        cfg: RunConfig,
        env: EnvSpec,
        evaluator: &'a dyn Evaluator,
        dir: &'a RunDir,
        stop: &'a StopFlag,
        progress: &'a mut dyn Progress,
        state: State<G, S>,
    ) -> Engine<'a, G, S> {
        Engine {
            shape: Shape::of(&env),
            cfg,
            env,
            evaluator,
            dir,
            stop,
            progress,
            state,
            started: Instant::now(),
            session: (0, 0),
            writer: BackgroundWriter::new(),
            warned_idle: AtomicBool::new(false),
            warned_invalid: false,
            occupancy: evaluator.occupancy(),
        }
    }

    /// Runs the remaining generations, then picks, tests and writes the outputs.
    fn run(mut self) -> Result<TrainOutcome, TrainError> {
        let e = &self.cfg.evolution;
        let ot = &self.cfg.offspring_tuning;
        let tuning_generations = (1..=e.generations).filter(|&g| ot.tunes_in(g)).count() as u64;
        let planned = self
            .state
            .search
            .planned_episodes(&self.cfg)
            .unwrap_or_else(|| {
                self.cfg
                    .schedule
                    .total_episodes(e.generations, e.mu, e.lambda, self.cfg.ucb.k)
            })
            .saturating_add(tuning_generations.saturating_mul(ot.max_episodes()));
        let first = self.state.generation.map_or(0, |g| g + 1);
        self.progress.start(&RunStart {
            env: self.env.id.clone(),
            generations: e.generations,
            first_generation: first,
            planned_episodes: planned,
            done_episodes: self.state.episodes,
            evaluator: self.evaluator.describe(),
        });
        let outcome = self.run_inner(planned, first);
        // The last checkpoint must be on disk before the caller may resume from it.
        let written = self.writer.wait();
        self.progress.finish();
        let outcome = outcome?;
        written?;
        Ok(outcome)
    }

    /// The body of [`Engine::run`].
    fn run_inner(&mut self, planned: u64, first: u32) -> Result<TrainOutcome, TrainError> {
        for g in first..=self.cfg.evolution.generations {
            let t0 = Instant::now();
            let generation = match self.generation(g) {
                Ok(generation) => generation,
                Err(Halt::Stop) => {
                    return Ok(TrainOutcome::Stopped {
                        generation: self.state.generation,
                    });
                }
                Err(Halt::Error(e)) => return Err(e),
            };
            self.commit(g, generation, t0.elapsed().as_secs_f64(), planned)?;
            if self.stop.is_stopped() {
                return Ok(TrainOutcome::Stopped { generation: Some(g) });
            }
        }
        match self.finish() {
            Ok(summary) => Ok(TrainOutcome::Finished(Box::new(summary))),
            Err(Halt::Stop) => Ok(TrainOutcome::Stopped {
                generation: self.state.generation,
            }),
            Err(Halt::Error(e)) => Err(e),
        }
    }

    /// A new individual, or the compile error naming it.
    fn individual(&self, id: u64, genome: G) -> Result<Individual<G>, TrainError> {
        Individual::new(id, genome, &self.shape).map_err(|error| TrainError::Compile {
            id,
            env: self.env.id.clone(),
            error,
        })
    }

    /// Runs generation `g` on a copy of the search, without touching the committed state.
    fn generation(&self, g: u32) -> Result<Generation<S>, Halt> {
        let mut rng = self.state.rng.clone();
        let mut next_id = self.state.next_id;
        let mut search = self.state.search.clone();
        let breeding = Breeding {
            shape: &self.shape,
            cfg: &self.cfg,
        };
        let genomes = if g == 0 {
            search.initial(&breeding, &mut rng)
        } else {
            search.offspring(&breeding, &mut rng)
        };
        let mut new = Vec::with_capacity(genomes.len());
        for genome in genomes {
            new.push(self.individual(next_id, genome)?);
            next_id += 1;
        }
        let mut pool = search.pool(new);
        let budget = self.cfg.schedule.budget(g);
        let mut arms: Vec<Arm> = pool
            .iter()
            .map(|m| Arm {
                id: m.id,
                stats: m.stats,
                n_start: m.stats.n,
                pending: 0,
            })
            .collect();
        let codes: Vec<Arc<PolicyCode>> = pool.iter().map(|m| m.code.clone()).collect();
        let run_seed = self.cfg.seed;
        let descriptor_indices = search.descriptor_indices();
        let again = search.again(&pool);
        let spend = ucb::evaluate_generation_with(
            &mut arms,
            search.first_episodes(),
            &again,
            budget,
            &self.cfg.ucb,
            |arms, picked| {
                let jobs: Vec<EpisodeJob> = picked
                    .iter()
                    .map(|&i| EpisodeJob {
                        policy: codes[i].clone(),
                        // The episode index counts the policy's committed and in-flight episodes.
                        seed: seeds::train_seed(run_seed, arms[i].id, arms[i].next_episode()),
                        descriptor_indices: descriptor_indices.clone(),
                    })
                    .collect();
                self.submit(jobs)
            },
            |submitted| self.collect(submitted),
            |i, result| pool[i].descriptor.push(&result.descriptor),
        )?;
        self.warn_if_slots_idle();
        for (m, a) in pool.iter_mut().zip(&arms) {
            m.stats = a.stats;
        }
        let spread = arms
            .iter()
            .map(|a| (a.id, a.stats.n.saturating_sub(a.n_start)))
            .collect();
        let mut spend = Spend {
            episodes: spend.episodes,
            steps: spend.steps,
            batches: spend.batches,
        };
        if self.cfg.offspring_tuning.tunes_in(g) {
            let (tuned, tuning) = self.tune_offspring(g, &pool, &mut next_id)?;
            spend.add(tuning);
            pool.extend(tuned);
        }
        // Invalid policies leave here, in id order as the rest stays: with none, the search sees what it always did.
        let (valid, invalid): (Vec<_>, Vec<_>) = pool.into_iter().partition(Individual::is_valid);
        let rejected = invalid.iter().map(|m| m.stats.rejected).fold(0u64, u64::saturating_add);
        if !invalid.is_empty() {
            let ids: Vec<u64> = invalid.iter().map(|m| m.id).collect();
            tracing::debug!(generation = g, ?ids, rejected, "invalid policies dropped");
        }
        search.tell(valid, &mut rng);
        if search.members().is_empty() {
            return Err(TrainError::NoValidPolicy {
                generation: g,
                invalid: invalid.len() as u64,
            }
            .into());
        }
        Ok(Generation {
            search,
            rng,
            next_id,
            spend: (spend.episodes, spend.steps, spend.batches),
            invalid: (invalid.len() as u64, rejected),
            spread,
        })
    }

    /// Generation `g`'s offspring tuning (`[offspring_tuning]`, [`crate::tune`]): the constants of the pool's
    /// best valid policies with constants (by training mean, then id) are tuned through the evaluator, and each
    /// tuned one is returned as a new policy (ids from `next_id`, so the pool stays in id order) with its mean
    /// from its last comparison, for selection to keep or drop.
    fn tune_offspring(
        &self,
        g: u32,
        pool: &[Individual<G>],
        next_id: &mut u64,
    ) -> Result<(Vec<Individual<G>>, Spend), Halt> {
        let cfg = self.cfg.offspring_tuning.as_tuning();
        let targets: Vec<&G> = tune::offspring_targets(pool, cfg.members, |g: &G| !g.constants().is_empty())
            .into_iter()
            .map(|i| &pool[i].genome)
            .collect();
        let (tuned, spend) = tune::tune(
            &targets,
            &self.shape,
            &cfg,
            self.cfg.seed,
            tune::offspring_stream(g),
            &mut |jobs| self.simulate(jobs),
        )?;
        let mut new = Vec::with_capacity(tuned.len());
        for t in tuned {
            let mut m = self.individual(*next_id, t.genome)?;
            *next_id += 1;
            m.stats = t.stats;
            new.push(m);
        }
        Ok((new, spend))
    }

    /// Runs one batch through the evaluator, unless a stop was asked for.
    fn simulate(&self, jobs: Vec<EpisodeJob>) -> Result<Vec<EpisodeResult>, Halt> {
        let submitted = self.submit(jobs)?;
        self.collect(submitted)
    }

    /// Submits one batch to the evaluator, unless a stop was asked for; returns its ticket and size.
    fn submit(&self, jobs: Vec<EpisodeJob>) -> Result<(Ticket, usize), Halt> {
        if self.stop.is_stopped() {
            return Err(Halt::Stop);
        }
        let n = jobs.len();
        match self.evaluator.submit(&self.env, jobs) {
            Ok(ticket) => Ok((ticket, n)),
            Err(e) => Err(self.eval_halt(e)),
        }
    }

    /// The results of a submitted batch, checked to be one per job.
    fn collect(&self, (ticket, n): (Ticket, usize)) -> Result<Vec<EpisodeResult>, Halt> {
        let results = self.evaluator.wait(ticket).map_err(|e| self.eval_halt(e))?;
        if results.len() != n {
            return Err(TrainError::ResultCount {
                got: results.len(),
                expected: n,
            }
            .into());
        }
        Ok(results)
    }

    /// An evaluator error as a halt: an interrupted evaluator (SIGINT reached it first) is a stop, not a
    /// failure.
    fn eval_halt(&self, e: EvalError) -> Halt {
        match e {
            EvalError::Interrupted(_) if self.stop.is_stopped() => Halt::Stop,
            e => e.into(),
        }
    }

    /// Says once per session when the evaluator has more slots than the bandit's lag lets run at once.
    fn warn_if_slots_idle(&self) {
        let Some(slots) = self.evaluator.slots() else { return };
        let ucb = &self.cfg.ucb;
        let in_flight = (ucb.lag as usize + 1) * ucb.k;
        if slots > in_flight && !self.warned_idle.swap(true, Ordering::Relaxed) {
            // The sizing guide's rule for episodes of equal length: two of them in flight per slot.
            let lag = (2 * slots).div_ceil(ucb.k).saturating_sub(1);
            tracing::warn!(slots, in_flight, "the bandit's lag leaves slots idle");
            eprintln!(
                "gprl: {slots} slots, at most {in_flight} episodes in flight: [ucb] lag = {lag} would keep them \
                 busy (see docs/scaling.md)"
            );
        }
    }

    /// Commits a completed generation: state, history, checkpoint, progress.
    fn commit(&mut self, g: u32, generation: Generation<S>, wall: f64, planned: u64) -> Result<(), TrainError> {
        let (episodes, steps, batches) = generation.spend;
        let (invalid_policies, invalid_episodes) = generation.invalid;
        if invalid_policies > 0 && !self.warned_invalid {
            self.warned_invalid = true;
            self.progress.message(&format!(
                "generation {g}: {invalid_policies} policies dropped as invalid (an episode return was NaN, infinite \
                 or beyond ±1e100); they never survive, and run.json counts them (see docs/runs.md)"
            ));
        }
        let s = &mut self.state;
        s.generation = Some(g);
        s.rng = generation.rng;
        s.next_id = generation.next_id;
        s.search = generation.search;
        // Saturating: the counts are sums of workers' numbers (steps) and must never wrap.
        s.episodes = s.episodes.saturating_add(episodes);
        s.steps = s.steps.saturating_add(steps);
        s.batches = s.batches.saturating_add(batches);
        s.invalid_policies = s.invalid_policies.saturating_add(invalid_policies);
        s.invalid_episodes = s.invalid_episodes.saturating_add(invalid_episodes);
        self.session.0 = self.session.0.saturating_add(episodes);
        self.session.1 = self.session.1.saturating_add(steps);
        let pop = s.search.members();
        let best = pop
            .iter()
            .min_by(|a, b| {
                b.stats
                    .mean
                    .total_cmp(&a.stats.mean)
                    .then(a.complexity.cmp(&b.complexity))
                    .then(a.id.cmp(&b.id))
            })
            .expect("generation() refuses a search left without members");
        // One sort and one pick per generation, shared by the report, the TensorBoard curve and the page's detail.
        let first_front = nsga2::first_front(&objectives(pop));
        let front_size = first_front.len();
        let candidates: Vec<Candidate> = pop.iter().map(Individual::candidate).collect();
        let picked = pick::pick(&candidates, &self.cfg.pick).ok();
        let pick = picked.map(|i| (pop[i].id, pop[i].complexity));
        let row = HistoryRow {
            generation: g,
            budget: self.cfg.schedule.budget(g),
            episodes,
            total_episodes: s.episodes,
            steps,
            best_mean: best.stats.mean,
            best_complexity: best.complexity,
            best_evaluations: best.stats.n,
            population_mean: pop.iter().map(|m| m.stats.mean).sum::<f64>() / pop.len() as f64,
            front_size,
            min_complexity: pop.iter().map(|m| m.complexity).min().unwrap_or(0),
            wall_seconds: wall,
        };
        tracing::debug!(generation = g, episodes, steps, best = row.best_mean, "generation done");
        s.history.push(row.clone());
        let elapsed = self.started.elapsed().as_secs_f64();
        self.checkpoint(elapsed)?;
        if self.progress.wants_detail() {
            let detail = self.detail(
                g,
                generation.spread,
                row.population_mean,
                pick.map(|(id, _)| id),
                &first_front,
            );
            self.progress.detail(&detail);
        }
        let rate = |x: u64| if elapsed > 0.0 { x as f64 / elapsed } else { 0.0 };
        let occupancy = self.evaluator.occupancy();
        let utilisation = occupancy
            .zip(self.occupancy)
            .and_then(|(now, then)| now.busy_share_since(&then));
        self.occupancy = occupancy;
        // A validated configuration and a non-empty search always give a pick; the best policy stands in otherwise.
        let pick_complexity = pick.map_or(row.best_complexity, |(_, complexity)| complexity);
        self.progress.generation(&GenerationReport {
            generation: g,
            generations: self.cfg.evolution.generations,
            episodes: self.state.episodes,
            planned_episodes: planned,
            episodes_per_second: rate(self.session.0),
            steps_per_second: rate(self.session.1),
            best_mean: row.best_mean,
            best_complexity: row.best_complexity,
            front_size,
            generation_episodes_per_second: if wall > 0.0 { episodes as f64 / wall } else { 0.0 },
            evaluator_status: self.evaluator.live_status(),
            population_mean: row.population_mean,
            pick_complexity,
            utilisation,
        });
        Ok(())
    }

    /// Queues the checkpoint of the committed state (and the history so far) for writing; serialisation
    /// happens on the writer thread.
    fn checkpoint(&mut self, session_elapsed: f64) -> Result<(), TrainError> {
        let s = &self.state;
        let ck = Checkpoint {
            format: CHECKPOINT_FORMAT,
            genome: G::KIND,
            config: self.cfg.clone(),
            env: self.env.clone(),
            generation: s.generation.unwrap_or(0),
            next_id: s.next_id,
            rng: s.rng.clone(),
            population: s.search.members().iter().map(Individual::save).collect(),
            archive: s.search.archive().map(|a| a.iter().map(Individual::save).collect()),
            episodes: s.episodes,
            steps: s.steps,
            batches: s.batches,
            wall_seconds: s.wall_before + session_elapsed,
            sessions: s.sessions,
            invalid_policies: s.invalid_policies,
            invalid_episodes: s.invalid_episodes,
            history: s.history.clone(),
        };
        let dir = self.dir.clone();
        let extra = self.search_files(None);
        if let Some(written) = self.progress.checkpoint_written(ck.generation) {
            self.writer.then(written);
        }
        Ok(self.writer.submit(Box::new(move || {
            let mut files = vec![
                PendingFile {
                    path: dir.file(CHECKPOINT_FILE),
                    bytes: ck.to_bytes(&dir)?,
                    sync: true,
                },
                // Derived from the checkpoint's history: no need to pay for a device flush.
                PendingFile {
                    path: dir.file("history.csv"),
                    bytes: output::history::render(&ck.history).into_bytes(),
                    sync: false,
                },
            ];
            for f in extra {
                files.push(render_search_file(&dir, f)?);
            }
            Ok(files)
        }))?)
    }

    /// The search's own files ([`Search::files`]) after the last completed generation.
    fn search_files(&self, chosen: Option<u64>) -> Vec<SearchFile> {
        self.state.search.files(&FileContext {
            env: &self.env,
            shape: &self.shape,
            generation: self.state.generation.unwrap_or(0),
            chosen,
        })
    }

    /// The live page's view of committed generation `g` (only built when a progress wants it): the pick, and
    /// the front as `front.json` would list it now, from the members of `first_front` (indices into the search's
    /// members).
    fn detail(
        &self,
        g: u32,
        spread: Vec<(u64, u64)>,
        population_mean: f64,
        pick: Option<u64>,
        first_front: &[usize],
    ) -> crate::progress::GenerationDetail {
        let members = self.state.search.members();
        // Only the front's members are cloned here; their formulas are made on the receiver's thread.
        let front: Vec<Individual<G>> = first_front.iter().map(|&i| members[i].clone()).collect();
        let off_front: Vec<Individual<G>> = pick
            .filter(|&id| !front.iter().any(|m| m.id == id))
            .and_then(|id| members.iter().find(|m| m.id == id))
            .cloned()
            .into_iter()
            .collect();
        let (env, env_off) = (self.env.clone(), self.env.clone());
        crate::progress::GenerationDetail {
            generation: g,
            budget: self.cfg.schedule.budget(g),
            spread,
            population_mean,
            pick,
            front: crate::progress::FrontBuilder(Arc::new(move || report::live_front(&env, &front, pick))),
            pick_off_front: crate::progress::FrontBuilder(Arc::new(move || {
                report::live_entries(&env_off, &off_front, pick)
            })),
        }
    }

    /// Picks the policy, tests it and writes every output.
    fn finish(&mut self) -> Result<RunSummary, Halt> {
        let train_wall = self.state.wall_before + self.started.elapsed().as_secs_f64();
        // With [validation] (and [tuning]) the pick is on fresh episodes: crate::final_pick.
        let finalists = self.final_pick()?;
        let members = self.state.search.members();
        let chosen = match &finalists {
            Some(f) => f.members[f.chosen].clone(),
            None => {
                let candidates: Vec<Candidate> = members.iter().map(Individual::candidate).collect();
                members[pick::pick(&candidates, &self.cfg.pick)?].clone()
            }
        };
        self.progress.message(&format!(
            "testing policy {} (complexity {}, training mean {:.2}) on {} fresh episodes",
            chosen.id, chosen.complexity, chosen.stats.mean, self.cfg.test.episodes
        ));
        let test_started = Instant::now();
        let (stats, steps) = self.test(&chosen)?;
        if stats.rejected > 0 {
            // Fresh seeds found what training did not: said, and recorded (policy.json's test_invalid_episodes).
            self.progress.message(&format!(
                "policy {} returned NaN, an infinity or a return beyond ±1e100 in {} of its {} test episodes; the \
                 test mean is over the other {}",
                chosen.id,
                stats.rejected,
                stats.episodes(),
                stats.n
            ));
        }
        let s = &self.state;
        let totals = RunTotals {
            episodes: s.episodes,
            steps: s.steps,
            batches: s.batches,
            sessions: s.sessions,
            invalid_policies: s.invalid_policies,
            invalid_episodes: s.invalid_episodes,
            train_wall,
            test_wall: test_started.elapsed().as_secs_f64(),
            evaluator: self.evaluator.describe(),
            validation: finalists.as_ref().map_or_else(Default::default, |f| f.validation_spend),
            tuning: finalists.as_ref().map_or_else(Default::default, |f| f.tuning_spend),
        };
        let report = report::assemble(
            &self.cfg,
            &self.env,
            s.search.members(),
            &chosen,
            TestResult { stats, steps },
            &totals,
            finalists.as_ref().map(|f| report::Validation {
                finalists: &f.members,
                stats: &f.validation,
                tuned_from: &f.tuned_from,
            }),
        )
        .map_err(|u| TrainError::Compile {
            id: u.id,
            env: self.env.id.clone(),
            error: u.error,
        })?;
        // Before the report: a run whose report files exist has its search's files too. After the writer's
        // last checkpoint, which must not replace them with its own.
        // A tuned policy is not in the search's archive: its original (same structure, other constants) is.
        let in_archive = finalists
            .as_ref()
            .and_then(|f| {
                f.tuned_from
                    .iter()
                    .find(|(id, _)| *id == chosen.id)
                    .map(|&(_, from)| from)
            })
            .unwrap_or(chosen.id);
        let files = self.search_files(Some(in_archive));
        if !files.is_empty() {
            self.writer.wait()?;
        }
        for f in files {
            let file = render_search_file(self.dir, f)?;
            output::write_atomic_with(&file.path, &file.bytes, false)?;
        }
        report::write(self.dir, &report)?;
        Ok(RunSummary {
            policy: report.policy,
            front: report.front,
            run: report.run,
        })
    }

    /// The final phase of a run with `[validation]` ([`crate::final_pick`]: validation, tuning, the pick on
    /// validation means); `None` when validation is off. A pure function of the committed state, so a stop in it
    /// resumes from the last checkpoint to the same result.
    fn final_pick(&mut self) -> Result<Option<final_pick::Finalists<G>>, Halt> {
        if self.cfg.validation.is_off() {
            return Ok(None);
        }
        let tuning = if self.cfg.tuning.is_off() {
            String::new()
        } else {
            format!(
                ", tuning the constants of up to {} of them (at most {} episodes)",
                self.cfg.tuning.members,
                self.cfg.tuning.max_episodes()
            )
        };
        self.progress.message(&format!(
            "validating the final front on {} fresh episodes each{tuning}",
            self.cfg.validation.episodes
        ));
        let members = self.state.search.members();
        let mut simulate = |jobs: Vec<EpisodeJob>| self.simulate(jobs);
        let f = final_pick::choose(members, &self.cfg, &self.shape, self.state.next_id, &mut simulate)?;
        Ok(Some(f))
    }

    /// The chosen policy's returns on `test.episodes` fresh episodes, and the steps they took.
    fn test(&self, chosen: &Individual<G>) -> Result<(ReturnStats, u64), Halt> {
        let total = self.cfg.test.episodes;
        let mut stats = ReturnStats::default();
        let mut steps = 0u64;
        let mut start = 0u64;
        while start < total {
            let end = start.saturating_add(TEST_BATCH as u64).min(total);
            let jobs: Vec<EpisodeJob> = (start..end)
                .map(|i| EpisodeJob {
                    policy: chosen.code.clone(),
                    seed: seeds::test_seed(self.cfg.seed, chosen.id, i),
                    descriptor_indices: Vec::new(),
                })
                .collect();
            for r in self.simulate(jobs)? {
                stats.push(r.episode_return);
                steps = steps.saturating_add(r.steps);
            }
            start = end;
        }
        Ok((stats, steps))
    }
}

/// Renders one of the search's files for `dir`.
fn render_search_file(dir: &RunDir, f: SearchFile) -> Result<PendingFile, OutputError> {
    let path = dir.file(f.name);
    let bytes = (f.render)().map_err(|problem| OutputError::Unwritable {
        path: path.display().to_string(),
        problem,
    })?;
    Ok(PendingFile {
        path,
        bytes,
        sync: false,
    })
}
