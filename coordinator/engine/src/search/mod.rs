//! The search seam: how a population moves from one generation to the next, apart from how its policies are
//! represented ([`crate::genome`]) and how they are evaluated (the bandit, driven by [`crate::run`]).
//!
//! Each generation the engine asks the search for new genomes ([`Search::initial`] for generation 0,
//! [`Search::offspring`] after), gives them ids and bytecode, asks which individuals the bandit should spend
//! the generation's budget on ([`Search::pool`]), evaluates them, and hands them back with their results
//! ([`Search::tell`]). The search keeps what it wants; [`Search::members`] is what it holds now (the
//! population, or an archive), which the checkpoint saves and the final pick chooses from.
//!
//! The engine runs a generation on a clone of the search and keeps the clone only when the generation
//! completes, so a stop in the middle leaves the last checkpoint valid. (μ+λ) NSGA-II ([`nsga2::MuPlusLambda`])
//! is the first search and (μ+λ) with tournaments ([`tournament::MuPlusLambdaTournament`], linear GP's in the
//! paper) the second, MAP-Elites with noisy fitness followed by an NSGA-II pass ([`map_elites::MapElites`]) the
//! third; another one is a module of this directory implementing [`Search`]. The provided methods (descriptors,
//! first episodes, an archive beside the members, files of its own) are what MAP-Elites needed beyond the (μ+λ)
//! searches, which keep their defaults.

pub mod grid;
pub mod map_elites;
pub(crate) mod nsga2;
pub mod select;
pub(crate) mod tournament;

use gprl_core::rng::{PortableRng, below, unit_f64};

use serde::{Deserialize, Serialize};

pub use grid::Grid;

use crate::eval::schedule::Schedule;
use crate::genome::{Genome, Shape};
use crate::invalid::Invalid;
use crate::population::Individual;

/// Most policies one generation may evaluate, μ + λ (and so the most either may be). NSGA-II's non-dominated
/// sort compares every pair of the pool and keeps, per policy, the list of those it dominates: up to n²/2
/// indices, 400 MB at this bound and 4 GB at ten times it, every generation. The paper's runs use 200–1000.
pub const MAX_POOL: usize = 10_000;

/// Most generations a run may have: every checkpoint holds one history row per generation (about 250 bytes)
/// and is rewritten after each, so the last checkpoints of a run at this bound are 25 MB. The paper's longest
/// runs have 2000.
pub const MAX_GENERATIONS: u32 = 100_000;

/// How the survivors of a generation are chosen from parents and offspring.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Selection {
    /// NSGA-II on (mean return, complexity) ([`nsga2`]), tree GP's in the paper.
    #[default]
    Nsga2,
    /// Tournaments of `tournament_size` on the mean return alone ([`tournament`]), linear GP's in
    /// the paper.
    Tournament,
    /// MAP-Elites with noisy fitness over two behaviour features, then an NSGA-II pass seeded from its archive
    /// ([`map_elites`], settings in `[map_elites]`), the paper's search for locomotion.
    MapElites,
}

/// The paper's tournament size for linear GP.
pub const DEFAULT_TOURNAMENT_SIZE: usize = 5;

/// How NSGA-II chooses the parents of its offspring.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Mating {
    /// The paper's "non-dominated sorting tournament selection": λ binary tournaments on (rank, crowding)
    /// (DEAP's `selTournamentDCD`) fill the pool `varOr` draws from.
    #[default]
    Tournament,
    /// The authors' code: `varOr` draws from the parents themselves, uniformly; selection pressure comes from
    /// survival alone.
    Random,
}

impl Mating {
    /// Whether this is the paper's (left out of a written configuration).
    pub fn is_paper(&self) -> bool {
        *self == Mating::Tournament
    }
}

/// The `[evolution]` section: a (μ+λ) search with DEAP's `varOr` variation.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EvolutionConfig {
    /// Parents μ kept each generation (also the initial population size).
    pub mu: usize,
    /// Offspring λ made each generation.
    pub lambda: usize,
    /// Generations after the initial one.
    pub generations: u32,
    /// Probability that an offspring comes from crossover.
    pub p_crossover: f64,
    /// Probability that an offspring comes from mutation (the rest are copies).
    pub p_mutation: f64,
    /// How survivors are chosen (`nsga2` or `tournament`).
    pub selection: Selection,
    /// Contestants per tournament when `selection = "tournament"` (5).
    pub tournament_size: usize,
    /// How `selection = "nsga2"` chooses the parents of its offspring ([`Mating`]; the paper's tournaments when
    /// left out, and then not written).
    #[serde(skip_serializing_if = "Mating::is_paper")]
    pub mating: Mating,
}

impl EvolutionConfig {
    /// Checks the section's own keys (sizes are checked before anything is allocated or written).
    pub(crate) fn validate(&self) -> Result<(), Invalid> {
        let e = self;
        // Sizes are checked before anything is allocated or written: μ = 10¹² used to abort the process on a
        // failed allocation after config.toml was written.
        let pool_bound = format!("must be at least 1 and at most {MAX_POOL}, the largest pool mu + lambda");
        if e.mu == 0 || e.mu > MAX_POOL {
            return Err(Invalid::new("evolution.mu", &e.mu, pool_bound.as_str()));
        }
        if e.lambda == 0 || e.lambda > MAX_POOL {
            return Err(Invalid::new("evolution.lambda", &e.lambda, pool_bound.as_str()));
        }
        if e.mu + e.lambda > MAX_POOL {
            return Err(Invalid::new(
                "evolution.lambda",
                &e.lambda,
                format!(
                    "mu + lambda = {} is the pool each generation sorts, and must be at most {MAX_POOL} (mu = {})",
                    e.mu + e.lambda,
                    e.mu
                ),
            ));
        }
        // Zero would be a run of the initial population only: no evolution, a typo rather than a wish.
        at_least_one(
            "evolution.generations",
            u64::from(e.generations),
            u64::from(MAX_GENERATIONS),
        )?;
        for (key, p) in [
            ("evolution.p_crossover", e.p_crossover),
            ("evolution.p_mutation", e.p_mutation),
        ] {
            if !(0.0..=1.0).contains(&p) {
                return Err(Invalid::new(key, &p, "must be a probability in [0, 1]"));
            }
        }
        if e.p_crossover + e.p_mutation > 1.0 + 1e-12 {
            return Err(Invalid::new(
                "evolution.p_mutation",
                &e.p_mutation,
                format!(
                    "p_crossover + p_mutation must be at most 1 (p_crossover = {})",
                    e.p_crossover
                ),
            ));
        }
        at_least_one("evolution.tournament_size", e.tournament_size as u64, MAX_POOL as u64)
    }
}

/// `value` of `key` is at least 1 and at most `max`, or the error saying so.
fn at_least_one(key: &'static str, value: u64, max: u64) -> Result<(), Invalid> {
    if value == 0 || value > max {
        return Err(Invalid::new(
            key,
            &value,
            format!("must be at least 1 and at most {max}"),
        ));
    }
    Ok(())
}

impl Default for EvolutionConfig {
    /// The classic-control preset's section (the paper's Table 3: 500 generations).
    fn default() -> EvolutionConfig {
        EvolutionConfig {
            mu: 100,
            lambda: 100,
            generations: 500,
            p_crossover: 0.1,
            p_mutation: 0.9,
            selection: Selection::Nsga2,
            tournament_size: DEFAULT_TOURNAMENT_SIZE,
            mating: Mating::Tournament,
        }
    }
}

/// What a search may use to make genomes: the policies' shape and the run's configuration.
pub struct Breeding<'a, G: Genome> {
    /// The shape of every policy in the run.
    pub shape: &'a Shape,
    /// The genome's own settings (`[tree]`, `[linear]`).
    pub genome: &'a G::Config,
}

/// A search algorithm over genomes `G`.
pub trait Search<G: Genome>: Clone + Send {
    /// The genomes of the initial population, drawn from `rng`.
    fn initial(&self, breeding: &Breeding<'_, G>, rng: &mut PortableRng) -> Vec<G>;
    /// New genomes bred from the current members, drawn from `rng`.
    fn offspring(&self, breeding: &Breeding<'_, G>, rng: &mut PortableRng) -> Vec<G>;
    /// The individuals the bandit evaluates this generation, given the new ones (which it takes).
    fn pool(&mut self, new: Vec<Individual<G>>) -> Vec<Individual<G>>;
    /// The evaluated pool, with its returns: the search keeps what it wants, ranking each member by its score in
    /// `scores` (one per member: its mean, or what `[ucb] survival` says). The engine has already dropped the
    /// invalid individuals (a rejected return, see [`crate::eval::ucb`]), so every statistic it gets is finite; the pool
    /// may then be smaller than [`Search::pool`] returned, even empty. A selection that draws at random (the
    /// tournaments of [`tournament`]) draws from `rng`, the generation's stream, which the checkpoint saves.
    fn tell(&mut self, evaluated: Vec<Individual<G>>, scores: &[f64], rng: &mut PortableRng);
    /// What the search holds now, by increasing id.
    fn members(&self) -> &[Individual<G>];
    /// The search restored from checkpointed members.
    fn restore(&mut self, members: Vec<Individual<G>>);

    /// The observation indices whose mean `|obs[i]|` every training episode reports (the behaviour descriptor
    /// folded into [`Individual::descriptor`]); none by default.
    fn descriptor_indices(&self) -> Vec<u32> {
        Vec::new()
    }

    /// Episodes each new policy of the pool gets before the bandit's rounds (asked after [`Search::pool`]); 1,
    /// the paper's bandit, by default.
    fn first_episodes(&self) -> u32 {
        1
    }

    /// The members of `pool` (what [`Search::pool`] returned, indices into it) that get one more episode this
    /// generation before the bandit's rounds (MAP-Elites: the best of every cell); none by default.
    fn again(&self, _pool: &[Individual<G>]) -> Vec<usize> {
        Vec::new()
    }

    /// Policies the checkpoint must keep besides [`Search::members`] (MAP-Elites' archive during its NSGA-II
    /// pass), by increasing id; none by default.
    fn archive(&self) -> Option<&[Individual<G>]> {
        None
    }

    /// The search restored from the checkpoint after `generation`: its members and the [`Search::archive`] it
    /// kept; `Err` says why they do not fit this search. By default there is no archive and the generation
    /// does not matter.
    fn restore_at(
        &mut self,
        generation: u32,
        members: Vec<Individual<G>>,
        archive: Option<Vec<Individual<G>>>,
    ) -> Result<(), String> {
        if archive.is_some() {
            return Err(format!(
                "it holds an archive after generation {generation}, which this search does not keep"
            ));
        }
        self.restore(members);
        Ok(())
    }

    /// The training episodes the whole run plans, when this search spends other than the engine's
    /// `fresh + T·k` per generation ([`crate::eval::schedule::Schedule::total_episodes`]); for progress only.
    fn planned_episodes(&self, _schedule: &Schedule, _k: usize) -> Option<u64> {
        None
    }

    /// How many random genomes [`Search::initial`] makes (the engine bounds their memory before a run starts).
    fn initial_size(&self) -> usize;

    /// The behaviour grid the search keeps, as data, after the last completed generation (MAP-Elites; the
    /// coordinator writes it as `archive.json` and `archive.svg`); `None` for a search without one (the default).
    fn grid(&self) -> Option<Grid<G>> {
        None
    }
}

/// DEAP's `varOr`: `lambda` offspring from the parents `pool`, each by crossover of two distinct members (with
/// probability `p_crossover`), mutation of one (`p_mutation`) or a copy of one. Both (μ+λ) searches breed with
/// it; the order of the random draws is part of every run's result.
pub(crate) fn vary<G: Genome>(pool: &[&G], b: &Breeding<'_, G>, e: &EvolutionConfig, rng: &mut PortableRng) -> Vec<G> {
    let n = pool.len() as u64;
    (0..e.lambda)
        .map(|_| {
            let r = unit_f64(rng);
            if r < e.p_crossover {
                // Two distinct members of the pool (DEAP's random.sample(pool, 2)).
                let a = below(rng, n) as usize;
                let b2 = if n > 1 {
                    let b2 = below(rng, n - 1) as usize;
                    if b2 >= a { b2 + 1 } else { b2 }
                } else {
                    a
                };
                pool[a].crossover(pool[b2], b.genome, rng)
            } else if r < e.p_crossover + e.p_mutation {
                pool[below(rng, n) as usize].mutate(b.shape, b.genome, rng)
            } else {
                pool[below(rng, n) as usize].clone()
            }
        })
        .collect()
}
