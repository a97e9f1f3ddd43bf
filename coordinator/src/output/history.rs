//! `history.csv`: one line per generation (budget, episodes, best mean, front size, timings).

use gprl_engine::history::HistoryRow;

/// The text of `history.csv`.
pub(crate) fn render(rows: &[HistoryRow]) -> String {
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
