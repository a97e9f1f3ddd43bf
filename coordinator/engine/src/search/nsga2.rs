//! (μ+λ) NSGA-II, the paper's search: μ random policies at generation 0; then λ offspring a generation by
//! binary tournaments on (rank, crowding) (none in the authors' code: [`Mating::Random`]) and DEAP's `varOr`
//! (crossover with probability `p_crossover`, else mutation with `p_mutation`, else a copy); parents and
//! offspring are evaluated together, and NSGA-II selection on (score, −complexity) keeps μ, the score being the
//! mean return or, as `[ucb] survival` says, its upper bound.

use gprl_core::rng::PortableRng;

use super::{Breeding, Search, vary};
use super::{EvolutionConfig, Mating};
use crate::genome::Genome;
use crate::population::{Individual, objectives};
use crate::search::select;

/// The (μ+λ) NSGA-II search.
#[derive(Clone, Debug)]
pub(crate) struct MuPlusLambda<G> {
    /// μ, λ and the variation rates.
    cfg: EvolutionConfig,
    /// The survivors of the last generation, by increasing id.
    population: Vec<Individual<G>>,
}

impl<G: Genome> MuPlusLambda<G> {
    /// A search with no population yet.
    pub(crate) fn new(cfg: &EvolutionConfig) -> MuPlusLambda<G> {
        MuPlusLambda {
            cfg: cfg.clone(),
            population: Vec::new(),
        }
    }
}

impl<G: Genome> Search<G> for MuPlusLambda<G> {
    fn initial_size(&self) -> usize {
        self.cfg.mu
    }

    fn initial(&self, b: &Breeding<'_, G>, rng: &mut PortableRng) -> Vec<G> {
        (0..self.cfg.mu).map(|_| G::random(b.shape, b.genome, rng)).collect()
    }

    fn offspring(&self, b: &Breeding<'_, G>, rng: &mut PortableRng) -> Vec<G> {
        let e = &self.cfg;
        let parents = &self.population;
        let mating: Vec<&G> = match e.mating {
            Mating::Tournament => {
                let ranking = select::rank(&objectives(parents));
                select::tournament_dcd(&ranking, e.lambda, rng)
                    .into_iter()
                    .map(|i| &parents[i].genome)
                    .collect()
            }
            // No draw here: `vary` draws from the parents as DEAP's `varOr` does from the population.
            Mating::Random => parents.iter().map(|m| &m.genome).collect(),
        };
        vary(&mating, b, e, rng)
    }

    fn pool(&mut self, new: Vec<Individual<G>>) -> Vec<Individual<G>> {
        let mut pool = std::mem::take(&mut self.population);
        pool.extend(new);
        pool
    }

    fn tell(&mut self, evaluated: Vec<Individual<G>>, scores: &[f64], _rng: &mut PortableRng) {
        // NSGA-II's selection is deterministic: it draws nothing (so tree runs keep their results).
        let points: Vec<[f64; 2]> = evaluated
            .iter()
            .zip(scores)
            .map(|(m, &score)| [score, -f64::from(m.complexity)])
            .collect();
        let keep = select::select(&points, self.cfg.mu);
        let mut slots: Vec<Option<Individual<G>>> = evaluated.into_iter().map(Some).collect();
        self.population = keep.into_iter().filter_map(|i| slots[i].take()).collect();
    }

    fn members(&self) -> &[Individual<G>] {
        &self.population
    }

    fn restore(&mut self, members: Vec<Individual<G>>) {
        self.population = members;
    }
}
