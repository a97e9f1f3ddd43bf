//! The evolution engine: a (μ+λ) NSGA-II over tree teams whose returns are estimated by the UCB bandit,
//! checkpointed after every generation, then the pick of the returned policy and its test on fresh
//! episodes. It is a library call ([`train`], [`resume`]) that simulates only through an [`Evaluator`],
//! so embedded threads and remote workers are interchangeable, and a run is a pure function of its
//! configuration (seed included).
//!
//! Generation 0 is the initial population (μ random teams); generations 1..=G each make λ offspring by
//! binary tournaments on (rank, crowding) and DEAP's `varOr` (crossover, else mutation, else a copy),
//! evaluate parents + offspring with the bandit, and keep μ by NSGA-II selection.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

use gprl_core::bytecode::ActionKind;
use gprl_core::envs::EnvSpec;
use gprl_core::rng::{PortableRng, below, unit_f64};

use crate::checkpoint::{CHECKPOINT_FILE, CHECKPOINT_FORMAT, Checkpoint, CheckpointError};
use crate::config::{ConfigError, RunConfig};
use crate::evaluator::{EpisodeJob, EpisodeResult, EvalError, Evaluator, PolicyCode};
use crate::nsga2;
use crate::output::front::{FrontEntry, FrontFile};
use crate::output::history::HistoryRow;
use crate::output::pareto::{ParetoPlot, PlotPoint};
use crate::output::policy::PolicyFile;
use crate::output::run_info::RunInfo;
use crate::output::{self, BackgroundWriter, OutputError, PendingFile, RunDir};
use crate::pick::{self, Candidate, PickError};
use crate::population::{Individual, action_kind, objectives};
use crate::progress::{GenerationReport, Progress, RunStart};
use crate::seeds;
use crate::tree::{CompileError, FORMULA_NOTE, Team};
use crate::ucb::{self, Arm, ReturnStats};

/// Test episodes per evaluator batch (the stop flag is checked between batches).
const TEST_BATCH: usize = 250;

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
    /// A team did not compile (a bug in the tree operators, or an environment they cannot serve).
    #[error("policy {id} does not compile for {env}: {error}")]
    Compile {
        /// The policy.
        id: u64,
        /// The environment.
        env: String,
        /// Why.
        error: CompileError,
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
struct State {
    /// Last completed generation.
    generation: Option<u32>,
    /// Next policy id.
    next_id: u64,
    /// The evolution RNG.
    rng: PortableRng,
    /// The survivors, by increasing id.
    population: Vec<Individual>,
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
    /// History rows so far.
    history: Vec<HistoryRow>,
}

/// Everything a session works with.
struct Engine<'a> {
    /// The configuration.
    cfg: RunConfig,
    /// The environment.
    env: EnvSpec,
    /// How outputs become actions.
    kind: ActionKind,
    /// Trees per team.
    n_trees: usize,
    /// Where episodes run.
    evaluator: &'a dyn Evaluator,
    /// The run directory.
    dir: &'a RunDir,
    /// The stop request.
    stop: &'a StopFlag,
    /// Progress events.
    progress: &'a mut dyn Progress,
    /// The state.
    state: State,
    /// When this session started.
    started: Instant,
    /// Episodes and steps of this session (for rates).
    session: (u64, u64),
    /// Writes checkpoints and the history while the next generation runs.
    writer: BackgroundWriter,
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
    if dir.file(CHECKPOINT_FILE).exists() {
        return Err(TrainError::Exists(dir.path.display().to_string()));
    }
    dir.create()?;
    dir.write("config.toml", cfg.to_toml()?.as_bytes())?;
    let state = State {
        generation: None,
        next_id: 0,
        rng: seeds::evolution_rng(cfg.seed),
        population: Vec::new(),
        episodes: 0,
        steps: 0,
        batches: 0,
        wall_before: 0.0,
        sessions: 1,
        history: Vec::new(),
    };
    Engine::new(cfg.clone(), env.clone(), evaluator, dir, stop, progress, state).run()
}

/// The files a finished run writes after its last generation, in the order they are written.
pub const FINAL_OUTPUTS: [&str; 5] = ["front.json", "front.csv", "policy.json", "run.json", "pareto.svg"];

/// Whether the run checkpointed in `dir` as `ck` has finished: every generation ran and every final output
/// was written (a run stopped between its last generation and its test has not).
pub fn is_finished(dir: &RunDir, ck: &Checkpoint) -> bool {
    ck.generation >= ck.config.evolution.generations && FINAL_OUTPUTS.iter().all(|f| dir.file(f).exists())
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
    let (kind, _) = action_kind(&ck.env);
    let n_inputs = ck.env.obs_dim();
    let mut population = Vec::with_capacity(ck.population.len());
    for saved in ck.population {
        let id = saved.id;
        population.push(
            Individual::restore(saved, n_inputs, kind).map_err(|error| TrainError::Compile {
                id,
                env: ck.env.id.clone(),
                error,
            })?,
        );
    }
    let state = State {
        generation: Some(ck.generation),
        next_id: ck.next_id,
        rng: ck.rng,
        population,
        episodes: ck.episodes,
        steps: ck.steps,
        batches: ck.batches,
        wall_before: ck.wall_seconds,
        sessions: ck.sessions + 1,
        history: ck.history,
    };
    dir.write("config.toml", ck.config.to_toml()?.as_bytes())?;
    Engine::new(ck.config, ck.env, evaluator, dir, stop, progress, state).run()
}

/// The result of one completed generation, before it is committed.
struct Generation {
    /// The survivors, by id.
    survivors: Vec<Individual>,
    /// The RNG after the generation.
    rng: PortableRng,
    /// The next id after the generation.
    next_id: u64,
    /// Episodes, steps and batches spent.
    spend: (u64, u64, u64),
}

impl<'a> Engine<'a> {
    /// An engine over `state`.
    fn new(
        cfg: RunConfig,
        env: EnvSpec,
        evaluator: &'a dyn Evaluator,
        dir: &'a RunDir,
        stop: &'a StopFlag,
        progress: &'a mut dyn Progress,
        state: State,
    ) -> Engine<'a> {
        let (kind, n_trees) = action_kind(&env);
        Engine {
            cfg,
            env,
            kind,
            n_trees,
            evaluator,
            dir,
            stop,
            progress,
            state,
            started: Instant::now(),
            session: (0, 0),
            writer: BackgroundWriter::new(),
        }
    }

    /// Runs the remaining generations, then picks, tests and writes the outputs.
    fn run(mut self) -> Result<TrainOutcome, TrainError> {
        let e = &self.cfg.evolution;
        let planned = self
            .cfg
            .schedule
            .total_episodes(e.generations, e.mu, e.lambda, self.cfg.ucb.k);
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
    fn individual(&self, id: u64, team: Team) -> Result<Individual, TrainError> {
        Individual::new(id, team, self.env.obs_dim(), self.kind).map_err(|error| TrainError::Compile {
            id,
            env: self.env.id.clone(),
            error,
        })
    }

    /// Runs generation `g` without touching the committed state.
    fn generation(&self, g: u32) -> Result<Generation, Halt> {
        let mut rng = self.state.rng.clone();
        let mut next_id = self.state.next_id;
        let n_inputs = self.env.obs_dim();
        let mut pool: Vec<Individual> = self.state.population.clone();
        let teams: Vec<Team> = if g == 0 {
            (0..self.cfg.evolution.mu)
                .map(|_| Team::random(self.n_trees, n_inputs, &self.cfg.tree, &mut rng))
                .collect()
        } else {
            self.offspring(&pool, &mut rng)
        };
        for team in teams {
            pool.push(self.individual(next_id, team)?);
            next_id += 1;
        }
        let budget = self.cfg.schedule.budget(g);
        let mut arms: Vec<Arm> = pool
            .iter()
            .map(|m| Arm {
                id: m.id,
                stats: m.stats,
                n_start: m.stats.n,
            })
            .collect();
        let codes: Vec<Arc<PolicyCode>> = pool.iter().map(|m| m.code.clone()).collect();
        let mut steps = 0u64;
        let run_seed = self.cfg.seed;
        let spend = ucb::evaluate_generation(&mut arms, budget, &self.cfg.ucb, |arms, picked| {
            let jobs: Vec<EpisodeJob> = picked
                .iter()
                .map(|&i| EpisodeJob {
                    policy: codes[i].clone(),
                    // The episode index is the number of returns the policy already has.
                    seed: seeds::train_seed(run_seed, arms[i].id, arms[i].stats.n),
                    descriptor_indices: Vec::new(),
                })
                .collect();
            let results = self.simulate(&jobs)?;
            steps += results.iter().map(|r| r.steps).sum::<u64>();
            Ok::<_, Halt>(results.into_iter().map(|r| r.episode_return).collect())
        })?;
        for (m, a) in pool.iter_mut().zip(&arms) {
            m.stats = a.stats;
        }
        let keep = nsga2::select(&objectives(&pool), self.cfg.evolution.mu);
        let mut slots: Vec<Option<Individual>> = pool.into_iter().map(Some).collect();
        let survivors = keep.into_iter().filter_map(|i| slots[i].take()).collect();
        Ok(Generation {
            survivors,
            rng,
            next_id,
            spend: (spend.episodes, steps, spend.batches),
        })
    }

    /// Runs one batch through the evaluator, unless a stop was asked for.
    fn simulate(&self, jobs: &[EpisodeJob]) -> Result<Vec<EpisodeResult>, Halt> {
        if self.stop.is_stopped() {
            return Err(Halt::Stop);
        }
        let results = match self.evaluator.evaluate(&self.env, jobs) {
            Ok(r) => r,
            // An interrupted evaluator (SIGINT reached it first) is a stop, not a failure.
            Err(EvalError::Interrupted(_)) if self.stop.is_stopped() => return Err(Halt::Stop),
            Err(e) => return Err(e.into()),
        };
        if results.len() != jobs.len() {
            return Err(TrainError::ResultCount {
                got: results.len(),
                expected: jobs.len(),
            }
            .into());
        }
        Ok(results)
    }

    /// λ offspring of `parents`: tournaments on (rank, crowding), then DEAP's `varOr`.
    fn offspring(&self, parents: &[Individual], rng: &mut PortableRng) -> Vec<Team> {
        let e = &self.cfg.evolution;
        let ranking = nsga2::rank(&objectives(parents));
        let mating: Vec<&Team> = nsga2::tournament_dcd(&ranking, e.lambda, rng)
            .into_iter()
            .map(|i| &parents[i].team)
            .collect();
        let n = mating.len() as u64;
        let n_inputs = self.env.obs_dim();
        (0..e.lambda)
            .map(|_| {
                let r = unit_f64(rng);
                if r < e.p_crossover {
                    // Two distinct members of the mating pool (DEAP's random.sample(pool, 2)).
                    let a = below(rng, n) as usize;
                    let b = if n > 1 {
                        let b = below(rng, n - 1) as usize;
                        if b >= a { b + 1 } else { b }
                    } else {
                        a
                    };
                    mating[a].crossover(mating[b], &self.cfg.tree, rng).0
                } else if r < e.p_crossover + e.p_mutation {
                    mating[below(rng, n) as usize].mutate(n_inputs, &self.cfg.tree, rng)
                } else {
                    mating[below(rng, n) as usize].clone()
                }
            })
            .collect()
    }

    /// Commits a completed generation: state, history, checkpoint, progress.
    fn commit(&mut self, g: u32, generation: Generation, wall: f64, planned: u64) -> Result<(), TrainError> {
        let (episodes, steps, batches) = generation.spend;
        let s = &mut self.state;
        s.generation = Some(g);
        s.rng = generation.rng;
        s.next_id = generation.next_id;
        s.population = generation.survivors;
        s.episodes += episodes;
        s.steps += steps;
        s.batches += batches;
        self.session.0 += episodes;
        self.session.1 += steps;
        let pop = &s.population;
        let best = pop
            .iter()
            .min_by(|a, b| {
                b.stats
                    .mean
                    .total_cmp(&a.stats.mean)
                    .then(a.complexity.cmp(&b.complexity))
                    .then(a.id.cmp(&b.id))
            })
            .expect("μ ≥ 1 survivors");
        let front_size = nsga2::non_dominated_sort(&objectives(pop)).first().map_or(0, Vec::len);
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
        let rate = |x: u64| if elapsed > 0.0 { x as f64 / elapsed } else { 0.0 };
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
        });
        Ok(())
    }

    /// Queues the checkpoint of the committed state (and the history so far) for writing; serialisation
    /// happens on the writer thread.
    fn checkpoint(&mut self, session_elapsed: f64) -> Result<(), TrainError> {
        let s = &self.state;
        let ck = Checkpoint {
            format: CHECKPOINT_FORMAT,
            config: self.cfg.clone(),
            env: self.env.clone(),
            generation: s.generation.unwrap_or(0),
            next_id: s.next_id,
            rng: s.rng.clone(),
            population: s.population.iter().map(Individual::save).collect(),
            episodes: s.episodes,
            steps: s.steps,
            batches: s.batches,
            wall_seconds: s.wall_before + session_elapsed,
            sessions: s.sessions,
            history: s.history.clone(),
        };
        let dir = self.dir.clone();
        Ok(self.writer.submit(Box::new(move || {
            Ok(vec![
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
            ])
        }))?)
    }

    /// Picks the policy, tests it and writes every output.
    fn finish(&mut self) -> Result<RunSummary, Halt> {
        let train_wall = self.state.wall_before + self.started.elapsed().as_secs_f64();
        let pop = &self.state.population;
        let candidates: Vec<Candidate> = pop
            .iter()
            .map(|m| Candidate {
                id: m.id,
                mean: m.stats.mean,
                evaluations: m.stats.n,
                complexity: m.complexity,
            })
            .collect();
        let chosen_index = pick::pick(&candidates, &self.cfg.pick)?;
        let chosen = pop[chosen_index].clone();
        self.progress.message(&format!(
            "testing policy {} (complexity {}, training mean {:.2}) on {} fresh episodes",
            chosen.id, chosen.complexity, chosen.stats.mean, self.cfg.test.episodes
        ));
        let test_started = Instant::now();
        let (test, test_steps) = self.test(&chosen)?;
        let test_wall = test_started.elapsed().as_secs_f64();

        let names: Vec<String> = self.env.obs_names.clone();
        let feature_names = |m: &Individual| -> Vec<String> {
            m.features()
                .into_iter()
                .map(|i| names.get(usize::from(i)).cloned().unwrap_or_else(|| format!("x{i}")))
                .collect()
        };
        let entry = |m: &Individual| {
            let simple = m.team.simplified();
            let entry = FrontEntry {
                id: m.id,
                mean: m.stats.mean,
                std: m.stats.std(),
                evaluations: m.stats.n,
                complexity: m.complexity,
                simplified_complexity: simple.complexity(),
                features: feature_names(m),
                formula: simple.formula(&self.env.obs_names, &self.env.action, self.kind),
                bytecode: hex::encode(&m.code.bytes()),
                chosen: m.id == chosen.id,
                duplicates: 0,
                duplicate_ids: Vec::new(),
            };
            // The simplified team computes what the team computes, and so does its canonical operand order:
            // equal bytecode, the same policy.
            let key = simple
                .canonical()
                .try_compile(self.env.obs_dim(), self.kind)
                .map_err(|error| TrainError::Compile {
                    id: m.id,
                    env: self.env.id.clone(),
                    error,
                })?;
            Ok::<_, TrainError>((entry, key.encode()))
        };
        let points = objectives(pop);
        // The population stays as NSGA-II left it; only the report lists each distinct policy once.
        let first_front = nsga2::non_dominated_sort(&points)
            .into_iter()
            .next()
            .unwrap_or_default();
        let members = first_front
            .iter()
            .map(|&i| entry(&pop[i]))
            .collect::<Result<Vec<_>, _>>()?;
        let front_file = FrontFile {
            env: self.env.id.clone(),
            seed: self.cfg.seed,
            generations: self.cfg.evolution.generations,
            front: output::front::distinct(members),
        };
        let chosen_entry = entry(&chosen)?.0;
        let policy = PolicyFile {
            formula: chosen_entry.formula.clone(),
            formula_note: FORMULA_NOTE.to_string(),
            complexity: chosen.complexity,
            simplified_complexity: chosen_entry.simplified_complexity,
            features: chosen_entry.features.clone(),
            bytecode: chosen_entry.bytecode.clone(),
            test_mean: test.mean,
            test_std: test.std(),
            test_episodes: test.n,
            test_seed: self.cfg.seed,
            id: chosen.id,
            train_mean: chosen.stats.mean,
            train_std: chosen.stats.std(),
            train_evaluations: chosen.stats.n,
            pick: self.cfg.pick.rule.clone(),
            env: self.env.clone(),
            obs_names: self.env.obs_names.clone(),
            action_kind: self.kind,
            team: chosen.team.clone(),
        };
        let s = &self.state;
        let wall = train_wall + test_wall;
        let run = RunInfo {
            env: self.env.id.clone(),
            seed: self.cfg.seed,
            generations: self.cfg.evolution.generations,
            episodes: s.episodes + test.n,
            steps: s.steps + test_steps,
            wall_seconds: wall,
            train_episodes: s.episodes,
            train_steps: s.steps,
            train_wall_seconds: train_wall,
            test_episodes: test.n,
            test_steps,
            batches: s.batches,
            steps_per_second: if train_wall > 0.0 {
                s.steps as f64 / train_wall
            } else {
                0.0
            },
            episodes_per_second: if train_wall > 0.0 {
                s.episodes as f64 / train_wall
            } else {
                0.0
            },
            evaluator: self.evaluator.describe(),
            sessions: s.sessions,
        };
        let plot = ParetoPlot {
            title: format!("{} (seed {}): mean return vs complexity", self.env.id, self.cfg.seed),
            population: pop
                .iter()
                .map(|m| PlotPoint {
                    complexity: m.complexity,
                    mean: m.stats.mean,
                })
                .collect(),
            front: front_file
                .front
                .iter()
                .map(|e| PlotPoint {
                    complexity: e.complexity,
                    mean: e.mean,
                })
                .collect(),
            chosen: PlotPoint {
                complexity: chosen.complexity,
                mean: chosen.stats.mean,
            },
        };
        output::front::write(self.dir, &front_file)?;
        self.dir.write_json("policy.json", &policy)?;
        self.dir.write_json("run.json", &run)?;
        output::pareto::write(self.dir, &plot)?;
        Ok(RunSummary {
            policy,
            front: front_file,
            run,
        })
    }

    /// The chosen policy's returns on `test.episodes` fresh episodes, and the steps they took.
    fn test(&self, chosen: &Individual) -> Result<(ReturnStats, u64), Halt> {
        let total = self.cfg.test.episodes;
        let mut stats = ReturnStats::default();
        let mut steps = 0;
        let mut start = 0u64;
        while start < total {
            let end = (start + TEST_BATCH as u64).min(total);
            let jobs: Vec<EpisodeJob> = (start..end)
                .map(|i| EpisodeJob {
                    policy: chosen.code.clone(),
                    seed: seeds::test_seed(self.cfg.seed, chosen.id, i),
                    descriptor_indices: Vec::new(),
                })
                .collect();
            for r in self.simulate(&jobs)? {
                stats.push(r.episode_return);
                steps += r.steps;
            }
            start = end;
        }
        Ok((stats, steps))
    }
}
