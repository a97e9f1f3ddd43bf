//! The replica quorum of verification (`--verify-fraction`): which jobs are replicated, when two results of one
//! episode agree, and what a job's replicas so far decide. An episode is a pure function of bytecode,
//! environment and seed, so any two honest results agree bit for bit and any difference proves a faulty or
//! dishonest worker.
//!
//! Plain data, no locking or clocks: [`super::leases::LeaseBook::complete`] keeps one [`Check`] per job and asks
//! it for a [`Vote`] on each result, which keeps every rule here unit-testable.

use super::leases::WorkerNo;
use crate::evaluator::{EpisodeJob, EpisodeResult};

/// Where a job sampled for verification stands: a result is accepted only once two workers agree bit for bit.
#[derive(Clone, Debug, Default)]
pub enum Check {
    /// Not sampled, or no result yet.
    #[default]
    None,
    /// One worker's result, waiting for another worker's.
    First(WorkerNo, EpisodeResult),
    /// Two workers disagreed; a third settles which one is faulty.
    Disputed([(WorkerNo, EpisodeResult); 2]),
}

/// What a job's replicas decide once one more result came in.
#[derive(Clone, Debug, PartialEq)]
pub enum Vote {
    /// No decision: the job must run on another worker. `first` when this was the job's first result (now
    /// held), false when the same worker ran it again (no independent evidence).
    Held {
        /// This result is the first one held for the job.
        first: bool,
    },
    /// The results contradict each other and a further worker must settle it. `new` when this result started
    /// the dispute, false when a worker already in it ran the job again.
    Disputed {
        /// This result made the dispute (two results now disagree).
        new: bool,
    },
    /// Two workers agree: the result counts.
    Agreed,
    /// A third worker agrees with one side of a dispute: the result counts and `faulty` is proven wrong.
    Settled {
        /// The worker whose result the two others contradict.
        faulty: WorkerNo,
        /// Its result.
        wrong: EpisodeResult,
    },
    /// Three workers returned three different results: the episode is not reproducible. The returns, in the
    /// order they came.
    Irreproducible([f64; 3]),
}

impl Check {
    /// Records `worker`'s `result` for the job and says what the replicas decide now. After [`Vote::Agreed`],
    /// [`Vote::Settled`] and [`Vote::Irreproducible`] the check is back to [`Check::None`] (the job is decided).
    pub fn vote(&mut self, worker: WorkerNo, result: &EpisodeResult) -> Vote {
        match std::mem::take(self) {
            Check::None => {
                *self = Check::First(worker, result.clone());
                Vote::Held { first: true }
            }
            Check::First(w0, r0) if w0 == worker => {
                *self = Check::First(w0, r0);
                Vote::Held { first: false }
            }
            Check::First(w0, r0) if !same(&r0, result) => {
                *self = Check::Disputed([(w0, r0), (worker, result.clone())]);
                Vote::Disputed { new: true }
            }
            Check::First(..) => Vote::Agreed,
            Check::Disputed([a, b]) if worker == a.0 || worker == b.0 => {
                *self = Check::Disputed([a, b]);
                Vote::Disputed { new: false }
            }
            Check::Disputed([a, b]) => {
                let (wrong, _right) = if same(result, &a.1) {
                    (b, a)
                } else if same(result, &b.1) {
                    (a, b)
                } else {
                    return Vote::Irreproducible([a.1.episode_return, b.1.episode_return, result.episode_return]);
                };
                Vote::Settled {
                    faulty: wrong.0,
                    wrong: wrong.1,
                }
            }
        }
    }
}

/// Two results of one episode agree: the same bits.
pub fn same(a: &EpisodeResult, b: &EpisodeResult) -> bool {
    a.episode_return.to_bits() == b.episode_return.to_bits()
        && a.steps == b.steps
        && a.descriptor.len() == b.descriptor.len()
        && a.descriptor
            .iter()
            .zip(&b.descriptor)
            .all(|(x, y)| x.to_bits() == y.to_bits())
}

/// Whether a job is replicated for verification: a hash of its policy and seed below `fraction` of the range,
/// so the sample is the same in every run and worker count.
pub fn sampled(job: &EpisodeJob, fraction: f64) -> bool {
    if fraction <= 0.0 {
        return false;
    }
    // FNV-1a over the policy hash and the seed.
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in job.policy.hash().bytes().chain(job.seed.to_le_bytes()) {
        h = (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3);
    }
    (h as f64) < fraction * (u64::MAX as f64)
}

/// What a settled dispute proves, for the log: the episode, the faulty worker's result and the agreed one.
pub fn evidence(job: &EpisodeJob, wrong: &EpisodeResult, right: &EpisodeResult) -> String {
    let hash = job.policy.hash();
    format!(
        "policy {} seed {}: it returned {} in {} steps, two other workers {} in {}",
        &hash[..12.min(hash.len())],
        job.seed,
        wrong.episode_return,
        wrong.steps,
        right.episode_return,
        right.steps
    )
}

/// Why a job whose replicas all differ fails its batch.
pub fn irreproducible(returns: [f64; 3]) -> String {
    let [a, b, c] = returns;
    format!(
        "three workers returned three different results for one episode ({a}, {b}, {c}): the environment is not \
         reproducible, or several workers are faulty"
    )
}

#[cfg(test)]
mod tests {
    use std::sync::Arc;

    use super::*;
    use crate::evaluator::PolicyCode;

    fn r(v: f64) -> EpisodeResult {
        EpisodeResult {
            episode_return: v,
            steps: 3,
            descriptor: vec![0.5],
        }
    }

    #[test]
    fn two_workers_agreeing_decide_and_one_worker_alone_never_does() {
        let mut check = Check::default();
        assert_eq!(check.vote(1, &r(5.0)), Vote::Held { first: true });
        // The same worker again is no second opinion, however often it answers.
        for _ in 0..3 {
            assert_eq!(check.vote(1, &r(5.0)), Vote::Held { first: false });
        }
        assert_eq!(check.vote(2, &r(5.0)), Vote::Agreed);
        assert!(matches!(check, Check::None));
    }

    #[test]
    fn a_third_worker_settles_a_dispute_naming_the_side_it_contradicts() {
        for (third, faulty, wrong) in [(6.0, 2, 7.0), (7.0, 1, 6.0)] {
            let mut check = Check::default();
            check.vote(1, &r(6.0));
            assert_eq!(check.vote(2, &r(7.0)), Vote::Disputed { new: true });
            // The disputants themselves cannot settle it.
            assert_eq!(check.vote(1, &r(6.0)), Vote::Disputed { new: false });
            assert_eq!(check.vote(2, &r(7.0)), Vote::Disputed { new: false });
            assert_eq!(
                check.vote(3, &r(third)),
                Vote::Settled {
                    faulty,
                    wrong: r(wrong)
                }
            );
        }
    }

    #[test]
    fn three_different_results_are_irreproducible() {
        let mut check = Check::default();
        check.vote(1, &r(1.0));
        check.vote(2, &r(2.0));
        assert_eq!(check.vote(3, &r(3.0)), Vote::Irreproducible([1.0, 2.0, 3.0]));
        assert!(irreproducible([1.0, 2.0, 3.0]).contains("not reproducible"));
    }

    #[test]
    fn agreement_is_bit_for_bit_steps_and_descriptor_included() {
        let base = r(1.0);
        assert!(same(&base, &r(1.0)));
        assert!(!same(&base, &r(1.0 + f64::EPSILON)));
        assert!(!same(&r(0.0), &r(-0.0)), "signed zeros differ in bits");
        let nan = r(f64::NAN);
        assert!(same(&nan, &nan.clone()), "the same NaN bits agree");
        assert!(!same(&base, &EpisodeResult { steps: 4, ..r(1.0) }));
        assert!(!same(
            &base,
            &EpisodeResult {
                descriptor: vec![0.25],
                ..r(1.0)
            }
        ));
        assert!(!same(
            &base,
            &EpisodeResult {
                descriptor: vec![],
                ..r(1.0)
            }
        ));
    }

    #[test]
    fn the_sample_is_a_fixed_function_of_policy_and_seed() {
        let policy = Arc::new(PolicyCode::new(vec![1, 2, 3]));
        let jobs: Vec<EpisodeJob> = (0..1000)
            .map(|seed| EpisodeJob {
                policy: Arc::clone(&policy),
                seed,
                descriptor_indices: vec![],
            })
            .collect();
        let picked = |f: f64| jobs.iter().filter(|j| sampled(j, f)).count();
        assert_eq!((picked(0.0), picked(1.0)), (0, 1000));
        let half = picked(0.5);
        assert!((400..600).contains(&half), "{half} of 1000 at 0.5");
        // The same jobs every time, and a larger fraction samples a superset.
        assert!(jobs.iter().all(|j| sampled(j, 0.5) == sampled(j, 0.5)));
        assert!(jobs.iter().filter(|j| sampled(j, 0.25)).all(|j| sampled(j, 0.5)));
    }

    #[test]
    fn evidence_names_the_episode_and_both_results() {
        let job = EpisodeJob {
            policy: Arc::new(PolicyCode::new(vec![1, 2, 3])),
            seed: 42,
            descriptor_indices: vec![],
        };
        let text = evidence(&job, &r(7.0), &r(6.0));
        assert!(
            text.contains("seed 42") && text.contains("returned 7 in 3 steps, two other workers 6 in 3"),
            "{text}"
        );
    }
}
