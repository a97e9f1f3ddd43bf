//! Helpers shared by the coordinator's integration tests (each test file that needs one says `mod common;`).

use gprl_coordinator::embedded::EmbeddedEvaluator;
use gprl_coordinator::output::RunDir;
use gprl_coordinator::session::{self, RunSummary, StopFlag, TrainOutcome};
use gprl_core::envs;
use gprl_engine::config::RunConfig;
use gprl_engine::eval::Evaluator;
use gprl_engine::progress::{GenerationReport, Progress, RunStart, Silent};

/// Trains `cfg` to its end on `threads` embedded threads in a scratch directory named after `name` (removed
/// afterwards) and returns what it produced.
pub fn finished_run(cfg: &RunConfig, name: &str, threads: usize) -> Box<RunSummary> {
    finished_run_on(cfg, &format!("{name}-{threads}"), &EmbeddedEvaluator::new(threads))
}

/// As [`finished_run`], on the evaluator `eval`.
pub fn finished_run_on(cfg: &RunConfig, name: &str, eval: &dyn Evaluator) -> Box<RunSummary> {
    let env = envs::make(&cfg.env.id).unwrap().spec().clone();
    let dir = fresh_dir("it", name);
    let outcome = session::train(cfg, &env, eval, &dir, &StopFlag::new(), &mut Silent).unwrap();
    std::fs::remove_dir_all(&dir.path).unwrap();
    match outcome {
        TrainOutcome::Finished(summary) => summary,
        TrainOutcome::Stopped { .. } => panic!("{name}: the run stopped"),
    }
}

/// An empty run directory `gprl-{module}-{name}-{pid}` in the temporary directory: `module` keeps the test files'
/// directories apart (they run in one process), `name` a file's tests.
pub fn fresh_dir(module: &str, name: &str) -> RunDir {
    let dir = RunDir::new(std::env::temp_dir().join(format!("gprl-{module}-{name}-{}", std::process::id())));
    let _ = std::fs::remove_dir_all(&dir.path);
    dir
}

/// A progress that sets the stop flag once a given generation is reported: the run stops after that generation,
/// with its checkpoint, as on a SIGINT between generations.
pub struct StopAt {
    /// The generation.
    pub at: u32,
    /// The run's stop flag.
    pub stop: StopFlag,
}

impl Progress for StopAt {
    fn start(&mut self, _: &RunStart) {}
    fn generation(&mut self, r: &GenerationReport) {
        if r.generation == self.at {
            self.stop.stop();
        }
    }
    fn message(&mut self, _: &str) {}
    fn finish(&mut self) {}
}

/// Trains `cfg` on two embedded threads until generation `at` is committed, stops there (as on a SIGINT), then
/// resumes the run on one thread to its end, and returns what the resumed run produced (its scratch directory,
/// named after `name`, removed).
pub fn stopped_and_resumed(cfg: &RunConfig, at: u32, name: &str) -> Box<RunSummary> {
    let env = envs::make(&cfg.env.id).unwrap().spec().clone();
    let dir = fresh_dir("it", name);
    let stop = StopFlag::new();
    let mut progress = StopAt { at, stop: stop.clone() };
    let outcome = session::train(cfg, &env, &EmbeddedEvaluator::new(2), &dir, &stop, &mut progress).unwrap();
    assert_eq!(outcome, TrainOutcome::Stopped { generation: Some(at) });
    let resumed = session::resume(&dir, &EmbeddedEvaluator::new(1), &StopFlag::new(), &mut Silent).unwrap();
    std::fs::remove_dir_all(&dir.path).unwrap();
    match resumed {
        TrainOutcome::Finished(summary) => summary,
        other => panic!("{name}: expected a finished run, got {other:?}"),
    }
}
