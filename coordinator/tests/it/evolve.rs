//! The engine end to end in-process: budget accounting, determinism across thread counts, and resume
//! giving the same result as an uninterrupted run.

use crate::common;

use std::sync::atomic::{AtomicU64, Ordering};

use gprl_coordinator::embedded::EmbeddedEvaluator;
use gprl_coordinator::output::RunDir;
use gprl_coordinator::session::{self, StopFlag, TrainError, TrainOutcome};
use gprl_core::envs::{self, EnvSpec};
use gprl_engine::config::RunConfig;
use gprl_engine::eval::{EpisodeJob, EpisodeResult, EvalError, Evaluator};
use gprl_engine::progress::Silent;

use common::StopAt;

const SMALL: &str = "
seed = 11
[evolution]
mu = 16
lambda = 16
generations = 8
[ucb]
k = 4
[schedule]
last = 3
steps = [{ until = 4, budget = 2 }]
[test]
episodes = 40
";

fn small(env: &str) -> (RunConfig, EnvSpec) {
    let cfg = RunConfig::build(Some(env), Some(("small.toml", SMALL)), None).unwrap();
    (cfg, envs::make(env).unwrap().spec().clone())
}

fn fresh_dir(name: &str) -> RunDir {
    common::fresh_dir("evolve", name)
}

fn read(dir: &RunDir, name: &str) -> Vec<u8> {
    std::fs::read(dir.file(name)).unwrap_or_else(|e| panic!("{}: {e}", dir.file(name).display()))
}

/// Trains `cfg` on `env` into `dir` on `threads` embedded threads, silently and without a stop.
fn train(cfg: &RunConfig, env: &EnvSpec, threads: usize, dir: &RunDir) -> Result<TrainOutcome, TrainError> {
    let evaluator = EmbeddedEvaluator::new(threads);
    session::train(cfg, env, &evaluator, dir, &StopFlag::new(), &mut Silent)
}

/// Resumes the run in `dir` on `threads` embedded threads, silently and without a stop.
fn resume(dir: &RunDir, threads: usize) -> Result<TrainOutcome, TrainError> {
    session::resume(dir, &EmbeddedEvaluator::new(threads), &StopFlag::new(), &mut Silent)
}

fn finished(outcome: Result<TrainOutcome, TrainError>) -> Box<session::RunSummary> {
    match outcome.unwrap() {
        TrainOutcome::Finished(s) => s,
        other => panic!("expected a finished run, got {other:?}"),
    }
}

#[test]
fn budget_is_mu_or_lambda_plus_t_times_k_per_generation() {
    let (cfg, env) = small("CartPole-v1");
    let dir = fresh_dir("budget");
    let s = finished(train(&cfg, &env, 2, &dir));
    let ck = gprl_coordinator::output::checkpoint::load(&dir).unwrap();
    assert_eq!(ck.history.len(), 9);
    for row in &ck.history {
        let t = if row.generation < 4 { 2 } else { 3 };
        assert_eq!(row.budget, t);
        assert_eq!(row.episodes, 16 + t as u64 * 4, "generation {}", row.generation);
    }
    let planned = cfg.schedule.total_episodes(8, 16, 16, 4);
    assert_eq!(s.run.train_episodes, planned);
    assert_eq!(s.run.episodes, planned + 40);
    assert_eq!(ck.episodes, planned);
    assert_eq!(ck.population.len(), 16);
    // Every policy's returns were counted: survivors' evaluations never exceed the episodes spent.
    assert!(ck.population.iter().map(|p| p.stats.n).sum::<u64>() <= planned);
    assert_eq!(s.policy.test_episodes, 40);
    // The chosen policy is flagged on the front when it is on it (a less-evaluated policy may dominate it).
    assert!(s.front.front.iter().filter(|e| e.chosen).all(|e| e.id == s.policy.id));
    assert!(s.front.front.iter().filter(|e| e.chosen).count() <= 1);
    for name in [
        "config.toml",
        "front.csv",
        "front.json",
        "policy.json",
        "run.json",
        "history.csv",
        "pareto.svg",
    ] {
        assert!(dir.file(name).exists(), "{name} missing");
    }
    let svg = String::from_utf8(read(&dir, "pareto.svg")).unwrap();
    assert!(
        svg.starts_with("<svg") && svg.contains("chosen"),
        "{}",
        &svg[..200.min(svg.len())]
    );
    // A second fresh run into the same directory is refused.
    let again = train(&cfg, &env, 1, &dir);
    assert!(matches!(again, Err(TrainError::Exists(_))));
}

#[test]
fn one_or_two_threads_give_identical_fronts() {
    for env_id in ["CartPole-v1", "Pendulum-v1"] {
        let (cfg, env) = small(env_id);
        let a = fresh_dir(&format!("t1-{env_id}"));
        let b = fresh_dir(&format!("t2-{env_id}"));
        finished(train(&cfg, &env, 1, &a));
        finished(train(&cfg, &env, 2, &b));
        assert_eq!(read(&a, "front.json"), read(&b, "front.json"), "{env_id}");
        assert_eq!(read(&a, "policy.json"), read(&b, "policy.json"), "{env_id}");
        // Another seed gives another run.
        let mut other = cfg.clone();
        other.seed += 1;
        let c = fresh_dir(&format!("seed-{env_id}"));
        finished(train(&other, &env, 2, &c));
        assert_ne!(read(&a, "front.json"), read(&c, "front.json"), "{env_id}");
    }
}

/// An evaluator that sets the stop flag after a number of batches (a SIGINT in the middle of a
/// generation).
struct StopAfterBatches {
    /// The real evaluator.
    inner: EmbeddedEvaluator,
    /// Batches left before the flag is set.
    left: AtomicU64,
    /// The flag.
    stop: StopFlag,
}

impl Evaluator for StopAfterBatches {
    fn evaluate(&self, env: &EnvSpec, jobs: &[EpisodeJob]) -> Result<Vec<EpisodeResult>, EvalError> {
        if self.left.fetch_sub(1, Ordering::SeqCst) == 1 {
            self.stop.stop();
        }
        self.inner.evaluate(env, jobs)
    }
    fn describe(&self) -> String {
        self.inner.describe()
    }
}

/// Trains `cfg` on `env` into `dir` on 2 embedded threads, setting the stop flag once generation `at` is
/// reported.
fn train_until(cfg: &RunConfig, env: &EnvSpec, dir: &RunDir, at: u32) -> Result<TrainOutcome, TrainError> {
    let stop = StopFlag::new();
    let evaluator = EmbeddedEvaluator::new(2);
    session::train(cfg, env, &evaluator, dir, &stop, &mut StopAt { at, stop: stop.clone() })
}

#[test]
fn resuming_gives_the_uninterrupted_result() {
    let (cfg, env) = small("CartPole-v1");
    let whole = fresh_dir("whole");
    finished(train(&cfg, &env, 2, &whole));

    // Stopped at a generation boundary, then resumed (with another thread count).
    let cut = fresh_dir("cut");
    assert_eq!(
        train_until(&cfg, &env, &cut, 3).unwrap(),
        TrainOutcome::Stopped { generation: Some(3) }
    );
    assert!(!cut.file("front.json").exists());
    assert_eq!(gprl_coordinator::output::checkpoint::load(&cut).unwrap().generation, 3);
    let resumed = finished(resume(&cut, 1));
    assert_eq!(read(&whole, "front.json"), read(&cut, "front.json"));
    assert_eq!(read(&whole, "policy.json"), read(&cut, "policy.json"));
    assert_eq!(resumed.run.sessions, 2);

    // Stopped in the middle of generation 5 (the flag is set during its first batch): the partial
    // generation is discarded and redone on resume.
    let mid = fresh_dir("mid");
    let stop = StopFlag::new();
    let batches_to_gen5: u64 = 4 * 3 + 4 + 1; // generations 0–3: 1 + 2 batches each; 4: 1 + 3; then one
    let eval = StopAfterBatches {
        inner: EmbeddedEvaluator::new(2),
        left: AtomicU64::new(batches_to_gen5),
        stop: stop.clone(),
    };
    match session::train(&cfg, &env, &eval, &mid, &stop, &mut Silent).unwrap() {
        TrainOutcome::Stopped { generation: Some(g) } => assert_eq!(g, 4),
        other => panic!("expected a stop, got {other:?}"),
    }
    finished(resume(&mid, 2));
    assert_eq!(read(&whole, "front.json"), read(&mid, "front.json"));

    // Stopped after the last generation, before the test: resuming only picks and tests.
    let last = fresh_dir("last");
    assert_eq!(
        train_until(&cfg, &env, &last, 8).unwrap(),
        TrainOutcome::Stopped { generation: Some(8) }
    );
    // Every generation ran but nothing was tested or written: not finished.
    assert!(!session::is_finished(
        &last,
        &gprl_coordinator::output::checkpoint::load(&last).unwrap()
    ));
    finished(resume(&last, 2));
    assert_eq!(read(&whole, "front.json"), read(&last, "front.json"));
    assert!(session::is_finished(
        &last,
        &gprl_coordinator::output::checkpoint::load(&last).unwrap()
    ));
    // A finished run missing one of its outputs is not finished (resuming rewrites them).
    std::fs::remove_file(last.file("pareto.svg")).unwrap();
    assert!(!session::is_finished(
        &last,
        &gprl_coordinator::output::checkpoint::load(&last).unwrap()
    ));
}

#[test]
fn a_mismatched_environment_is_refused() {
    let (cfg, _) = small("CartPole-v1");
    let acrobot = envs::make("Acrobot-v1").unwrap().spec().clone();
    let dir = fresh_dir("mismatch");
    let err = train(&cfg, &acrobot, 1, &dir).unwrap_err();
    assert!(
        matches!(err, TrainError::Run(gprl_engine::run::RunError::EnvMismatch(_))),
        "{err}"
    );
    let missing = fresh_dir("missing");
    let err = resume(&missing, 1).unwrap_err();
    assert!(err.to_string().contains("checkpoint.json"), "{err}");
}
