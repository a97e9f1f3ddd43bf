//! `[evaluation] cull_duplicates`: offspring whose bytecode a policy of the pool already has are not simulated,
//! so a generation spends one first episode less per culled offspring (the bandit's T·k are the same), the run
//! counts them in `run.json`, and its result is the same for any number of threads; off, the configuration
//! file is as before.

use crate::common::finished_run;
use gprl_engine::config::RunConfig;

/// A small configuration for `env_id` and `genome` with the duplicates culled.
fn config(env_id: &str, genome: &str) -> RunConfig {
    let text = format!(
        "seed = 21\n[genome]\nkind = \"{genome}\"\n[evolution]\nmu = 16\nlambda = 16\ngenerations = 12\n[ucb]\nk = \
         4\n[schedule]\nlast = 2\nsteps = []\n[test]\nepisodes = 10\n[evaluation]\ncull_duplicates = true\n"
    );
    RunConfig::build(Some(env_id), Some(("cull.toml", &text)), None).unwrap()
}

#[test]
fn culled_offspring_save_their_first_episodes_and_the_run_stays_a_function_of_its_seed() {
    for (env_id, genome) in [("CartPole-v1", "tree"), ("Acrobot-v1", "linear")] {
        let cfg = config(env_id, genome);
        let one = finished_run(&cfg, env_id, 1);
        let two = finished_run(&cfg, env_id, 2);
        assert_eq!(one.front, two.front, "{env_id}");
        assert_eq!(one.policy, two.policy, "{env_id}");
        let run = &one.run;
        assert!(
            run.culled_offspring > 0,
            "{env_id}: no duplicate in 12 generations of 16 offspring"
        );
        let e = &cfg.evolution;
        let planned = cfg.schedule.total_episodes(e.generations, e.mu, e.lambda, cfg.ucb.k);
        assert_eq!(run.train_episodes, planned - run.culled_offspring, "{env_id}");
    }
}

#[test]
fn without_the_option_the_configuration_file_is_as_before() {
    let cfg = RunConfig::build(Some("CartPole-v1"), None, None).unwrap();
    assert!(cfg.evaluation.is_off());
    assert!(!cfg.to_toml().unwrap().contains("[evaluation]"));
    assert!(
        config("CartPole-v1", "tree")
            .to_toml()
            .unwrap()
            .contains("[evaluation]\ncull_duplicates = true")
    );
}
