//! The generation loop: a search ([`crate::search`]) over a genome ([`crate::genome`]) with the UCB bandit's
//! evaluation, one committed generation at a time, then the final phase (validation and tuning when
//! configured, [`crate::finish`]), the pick and the test of the chosen policy on fresh episodes. It simulates only
//! through an [`Evaluator`], says what happens only through a [`Progress`], and touches no file: after each
//! generation [`Engine::step`] hands back the [`Checkpoint`] of the committed state for the caller to store, and
//! [`Engine::finish`] hands back what the run produced ([`Finished`]) for the caller to report. A run is a pure
//! function of its configuration (seed included).
//!
//! Generation 0 is the search's initial population; generations 1..=G each add the search's offspring,
//! evaluate the pool it names with the bandit, and tell the search the results. With the preset search,
//! (μ+λ) NSGA-II over tree teams, that is the paper's algorithm.
//!
//! After a generation's evaluation, policies with a rejected return (NaN, infinite, beyond ±1e100: invalid, see
//! [`crate::eval::ucb`]) are dropped before the search is told the results, so a search only ever sees finite
//! statistics, and the counts go to the checkpoint. A generation that leaves the search with no member is an
//! error ([`RunError::NoValidPolicy`]). A generation runs on a copy of the search and is committed whole, so a
//! stop in the middle leaves the last checkpoint valid. Nothing in the loop reads `evolution.generations` except
//! to know whether a generation is the last (`--resume --generations N` relies on it).

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

use gprl_core::envs::EnvSpec;
use gprl_core::rng::PortableRng;

use crate::checkpoint::{CHECKPOINT_FORMAT, Checkpoint, CheckpointError};
use crate::config::{ConfigError, RunConfig};
use crate::eval::ucb::{self, Arm, ReturnStats};
use crate::eval::{EpisodeJob, EpisodeResult, EvalError, Evaluator, Occupancy, PolicyCode, Spend, Ticket};
use crate::finish::pick::{self, Candidate, PickError};
use crate::finish::{self, Finalists};
use crate::genome::{Genome, Shape};
use crate::history::HistoryRow;
use crate::population::{Individual, SavedIndividual, objectives};
use crate::progress::{FrontMembers, GenerationDetail, GenerationReport, Progress, RunStart};
use crate::search::{Breeding, Grid, Search, select};
use crate::seeds;
use crate::teacher;
use crate::tune;

/// Test episodes per evaluator batch (the stop flag is checked between batches).
const TEST_BATCH: usize = 250;

/// Most bytes the initial population's genomes may take by [`Genome::random_size_bound`] (μ of them): a
/// configuration past it is refused before the run writes anything, instead of aborting on a failed allocation.
pub const MAX_INITIAL_BYTES: u64 = 2 << 30;

/// A shared flag that asks the engine to stop at the next batch boundary (e.g. on SIGINT). The last
/// completed generation's checkpoint stays valid, so a resumed run continues from there.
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
}

/// Why a run cannot go on.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    /// The configuration is invalid.
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// The evaluator failed.
    #[error(transparent)]
    Eval(#[from] EvalError),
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

/// Why a step of the run did not complete.
#[derive(Debug)]
pub enum Halt {
    /// The stop flag was set (or the evaluator was interrupted because of it).
    Stop,
    /// A real error.
    Error(RunError),
}

impl From<RunError> for Halt {
    fn from(e: RunError) -> Halt {
        Halt::Error(e)
    }
}

impl From<EvalError> for Halt {
    fn from(e: EvalError) -> Halt {
        Halt::Error(e.into())
    }
}

impl From<PickError> for Halt {
    fn from(e: PickError) -> Halt {
        Halt::Error(e.into())
    }
}

/// What the engine works with during a session: where episodes run, the stop request, and where progress goes.
pub struct Context<'a> {
    /// Where episodes run.
    pub evaluator: &'a dyn Evaluator,
    /// The stop request.
    pub stop: &'a StopFlag,
    /// Progress events.
    pub progress: &'a mut dyn Progress,
}

/// What one call of [`Engine::step`] did.
#[derive(Debug)]
pub enum Step {
    /// A generation completed and was committed; its checkpoint is for the caller to store.
    Committed(Box<Checkpoint>),
    /// Every generation has run: [`Engine::finish`] is next.
    Done,
}

/// The engine's state between generations (what a checkpoint holds).
#[derive(Clone, Debug)]
struct State<S> {
    /// Last completed generation.
    generation: Option<u32>,
    /// Next policy id.
    next_id: u64,
    /// The evolution RNG.
    rng: PortableRng,
    /// The search, holding its members.
    search: S,
    /// Training episodes, steps and batches so far.
    spent: Spend,
    /// Training wall seconds of earlier sessions.
    wall_before: f64,
    /// Sessions including this one.
    sessions: u32,
    /// Policies dropped as invalid so far.
    invalid_policies: u64,
    /// Training episodes with a rejected return so far.
    invalid_episodes: u64,
    /// Offspring culled as duplicates so far.
    culled: u64,
    /// History rows so far.
    history: Vec<HistoryRow>,
}

/// The result of one completed generation, before it is committed.
struct Generation<S> {
    /// The search after the generation.
    search: S,
    /// The RNG after the generation.
    rng: PortableRng,
    /// The next id after the generation.
    next_id: u64,
    /// What the generation spent (the bandit's and the offspring tuning's).
    spend: Spend,
    /// Policies dropped as invalid, and their rejected episodes.
    invalid: (u64, u64),
    /// Offspring culled as duplicates (`[evaluation] cull_duplicates`).
    culled: u64,
    /// Episodes each policy of the pool got, as (id, episodes), for the live page.
    spread: Vec<(u64, u64)>,
}

/// What a finished run produced, for the caller to report: the members the search ends with, the chosen policy
/// and its test, the final phase's finalists when it ran, and the totals.
#[derive(Clone, Debug)]
pub struct Finished<G> {
    /// The search's members after the last generation.
    pub members: Vec<Individual<G>>,
    /// The returned policy.
    pub chosen: Individual<G>,
    /// The id under which the chosen policy is in the search's grid (a tuned policy's original), for marking it.
    pub in_grid: u64,
    /// Its returns on the test episodes.
    pub test: ReturnStats,
    /// The steps the test episodes took.
    pub test_steps: u64,
    /// The final phase's finalists (`None` without `[validation]`).
    pub finalists: Option<Finalists<G>>,
    /// The run's totals.
    pub totals: Totals,
}

/// A finished run's totals over all its sessions.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Totals {
    /// Training episodes, steps and batches.
    pub training: Spend,
    /// Sessions (1 + resumes).
    pub sessions: u32,
    /// Policies dropped as invalid.
    pub invalid_policies: u64,
    /// Training episodes with a rejected return.
    pub invalid_episodes: u64,
    /// Offspring culled as duplicates before they were evaluated (`[evaluation] cull_duplicates`).
    pub culled: u64,
    /// Training wall seconds (all sessions).
    pub train_wall: f64,
    /// Wall seconds of the test.
    pub test_wall: f64,
    /// What the validation spent.
    pub validation: Spend,
    /// What the final tuning spent.
    pub tuning: Spend,
}

/// A run in progress: its configuration, environment and committed state.
pub struct Engine<G, S> {
    /// The configuration.
    cfg: RunConfig,
    /// The environment.
    env: EnvSpec,
    /// The shape of every policy.
    shape: Shape,
    /// The committed state.
    state: State<S>,
    /// When this session started ([`Engine::begin`]).
    started: Instant,
    /// Episodes and steps of this session (for rates).
    session: (u64, u64),
    /// The episodes the whole training plans, set by [`Engine::begin`].
    planned: u64,
    /// Set once the session said that the lag leaves slots idle (it says so once).
    warned_idle: bool,
    /// Set once the session said that invalid policies were dropped (it says so once; run.json counts them).
    warned_invalid: bool,
    /// The evaluator's occupancy when the last generation was reported (the session's start at first), for the
    /// next report's utilisation.
    occupancy: Option<Occupancy>,
    /// The genome type (the search holds the genomes).
    genome: std::marker::PhantomData<G>,
}

/// The linear teacher's template for `env` ([`teacher::template`]), or the configuration error naming
/// `teacher.episodes` and why the run's genome and environment have none.
fn teacher_template<G: Genome>(cfg: &RunConfig, shape: &Shape, env: &EnvSpec) -> Result<G, RunError> {
    teacher::template::<G>(shape, cfg.genome_section::<G>()).map_err(|e| {
        RunError::Config(ConfigError::from(crate::invalid::Invalid::new(
            "teacher.episodes",
            &cfg.teacher.episodes,
            format!("{e} in {}; set teacher.episodes = 0", env.id),
        )))
    })
}

/// Refuses a configuration whose initial population could take more than [`MAX_INITIAL_BYTES`] for `env`.
fn check_initial_size<G: Genome>(
    genome: &G::Config,
    shape: &Shape,
    env: &EnvSpec,
    mu: usize,
) -> Result<(), ConfigError> {
    let each = G::random_size_bound(shape, genome);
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

impl<G: Genome, S: Search<G>> Engine<G, S> {
    /// A fresh run of `search` (generation 0 next), after checking that its initial population fits in memory.
    pub(crate) fn fresh(cfg: RunConfig, env: EnvSpec, search: S) -> Result<Engine<G, S>, RunError> {
        let shape = Shape::of(&env);
        check_initial_size::<G>(cfg.genome_section::<G>(), &shape, &env, search.initial_size())?;
        if !cfg.teacher.is_off() {
            // Refused before anything runs: an environment the teacher cannot serve (too many gains, too high a sum).
            teacher_template::<G>(&cfg, &shape, &env)?;
        }
        let state = State {
            generation: None,
            next_id: 0,
            rng: seeds::evolution_rng(cfg.seed),
            search,
            spent: Spend::default(),
            wall_before: 0.0,
            sessions: 1,
            invalid_policies: 0,
            invalid_episodes: 0,
            culled: 0,
            history: Vec::new(),
        };
        Ok(Engine::over(cfg, env, state))
    }

    /// The run checkpointed as `ck`, its members (and archive) restored into `search`.
    pub(crate) fn restored(mut ck: Checkpoint, mut search: S) -> Result<Engine<G, S>, RunError> {
        let shape = Shape::of(&ck.env);
        // The members are rebuilt from the saved ones, which are not needed after.
        let (population, archive) = (std::mem::take(&mut ck.population), ck.archive.take());
        let env_id = ck.env.id.clone();
        let restore = |saved: SavedIndividual| {
            let id = saved.id;
            Individual::<G>::restore(saved, &shape).map_err(|error| RunError::Compile {
                id,
                env: env_id.clone(),
                error,
            })
        };
        let members = population.into_iter().map(restore).collect::<Result<Vec<_>, _>>()?;
        let archive = match archive {
            None => None,
            Some(list) => Some(list.into_iter().map(restore).collect::<Result<Vec<_>, _>>()?),
        };
        search
            .restore_at(ck.generation, members, archive)
            .map_err(|problem| CheckpointError::Inconsistent { problem })?;
        let spent = ck.spend();
        let state = State {
            generation: Some(ck.generation),
            spent,
            next_id: ck.next_id,
            rng: ck.rng,
            search,
            wall_before: ck.wall_seconds,
            sessions: ck.sessions.saturating_add(1),
            invalid_policies: ck.invalid_policies,
            invalid_episodes: ck.invalid_episodes,
            culled: ck.culled,
            history: ck.history,
        };
        Ok(Engine::over(ck.config, ck.env, state))
    }

    /// An engine over `state`.
    fn over(cfg: RunConfig, env: EnvSpec, state: State<S>) -> Engine<G, S> {
        Engine {
            shape: Shape::of(&env),
            cfg,
            env,
            state,
            started: Instant::now(),
            session: (0, 0),
            planned: 0,
            warned_idle: false,
            warned_invalid: false,
            occupancy: None,
            genome: std::marker::PhantomData,
        }
    }

    /// The run's configuration.
    pub fn config(&self) -> &RunConfig {
        &self.cfg
    }

    /// The run's environment.
    pub fn env(&self) -> &EnvSpec {
        &self.env
    }

    /// The last completed generation (`None` before generation 0 completed).
    pub fn generation(&self) -> Option<u32> {
        self.state.generation
    }

    /// Starts this session: plans the training's episodes and says so ([`Progress::start`]).
    pub fn begin(&mut self, ctx: &mut Context<'_>) {
        let e = &self.cfg.evolution;
        self.planned = self
            .state
            .search
            .planned_episodes(&self.cfg.schedule, self.cfg.ucb.k)
            .unwrap_or_else(|| {
                self.cfg
                    .schedule
                    .total_episodes(e.generations, e.mu, e.lambda, self.cfg.ucb.k)
            })
            .saturating_add(self.cfg.offspring_tuning.max_episodes_until(e.generations))
            .saturating_add(self.cfg.teacher.max_episodes());
        self.started = Instant::now();
        self.session = (0, 0);
        self.occupancy = ctx.evaluator.occupancy();
        ctx.progress.start(&RunStart {
            env: self.env.id.clone(),
            generations: e.generations,
            first_generation: self.state.generation.map_or(0, |g| g + 1),
            planned_episodes: self.planned,
            done_episodes: self.state.spent.episodes,
            evaluator: ctx.evaluator.describe(),
        });
    }

    /// Runs and commits the next generation, or says that every generation has run.
    pub fn step(&mut self, ctx: &mut Context<'_>) -> Result<Step, Halt> {
        let g = self.state.generation.map_or(0, |g| g + 1);
        if g > self.cfg.evolution.generations {
            return Ok(Step::Done);
        }
        let t0 = Instant::now();
        let generation = self.run_generation(g, ctx)?;
        let checkpoint = self.commit(g, generation, t0.elapsed().as_secs_f64(), ctx);
        Ok(Step::Committed(Box::new(checkpoint)))
    }

    /// Ends the run at its last completed generation G (a wall-clock limit, `gprl train --time`): its total
    /// becomes G, as [`Checkpoint::set_generations`] makes it on a resume, so what follows is the G-generation
    /// run's final phase. Returns the checkpoint of the run so ended, for the caller to store; an error (no
    /// generation completed yet, or a MAP-Elites run whose NSGA-II pass must still run) leaves the run as it was.
    pub fn end_here(&mut self) -> Result<Checkpoint, String> {
        let Some(g) = self.state.generation else {
            return Err("no generation has completed".to_string());
        };
        let mut ck = self.checkpoint(self.started.elapsed().as_secs_f64());
        ck.set_generations(g)?;
        self.cfg = ck.config.clone();
        Ok(ck)
    }

    /// The checkpoint of the committed state, `session_elapsed` seconds into this session.
    fn checkpoint(&self, session_elapsed: f64) -> Checkpoint {
        let s = &self.state;
        Checkpoint {
            format: CHECKPOINT_FORMAT,
            genome: G::KIND,
            config: self.cfg.clone(),
            env: self.env.clone(),
            generation: s.generation.unwrap_or(0),
            next_id: s.next_id,
            rng: s.rng.clone(),
            population: s.search.members().iter().map(Individual::save).collect(),
            archive: s.search.archive().map(|a| a.iter().map(Individual::save).collect()),
            episodes: s.spent.episodes,
            steps: s.spent.steps,
            batches: s.spent.batches,
            wall_seconds: s.wall_before + session_elapsed,
            sessions: s.sessions,
            invalid_policies: s.invalid_policies,
            invalid_episodes: s.invalid_episodes,
            culled: s.culled,
            history: s.history.clone(),
        }
    }

    /// The search's behaviour grid after the last completed generation, if it keeps one.
    pub fn grid(&self) -> Option<Grid<G>> {
        self.state.search.grid()
    }

    /// A new individual, or the compile error naming it.
    fn individual(&self, id: u64, genome: G) -> Result<Individual<G>, RunError> {
        Individual::new(id, genome, &self.shape).map_err(|error| RunError::Compile {
            id,
            env: self.env.id.clone(),
            error,
        })
    }

    /// Runs generation `g` on a copy of the search, without touching the committed state.
    fn run_generation(&mut self, g: u32, ctx: &mut Context<'_>) -> Result<Generation<S>, Halt> {
        let mut rng = self.state.rng.clone();
        let mut next_id = self.state.next_id;
        let mut search = self.state.search.clone();
        let breeding = Breeding {
            shape: &self.shape,
            genome: self.cfg.genome_section::<G>(),
        };
        let mut genomes = if g == 0 {
            search.initial(&breeding, &mut rng)
        } else {
            search.offspring(&breeding, &mut rng)
        };
        let mut taught = Spend::default();
        if g == 0 && !self.cfg.teacher.is_off() {
            // The teacher's policies take the last places of the initial population, which keeps its size and
            // leaves the evolution RNG where it was: the rest of generation 0 is the run without a teacher's.
            let (seeds, spend) = self.teach(ctx)?;
            for (slot, seed) in genomes.iter_mut().rev().zip(seeds) {
                *slot = seed;
            }
            taught = spend;
        }
        let mut new = Vec::with_capacity(genomes.len());
        for genome in genomes {
            new.push(self.individual(next_id, genome)?);
            next_id += 1;
        }
        let mut culled = 0u64;
        if self.cfg.evaluation.cull_duplicates {
            let before = new.len();
            new = cull_duplicates(new, search.members());
            culled = (before - new.len()) as u64;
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
        // Under common seeds an episode's seed is its index among the policy's episodes of this generation.
        let common = self
            .cfg
            .evaluation
            .common_seeds
            .then(|| arms.iter().map(Arm::next_episode).collect::<Vec<u64>>());
        let mut spend = {
            let sim = Simulator::new(self, ctx);
            ucb::evaluate_generation_with(
                &mut arms,
                search.first_episodes(),
                &again,
                budget,
                &self.cfg.ucb,
                self.cfg.evolution.mu,
                |arms, picked| {
                    let jobs: Vec<EpisodeJob> = picked
                        .iter()
                        .map(|&i| EpisodeJob {
                            policy: codes[i].clone(),
                            // The episode index counts the policy's committed and in-flight episodes.
                            seed: match &common {
                                None => seeds::train_seed(run_seed, arms[i].id, arms[i].next_episode()),
                                Some(first) => seeds::common_train_seed(run_seed, g, arms[i].next_episode() - first[i]),
                            },
                            descriptor_indices: descriptor_indices.clone(),
                        })
                        .collect();
                    sim.submit(jobs)
                },
                |submitted| sim.collect(submitted),
                |i, result| pool[i].descriptor.push(&result.descriptor),
            )?
        };
        spend.add(taught);
        self.warn_if_slots_idle(ctx);
        for (m, a) in pool.iter_mut().zip(&arms) {
            m.stats = a.stats;
        }
        let spread = arms
            .iter()
            .map(|a| (a.id, a.stats.n.saturating_sub(a.n_start)))
            .collect();
        if self.cfg.offspring_tuning.tunes_in(g) {
            let (tuned, tuning) = self.tune_offspring(g, &pool, &mut next_id, ctx)?;
            spend.add(tuning);
            pool.extend(tuned);
        }
        // The survival's scores, before the invalid leave: a tuned offspring (past the arms) began this generation
        // with no return.
        let survival = self.cfg.ucb.survival;
        let scores: Vec<f64> = pool
            .iter()
            .enumerate()
            .map(|(i, m)| {
                let n_start = arms.get(i).map_or(0, |a| a.n_start);
                survival.score(&m.stats, n_start, budget, self.cfg.ucb.c)
            })
            .collect();
        // Invalid policies leave here, in id order as the rest stays: with none, the search sees what it always did.
        let (valid, invalid): (Vec<_>, Vec<_>) = pool.into_iter().zip(scores).partition(|(m, _)| m.is_valid());
        let (valid, scores): (Vec<_>, Vec<f64>) = valid.into_iter().unzip();
        let invalid: Vec<Individual<G>> = invalid.into_iter().map(|(m, _)| m).collect();
        let rejected = invalid.iter().map(|m| m.stats.rejected).fold(0u64, u64::saturating_add);
        if !invalid.is_empty() {
            let ids: Vec<u64> = invalid.iter().map(|m| m.id).collect();
            tracing::debug!(generation = g, ?ids, rejected, "invalid policies dropped");
        }
        search.tell(valid, &scores, &mut rng);
        if search.members().is_empty() {
            return Err(RunError::NoValidPolicy {
                generation: g,
                invalid: invalid.len() as u64,
            }
            .into());
        }
        Ok(Generation {
            search,
            rng,
            next_id,
            spend,
            invalid: (invalid.len() as u64, rejected),
            culled,
            spread,
        })
    }

    /// The linear teacher (`[teacher]`, [`crate::teacher`]): CMA-ES over a linear policy's gains through the
    /// evaluator; returns the policies it seeds, in order, and what it spent, and says what it found.
    fn teach(&self, ctx: &mut Context<'_>) -> Result<(Vec<G>, Spend), Halt> {
        let template = teacher_template::<G>(&self.cfg, &self.shape, &self.env)?;
        let taught = {
            let sim = Simulator::new(self, ctx);
            teacher::teach(&template, &self.shape, &self.cfg.teacher, self.cfg.seed, &mut |jobs| {
                sim.simulate(jobs)
            })?
        };
        let best = taught.last_best.map_or_else(
            || "no valid candidate".to_string(),
            |b| format!("best candidate {b:.2}"),
        );
        ctx.progress.message(&format!(
            "teacher: {} CMA-ES generations of a linear policy, {} episodes ({best} in the last); {} seeded into the \
             initial population",
            taught.generations,
            taught.spend.episodes,
            taught.genomes.len()
        ));
        Ok((taught.genomes, taught.spend))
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
        ctx: &mut Context<'_>,
    ) -> Result<(Vec<Individual<G>>, Spend), Halt> {
        let cfg = self.cfg.offspring_tuning.as_tuning();
        let targets: Vec<&G> = tune::offspring_targets(pool, cfg.members, |g: &G| !g.constants().is_empty())
            .into_iter()
            .map(|i| &pool[i].genome)
            .collect();
        let sim = Simulator::new(self, ctx);
        let (tuned, spend) = tune::tune(
            &targets,
            &self.shape,
            &cfg,
            self.cfg.seed,
            tune::offspring_stream(g),
            &mut |jobs| sim.simulate(jobs),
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

    /// Says once per session when the evaluator has more slots than the bandit's lag lets run at once.
    fn warn_if_slots_idle(&mut self, ctx: &mut Context<'_>) {
        let Some(slots) = ctx.evaluator.slots() else { return };
        let ucb = &self.cfg.ucb;
        let in_flight = (ucb.lag as usize + 1) * ucb.k;
        if slots > in_flight && !self.warned_idle {
            self.warned_idle = true;
            // The sizing guide's rule for episodes of equal length: two of them in flight per slot.
            let lag = (2 * slots).div_ceil(ucb.k).saturating_sub(1);
            tracing::warn!(slots, in_flight, "the bandit's lag leaves slots idle");
            ctx.progress.warning(&format!(
                "{slots} slots, at most {in_flight} episodes in flight: [ucb] lag = {lag} would keep them busy (see \
                 docs/scaling.md)"
            ));
        }
    }

    /// Commits a completed generation (state, history, progress) and returns its checkpoint.
    fn commit(&mut self, g: u32, generation: Generation<S>, wall: f64, ctx: &mut Context<'_>) -> Checkpoint {
        let Spend { episodes, steps, .. } = generation.spend;
        let (invalid_policies, invalid_episodes) = generation.invalid;
        if invalid_policies > 0 && !self.warned_invalid {
            self.warned_invalid = true;
            ctx.progress.message(&format!(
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
        s.spent.add(generation.spend);
        s.invalid_policies = s.invalid_policies.saturating_add(invalid_policies);
        s.invalid_episodes = s.invalid_episodes.saturating_add(invalid_episodes);
        s.culled = s.culled.saturating_add(generation.culled);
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
            .expect("run_generation() refuses a search left without members");
        // One sort and one pick per generation, shared by the report, the TensorBoard curve and the page's detail.
        let first_front = select::first_front(&objectives(pop));
        let front_size = first_front.len();
        let candidates: Vec<Candidate> = pop.iter().map(Individual::candidate).collect();
        let picked = pick::pick(&candidates, &self.cfg.pick).ok();
        let pick = picked.map(|i| (pop[i].id, pop[i].complexity));
        let row = HistoryRow {
            generation: g,
            budget: self.cfg.schedule.budget(g),
            episodes,
            total_episodes: s.spent.episodes,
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
        let checkpoint = self.checkpoint(elapsed);
        if ctx.progress.wants_detail() {
            let detail = self.detail(
                g,
                generation.spread,
                row.population_mean,
                pick.map(|(id, _)| id),
                &first_front,
            );
            ctx.progress.detail(&detail);
        }
        // The session's rates count from when it could first run an episode (a wait for the first worker is
        // no slowness).
        let running = ctx
            .evaluator
            .ready_since()
            .filter(|&t| t > self.started)
            .map_or(elapsed, |t| t.elapsed().as_secs_f64());
        let rate = |x: u64| if running > 0.0 { x as f64 / running } else { 0.0 };
        let occupancy = ctx.evaluator.occupancy();
        let utilisation = occupancy
            .zip(self.occupancy)
            .and_then(|(now, then)| now.busy_share_since(&then));
        self.occupancy = occupancy;
        // A validated configuration and a non-empty search always give a pick; the best policy stands in otherwise.
        let pick_complexity = pick.map_or(row.best_complexity, |(_, complexity)| complexity);
        ctx.progress.generation(&GenerationReport {
            generation: g,
            generations: self.cfg.evolution.generations,
            episodes: self.state.spent.episodes,
            planned_episodes: self.planned,
            episodes_per_second: rate(self.session.0),
            steps_per_second: rate(self.session.1),
            best_mean: row.best_mean,
            best_complexity: row.best_complexity,
            front_size,
            generation_episodes_per_second: if wall > 0.0 { episodes as f64 / wall } else { 0.0 },
            evaluator_status: ctx.evaluator.live_status(),
            population_mean: row.population_mean,
            pick_complexity,
            utilisation,
        });
        checkpoint
    }

    /// The live page's view of committed generation `g` (only built when a progress wants it): the pick, and
    /// the members of `first_front` (indices into the search's members), from which the receiver makes the front
    /// as `front.json` would list it now.
    fn detail(
        &self,
        g: u32,
        spread: Vec<(u64, u64)>,
        population_mean: f64,
        pick: Option<u64>,
        first_front: &[usize],
    ) -> GenerationDetail {
        let members = self.state.search.members();
        // Only the front's members are saved here; their formulas are made on the receiver's thread.
        let mut front: Vec<usize> = first_front.to_vec();
        front.sort_unstable();
        GenerationDetail {
            generation: g,
            budget: self.cfg.schedule.budget(g),
            spread,
            population_mean,
            pick,
            front: Arc::new(FrontMembers {
                genome: G::KIND,
                env: self.env.clone(),
                members: front.iter().map(|&i| members[i].save()).collect(),
                off_front: pick
                    .filter(|&id| !front.iter().any(|&i| members[i].id == id))
                    .and_then(|id| members.iter().find(|m| m.id == id))
                    .map(Individual::save)
                    .into_iter()
                    .collect(),
            }),
        }
    }

    /// Picks the policy (after the final phase when configured) and tests it: what the caller reports.
    pub fn finish(&mut self, ctx: &mut Context<'_>) -> Result<Finished<G>, Halt> {
        let train_wall = self.state.wall_before + self.started.elapsed().as_secs_f64();
        // With [validation] (and [tuning]) the pick is on fresh episodes: crate::finish.
        let finalists = self.final_phase(ctx)?;
        let members = self.state.search.members();
        let chosen = match &finalists {
            Some(f) => f.members[f.chosen].clone(),
            None => {
                let candidates: Vec<Candidate> = members.iter().map(Individual::candidate).collect();
                members[pick::pick(&candidates, &self.cfg.pick)?].clone()
            }
        };
        ctx.progress.message(&format!(
            "testing policy {} (complexity {}, training mean {:.2}) on {} fresh episodes",
            chosen.id, chosen.complexity, chosen.stats.mean, self.cfg.test.episodes
        ));
        let test_started = Instant::now();
        let (stats, steps) = self.test(&chosen, ctx)?;
        if stats.rejected > 0 {
            // Fresh seeds found what training did not: said, and recorded (policy.json's test_invalid_episodes).
            ctx.progress.message(&format!(
                "policy {} returned NaN, an infinity or a return beyond ±1e100 in {} of its {} test episodes; the \
                 test mean is over the other {}",
                chosen.id,
                stats.rejected,
                stats.episodes(),
                stats.n
            ));
        }
        let s = &self.state;
        let totals = Totals {
            training: s.spent,
            sessions: s.sessions,
            invalid_policies: s.invalid_policies,
            invalid_episodes: s.invalid_episodes,
            culled: s.culled,
            train_wall,
            test_wall: test_started.elapsed().as_secs_f64(),
            validation: finalists.as_ref().map_or_else(Default::default, |f| f.validation_spend),
            tuning: finalists.as_ref().map_or_else(Default::default, |f| f.tuning_spend),
        };
        // A tuned policy is not in the search's grid: its original (same structure, other constants) is.
        let in_grid = finalists
            .as_ref()
            .and_then(|f| {
                f.tuned_from
                    .iter()
                    .find(|(id, _)| *id == chosen.id)
                    .map(|&(_, from)| from)
            })
            .unwrap_or(chosen.id);
        Ok(Finished {
            members: members.to_vec(),
            chosen,
            in_grid,
            test: stats,
            test_steps: steps,
            finalists,
            totals,
        })
    }

    /// The final phase of a run with `[validation]` ([`crate::finish`]: validation, tuning, the pick on
    /// validation means); `None` when validation is off. A pure function of the committed state, so a stop in it
    /// resumes from the last checkpoint to the same result.
    fn final_phase(&self, ctx: &mut Context<'_>) -> Result<Option<Finalists<G>>, Halt> {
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
        ctx.progress.message(&format!(
            "validating the final front on {} fresh episodes each{tuning}",
            self.cfg.validation.episodes
        ));
        let members = self.state.search.members();
        let sim = Simulator::new(self, ctx);
        let mut simulate = |jobs: Vec<EpisodeJob>| sim.simulate(jobs);
        // With a budget, the final phase spends what the training left of it, and no more.
        let allowance =
            (!self.cfg.budget.is_off()).then(|| self.cfg.budget.episodes.saturating_sub(self.state.spent.episodes));
        let f = finish::choose(
            members,
            &self.cfg,
            &self.shape,
            self.state.next_id,
            allowance,
            &mut simulate,
        )?;
        Ok(Some(f))
    }

    /// The chosen policy's returns on `test.episodes` fresh episodes, and the steps they took.
    fn test(&self, chosen: &Individual<G>, ctx: &mut Context<'_>) -> Result<(ReturnStats, u64), Halt> {
        let total = self.cfg.test.episodes;
        let mut stats = ReturnStats::default();
        let mut steps = 0u64;
        let mut start = 0u64;
        let sim = Simulator::new(self, ctx);
        while start < total {
            let end = start.saturating_add(TEST_BATCH as u64).min(total);
            let jobs: Vec<EpisodeJob> = (start..end)
                .map(|i| EpisodeJob {
                    policy: chosen.code.clone(),
                    seed: seeds::test_seed(self.cfg.seed, chosen.id, i),
                    descriptor_indices: Vec::new(),
                })
                .collect();
            for r in sim.simulate(jobs)? {
                stats.push(r.episode_return);
                steps = steps.saturating_add(r.steps);
            }
            start = end;
        }
        Ok((stats, steps))
    }
}

/// The evaluator as the engine uses it: batches checked to get one result per job, and a stop between batches.
struct Simulator<'e> {
    /// Where episodes run.
    evaluator: &'e dyn Evaluator,
    /// The stop request.
    stop: &'e StopFlag,
    /// The environment.
    env: &'e EnvSpec,
}

impl<'e> Simulator<'e> {
    /// The simulator of `engine`'s environment through `ctx`'s evaluator.
    fn new<G, S>(engine: &'e Engine<G, S>, ctx: &'e Context<'_>) -> Simulator<'e> {
        Simulator {
            evaluator: ctx.evaluator,
            stop: ctx.stop,
            env: &engine.env,
        }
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
        match self.evaluator.submit(self.env, jobs) {
            Ok(ticket) => Ok((ticket, n)),
            Err(e) => Err(self.eval_halt(e)),
        }
    }

    /// The results of a submitted batch, checked to be one per job.
    fn collect(&self, (ticket, n): (Ticket, usize)) -> Result<Vec<EpisodeResult>, Halt> {
        let results = self.evaluator.wait(ticket).map_err(|e| self.eval_halt(e))?;
        if results.len() != n {
            return Err(RunError::ResultCount {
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
}

/// The offspring of `new` whose bytecode is neither a member's nor an earlier offspring's, in their order: an
/// episode is a pure function of (bytecode, environment, seed), so a duplicate is a policy the pool already has.
fn cull_duplicates<G>(new: Vec<Individual<G>>, members: &[Individual<G>]) -> Vec<Individual<G>> {
    let mut seen: std::collections::HashSet<String> = members.iter().map(|m| m.code.hash().to_string()).collect();
    new.into_iter()
        .filter(|m| seen.insert(m.code.hash().to_string()))
        .collect()
}
