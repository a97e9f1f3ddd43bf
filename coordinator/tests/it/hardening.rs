//! The engine against results and files it cannot trust: an environment whose rewards are NaN, ±inf or 1e308
//! for some policies (`gprl-test/NaN-v0` through the embedded evaluator), an evaluator that reports absurd
//! returns and step counts, checkpoints that are empty or damaged, configurations too large to allocate, and a
//! run directory another writer holds. None of them may panic, leave a non-number in a file, or wrap a count.

use crate::common;

use gprl_coordinator::embedded::EmbeddedEvaluator;
use gprl_coordinator::output::{OutputError, RunDir};
use gprl_coordinator::session::{self, RunSummary, StopFlag, TrainError, TrainOutcome};
use gprl_core::envs::{self, ActionSpace, EnvSpec};
use gprl_core::test_envs::{self, NAN_ID};
use gprl_engine::checkpoint::CHECKPOINT_FILE;
use gprl_engine::config::{ConfigError, RunConfig};
use gprl_engine::eval::{EpisodeJob, EpisodeResult, EvalError, Evaluator};
use gprl_engine::progress::Silent;
use gprl_engine::run::RunError;

use common::StopAt;

/// A small run of the NaN environment: about 60 policies a generation, many of them invalid.
const NAN_RUN: &str = "
seed = 3
[env]
implementation = \"gprl-test\"
[evolution]
mu = 20
lambda = 20
generations = 12
[ucb]
k = 5
[schedule]
steps = []
last = 3
[test]
episodes = 200
";

/// The NaN run with `[ucb] lag = lag`.
fn nan_run(lag: u32) -> (RunConfig, EnvSpec) {
    let mut cfg = RunConfig::build(Some(NAN_ID), Some(("nan.toml", NAN_RUN)), None).unwrap();
    cfg.ucb.lag = lag;
    (cfg, test_envs::make(NAN_ID).unwrap().spec().clone())
}

fn fresh_dir(name: &str) -> RunDir {
    common::fresh_dir("hardening", name)
}

fn read(dir: &RunDir, name: &str) -> String {
    std::fs::read_to_string(dir.file(name)).unwrap_or_else(|e| panic!("{}: {e}", dir.file(name).display()))
}

/// An embedded evaluator that also runs the test environments.
fn with_test_envs(threads: usize) -> EmbeddedEvaluator {
    EmbeddedEvaluator::with_catalog(threads, test_envs::catalog(true, 0))
}

fn finished(outcome: Result<TrainOutcome, TrainError>) -> Box<RunSummary> {
    match outcome.unwrap() {
        TrainOutcome::Finished(s) => s,
        other => panic!("expected a finished run, got {other:?}"),
    }
}

/// Every number in a JSON file is a number: serde_json writes NaN and ±inf as `null`.
fn assert_no_null(dir: &RunDir, name: &str) {
    let text = read(dir, name);
    assert!(!text.contains("null"), "{name} holds a null: {text}");
}

#[test]
fn a_nan_environment_makes_policies_invalid_and_the_run_finishes_resumes_and_reproduces() {
    for lag in [0, 2] {
        let (cfg, env) = nan_run(lag);
        let whole = fresh_dir(&format!("nan-whole-{lag}"));
        let s = finished(session::train(
            &cfg,
            &env,
            &with_test_envs(2),
            &whole,
            &StopFlag::new(),
            &mut Silent,
        ));
        // Before: pick.rs panicked ("the best candidate always qualifies") and checkpoint.json held null.
        assert!(
            s.run.invalid_policies > 0,
            "lag {lag}: no policy hit a NaN band: {:?}",
            s.run
        );
        assert!(s.run.invalid_episodes >= s.run.invalid_policies, "{:?}", s.run);
        for name in ["checkpoint.json", "front.json", "policy.json", "run.json"] {
            assert_no_null(&whole, name);
        }
        assert!(s.front.front.iter().all(|e| e.mean.is_finite() && e.std.is_finite()));
        assert!(s.policy.train_mean.is_finite() && s.policy.test_mean.is_finite());
        // Evolution found the valid side: action 1 only from x ≥ 0.5 (the best valid policy has mean 0.875).
        assert!(s.policy.train_mean > 0.5, "{:?}", s.policy.formula);
        let ck = gprl_coordinator::output::checkpoint::load(&whole).unwrap();
        assert!(ck.population.iter().all(|m| m.stats.is_valid() && m.stats.n > 0));
        assert_eq!(ck.invalid_policies, s.run.invalid_policies);
        // The checkpoint round-trips every value it holds: read back and written again, the same bytes.
        let bytes = std::fs::read(whole.file(CHECKPOINT_FILE)).unwrap();
        assert_eq!(ck.encode().unwrap(), bytes);

        // Stopped at generation 5 and resumed (on one thread): the same front, byte for byte.
        let cut = fresh_dir(&format!("nan-cut-{lag}"));
        let stop = StopFlag::new();
        let mut at = StopAt {
            at: 5,
            stop: stop.clone(),
        };
        assert_eq!(
            session::train(&cfg, &env, &with_test_envs(2), &cut, &stop, &mut at).unwrap(),
            TrainOutcome::Stopped { generation: Some(5) }
        );
        let resumed = finished(session::resume(&cut, &with_test_envs(1), &StopFlag::new(), &mut Silent));
        assert_eq!(read(&whole, "front.json"), read(&cut, "front.json"), "lag {lag}");
        assert_eq!(read(&whole, "policy.json"), read(&cut, "policy.json"), "lag {lag}");
        assert_eq!(resumed.run.invalid_policies, s.run.invalid_policies);
        for dir in [whole, cut] {
            std::fs::remove_dir_all(&dir.path).unwrap();
        }
    }
}

/// An evaluator that runs CartPole and then replaces the results of policies whose hash starts with a digit
/// in `bad` by `bad_return`, and reports `steps` for every episode.
struct Rewriting {
    inner: EmbeddedEvaluator,
    bad: &'static str,
    bad_return: f64,
    steps: u64,
}

impl Evaluator for Rewriting {
    fn evaluate(&self, env: &EnvSpec, jobs: &[EpisodeJob]) -> Result<Vec<EpisodeResult>, EvalError> {
        let mut results = self.inner.evaluate(env, jobs)?;
        for (job, r) in jobs.iter().zip(&mut results) {
            if self.bad.contains(&job.policy.hash()[..1]) {
                r.episode_return = self.bad_return;
            }
            r.steps = self.steps;
        }
        Ok(results)
    }
    fn describe(&self) -> String {
        "rewriting".to_string()
    }
}

/// A small CartPole run.
fn cartpole() -> (RunConfig, EnvSpec) {
    let text = "seed = 2\n[evolution]\nmu = 16\nlambda = 16\ngenerations = 4\n[ucb]\nk = 4\n[schedule]\nsteps = []\n\
                last = 2\n[test]\nepisodes = 20\n";
    let cfg = RunConfig::build(Some("CartPole-v1"), Some(("c.toml", text)), None).unwrap();
    (cfg, envs::make("CartPole-v1").unwrap().spec().clone())
}

#[test]
fn huge_returns_are_rejected_and_step_counts_saturate_instead_of_wrapping() {
    let (cfg, env) = cartpole();
    let dir = fresh_dir("huge");
    // A quarter of the policies (hashes 0–3) report 1e308: finite, but sums of them overflow to inf.
    let evaluator = Rewriting {
        inner: EmbeddedEvaluator::new(2),
        bad: "0123",
        bad_return: 1e308,
        steps: u64::MAX,
    };
    let s = finished(session::train(
        &cfg,
        &env,
        &evaluator,
        &dir,
        &StopFlag::new(),
        &mut Silent,
    ));
    assert!(s.run.invalid_policies > 0);
    assert_eq!((s.run.steps, s.run.train_steps), (u64::MAX, u64::MAX), "steps wrapped");
    assert!(
        s.front.front.iter().all(|e| e.mean.abs() <= 500.0),
        "{:?}",
        s.front.front
    );
    for name in ["checkpoint.json", "front.json", "policy.json", "run.json"] {
        assert_no_null(&dir, name);
    }
    std::fs::remove_dir_all(&dir.path).unwrap();
}

#[test]
fn a_generation_without_a_valid_policy_is_an_error_not_a_panic() {
    let (cfg, env) = cartpole();
    let dir = fresh_dir("all-nan");
    let evaluator = Rewriting {
        inner: EmbeddedEvaluator::new(1),
        bad: "0123456789abcdef",
        bad_return: f64::NAN,
        steps: 1,
    };
    let err = session::train(&cfg, &env, &evaluator, &dir, &StopFlag::new(), &mut Silent).unwrap_err();
    assert!(
        matches!(
            err,
            TrainError::Run(RunError::NoValidPolicy {
                generation: 0,
                invalid: 16
            })
        ),
        "{err}"
    );
    assert!(
        err.to_string().contains("every policy of generation 0 is invalid"),
        "{err}"
    );
    assert!(!dir.file(CHECKPOINT_FILE).exists());
    std::fs::remove_dir_all(&dir.path).unwrap();
}

/// A finished small CartPole run in a fresh directory `name`, and its checkpoint as JSON.
fn checkpointed(name: &str) -> (RunDir, serde_json::Value) {
    let (cfg, env) = cartpole();
    let dir = fresh_dir(name);
    let stop = StopFlag::new();
    let mut at = StopAt {
        at: 2,
        stop: stop.clone(),
    };
    session::train(&cfg, &env, &EmbeddedEvaluator::new(1), &dir, &stop, &mut at).unwrap();
    let ck = serde_json::from_str(&read(&dir, CHECKPOINT_FILE)).unwrap();
    (dir, ck)
}

#[test]
fn every_checkpoint_inconsistency_is_a_clear_error() {
    let (dir, good) = checkpointed("damaged");
    type Edit = fn(&mut serde_json::Value);
    let cases: [(&str, Edit, &str); 7] = [
        (
            "empty population",
            |c| c["population"] = serde_json::json!([]),
            "the population is empty",
        ),
        (
            "null mean (an older gprl's NaN)",
            |c| c["population"][0]["stats"]["mean"] = serde_json::Value::Null,
            "it holds null where a number belongs",
        ),
        (
            "null best mean",
            |c| c["history"][0]["best_mean"] = serde_json::Value::Null,
            "a NaN or infinite value",
        ),
        (
            "duplicate member",
            |c| {
                let first = c["population"][0].clone();
                c["population"].as_array_mut().unwrap().insert(0, first);
            },
            "is out of order",
        ),
        (
            "next id too low",
            |c| c["next_id"] = serde_json::json!(0),
            "is not below the next id 0",
        ),
        (
            "history cut",
            |c| {
                c["history"].as_array_mut().unwrap().pop();
            },
            "its history has 2 rows, not one for each of generations 0..=2",
        ),
        (
            "rejected returns in a member",
            |c| c["population"][0]["stats"]["rejected"] = serde_json::json!(1),
            "none rejected",
        ),
    ];
    for (what, edit, needle) in cases {
        let mut ck = good.clone();
        edit(&mut ck);
        std::fs::write(dir.file(CHECKPOINT_FILE), serde_json::to_vec(&ck).unwrap()).unwrap();
        let err = session::resume(&dir, &EmbeddedEvaluator::new(1), &StopFlag::new(), &mut Silent).unwrap_err();
        let text = err.to_string();
        assert!(
            text.contains("the checkpoint is inconsistent") && text.contains(needle),
            "{what}: {text}"
        );
    }
    // The good one still resumes.
    std::fs::write(dir.file(CHECKPOINT_FILE), serde_json::to_vec(&good).unwrap()).unwrap();
    finished(session::resume(
        &dir,
        &EmbeddedEvaluator::new(1),
        &StopFlag::new(),
        &mut Silent,
    ));
    std::fs::remove_dir_all(&dir.path).unwrap();
}

#[test]
fn an_initial_population_too_large_for_memory_is_refused_before_anything_is_written() {
    // Valid key by key (a pool of 10 000), but 9 999 full trees of depth 10 over `if` (ternary): 56 GB.
    let (mut cfg, env) = cartpole();
    (cfg.evolution.mu, cfg.evolution.lambda) = (9_999, 1);
    (cfg.tree.init_depth_min, cfg.tree.init_depth_max) = (10, 10);
    let dir = fresh_dir("too-large");
    let err = session::train(
        &cfg,
        &env,
        &EmbeddedEvaluator::new(1),
        &dir,
        &StopFlag::new(),
        &mut Silent,
    )
    .unwrap_err();
    let text = err.to_string();
    assert!(
        matches!(
            err,
            TrainError::Run(RunError::Config(ConfigError::Invalid {
                key: "evolution.mu",
                ..
            }))
        ) && text.contains("tree.init_depth_max")
            && text.contains("GB"),
        "{text}"
    );
    assert!(!dir.path.exists(), "nothing is written for a run that cannot start");
}

#[test]
fn a_box_with_infinite_bounds_is_refused_before_anything_is_written() {
    let (mut cfg, _) = cartpole();
    let mut env = envs::make("Pendulum-v1").unwrap().spec().clone();
    cfg.env.id = env.id.clone();
    if let ActionSpace::Box { high, .. } = &mut env.action {
        high[0] = f32::INFINITY;
    }
    let dir = fresh_dir("inf-bounds");
    let err = session::train(
        &cfg,
        &env,
        &EmbeddedEvaluator::new(1),
        &dir,
        &StopFlag::new(),
        &mut Silent,
    )
    .unwrap_err();
    assert!(
        matches!(err, TrainError::Run(RunError::UnsupportedEnv(_)))
            && err.to_string().contains("action bounds must be finite"),
        "{err}"
    );
    assert!(!dir.path.exists());
}

#[test]
fn a_run_directory_in_use_is_refused_naming_the_holder() {
    let (cfg, env) = cartpole();
    let dir = fresh_dir("in-use");
    let held = dir.locked(true).unwrap();
    let err = session::train(
        &cfg,
        &env,
        &EmbeddedEvaluator::new(1),
        &dir,
        &StopFlag::new(),
        &mut Silent,
    )
    .unwrap_err();
    let text = err.to_string();
    assert!(
        matches!(err, TrainError::Output(OutputError::InUse { .. }))
            && text.contains(&format!("pid {}", std::process::id())),
        "{text}"
    );
    assert!(!dir.file("config.toml").exists(), "the second writer wrote nothing");
    // The holder itself may train into it (it passes its locked directory), and the lock goes with it.
    finished(session::train(
        &cfg,
        &env,
        &EmbeddedEvaluator::new(1),
        &held,
        &StopFlag::new(),
        &mut Silent,
    ));
    drop(held);
    assert!(!dir.file("gprl.lock").exists());
    std::fs::remove_dir_all(&dir.path).unwrap();
}
