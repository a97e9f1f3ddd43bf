//! Validation of the final front: before the pick, every policy on the final population's first Pareto front
//! (training mean vs complexity) plays `[validation] episodes` fresh episodes, and the pick ([`crate::finish::pick`])
//! compares those means instead of the training means.
//!
//! Why: the search keeps the policies whose training means are highest, among thousands of near-identical
//! variants evaluated on a few dozen episodes each, so the front holds the luckiest of them (the winner's curse
//! of noisy selection). A mean over episodes that played no part in selection is unbiased.
//!
//! The episodes are common random numbers: validation episode `i` has the seed
//! [`seeds::validation_seed`]`(run seed, i)` for every policy, a stream disjoint from the training, tuning and
//! test streams. So two policies are compared on the very same initial states, and the noise of the comparison
//! is that of the paired difference of their returns, which is far below the standard error of either mean
//! when both policies are decent (the initial state explains most of an episode's return). Policies with the
//! same bytecode give the same episodes, so each distinct bytecode is simulated once.
//!
//! How many episodes: the tolerance rule keeps the simplest policy within `tolerance · |best|` of the best
//! validation mean, so the validation means must be trusted to well under that. With `V` episodes the standard
//! error of a mean is `σ / √V` (`σ` the standard deviation of one policy's returns); at the default, 500, it is
//! 4.5 % of `σ`. Measured on the chosen policies of the classic-control presets (docs/results.md): Acrobot σ =
//! 12–18, standard error 0.55–0.8 against a tolerance of about 1.5; MountainCarContinuous σ = 0.07–12, at most 0.53
//! against 2; CartPole σ = 49, 2.2 against 9.7. Pendulum is the exception: σ = 94–107, so a mean's standard
//! error (4.2–4.8) is above its tolerance (about 3.1); there the common seeds carry the comparison (the paired
//! difference of two policies removes the initial states' share of σ), and `episodes = 2000` halves the error
//! for about 4 % of the preset's training episodes (a front of 6–8 policies). `episodes = 0` turns validation off: the pick is then on
//! the training means, as in the paper.

use std::sync::Arc;

use serde::{Deserialize, Serialize};

use crate::eval::ucb::ReturnStats;
use crate::eval::{EpisodeJob, EpisodeResult, PolicyCode, Spend};
use crate::invalid::Invalid;
use crate::seeds;

/// Most validation episodes per policy: far past what any tolerance needs, small enough that a typo cannot
/// queue billions of jobs.
pub(crate) const MAX_VALIDATION_EPISODES: u64 = 100_000;

/// Validation jobs per evaluator batch (the stop flag is checked between batches).
pub(crate) const VALIDATION_BATCH: usize = 1000;

/// The episodes per policy when validation is on and the file does not say: see the module doc.
pub(crate) const DEFAULT_VALIDATION_EPISODES: u64 = 500;

/// The `[validation]` section. Absent, validation is off; present, `episodes` is
/// [`DEFAULT_VALIDATION_EPISODES`] unless it says otherwise.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ValidationConfig {
    /// Validation episodes per front policy (0: off, the pick uses the training means).
    #[serde(default = "default_episodes")]
    pub episodes: u64,
    /// Validate every member of the final population, not only its first Pareto front: a simple policy whose
    /// training mean is lucky dominates the better ones of equal training mean, which then never reach the
    /// pick (CartPole-v1's 500s at small budgets, docs/results.md). With a `[budget]`, the members are taken
    /// in the pick's order as far as the budget allows, as the front's are.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub population: bool,
}

/// [`DEFAULT_VALIDATION_EPISODES`] (the value of a `[validation]` section that does not name `episodes`).
fn default_episodes() -> u64 {
    DEFAULT_VALIDATION_EPISODES
}

impl ValidationConfig {
    /// Whether validation is off (then the configuration file leaves the section out, as before it existed).
    pub fn is_off(&self) -> bool {
        self.episodes == 0
    }

    /// Checks the section; the error names the key.
    pub(crate) fn validate(&self) -> Result<(), Invalid> {
        if self.episodes > MAX_VALIDATION_EPISODES {
            return Err(Invalid::from((
                "validation.episodes",
                self.episodes.to_string(),
                format!("must be at most {MAX_VALIDATION_EPISODES} (0 turns validation off)"),
            )));
        }
        Ok(())
    }
}

/// The validation statistics of each of `codes` over `episodes` episodes of the run `run_seed` (the same seeds
/// for every policy, see the module doc), through `simulate` in batches of at most [`VALIDATION_BATCH`] jobs.
/// Codes with equal hashes are simulated once and share their statistics. `simulate` returns one result per
/// job, in job order (the engine's evaluator wrapper checks it).
pub(crate) fn validate<E>(
    codes: &[Arc<PolicyCode>],
    episodes: u64,
    run_seed: u64,
    simulate: &mut dyn FnMut(Vec<EpisodeJob>) -> Result<Vec<EpisodeResult>, E>,
) -> Result<(Vec<ReturnStats>, Spend), E> {
    // The distinct programs, in first-seen order.
    let mut distinct: Vec<usize> = Vec::new();
    let mut of: Vec<usize> = Vec::with_capacity(codes.len());
    for (i, c) in codes.iter().enumerate() {
        match distinct.iter().position(|&d| codes[d].hash() == c.hash()) {
            Some(k) => of.push(k),
            None => {
                of.push(distinct.len());
                distinct.push(i);
            }
        }
    }
    let mut stats = vec![ReturnStats::default(); distinct.len()];
    let mut spend = Spend::default();
    let jobs: Vec<(usize, u64)> = (0..distinct.len())
        .flat_map(|k| (0..episodes).map(move |e| (k, e)))
        .collect();
    for chunk in jobs.chunks(VALIDATION_BATCH) {
        let batch = chunk
            .iter()
            .map(|&(k, e)| EpisodeJob {
                policy: codes[distinct[k]].clone(),
                seed: seeds::validation_seed(run_seed, e),
                descriptor_indices: Vec::new(),
            })
            .collect();
        let results = simulate(batch)?;
        spend.batches += 1;
        for (&(k, _), r) in chunk.iter().zip(&results) {
            stats[k].push(r.episode_return);
            spend.episodes += 1;
            spend.steps = spend.steps.saturating_add(r.steps);
        }
    }
    Ok((of.into_iter().map(|k| stats[k]).collect(), spend))
}
