//! Policies under evolution: a genome with its id, compiled bytecode, objectives and results so far.
//!
//! Results enter an individual's statistics through [`ReturnStats::push`], which rejects a return that is NaN,
//! infinite or beyond ±1e100 and marks the policy invalid (the decision and its reasons are in the doc of
//! [`crate::eval::ucb`]); [`Individual::is_valid`] says which. Descriptors are folded the same way: one with a
//! component that is not admissible is not recorded, so a [`DescriptorMean`] too is always finite. Invalid
//! individuals never reach the search ([`crate::run`] drops them), so every member a search holds, a
//! checkpoint saves or a report lists has finite statistics.

use std::sync::Arc;

use serde::{Deserialize, Serialize};

use crate::eval::PolicyCode;
use crate::eval::ucb::{ReturnStats, admissible};
use crate::genome::{Genome, SavedGenome, Shape};

/// The running mean of a policy's behaviour descriptors (one value per requested observation index).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct DescriptorMean {
    /// Episodes that reported a descriptor.
    pub n: u64,
    /// The mean descriptor over them (empty when `n == 0`).
    pub mean: Vec<f64>,
}

impl DescriptorMean {
    /// Records one episode's descriptor (episodes run without descriptor indices report none). A descriptor
    /// with a component that is not [`admissible`] (NaN, ±inf, beyond ±1e100) is left out, so the mean stays
    /// finite (the episode's return decides whether the policy is valid).
    pub fn push(&mut self, descriptor: &[f64]) {
        if descriptor.is_empty() || !descriptor.iter().all(|&d| admissible(d)) {
            return;
        }
        if self.mean.len() != descriptor.len() {
            self.mean = vec![0.0; descriptor.len()];
            self.n = 0;
        }
        self.n += 1;
        let n = self.n as f64;
        for (m, &d) in self.mean.iter_mut().zip(descriptor) {
            *m += (d - *m) / n;
        }
    }

    /// True when no descriptor was recorded.
    pub(crate) fn is_empty(&self) -> bool {
        self.n == 0
    }
}

/// One policy of the population.
#[derive(Clone, Debug)]
pub struct Individual<G> {
    /// Sequential id assigned by the coordinator (seeds derive from it).
    pub id: u64,
    /// The genome.
    pub genome: G,
    /// Its bytecode, shared by all its episode jobs.
    pub code: Arc<PolicyCode>,
    /// The complexity objective (minimised).
    pub complexity: u32,
    /// Training returns so far.
    pub stats: ReturnStats,
    /// Mean behaviour descriptor of its training episodes (empty unless the search asks for descriptors).
    pub descriptor: DescriptorMean,
}

/// What a checkpoint keeps of an individual: everything else is recomputed from the genome.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SavedIndividual {
    /// Policy id.
    pub id: u64,
    /// The genome.
    #[serde(flatten)]
    pub genome: SavedGenome,
    /// Training returns so far.
    pub stats: ReturnStats,
    /// Mean behaviour descriptor so far.
    #[serde(default, skip_serializing_if = "DescriptorMean::is_empty")]
    pub descriptor: DescriptorMean,
}

impl<G: Genome> Individual<G> {
    /// A new policy (no returns yet) compiled for `shape`.
    pub fn new(id: u64, genome: G, shape: &Shape) -> Result<Individual<G>, String> {
        let program = genome.compile(shape)?;
        Ok(Individual {
            id,
            complexity: genome.complexity(),
            code: Arc::new(PolicyCode::new(program.encode())),
            genome,
            stats: ReturnStats::default(),
            descriptor: DescriptorMean::default(),
        })
    }

    /// Restores a checkpointed policy; `Err` names why (another genome, or a compile error).
    pub fn restore(saved: SavedIndividual, shape: &Shape) -> Result<Individual<G>, String> {
        let kind = saved.genome.kind();
        let genome = G::restore(saved.genome)
            .ok_or_else(|| format!("it is a {} genome, not {}", kind.as_str(), G::KIND.as_str()))?;
        let mut ind = Individual::new(saved.id, genome, shape)?;
        ind.stats = saved.stats;
        ind.descriptor = saved.descriptor;
        Ok(ind)
    }

    /// The checkpoint form.
    pub(crate) fn save(&self) -> SavedIndividual {
        SavedIndividual {
            id: self.id,
            genome: self.genome.save(),
            stats: self.stats,
            descriptor: self.descriptor.clone(),
        }
    }

    /// Whether every return recorded so far was admissible; an invalid policy leaves selection.
    pub(crate) fn is_valid(&self) -> bool {
        self.stats.is_valid()
    }
}

/// NSGA-II objectives of each individual, both maximised: (mean return, −complexity).
pub fn objectives<G>(members: &[Individual<G>]) -> Vec<[f64; 2]> {
    members
        .iter()
        .map(|m| [m.stats.mean, -f64::from(m.complexity)])
        .collect()
}
