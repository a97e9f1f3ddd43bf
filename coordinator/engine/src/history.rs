//! The run's history: one row per completed generation, kept in the checkpoint (the coordinator writes it as
//! `history.csv`).

use serde::{Deserialize, Serialize};

/// What one generation did.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct HistoryRow {
    /// Generation (0 = the initial population).
    pub generation: u32,
    /// UCB rounds T of this generation.
    pub budget: u32,
    /// Episodes simulated in this generation.
    pub episodes: u64,
    /// Episodes simulated since the start of the run.
    pub total_episodes: u64,
    /// Environment steps simulated in this generation.
    pub steps: u64,
    /// Best mean return among the survivors.
    pub best_mean: f64,
    /// Complexity of that best policy.
    pub best_complexity: u32,
    /// Evaluations of that best policy.
    pub best_evaluations: u64,
    /// Mean of the survivors' mean returns.
    pub population_mean: f64,
    /// Size of the survivors' Pareto front.
    pub front_size: usize,
    /// Lowest complexity among the survivors.
    pub min_complexity: u32,
    /// Wall-clock seconds the generation took.
    pub wall_seconds: f64,
}
