//! Reporting a run while it goes: a progress bar (generation, episodes/s, best mean, front size, ETA) when
//! stdout is a terminal, one plain line per generation otherwise, or nothing (tests, benchmarks).

use std::io::{IsTerminal, Write};
use std::time::Duration;

use crate::console::outln;
use indicatif::{ProgressBar, ProgressStyle};

/// Facts known when a run (or a resumed session) starts.
#[derive(Clone, Debug, PartialEq)]
pub struct RunStart {
    /// The environment id.
    pub env: String,
    /// Generations after the initial one.
    pub generations: u32,
    /// The first generation this session runs.
    pub first_generation: u32,
    /// Episodes the whole training plans to simulate.
    pub planned_episodes: u64,
    /// Episodes already simulated (non-zero when resuming).
    pub done_episodes: u64,
    /// The evaluator, e.g. `2 threads`.
    pub evaluator: String,
}

/// What a finished generation reports.
#[derive(Clone, Debug, PartialEq)]
pub struct GenerationReport {
    /// The generation just completed.
    pub generation: u32,
    /// Generations after the initial one.
    pub generations: u32,
    /// Training episodes so far.
    pub episodes: u64,
    /// Episodes the whole training plans to simulate.
    pub planned_episodes: u64,
    /// Training episodes per second in this session.
    pub episodes_per_second: f64,
    /// Environment steps per second in this session.
    pub steps_per_second: f64,
    /// Best mean return among the survivors.
    pub best_mean: f64,
    /// Complexity of that policy.
    pub best_complexity: u32,
    /// Size of the survivors' Pareto front.
    pub front_size: usize,
    /// Training episodes per second in this generation alone.
    pub generation_episodes_per_second: f64,
    /// The evaluator's live figures ([`crate::evaluator::Evaluator::live_status`]), e.g. connected workers.
    pub evaluator_status: Option<String>,
    /// Mean of the survivors' mean returns.
    pub population_mean: f64,
    /// Complexity of the policy the run's `pick` rule would choose from the survivors now (the same rule that
    /// chooses the returned policy after the last generation, on training means; no test episodes).
    pub pick_complexity: u32,
    /// The busy share of the evaluator's slots during this generation, in [0, 1], when the evaluator knows it
    /// ([`crate::evaluator::Evaluator::occupancy`]).
    pub utilisation: Option<f64>,
}

/// Builds the entries of a generation's front (simplification and formulas), on the thread that calls it: the
/// engine only clones the front's members into it, so the formulas never delay a generation.
#[derive(Clone)]
pub struct FrontBuilder(pub std::sync::Arc<dyn Fn() -> Vec<crate::output::front::FrontEntry> + Send + Sync>);

impl std::fmt::Debug for FrontBuilder {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("FrontBuilder")
    }
}

/// What a finished generation shows beyond its [`GenerationReport`], for the live page ([`crate::web`]): only
/// built when a [`Progress`] asks for it ([`Progress::wants_detail`]).
#[derive(Clone, Debug)]
pub struct GenerationDetail {
    /// The generation just completed.
    pub generation: u32,
    /// The bandit's budget of this generation (UCB rounds T).
    pub budget: u32,
    /// Episodes each evaluated policy got in this generation, as (policy id, episodes), in pool order.
    pub spread: Vec<(u64, u64)>,
    /// Mean of the members' mean returns.
    pub population_mean: f64,
    /// The policy the run would return now ([`crate::pick`] over the members), if one can be picked.
    pub pick: Option<u64>,
    /// The members' Pareto front, each distinct policy once, as `front.json` lists it (built when called).
    pub front: FrontBuilder,
    /// The entry of the pick when the front does not list it (the pick's evaluation floor can choose a
    /// dominated member); empty when it does, or there is no pick.
    pub pick_off_front: FrontBuilder,
}

/// A callback run on the file writer's thread once a checkpoint is on disk.
pub type Written = Box<dyn FnOnce() + Send>;

/// Receives the engine's progress events. A progress that wraps another (the stop-after and TensorBoard wrappers)
/// must forward every method, the defaulted ones included, or the wrapped one never sees them.
pub trait Progress {
    /// The run (or session) starts.
    fn start(&mut self, start: &RunStart);
    /// A generation completed (and was checkpointed).
    fn generation(&mut self, report: &GenerationReport);
    /// A free-form status line (e.g. "testing the chosen policy").
    fn message(&mut self, text: &str);
    /// The run ended (finished or stopped).
    fn finish(&mut self);
    /// Whether [`Progress::detail`] should be called (default: no, and the engine builds none).
    fn wants_detail(&self) -> bool {
        false
    }
    /// A completed generation's detail, just before its [`Progress::generation`] (only if wanted).
    fn detail(&mut self, _detail: &GenerationDetail) {}
    /// A callback to run once the checkpoint of `generation` is on disk (a checkpoint replaced by a newer one
    /// before it was written never runs its callback). Default: none.
    fn checkpoint_written(&mut self, _generation: u32) -> Option<Written> {
        None
    }
}

/// Reports nothing.
#[derive(Debug, Default)]
pub struct Silent;

impl Progress for Silent {
    fn start(&mut self, _: &RunStart) {}
    fn generation(&mut self, _: &GenerationReport) {}
    fn message(&mut self, _: &str) {}
    fn finish(&mut self) {}
}

/// One line per generation on stdout (for logs and pipes).
#[derive(Debug, Default)]
pub struct LogLines;

impl Progress for LogLines {
    fn start(&mut self, s: &RunStart) {
        outln!(
            "training {} for {} generations from generation {} ({} planned episodes, {})",
            s.env,
            s.generations,
            s.first_generation,
            s.planned_episodes,
            s.evaluator
        );
    }

    fn generation(&mut self, r: &GenerationReport) {
        outln!("{}", line(r));
        let _ = std::io::stdout().flush();
    }

    fn message(&mut self, text: &str) {
        outln!("{text}");
    }

    fn finish(&mut self) {}
}

/// `gprl train --quiet`: [`LogLines`] without the line per generation.
#[derive(Debug, Default)]
pub struct Quiet;

impl Progress for Quiet {
    fn start(&mut self, s: &RunStart) {
        LogLines.start(s);
    }

    fn generation(&mut self, _: &GenerationReport) {}

    fn message(&mut self, text: &str) {
        LogLines.message(text);
    }

    fn finish(&mut self) {}
}

/// The one-line summary of a generation.
fn line(r: &GenerationReport) -> String {
    format!(
        "gen {}/{}{}  episodes {}  {:.0} ep/s  {:.2e} steps/s  best {:.2} (complexity {})  front {}{}",
        r.generation,
        r.generations,
        eta(r).map_or_else(String::new, |t| format!(" (ETA {t})")),
        r.episodes,
        r.episodes_per_second,
        r.steps_per_second,
        r.best_mean,
        r.best_complexity,
        r.front_size,
        status_suffix(r)
    )
}

/// The time left at this session's rate, as `m:ss` or `h:mm:ss` (none before a rate is known or after the
/// last generation).
fn eta(r: &GenerationReport) -> Option<String> {
    if r.generation >= r.generations || r.episodes_per_second.is_nan() || r.episodes_per_second <= 0.0 {
        return None;
    }
    let left = r.planned_episodes.saturating_sub(r.episodes) as f64 / r.episodes_per_second;
    let s = left.round() as u64;
    let (h, m, sec) = (s / 3600, (s % 3600) / 60, s % 60);
    Some(if h > 0 {
        format!("{h}:{m:02}:{sec:02}")
    } else {
        format!("{m}:{sec:02}")
    })
}

/// `  [3 workers (2 remote), 24 slots; 5120 ep/s this gen]` when the evaluator has live figures, else empty.
fn status_suffix(r: &GenerationReport) -> String {
    match &r.evaluator_status {
        Some(status) => format!("  [{status}; {:.0} ep/s this gen]", r.generation_episodes_per_second),
        None => String::new(),
    }
}

/// An indicatif progress bar over the planned episodes (later generations cost more, so episodes give a
/// truer ETA than generations).
pub struct Bar {
    /// The bar, once started.
    bar: Option<ProgressBar>,
}

impl Bar {
    /// A bar that appears when the run starts.
    pub fn new() -> Bar {
        Bar { bar: None }
    }
}

impl Default for Bar {
    fn default() -> Bar {
        Bar::new()
    }
}

impl Progress for Bar {
    fn start(&mut self, s: &RunStart) {
        let bar = ProgressBar::new(s.planned_episodes);
        let style = ProgressStyle::with_template(
            "{spinner} {elapsed_precise} [{bar:30}] {percent:>3}% ETA {eta_precise}  {msg}",
        )
        .unwrap_or_else(|_| ProgressStyle::default_bar())
        .progress_chars("=> ");
        bar.set_style(style);
        bar.set_position(s.done_episodes);
        bar.set_message(format!(
            "{}: gen {}/{} ({})",
            s.env, s.first_generation, s.generations, s.evaluator
        ));
        bar.enable_steady_tick(Duration::from_millis(200));
        self.bar = Some(bar);
    }

    fn generation(&mut self, r: &GenerationReport) {
        if let Some(bar) = &self.bar {
            bar.set_position(r.episodes.min(r.planned_episodes));
            bar.set_message(format!(
                "gen {}/{}  {:.0} ep/s  best {:.2} (c {})  front {}{}",
                r.generation,
                r.generations,
                r.episodes_per_second,
                r.best_mean,
                r.best_complexity,
                r.front_size,
                status_suffix(r)
            ));
        }
    }

    fn message(&mut self, text: &str) {
        match &self.bar {
            Some(bar) => bar.println(text),
            None => outln!("{text}"),
        }
    }

    fn finish(&mut self) {
        if let Some(bar) = self.bar.take() {
            bar.finish_and_clear();
        }
    }
}

/// A bar when stdout is a terminal, plain lines otherwise.
pub fn for_stdout() -> Box<dyn Progress> {
    if std::io::stdout().is_terminal() {
        Box::new(Bar::new())
    } else {
        Box::new(LogLines)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn report(status: Option<&str>) -> GenerationReport {
        GenerationReport {
            generation: 3,
            generations: 6,
            episodes: 1200,
            planned_episodes: 5000,
            episodes_per_second: 900.0,
            steps_per_second: 1.5e5,
            best_mean: 500.0,
            best_complexity: 4,
            front_size: 2,
            generation_episodes_per_second: 1234.4,
            evaluator_status: status.map(str::to_string),
            population_mean: 250.0,
            pick_complexity: 3,
            utilisation: None,
        }
    }

    #[test]
    fn the_line_names_live_evaluator_figures_only_when_there_are_some() {
        let plain = line(&report(None));
        assert!(plain.ends_with("front 2"), "{plain}");
        // 3800 episodes left at 900 ep/s.
        assert!(plain.starts_with("gen 3/6 (ETA 0:04)  episodes 1200"), "{plain}");
        let mut last = report(None);
        last.generation = 6;
        assert!(line(&last).starts_with("gen 6/6  episodes"), "no ETA at the end");
        let live = line(&report(Some("3 workers (2 remote), 5 slots")));
        assert!(
            live.ends_with("front 2  [3 workers (2 remote), 5 slots; 1234 ep/s this gen]"),
            "{live}"
        );
    }
}
