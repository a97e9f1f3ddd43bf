//! The validation pick and the constant tuning end to end in-process: which seeds they play (disjoint streams,
//! common random numbers), what they cost (every episode the evaluator ran is in run.json), determinism across
//! thread counts, a stop anywhere in the final phase resuming to the uninterrupted result, the tuner on real
//! episodes for both genomes, and the configuration's errors.

use std::collections::{BTreeMap, HashSet};
use std::path::PathBuf;
use std::sync::Mutex;

use gprl_coordinator::config::RunConfig;
use gprl_coordinator::embedded::EmbeddedEvaluator;
use gprl_coordinator::evaluator::{EpisodeJob, EpisodeResult, EvalError, Evaluator};
use gprl_coordinator::evolve::{self, StopFlag, TrainOutcome};
use gprl_coordinator::genome::Shape;
use gprl_coordinator::linear::{Instruction, LinearProgram, Op};
use gprl_coordinator::output::RunDir;
use gprl_coordinator::progress::Silent;
use gprl_coordinator::seeds;
use gprl_coordinator::tree::{Node, Team, Tree};
use gprl_coordinator::tune::{self, TuningConfig};
use gprl_core::envs::{self, EnvSpec};

/// A small run with validation and tuning on.
const TUNED: &str = "
seed = 3
[evolution]
mu = 16
lambda = 16
generations = 6
[ucb]
k = 4
[schedule]
last = 3
steps = [{ until = 3, budget = 2 }]
[test]
episodes = 260
[validation]
episodes = 20
[tuning]
members = 2
iterations = 4
episodes = 3
";

/// The validation episodes, tuning members, iterations and episodes of [`TUNED`].
const V: u64 = 20;
const M: u64 = 2;
const ITERATIONS: u64 = 4;
const E: u64 = 3;

fn config(env: &str, text: &str) -> (RunConfig, EnvSpec) {
    let cfg = RunConfig::build(Some(env), Some(("tuned.toml", text)), None).unwrap();
    (cfg, envs::make(env).unwrap().spec().clone())
}

fn fresh_dir(name: &str) -> RunDir {
    let path: PathBuf = std::env::temp_dir().join(format!("gprl-tune-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&path);
    RunDir::new(path)
}

fn read(dir: &RunDir, name: &str) -> Vec<u8> {
    std::fs::read(dir.file(name)).unwrap_or_else(|e| panic!("{}: {e}", dir.file(name).display()))
}

fn json(dir: &RunDir, name: &str) -> serde_json::Value {
    serde_json::from_slice(&read(dir, name)).unwrap()
}

fn finished(outcome: TrainOutcome) -> Box<evolve::RunSummary> {
    match outcome {
        TrainOutcome::Finished(s) => s,
        other => panic!("expected a finished run, got {other:?}"),
    }
}

/// Which stream a seed of run `run` belongs to (for the runs of [`TUNED`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
enum Stream {
    Validation,
    Tuning,
    Other,
}

fn stream(run: u64, seed: u64) -> Stream {
    if (0..V).any(|e| seeds::validation_seed(run, e) == seed) {
        return Stream::Validation;
    }
    let tuning = (0..M).any(|s| (0..ITERATIONS).any(|t| (0..E).any(|e| seeds::tuning_seed(run, s, t, e) == seed)));
    if tuning { Stream::Tuning } else { Stream::Other }
}

/// A real embedded evaluator that records every batch (policy hash and seed of each job) and, optionally,
/// sets the stop flag once it has run a batch holding a job of a given stream.
struct Recording {
    /// The real evaluator.
    inner: EmbeddedEvaluator,
    /// The batches run so far.
    batches: Mutex<Vec<Vec<(String, u64)>>>,
    /// Stop after the first batch with a job of this stream (run seed, stream).
    stop_at: Option<(u64, Stream, StopFlag)>,
}

impl Recording {
    fn new(threads: usize, stop_at: Option<(u64, Stream, StopFlag)>) -> Recording {
        Recording {
            inner: EmbeddedEvaluator::new(threads),
            batches: Mutex::new(Vec::new()),
            stop_at,
        }
    }
}

impl Evaluator for Recording {
    fn evaluate(&self, env: &EnvSpec, jobs: &[EpisodeJob]) -> Result<Vec<EpisodeResult>, EvalError> {
        let batch: Vec<(String, u64)> = jobs.iter().map(|j| (j.policy.hash().to_string(), j.seed)).collect();
        if let Some((run, s, stop)) = &self.stop_at
            && batch.iter().any(|(_, seed)| stream(*run, *seed) == *s)
        {
            stop.stop();
        }
        self.batches.lock().unwrap().push(batch);
        self.inner.evaluate(env, jobs)
    }
    fn describe(&self) -> String {
        self.inner.describe()
    }
}

#[test]
fn every_final_phase_episode_is_counted_and_comparisons_use_common_seeds() {
    let (cfg, env) = config("Pendulum-v1", TUNED);
    let dir = fresh_dir("count");
    let eval = Recording::new(2, None);
    let summary = finished(evolve::train(&cfg, &env, &eval, &dir, &StopFlag::new(), &mut Silent).unwrap());
    let batches = eval.batches.into_inner().unwrap();
    let run = &summary.run;
    let all: u64 = batches.iter().map(|b| b.len() as u64).sum();
    assert_eq!(run.episodes, all, "run.json counts every episode the evaluator ran");
    assert_eq!(
        run.episodes,
        run.train_episodes + run.test_episodes + run.validation_episodes + run.tuning_episodes
    );
    let count = |s: Stream| {
        batches
            .iter()
            .flatten()
            .filter(|(_, seed)| stream(cfg.seed, *seed) == s)
            .count() as u64
    };
    assert_eq!(run.validation_episodes, count(Stream::Validation));
    assert_eq!(run.tuning_episodes, count(Stream::Tuning));
    assert!(run.tuning_episodes > 0 && run.tuning_episodes <= cfg.tuning.max_episodes());
    assert!(run.validation_steps > 0 && run.tuning_steps > 0);

    // Validation: every validated policy plays the same V seeds, each once.
    let mut validated: BTreeMap<String, Vec<u64>> = BTreeMap::new();
    for (hash, seed) in batches.iter().flatten() {
        if stream(cfg.seed, *seed) == Stream::Validation {
            validated.entry(hash.clone()).or_default().push(*seed);
        }
    }
    let expected: Vec<u64> = (0..V).map(|e| seeds::validation_seed(cfg.seed, e)).collect();
    for (hash, seeds) in &validated {
        assert_eq!(seeds, &expected, "policy {hash}'s validation seeds");
    }
    assert_eq!(run.validation_episodes, V * validated.len() as u64);

    // Tuning: one batch per comparison; in it every seed is played by exactly two policies (parent and child).
    let tuning: Vec<&Vec<(String, u64)>> = batches
        .iter()
        .filter(|b| b.iter().any(|(_, s)| stream(cfg.seed, *s) == Stream::Tuning))
        .collect();
    assert_eq!(tuning.len() as u64, ITERATIONS);
    for b in &tuning {
        assert!(b.iter().all(|(_, s)| stream(cfg.seed, *s) == Stream::Tuning));
        let mut by_seed: BTreeMap<u64, HashSet<&str>> = BTreeMap::new();
        for (hash, seed) in b.iter() {
            by_seed.entry(*seed).or_default().insert(hash);
        }
        for (seed, policies) in &by_seed {
            assert_eq!(policies.len(), 2, "seed {seed} is played by {policies:?}");
        }
        assert_eq!(b.len(), 2 * by_seed.len());
    }

    // The policy file puts training, validation and test side by side.
    let p = &summary.policy;
    assert_eq!(p.validation_episodes, Some(V));
    assert!(p.validation_mean.is_some() && p.validation_std.is_some());
    let front = json(&dir, "front.json");
    let entries = front["front"].as_array().unwrap();
    assert!(entries.iter().all(|e| e["validation_mean"].is_number()));
    assert_eq!(entries.iter().filter(|e| e["chosen"] == true).count(), 1);
}

#[test]
fn one_or_two_threads_give_the_same_tuned_result() {
    let (cfg, env) = config("Pendulum-v1", TUNED);
    let (a, b) = (fresh_dir("t1"), fresh_dir("t2"));
    finished(
        evolve::train(
            &cfg,
            &env,
            &EmbeddedEvaluator::new(1),
            &a,
            &StopFlag::new(),
            &mut Silent,
        )
        .unwrap(),
    );
    finished(
        evolve::train(
            &cfg,
            &env,
            &EmbeddedEvaluator::new(2),
            &b,
            &StopFlag::new(),
            &mut Silent,
        )
        .unwrap(),
    );
    for f in ["front.json", "policy.json"] {
        assert_eq!(read(&a, f), read(&b, f), "{f}");
    }
    let (ra, rb) = (json(&a, "run.json"), json(&b, "run.json"));
    for k in ["episodes", "steps", "validation_episodes", "tuning_episodes"] {
        assert_eq!(ra[k], rb[k], "{k}");
    }
}

#[test]
fn a_stop_in_the_validation_the_tuning_or_the_test_resumes_to_the_uninterrupted_result() {
    let (cfg, env) = config("Pendulum-v1", TUNED);
    let whole = fresh_dir("whole");
    finished(
        evolve::train(
            &cfg,
            &env,
            &EmbeddedEvaluator::new(2),
            &whole,
            &StopFlag::new(),
            &mut Silent,
        )
        .unwrap(),
    );
    for (name, s) in [
        ("val", Stream::Validation),
        ("tune", Stream::Tuning),
        ("test", Stream::Other),
    ] {
        let dir = fresh_dir(name);
        let stop = StopFlag::new();
        // Stream::Other: the first batch of training already holds one, so stop only in the final phase.
        let eval = Recording::new(2, (s != Stream::Other).then(|| (cfg.seed, s, stop.clone())));
        let outcome = if s == Stream::Other {
            // Stopped in the test: after the last generation, by the test's first batch.
            let eval = StopInTest {
                inner: EmbeddedEvaluator::new(2),
                run: cfg.seed,
                seen_tuning: Mutex::new(false),
                stop: stop.clone(),
            };
            evolve::train(&cfg, &env, &eval, &dir, &stop, &mut Silent).unwrap()
        } else {
            evolve::train(&cfg, &env, &eval, &dir, &stop, &mut Silent).unwrap()
        };
        assert_eq!(
            outcome,
            TrainOutcome::Stopped {
                generation: Some(cfg.evolution.generations)
            },
            "{name}"
        );
        assert!(!dir.file("policy.json").exists(), "{name}");
        let resumed =
            finished(evolve::resume(&dir, &EmbeddedEvaluator::new(1), &StopFlag::new(), &mut Silent).unwrap());
        for f in ["front.json", "policy.json"] {
            assert_eq!(read(&whole, f), read(&dir, f), "{name}: {f}");
        }
        let w = json(&whole, "run.json");
        for k in ["episodes", "validation_episodes", "tuning_episodes"] {
            assert_eq!(
                w[k],
                serde_json::json!(resumed.run.clone()).get(k).cloned().unwrap(),
                "{name}: {k}"
            );
        }
    }
}

/// Sets the stop flag on the first batch after the tuning's last one that holds only other seeds: the test's
/// first batch (of two: [`TUNED`] tests on 260 episodes, 250 a batch).
struct StopInTest {
    /// The real evaluator.
    inner: EmbeddedEvaluator,
    /// The run seed.
    run: u64,
    /// Whether a tuning batch went by.
    seen_tuning: Mutex<bool>,
    /// The flag.
    stop: StopFlag,
}

impl Evaluator for StopInTest {
    fn evaluate(&self, env: &EnvSpec, jobs: &[EpisodeJob]) -> Result<Vec<EpisodeResult>, EvalError> {
        let mut seen = self.seen_tuning.lock().unwrap();
        let kinds: HashSet<Stream> = jobs.iter().map(|j| stream(self.run, j.seed)).collect();
        if kinds.contains(&Stream::Tuning) {
            *seen = true;
        } else if *seen && kinds == HashSet::from([Stream::Other]) {
            self.stop.stop();
        }
        self.inner.evaluate(env, jobs)
    }
    fn describe(&self) -> String {
        self.inner.describe()
    }
}

/// `simulate` for [`tune::tune`]: the jobs on a real embedded evaluator.
fn simulate(env: &EnvSpec) -> impl FnMut(Vec<EpisodeJob>) -> Result<Vec<EpisodeResult>, EvalError> + '_ {
    let eval = EmbeddedEvaluator::new(2);
    move |jobs| eval.evaluate(env, &jobs)
}

#[test]
fn tuning_real_episodes_moves_the_constants_and_keeps_the_complexity() {
    let env = envs::make("Pendulum-v1").unwrap().spec().clone();
    let shape = Shape::of(&env);
    let cfg = TuningConfig {
        members: 2,
        iterations: 12,
        episodes: 8,
        sigma: 0.5,
    };
    // torque = −(θ̇·c) − sin-ish: a damping policy with a badly chosen gain, and one without constants.
    let team = Team {
        trees: vec![Tree::new(vec![Node::Mul, Node::Var(2), Node::Const(0.05)]).unwrap()],
    };
    let plain = Team {
        trees: vec![Tree::new(vec![Node::Var(2)]).unwrap()],
    };
    let mut sim = simulate(&env);
    let (tuned, spend) = tune::tune(&[&plain, &team], &shape, &cfg, 9, &mut sim).unwrap();
    // The team without constants is skipped: one slot, two candidates per comparison.
    assert_eq!(spend.episodes, 12 * 2 * 8);
    assert_eq!(spend.batches, 12);
    assert_eq!(tuned.len(), 1, "{tuned:?}");
    assert_eq!(tuned[0].origin, 1);
    assert_ne!(tuned[0].genome.constants(), team.constants());
    assert_eq!(tuned[0].genome.complexity(), team.complexity());
    assert_eq!(tuned[0].stats.n, 8);
    // The same call again: the same result (a pure function of its inputs).
    let (again, _) = tune::tune(&[&plain, &team], &shape, &cfg, 9, &mut sim).unwrap();
    assert_eq!(again[0].genome.constants(), tuned[0].genome.constants());

    // Linear GP: out = in2 * c0, c1 unread.
    let linear = LinearProgram {
        calc: 1,
        outputs: 1,
        inputs: 3,
        constants: vec![0.05, 7.0],
        code: vec![Instruction {
            op: Op::Mul,
            dst: 0,
            a: 3,
            b: 4,
        }],
    };
    let (tuned, _) = tune::tune(&[&linear], &shape, &cfg, 9, &mut sim).unwrap();
    assert_eq!(tuned.len(), 1);
    let t = &tuned[0].genome;
    assert_eq!(t.constants[1], 7.0, "an unread constant is not tuned");
    assert_ne!(t.constants[0], 0.05);
    assert_eq!(t.complexity(), linear.complexity());
    assert_eq!(t.code, linear.code);
}

#[test]
fn the_sections_are_checked_and_off_leaves_the_configuration_as_it_was() {
    // Acrobot's preset has both phases off.
    let build = |text: &str| RunConfig::build(Some("Acrobot-v1"), Some(("x.toml", text)), None);
    let err = build("[tuning]\nmembers = 2\n").unwrap_err().to_string();
    assert!(err.contains("tuning.members") && err.contains("[validation]"), "{err}");
    let err = build("[validation]\nepisodes = 1000000000\n").unwrap_err().to_string();
    assert!(err.contains("validation.episodes"), "{err}");
    let err = build("[validation]\n[tuning]\nsigma = -1.0\n").unwrap_err().to_string();
    assert!(err.contains("tuning.sigma"), "{err}");
    let err = build("[validation]\n[tuning]\nrounds = 3\n").unwrap_err().to_string();
    assert!(err.contains("rounds"), "{err}");
    let err = build("[validation]\nepisode = 3\n").unwrap_err().to_string();
    assert!(err.contains("episode"), "{err}");
    // A section turns its phase on with the documented values; off, neither is written.
    let on = build("[validation]\n[tuning]\n").unwrap();
    assert_eq!(on.validation.episodes, 500);
    assert_eq!(on.tuning.members, 3);
    let text = on.to_toml().unwrap();
    assert!(text.contains("[validation]") && text.contains("[tuning]"), "{text}");
    let off = build("[validation]\nepisodes = 0\n").unwrap();
    assert_eq!(
        off.to_toml().unwrap(),
        gprl_coordinator::presets::preset("Acrobot-v1").to_toml().unwrap()
    );
    // What a configuration writes, it reads back.
    assert_eq!(
        RunConfig::build(Some("Acrobot-v1"), Some(("y.toml", &text)), None).unwrap(),
        on
    );
}
