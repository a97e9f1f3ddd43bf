//! Episode budgets (`[budget] episodes`, `gprl train --episodes N`): the run gets the most generations whose
//! episodes, with the final phase's most, fit in the budget, and what it spends (training, validation, tuning;
//! the test apart) never exceeds it, whatever the genome and the final phase; a budget that buys nothing, one
//! given beside `evolution.generations`, and one with MAP-Elites are refused naming the key.

use crate::common::finished_run;
use gprl_engine::config::{ConfigError, RunConfig, presets};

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
        // CartPole-v1's preset for a small budget validates (presets::for_budget): off here, as at any budget.
        ("CartPole-v1", "tree", "[validation]\nepisodes = 0\n"),
        ("Acrobot-v1", "linear", ""),
        // So do the linear teacher's episodes (`[teacher]`, 5 CMA-ES generations of 8).
        (
            "CartPole-v1",
            "tree",
            "[validation]\nepisodes = 0\n[teacher]\nepisodes = 40\npopulation = 8\n",
        ),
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
        // The training spends what its three generations plan, and the teacher's, to the episode.
        let e = &cfg.evolution;
        assert_eq!(
            training,
            cfg.schedule.total_episodes(3, e.mu, e.lambda, cfg.ucb.k) + cfg.teacher.max_episodes(),
            "{env_id}"
        );
    }
}

#[test]
fn a_budget_that_buys_nothing_or_less_than_the_files_generations_is_refused() {
    let err = config("CartPole-v1", "tree", 30, "").unwrap_err().to_string();
    assert!(
        err.starts_with("budget.episodes = 30: buys no generation after the initial one"),
        "{err}"
    );
    // A file that gives both keeps its generations where the budget covers them (a budgeted run's own
    // config.toml, one ended early by `--time` included), and is refused where it does not.
    let both = RunConfig::build(
        Some("CartPole-v1"),
        Some(("b.toml", "[budget]\nepisodes = 100000\n[evolution]\ngenerations = 40\n")),
        None,
    )
    .unwrap();
    assert_eq!((both.evolution.generations, both.budget.episodes), (40, 100_000));
    let err = refused(
        "CartPole-v1",
        "[budget]\nepisodes = 10000\n[evolution]\ngenerations = 400\n",
    );
    assert!(
        err.contains("evolution.generations = 400: can spend up to")
            && err.contains("more than budget.episodes = 10000"),
        "{err}"
    );
    // A budgeted run's written configuration reads back as itself.
    let run = config("CartPole-v1", "tree", 5000, "").unwrap();
    let again = RunConfig::build(None, Some(("config.toml", &run.to_toml().unwrap())), None).unwrap();
    assert_eq!(again, run);
    // A budget from the command line decides the generations over a file's, as it always has.
    let cli = RunConfig::build_with(
        Some("CartPole-v1"),
        None,
        Some(("b.toml", "[evolution]\ngenerations = 40\n")),
        None,
        Some(10_000),
    )
    .unwrap();
    assert_ne!(cli.evolution.generations, 40);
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

#[test]
fn every_classic_preset_fits_a_tenth_of_the_papers_budget() {
    // The paper's episodes per run, a tenth of each: the presets that validate (and tune) their final front
    // reserve that phase for `budget.finalists` policies, not for a front as large as μ (250 here for
    // MountainCarContinuous-v0, whose reserve alone was 135 730 episodes).
    for (env_id, budget) in [
        ("CartPole-v1", 10_000u64),
        ("Acrobot-v1", 20_000),
        ("MountainCarContinuous-v0", 90_000),
        ("Pendulum-v1", 110_000),
    ] {
        let text = format!("[budget]\nepisodes = {budget}\n");
        let cfg = RunConfig::build(Some(env_id), Some(("tenth.toml", &text)), None)
            .unwrap_or_else(|e| panic!("{env_id} at {budget}: {e}"));
        assert!(
            cfg.evolution.generations >= 20 && cfg.most_episodes(cfg.evolution.generations) <= budget,
            "{env_id}: {} generations",
            cfg.evolution.generations
        );
    }
    let err = refused(
        "Pendulum-v1",
        "[budget]\nepisodes = 100000\nfinalists = 0\n[validation]\nepisodes = 10\n",
    );
    assert!(err.contains("budget.finalists = 0: must be at least 1"), "{err}");
}

#[test]
fn the_final_phase_validates_in_the_picks_order_only_what_the_budget_has_left() {
    // The budget reserves validation for one finalist and leaves 5 episodes besides: the front (several
    // distinct policies, as the same run without a budget shows) cannot all be validated, so the final phase
    // validates the pick's first choice only.
    let text = |budget: &str| {
        format!(
            "seed = 11\n[evolution]\nmu = 12\nlambda = 12\n[ucb]\nk = 4\n[schedule]\nlast = 2\nsteps = []\n[test]\n\
             episodes = 10\n[validation]\nepisodes = 20\n{budget}"
        )
    };
    let build = |budget: &str| RunConfig::build(Some("Pendulum-v1"), Some(("left.toml", &text(budget))), None).unwrap();
    let mut unlimited = build("");
    unlimited.evolution.generations = 3;
    let whole_front = finished_run(&unlimited, "whole", 2).run;
    assert!(
        whole_front.validation_episodes >= 40,
        "the front must hold more policies than the reserve for this test to say anything"
    );
    let budget = build("[budget]\nepisodes = 1000000000\nfinalists = 1\n").most_episodes(3) + 5;
    let cfg = build(&format!("[budget]\nepisodes = {budget}\nfinalists = 1\n"));
    assert_eq!(cfg.evolution.generations, 3);
    let (one, two) = (finished_run(&cfg, "left", 1), finished_run(&cfg, "left", 2));
    assert_eq!(one.front, two.front);
    assert_eq!(one.policy, two.policy);
    let run = two.run;
    assert_eq!(run.train_episodes, whole_front.train_episodes, "the same training");
    assert_eq!(run.validation_episodes, 20, "one finalist validated");
    assert!(run.budget_spent <= budget, "spent {} of {budget}", run.budget_spent);
}

#[test]
fn validating_the_population_reaches_past_the_front_and_stays_a_function_of_the_seed() {
    let text = |extra: &str| {
        format!(
            "seed = 11\n[evolution]\nmu = 12\nlambda = 12\ngenerations = 3\n[ucb]\nk = 4\n[schedule]\nlast = 2\nsteps \
             = []\n[test]\nepisodes = 10\n[validation]\nepisodes = 20\n{extra}"
        )
    };
    let build = |extra: &str| RunConfig::build(Some("Pendulum-v1"), Some(("pop.toml", &text(extra))), None).unwrap();
    let front = finished_run(&build(""), "pop-front", 1).run;
    let cfg = build("population = true\n");
    let one = finished_run(&cfg, "pop", 1);
    let two = finished_run(&cfg, "pop", 2);
    assert_eq!(one.front, two.front);
    assert_eq!(one.policy, two.policy);
    assert_eq!(one.run.train_episodes, front.train_episodes, "the same training");
    assert!(
        one.run.validation_episodes > front.validation_episodes,
        "the population's {} validation episodes against the front's {}",
        one.run.validation_episodes,
        front.validation_episodes
    );
    assert_eq!(one.run.validation_episodes % 20, 0);
    assert!(one.run.validation_episodes <= 20 * 12);
    // Off, the configuration file is as before.
    assert!(!build("").to_toml().unwrap().contains("population"));
}

#[test]
fn a_budget_chooses_the_preset_for_it_and_a_file_still_has_the_last_word() {
    let preset = RunConfig::build(Some("CartPole-v1"), None, None).unwrap();
    let budgeted = |file: &str, episodes: u64| {
        RunConfig::build_with(Some("CartPole-v1"), None, Some(("b.toml", file)), None, Some(episodes)).unwrap()
    };
    let cfg = budgeted("", 10_000);
    assert_eq!(cfg.budget.episodes, 10_000);
    assert!(preset.validation.is_off());
    assert_eq!(
        (cfg.validation.episodes, cfg.validation.population),
        (100, true),
        "the budget's preset"
    );
    // At most a tenth of the budget goes to validation: 10 finalists of 50 episodes at 5000.
    assert_eq!(budgeted("", 5000).validation.episodes, 50);
    // The same budget from the file gives the same configuration as from the flag.
    assert_eq!(
        RunConfig::build(
            Some("CartPole-v1"),
            Some(("b.toml", "[budget]\nepisodes = 10000\n")),
            None
        )
        .unwrap(),
        cfg
    );
    // A file's keys are layered over the budget's preset: restating the preset's gives it back.
    let off = budgeted("[validation]\nepisodes = 0\npopulation = false\n", 10_000);
    assert_eq!(off.validation, preset.validation);
    // A budget that buys the preset's whole run leaves the preset as it is.
    let large = preset.most_episodes(preset.evolution.generations) + 1;
    let big = RunConfig::build_with(Some("CartPole-v1"), None, None, None, Some(large)).unwrap();
    assert_eq!(big.validation, preset.validation);
    assert_eq!(big.pick, preset.pick);
    let err = RunConfig::build_with(Some("CartPole-v1"), None, None, None, Some(0))
        .unwrap_err()
        .to_string();
    assert!(
        err.starts_with("budget.episodes = 0: a budget must be at least 1 episode"),
        "{err}"
    );
}

#[test]
fn inverted_double_pendulum_tunes_constants_under_a_budget_and_still_fits_it() {
    let preset = RunConfig::build(Some("InvertedDoublePendulum-v5"), None, None).unwrap();
    assert_eq!(preset.tuning.members, 0);
    assert!(preset.validation.is_off());
    let cfg = RunConfig::build_with(Some("InvertedDoublePendulum-v5"), None, None, None, Some(30_000)).unwrap();
    assert_eq!(cfg.tuning, presets::BUDGET_IDP_TUNING);
    assert_eq!(cfg.validation.episodes, presets::BUDGET_IDP_VALIDATION);
    // The reserve for validation and tuning comes out of the generations, and the whole plan fits.
    assert!(cfg.most_episodes(cfg.evolution.generations) <= 30_000);
    assert!(
        cfg.evolution.generations < 32,
        "fewer generations than the preset's 32 at this budget"
    );
    // The linear teacher takes a fifth of this small budget (a test of its own in the engine's config tests);
    // without it the tuned plan buys at least 25.
    assert_eq!(cfg.teacher.episodes, 6_000);
    assert!(cfg.evolution.generations >= 20);
    let mut untaught = cfg.clone();
    untaught.teacher.episodes = 0;
    untaught.fit_budget().unwrap();
    assert!(untaught.evolution.generations >= 25);
    // At 1% of the paper's episodes the tuning would leave no generation after the initial one: the preset
    // without it runs instead (one generation beside the teacher's 600 episodes, two without them), where the
    // tuned plan would be refused.
    let small = RunConfig::build_with(Some("InvertedDoublePendulum-v5"), None, None, None, Some(3_000)).unwrap();
    assert_eq!((small.tuning.members, small.validation.is_off()), (0, true));
    assert_eq!((small.teacher.episodes, small.evolution.generations), (600, 1));
    let mut small_untaught = small.clone();
    small_untaught.teacher.episodes = 0;
    small_untaught.fit_budget().unwrap();
    assert_eq!(small_untaught.evolution.generations, 2);
    assert!(small_untaught.most_episodes(2) <= 3_000);
    let mut tuned = small_untaught.clone();
    tuned.tuning = presets::BUDGET_IDP_TUNING;
    tuned.validation.episodes = presets::BUDGET_IDP_VALIDATION;
    assert!(tuned.fit_budget().is_err(), "the tuned plan does not fit 3e3");
}
