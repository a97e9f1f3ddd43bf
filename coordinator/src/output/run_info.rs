//! `run.json`: what the whole run spent (episodes, steps, wall time) and on what.

use serde::{Deserialize, Serialize};

/// The contents of `run.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RunInfo {
    /// The environment id.
    pub env: String,
    /// The run seed.
    pub seed: u64,
    /// Generations run (after the initial one).
    pub generations: u32,
    /// Episodes of the whole run (training and test).
    pub episodes: u64,
    /// Environment steps of the whole run (training and test).
    pub steps: u64,
    /// Wall-clock seconds of the whole run, summed over resumed sessions.
    pub wall_seconds: f64,
    /// Training episodes.
    pub train_episodes: u64,
    /// Training steps.
    pub train_steps: u64,
    /// Wall-clock seconds of training.
    pub train_wall_seconds: f64,
    /// Test episodes of the chosen policy.
    pub test_episodes: u64,
    /// Test steps of the chosen policy.
    pub test_steps: u64,
    /// Batches sent to the evaluator during training.
    pub batches: u64,
    /// Training steps per wall-clock second.
    pub steps_per_second: f64,
    /// Training episodes per wall-clock second.
    pub episodes_per_second: f64,
    /// The evaluator of the last session, e.g. `2 threads`.
    pub evaluator: String,
    /// Number of sessions (1 + resumes).
    pub sessions: u32,
    /// Training policies dropped because a return was NaN, infinite or beyond ±1e100 (a property of the policy:
    /// see `docs/runs.md`); 0 in files written before the count existed.
    #[serde(default)]
    pub invalid_policies: u64,
    /// Episodes (training and test) whose return was rejected so; they count in `episodes` and `steps`.
    #[serde(default)]
    pub invalid_episodes: u64,
    /// Validation episodes of the final front and the tuned policies (runs with `[validation]`); they count in
    /// `episodes`.
    #[serde(default, skip_serializing_if = "gprl_engine::eval::ucb::is_zero")]
    pub validation_episodes: u64,
    /// Their steps (in `steps`).
    #[serde(default, skip_serializing_if = "gprl_engine::eval::ucb::is_zero")]
    pub validation_steps: u64,
    /// Episodes of the constant tuning (runs with `[tuning]`); they count in `episodes`.
    #[serde(default, skip_serializing_if = "gprl_engine::eval::ucb::is_zero")]
    pub tuning_episodes: u64,
    /// Their steps (in `steps`).
    #[serde(default, skip_serializing_if = "gprl_engine::eval::ucb::is_zero")]
    pub tuning_steps: u64,
    /// Offspring culled as duplicates before they were evaluated (`[evaluation] cull_duplicates`): each
    /// would have taken its first episodes.
    #[serde(default, skip_serializing_if = "gprl_engine::eval::ucb::is_zero")]
    pub culled_offspring: u64,
    /// The run's `[budget] episodes` (runs with a budget): `train_episodes + validation_episodes +
    /// tuning_episodes`, what it spent apart from the test, is at most this.
    #[serde(default, skip_serializing_if = "gprl_engine::eval::ucb::is_zero")]
    pub budget_episodes: u64,
    /// What the budget counts: training, validation and tuning episodes (runs with a budget).
    #[serde(default, skip_serializing_if = "gprl_engine::eval::ucb::is_zero")]
    pub budget_spent: u64,
    /// The last session's wall-clock limit on its training, in seconds (`gprl train --time`; sessions with one).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub time_limit_seconds: Option<f64>,
    /// The generations the run had planned when that limit ended it at `generations` (runs it ended early).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub planned_generations: Option<u32>,
}
