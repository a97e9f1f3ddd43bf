//! MAP-Elites with noisy fitness, then an NSGA-II pass: the paper's answer to locomotion (Videau et al.,
//! Multi-Objective Genetic Programming for Explainable Reinforcement Learning, EuroGP 2022, §5.2.2), for
//! either genome.
//!
//! **The grid.** Two behaviour features, each an observation index `i` with a range `[low, high]` cut into
//! `bins` equal intervals (10 × 10 by default). A policy's feature value is its mean descriptor, the mean of
//! `|obs[i]|` over the steps of all its training episodes (the workers compute it, [`crate::population`] folds
//! it). Its cell on feature `f` is `floor((v − low) / (high − low) · bins)`, **clamped** to `[0, bins − 1]`: a
//! value below `low` lands in the first interval, one at or above `high` in the last, so no evaluated policy is
//! thrown away for its behaviour (the ranges only choose the resolution). A policy with no descriptor (every
//! episode's descriptor had a non-finite component) has no cell and leaves the archive.
//!
//! **The archive rule** ([`place`]). Every generation the archive is rebuilt from its members and the new
//! policies, all with their current statistics: each policy goes to the cell of its current mean descriptor,
//! and each cell keeps its `cell_capacity` (10) best by mean return, ties to the older policy (lower id); the
//! rest are dropped for good. A new policy therefore enters a cell that has room, replaces the worst of a full
//! cell when it is better, and is dropped otherwise.
//!
//! **Noisy fitness.** The pool the bandit evaluates each generation is the whole archive plus the new policies.
//! Each new policy gets `episodes` (3) episodes first, and the best policy of every non-empty cell one more
//! episode (at most one per cell, so at most 100 a generation on a 10 × 10 grid: every cell's elite is
//! re-simulated every generation); then the generation's budget of the engine's bandit, T(g) rounds of the k
//! (16) highest upper confidence bounds ([`crate::eval::ucb`]), re-simulates the policies of the pool whose mean is
//! high on few episodes, where a lucky mean sits. Means (and descriptors) are running means over every episode,
//! so a lucky elite's mean falls back as it is re-simulated and it loses its place to a better one. Every episode goes
//! through the engine's [`crate::eval::Evaluator`] with seeds from [`crate::seeds`], so the run is the same
//! for any number of workers.
//!
//! **Parents** ([`parents`]): for each of the λ offspring, a non-empty cell uniformly (cells in (i, j) order),
//! then a member of it uniformly; the offspring is a mutation of it (mutation only, the paper's setting).
//! Generation 0 is `initial` (1000) random policies.
//!
//! **The NSGA-II pass.** The last `nsga2_generations` (100) of `evolution.generations` are (μ+λ) NSGA-II
//! ([`super::nsga2::MuPlusLambda`], the engine's own search, unchanged) seeded with the archive's policies whose
//! mean is at least `seed_threshold` (when it is not set: the best μ by mean, ties to the lower id; at least the
//! best one either way); it cuts complexity, and the engine's pick chooses from its population. The archive stays
//! as the grid phase left it. New policies of the pass get one first episode, as in the rest of the engine, and
//! still report descriptors, so the chosen policy has a cell on the plot.
//!
//! **What a checkpoint holds.** During the grid phase [`Search::members`] is the archive (cells are a function
//! of the members' statistics, so [`place`] restores them exactly); during the NSGA-II pass it is the pass's
//! population and [`Search::archive`] the frozen archive, which the checkpoint keeps beside it.

use std::collections::BTreeMap;

use gprl_core::envs::EnvSpec;
use gprl_core::rng::{PortableRng, below};
use serde::{Deserialize, Serialize};

pub use super::grid::{Archive, Cell, Feature, Grid, bin, cell_of};
use super::nsga2::MuPlusLambda;
use super::{Breeding, EvolutionConfig, MAX_POOL, Search};
use crate::eval::schedule::Schedule;
use crate::genome::Genome;
use crate::invalid::Invalid;
use crate::population::Individual;

/// Most intervals a feature may be cut into (a grid of at most 1000 × 1000 cells).
pub(crate) const MAX_BINS: u32 = 1000;

/// The `[map_elites]` section (used when `evolution.selection = "map_elites"`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MapElitesConfig {
    /// The two behaviour features (`[[map_elites.features]]`), the grid's axes in order.
    pub features: Vec<Feature>,
    /// Random policies of generation 0 (1000).
    pub initial: usize,
    /// Episodes each new policy of the grid phase gets before the bandit's rounds (3).
    pub episodes: u32,
    /// Policies kept per cell (10).
    pub cell_capacity: usize,
    /// The last generations of `evolution.generations` that are the NSGA-II pass (100).
    pub nsga2_generations: u32,
    /// Archive policies with at least this mean seed the NSGA-II pass; unset: the best `evolution.mu`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub seed_threshold: Option<f64>,
}

impl Default for MapElitesConfig {
    /// The paper's settings, with no features (every environment has its own; see [`crate::config::presets`]).
    fn default() -> MapElitesConfig {
        MapElitesConfig {
            features: Vec::new(),
            initial: 1000,
            episodes: 3,
            cell_capacity: 10,
            nsga2_generations: 100,
            seed_threshold: None,
        }
    }
}

/// What is wrong with a `[map_elites]` section: the key and the message.
pub(crate) type MapElitesConfigError = Invalid;

impl MapElitesConfig {
    /// Checks the section against the run's `[evolution]`: `(key, value, what is allowed)` when it is bad.
    pub(crate) fn validate(&self, e: &EvolutionConfig) -> Result<(), MapElitesConfigError> {
        let bad = |key, value: &dyn std::fmt::Display, message: String| Err(Invalid::new(key, value, message));
        if self.features.len() != 2 {
            return bad(
                "map_elites.features",
                &format!("{} features", self.features.len()),
                "must name exactly two behaviour features ([[map_elites.features]] with index, low, high and bins; \
                 the MAP-Elites presets of BipedalWalker-v3, Hopper-v5 and MountainCarContinuous-v0 have theirs)"
                    .to_string(),
            );
        }
        for f in &self.features {
            if !(f.low.is_finite() && f.high.is_finite() && f.low < f.high) {
                return bad(
                    "map_elites.features",
                    &format!("[{}, {}] for index {}", f.low, f.high, f.index),
                    "low and high must be finite numbers with low < high".to_string(),
                );
            }
            if f.bins == 0 || f.bins > MAX_BINS {
                return bad(
                    "map_elites.features",
                    &format!("{} bins for index {}", f.bins, f.index),
                    format!("bins must be at least 1 and at most {MAX_BINS}"),
                );
            }
        }
        if self.initial == 0 || self.initial > MAX_POOL {
            return bad(
                "map_elites.initial",
                &self.initial,
                format!("must be at least 1 and at most {MAX_POOL}"),
            );
        }
        if self.episodes == 0 || self.episodes > 1000 {
            return bad(
                "map_elites.episodes",
                &self.episodes,
                "must be at least 1 and at most 1000".to_string(),
            );
        }
        let cells = self.features.iter().map(|f| f.bins as usize).product::<usize>();
        if self.cell_capacity == 0 || self.cell_capacity.saturating_mul(cells).saturating_add(e.lambda) > MAX_POOL {
            return bad(
                "map_elites.cell_capacity",
                &self.cell_capacity,
                format!(
                    "must be at least 1, and cells ({cells}) × cell_capacity + evolution.lambda ({}), the most \
                     policies one generation evaluates, at most {MAX_POOL}",
                    e.lambda
                ),
            );
        }
        if self.nsga2_generations >= e.generations {
            return bad(
                "map_elites.nsga2_generations",
                &self.nsga2_generations,
                format!(
                    "must be below evolution.generations ({}): the grid phase needs at least one generation",
                    e.generations
                ),
            );
        }
        if let Some(t) = self.seed_threshold
            && !t.is_finite()
        {
            return bad("map_elites.seed_threshold", &t, "must be a finite number".to_string());
        }
        Ok(())
    }

    /// The observation indices every episode of the run reports descriptors for.
    pub(crate) fn indices(&self) -> Vec<u32> {
        self.features.iter().map(|f| f.index).collect()
    }

    /// Checks the section against the run's environment: every feature must be an observation of `env` (an
    /// index past them would fail every episode on the workers).
    pub(crate) fn check_env(&self, env: &EnvSpec) -> Result<(), MapElitesConfigError> {
        match self.features.iter().find(|f| f.index as usize >= env.obs_dim()) {
            Some(f) => {
                let n = env.obs_dim();
                Err(Invalid::new(
                    "map_elites.features",
                    &format!("index {}", f.index),
                    format!("{} has {n} observations (indices 0..{n})", env.id),
                ))
            }
            None => Ok(()),
        }
    }

    /// The last generation of the grid phase.
    pub(crate) fn grid_end(&self, e: &EvolutionConfig) -> u32 {
        e.generations.saturating_sub(self.nsga2_generations)
    }
}

/// Whether `a` ranks before `b` in a cell: the higher mean, then the older policy.
fn better<G>(a: &Individual<G>, b: &Individual<G>) -> std::cmp::Ordering {
    b.stats.mean.total_cmp(&a.stats.mean).then(a.id.cmp(&b.id))
}

/// The archive of `policies` (see the module doc): each at the cell of its current mean descriptor, each cell
/// keeping its `capacity` best. Policies without a cell are dropped. The result does not depend on the order
/// of `policies`, and placing an archive's members again gives the same archive.
pub fn place<G>(features: &[Feature], capacity: usize, policies: Vec<Individual<G>>) -> Archive<G> {
    let mut by_cell: BTreeMap<Cell, Vec<Individual<G>>> = BTreeMap::new();
    for p in policies {
        if let Some(c) = cell_of(features, &p.descriptor.mean) {
            by_cell.entry(c).or_default().push(p);
        }
    }
    let mut kept: Vec<(Cell, Individual<G>)> = Vec::new();
    for (c, mut ps) in by_cell {
        ps.sort_by(better);
        ps.truncate(capacity);
        kept.extend(ps.into_iter().map(|p| (c, p)));
    }
    kept.sort_by_key(|(_, p)| p.id);
    let mut cells: BTreeMap<Cell, Vec<usize>> = BTreeMap::new();
    let mut members = Vec::with_capacity(kept.len());
    for (i, (c, p)) in kept.into_iter().enumerate() {
        cells.entry(c).or_default().push(i);
        members.push(p);
    }
    for list in cells.values_mut() {
        list.sort_by(|&a, &b| better(&members[a], &members[b]));
    }
    Archive { members, cells }
}

/// The indices (into `archive.members`) of `n` parents: each a uniform non-empty cell, then a uniform member
/// of it (in the cell's best-first order). Empty when the archive is.
pub fn parents<G>(archive: &Archive<G>, n: usize, rng: &mut PortableRng) -> Vec<usize> {
    let cells: Vec<&Vec<usize>> = archive.cells.values().collect();
    if cells.is_empty() {
        return Vec::new();
    }
    (0..n)
        .map(|_| {
            let cell = cells[below(rng, cells.len() as u64) as usize];
            cell[below(rng, cell.len() as u64) as usize]
        })
        .collect()
}

/// The archive policies that seed the NSGA-II pass, by increasing id: those with a mean of at least
/// `threshold`, or without one the best `mu` by mean (ties to the lower id); the best policy at least.
pub fn seeds<G: Clone>(members: &[Individual<G>], threshold: Option<f64>, mu: usize) -> Vec<Individual<G>> {
    let mut order: Vec<usize> = (0..members.len()).collect();
    order.sort_by(|&a, &b| better(&members[a], &members[b]));
    let mut keep: Vec<usize> = match threshold {
        Some(t) => order.iter().copied().filter(|&i| members[i].stats.mean >= t).collect(),
        None => order.iter().copied().take(mu).collect(),
    };
    if keep.is_empty() {
        keep.extend(order.first());
    }
    keep.sort_unstable();
    keep.into_iter().map(|i| members[i].clone()).collect()
}

/// The MAP-Elites search (see the module doc).
#[derive(Clone, Debug)]
pub struct MapElites<G> {
    /// μ, λ and the generations (the NSGA-II pass uses them as the engine's NSGA-II does).
    evolution: EvolutionConfig,
    /// The grid and its rules.
    cfg: MapElitesConfig,
    /// The archive.
    archive: Archive<G>,
    /// The NSGA-II pass, once it started.
    nsga: Option<MuPlusLambda<G>>,
    /// The last generation told (`None` before generation 0).
    told: Option<u32>,
    /// The ids of the cells' best policies when the archive went into this generation's pool (re-simulated).
    heads: Vec<u64>,
}

impl<G: Genome> MapElites<G> {
    /// A search with an empty archive; `cfg` is the run's validated `[map_elites]` section.
    pub fn new(evolution: &EvolutionConfig, cfg: &MapElitesConfig) -> MapElites<G> {
        MapElites {
            evolution: evolution.clone(),
            cfg: cfg.clone(),
            archive: Archive::default(),
            nsga: None,
            told: None,
            heads: Vec::new(),
        }
    }

    /// Whether the generation about to be made belongs to the NSGA-II pass.
    fn next_is_nsga(&self) -> bool {
        self.told.is_some_and(|g| g + 1 > self.cfg.grid_end(&self.evolution))
    }

    /// The NSGA-II pass as the next generation finds it: running, or seeded from the archive now.
    fn pass(&self) -> MuPlusLambda<G> {
        match &self.nsga {
            Some(n) => n.clone(),
            None => {
                let mut n = MuPlusLambda::new(&self.evolution);
                n.restore(seeds(&self.archive.members, self.cfg.seed_threshold, self.evolution.mu));
                n
            }
        }
    }
}

impl<G: Genome> Search<G> for MapElites<G> {
    fn initial(&self, b: &Breeding<'_, G>, rng: &mut PortableRng) -> Vec<G> {
        (0..self.cfg.initial)
            .map(|_| G::random(b.shape, b.genome, rng))
            .collect()
    }

    fn offspring(&self, b: &Breeding<'_, G>, rng: &mut PortableRng) -> Vec<G> {
        if self.next_is_nsga() {
            return self.pass().offspring(b, rng);
        }
        parents(&self.archive, self.evolution.lambda, rng)
            .into_iter()
            .map(|i| self.archive.members[i].genome.mutate(b.shape, b.genome, rng))
            .collect()
    }

    fn pool(&mut self, new: Vec<Individual<G>>) -> Vec<Individual<G>> {
        if self.next_is_nsga() {
            let mut pass = self.pass();
            let pool = pass.pool(new);
            self.nsga = Some(pass);
            return pool;
        }
        let archive = std::mem::take(&mut self.archive);
        self.heads = archive.cells.values().map(|list| archive.members[list[0]].id).collect();
        self.heads.sort_unstable();
        let mut pool = archive.members;
        pool.extend(new);
        pool
    }

    fn again(&self, pool: &[Individual<G>]) -> Vec<usize> {
        if self.nsga.is_some() {
            return Vec::new();
        }
        (0..pool.len())
            .filter(|&i| self.heads.binary_search(&pool[i].id).is_ok())
            .collect()
    }

    fn tell(&mut self, evaluated: Vec<Individual<G>>, scores: &[f64], rng: &mut PortableRng) {
        self.heads.clear();
        match &mut self.nsga {
            Some(pass) => pass.tell(evaluated, scores, rng),
            // The archive keeps each cell's best by mean: an upper bound would let one lucky episode hold a cell.
            None => self.archive = place(&self.cfg.features, self.cfg.cell_capacity, evaluated),
        }
        self.told = Some(self.told.map_or(0, |g| g + 1));
    }

    fn members(&self) -> &[Individual<G>] {
        match &self.nsga {
            Some(pass) => pass.members(),
            None => &self.archive.members,
        }
    }

    fn restore(&mut self, members: Vec<Individual<G>>) {
        self.archive = place(&self.cfg.features, self.cfg.cell_capacity, members);
        self.nsga = None;
    }

    fn descriptor_indices(&self) -> Vec<u32> {
        self.cfg.indices()
    }

    fn first_episodes(&self) -> u32 {
        // After `pool`: the pass has started when the generation is one of its.
        if self.nsga.is_some() { 1 } else { self.cfg.episodes }
    }

    fn archive(&self) -> Option<&[Individual<G>]> {
        self.nsga.as_ref().map(|_| self.archive.members.as_slice())
    }

    fn restore_at(
        &mut self,
        generation: u32,
        members: Vec<Individual<G>>,
        archive: Option<Vec<Individual<G>>>,
    ) -> Result<(), String> {
        let in_pass = generation > self.cfg.grid_end(&self.evolution);
        match (in_pass, archive) {
            (false, None) => self.restore(members),
            (true, Some(archive)) => {
                self.restore(archive);
                let mut pass = MuPlusLambda::new(&self.evolution);
                pass.restore(members);
                self.nsga = Some(pass);
            }
            (false, Some(_)) => {
                return Err(format!(
                    "it holds a MAP-Elites archive beside its population at generation {generation}, which is in \
                     the grid phase (the NSGA-II pass starts after generation {})",
                    self.cfg.grid_end(&self.evolution)
                ));
            }
            (true, None) => {
                return Err(format!(
                    "generation {generation} is in the NSGA-II pass that follows MAP-Elites, but it holds no archive"
                ));
            }
        }
        self.told = Some(generation);
        Ok(())
    }

    fn initial_size(&self) -> usize {
        // MAP-Elites starts from its own number of random policies.
        self.cfg.initial.max(self.evolution.mu)
    }

    fn planned_episodes(&self, schedule: &Schedule, k: usize) -> Option<u64> {
        let (e, k) = (&self.evolution, k as u64);
        let grid_end = self.cfg.grid_end(e);
        let fresh = |g: u32| match g {
            0 => self.cfg.initial as u64 * u64::from(self.cfg.episodes),
            g if g <= grid_end => e.lambda as u64 * u64::from(self.cfg.episodes),
            _ => e.lambda as u64,
        };
        Some(
            (0..=e.generations)
                .map(|g| fresh(g) + u64::from(schedule.budget(g)) * k)
                .sum(),
        )
    }

    fn grid(&self) -> Option<Grid<G>> {
        Some(Grid {
            features: self.cfg.features.clone(),
            archive: self.archive.clone(),
            members: self.members().to_vec(),
        })
    }
}
