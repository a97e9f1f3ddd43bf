//! The replica quorum of verification (`--verify-fraction`): which jobs are replicated, when two results of one
//! episode agree, and what a job's results so far decide. An episode is a pure function of bytecode,
//! environment and seed, so any two honest results agree bit for bit and any difference proves a faulty or
//! dishonest worker.
//!
//! Results are counted by [`Party`], never by session: one party can open any number of sessions, so a quorum
//! is two distinct credentials agreeing, or one trusted referee (the coordinator's own slots, or a worker whose
//! credential marks it trusted). Sessions without a credential are one party together, whose results can be
//! proven wrong but never count towards a quorum.
//!
//! Plain data, no locking or clocks: [`super::leases::LeaseBook`] keeps one [`Check`] per job, asks it whether a
//! party's result could still help ([`Check::wants`]) before leasing the job, and for a [`Vote`] on each result,
//! which keeps every rule here unit-testable.

use gprl_engine::eval::{EpisodeJob, EpisodeResult};

/// A worker session's number (local and remote workers alike).
pub(crate) type WorkerNo = u64;

/// Who stands behind a result, as far as verification can tell parties apart.
#[derive(Clone, Debug, PartialEq, Eq, Hash)]
pub(crate) enum Party {
    /// Trusted by construction: the coordinator's own slots, or a worker whose credential marks it trusted. One
    /// referee's result settles an episode.
    Referee,
    /// A worker presenting the coordinator-issued credential of this identity; all sessions presenting it are
    /// one party.
    Named(String),
    /// The sessions without a credential: the network cannot tell them apart, so together they are one party,
    /// and what they return never counts towards a quorum.
    Anonymous,
}

impl std::fmt::Display for Party {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Party::Referee => f.write_str("a trusted referee"),
            Party::Named(name) => write!(f, "credential {name}"),
            Party::Anonymous => f.write_str("the workers without a credential"),
        }
    }
}

/// One result held for a job.
#[derive(Clone, Debug)]
struct Ballot {
    /// The session that returned it (quarantined if it is proven wrong).
    worker: WorkerNo,
    /// The party behind that session.
    party: Party,
    /// What it returned.
    result: EpisodeResult,
}

/// The results held for one job sampled for verification, at most one per party, until they decide it.
#[derive(Clone, Debug, Default)]
pub(crate) struct Check {
    /// In the order they came; empty when the job is not sampled, has no result yet, or was decided.
    ballots: Vec<Ballot>,
}

/// What a job's results decide once one more came in.
#[derive(Clone, Debug, PartialEq)]
pub(crate) enum Vote {
    /// No decision yet, and the results so far agree: the job must run for another party. `first` when this
    /// was the job's first result, false when its party had one held already (no independent evidence).
    Held {
        /// This result is the first one held for the job.
        first: bool,
    },
    /// The results held contradict each other; a referee, or a further credential, must settle it. `new` when
    /// this result started the dispute.
    Disputed {
        /// This result made the results disagree.
        new: bool,
    },
    /// The result counts: a referee returned it, or two credentials agree on it. `faulty` are the sessions whose
    /// held results contradict it, with what they returned.
    Decided {
        /// The sessions proven wrong, with their results.
        faulty: Vec<(WorkerNo, EpisodeResult)>,
    },
    /// Three credentials returned three different results and no referee settled it: the episode is not
    /// reproducible. Their returns, in the order they came.
    Irreproducible(Vec<f64>),
}

impl Check {
    /// Whether a result of `party` could still help decide the job: a referee's always; no other party's while a
    /// dispute waits for a referee (`referee` says one can run the job); else only a party with no result held.
    pub(crate) fn wants(&self, party: &Party, referee: bool) -> bool {
        match party {
            Party::Referee => true,
            _ if referee && self.disputed() => false,
            _ => !self.ballots.iter().any(|b| &b.party == party),
        }
    }

    /// Records `worker`'s `result`, returned for `party`, and says what the results decide now. After
    /// [`Vote::Decided`] and [`Vote::Irreproducible`] the check is empty again.
    pub(crate) fn vote(&mut self, worker: WorkerNo, party: &Party, result: &EpisodeResult) -> Vote {
        if *party == Party::Referee {
            return self.decide(result);
        }
        if self.ballots.iter().any(|b| &b.party == party) {
            return if self.disputed() {
                Vote::Disputed { new: false }
            } else {
                Vote::Held { first: false }
            };
        }
        let (first, was_disputed) = (self.ballots.is_empty(), self.disputed());
        self.ballots.push(Ballot {
            worker,
            party: party.clone(),
            result: result.clone(),
        });
        let named = |b: &&Ballot| matches!(b.party, Party::Named(_));
        if self
            .ballots
            .iter()
            .filter(named)
            .filter(|b| same(&b.result, result))
            .count()
            >= 2
        {
            return self.decide(result);
        }
        // Three credentials and no two agree (two agreeing would have decided before the third came).
        if self.ballots.iter().filter(named).count() >= 3 {
            let returns = self
                .ballots
                .iter()
                .filter(named)
                .map(|b| b.result.episode_return)
                .collect();
            self.ballots.clear();
            return Vote::Irreproducible(returns);
        }
        if self.disputed() {
            Vote::Disputed { new: !was_disputed }
        } else {
            Vote::Held { first }
        }
    }

    /// Decides the job for `result`: every held result that differs from it is proven wrong.
    fn decide(&mut self, result: &EpisodeResult) -> Vote {
        let faulty = self
            .ballots
            .drain(..)
            .filter(|b| !same(&b.result, result))
            .map(|b| (b.worker, b.result))
            .collect();
        Vote::Decided { faulty }
    }

    /// The results held do not all agree.
    fn disputed(&self) -> bool {
        self.ballots.windows(2).any(|w| !same(&w[0].result, &w[1].result))
    }
}

/// Two results of one episode agree: the same bits.
pub(crate) fn same(a: &EpisodeResult, b: &EpisodeResult) -> bool {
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
pub(crate) fn sampled(job: &EpisodeJob, fraction: f64) -> bool {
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

/// What a decision proves against a session whose result it contradicts, for the log: the episode, the wrong
/// result, and the counted one with who decided it (`by`).
pub(crate) fn evidence(job: &EpisodeJob, wrong: &EpisodeResult, right: &EpisodeResult, by: &Party) -> String {
    let hash = job.policy.hash();
    let who = match by {
        Party::Referee => "a trusted referee",
        Party::Named(_) | Party::Anonymous => "two workers of distinct credentials",
    };
    format!(
        "policy {} seed {}: it returned {} in {} steps, {who} {} in {}",
        &hash[..12.min(hash.len())],
        job.seed,
        wrong.episode_return,
        wrong.steps,
        right.episode_return,
        right.steps
    )
}

/// Why a job whose results all differ fails its batch.
pub(crate) fn irreproducible(returns: &[f64]) -> String {
    let list: Vec<String> = returns.iter().map(f64::to_string).collect();
    format!(
        "workers of {} distinct credentials returned {} different results for one episode ({}): the environment \
         is not reproducible, or several workers are faulty",
        returns.len(),
        returns.len(),
        list.join(", ")
    )
}

#[cfg(test)]
mod tests {
    use std::sync::Arc;

    use super::*;
    use gprl_engine::eval::PolicyCode;

    fn r(v: f64) -> EpisodeResult {
        EpisodeResult {
            episode_return: v,
            steps: 3,
            descriptor: vec![0.5],
        }
    }

    fn named(name: &str) -> Party {
        Party::Named(name.into())
    }

    #[test]
    fn sessions_of_one_party_never_make_a_quorum_however_many() {
        // Two sessions of one credential, and any number without one, agreeing on a lie.
        for party in [named("mallory"), Party::Anonymous] {
            let mut check = Check::default();
            assert_eq!(check.vote(1, &party, &r(9.0)), Vote::Held { first: true });
            for worker in 2..10 {
                assert!(!check.wants(&party, false));
                assert_eq!(check.vote(worker, &party, &r(9.0)), Vote::Held { first: false });
            }
        }
        // Results without a credential never count, even beside a credential that agrees.
        let mut check = Check::default();
        check.vote(1, &Party::Anonymous, &r(9.0));
        assert!(check.wants(&named("alice"), false));
        assert_eq!(check.vote(2, &named("alice"), &r(9.0)), Vote::Held { first: false });
        assert_eq!(check.vote(3, &named("bob"), &r(9.0)), Vote::Decided { faulty: vec![] });
    }

    #[test]
    fn two_distinct_credentials_agreeing_decide_and_prove_a_contradicting_result_wrong() {
        let mut check = Check::default();
        check.vote(7, &Party::Anonymous, &r(123.0));
        assert_eq!(check.vote(1, &named("alice"), &r(5.0)), Vote::Disputed { new: true });
        assert_eq!(
            check.vote(8, &Party::Anonymous, &r(123.0)),
            Vote::Disputed { new: false }
        );
        assert_eq!(
            check.vote(2, &named("bob"), &r(5.0)),
            Vote::Decided {
                faulty: vec![(7, r(123.0))]
            }
        );
        assert!(check.wants(&Party::Anonymous, false), "decided and empty again");
    }

    #[test]
    fn a_referee_decides_alone_and_a_dispute_waits_for_it_where_one_exists() {
        let mut check = Check::default();
        assert_eq!(
            check.vote(1, &Party::Referee, &r(5.0)),
            Vote::Decided { faulty: vec![] }
        );
        // Two colluding credentials against one honest one: the referee, not the count, decides.
        let mut check = Check::default();
        check.vote(1, &named("mallory"), &r(9.0));
        check.vote(2, &named("alice"), &r(5.0));
        assert!(!check.wants(&named("eve"), true), "a dispute waits for the referee");
        assert!(
            check.wants(&named("eve"), false),
            "without one, a third credential may settle it"
        );
        assert!(check.wants(&Party::Referee, true));
        assert_eq!(
            check.vote(3, &Party::Referee, &r(5.0)),
            Vote::Decided {
                faulty: vec![(1, r(9.0))]
            }
        );
        // A referee contradicting both sides proves both wrong.
        let mut check = Check::default();
        check.vote(1, &named("a"), &r(1.0));
        check.vote(2, &Party::Anonymous, &r(2.0));
        assert_eq!(
            check.vote(3, &Party::Referee, &r(3.0)),
            Vote::Decided {
                faulty: vec![(1, r(1.0)), (2, r(2.0))]
            }
        );
    }

    #[test]
    fn without_a_referee_a_third_credential_settles_a_dispute_or_finds_it_irreproducible() {
        let mut check = Check::default();
        check.vote(1, &named("a"), &r(6.0));
        assert_eq!(check.vote(2, &named("b"), &r(7.0)), Vote::Disputed { new: true });
        assert_eq!(check.vote(1, &named("a"), &r(6.0)), Vote::Disputed { new: false });
        assert_eq!(
            check.vote(3, &named("c"), &r(6.0)),
            Vote::Decided {
                faulty: vec![(2, r(7.0))]
            }
        );
        let mut check = Check::default();
        check.vote(1, &named("a"), &r(1.0));
        check.vote(2, &named("b"), &r(2.0));
        assert_eq!(
            check.vote(3, &named("c"), &r(3.0)),
            Vote::Irreproducible(vec![1.0, 2.0, 3.0])
        );
        assert!(irreproducible(&[1.0, 2.0, 3.0]).contains("not reproducible"));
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
        // A larger fraction samples a superset.
        assert!(jobs.iter().filter(|j| sampled(j, 0.25)).all(|j| sampled(j, 0.5)));
    }

    #[test]
    fn evidence_names_the_episode_both_results_and_who_decided() {
        let job = EpisodeJob {
            policy: Arc::new(PolicyCode::new(vec![1, 2, 3])),
            seed: 42,
            descriptor_indices: vec![],
        };
        let text = evidence(&job, &r(7.0), &r(6.0), &Party::Referee);
        assert!(
            text.contains("seed 42") && text.contains("returned 7 in 3 steps, a trusted referee 6 in 3"),
            "{text}"
        );
    }
}
