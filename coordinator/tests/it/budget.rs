//! Episode budgets (`[budget] episodes`, `gprl train --episodes N`): the run gets the most generations whose
//! episodes, with the final phase's most, fit in the budget, and what it spends (training, validation, tuning;
//! the test apart) never exceeds it, whatever the genome and the final phase; a budget that buys nothing, one
//! given beside `evolution.generations`, and one with MAP-Elites are refused naming the key.

use crate::common::finished_run;
use gprl_engine::config::{ConfigError, RunConfig};

/// A small configuration for `env_id` with the budget `episodes` and the extra TOML `extra`.
fn config(env_id: &str, genome: &str, episodes: u64, extra: &str) -> Result<RunConfig, ConfigError> {
    let text = format!(
        "seed = 11\n[genome]\nkind = \"{genome}\"\n[evolution]\nmu = 12\nlambda = 12\n[ucb]\nk = 4\n[schedule]\nlast = \
         2\nsteps = []\n[test]\nepisodes = 10\n[budget]\nepisodes = {episodes}\n{extra}"
    );
    RunConfig::build(Some(env_id), Some(("budget.toml", &text)), None)
}

/// Trains `cfg` and returns run.json's spend against the budget, its budget, and its training episodes.
fn spend(cfg: &RunConfig, name: &str) -> (u64, u64, u64) {
    let run = finished_run(cfg, &format!("budget-{name}"), 2).run;
    assert_eq!(
        run.budget_spent,
        run.train_episodes + run.validation_episodes + run.tuning_episodes,
        "{name}"
    );
    (run.budget_spent, run.budget_episodes, run.train_episodes)
}

/// The error of the configuration `text` for `env_id`.
fn refused(env_id: &str, text: &str) -> String {
    RunConfig::build(Some(env_id), Some(("b.toml", text)), None)
        .unwrap_err()
        .to_string()
}

#[test]
fn a_budget_buys_the_most_generations_that_fit_and_is_never_exceeded() {
    let cases = [
        ("CartPole-v1", "tree", ""),
        ("Acrobot-v1", "linear", ""),
        // Validation and tuning of the final front count in the budget too.
        (
            "Pendulum-v1",
            "tree",
            "[validation]\nepisodes = 5\n[tuning]\nmembers = 2\niterations = 3\nepisodes = 2\n",
        ),
    ];
    for (env_id, genome, extra) in cases {
        // A budget just above what 3 generations can take: it buys exactly 3.
        let probe = config(env_id, genome, u64::MAX / 4, extra).unwrap();
        let budget = probe.most_episodes(3) + 5;
        let cfg = config(env_id, genome, budget, extra).unwrap();
        assert_eq!(cfg.evolution.generations, 3, "{env_id}");
        assert!(
            cfg.most_episodes(4) > budget,
            "{env_id}: a fourth generation would not fit"
        );
        let (spent, recorded, training) = spend(&cfg, env_id);
        assert_eq!(recorded, budget, "{env_id}");
        assert!(spent <= budget, "{env_id}: spent {spent} of a budget of {budget}");
        // The training spends what its three generations plan, to the episode.
        let e = &cfg.evolution;
        assert_eq!(
            training,
            cfg.schedule.total_episodes(3, e.mu, e.lambda, cfg.ucb.k),
            "{env_id}"
        );
    }
}

#[test]
fn a_budget_that_buys_nothing_or_says_what_generations_do_is_refused() {
    let err = config("CartPole-v1", "tree", 30, "").unwrap_err().to_string();
    assert!(
        err.starts_with("budget.episodes = 30: buys no generation after the initial one"),
        "{err}"
    );
    let err = refused(
        "CartPole-v1",
        "[budget]\nepisodes = 100000\n[evolution]\ngenerations = 40\n",
    );
    assert!(
        err.contains("budget.episodes = 100000: decides evolution.generations, which b.toml also gives (40)"),
        "{err}"
    );
    let err = refused(
        "Hopper-v5",
        "[budget]\nepisodes = 100000\n[evolution]\nselection = \"map_elites\"\n",
    );
    assert!(
        err.contains("budget.episodes = 100000: a budget is not planned for MAP-Elites yet"),
        "{err}"
    );
    // Generations set after the budget (the command line's --generations) may not overspend it.
    let mut cfg = config("CartPole-v1", "tree", 5000, "").unwrap();
    cfg.evolution.generations += 100;
    let err = cfg.validate().unwrap_err().to_string();
    assert!(err.contains("more than budget.episodes = 5000"), "{err}");
}

#[test]
fn without_a_budget_the_configuration_is_as_before() {
    let cfg = RunConfig::build(Some("CartPole-v1"), None, None).unwrap();
    assert!(cfg.budget.is_off());
    assert!(!cfg.to_toml().unwrap().contains("[budget]"));
    assert_eq!(cfg.evolution.generations, 500);
}
