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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_policy_file_from_before_the_genome_seam_reads_as_tree_gp_and_writes_back_the_same() {
        // Recorded by a gprl that had no `genome` field.
        let old = include_str!("../../../tests/golden/Acrobot-v1-0/policy.json");
        assert!(!old.contains("\"genome\""));
        let policy: PolicyFile = serde_json::from_str(old).expect("an old policy.json still reads");
        assert_eq!(policy.genome_kind, GenomeKind::Tree);
        assert_eq!(policy.genome.kind(), GenomeKind::Tree);
        let new = serde_json::to_string_pretty(&policy).unwrap();
        let without: Vec<&str> = new
            .lines()
            .filter(|l| !l.trim_start().starts_with("\"genome\":"))
            .collect();
        assert_eq!(without, old.lines().collect::<Vec<_>>());
        assert!(new.contains("\"genome\": \"tree\""));
    }
}
