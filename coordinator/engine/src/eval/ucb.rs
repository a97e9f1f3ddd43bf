//! The bandit-like evaluation of paper §3: every new policy gets one episode, then `T` rounds each
//! simulate the `k` policies with the highest upper confidence bound `mean + c·sqrt(ln(T + n' + 1) / n)`
//! as one batch (n = returns so far, n' = returns at the start of the generation, never-simulated = +∞).
//! A generation therefore costs (new policies) + T·k episodes; parents keep their returns.
//!
//! **Pipelined** (`[ucb] lag = L`, rounds): the forced first episodes are round 0 and the `T` UCB rounds follow
//! in one stream of batches, with up to `L + 1` rounds in flight. Round r is chosen once rounds up to
//! r − L − 1 are committed; every episode sent but not yet committed is a *virtual visit*: it counts in its
//! policy's n (the denominator above), never in its mean, so one policy is not picked round after round while
//! its results are pending (GP-BUCB's hallucinated observations; the in-flight counts of parallel MCTS). A
//! policy with no committed return but episodes in flight waits for its first result (value −∞). Results are
//! committed in round order, never in arrival order, and ties break by id, so a generation is a pure function
//! of (arms, budget, lag) whatever the evaluator's timing. `L = 0` is the paper's algorithm exactly: each round
//! is chosen after every earlier one is committed.
//!
//! **Returns that are not numbers.** This is where episode results are folded into a policy's statistics
//! ([`ReturnStats::push`]), and only returns of magnitude at most [`MAX_ABS_RETURN`] (1e100) enter them. An
//! episode is a pure function of (bytecode, environment, seed), so a NaN or infinite return (a simulation the
//! policy drove into a blow-up) is a property of the policy, the same on every worker, and so is a return beyond
//! ±1e100, which no honest reward scale reaches. Such a return is *rejected*: it is counted
//! ([`ReturnStats::rejected`]) and never added to `n`, the mean or the variance, which therefore stay finite; the
//! policy is **invalid** from then on. The bandit never chooses an invalid arm again ([`choose`]), and the engine
//! drops invalid policies before the search selects ([`crate::run`]): they are never parents, never on the
//! front, never picked, and `run.json` counts them (`invalid_policies`, `invalid_episodes`). The bound is what
//! makes "finite" hold by construction: with every accepted return within ±1e100, the mean stays within it and
//! the sum of squared deviations stays below 2⁶⁴ · (2e100)² ≈ 7e219 for any number of episodes, so no
//! statistic, sum or checkpoint value can overflow to infinity. Step counts add saturating (a worker cannot make
//! them wrap). A run in which no return is rejected is exactly the run it was before rejection existed.

use std::collections::VecDeque;

use gprl_core::episode::EpisodeResult;

use super::Spend;
use crate::invalid::Invalid;
use serde::{Deserialize, Serialize};

/// Bandit parameters.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct UcbConfig {
    /// Exploration constant c (the paper: √2; 0 gives the plain mean).
    pub c: f64,
    /// Policies simulated per round, as one parallel batch (the paper: 16).
    pub k: usize,
    /// Rounds chosen ahead of the committed results (0: the paper's sequential rounds; see the module doc and
    /// `docs/scaling.md` for sizing it to the number of workers).
    pub lag: u32,
    /// Which policies a round simulates ([`Rule`]; the paper's UCB when left out, and then not written).
    #[serde(skip_serializing_if = "Rule::is_paper")]
    pub rule: Rule,
    /// What the survival's score objective ranks a policy by ([`Survival`]; its mean when left out, and then not
    /// written).
    #[serde(skip_serializing_if = "Survival::is_paper")]
    pub survival: Survival,
    /// The unit of the rounds' confidence widths ([`Width`]; the paper's, unscaled, when left out, and then not
    /// written).
    #[serde(skip_serializing_if = "Width::is_paper")]
    pub width: Width,
}

/// The unit of the confidence width `c·sqrt(ln(T + n' + 1) / n)` with which the rounds choose their policies.
///
/// The paper's width is in the returns' own unit, so c = √2 means a few points: next to Pendulum-v1's returns,
/// which differ by hundreds between initial states, its exploration term is nearly nothing and the rounds
/// replay the highest means. `spread` measures it in standard deviations of the returns instead.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Width {
    /// The paper's: the returns' unit.
    #[default]
    Returns,
    /// Multiplied by the pooled within-policy standard deviation of the arms' committed returns,
    /// sqrt(Σ m2 / Σ (n − 1)) over the valid arms with two returns or more ([`spread`]).
    Spread,
}

impl Width {
    /// Whether this is the paper's (left out of a written configuration).
    pub fn is_paper(&self) -> bool {
        *self == Width::Returns
    }
}

/// The score a generation's survival ranks its policies by (NSGA-II's first objective, linear GP's
/// tournaments).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Survival {
    /// The mean return (the paper's text: "score").
    #[default]
    Mean,
    /// The authors' code: the UCB value at the generation's end, `mean + c·sqrt(ln(T + n' + 1) / n)`
    /// ([`ucb_value`]), so a policy with few episodes gets the benefit of the doubt.
    UpperBound,
}

impl Survival {
    /// Whether this is the paper's (left out of a written configuration).
    pub fn is_paper(&self) -> bool {
        *self == Survival::Mean
    }

    /// The score of a policy with `stats` after a generation of budget `budget` that it began with `n_start`
    /// returns.
    pub fn score(self, stats: &ReturnStats, n_start: u64, budget: u32, c: f64) -> f64 {
        match self {
            Survival::Mean => stats.mean,
            Survival::UpperBound => ucb_value(stats, n_start, budget, c),
        }
    }
}

/// How a round chooses its `k` policies.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Rule {
    /// The paper's: the highest upper confidence bounds, `mean + c·sqrt(ln(T + n' + 1) / n)`.
    #[default]
    Ucb,
    /// Aimed at survival: the policies whose place among the μ survivors is least sure. With the arms ranked by
    /// mean, the boundary `b` is the midpoint of the μ-th and (μ+1)-th means, and an arm's value is
    /// `c·sqrt(ln(T + n' + 1) / n) − |mean − b|` (its confidence width less its distance from the boundary: an
    /// arm far above or far below it needs no episode to be placed). With no more ranked arms than survivors
    /// there is no boundary, and the round is the paper's. Never-simulated and pending-only arms are valued as
    /// under UCB.
    Boundary,
    /// Half of each round by the paper's rule (the ⌈k/2⌉ highest upper bounds), the rest by
    /// [`Rule::Boundary`] among the arms not already chosen.
    Mixed,
    /// Racing for the μ survivors (successive accepts and rejects, as in LUCB): each arm has the interval
    /// `mean ∓ width`; with the arms ranked by mean, one of the μ best is *in* when its lower bound is above
    /// every upper bound outside them, and one of the rest is *out* when its upper bound is below every lower
    /// bound among them. A round plays the arms not yet settled, fewest episodes first (in flight included;
    /// ties: the higher mean, then the lower id), and fills what is left of its `k` by the paper's rule among
    /// the settled. With no more ranked arms than survivors, the round is the paper's. Meant with
    /// `width = "spread"`: in the returns' unit, nearly every arm settles after one episode.
    Race,
}

impl Rule {
    /// Whether this is the paper's rule (left out of a written configuration).
    pub fn is_paper(&self) -> bool {
        *self == Rule::Ucb
    }
}

impl UcbConfig {
    /// Checks the section's own keys; `lag` may put at most `max_lag` rounds in flight.
    pub(crate) fn validate(&self, max_lag: u32) -> Result<(), Invalid> {
        if !(self.c.is_finite() && self.c >= 0.0) {
            return Err(Invalid::new("ucb.c", &self.c, "must be a finite number ≥ 0"));
        }
        if self.k == 0 {
            return Err(Invalid::new("ucb.k", &self.k, "must be at least 1"));
        }
        if self.lag > max_lag {
            return Err(Invalid::new(
                "ucb.lag",
                &self.lag,
                format!("must be at most {max_lag} rounds"),
            ));
        }
        Ok(())
    }
}

impl Default for UcbConfig {
    fn default() -> UcbConfig {
        UcbConfig {
            c: std::f64::consts::SQRT_2,
            k: 16,
            lag: 0,
            rule: Rule::Ucb,
            survival: Survival::Mean,
            width: Width::Returns,
        }
    }
}

/// Largest magnitude of a return that enters the statistics; NaN, ±inf and anything beyond are rejected (see
/// the module doc for why 1e100: it keeps every statistic finite for any number of episodes).
pub(crate) const MAX_ABS_RETURN: f64 = 1e100;

/// Whether `x` may enter a policy's statistics: finite and within ±[`MAX_ABS_RETURN`] (false for NaN).
pub fn admissible(x: f64) -> bool {
    x.abs() <= MAX_ABS_RETURN
}

/// Running statistics of a policy's returns (Welford's algorithm, so the variance stays accurate).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ReturnStats {
    /// Number of returns recorded (admissible ones only).
    pub n: u64,
    /// Their mean (0 when `n == 0`).
    pub mean: f64,
    /// Sum of squared deviations from the mean.
    pub m2: f64,
    /// Returns rejected as not [`admissible`] (NaN, ±inf, beyond ±1e100); any makes the policy invalid. Written
    /// only when non-zero, so statistics without rejections serialise as before.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub rejected: u64,
}

/// For `skip_serializing_if`: a zero count is left out.
pub fn is_zero(n: &u64) -> bool {
    *n == 0
}

impl ReturnStats {
    /// Records one return, or counts it as rejected when it is not [`admissible`].
    pub fn push(&mut self, x: f64) {
        if !admissible(x) {
            self.rejected = self.rejected.saturating_add(1);
            return;
        }
        self.n += 1;
        let delta = x - self.mean;
        self.mean += delta / self.n as f64;
        self.m2 += delta * (x - self.mean);
    }

    /// Whether every return so far was admissible: a policy with a rejected return is invalid (module doc).
    pub fn is_valid(&self) -> bool {
        self.rejected == 0
    }

    /// Episodes recorded, admissible or not (the next episode's index, so a seed is never used twice).
    pub fn episodes(&self) -> u64 {
        self.n.saturating_add(self.rejected)
    }

    /// Population standard deviation of the returns (0 for fewer than two).
    pub fn std(&self) -> f64 {
        if self.n < 2 {
            0.0
        } else {
            (self.m2 / self.n as f64).max(0.0).sqrt()
        }
    }

    /// Statistics of a whole sample.
    pub fn of(xs: &[f64]) -> ReturnStats {
        let mut s = ReturnStats::default();
        xs.iter().for_each(|&x| s.push(x));
        s
    }
}

/// The UCB value of a policy with `stats`, `n_start` returns at the start of the generation and this
/// generation's budget `budget`: +∞ when never simulated.
pub fn ucb_value(stats: &ReturnStats, n_start: u64, budget: u32, c: f64) -> f64 {
    if stats.n == 0 {
        return f64::INFINITY;
    }
    stats.mean + confidence_width(stats.n, n_start, budget, c)
}

/// The UCB value of an arm with `pending` episodes in flight (virtual visits): they count in n, not in the
/// mean; an arm whose only episodes are in flight waits for its first result (−∞). With `pending == 0` this is
/// [`ucb_value`].
pub fn ucb_value_pending(stats: &ReturnStats, pending: u64, n_start: u64, budget: u32, c: f64) -> f64 {
    match (stats.n, pending) {
        (0, 0) => f64::INFINITY,
        (0, _) => f64::NEG_INFINITY,
        (n, p) => stats.mean + confidence_width(n + p, n_start, budget, c),
    }
}

/// The exploration term of the bandit's values, `c·sqrt(ln(T + n' + 1) / n)`, for an arm counted `n` times.
fn confidence_width(n: u64, n_start: u64, budget: u32, c: f64) -> f64 {
    let log = (f64::from(budget) + n_start as f64 + 1.0).ln();
    c * (log / n as f64).sqrt()
}

/// One policy as the bandit sees it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Arm {
    /// Policy id, the tie-break (lower first).
    pub id: u64,
    /// Its returns so far (committed results only).
    pub stats: ReturnStats,
    /// Its number of returns at the start of the generation (n').
    pub n_start: u64,
    /// Its episodes sent but not yet committed (always 0 with lag 0 when a round is chosen).
    pub pending: u64,
}

impl Arm {
    /// The index of this arm's next episode: committed (rejected ones included) plus in flight, so two
    /// episodes of one policy never share a seed.
    pub fn next_episode(&self) -> u64 {
        self.stats.episodes() + self.pending
    }
}

/// Indices of the `k` valid arms with the highest UCB value (ties: lower id first), best first. Returns all
/// valid arms when there are fewer than `k`; an invalid arm (a rejected return, see the module doc) is never
/// chosen: more of its episodes could not make it valid.
pub fn choose(arms: &[Arm], k: usize, budget: u32, c: f64) -> Vec<usize> {
    let values: Vec<f64> = arms
        .iter()
        .map(|a| ucb_value_pending(&a.stats, a.pending, a.n_start, budget, c))
        .collect();
    top_k(arms, &values, k)
}

/// The valid arms with a committed return, when there are more of them than `survivors` (else no survival cut
/// separates them).
fn ranked(arms: &[Arm], survivors: usize) -> Option<Vec<usize>> {
    let ranked: Vec<usize> = (0..arms.len())
        .filter(|&i| arms[i].stats.n > 0 && arms[i].stats.is_valid())
        .collect();
    (survivors > 0 && ranked.len() > survivors).then_some(ranked)
}

/// The order of arm indices by mean, best first (ties: the lower id first).
fn by_mean(arms: &[Arm]) -> impl Fn(&usize, &usize) -> std::cmp::Ordering + '_ {
    |&a, &b| {
        arms[b]
            .stats
            .mean
            .total_cmp(&arms[a].stats.mean)
            .then(arms[a].id.cmp(&arms[b].id))
    }
}

/// The values of [`Rule::Boundary`] for `survivors` survivors, or `None` when no more arms are ranked (have a
/// committed return) than survive: then there is no boundary to place them against.
pub fn boundary_values(arms: &[Arm], survivors: usize, budget: u32, c: f64) -> Option<Vec<f64>> {
    let mut ranked = ranked(arms, survivors)?;
    let by_mean = by_mean(arms);
    ranked.select_nth_unstable_by(survivors, &by_mean);
    let above = ranked[survivors];
    // The μ-th best is the worst of those before index `survivors`.
    let last_in = ranked[..survivors]
        .iter()
        .copied()
        .max_by(|a, b| by_mean(a, b))
        .expect("survivors ≥ 1");
    let b = 0.5 * (arms[last_in].stats.mean + arms[above].stats.mean);
    Some(
        arms.iter()
            .map(|a| match (a.stats.n, a.pending) {
                (0, 0) => f64::INFINITY,
                (0, _) => f64::NEG_INFINITY,
                (n, p) => confidence_width(n + p, a.n_start, budget, c) - (a.stats.mean - b).abs(),
            })
            .collect(),
    )
}

/// The pooled within-policy standard deviation of the valid arms' committed returns, sqrt(Σ m2 / Σ (n − 1))
/// over the arms with two returns or more ([`Width::Spread`]). Before any arm has two (a first generation's
/// first round), the population standard deviation of the arms' means stands in, and 1 (the returns' unit)
/// before two arms have one.
pub fn spread(arms: &[Arm]) -> f64 {
    let valid = || arms.iter().filter(|a| a.stats.is_valid() && a.stats.n > 0);
    let (m2, dof) = valid()
        .filter(|a| a.stats.n >= 2)
        .fold((0.0, 0u64), |(m2, dof), a| (m2 + a.stats.m2, dof + a.stats.n - 1));
    if dof > 0 {
        return (m2 / dof as f64).max(0.0).sqrt();
    }
    let means = ReturnStats::of(&valid().map(|a| a.stats.mean).collect::<Vec<f64>>());
    if means.n >= 2 { means.std() } else { 1.0 }
}

/// The `k` policies a round of `cfg.rule` simulates (see [`choose`] and [`Rule::Boundary`]), with the
/// confidence widths in `cfg.width`'s unit.
pub fn choose_by(arms: &[Arm], cfg: &UcbConfig, survivors: usize, budget: u32) -> Vec<usize> {
    let c = match cfg.width {
        // The paper's c exactly, so that the default is the run it always was.
        Width::Returns => cfg.c,
        Width::Spread => cfg.c * spread(arms),
    };
    match cfg.rule {
        Rule::Ucb => choose(arms, cfg.k, budget, c),
        Rule::Boundary => match boundary_values(arms, survivors, budget, c) {
            Some(values) => top_k(arms, &values, cfg.k),
            None => choose(arms, cfg.k, budget, c),
        },
        Rule::Race => match unsettled(arms, survivors, budget, c) {
            Some(mut open) => {
                open.truncate(cfg.k);
                filled(open, choose(arms, cfg.k, budget, c), cfg.k)
            }
            None => choose(arms, cfg.k, budget, c),
        },
        Rule::Mixed => match boundary_values(arms, survivors, budget, c) {
            Some(mut values) => {
                let picked = choose(arms, cfg.k.div_ceil(2), budget, c);
                for &i in &picked {
                    values[i] = f64::NEG_INFINITY;
                }
                filled(picked, top_k(arms, &values, cfg.k), cfg.k)
            }
            None => choose(arms, cfg.k, budget, c),
        },
    }
}

/// `picked`, then the arms of `more` not already in it, in their order, up to `k` in all.
fn filled(mut picked: Vec<usize>, more: Vec<usize>, k: usize) -> Vec<usize> {
    let rest: Vec<usize> = more.into_iter().filter(|i| !picked.contains(i)).collect();
    let room = k.saturating_sub(picked.len());
    picked.extend(rest.into_iter().take(room));
    picked
}

/// [`Rule::Race`]'s arms not yet settled, in the order a round plays them (fewest episodes first, in flight
/// included; then the higher mean, then the lower id), or `None` when no more arms are ranked than survive.
/// Never-simulated arms are unsettled with no episode; arms whose only episodes are in flight wait (as under
/// UCB), and invalid arms are never played.
pub fn unsettled(arms: &[Arm], survivors: usize, budget: u32, c: f64) -> Option<Vec<usize>> {
    let mut ranked = ranked(arms, survivors)?;
    let by_mean = by_mean(arms);
    ranked.sort_by(&by_mean);
    let width = |i: usize| confidence_width(arms[i].stats.n + arms[i].pending, arms[i].n_start, budget, c);
    let lower = |i: usize| arms[i].stats.mean - width(i);
    let upper = |i: usize| arms[i].stats.mean + width(i);
    let (top, rest) = ranked.split_at(survivors);
    let lowest_in = top.iter().map(|&i| lower(i)).fold(f64::INFINITY, f64::min);
    let highest_out = rest.iter().map(|&i| upper(i)).fold(f64::NEG_INFINITY, f64::max);
    let mut open: Vec<usize> = top
        .iter()
        .copied()
        .filter(|&i| lower(i) <= highest_out)
        .chain(rest.iter().copied().filter(|&i| upper(i) >= lowest_in))
        .collect();
    open.extend((0..arms.len()).filter(|&i| {
        let a = &arms[i];
        a.stats.n == 0 && a.pending == 0 && a.stats.is_valid()
    }));
    let count = |i: usize| arms[i].stats.n + arms[i].pending;
    open.sort_by(|&a, &b| {
        count(a)
            .cmp(&count(b))
            .then(arms[b].stats.mean.total_cmp(&arms[a].stats.mean))
            .then(arms[a].id.cmp(&arms[b].id))
    });
    Some(open)
}

/// Indices of the `k` valid arms of highest `values` (ties: lower id first), best first.
fn top_k(arms: &[Arm], values: &[f64], k: usize) -> Vec<usize> {
    let mut order: Vec<usize> = (0..arms.len()).filter(|&i| arms[i].stats.is_valid()).collect();
    let better = |&a: &usize, &b: &usize| values[b].total_cmp(&values[a]).then(arms[a].id.cmp(&arms[b].id));
    // Partition out the k best (a total order, so the set is unique), then sort only those.
    if k < order.len() {
        if k == 0 {
            return Vec::new();
        }
        order.select_nth_unstable_by(k - 1, better);
        order.truncate(k);
    }
    order.sort_by(better);
    order
}

/// Runs one generation of the bandit over `arms` (parents and offspring; `stats` are updated in place):
/// round 0 with every never-simulated arm, then `budget` rounds of the `k` best UCB values, with up to
/// `cfg.lag + 1` rounds in flight (see the module doc).
///
/// `submit(arms, indices)` starts one episode for each listed arm (each at most once per call; the episode
/// index of arm `i` is `arms[i].next_episode()`) and returns a handle; `wait(handle)` returns the whole results
/// in the same order. Handles are waited for in submission order. An error of either (e.g. an interrupted
/// evaluation) stops the generation. Every result is also handed to `observe(arm index, result)`, in the order
/// the bandit commits them, so the caller keeps what the bandit itself does not use (behaviour descriptors).
pub fn evaluate_generation<T, E>(
    arms: &mut [Arm],
    budget: u32,
    cfg: &UcbConfig,
    survivors: usize,
    submit: impl FnMut(&[Arm], &[usize]) -> Result<T, E>,
    wait: impl FnMut(T) -> Result<Vec<EpisodeResult>, E>,
    observe: impl FnMut(usize, &EpisodeResult),
) -> Result<Spend, E> {
    evaluate_generation_with(arms, 1, &[], budget, cfg, survivors, submit, wait, observe)
}

/// [`evaluate_generation`] with `first` forced episodes for every never-simulated arm instead of one
/// (MAP-Elites' three, [`crate::search::map_elites`]): rounds 0..first each hold every such arm, and are all sent
/// before the UCB rounds (what they hold does not depend on any result), followed by one round holding the
/// arms listed in `again` (MAP-Elites' cell elites re-simulated every generation; indices into `arms`, each at
/// most once, none of them never-simulated), when there are any. `first = 1` with no `again` is
/// [`evaluate_generation`]; `first = 0` forces none.
#[allow(clippy::too_many_arguments)]
pub fn evaluate_generation_with<T, E>(
    arms: &mut [Arm],
    first: u32,
    again: &[usize],
    budget: u32,
    cfg: &UcbConfig,
    survivors: usize,
    mut submit: impl FnMut(&[Arm], &[usize]) -> Result<T, E>,
    mut wait: impl FnMut(T) -> Result<Vec<EpisodeResult>, E>,
    mut observe: impl FnMut(usize, &EpisodeResult),
) -> Result<Spend, E> {
    let mut spend = Spend::default();
    for arm in arms.iter_mut() {
        arm.n_start = arm.stats.n;
        arm.pending = 0;
    }
    let lag = cfg.lag as usize;
    let mut in_flight: VecDeque<(Vec<usize>, T)> = VecDeque::new();
    let mut send = |arms: &mut [Arm], picked: Vec<usize>, in_flight: &mut VecDeque<(Vec<usize>, T)>| {
        let handle = submit(arms, &picked)?;
        for &i in &picked {
            arms[i].pending += 1;
        }
        in_flight.push_back((picked, handle));
        Ok(())
    };
    let mut commit = |arms: &mut [Arm], (picked, handle): (Vec<usize>, T), spend: &mut Spend| {
        let results = wait(handle)?;
        assert_eq!(results.len(), picked.len(), "wait must return one result per arm");
        for (&i, r) in picked.iter().zip(&results) {
            arms[i].pending -= 1;
            arms[i].stats.push(r.episode_return);
            // Saturating: a step count is a worker's number, and a sum that wraps would be a lie.
            spend.steps = spend.steps.saturating_add(r.steps);
            observe(i, r);
        }
        spend.episodes += picked.len() as u64;
        spend.batches += 1;
        Ok(())
    };
    let fresh: Vec<usize> = (0..arms.len()).filter(|&i| arms[i].stats.episodes() == 0).collect();
    if !fresh.is_empty() {
        for _ in 0..first {
            send(arms, fresh.clone(), &mut in_flight)?;
        }
    }
    let again: Vec<usize> = again.iter().copied().filter(|&i| arms[i].stats.is_valid()).collect();
    if !again.is_empty() {
        send(arms, again, &mut in_flight)?;
    }
    for _ in 0..budget {
        while in_flight.len() > lag {
            let oldest = in_flight.pop_front().expect("more than lag ≥ 0 rounds in flight");
            commit(arms, oldest, &mut spend)?;
        }
        let picked = choose_by(arms, cfg, survivors, budget);
        if picked.is_empty() {
            break;
        }
        send(arms, picked, &mut in_flight)?;
    }
    while let Some(oldest) = in_flight.pop_front() {
        commit(arms, oldest, &mut spend)?;
    }
    Ok(spend)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn welford_matches_the_two_pass_formula() {
        let xs = [3.0, 5.0, 9.0, 1.0];
        let s = ReturnStats::of(&xs);
        assert_eq!(s.n, 4);
        assert!((s.mean - 4.5).abs() < 1e-12);
        let var = xs.iter().map(|x| (x - 4.5f64).powi(2)).sum::<f64>() / 4.0;
        assert!((s.std() - var.sqrt()).abs() < 1e-12);
    }

    #[test]
    fn non_finite_and_huge_returns_are_rejected_and_the_statistics_stay_finite() {
        let mut s = ReturnStats::of(&[1.0, 3.0]);
        let before = s;
        for x in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY, 1e308, -1e101] {
            s.push(x);
        }
        assert_eq!((s.n, s.mean, s.m2), (before.n, before.mean, before.m2));
        assert_eq!((s.rejected, s.episodes()), (5, 7));
        assert!(!s.is_valid() && before.is_valid());
        // The largest admissible returns, alternating, for a long time: nothing overflows.
        let mut big = ReturnStats::default();
        for i in 0..100_000 {
            big.push(if i % 2 == 0 { MAX_ABS_RETURN } else { -MAX_ABS_RETURN });
        }
        assert!(big.is_valid() && big.mean.is_finite() && big.m2.is_finite() && big.std().is_finite());
        assert!((big.std() - MAX_ABS_RETURN).abs() / MAX_ABS_RETURN < 1e-9);
        // Without rejections the serialised form is what it always was; with them, the count is kept.
        assert_eq!(
            serde_json::to_string(&before).unwrap(),
            r#"{"n":2,"mean":2.0,"m2":2.0}"#
        );
        let back: ReturnStats = serde_json::from_str(&serde_json::to_string(&s).unwrap()).unwrap();
        assert_eq!(back, s);
    }

    #[test]
    fn an_invalid_arm_is_never_chosen() {
        let arm = |id, x: f64| {
            let stats = ReturnStats::of(&[x]);
            Arm {
                id,
                stats,
                n_start: stats.n,
                pending: 0,
            }
        };
        // The NaN arm has no admissible return (n = 0), which alone would make its value +inf.
        let arms = [arm(0, 1.0), arm(1, f64::NAN), arm(2, 2.0)];
        assert_eq!(choose(&arms, 2, 1, 1.0), vec![2, 0]);
        assert_eq!(choose(&arms, 5, 1, 1.0), vec![2, 0]);
        assert!(choose(&[arm(0, f64::INFINITY)], 1, 1, 1.0).is_empty());
    }
}
