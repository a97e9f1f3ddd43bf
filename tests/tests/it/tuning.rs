//! The validation pick and the constant tuning distributed: a run with both on gives the same `front.json`
//! and `policy.json` embedded and on real remote `gprl-worker` processes (their episodes go through the
//! evaluator like every other).

use gprl_tests::{bins, remote_run_gives_the_embedded_front, scratch, serial, write};

const TMP: &str = env!("CARGO_TARGET_TMPDIR");

/// A small Pendulum run (its trees hold constants) with validation and tuning on.
const TUNED_PENDULUM: &str = "seed = 5\n\
[env]\nid = \"Pendulum-v1\"\n\
[evolution]\nmu = 16\nlambda = 16\ngenerations = 5\n\
[ucb]\nk = 8\n\
[schedule]\nlast = 3\n\
[test]\nepisodes = 40\n\
[validation]\nepisodes = 30\n\
[tuning]\nmembers = 2\niterations = 5\nepisodes = 4\n";

#[test]
fn validation_and_tuning_give_the_embedded_result_on_remote_workers() {
    let _guard = serial();
    let dir = scratch(TMP, "tuning");
    let cfg = write(&dir, "run.toml", TUNED_PENDULUM);
    let (out, mut coordinator) = remote_run_gives_the_embedded_front(bins!(), &dir, &cfg);
    let embedded = dir.join("embedded");
    let policy = |d: &std::path::Path| std::fs::read(d.join("policy.json")).unwrap();
    assert_eq!(policy(&embedded), policy(&out), "policy.json differs");
    let run: serde_json::Value = serde_json::from_slice(&std::fs::read(out.join("run.json")).unwrap()).unwrap();
    assert!(run["validation_episodes"].as_u64().unwrap() > 0, "{run}");
    assert!(run["tuning_episodes"].as_u64().unwrap() > 0, "{run}");
    assert!(
        coordinator.output().contains("means: training "),
        "{}",
        coordinator.output()
    );
}
