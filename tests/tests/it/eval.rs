//! `gprl eval` of a policy whose environment has no native copy: a CartPole-v1 policy trained through
//! gymnasium (on a real `gprl-py-worker`) is refused by the embedded evaluator with the way to run it, and
//! `gprl eval --listen` on a Python worker reproduces its recorded test mean exactly.
//!
//! The Python environment is `<repo>/.venv` (`scripts/setup-python.sh` makes it); `GPRL_PY_WORKER` may name
//! another `gprl-py-worker`.

use std::process::Command;
use std::time::Duration;

use gprl_tests::{
    Proc, assert_done_with_workers, bins, port_of, scratch, serial, start_coordinator, start_py_worker, write,
};

/// A tiny run: about 300 training episodes and 30 test episodes.
const TINY: &str = "seed = 5\n\
                    [evolution]\nmu = 12\nlambda = 12\ngenerations = 3\n\
                    [ucb]\nk = 6\n\
                    [schedule]\nsteps = []\nlast = 2\n\
                    [test]\nepisodes = 30\n";

/// Runs `gprl eval ARGS --listen 127.0.0.1:0 --local-workers 0` with one Python worker; returns its stdout
/// and stderr lines.
fn eval_on_py_worker(args: &[&str]) -> String {
    let mut cmd = Command::new(bins!().gprl);
    cmd.arg("eval")
        .args(args)
        .args(["--listen", "127.0.0.1:0", "--local-workers", "0"]);
    let mut eval = Proc::spawn("gprl eval", cmd);
    let port = port_of(&eval.wait_for_line("listening on", Duration::from_secs(30)));
    let worker = start_py_worker("gprl-py-worker (eval)", port, &["--procs", "1"]);
    // The evaluation over, the coordinator tells its worker to stop.
    assert_done_with_workers(&mut eval, &mut [worker], Duration::from_secs(120));
    eval.output()
}

#[test]
fn a_gymnasium_policy_is_evaluated_on_python_workers_and_reproduces_its_test() {
    let _serial = serial();
    let dir = scratch(env!("CARGO_TARGET_TMPDIR"), "eval-gymnasium");
    let config = write(&dir, "tiny.toml", TINY);
    let out = dir.join("run");
    let (config_arg, out_arg) = (config.to_string_lossy(), out.to_string_lossy());
    let args = [
        "--env",
        "CartPole-v1",
        "--env-impl",
        "gymnasium",
        "--local-workers",
        "0",
        "--config",
        &config_arg,
        "--out",
        &out_arg,
    ];
    let (mut train, port) = start_coordinator(bins!(), "gprl train", &args);
    let worker = start_py_worker("gprl-py-worker (train)", port, &["--procs", "1"]);
    assert_done_with_workers(&mut train, &mut [worker], Duration::from_secs(180));

    let policy_path = out.join("policy.json");
    let policy: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&policy_path).expect("policy.json")).expect("JSON");
    assert_eq!(policy["env"]["implementation"], "gymnasium");
    let test_mean = policy["test_mean"].as_f64().expect("test_mean");
    let policy_arg = policy_path.to_string_lossy();

    // Without workers: refused, naming the field that differs from the native copy and the way to run it.
    let refused = Command::new(bins!().gprl)
        .args(["eval", &policy_arg, "--episodes", "30"])
        .output()
        .expect("run gprl eval");
    let err = String::from_utf8_lossy(&refused.stderr);
    assert!(!refused.status.success(), "eval without workers must fail: {err}");
    for needle in [
        "implementation (gymnasium vs gprl-native)",
        "--listen",
        "gprl-py-worker",
    ] {
        assert!(err.contains(needle), "no `{needle}` in: {err}");
    }

    // On a Python worker, the recorded seed and episode count give the recorded mean, to the bit.
    let transcript = eval_on_py_worker(&[&policy_arg, "--episodes", "30"]);
    assert!(transcript.contains("reproduced exactly"), "{transcript}");
    let line = transcript
        .lines()
        .find(|l| l.starts_with("CartPole-v1: "))
        .unwrap_or_else(|| panic!("no result line:\n{transcript}"));
    let printed: f64 = line["CartPole-v1: ".len()..]
        .split_whitespace()
        .next()
        .and_then(|m| m.parse().ok())
        .unwrap_or_else(|| panic!("no mean in `{line}`"));
    assert!((printed - test_mean).abs() <= 0.005, "{line} vs test_mean {test_mean}");
}
