//! The run configuration: presets, TOML merging, and errors that name the key and line.

use gprl_engine::config::presets;
use gprl_engine::config::{ConfigError, RunConfig};
use gprl_engine::eval::schedule::Schedule;
use gprl_engine::finish::pick::{PICK_FORMS, PickConfig, PickRule};
use gprl_engine::genome::tree::FunctionSet;

fn build(env: Option<&str>, text: &str) -> Result<RunConfig, ConfigError> {
    RunConfig::build(env, Some(("run.toml", text)), None)
}

/// The message of the error `text` gives for CartPole-v1.
fn cartpole_error(text: &str) -> String {
    build(Some("CartPole-v1"), text).unwrap_err().to_string()
}

#[test]
fn presets_follow_the_paper() {
    let c = RunConfig::build(Some("CartPole-v1"), None, None).unwrap();
    assert_eq!(
        (c.evolution.mu, c.evolution.lambda, c.evolution.generations),
        (100, 100, presets::CLASSIC_CONTROL_GENERATIONS)
    );
    assert_eq!(presets::CLASSIC_CONTROL_GENERATIONS, 500, "the paper's Table 3");
    assert_eq!(c.schedule, Schedule::classic_control());
    assert_eq!(c.tree.function_set, FunctionSet::Classic);
    assert_eq!((c.ucb.k, c.ucb.c), (16, std::f64::consts::SQRT_2));
    assert_eq!(c.ucb.lag, 0, "the paper's sequential rounds unless asked");
    assert_eq!(build(Some("CartPole-v1"), "[ucb]\nlag = 15\n").unwrap().ucb.lag, 15);
    assert_eq!(c.test.episodes, 1000);
    assert_eq!(c.pick.rule, PickRule::Tolerance(0.02));
    for env in ["Acrobot-v1", "MountainCar-v0", "Pendulum-v1"] {
        let p = presets::preset(env);
        assert_eq!((p.evolution.mu, p.evolution.generations), (100, 500), "{env}");
        assert_eq!(p.schedule, Schedule::classic_control(), "{env}");
    }
    // The authors' code's 200 generations, the documented option, is one key of a config file away.
    let code = build(Some("CartPole-v1"), "[evolution]\ngenerations = 200\n").unwrap();
    assert_eq!(code.evolution.generations, presets::CODE_CLASSIC_CONTROL_GENERATIONS);
    let episodes = |g| c.schedule.total_episodes(g, 100, 100, 16);
    assert_eq!(
        (episodes(200), episodes(500)),
        (69_700, 339_700),
        "the figures of the presets doc"
    );
    let m = presets::preset("MountainCarContinuous-v0");
    assert_eq!(
        (m.evolution.mu, m.evolution.lambda, m.evolution.generations),
        (250, 500, 300)
    );
    assert_eq!(m.schedule, Schedule::mountain_car_continuous());
    let h = presets::preset("Hopper-v5");
    assert_eq!((h.evolution.mu, h.evolution.generations), (500, 2000));
    assert_eq!(h.tree.function_set, FunctionSet::Extended);
}

#[test]
fn a_file_merges_over_the_preset_key_by_key() {
    let text = "seed = 9\npick = \"knee\"\n[evolution]\nmu = 10\n[schedule]\nlast = 3\n[tree]\nmax_height = 8\n";
    let c = build(Some("Pendulum-v1"), text).unwrap();
    assert_eq!(c.env.id, "Pendulum-v1");
    assert_eq!(c.seed, 9);
    assert_eq!(
        (c.evolution.mu, c.evolution.lambda),
        (10, 100),
        "lambda stays the preset's"
    );
    assert_eq!(c.schedule.last, 3);
    assert_eq!(
        c.schedule.steps,
        Schedule::classic_control().steps,
        "untouched keys keep the preset"
    );
    assert_eq!(c.pick.rule, PickRule::Knee);
    assert_eq!(c.tree.max_height, 8);
    assert_eq!(c.tree.init_depth_max, 4);
    // The file can name the environment; --env wins over it; --seed wins over the file's seed.
    let f = build(None, "[env]\nid = \"Acrobot-v1\"\n").unwrap();
    assert_eq!(f.env.id, "Acrobot-v1");
    let o = RunConfig::build(
        Some("CartPole-v1"),
        Some(("run.toml", "seed = 4\n[env]\nid = \"Acrobot-v1\"\n")),
        Some(5),
    )
    .unwrap();
    assert_eq!((o.env.id.as_str(), o.seed), ("CartPole-v1", 5));
    let tol = build(Some("CartPole-v1"), "pick = { tolerance = 0.1 }\n").unwrap();
    assert_eq!(tol.pick.rule, PickRule::Tolerance(0.1));
}

#[test]
fn pick_is_one_top_level_value_in_each_documented_form() {
    let pick = |text: &str| {
        build(Some("CartPole-v1"), text)
            .unwrap_or_else(|e| panic!("{text:?}: {e}"))
            .pick
    };
    let with = |rule: PickRule, min_evaluations: f64| PickConfig { rule, min_evaluations };
    let cases = [
        ("pick = \"knee\"\n", with(PickRule::Knee, 0.8)),
        ("pick = \"best\"\n", with(PickRule::Best, 0.8)),
        ("pick = { tolerance = 0.05 }\n", with(PickRule::Tolerance(0.05), 0.8)),
        ("pick = { tolerance = 0 }\n", with(PickRule::Tolerance(0.0), 0.8)),
        (
            "pick = { tolerance = 0.02, min_evaluations = 0.5 }\n",
            with(PickRule::Tolerance(0.02), 0.5),
        ),
        (
            "pick = { rule = \"knee\", min_evaluations = 1 }\n",
            with(PickRule::Knee, 1.0),
        ),
        ("pick = { rule = \"best\" }\n", with(PickRule::Best, 0.8)),
        // Only the floor: the default rule (tolerance 0.02).
        (
            "pick = { min_evaluations = 0.6 }\n",
            with(PickRule::Tolerance(0.02), 0.6),
        ),
        // The same tables as sections, and the form configurations written before this one used.
        ("[pick]\nrule = \"knee\"\n", with(PickRule::Knee, 0.8)),
        ("[pick]\ntolerance = 0.1\n", with(PickRule::Tolerance(0.1), 0.8)),
        (
            "[pick]\nrule = { tolerance = 0.1 }\nmin_evaluations = 0.7\n",
            with(PickRule::Tolerance(0.1), 0.7),
        ),
    ];
    for (text, expect) in cases {
        assert_eq!(pick(text), expect, "{text:?}");
    }
    // The file's pick replaces the preset's whole: a rule does not inherit the preset's tolerance.
    assert_eq!(pick("[pick]\nrule = \"best\"\n").rule, PickRule::Best);
}

#[test]
fn bad_pick_forms_name_the_key_and_the_accepted_forms() {
    let cases = [
        ("pick = \"median\"\n", "pick = \"median\" is not a rule"),
        ("pick = \"tolerance\"\n", "needs its value"),
        ("pick = 0.02\n", "invalid type"),
        ("pick = { tolerance = \"big\" }\n", "pick.tolerance must be a number"),
        ("pick = { tolerence = 0.05 }\n", "unknown key pick.tolerence"),
        (
            "pick = { rule = \"knee\", tolerance = 0.05 }\n",
            "pick.rule and pick.tolerance",
        ),
        ("pick = { rule = \"median\" }\n", "pick.rule = \"median\" is not a rule"),
        ("pick = { rule = 3 }\n", "pick.rule"),
        ("pick = { rule = { tolerance = 0.1, x = 1 } }\n", "unexpected key `x`"),
    ];
    for (text, needle) in cases {
        let msg = cartpole_error(text);
        assert!(msg.contains(needle), "{text:?} gave {msg:?}");
        assert!(msg.contains("line 1"), "{text:?} gave {msg:?}");
        assert!(!msg.contains("untagged"), "{text:?} gave {msg:?}");
        if needle != "pick.tolerance must be a number" {
            assert!(
                msg.contains(PICK_FORMS),
                "{text:?} does not list the accepted forms: {msg:?}"
            );
        }
    }
    let range = [
        ("pick = { tolerance = -0.1 }\n", "pick.tolerance"),
        (
            "pick = { rule = \"knee\", min_evaluations = 1.5 }\n",
            "pick.min_evaluations",
        ),
    ];
    for (text, needle) in range {
        let msg = cartpole_error(text);
        assert!(msg.contains(needle), "{text:?} gave {msg:?}");
    }
}

#[test]
fn unknown_keys_name_the_key_and_line() {
    let err = build(Some("CartPole-v1"), "seed = 1\n[evolution]\nmu = 10\nmuu = 3\n").unwrap_err();
    let msg = err.to_string();
    assert!(matches!(err, ConfigError::Toml { .. }));
    assert!(msg.contains("run.toml"), "{msg}");
    assert!(msg.contains("line 4"), "{msg}");
    assert!(msg.contains("muu"), "{msg}");
    let top = cartpole_error("\n\nthreads = 2\n");
    assert!(top.contains("line 3") && top.contains("threads"), "{top}");
    let section = cartpole_error("[ucbb]\nk = 2\n");
    assert!(section.contains("line 1") && section.contains("ucbb"), "{section}");
    let tree = cartpole_error("[tree]\nmax_heigth = 3\n");
    assert!(tree.contains("line 2") && tree.contains("max_heigth"), "{tree}");
}

#[test]
fn ill_typed_values_name_the_line_and_the_expected_type() {
    let msg = cartpole_error("[evolution]\n\nmu = \"ten\"\n");
    assert!(
        msg.contains("line 3") && msg.contains("mu") && msg.contains("invalid type"),
        "{msg}"
    );
    let msg = cartpole_error("[ucb]\nc = true\n");
    assert!(msg.contains("line 2") && msg.contains("invalid type"), "{msg}");
    let msg = cartpole_error("[pick]\nrule = \"median\"\n");
    assert!(msg.contains("line 2") && msg.contains("median"), "{msg}");
    let msg = cartpole_error("[evolution\n");
    assert!(msg.contains("line 1"), "{msg}");
}

#[test]
fn out_of_range_values_are_rejected() {
    let cases = [
        ("[evolution]\nmu = 0\n", "evolution.mu"),
        (
            "[evolution]\np_crossover = 0.5\np_mutation = 0.9\n",
            "p_crossover + p_mutation",
        ),
        ("[ucb]\nk = 0\n", "ucb.k"),
        ("[ucb]\nc = -1.0\n", "ucb.c"),
        ("[ucb]\nlag = 10001\n", "ucb.lag = 10001: must be at most 10000 rounds"),
        ("[test]\nepisodes = 0\n", "test.episodes"),
        (
            "[[schedule.steps]]\nuntil = 5\nbudget = 1\n[[schedule.steps]]\nuntil = 5\nbudget = 2\n",
            "schedule.steps[1]",
        ),
        ("pick = { min_evaluations = 2.0 }\n", "pick.min_evaluations"),
        ("[tree]\ninit_depth_min = 5\ninit_depth_max = 2\n", "tree.init_depth"),
        // Sizes: bounded before anything is allocated or written (μ = 10¹² used to abort on allocation).
        (
            "[evolution]\nmu = 1000000000000\n",
            "evolution.mu = 1000000000000: must be at least 1 and at most 10000",
        ),
        ("[evolution]\nlambda = 0\n", "evolution.lambda = 0: must be at least 1"),
        ("[evolution]\nlambda = 20000\n", "evolution.lambda = 20000"),
        (
            "[evolution]\nmu = 6000\nlambda = 5000\n",
            "evolution.lambda = 5000: mu + lambda = 11000 is the pool each generation sorts, and must be at most 10000",
        ),
        (
            "[evolution]\ngenerations = 0\n",
            "evolution.generations = 0: must be at least 1 and at most 100000",
        ),
        ("[evolution]\ngenerations = 100001\n", "evolution.generations = 100001"),
    ];
    for (text, needle) in cases {
        let msg = cartpole_error(text);
        assert!(msg.contains(needle), "{text:?} gave {msg:?}");
    }
    assert!(matches!(RunConfig::build(None, None, None), Err(ConfigError::NoEnv)));
    // The bounds themselves are allowed.
    let edge = build(
        Some("CartPole-v1"),
        "[evolution]\nmu = 5000\nlambda = 5000\ngenerations = 100000\n",
    )
    .unwrap();
    assert_eq!(
        (edge.evolution.mu + edge.evolution.lambda, edge.evolution.generations),
        (10_000, 100_000)
    );
    assert_eq!(
        build(Some("CartPole-v1"), "[evolution]\ngenerations = 1\n")
            .unwrap()
            .evolution
            .generations,
        1
    );
}

#[test]
fn printed_config_parses_back_to_itself() {
    let picks = [
        "pick = { tolerance = 0.05 }\n",
        "pick = \"knee\"\n",
        "pick = { rule = \"best\", min_evaluations = 0.25 }\n",
    ];
    for (env, pick) in ["CartPole-v1", "MountainCarContinuous-v0", "Hopper-v5"]
        .into_iter()
        .zip(picks)
    {
        let mut c = RunConfig::build(Some(env), Some(("x.toml", pick)), Some(17)).unwrap();
        c.ucb.c = 0.1 + 0.2; // a value whose shortest form has many digits
        let text = c.to_toml().unwrap();
        let back = build(None, &text).unwrap();
        assert_eq!(back, c, "{text}");
        assert!(text.contains("min_evaluations = "), "the floor is written out: {text}");
    }
}

#[test]
fn env_implementation_defaults_to_auto_and_rejects_unknown_names() {
    let c = RunConfig::build(Some("CartPole-v1"), None, None).unwrap();
    assert_eq!(c.env.implementation, "auto");
    assert!(c.to_toml().unwrap().contains("implementation = \"auto\""));
    let c = build(Some("CartPole-v1"), "[env]\nimplementation = \"gymnasium\"\n").unwrap();
    assert_eq!(c.env.implementation, "gymnasium");
    // A config.toml written before the key existed still loads, as auto.
    let c = build(None, "[env]\nid = \"Acrobot-v1\"\n").unwrap();
    assert_eq!(c.env.implementation, "auto");
    match build(Some("CartPole-v1"), "[env]\nimplementation = \"bullet\"\n") {
        Err(
            e @ ConfigError::Invalid {
                key: "env.implementation",
                ..
            },
        ) => {
            let text = e.to_string();
            assert!(text.contains("bullet") && text.contains("gymnasium"), "{text}");
        }
        other => panic!("expected an env.implementation error, got {other:?}"),
    }
}

#[test]
fn the_authors_code_variation_is_three_keys_away_and_off_leaves_the_written_config_unchanged() {
    use gprl_engine::eval::ucb::Survival;
    use gprl_engine::genome::tree::ConstNoise;
    use gprl_engine::search::Mating;
    let paper = build(Some("Pendulum-v1"), "").unwrap();
    assert_eq!(
        (
            paper.evolution.mating,
            paper.ucb.survival,
            paper.tree.const_noise,
            paper.tree.p_point_mutation
        ),
        (Mating::Tournament, Survival::Mean, ConstNoise::Absolute, 0.0)
    );
    let written = toml::to_string(&paper).unwrap();
    for key in ["mating", "survival", "const_noise", "p_point_mutation"] {
        assert!(!written.contains(key), "{key} is written while off:\n{written}");
    }
    let code = build(
        Some("Pendulum-v1"),
        "[evolution]\nmating = \"random\"\n[ucb]\nsurvival = \"upper_bound\"\n\
         [tree]\np_const_mutation = 0.2\np_point_mutation = 0.32\nconst_sigma = 0.1\nconst_noise = \"relative_all\"\n",
    )
    .unwrap();
    assert_eq!(
        (
            code.evolution.mating,
            code.ucb.survival,
            code.tree.const_noise,
            code.tree.p_point_mutation
        ),
        (Mating::Random, Survival::UpperBound, ConstNoise::RelativeAll, 0.32)
    );
    // Written, it reads back the same.
    let again: RunConfig = toml::from_str(&toml::to_string(&code).unwrap()).unwrap();
    assert_eq!(again, code);
    let err = cartpole_error("[tree]\np_const_mutation = 0.8\np_point_mutation = 0.3\n");
    assert!(err.contains("p_const_mutation + p_point_mutation"), "{err}");
    let err = cartpole_error("[evolution]\nmating = \"roulette\"\n");
    assert!(err.contains("mating") || err.contains("roulette"), "{err}");
}

#[test]
fn the_race_and_the_spread_width_are_two_keys_and_off_leaves_the_written_config_unchanged() {
    use gprl_engine::eval::ucb::{Rule, Width};
    let paper = build(Some("Pendulum-v1"), "").unwrap();
    assert_eq!((paper.ucb.rule, paper.ucb.width), (Rule::Ucb, Width::Returns));
    let written = toml::to_string(&paper).unwrap();
    for key in ["rule", "width"] {
        assert!(
            !written.lines().any(|l| l.starts_with(key)),
            "{key} is written while off:\n{written}"
        );
    }
    let race = build(Some("Pendulum-v1"), "[ucb]\nrule = \"race\"\nwidth = \"spread\"\n").unwrap();
    assert_eq!((race.ucb.rule, race.ucb.width), (Rule::Race, Width::Spread));
    let again: RunConfig = toml::from_str(&toml::to_string(&race).unwrap()).unwrap();
    assert_eq!(again, race);
    let err = cartpole_error("[ucb]\nwidth = \"stddev\"\n");
    assert!(err.contains("width") || err.contains("stddev"), "{err}");
}

#[test]
fn mountain_car_picks_the_best_validation_mean_only_under_a_small_budget() {
    let tolerance = |text: &str| match build(Some("MountainCarContinuous-v0"), text).unwrap().pick.rule {
        PickRule::Tolerance(t) => t,
        other => panic!("{other:?}"),
    };
    // The preset (2 %), a tenth of the paper's episodes (less than a quarter of the preset's run: none), and the
    // paper's whole budget (more than a quarter, less than the preset's run: 0.5 %).
    assert_eq!(tolerance(""), 0.02);
    assert_eq!(
        tolerance("[budget]\nepisodes = 90000\n"),
        presets::BUDGET_MOUNTAIN_CAR_SMALL_TOLERANCE
    );
    assert_eq!(
        tolerance("[budget]\nepisodes = 900000\n"),
        presets::BUDGET_MOUNTAIN_CAR_TOLERANCE
    );
    assert_eq!(presets::BUDGET_MOUNTAIN_CAR_SMALL_TOLERANCE, 0.0);
    assert_eq!(presets::BUDGET_MOUNTAIN_CAR_TOLERANCE, 0.005);
}

#[test]
fn inverted_double_pendulum_and_lunar_lander_get_their_linear_teacher_only_under_a_small_budget() {
    let cfg = |text: &str| build(Some("InvertedDoublePendulum-v5"), text).unwrap();
    // No budget, and the paper's whole budget (3e5): no teacher, so that column stands as measured.
    assert!(cfg("").teacher.is_off());
    let full = cfg("[budget]\nepisodes = 300000\n");
    assert!(full.teacher.is_off());
    assert_eq!(full.tuning, presets::BUDGET_IDP_TUNING);
    // A tenth (3e4): a fifth of the budget to the teacher, beside the tuning; its episodes are in the plan.
    let tenth = cfg("[budget]\nepisodes = 30000\n");
    assert_eq!(tenth.teacher.episodes, 30000 / presets::BUDGET_IDP_TEACHER_SHARE);
    assert_eq!(tenth.tuning, presets::BUDGET_IDP_TUNING);
    assert!(tenth.most_episodes(tenth.evolution.generations) <= 30000);
    assert!(tenth.most_episodes(tenth.evolution.generations) >= 6000 + tenth.tuning.max_episodes());
    // A hundredth (3e3): the teacher without the tuning, which would leave no generation after the initial one.
    let hundredth = cfg("[budget]\nepisodes = 3000\n");
    assert_eq!(hundredth.teacher.episodes, 600);
    assert_eq!(hundredth.tuning.members, 0);
    assert_eq!(hundredth.evolution.generations, 1);
    // A file's own section is layered over the preset's, as any key.
    assert!(
        cfg("[budget]\nepisodes = 30000\n[teacher]\nepisodes = 0\n")
            .teacher
            .is_off()
    );
    // LunarLanderContinuous-v3 gives a tenth of a budget below 3e5 to its teacher, none at the paper's 1e6.
    let ll = |text: &str| build(Some("LunarLanderContinuous-v3"), text).unwrap();
    assert_eq!(ll("[budget]\nepisodes = 100000\n").teacher.episodes, 10_000);
    assert_eq!(ll("[budget]\nepisodes = 10000\n").teacher.episodes, 1_000);
    assert!(ll("[budget]\nepisodes = 1000000\n").teacher.is_off());
    assert!(ll("").teacher.is_off());
    // Other environments keep theirs.
    for id in ["Pendulum-v1", "CartPole-v1", "Acrobot-v1", "MountainCarContinuous-v0"] {
        assert!(
            build(Some(id), "[budget]\nepisodes = 30000\n")
                .unwrap()
                .teacher
                .is_off(),
            "{id}"
        );
    }
}

#[test]
fn a_budgeted_runs_config_file_reads_back_as_itself_with_or_without_its_teacher() {
    // A budgeted run's config.toml gives its budget and its generations: it is the whole configuration, so the
    // budget's preset must not put back a teacher it left out (a run from before the teacher existed, or one run
    // with teacher.episodes = 0), nor drop the one it has.
    let taught = build(Some("InvertedDoublePendulum-v5"), "[budget]\nepisodes = 30000\n").unwrap();
    assert!(!taught.teacher.is_off());
    let mut untaught = taught.clone();
    untaught.teacher.episodes = 0;
    untaught.fit_budget().unwrap();
    for cfg in [taught, untaught] {
        let text = cfg.to_toml().unwrap();
        let back = RunConfig::build(None, Some(("config.toml", &text)), None).unwrap();
        assert_eq!(back, cfg, "{text}");
    }
}
