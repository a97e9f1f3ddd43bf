//! `history.csv`: one line per generation (budget, episodes, best mean, front size, timings).

use serde::{Deserialize, Serialize};

use super::{OutputError, RunDir};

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

/// Writes `history.csv`.
pub fn write(dir: &RunDir, rows: &[HistoryRow]) -> Result<(), OutputError> {
    dir.write("history.csv", render(rows).as_bytes())
}

/// The text of `history.csv`.
pub fn render(rows: &[HistoryRow]) -> String {
    let mut csv = String::from(
        "generation,budget,episodes,total_episodes,steps,best_mean,best_complexity,best_evaluations,population_mean,front_size,min_complexity,wall_seconds\n",
    );
    for r in rows {
        csv.push_str(&format!(
            "{},{},{},{},{},{},{},{},{},{},{},{:.6}\n",
            r.generation,
            r.budget,
            r.episodes,
            r.total_episodes,
            r.steps,
            r.best_mean,
            r.best_complexity,
            r.best_evaluations,
            r.population_mean,
            r.front_size,
            r.min_complexity,
            r.wall_seconds
        ));
    }
    csv
}
