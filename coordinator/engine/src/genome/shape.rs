//! What every genome builds on and nothing of any genome: the shape of a run's policies and a policy's readable
//! form. The representations (`tree/`, `linear/`) use it; the seam ([`super::Genome`]) is above them.

use std::collections::BTreeSet;

use gprl_core::bytecode::ActionKind;
use gprl_core::envs::{ActionSpace, EnvSpec};

/// The shape every policy of a run has, from its environment: the observation count, how outputs become an
/// action, and how many outputs that takes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Shape {
    /// Observation dimensions (program inputs).
    pub n_inputs: usize,
    /// How the outputs become an action.
    pub kind: ActionKind,
    /// Program outputs: 1 for two discrete actions (a threshold), n for n > 2 (argmax), one per dimension of
    /// a box.
    pub n_outputs: usize,
}

impl Shape {
    /// The shape of policies for `env`.
    pub fn of(env: &EnvSpec) -> Shape {
        let (kind, n_outputs) = match &env.action {
            ActionSpace::Discrete { n, .. } if *n == 2 => (ActionKind::Discrete2, 1),
            ActionSpace::Discrete { n, .. } => (ActionKind::DiscreteN, *n as usize),
            ActionSpace::Box { low, .. } => (ActionKind::Continuous, low.len()),
        };
        Shape {
            n_inputs: env.obs_dim(),
            kind,
            n_outputs,
        }
    }
}

/// What a report shows of a genome.
#[derive(Clone, Debug, PartialEq)]
pub struct Readable {
    /// The simplified policy as a formula over observation names.
    pub formula: String,
    /// The complexity of the simplified policy.
    pub simplified_complexity: u32,
    /// The observation indices the simplified policy reads.
    pub features: BTreeSet<u16>,
    /// Equal for two genomes that compute the same policy (e.g. the bytecode of a canonical simplified form):
    /// the front lists each distinct policy once.
    pub dedup_key: Vec<u8>,
}
