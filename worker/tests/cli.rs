//! The `gprl-worker` command: `run` a policy in a native environment, list them with `envs`, and replay
//! gymnasium traces with `conformance` (one line per trace, a non-zero exit on a deviation).

use gprl_core::envs::NATIVE_IDS;
use std::path::PathBuf;

fn trace_path(id: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join(format!("testdata/traces/{id}.jsonl"))
}

fn trace_text(id: &str) -> String {
    std::fs::read_to_string(trace_path(id)).expect("committed trace is readable")
}

/// A CartPole balancing policy: push right when `theta + 0.5 theta_dot + 0.05 x + 0.1 x_dot > 0`.
fn cartpole_policy_bytes() -> Vec<u8> {
    use gprl_core::bytecode::{ActionKind, BinOp, Instr, Program};
    let mut code = Vec::new();
    for (input, weight) in [(2u16, 1.0), (3, 0.5), (0, 0.05), (1, 0.1)] {
        code.push(Instr::LoadInput { dst: 1, input });
        code.push(Instr::LoadConst { dst: 2, value: weight });
        code.push(Instr::Binary {
            op: BinOp::Mul,
            dst: 1,
            a: 1,
            b: 2,
        });
        code.push(Instr::Binary {
            op: BinOp::Add,
            dst: 0,
            a: 0,
            b: 1,
        });
    }
    Program {
        n_inputs: 4,
        n_regs: 3,
        action: ActionKind::Discrete2,
        outputs: vec![0],
        code,
    }
    .encode()
}

/// Runs the `gprl-worker` binary with `args`, returning (success, stdout, stderr).
fn worker(args: &[&str]) -> (bool, String, String) {
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_gprl-worker"))
        .args(args)
        .output()
        .unwrap();
    (
        out.status.success(),
        String::from_utf8(out.stdout).unwrap(),
        String::from_utf8(out.stderr).unwrap(),
    )
}

/// `gprl-worker run` of the policy file `policy` on CartPole-v1: 4 episodes from seed 3.
fn run_cartpole(policy: &str) -> (bool, String, String) {
    worker(&[
        "run",
        "--env",
        "CartPole-v1",
        "--policy",
        policy,
        "--episodes",
        "4",
        "--seed",
        "3",
    ])
}

#[test]
fn cli_runs_a_policy_and_lists_envs() {
    let dir = std::env::temp_dir().join(format!("gprl-worker-envs-test-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let policy = dir.join("cartpole.gpbc");
    std::fs::write(&policy, cartpole_policy_bytes()).unwrap();
    let policy = policy.to_str().unwrap();

    let (ok, stdout, stderr) = run_cartpole(policy);
    assert!(ok, "{stderr}");
    assert!(
        stdout.contains("mean return 500.0000 ± 0.0000 over 4 episodes"),
        "{stdout}"
    );
    assert_eq!(
        stdout.lines().filter(|l| l.starts_with("episode ")).count(),
        4,
        "{stdout}"
    );
    // Same seed, same output.
    assert_eq!(run_cartpole(policy).1, stdout);

    // The policy reads 4 inputs; Pendulum has 3.
    let (ok, _, stderr) = worker(&["run", "--env", "Pendulum-v1", "--policy", policy]);
    assert!(!ok && stderr.contains("does not fit Pendulum-v1"), "{stderr}");
    let (ok, _, stderr) = worker(&["run", "--env", "Nope-v0", "--policy", policy]);
    assert!(!ok && stderr.contains("unknown environment `Nope-v0`"), "{stderr}");
    let garbage = dir.join("garbage.gpbc");
    std::fs::write(&garbage, b"not bytecode").unwrap();
    let (ok, _, stderr) = worker(&["run", "--env", "CartPole-v1", "--policy", garbage.to_str().unwrap()]);
    assert!(!ok && stderr.contains("decoding policy"), "{stderr}");
    let (ok, _, stderr) = worker(&["run", "--env", "CartPole-v1", "--policy", "/nonexistent/p.gpbc"]);
    assert!(!ok && stderr.contains("reading policy /nonexistent/p.gpbc"), "{stderr}");

    // The same policy as hex text and inside a run's policy.json gives the same episodes.
    let as_hex = dir.join("cartpole.hex");
    std::fs::write(&as_hex, hex::encode(cartpole_policy_bytes())).unwrap();
    let as_json = dir.join("policy.json");
    let json = format!(
        "{{\"formula\": \"…\", \"bytecode\": \"{}\"}}",
        hex::encode(cartpole_policy_bytes())
    );
    std::fs::write(&as_json, json).unwrap();
    for other in [&as_hex, &as_json] {
        let p = other.to_str().unwrap();
        let (ok, out, stderr) = run_cartpole(p);
        assert!(ok, "{stderr}");
        assert_eq!(out.replace(p, policy), stdout, "{p}");
    }
    // Without --env, a run's policy.json names its environment.
    let with_env = dir.join("run-policy.json");
    let json = format!(
        "{{\"env\": {{\"id\": \"CartPole-v1\"}}, \"bytecode\": \"{}\"}}",
        hex::encode(cartpole_policy_bytes())
    );
    std::fs::write(&with_env, json).unwrap();
    let p = with_env.to_str().unwrap();
    let (ok, out, stderr) = worker(&["run", "--policy", p, "--episodes", "4", "--seed", "3"]);
    assert!(ok, "{stderr}");
    assert_eq!(out.replace(p, policy), stdout);
    let (ok, _, stderr) = worker(&["run", "--policy", policy]);
    assert!(
        !ok && stderr.contains("names no environment") && stderr.contains("--env"),
        "{stderr}"
    );
    let no_field = dir.join("other.json");
    std::fs::write(&no_field, "{\"x\": 1}").unwrap();
    let (ok, _, stderr) = worker(&["run", "--env", "CartPole-v1", "--policy", no_field.to_str().unwrap()]);
    assert!(!ok && stderr.contains("no \"bytecode\" string field"), "{stderr}");
    std::fs::remove_dir_all(&dir).unwrap();

    let (ok, stdout, _) = worker(&["envs"]);
    assert!(ok);
    for id in NATIVE_IDS {
        assert!(stdout.contains(&format!("{id} (gprl-native 1.4.0-gprl1)")), "{stdout}");
    }
    assert!(stdout.contains("torque [-2, 2]"), "{stdout}");
}

#[test]
fn cli_prints_one_line_per_trace_and_fails_on_a_bad_one() {
    let good: Vec<String> = NATIVE_IDS
        .iter()
        .map(|id| trace_path(id).display().to_string())
        .collect();
    let mut args = vec!["conformance"];
    args.extend(good.iter().map(String::as_str));
    let (ok, stdout, stderr) = worker(&args);
    assert!(ok, "{stdout}{stderr}");
    assert_eq!(
        stdout.lines().filter(|l| l.starts_with("PASS ")).count(),
        NATIVE_IDS.len(),
        "{stdout}"
    );

    let dir = std::env::temp_dir().join(format!("gprl-worker-conformance-test-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let bad = dir.join("bad.jsonl");
    // The first step's reward (the header line has none), -1.0 in the recording, becomes -2.0.
    let text = trace_text("MountainCar-v0");
    let edited = text.replacen("\"reward\": -1.0", "\"reward\": -2.0", 1);
    assert_ne!(edited, text, "the trace's first step has a reward of -1.0");
    std::fs::write(&bad, edited).unwrap();
    let (ok, stdout, _) = worker(&["conformance", &good[0], bad.to_str().unwrap()]);
    assert!(!ok);
    assert!(stdout.lines().next().unwrap().starts_with("PASS "), "{stdout}");
    assert!(stdout.lines().nth(1).unwrap().starts_with("FAIL "), "{stdout}");
    // A tolerance of 2 accepts the changed reward.
    let (ok, _, _) = worker(&["conformance", "--tol", "2", bad.to_str().unwrap()]);
    assert!(ok);
    let (ok, _, stderr) = worker(&["conformance", "--tol=-1", &good[0]]);
    assert!(
        !ok && stderr.contains("--tol must be a non-negative number"),
        "{stderr}"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}
