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

use std::collections::VecDeque;

use gprl_core::episode::EpisodeResult;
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
}

impl Default for UcbConfig {
    fn default() -> UcbConfig {
        UcbConfig {
            c: std::f64::consts::SQRT_2,
            k: 16,
            lag: 0,
        }
    }
}

/// Running statistics of a policy's returns (Welford's algorithm, so the variance stays accurate).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ReturnStats {
    /// Number of returns recorded.
    pub n: u64,
    /// Their mean (0 when `n == 0`).
    pub mean: f64,
    /// Sum of squared deviations from the mean.
    pub m2: f64,
}

impl ReturnStats {
    /// Records one return.
    pub fn push(&mut self, x: f64) {
        self.n += 1;
        let delta = x - self.mean;
        self.mean += delta / self.n as f64;
        self.m2 += delta * (x - self.mean);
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
    let log = (f64::from(budget) + n_start as f64 + 1.0).ln();
    stats.mean + c * (log / stats.n as f64).sqrt()
}

/// The UCB value of an arm with `pending` episodes in flight (virtual visits): they count in n, not in the
/// mean; an arm whose only episodes are in flight waits for its first result (−∞). With `pending == 0` this is
/// [`ucb_value`].
pub fn ucb_value_pending(stats: &ReturnStats, pending: u64, n_start: u64, budget: u32, c: f64) -> f64 {
    match (stats.n, pending) {
        (0, 0) => f64::INFINITY,
        (0, _) => f64::NEG_INFINITY,
        (n, p) => {
            let log = (f64::from(budget) + n_start as f64 + 1.0).ln();
            stats.mean + c * (log / (n + p) as f64).sqrt()
        }
    }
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
    /// The index of this arm's next episode: committed plus in flight, so two in-flight episodes of one
    /// policy never share a seed.
    pub fn next_episode(&self) -> u64 {
        self.stats.n + self.pending
    }
}

/// Indices of the `k` arms with the highest UCB value (ties: lower id first), best first. Returns all
/// arms when there are fewer than `k`.
pub fn choose(arms: &[Arm], k: usize, budget: u32, c: f64) -> Vec<usize> {
    let values: Vec<f64> = arms
        .iter()
        .map(|a| ucb_value_pending(&a.stats, a.pending, a.n_start, budget, c))
        .collect();
    let mut order: Vec<usize> = (0..arms.len()).collect();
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

/// What one generation's evaluation spent.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct GenerationSpend {
    /// Episodes simulated.
    pub episodes: u64,
    /// Batches sent to the evaluator.
    pub batches: u64,
    /// Steps those episodes took.
    pub steps: u64,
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
    mut submit: impl FnMut(&[Arm], &[usize]) -> Result<T, E>,
    mut wait: impl FnMut(T) -> Result<Vec<EpisodeResult>, E>,
    mut observe: impl FnMut(usize, &EpisodeResult),
) -> Result<GenerationSpend, E> {
    let mut spend = GenerationSpend::default();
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
    let mut commit = |arms: &mut [Arm], (picked, handle): (Vec<usize>, T), spend: &mut GenerationSpend| {
        let results = wait(handle)?;
        assert_eq!(results.len(), picked.len(), "wait must return one result per arm");
        for (&i, r) in picked.iter().zip(&results) {
            arms[i].pending -= 1;
            arms[i].stats.push(r.episode_return);
            spend.steps += r.steps;
            observe(i, r);
        }
        spend.episodes += picked.len() as u64;
        spend.batches += 1;
        Ok(())
    };
    let fresh: Vec<usize> = (0..arms.len()).filter(|&i| arms[i].stats.n == 0).collect();
    if !fresh.is_empty() {
        send(arms, fresh, &mut in_flight)?;
    }
    for _ in 0..budget {
        while in_flight.len() > lag {
            let oldest = in_flight.pop_front().expect("more than lag ≥ 0 rounds in flight");
            commit(arms, oldest, &mut spend)?;
        }
        let picked = choose(arms, cfg.k, budget, cfg.c);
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
}
