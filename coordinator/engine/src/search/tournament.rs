//! (μ+λ) with tournament selection, the paper's search for linear GP (DEAP's `eaMuPlusLambda` with
//! `selTournament`): μ random policies at generation 0; then λ offspring a generation by `varOr` from parents
//! drawn uniformly (crossover with probability `p_crossover`, else mutation with `p_mutation`, else a copy);
//! parents and offspring are evaluated together, and μ tournaments of `tournament_size` on the mean return
//! choose the survivors. Complexity plays no part (the paper's bias to small programs is the deletion rate).
//!
//! One deviation from DEAP: its tournaments draw with replacement, so a strong policy can fill several places of
//! the next population. Here a policy is one member with one id and one set of returns (copies would only
//! share its statistics), so each winner leaves the pool before the next tournament; the contestants of a
//! tournament are drawn with replacement among those left.

use gprl_core::rng::{PortableRng, below};

use super::EvolutionConfig;
use super::{Breeding, Search, vary};
use crate::genome::Genome;
use crate::population::Individual;

/// The (μ+λ) tournament search.
#[derive(Clone, Debug)]
pub(crate) struct MuPlusLambdaTournament<G> {
    /// μ, λ, the variation rates and the tournament size.
    cfg: EvolutionConfig,
    /// The survivors of the last generation, by increasing id.
    population: Vec<Individual<G>>,
}

impl<G: Genome> MuPlusLambdaTournament<G> {
    /// A search with no population yet.
    pub(crate) fn new(cfg: &EvolutionConfig) -> MuPlusLambdaTournament<G> {
        MuPlusLambdaTournament {
            cfg: cfg.clone(),
            population: Vec::new(),
        }
    }
}

/// The indices of `k` winners of tournaments of `size` over `means` (see the module doc): each tournament
/// draws `size` contestants uniformly, with replacement, among the indices not yet chosen, and the highest
/// mean wins (the first drawn on ties). Returns all indices when `k` is at least their count; the result is in
/// increasing order.
pub(crate) fn select(means: &[f64], k: usize, size: usize, rng: &mut PortableRng) -> Vec<usize> {
    let mut left: Vec<usize> = (0..means.len()).collect();
    if k >= left.len() {
        return left;
    }
    let mut chosen = Vec::with_capacity(k);
    for _ in 0..k {
        let mut best = below(rng, left.len() as u64) as usize;
        for _ in 1..size.max(1) {
            let c = below(rng, left.len() as u64) as usize;
            if means[left[c]] > means[left[best]] {
                best = c;
            }
        }
        chosen.push(left.swap_remove(best));
    }
    chosen.sort_unstable();
    chosen
}

impl<G: Genome> Search<G> for MuPlusLambdaTournament<G> {
    fn initial_size(&self) -> usize {
        self.cfg.mu
    }

    fn initial(&self, b: &Breeding<'_, G>, rng: &mut PortableRng) -> Vec<G> {
        (0..self.cfg.mu).map(|_| G::random(b.shape, b.genome, rng)).collect()
    }

    fn offspring(&self, b: &Breeding<'_, G>, rng: &mut PortableRng) -> Vec<G> {
        let e = &self.cfg;
        let parents = &self.population;
        let pool: Vec<&G> = parents.iter().map(|p| &p.genome).collect();
        vary(&pool, b, e, rng)
    }

    fn pool(&mut self, new: Vec<Individual<G>>) -> Vec<Individual<G>> {
        let mut pool = std::mem::take(&mut self.population);
        pool.extend(new);
        pool
    }

    fn tell(&mut self, evaluated: Vec<Individual<G>>, scores: &[f64], rng: &mut PortableRng) {
        let keep = select(scores, self.cfg.mu, self.cfg.tournament_size, rng);
        let mut slots: Vec<Option<Individual<G>>> = evaluated.into_iter().map(Some).collect();
        // `keep` is increasing and the pool is by increasing id, so the population stays by increasing id.
        self.population = keep.into_iter().filter_map(|i| slots[i].take()).collect();
    }

    fn members(&self) -> &[Individual<G>] {
        &self.population
    }

    fn restore(&mut self, members: Vec<Individual<G>>) {
        self.population = members;
    }
}

#[cfg(test)]
mod tests {
    use gprl_core::rng::rng_from_seed;

    use super::*;

    #[test]
    fn tournaments_choose_distinct_winners_favouring_the_best() {
        let means: Vec<f64> = (0..20).map(f64::from).collect();
        let mut rng = rng_from_seed(3);
        let chosen = select(&means, 5, 5, &mut rng);
        assert_eq!(chosen.len(), 5);
        assert!(
            chosen.windows(2).all(|w| w[0] < w[1]),
            "distinct and ordered: {chosen:?}"
        );
        // Over many draws the best is chosen far more often than the worst.
        let (mut best, mut worst) = (0, 0);
        for _ in 0..2000 {
            let c = select(&means, 1, 5, &mut rng);
            best += usize::from(c == [19]);
            worst += usize::from(c == [0]);
        }
        // P(best wins a tournament of 5 over 20) = 1 − (19/20)^5 ≈ 0.226; the worst wins only if drawn 5 times.
        assert!(best > 350 && worst < 5, "best {best}, worst {worst}");
        // Size 1 is uniform choice; asking for everything keeps everything.
        assert_eq!(select(&means, 25, 5, &mut rng), (0..20).collect::<Vec<_>>());
        let same = |seed| select(&means, 7, 5, &mut rng_from_seed(seed));
        assert_eq!(same(9), same(9), "a pure function of the stream");
    }
}
