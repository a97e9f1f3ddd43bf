//! `policy.json`: the chosen policy, everything needed to read it (formula, features, environment) and to
//! run it again (bytecode, the seed scheme of its test episodes).

use gprl_core::bytecode::ActionKind;
use gprl_core::envs::EnvSpec;
use serde::{Deserialize, Serialize};

use crate::genome::{GenomeKind, SavedGenome};
use crate::pick::PickRule;

/// The contents of `policy.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PolicyFile {
    /// The simplified formula over observation names.
    pub formula: String,
    /// What the protected operators in the formula do.
    pub formula_note: String,
    /// The complexity objective (of the evolved trees).
    pub complexity: u32,
    /// Complexity of the simplified trees.
    pub simplified_complexity: u32,
    /// Names of the observation features the policy reads.
    pub features: Vec<String>,
    /// The bytecode (hex) that was trained and tested.
    pub bytecode: String,
    /// Mean return over the test episodes.
    pub test_mean: f64,
    /// Standard deviation (population) of the test returns.
    pub test_std: f64,
    /// Number of test episodes.
    pub test_episodes: u64,
    /// Seed of the test episode stream: episode `i` runs with `seeds::test_seed(test_seed, id, i)`.
    pub test_seed: u64,
    /// Policy id in its run.
    pub id: u64,
    /// Mean training return.
    pub train_mean: f64,
    /// Standard deviation of the training returns.
    pub train_std: f64,
    /// Number of training episodes.
    pub train_evaluations: u64,
    /// The rule that chose it.
    pub pick: PickRule,
    /// The environment it was trained in.
    pub env: EnvSpec,
    /// Observation names, in input order.
    pub obs_names: Vec<String>,
    /// How its outputs become actions.
    pub action_kind: ActionKind,
    /// Which representation the policy is (`tree`); files written before this field hold tree GP.
    #[serde(rename = "genome", default = "GenomeKind::legacy")]
    pub genome_kind: GenomeKind,
    /// The evolved genome, lossless: `team` (the trees) for tree GP.
    #[serde(flatten)]
    pub genome: SavedGenome,
}
