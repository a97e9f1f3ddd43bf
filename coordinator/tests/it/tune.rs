//! The validation pick and the constant tuning end to end in-process: which seeds they play (disjoint streams,
//! common random numbers), what they cost (every episode the evaluator ran is in run.json), determinism across
//! thread counts, a stop anywhere in the final phase resuming to the uninterrupted result, the tuner on real
//! episodes for both genomes, and the configuration's errors.

use std::collections::{BTreeMap, HashSet};
use std::sync::Mutex;

use gprl_coordinator::embedded::EmbeddedEvaluator;
use gprl_coordinator::output::RunDir;
use gprl_coordinator::session::{self, StopFlag, TrainOutcome};
use gprl_core::envs::{self, EnvSpec};
use gprl_engine::config::RunConfig;
use gprl_engine::eval::{EpisodeJob, EpisodeResult, EvalError, Evaluator, PolicyCode};
use gprl_engine::genome::Shape;
use gprl_engine::genome::linear::{Instruction, LinearProgram, Op};
use gprl_engine::genome::tree::{Node, Team, Tree};
use gprl_engine::progress::Silent;
use gprl_engine::seeds;
use gprl_engine::tune::{self, Strategy, TuningConfig};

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
    crate::common::fresh_dir("tune", name)
}

fn read(dir: &RunDir, name: &str) -> Vec<u8> {
    std::fs::read(dir.file(name)).unwrap_or_else(|e| panic!("{}: {e}", dir.file(name).display()))
}

fn json(dir: &RunDir, name: &str) -> serde_json::Value {
    serde_json::from_slice(&read(dir, name)).unwrap()
}

fn finished(outcome: TrainOutcome) -> Box<session::RunSummary> {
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
    let summary = finished(session::train(&cfg, &env, &eval, &dir, &StopFlag::new(), &mut Silent).unwrap());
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
        session::train(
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
        session::train(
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
        session::train(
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
            session::train(&cfg, &env, &eval, &dir, &stop, &mut Silent).unwrap()
        } else {
            session::train(&cfg, &env, &eval, &dir, &stop, &mut Silent).unwrap()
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
            finished(session::resume(&dir, &EmbeddedEvaluator::new(1), &StopFlag::new(), &mut Silent).unwrap());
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
        ..TuningConfig::default()
    };
    // torque = −(θ̇·c) − sin-ish: a damping policy with a badly chosen gain, and one without constants.
    let team = Team {
        trees: vec![Tree::new(vec![Node::Mul, Node::Var(2), Node::Const(0.05)]).unwrap()],
    };
    let plain = Team {
        trees: vec![Tree::new(vec![Node::Var(2)]).unwrap()],
    };
    let mut sim = simulate(&env);
    let (tuned, spend) = tune::tune(&[&plain, &team], &shape, &cfg, 9, 0, &mut sim).unwrap();
    // The team without constants is skipped: one slot, two candidates per comparison.
    assert_eq!(spend.episodes, 12 * 2 * 8);
    assert_eq!(spend.batches, 12);
    assert_eq!(tuned.len(), 1, "{tuned:?}");
    assert_eq!(tuned[0].origin, 1);
    assert_ne!(tuned[0].genome.constants(), team.constants());
    assert_eq!(tuned[0].genome.complexity(), team.complexity());
    assert_eq!(tuned[0].stats.n, 8);
    // The same call again: the same result (a pure function of its inputs).
    let (again, _) = tune::tune(&[&plain, &team], &shape, &cfg, 9, 0, &mut sim).unwrap();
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
    let (tuned, _) = tune::tune(&[&linear], &shape, &cfg, 9, 0, &mut sim).unwrap();
    assert_eq!(tuned.len(), 1);
    let t = &tuned[0].genome;
    assert_eq!(t.constants[1], 7.0, "an unread constant is not tuned");
    assert_ne!(t.constants[0], 0.05);
    assert_eq!(t.complexity(), linear.complexity());
    assert_eq!(t.code, linear.code);
}

#[test]
fn cma_es_tuning_improves_a_badly_tuned_gain_on_real_episodes_and_is_a_pure_function() {
    let env = envs::make("Pendulum-v1").unwrap().spec().clone();
    let shape = Shape::of(&env);
    let cfg = TuningConfig {
        members: 3,
        iterations: 10,
        episodes: 8,
        sigma: 1.0,
        strategy: Strategy::Cmaes,
        population: 6,
    };
    assert_eq!(cfg.max_episodes(), 3 * (10 * 6 + 1) * 8);
    // torque = θ̇·c with c = 0.4 (scale 0.4) or 0.05 (scale 0.1): gains that pump energy in, where damping it out
    // costs less; and a team without constants, which is skipped.
    let gain = |c: f64| Team {
        trees: vec![Tree::new(vec![Node::Mul, Node::Var(2), Node::Const(c)]).unwrap()],
    };
    let (big, small) = (gain(0.4), gain(0.05));
    let plain = Team {
        trees: vec![Tree::new(vec![Node::Var(2)]).unwrap()],
    };
    let mut sim = simulate(&env);
    let (tuned, spend) = tune::tune(&[&plain, &big, &small], &shape, &cfg, 9, 0, &mut sim).unwrap();
    // Two slots: 10 iterations of 6 candidates each, then the means on 8 fresh episodes; one batch each.
    assert_eq!(spend.episodes, 2 * (10 * 6 + 1) * 8);
    assert!(spend.episodes <= cfg.max_episodes());
    assert_eq!(spend.batches, 11);
    assert_eq!(
        tuned.iter().map(|t| t.origin).collect::<Vec<_>>(),
        vec![1, 2],
        "{tuned:?}"
    );
    // Episodes of `g` on `seeds`, their mean.
    let play = |g: &Team,
                seeds: &mut dyn Iterator<Item = u64>,
                sim: &mut dyn FnMut(Vec<EpisodeJob>) -> Result<Vec<EpisodeResult>, EvalError>| {
        let code = std::sync::Arc::new(PolicyCode::new(
            gprl_engine::genome::Genome::compile(g, &shape).unwrap().encode(),
        ));
        let jobs: Vec<EpisodeJob> = seeds
            .map(|seed| EpisodeJob {
                policy: code.clone(),
                seed,
                descriptor_indices: Vec::new(),
            })
            .collect();
        let r = sim(jobs).unwrap();
        r.iter().map(|r| r.episode_return).sum::<f64>() / r.len() as f64
    };
    for (t, start) in tuned.iter().zip([&big, &small]) {
        assert_eq!(t.genome.complexity(), start.complexity());
        assert_eq!(t.stats.n, 8);
        // Its estimate is its own episodes on iteration `iterations`' seeds of its slot, which no candidate played.
        let mut own = (0..8).map(|i| seeds::tuning_seed(9, t.origin as u64, 10, i));
        let replayed = play(&t.genome, &mut own, &mut sim);
        assert!(
            (replayed - t.stats.mean).abs() < 1e-9 * replayed.abs(),
            "{replayed} against {}",
            t.stats.mean
        );
        if t.origin == 2 {
            // 0.05·θ̇ barely acts on the pendulum (its torque is at most 0.4 of the 2 allowed): a flat objective.
            continue;
        }
        // Better than where it started, on 50 episodes none of them played.
        let (before, after) = (
            play(start, &mut (1_000_000..1_000_050), &mut sim),
            play(&t.genome, &mut (1_000_000..1_000_050), &mut sim),
        );
        assert!(
            after > before + 50.0,
            "tuned {after} against {before}: {:?}",
            t.genome.constants()
        );
    }
    // The same call again: the same result.
    let (again, _) = tune::tune(&[&plain, &big, &small], &shape, &cfg, 9, 0, &mut sim).unwrap();
    for (a, t) in again.iter().zip(&tuned) {
        assert_eq!(a.genome.constants(), t.genome.constants());
        assert_eq!(a.stats.mean.to_bits(), t.stats.mean.to_bits());
    }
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
    let err = build("[validation]\n[tuning]\npopulation = 16\n")
        .unwrap_err()
        .to_string();
    assert!(err.contains("tuning.population") && err.contains("cmaes"), "{err}");
    let err = build("[validation]\n[tuning]\nstrategy = \"cmaes\"\npopulation = 2\n")
        .unwrap_err()
        .to_string();
    assert!(err.contains("tuning.population"), "{err}");
    let err = build("[validation]\n[tuning]\nstrategy = \"cma\"\n")
        .unwrap_err()
        .to_string();
    assert!(err.contains("strategy") && err.contains("cmaes"), "{err}");
    let cma = build("[validation]\n[tuning]\nstrategy = \"cmaes\"\n").unwrap();
    assert_eq!((cma.tuning.strategy, cma.tuning.population), (Strategy::Cmaes, 8));
    let text = cma.to_toml().unwrap();
    assert!(
        text.contains("strategy = \"cmaes\"") && !text.contains("population = 8"),
        "{text}"
    );
    assert_eq!(
        RunConfig::build(Some("Acrobot-v1"), Some(("x.toml", &text)), None).unwrap(),
        cma
    );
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
    assert!(
        !text.contains("strategy") && !text.contains("population = 8"),
        "the defaults are left out: {text}"
    );
    let off = build("[validation]\nepisodes = 0\n").unwrap();
    assert_eq!(
        off.to_toml().unwrap(),
        gprl_engine::config::presets::preset("Acrobot-v1").to_toml().unwrap()
    );
    // What a configuration writes, it reads back.
    assert_eq!(
        RunConfig::build(Some("Acrobot-v1"), Some(("y.toml", &text)), None).unwrap(),
        on
    );
}

/// A policy for [`tune::offspring_targets`]: the genome says whether it has constants.
fn member(id: u64, mean: f64, n: u64, constants: bool) -> gprl_engine::population::Individual<bool> {
    gprl_engine::population::Individual {
        id,
        genome: constants,
        code: std::sync::Arc::new(gprl_engine::eval::PolicyCode::new(vec![id as u8])),
        complexity: 1,
        stats: gprl_engine::eval::ucb::ReturnStats {
            n,
            mean,
            m2: 0.0,
            rejected: u64::from(n == 0),
        },
        descriptor: Default::default(),
    }
}

#[test]
fn offspring_tuning_takes_the_best_valid_means_with_constants() {
    let pool = vec![
        member(1, 5.0, 3, true),
        member(2, 9.0, 3, false), // the best mean, but nothing to tune
        member(3, 7.0, 3, true),
        member(4, 7.0, 2, true),  // ties with 3: the lower id first
        member(5, 99.0, 0, true), // invalid (a rejected episode, no return)
        member(6, -1.0, 4, true),
    ];
    let check = |members, want: &[u64]| {
        let got: Vec<u64> = tune::offspring_targets(&pool, members, |c: &bool| *c)
            .into_iter()
            .map(|i| pool[i].id)
            .collect();
        assert_eq!(got, want, "{members} members");
    };
    check(2, &[3, 4]);
    check(3, &[3, 4, 1]);
    check(10, &[3, 4, 1, 6]);
    check(0, &[]);
}

/// A small Pendulum run that tunes 2 policies every other generation (1, 3, 5) for 3 comparisons of 2 episodes.
const OFFSPRING: &str = "
seed = 8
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
episodes = 50
[offspring_tuning]
members = 2
every = 2
iterations = 3
episodes = 2
";

#[test]
fn offspring_tuning_spends_in_its_generations_joins_the_pool_and_is_deterministic() {
    let (cfg, env) = config("Pendulum-v1", OFFSPRING);
    let run = cfg.seed;
    // The generation whose offspring tuning a seed belongs to, if any.
    let tuning_generation = |seed: u64| {
        (1..=6u32).find(|&g| {
            (0..2).any(|slot| {
                (0..3).any(|t| (0..2).any(|e| seeds::tuning_seed(run, tune::offspring_stream(g) + slot, t, e) == seed))
            })
        })
    };
    let dir = fresh_dir("offspring");
    let eval = Recording::new(2, None);
    let summary = finished(session::train(&cfg, &env, &eval, &dir, &StopFlag::new(), &mut Silent).unwrap());
    let batches = eval.batches.into_inner().unwrap();
    let mut per_generation: BTreeMap<u32, u64> = BTreeMap::new();
    let mut children: HashSet<String> = HashSet::new();
    let mut trained_after: Vec<(usize, String)> = Vec::new();
    for (i, b) in batches.iter().enumerate() {
        let generations: HashSet<Option<u32>> = b.iter().map(|(_, s)| tuning_generation(*s)).collect();
        match generations.into_iter().collect::<Vec<_>>().as_slice() {
            [Some(g)] => {
                *per_generation.entry(*g).or_default() += b.len() as u64;
                // Parent first, then child, per member: a member's 2 episodes, then its child's 2.
                for pair in b.chunks(4) {
                    children.insert(pair[2].0.clone());
                }
            }
            [None] => trained_after.extend(b.iter().map(|(h, _)| (i, h.clone()))),
            mixed => panic!("batch {i} mixes tuning and other episodes: {mixed:?}"),
        }
    }
    // Generations 1, 3 and 5 each tune 2 members × 3 comparisons × (2 + 2) episodes; the others none.
    assert_eq!(per_generation, BTreeMap::from([(1, 24), (3, 24), (5, 24)]));
    // Its episodes are training episodes: in run.json and in the history's rows of those generations.
    let r = &summary.run;
    assert_eq!(
        r.tuning_episodes, 0,
        "the final tuning is off (Pendulum's preset validates only)"
    );
    assert_eq!(r.episodes, r.train_episodes + r.test_episodes + r.validation_episodes);
    let history = String::from_utf8(read(&dir, "history.csv")).unwrap();
    let episodes: Vec<u64> = history
        .lines()
        .skip(1)
        .map(|l| l.split(',').nth(2).unwrap().parse().unwrap())
        .collect();
    assert_eq!(episodes.iter().sum::<u64>(), summary.run.train_episodes);
    // An accepted child joins the pool: some child of a tuning plays training episodes in a later generation.
    let first_tuning = batches
        .iter()
        .position(|b| tuning_generation(b[0].1).is_some())
        .unwrap();
    assert!(
        trained_after
            .iter()
            .any(|(i, h)| *i > first_tuning && children.contains(h)),
        "no tuned policy was trained after its tuning"
    );

    // The same on 1 thread, and after a stop in a tuning generation's batch, resumed.
    let one = fresh_dir("offspring-one");
    finished(
        session::train(
            &cfg,
            &env,
            &EmbeddedEvaluator::new(1),
            &one,
            &StopFlag::new(),
            &mut Silent,
        )
        .unwrap(),
    );
    let cut = fresh_dir("offspring-cut");
    let stop = StopFlag::new();
    let stopping = StopInTuning {
        inner: EmbeddedEvaluator::new(2),
        seeds: (0..2)
            .flat_map(|slot| {
                (0..3).flat_map(move |t| {
                    (0..2).map(move |e| seeds::tuning_seed(run, tune::offspring_stream(3) + slot, t, e))
                })
            })
            .collect(),
        stop: stop.clone(),
    };
    assert_eq!(
        session::train(&cfg, &env, &stopping, &cut, &stop, &mut Silent).unwrap(),
        TrainOutcome::Stopped { generation: Some(2) }
    );
    session::resume(&cut, &EmbeddedEvaluator::new(1), &StopFlag::new(), &mut Silent).unwrap();
    for f in ["front.json", "policy.json"] {
        assert_eq!(read(&dir, f), read(&one, f), "{f}: 1 thread against 2");
        assert_eq!(
            read(&dir, f),
            read(&cut, f),
            "{f}: resumed after a stop in generation 3's tuning"
        );
    }
    for d in [dir, one, cut] {
        let _ = std::fs::remove_dir_all(&d.path);
    }
}

/// An embedded evaluator that sets the stop flag when it is handed a batch with one of `seeds` (and then runs it,
/// as an evaluator that was not yet told would).
struct StopInTuning {
    /// The real evaluator.
    inner: EmbeddedEvaluator,
    /// The seeds that stop the run.
    seeds: HashSet<u64>,
    /// The run's stop flag.
    stop: StopFlag,
}

impl Evaluator for StopInTuning {
    fn evaluate(&self, env: &EnvSpec, jobs: &[EpisodeJob]) -> Result<Vec<EpisodeResult>, EvalError> {
        if jobs.iter().any(|j| self.seeds.contains(&j.seed)) {
            self.stop.stop();
        }
        self.inner.evaluate(env, jobs)
    }
    fn describe(&self) -> String {
        self.inner.describe()
    }
}

#[test]
fn the_offspring_tuning_section_is_checked_and_off_writes_nothing() {
    let build = |text: &str| RunConfig::build(Some("Acrobot-v1"), Some(("x.toml", text)), None);
    for (text, key) in [
        ("[offspring_tuning]\nmembers = 2\nevery = 0\n", "offspring_tuning.every"),
        (
            "[offspring_tuning]\nmembers = 2\nepisodes = 0\n",
            "offspring_tuning.episodes",
        ),
        (
            "[offspring_tuning]\nmembers = 2\nsigma = 0.0\n",
            "offspring_tuning.sigma",
        ),
        ("[offspring_tuning]\nmembers = 200000\n", "offspring_tuning.members"),
        ("[offspring_tuning]\nmembers = 2\nrounds = 1\n", "rounds"),
    ] {
        let err = build(text).unwrap_err().to_string();
        assert!(err.contains(key), "{text}: {err}");
    }
    let err = build("[evolution]\nselection = \"map_elites\"\n[offspring_tuning]\nmembers = 2\n");
    // Acrobot has no MAP-Elites features of its own: the section is refused either way; with a preset that has
    // them, for being MAP-Elites.
    assert!(err.is_err());
    let err = RunConfig::build(
        Some("MountainCarContinuous-v0"),
        Some((
            "me.toml",
            "[evolution]\nselection = \"map_elites\"\n[offspring_tuning]\nmembers = 2\n",
        )),
        None,
    )
    .unwrap_err()
    .to_string();
    assert!(
        err.contains("offspring_tuning.members") && err.contains("MAP-Elites"),
        "{err}"
    );
    assert_eq!(build("[offspring_tuning]\n").unwrap().offspring_tuning.members, 3);
    let on = build("[offspring_tuning]\nmembers = 2\n").unwrap();
    assert_eq!(
        (
            on.offspring_tuning.every,
            on.offspring_tuning.iterations,
            on.offspring_tuning.episodes
        ),
        (1, 4, 8)
    );
    let text = on.to_toml().unwrap();
    assert!(text.contains("[offspring_tuning]"), "{text}");
    assert_eq!(
        RunConfig::build(Some("Acrobot-v1"), Some(("y.toml", &text)), None).unwrap(),
        on
    );
    let off = build("[offspring_tuning]\nmembers = 0\n").unwrap();
    assert_eq!(
        off.to_toml().unwrap(),
        gprl_engine::config::presets::preset("Acrobot-v1").to_toml().unwrap()
    );
}
