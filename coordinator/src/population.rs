//! Policies under evolution: a tree team with its id, compiled bytecode, objectives and returns so far.

use std::collections::BTreeSet;
use std::sync::Arc;

use gprl_core::bytecode::ActionKind;
use gprl_core::envs::{ActionSpace, EnvSpec};
use serde::{Deserialize, Serialize};

use crate::evaluator::PolicyCode;
use crate::tree::{CompileError, Team};
use crate::ucb::ReturnStats;

/// How a policy's outputs become an action in `env`, and how many trees a team needs for it.
pub fn action_kind(env: &EnvSpec) -> (ActionKind, usize) {
    match &env.action {
        ActionSpace::Discrete { n, .. } if *n == 2 => (ActionKind::Discrete2, 1),
        ActionSpace::Discrete { n, .. } => (ActionKind::DiscreteN, *n as usize),
        ActionSpace::Box { low, .. } => (ActionKind::Continuous, low.len()),
    }
}

/// One policy of the population.
#[derive(Clone, Debug)]
pub struct Individual {
    /// Sequential id assigned by the coordinator (seeds derive from it).
    pub id: u64,
    /// The genome.
    pub team: Team,
    /// Its bytecode, shared by all its episode jobs.
    pub code: Arc<PolicyCode>,
    /// The complexity objective (minimised).
    pub complexity: u32,
    /// Training returns so far.
    pub stats: ReturnStats,
}

/// What a checkpoint keeps of an individual: everything else is recomputed from the team.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SavedIndividual {
    /// Policy id.
    pub id: u64,
    /// The genome.
    pub team: Team,
    /// Training returns so far.
    pub stats: ReturnStats,
}

impl Individual {
    /// A new policy (no returns yet) compiled for `n_inputs` observations and `kind`.
    pub fn new(id: u64, team: Team, n_inputs: usize, kind: ActionKind) -> Result<Individual, CompileError> {
        let program = team.try_compile(n_inputs, kind)?;
        Ok(Individual {
            id,
            complexity: team.complexity(),
            code: Arc::new(PolicyCode::new(program.encode())),
            team,
            stats: ReturnStats::default(),
        })
    }

    /// Restores a checkpointed policy.
    pub fn restore(saved: SavedIndividual, n_inputs: usize, kind: ActionKind) -> Result<Individual, CompileError> {
        let mut ind = Individual::new(saved.id, saved.team, n_inputs, kind)?;
        ind.stats = saved.stats;
        Ok(ind)
    }

    /// The checkpoint form.
    pub fn save(&self) -> SavedIndividual {
        SavedIndividual {
            id: self.id,
            team: self.team.clone(),
            stats: self.stats,
        }
    }

    /// The observation indices the simplified policy reads.
    pub fn features(&self) -> BTreeSet<u16> {
        self.team.simplified().features()
    }
}

/// NSGA-II objectives of each individual, both maximised: (mean return, −complexity).
pub fn objectives(members: &[Individual]) -> Vec<[f64; 2]> {
    members
        .iter()
        .map(|m| [m.stats.mean, -f64::from(m.complexity)])
        .collect()
}
