//! `gprl train --episodes N` through the real binary: the run gets the generations its budget buys, says so in
//! `config.toml` and `run.json`, spends no more than N, and the flag refuses what it cannot mean; with the budget's
//! final phase, `[validation] population`, `[evaluation] common_seeds` and the authors' code's variation on, remote
//! workers give the embedded run.

use std::process::Command;

use gprl_tests::{arg, bins, remote_run_gives_the_embedded_front, scratch, serial, write};

const GPRL: &str = env!("CARGO_BIN_EXE_e2e-gprl");

/// CartPole-v1, small: 24 + 24 per generation plus its bandit rounds, and no validation (CartPole-v1's preset
/// for a small budget validates, see docs/runs.md).
const SMALL: &str = "seed = 3\n[evolution]\nmu = 24\nlambda = 24\n[ucb]\nk = 6\n[schedule]\nlast = 4\nsteps = []\n[test]\nepisodes = 30\n[validation]\nepisodes = 0\n";

#[test]
fn episodes_buys_generations_and_run_json_shows_the_spend() {
    let dir = scratch(env!("CARGO_TARGET_TMPDIR"), "budget");
    let cfg = write(&dir, "small.toml", SMALL);
    let out = dir.join("run");
    let train = |extra: &[&str]| {
        let mut args = vec!["train", "--env", "CartPole-v1", "--config", arg(&cfg)];
        args.extend_from_slice(extra);
        Command::new(GPRL).args(args).output().unwrap()
    };
    let run = train(&[
        "--episodes",
        "1000",
        "--out",
        arg(&out),
        "--threads",
        "2",
        "--no-tensorboard",
    ]);
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    // 24 + 4·6 = 48 episodes per generation after the initial 24 + 24: 19 generations after it fit in 1000 (48 · 20 = 960).
    let config = std::fs::read_to_string(out.join("config.toml")).unwrap();
    assert!(config.contains("generations = 19\n"), "{config}");
    assert!(config.contains("[budget]\nepisodes = 1000\n"), "{config}");
    let info: serde_json::Value = serde_json::from_slice(&std::fs::read(out.join("run.json")).unwrap()).unwrap();
    assert_eq!(info["budget_episodes"], 1000);
    assert_eq!(info["budget_spent"], info["train_episodes"]);
    assert!(info["budget_spent"].as_u64().unwrap() <= 1000, "{info}");

    let refused = |out: std::process::Output| {
        assert!(!out.status.success());
        String::from_utf8_lossy(&out.stderr).into_owned()
    };
    let err = refused(train(&["--episodes", "0", "--print-config"]));
    assert!(err.contains("--episodes must be at least 1"), "{err}");
    let err = refused(train(&["--episodes", "900", "--generations", "4"]));
    assert!(err.contains("--generations") && err.contains("--episodes"), "{err}");
    let err = refused(train(&["--episodes", "40", "--print-config"]));
    assert!(
        err.contains("budget.episodes = 40: buys no generation after the initial one"),
        "{err}"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

/// A budgeted CartPole-v1 run with every mechanism of the budget's final phase, the paired seeds and the authors'
/// code's variation (random mating, point mutation, relative constant noise) on.
const EVERYTHING_ON: &str = "seed = 5\n[env]\nid = \"CartPole-v1\"\n[evolution]\nmu = 16\nlambda = 16\nmating = \"random\"\n\
[tree]\np_const_mutation = 0.2\np_point_mutation = 0.32\nconst_sigma = 0.1\nconst_noise = \"relative_all\"\n[ucb]\nk = 8\nsurvival = \"upper_bound\"\nrule = \"race\"\nwidth = \"spread\"\n\
[schedule]\nlast = 4\nsteps = []\n[test]\nepisodes = 40\n[budget]\nepisodes = 1200\nfinalists = 3\n\
[validation]\nepisodes = 20\npopulation = true\n[evaluation]\ncommon_seeds = true\n";

#[test]
fn a_budgeted_run_with_common_seeds_and_validation_past_the_front_is_the_same_embedded_and_distributed() {
    let _guard = serial();
    let dir = scratch(env!("CARGO_TARGET_TMPDIR"), "budget-distributed");
    let cfg = write(&dir, "on.toml", EVERYTHING_ON);
    let (out, _) = remote_run_gives_the_embedded_front(bins!(), &dir, &cfg);
    let info: serde_json::Value = serde_json::from_slice(&std::fs::read(out.join("run.json")).unwrap()).unwrap();
    assert!(info["budget_spent"].as_u64().unwrap() <= 1200, "{info}");
    assert!(info["validation_episodes"].as_u64().unwrap() > 0, "{info}");
    std::fs::remove_dir_all(&dir).unwrap();
}
