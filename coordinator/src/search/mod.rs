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
//! paper) the second; another one is a module of this directory implementing [`Search`].

pub mod nsga2;
pub mod tournament;

use gprl_core::rng::{PortableRng, below, unit_f64};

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
