//! Episode seeds, assigned by the coordinator as a pure function of (run seed, domain, policy id, episode
//! index), so a run gives the same result with one thread, many threads or any number of remote workers.
//!
//! The domain separates the seed streams: training episodes, the validation of the final front
//! ([`crate::finish::validate`]), the constant tuning ([`crate::tune`]) and the final test of the chosen policy use
//! different domain constants, so validation and test episodes are fresh (drawn from independent streams).
//!
//! Validation seeds do not depend on the policy: every policy validated in a run plays the very same episodes
//! (common random numbers), so their means differ by what the policies do, not by which initial states they
//! drew. Tuning seeds depend on the tuned member's slot and the iteration, never on the candidate: the
//! candidates of one comparison play the same episodes.

use gprl_core::rng::{PortableRng, derive_seed, rng_from_seed};

/// Domain of the episodes simulated during evolution.
pub(crate) const TRAIN_DOMAIN: u64 = 0x7472_6169_6e00_0001; // "train"
/// Domain of the final test episodes of the chosen policy (and of `gprl eval`).
pub(crate) const TEST_DOMAIN: u64 = 0x7465_7374_0000_0002; // "test"
/// Domain of the evolution RNG's seed (variation and selection), kept apart from every episode stream.
pub(crate) const EVOLUTION_DOMAIN: u64 = 0x6576_6f6c_0000_0003; // "evol"

/// Domain of the validation episodes of the final front ([`crate::finish::validate`]).
pub(crate) const VALIDATION_DOMAIN: u64 = 0x7661_6c69_6400_0004; // "valid"
/// Domain of the episodes of the constant tuning ([`crate::tune`]).
pub(crate) const TUNING_DOMAIN: u64 = 0x7475_6e65_0000_0005; // "tune"

/// Domain of the random streams of the constant tuning's strategies ([`crate::tune`]).
pub(crate) const TUNING_RNG_DOMAIN: u64 = 0x7475_6e72_0000_0006; // "tunr"

/// Domain of the episodes of the linear teacher ([`crate::teacher`]).
pub(crate) const TEACHER_DOMAIN: u64 = 0x7465_6163_6800_0008; // "teach"
/// Domain of the linear teacher's random stream ([`crate::cmaes::Cmaes`]).
pub(crate) const TEACHER_RNG_DOMAIN: u64 = 0x7465_6172_0000_0009; // "tear"

/// Seed of training episode `episode` of policy `policy_id` in run `run_seed`.
pub(crate) fn train_seed(run_seed: u64, policy_id: u64, episode: u64) -> u64 {
    derive_seed(&[run_seed, TRAIN_DOMAIN, policy_id, episode])
}

/// Domain of the training episodes under `[evaluation] common_seeds` ([`common_train_seed`]).
pub const COMMON_TRAIN_DOMAIN: u64 = 0x6372_6e00_0000_0007; // "crn"

/// Seed of the `index`-th episode that any policy plays in generation `generation` of run `run_seed`, under
/// `[evaluation] common_seeds`: the same for every policy of the generation (paired comparisons), another set
/// in each generation (rotation).
pub fn common_train_seed(run_seed: u64, generation: u32, index: u64) -> u64 {
    derive_seed(&[run_seed, COMMON_TRAIN_DOMAIN, u64::from(generation), index])
}

/// Seed of test episode `episode` of policy `policy_id` under seed `run_seed`.
pub fn test_seed(run_seed: u64, policy_id: u64, episode: u64) -> u64 {
    derive_seed(&[run_seed, TEST_DOMAIN, policy_id, episode])
}

/// Seed of validation episode `episode` of run `run_seed`: the same for every policy (common random numbers).
pub fn validation_seed(run_seed: u64, episode: u64) -> u64 {
    derive_seed(&[run_seed, VALIDATION_DOMAIN, episode])
}

/// Seed of episode `episode` of comparison `iteration` of tuning slot `slot` (the slot-th tuned member) in run
/// `run_seed`: the same for every candidate of that comparison (common random numbers).
pub fn tuning_seed(run_seed: u64, slot: u64, iteration: u64, episode: u64) -> u64 {
    derive_seed(&[run_seed, TUNING_DOMAIN, slot, iteration, episode])
}

/// The random stream of the strategy of tuning slot `slot` of run `run_seed` ([`crate::tune::OnePlusOne`] or
/// [`crate::cmaes::Cmaes`]).
pub(crate) fn tuning_rng(run_seed: u64, slot: u64) -> PortableRng {
    rng_from_seed(derive_seed(&[run_seed, TUNING_RNG_DOMAIN, slot]))
}

/// Seed of episode `episode` of CMA-ES generation `generation` of the linear teacher in run `run_seed`: the same
/// for every candidate of that generation (common random numbers).
pub fn teacher_seed(run_seed: u64, generation: u64, episode: u64) -> u64 {
    derive_seed(&[run_seed, TEACHER_DOMAIN, generation, episode])
}

/// The random stream of the linear teacher of run `run_seed` ([`crate::cmaes::Cmaes`]).
pub(crate) fn teacher_rng(run_seed: u64) -> PortableRng {
    rng_from_seed(derive_seed(&[run_seed, TEACHER_RNG_DOMAIN]))
}

/// The evolution RNG (variation, tournaments) of run `run_seed`.
pub(crate) fn evolution_rng(run_seed: u64) -> PortableRng {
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

    #[test]
    fn validation_tuning_and_common_seeds_are_disjoint_from_training_test_and_each_other() {
        let run = 7;
        let train: HashSet<u64> = (0..60)
            .flat_map(|id| (0..60).map(move |e| train_seed(run, id, e)))
            .collect();
        let test: HashSet<u64> = (0..60)
            .flat_map(|id| (0..60).map(move |e| test_seed(run, id, e)))
            .collect();
        let validation: HashSet<u64> = (0..3600).map(|e| validation_seed(run, e)).collect();
        let tuning: HashSet<u64> = (0..6)
            .flat_map(|slot| (0..20).flat_map(move |it| (0..30).map(move |e| tuning_seed(run, slot, it, e))))
            .collect();
        assert_eq!(validation.len(), 3600, "validation seeds collide");
        assert_eq!(tuning.len(), 3600, "tuning seeds collide");
        for (name, other) in [("training", &train), ("test", &test), ("tuning", &tuning)] {
            assert!(validation.is_disjoint(other), "validation seeds meet {name} seeds");
        }
        for (name, other) in [("training", &train), ("test", &test)] {
            assert!(tuning.is_disjoint(other), "tuning seeds meet {name} seeds");
        }
        // Common training seeds ([evaluation] common_seeds): another set in each generation, no other stream's.
        let common: HashSet<u64> = (0..60)
            .flat_map(|g| (0..60).map(move |i| common_train_seed(run, g, i)))
            .collect();
        assert_eq!(common.len(), 3600, "common seeds collide across generations");
        for (name, other) in [
            ("training", &train),
            ("test", &test),
            ("validation", &validation),
            ("tuning", &tuning),
        ] {
            assert!(common.is_disjoint(other), "common seeds meet {name} seeds");
        }
        assert_ne!(common_train_seed(7, 0, 0), common_train_seed(8, 0, 0));
        // The teacher's seeds ([teacher]): their own stream, another set in each CMA-ES generation.
        let teacher: HashSet<u64> = (0..60)
            .flat_map(|g| (0..60).map(move |i| teacher_seed(run, g, i)))
            .collect();
        assert_eq!(teacher.len(), 3600, "teacher seeds collide across generations");
        for (name, other) in [
            ("training", &train),
            ("test", &test),
            ("validation", &validation),
            ("tuning", &tuning),
            ("common", &common),
        ] {
            assert!(teacher.is_disjoint(other), "teacher seeds meet {name} seeds");
        }
        // The streams are the run's: another run seed gives other episodes.
        assert_ne!(validation_seed(7, 0), validation_seed(8, 0));
        assert_ne!(tuning_seed(7, 0, 0, 0), tuning_seed(8, 0, 0, 0));
        // Slot and iteration each select their own episodes.
        assert_ne!(tuning_seed(7, 0, 1, 0), tuning_seed(7, 1, 0, 0));
    }
}
