//! Episode seeds, assigned by the coordinator as a pure function of (run seed, domain, policy id, episode
//! index), so a run gives the same result with one thread, many threads or any number of remote workers.
//!
//! The domain separates the seed streams: training episodes and the final test of the chosen policy use
//! different domain constants, so test episodes are fresh (drawn from an independent stream).

use gprl_core::rng::{PortableRng, derive_seed, rng_from_seed};

/// Domain of the episodes simulated during evolution.
pub const TRAIN_DOMAIN: u64 = 0x7472_6169_6e00_0001; // "train"
/// Domain of the final test episodes of the chosen policy (and of `gprl eval`).
pub const TEST_DOMAIN: u64 = 0x7465_7374_0000_0002; // "test"
/// Domain of the evolution RNG's seed (variation and selection), kept apart from every episode stream.
pub const EVOLUTION_DOMAIN: u64 = 0x6576_6f6c_0000_0003; // "evol"

/// Seed of training episode `episode` of policy `policy_id` in run `run_seed`.
pub fn train_seed(run_seed: u64, policy_id: u64, episode: u64) -> u64 {
    derive_seed(&[run_seed, TRAIN_DOMAIN, policy_id, episode])
}

/// Seed of test episode `episode` of policy `policy_id` under seed `run_seed`.
pub fn test_seed(run_seed: u64, policy_id: u64, episode: u64) -> u64 {
    derive_seed(&[run_seed, TEST_DOMAIN, policy_id, episode])
}

/// The evolution RNG (variation, tournaments) of run `run_seed`.
pub fn evolution_rng(run_seed: u64) -> PortableRng {
    rng_from_seed(derive_seed(&[run_seed, EVOLUTION_DOMAIN]))
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::HashSet;

    #[test]
    fn test_seeds_are_disjoint_from_training_seeds() {
        let train: HashSet<u64> = (0..50)
            .flat_map(|id| (0..50).map(move |e| train_seed(7, id, e)))
            .collect();
        assert_eq!(train.len(), 2500, "training seeds collide");
        assert!(
            (0..50)
                .flat_map(|id| (0..50).map(move |e| test_seed(7, id, e)))
                .all(|s| !train.contains(&s))
        );
        assert_ne!(train_seed(7, 1, 0), train_seed(8, 1, 0));
    }
}
