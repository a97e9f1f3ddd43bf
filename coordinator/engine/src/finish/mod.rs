//! The final phase of a run with validation on ([`crate::finish::validate`]), between the last generation and the test:
//!
//! 1. the finalists are the final population's first Pareto front (training mean vs complexity), or with
//!    `[validation] population` all its members, by id; with a `[budget]`, those of them that fit in what the
//!    training left, taken in the pick's order on training means;
//! 2. each plays the validation episodes (common seeds, [`crate::finish::validate::validate`]);
//! 3. with tuning on ([`crate::tune`]), the `members` finalists the pick would choose first — the pick's choice,
//!    then its choice among the rest, and so on, skipping policies without constants — have their constants
//!    tuned; each tuned policy that changed joins the finalists as a new policy (the next ids of the run) with
//!    its original's complexity, and plays the same validation episodes, so the pick compares like with like;
//! 4. the pick ([`crate::finish::pick`]) chooses among the finalists on their validation means (every finalist has the
//!    same number of validation episodes, so `min_evaluations` keeps them all).
//!
//! Tuning the pick's likely choices first spends the episodes where they change the returned policy; a tuned
//! policy that validates worse than its original simply loses the pick.
//!
//! Everything here is a pure function of the final population, the configuration and the run seed, simulated
//! through the caller's `simulate` (the engine's evaluator): a run stopped during this phase is resumed from the
//! last generation's checkpoint and repeats it exactly, so its result is that of a run that never stopped.

pub mod pick;
pub(crate) mod validate;

use crate::config::RunConfig;
use crate::eval::Spend;
use crate::eval::ucb::ReturnStats;
use crate::eval::{EpisodeJob, EpisodeResult};
use crate::genome::{Genome, Shape};
use crate::population::{Individual, objectives};
use crate::search::select;
use crate::tune;
use pick::{Candidate, PickError};

/// What the final phase decided.
#[derive(Clone, Debug)]
pub struct Finalists<G> {
    /// The validated policies: the training front by id, then the tuned policies by id.
    pub members: Vec<Individual<G>>,
    /// Their validation statistics, aligned with `members`.
    pub validation: Vec<ReturnStats>,
    /// For each tuned policy, its id and its original's id.
    pub tuned_from: Vec<(u64, u64)>,
    /// Index (into `members`) of the chosen policy.
    pub chosen: usize,
    /// What the validation spent (the front's and the tuned policies').
    pub validation_spend: Spend,
    /// What the tuning spent.
    pub tuning_spend: Spend,
}

/// The pick's candidates: `members` with their validation means.
fn candidates<G>(members: &[Individual<G>], validation: &[ReturnStats]) -> Vec<Candidate> {
    members
        .iter()
        .zip(validation)
        .map(|(m, v)| Candidate {
            id: m.id,
            // A policy with a rejected validation return has no mean to compare: it never qualifies.
            mean: if v.is_valid() { v.mean } else { f64::NAN },
            evaluations: v.episodes(),
            complexity: m.complexity,
        })
        .collect()
}

/// The policies of `front` (indices into `members`) that a final phase limited to `allowance` episodes
/// validates: in the pick's order on the training means, each while the distinct programs taken so far, at
/// `validation.episodes` each, fit in what the allowance leaves beside the tuning's most (its episodes and the
/// validation of the policies it makes). The rest of the front is not validated and cannot be picked.
fn within_allowance<G>(members: &[Individual<G>], front: Vec<usize>, cfg: &RunConfig, allowance: u64) -> Vec<usize> {
    let episodes = cfg.validation.episodes;
    let tuning = if cfg.tuning.is_off() {
        0
    } else {
        cfg.tuning
            .max_episodes()
            .saturating_add(episodes.saturating_mul(cfg.tuning.members as u64))
    };
    let for_front = allowance.saturating_sub(tuning);
    let training: Vec<Candidate> = front.iter().map(|&i| members[i].candidate()).collect();
    let mut programs = std::collections::HashSet::new();
    let mut kept = Vec::new();
    for k in pick::pick_order(&training, &cfg.pick) {
        let i = front[k];
        let code = members[i].code.hash();
        // A program already taken is validated once for all its copies, so a copy costs nothing.
        if !programs.contains(code) {
            if (programs.len() as u64 + 1).saturating_mul(episodes) > for_front {
                break;
            }
            programs.insert(code);
        }
        kept.push(i);
    }
    kept
}

/// Runs the final phase (module doc) over the search's `members` for `cfg` (validation on), compiling for
/// `shape`; tuned policies get ids from `next_id` on. With an `allowance` (what a `[budget]` has left after
/// the training), only the front's policies that fit in it are validated ([`within_allowance`]).
pub(crate) fn choose<G: Genome, E: From<PickError>>(
    members: &[Individual<G>],
    cfg: &RunConfig,
    shape: &Shape,
    next_id: u64,
    allowance: Option<u64>,
    simulate: &mut dyn FnMut(Vec<EpisodeJob>) -> Result<Vec<EpisodeResult>, E>,
) -> Result<Finalists<G>, E> {
    let mut front: Vec<usize> = if cfg.validation.population {
        (0..members.len()).collect()
    } else {
        select::first_front(&objectives(members))
    };
    let episodes = cfg.validation.episodes;
    if let Some(left) = allowance {
        front = within_allowance(members, front, cfg, left);
    }
    front.sort_by_key(|&i| members[i].id);
    let mut finalists: Vec<Individual<G>> = front.iter().map(|&i| members[i].clone()).collect();
    let codes: Vec<_> = finalists.iter().map(|m| m.code.clone()).collect();
    let (mut validation, mut validation_spend) = validate::validate(&codes, episodes, cfg.seed, simulate)?;
    let mut tuned_from = Vec::new();
    let mut tuning_spend = Spend::default();
    if !cfg.tuning.is_off() {
        // The pick's order on the validation means: its choice, then its choice among the rest, ...
        let targets: Vec<usize> = pick::pick_order(&candidates(&finalists, &validation), &cfg.pick)
            .into_iter()
            .filter(|&i| !finalists[i].genome.constants().is_empty())
            .take(cfg.tuning.members)
            .collect();
        let genomes: Vec<&G> = targets.iter().map(|&i| &finalists[i].genome).collect();
        let (tuned, spend) = tune::tune(&genomes, shape, &cfg.tuning, cfg.seed, 0, simulate)?;
        tuning_spend = spend;
        let mut id = next_id;
        let mut new = Vec::new();
        for t in tuned {
            // The tuner compiled every genome it accepted; one that did not would simply not join.
            let Ok(mut m) = Individual::new(id, t.genome, shape) else {
                continue;
            };
            m.stats = t.stats;
            tuned_from.push((id, finalists[targets[t.origin]].id));
            new.push(m);
            id += 1;
        }
        let codes: Vec<_> = new.iter().map(|m| m.code.clone()).collect();
        let (stats, spend) = validate::validate(&codes, episodes, cfg.seed, simulate)?;
        validation_spend.add(spend);
        finalists.extend(new);
        validation.extend(stats);
    }
    let chosen = pick::pick(&candidates(&finalists, &validation), &cfg.pick)?;
    Ok(Finalists {
        members: finalists,
        validation,
        tuned_from,
        chosen,
        validation_spend,
        tuning_spend,
    })
}
