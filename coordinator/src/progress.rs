//! Reporting a run in the terminal: a progress bar (generation, episodes/s, best mean, front size, ETA) when
//! stdout is a terminal, one plain line per generation otherwise. The events are the engine's
//! ([`gprl_engine::progress::Progress`]); warnings go to stderr.

use std::io::{IsTerminal, Write};
use std::time::Duration;

use crate::console::{errln, outln};
use gprl_engine::progress::{GenerationReport, Progress, RunStart};
use indicatif::{ProgressBar, ProgressStyle};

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

    fn warning(&mut self, text: &str) {
        errln!("gprl: {text}");
    }

    fn finish(&mut self) {}
}

/// [`LogLines`] with each generation's line as the run's status ([`crate::console::status`]), which a host
/// that redirected the console (the Python package) redraws in place: one updating line, not one per generation.
#[derive(Debug, Default)]
pub struct StatusLine;

impl Progress for StatusLine {
    fn start(&mut self, s: &RunStart) {
        LogLines.start(s);
    }

    fn generation(&mut self, r: &GenerationReport) {
        crate::console::status(format_args!("{}", line(r)));
    }

    fn message(&mut self, text: &str) {
        LogLines.message(text);
    }

    fn warning(&mut self, text: &str) {
        LogLines.warning(text);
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

    fn warning(&mut self, text: &str) {
        LogLines.warning(text);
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

    fn warning(&mut self, text: &str) {
        match &self.bar {
            Some(bar) => bar.suspend(|| errln!("gprl: {text}")),
            None => errln!("gprl: {text}"),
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
