//! The search seam: how a population moves from one generation to the next, apart from how its policies are
//! represented ([`crate::genome`]) and how they are evaluated (the bandit, driven by [`crate::evolve`]).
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

pub mod map_elites;
pub mod nsga2;
pub mod tournament;

use gprl_core::rng::{PortableRng, below, unit_f64};

use gprl_core::envs::EnvSpec;

use crate::config::RunConfig;
use crate::genome::{Genome, Shape};
use crate::population::Individual;

/// What a search may use to make genomes: the policies' shape and the run's configuration.
pub struct Breeding<'a> {
    /// The shape of every policy in the run.
    pub shape: &'a Shape,
    /// The run's configuration (the genome reads its own section from it).
    pub cfg: &'a RunConfig,
}

/// A search algorithm over genomes `G`.
pub trait Search<G: Genome>: Clone + Send {
    /// The genomes of the initial population, drawn from `rng`.
    fn initial(&self, breeding: &Breeding<'_>, rng: &mut PortableRng) -> Vec<G>;
    /// New genomes bred from the current members, drawn from `rng`.
    fn offspring(&self, breeding: &Breeding<'_>, rng: &mut PortableRng) -> Vec<G>;
    /// The individuals the bandit evaluates this generation, given the new ones (which it takes).
    fn pool(&mut self, new: Vec<Individual<G>>) -> Vec<Individual<G>>;
    /// The evaluated pool, with its returns: the search keeps what it wants. The engine has already dropped the
    /// invalid individuals (a rejected return, see [`crate::ucb`]), so every statistic it gets is finite; the pool
    /// may then be smaller than [`Search::pool`] returned, even empty. A selection that draws at random (the
    /// tournaments of [`tournament`]) draws from `rng`, the generation's stream, which the checkpoint saves.
    fn tell(&mut self, evaluated: Vec<Individual<G>>, rng: &mut PortableRng);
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
    /// `fresh + T·k` per generation ([`crate::schedule::Schedule::total_episodes`]); for progress only.
    fn planned_episodes(&self, _cfg: &RunConfig) -> Option<u64> {
        None
    }

    /// Files of the search's own that the run directory gets with every checkpoint and once more after the
    /// final pick (MAP-Elites: `archive.json` and `archive.svg`); none by default.
    fn files(&self, _ctx: &FileContext<'_>) -> Vec<SearchFile> {
        Vec::new()
    }
}

/// What [`Search::files`] may use.
pub struct FileContext<'a> {
    /// The run's environment (observation names).
    pub env: &'a EnvSpec,
    /// The shape of every policy.
    pub shape: &'a Shape,
    /// The last completed generation.
    pub generation: u32,
    /// The returned policy, once the run has picked it (the final files); `None` with a checkpoint.
    pub chosen: Option<u64>,
}

/// A file a search writes into the run directory: its name and how to make its bytes, run on the engine's
/// writer thread (so rendering does not hold up the next generation). `Err` says why it cannot be made.
pub struct SearchFile {
    /// The file name inside the run directory.
    pub name: &'static str,
    /// Makes the contents.
    pub render: Box<dyn FnOnce() -> Result<Vec<u8>, String> + Send>,
}

/// DEAP's `varOr`: `lambda` offspring from the parents `pool`, each by crossover of two distinct members (with
/// probability `p_crossover`), mutation of one (`p_mutation`) or a copy of one. Both (μ+λ) searches breed with
/// it; the order of the random draws is part of every run's result.
pub fn vary<G: Genome>(
    pool: &[&G],
    b: &Breeding<'_>,
    e: &crate::config::EvolutionConfig,
    rng: &mut PortableRng,
) -> Vec<G> {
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
                pool[a].crossover(pool[b2], b.cfg, rng)
            } else if r < e.p_crossover + e.p_mutation {
                pool[below(rng, n) as usize].mutate(b.shape, b.cfg, rng)
            } else {
                pool[below(rng, n) as usize].clone()
            }
        })
        .collect()
}
