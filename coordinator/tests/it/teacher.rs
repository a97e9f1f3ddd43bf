//! The linear teacher (`[teacher]`) end to end in-process on real episodes: it spends whole CMA-ES generations
//! in one batch each, every candidate of a generation on the same seeds; its policies are in generation 0;
//! its episodes count in the run's and in the budget; the run is the same on any thread count and after a stop
//! and resume; on CartPole-v1 it finds a balancing linear policy; and what it cannot serve is refused naming
//! the key.

use std::collections::HashSet;
use std::sync::{Arc, Mutex};

use gprl_coordinator::embedded::EmbeddedEvaluator;
use gprl_core::envs::{self, EnvSpec};
use gprl_engine::config::RunConfig;
use gprl_engine::eval::{EpisodeJob, EpisodeResult, EvalError, Evaluator, PolicyCode};
use gprl_engine::genome::tree::Team;
use gprl_engine::genome::{Genome, Shape};
use gprl_engine::seeds;
use gprl_engine::teacher::{self, TeacherConfig};

use crate::common::{finished_run, finished_run_on, stopped_and_resumed};

/// A small CartPole-v1 run whose teacher runs 11 CMA-ES generations of 8 candidates (90 episodes buy 11 whole
/// ones, 88 episodes).
const TAUGHT: &str = "seed = 17\n[evolution]\nmu = 16\nlambda = 16\ngenerations = 4\n[ucb]\nk = 4\n[schedule]\nlast = \
                      3\nsteps = []\n[test]\nepisodes = 40\n[teacher]\nepisodes = 90\npopulation = 8\nsigma = 1.0\n";

fn config(env: &str, text: &str) -> RunConfig {
    RunConfig::build(Some(env), Some(("teacher.toml", text)), None).unwrap()
}

fn spec(id: &str) -> EnvSpec {
    envs::make(id).unwrap().spec().clone()
}

/// A real embedded evaluator that records every batch's jobs (policy hash, seed).
struct Recording {
    inner: EmbeddedEvaluator,
    batches: Mutex<Vec<Vec<(String, u64)>>>,
}

impl Evaluator for Recording {
    fn evaluate(&self, env: &EnvSpec, jobs: &[EpisodeJob]) -> Result<Vec<EpisodeResult>, EvalError> {
        let batch = jobs.iter().map(|j| (j.policy.hash().to_string(), j.seed)).collect();
        self.batches.lock().unwrap().push(batch);
        self.inner.evaluate(env, jobs)
    }
    fn describe(&self) -> String {
        self.inner.describe()
    }
}

/// What the teacher of `cfg` alone gives in `env`, on its own evaluator.
fn taught(cfg: &RunConfig, env: &EnvSpec) -> teacher::Taught<Team> {
    let shape = Shape::of(env);
    let template: Team = teacher::template(&shape, &cfg.tree).unwrap();
    let eval = EmbeddedEvaluator::new(2);
    teacher::teach(&template, &shape, &cfg.teacher, cfg.seed, &mut |jobs: Vec<
        EpisodeJob,
    >| {
        eval.evaluate(env, &jobs)
    })
    .unwrap()
}

fn hash_of(g: &Team, shape: &Shape) -> String {
    PolicyCode::new(Genome::compile(g, shape).unwrap().encode())
        .hash()
        .to_string()
}

#[test]
fn the_teacher_plays_whole_generations_on_common_seeds_and_its_policies_are_in_generation_0() {
    let cfg = config("CartPole-v1", TAUGHT);
    let env = spec("CartPole-v1");
    let eval = Recording {
        inner: EmbeddedEvaluator::new(2),
        batches: Mutex::new(Vec::new()),
    };
    let run = finished_run_on(&cfg, "teacher-batches", &eval).run;
    let batches = eval.batches.into_inner().unwrap();
    // 11 generations of 8 candidates, one episode each, one batch per generation, before anything else.
    assert_eq!(cfg.teacher.max_episodes(), 88);
    for (t, batch) in batches[..11].iter().enumerate() {
        assert_eq!(batch.len(), 8, "generation {t}");
        let expected = seeds::teacher_seed(cfg.seed, t as u64, 0);
        assert!(
            batch.iter().all(|(_, s)| *s == expected),
            "generation {t}: every candidate on the same seed"
        );
    }
    let teacher_seeds: HashSet<u64> = (0..11).map(|t| seeds::teacher_seed(cfg.seed, t, 0)).collect();
    assert!(
        batches[11..].iter().flatten().all(|(_, s)| !teacher_seeds.contains(s)),
        "no other episode plays a teacher's seed"
    );
    // The teacher's policies are in generation 0's pool: its first batches after the teacher's play them.
    let shape = Shape::of(&env);
    let t = taught(&cfg, &env);
    assert_eq!(t.spend.episodes, 88);
    assert_eq!(t.generations, 11);
    assert!(!t.genomes.is_empty());
    let played: HashSet<&str> = batches[11..].iter().flatten().map(|(h, _)| h.as_str()).collect();
    for g in &t.genomes {
        assert!(
            played.contains(hash_of(g, &shape).as_str()),
            "a taught policy was not evaluated"
        );
    }
    // Its episodes are the run's: every episode the evaluator ran is in run.json.
    let all: u64 = batches.iter().map(|b| b.len() as u64).sum();
    assert_eq!(run.episodes, all);
    let without = config("CartPole-v1", &TAUGHT.replace("episodes = 90", "episodes = 0"));
    assert!(without.teacher.is_off());
    let plain = finished_run(&without, "teacher-off", 2).run;
    assert_eq!(
        run.train_episodes,
        plain.train_episodes + 88,
        "the same generations plus the teacher's episodes"
    );
}

#[test]
fn a_taught_run_is_the_same_on_any_thread_count_and_after_a_stop_and_resume() {
    let cfg = config("Pendulum-v1", &TAUGHT.replace("seed = 17", "seed = 4"));
    let one = finished_run(&cfg, "teacher-threads", 1);
    let two = finished_run(&cfg, "teacher-threads", 2);
    assert_eq!(one.front, two.front);
    assert_eq!(one.policy, two.policy);
    // Stopped after generation 0 (the teacher's), resumed on another thread count.
    let resumed = stopped_and_resumed(&cfg, 0, "teacher-cut");
    assert_eq!(resumed.front, one.front);
    assert_eq!(resumed.policy, one.policy);
}

#[test]
fn on_cartpole_the_teacher_finds_a_linear_policy_that_balances() {
    let cfg = config(
        "CartPole-v1",
        &TAUGHT.replace("episodes = 90\npopulation = 8\n", "episodes = 800\npopulation = 16\n"),
    );
    let env = spec("CartPole-v1");
    let t = taught(&cfg, &env);
    assert_eq!(t.generations, 50);
    let mean = t.genomes[0].clone();
    // The policy is a weighted sum of the four observations: 4 constants, read back as the gains.
    assert_eq!(mean.constants().len(), 4);
    let shape = Shape::of(&env);
    let code = Arc::new(PolicyCode::new(Genome::compile(&mean, &shape).unwrap().encode()));
    let jobs: Vec<EpisodeJob> = (0..50)
        .map(|e| EpisodeJob {
            policy: code.clone(),
            seed: seeds::test_seed(cfg.seed, 0, e),
            descriptor_indices: Vec::new(),
        })
        .collect();
    let results = EmbeddedEvaluator::new(2).evaluate(&env, &jobs).unwrap();
    let mean_return = results.iter().map(|r| r.episode_return).sum::<f64>() / 50.0;
    assert!(
        mean_return >= 475.0,
        "the taught policy returns {mean_return} on fresh episodes"
    );
}

#[test]
fn what_the_teacher_cannot_serve_is_refused_naming_the_key() {
    let refused = |env: &str, text: &str| {
        RunConfig::build(Some(env), Some(("t.toml", text)), None)
            .unwrap_err()
            .to_string()
    };
    let err = refused(
        "CartPole-v1",
        "[genome]\nkind = \"linear\"\n[teacher]\nepisodes = 100\n",
    );
    assert!(
        err.starts_with("teacher.episodes = 100:") && err.contains("linear GP"),
        "{err}"
    );
    let err = refused("CartPole-v1", "[teacher]\nepisodes = 10\n");
    assert!(
        err.starts_with("teacher.episodes = 10: buys no CMA-ES generation"),
        "{err}"
    );
    let err = refused("CartPole-v1", "[teacher]\nepisodes = 100\npopulation = 2\n");
    assert!(err.starts_with("teacher.population = 2:"), "{err}");
    let err = refused("CartPole-v1", "[teacher]\nepisodes = 100\nsigma = -1.0\n");
    assert!(err.starts_with("teacher.sigma = -1:"), "{err}");
    let err = refused("CartPole-v1", "[teacher]\nepisodes = 100\nlearning_rate = 1.0\n");
    assert!(err.contains("learning_rate"), "{err}");
    // Off, the section is left out of the configuration file, as before it existed.
    let off = config("CartPole-v1", "");
    assert_eq!(off.teacher, TeacherConfig::default());
    assert!(!off.to_toml().unwrap().contains("[teacher]"));
    let on = config("CartPole-v1", "[teacher]\nepisodes = 100\n");
    assert!(on.to_toml().unwrap().contains("[teacher]\nepisodes = 100\n"));
    // An environment with too many gains is refused when the run starts, before any episode.
    let many = teacher::template::<Team>(
        &Shape {
            n_inputs: 400,
            kind: gprl_core::bytecode::ActionKind::Continuous,
            n_outputs: 3,
        },
        &on.tree,
    )
    .unwrap_err()
    .to_string();
    assert!(many.contains("1200 gains, more than the 1000"), "{many}");
}
