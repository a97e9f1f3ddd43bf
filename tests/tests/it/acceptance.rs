//! Acceptance of the evolution engine (issue 3): `gprl train --env ENV` with the built-in presets and no config
//! file must reach the paper-level scores on 1000 fresh test episodes. These are real full runs of the real
//! binary with the presets' 500 generations (about 5–15 s each on two cores, thanks to the native environments).

use std::process::Command;
use std::time::Duration;

use gprl_tests::{Proc, bins, scratch, serial};

/// Runs the default preset for `env` with `seed` and returns `policy.json`.
fn train_default(env: &str, seed: u64) -> serde_json::Value {
    let _lock = serial();
    let dir = scratch(env!("CARGO_TARGET_TMPDIR"), &format!("acceptance-{env}"));
    let mut cmd = Command::new(bins!().gprl);
    cmd.args(["train", "--env", env, "--seed", &seed.to_string(), "--out"])
        .arg(&dir);
    let mut proc = Proc::spawn(env, cmd);
    let status = proc.wait(Duration::from_secs(300));
    assert!(status.success(), "gprl train --env {env} failed:\n{}", proc.dump());
    let text = std::fs::read_to_string(dir.join("policy.json")).expect("policy.json");
    serde_json::from_str(&text).expect("policy.json is JSON")
}

/// Checks `env`'s preset reaches `min_test_mean` within `max_complexity`; its `policy.json`.
fn check(env: &str, min_test_mean: f64, max_complexity: Option<u64>) -> serde_json::Value {
    let policy = train_default(env, 0);
    let mean = policy["test_mean"].as_f64().expect("test_mean");
    let episodes = policy["test_episodes"].as_u64().expect("test_episodes");
    let complexity = policy["complexity"].as_u64().expect("complexity");
    let formula = policy["formula"].as_str().expect("formula");
    assert_eq!(episodes, 1000, "{env}: the chosen policy is tested on 1000 episodes");
    assert!(
        mean >= min_test_mean,
        "{env}: test mean {mean} < {min_test_mean} (complexity {complexity}): {formula}"
    );
    if let Some(max) = max_complexity {
        assert!(complexity <= max, "{env}: complexity {complexity} > {max}: {formula}");
    }
    policy
}

#[test]
fn cartpole_default_preset_balances_the_pole_with_a_tiny_formula() {
    let policy = check("CartPole-v1", 475.0, Some(10));
    // This is the README's command: the formula its first paragraph promises and the one its run prints are
    // the one this run returns (the opening once said `(theta_dot + 0.5·theta) > 0`, the run below it another).
    let formula = policy["formula"].as_str().unwrap();
    let readme = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/../README.md")).unwrap();
    let opening = readme.split("\n\n").nth(1).expect("the README's first paragraph");
    assert!(
        opening.contains(&format!("`{formula}` for CartPole")),
        "{formula}: {opening}"
    );
    let printed = readme
        .lines()
        .skip_while(|l| !l.starts_with("chosen policy #"))
        .nth(1)
        .expect("the README's run prints its chosen policy");
    assert_eq!(printed.trim(), formula, "the README's run");
}

#[test]
fn acrobot_default_preset_reaches_minus_90() {
    check("Acrobot-v1", -90.0, None);
}

#[test]
fn pendulum_default_preset_reaches_minus_200() {
    check("Pendulum-v1", -200.0, None);
}
