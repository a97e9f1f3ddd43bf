//! `[evaluation] common_seeds`: in each generation the j-th episode of every policy has the same seed (paired
//! comparisons), another one in each generation (rotation); the run stays a function of its seed for any number
//! of threads, and off, the configuration file and the seeds are as before.

use std::collections::HashMap;
use std::sync::Mutex;

use crate::common::{finished_run, finished_run_on, stopped_and_resumed};
use gprl_coordinator::embedded::EmbeddedEvaluator;
use gprl_core::envs::EnvSpec;
use gprl_engine::config::RunConfig;
use gprl_engine::eval::{EpisodeJob, EpisodeResult, EvalError, Evaluator};
use gprl_engine::seeds;

/// Generations of the test runs (after the initial one).
const GENERATIONS: u32 = 4;

/// A small configuration for `env_id` and `genome`, with the extra TOML `extra`.
fn config(env_id: &str, genome: &str, extra: &str) -> RunConfig {
    let text = format!(
        "seed = 23\n[genome]\nkind = \"{genome}\"\n[evolution]\nmu = 10\nlambda = 10\ngenerations = {GENERATIONS}\n\
         [ucb]\nk = 4\n[schedule]\nlast = 3\nsteps = []\n[test]\nepisodes = 10\n{extra}"
    );
    RunConfig::build(Some(env_id), Some(("crn.toml", &text)), None).unwrap()
}

/// A real embedded evaluator that keeps the seed of every job it ran.
struct SeedLog {
    /// The real evaluator.
    inner: EmbeddedEvaluator,
    /// Every job's seed, in the order run.
    seeds: Mutex<Vec<u64>>,
}

impl Evaluator for SeedLog {
    fn evaluate(&self, env: &EnvSpec, jobs: &[EpisodeJob]) -> Result<Vec<EpisodeResult>, EvalError> {
        self.seeds.lock().unwrap().extend(jobs.iter().map(|j| j.seed));
        self.inner.evaluate(env, jobs)
    }
    fn describe(&self) -> String {
        self.inner.describe()
    }
}

#[test]
fn a_generations_policies_share_their_episodes_seeds_and_the_run_is_a_function_of_its_seed() {
    for (env_id, genome) in [("CartPole-v1", "tree"), ("Pendulum-v1", "linear")] {
        let cfg = config(env_id, genome, "[evaluation]\ncommon_seeds = true\n");
        let one = finished_run(&cfg, &format!("crn-{env_id}"), 1);
        let two = finished_run(&cfg, &format!("crn-{env_id}"), 2);
        assert_eq!(one.front, two.front, "{env_id}");
        assert_eq!(one.policy, two.policy, "{env_id}");

        let log = SeedLog {
            inner: EmbeddedEvaluator::new(2),
            seeds: Mutex::new(Vec::new()),
        };
        let logged = finished_run_on(&cfg, &format!("crn-log-{env_id}"), &log);
        assert_eq!(logged.front, one.front, "{env_id}");
        // Every training seed is the j-th common seed of a generation; count the jobs of each (g, j).
        let common: HashMap<u64, (u32, u64)> = (0..=GENERATIONS)
            .flat_map(|g| (0..1000).map(move |j| (seeds::common_train_seed(cfg.seed, g, j), (g, j))))
            .collect();
        let mut jobs: HashMap<(u32, u64), u64> = HashMap::new();
        let mut training = 0u64;
        for seed in log.seeds.into_inner().unwrap() {
            if let Some(&gj) = common.get(&seed) {
                *jobs.entry(gj).or_default() += 1;
                training += 1;
            }
        }
        assert_eq!(
            training, logged.run.train_episodes,
            "{env_id}: a training seed outside the common ones"
        );
        for g in 0..=GENERATIONS {
            // Each new policy's first episode (all of them in generation 0, the λ offspring after it) has the
            // generation's first seed: they are compared on the same initial state.
            let new = if g == 0 { cfg.evolution.mu } else { cfg.evolution.lambda } as u64;
            assert!(
                jobs.get(&(g, 0)).copied().unwrap_or(0) >= new,
                "{env_id}: generation {g}: {jobs:?}"
            );
            // A seed played by several policies in one generation, again in the bandit's rounds.
            assert!(
                jobs.get(&(g, 1)).copied().unwrap_or(0) >= 2,
                "{env_id}: generation {g}: {jobs:?}"
            );
        }

        // Off, the same configuration draws each policy's own seeds: another run.
        let off = finished_run(&config(env_id, genome, ""), &format!("crn-off-{env_id}"), 1);
        assert_ne!(off.front, one.front, "{env_id}: the option changed nothing");
    }
}

#[test]
fn without_the_option_the_configuration_file_is_as_before() {
    let cfg = RunConfig::build(Some("Pendulum-v1"), None, None).unwrap();
    assert!(!cfg.evaluation.common_seeds);
    assert!(!cfg.to_toml().unwrap().contains("[evaluation]"));
    let on = config("CartPole-v1", "tree", "[evaluation]\ncommon_seeds = true\n");
    assert!(on.to_toml().unwrap().contains("common_seeds = true"));
}

#[test]
fn a_run_with_common_seeds_and_a_budget_resumes_to_the_uninterrupted_result() {
    // Common seeds, a budget and validation past the front: everything a generation and the final phase draw
    // is a function of the checkpoint.
    let text = "seed = 29\n[evolution]\nmu = 10\nlambda = 10\n[ucb]\nk = 4\n[schedule]\nlast = 3\nsteps = []\n[test]\n\
                episodes = 10\n[evaluation]\ncommon_seeds = true\n[validation]\nepisodes = 10\npopulation = true\n\
                [budget]\nepisodes = 700\nfinalists = 2\n";
    let cfg = RunConfig::build(Some("Pendulum-v1"), Some(("resume.toml", text)), None).unwrap();
    let whole = finished_run(&cfg, "crn-whole", 2);
    let resumed = stopped_and_resumed(&cfg, 3, "crn-cut");
    assert_eq!(resumed.front, whole.front);
    assert_eq!(resumed.policy, whole.policy);
    assert!(cfg.evolution.generations > 3, "the cut is inside the run");
}
