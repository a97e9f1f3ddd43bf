//! The `gprl` command against what it cannot trust, through the real binary: an environment whose rewards are
//! NaN, ±inf or 1e308 for some policies (`gprl-test/NaN-v0` on the coordinator's local slots), configurations too
//! large to allocate, two processes on one run directory, a write that fails half-way (a file size limit, as a
//! full disk), a checkpoint with an empty population, and a tampered `policy.json` or `front.json`. Each is a clear error or a
//! run that goes on, never a panic, a `null` in a file or a wrapped count.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::time::Duration;

use gprl_core::bytecode::validate::program_hash;
use gprl_tests::{
    Proc, SMALL_CARTPOLE, arg, assert_done_with_workers, bins, py_worker, scratch, serial, start_remote_run,
    train_embedded, write,
};

const TMP: &str = env!("CARGO_TARGET_TMPDIR");

/// A small run of the NaN environment (many of its policies go right below x = 0.5 and hit a NaN band).
const NAN_RUN: &str = "seed = 3\n\
[env]\nid = \"gprl-test/NaN-v0\"\nimplementation = \"gprl-test\"\n\
[evolution]\nmu = 20\nlambda = 20\ngenerations = 12\n\
[ucb]\nk = 5\n\
[schedule]\nsteps = []\nlast = 3\n\
[test]\nepisodes = 200\n";

/// A run of 10 ms episodes on one local slot, about 0.2 s a generation: long enough to be caught running.
const SLOW_RUN: &str = "seed = 1\n\
[env]\nid = \"gprl-test/Sleep10ms-v0\"\nimplementation = \"gprl-test\"\n\
[evolution]\nmu = 8\nlambda = 8\ngenerations = 30\n\
[ucb]\nk = 4\n\
[schedule]\nsteps = []\nlast = 2\n\
[test]\nepisodes = 8\n";

/// The flags that run the test environments on the coordinator's own slots.
const LOCAL_TEST_ENVS: [&str; 4] = ["--listen", "127.0.0.1:0", "--test-envs", "--local-workers"];

/// `gprl ARGS`, run to completion.
fn gprl(args: &[&str]) -> Output {
    Command::new(bins!().gprl).args(args).output().expect("run gprl")
}

/// stdout and stderr of `out`, for messages.
fn text(out: &Output) -> String {
    format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    )
}

/// Runs `gprl ARGS`, asserts it succeeds, returns its output.
fn ok(args: &[&str]) -> String {
    let out = gprl(args);
    assert!(
        out.status.success(),
        "gprl {args:?} failed ({}):\n{}",
        out.status,
        text(&out)
    );
    text(&out)
}

/// Runs `gprl ARGS`, asserts it fails with exit status 1 (an error, not a panic's 101 or an abort's 134),
/// returns its output.
fn failed(args: &[&str]) -> String {
    let out = gprl(args);
    assert_eq!(out.status.code(), Some(1), "gprl {args:?}:\n{}", text(&out));
    text(&out)
}

fn json(path: &Path) -> serde_json::Value {
    serde_json::from_slice(&std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))).unwrap()
}

/// `train` with the test environments on `slots` local slots, then `args`.
fn local_train(slots: &str, args: &[&str]) -> Vec<String> {
    let mut all: Vec<String> = vec!["train".into()];
    all.extend(LOCAL_TEST_ENVS.iter().map(|s| s.to_string()));
    all.push(slots.into());
    all.extend(args.iter().map(|s| s.to_string()));
    all
}

fn refs(v: &[String]) -> Vec<&str> {
    v.iter().map(String::as_str).collect()
}

#[test]
fn a_nan_environment_run_finishes_with_its_invalid_policies_counted_and_resumes_to_the_same_front() {
    let _guard = serial();
    let dir = scratch(TMP, "hardening-nan");
    let cfg = write(&dir, "nan.toml", NAN_RUN);
    let whole = dir.join("whole");
    // Before: "panicked at coordinator/src/pick.rs: the best candidate always qualifies" (exit 101).
    let shown = ok(&refs(&local_train("2", &["--config", arg(&cfg), "--out", arg(&whole)])));
    assert!(shown.contains("policies dropped as invalid"), "{shown}");
    let run = json(&whole.join("run.json"));
    let invalid = run["invalid_policies"]
        .as_u64()
        .expect("run.json counts invalid policies");
    assert!(
        invalid > 0 && run["invalid_episodes"].as_u64().unwrap() >= invalid,
        "{run}"
    );
    for file in ["checkpoint.json", "front.json", "policy.json", "run.json"] {
        let text = std::fs::read_to_string(whole.join(file)).unwrap();
        assert!(
            !text.contains("null"),
            "{file} holds a null (a NaN written as JSON):\n{text}"
        );
    }
    ok(&["show", arg(&whole)]);

    // Stopped after generation 3 (before: its checkpoint held "best_mean": null and --resume failed), resumed.
    let cut = dir.join("cut");
    let stopped = ok(&refs(&local_train(
        "1",
        &[
            "--config",
            arg(&cfg),
            "--out",
            arg(&cut),
            "--stop-after-generations",
            "3",
        ],
    )));
    assert!(stopped.contains("stopped after generation 3"), "{stopped}");
    ok(&refs(&local_train("2", &["--resume", arg(&cut)])));
    assert_eq!(
        std::fs::read(whole.join("front.json")).unwrap(),
        std::fs::read(cut.join("front.json")).unwrap(),
        "the resumed NaN run's front differs from the uninterrupted one"
    );
    assert_eq!(json(&cut.join("run.json"))["invalid_policies"], invalid);
}

#[test]
fn sizes_are_checked_before_anything_is_written() {
    let _guard = serial();
    let dir = scratch(TMP, "hardening-sizes");
    let cases = [
        // Before: "memory allocation of 24000000000000 bytes failed" (exit 134), after writing config.toml.
        (
            "[evolution]\nmu = 1000000000000\n",
            "evolution.mu = 1000000000000: must be at least 1 and at most 10000",
        ),
        // Before: accepted.
        (
            "[evolution]\ngenerations = 0\n",
            "evolution.generations = 0: must be at least 1",
        ),
        // Valid key by key, but 9 999 full trees of depth 10: checked against memory once the env is known.
        (
            "[evolution]\nmu = 9999\nlambda = 1\n[tree]\ninit_depth_min = 10\ninit_depth_max = 10\n",
            "evolution.mu = 9999: 9999 initial tree genomes for CartPole-v1 could take up to",
        ),
    ];
    for (i, (config, needle)) in cases.into_iter().enumerate() {
        let cfg = write(&dir, &format!("c{i}.toml"), config);
        let out = dir.join(format!("run{i}"));
        let err = failed(&[
            "train",
            "--env",
            "CartPole-v1",
            "--config",
            arg(&cfg),
            "--out",
            arg(&out),
        ]);
        assert!(err.contains(needle), "{config:?}: {err}");
        assert!(!out.exists(), "{config:?}: {} was written", out.display());
    }
}

#[test]
fn a_second_process_on_a_run_directory_is_refused_naming_the_first_and_a_killed_holder_leaves_no_lock() {
    let _guard = serial();
    let dir = scratch(TMP, "hardening-lock");
    let cfg = write(&dir, "slow.toml", SLOW_RUN);
    let out = dir.join("run");
    ok(&refs(&local_train(
        "1",
        &[
            "--config",
            arg(&cfg),
            "--out",
            arg(&out),
            "--stop-after-generations",
            "1",
        ],
    )));
    let mut first = Command::new(bins!().gprl);
    first.args(refs(&local_train("1", &["--resume", arg(&out)])));
    let mut first = Proc::spawn("first resume", first);
    first.wait_for_line("gen 3/30", Duration::from_secs(60));
    let pid = first.pid();

    // Before: both resumes wrote the directory.
    let holder = format!("is in use by another gprl (pid {pid} on host ");
    let err = failed(&refs(&local_train("1", &["--resume", arg(&out)])));
    assert!(err.contains(&holder), "{err}");
    assert!(
        !err.contains("listening on"),
        "the second resume started a service first: {err}"
    );
    // A new train into the directory in use: the same.
    let err = failed(&refs(&local_train("1", &["--config", arg(&cfg), "--out", arg(&out)])));
    assert!(err.contains(&holder), "{err}");

    // SIGKILL leaves the lock file with a dead pid but no lock: the next resume takes it over and finishes.
    first.kill();
    let lock = out.join("gprl.lock");
    let left = std::fs::read_to_string(&lock).expect("a killed holder leaves its lock file");
    assert!(left.starts_with(&format!("pid {pid} ")), "{left}");
    ok(&refs(&local_train("1", &["--resume", arg(&out)])));
    assert!(out.join("front.json").exists());
    assert!(!lock.exists(), "a finished run removes its lock file");
}

#[test]
fn a_failed_checkpoint_write_leaves_no_temporary_file() {
    let _guard = serial();
    let dir = scratch(TMP, "hardening-efbig");
    let cfg = write(&dir, "small.toml", SMALL_CARTPOLE);
    let out = dir.join("run");
    // A 4 KiB file size limit (with SIGXFSZ ignored, writes past it fail with EFBIG): config.toml fits, the
    // checkpoint does not, as on a full disk.
    let script = format!(
        "trap '' XFSZ; ulimit -f 4; exec \"$0\" train --config {} --out {} --threads 1",
        arg(&cfg),
        arg(&out)
    );
    let run = Command::new("sh")
        .args(["-c", &script, bins!().gprl])
        .output()
        .expect("run sh");
    let err = text(&run);
    assert_eq!(run.status.code(), Some(1), "{err}");
    // Which write reports first depends on when the writer thread runs (checkpoints are written beside the next
    // generation): the checkpoint's, or at the latest a final output's once the last checkpoint was tried.
    assert!(err.contains(".tmp: File too large"), "{err}");
    assert!(!out.join("checkpoint.json").exists(), "every checkpoint write failed");
    // Before: a partial checkpoint.json.tmp was left beside the run.
    let names: Vec<String> = std::fs::read_dir(&out)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    assert!(!names.iter().any(|n| n.ends_with(".tmp")), "{names:?}");
    assert!(!names.iter().any(|n| n == "gprl.lock"), "{names:?}");
}

#[test]
fn a_checkpoint_with_an_empty_population_is_a_clear_error() {
    let _guard = serial();
    let dir = scratch(TMP, "hardening-empty");
    let cfg = write(&dir, "small.toml", SMALL_CARTPOLE);
    let out = dir.join("run");
    ok(&[
        "train",
        "--config",
        arg(&cfg),
        "--out",
        arg(&out),
        "--stop-after-generations",
        "2",
    ]);
    let path = out.join("checkpoint.json");
    let mut ck = json(&path);
    ck["population"] = serde_json::json!([]);
    std::fs::write(&path, serde_json::to_vec(&ck).unwrap()).unwrap();
    // Before: a panic (evolve.rs, exit 101) in the resumed run's first generation.
    let err = failed(&["train", "--resume", arg(&out)]);
    assert!(
        err.contains("the checkpoint is inconsistent: the population is empty"),
        "{err}"
    );
    let err = failed(&["show", arg(&out)]);
    assert!(
        err.contains("run not finished, and") && err.contains("population is empty"),
        "{err}"
    );
}

#[test]
fn a_tampered_policy_file_is_refused_naming_what_differs() {
    let _guard = serial();
    let dir = scratch(TMP, "hardening-policy");
    let cfg = write(&dir, "small.toml", SMALL_CARTPOLE);
    let out = dir.join("run");
    train_embedded(bins!(), &["--config", arg(&cfg), "--out", arg(&out)]);
    let policy = json(&out.join("policy.json"));
    let bytecode = policy["bytecode"].as_str().unwrap().to_string();
    assert_eq!(
        policy["bytecode_sha256"].as_str(),
        Some(program_hash(&hex_decode(&bytecode)).as_str()),
        "policy.json carries the bytecode's SHA-256"
    );
    let episodes = policy["test_episodes"].to_string();
    let eval = |p: &Path| gprl(&["eval", arg(p), "--episodes", &episodes, "--threads", "1"]);
    let reproduced = text(&eval(&out.join("policy.json")));
    assert!(reproduced.contains("reproduced exactly"), "{reproduced}");

    let tampered = |name: &str, edit: &dyn Fn(&mut serde_json::Value)| -> PathBuf {
        let mut p = policy.clone();
        edit(&mut p);
        write(&dir, name, &serde_json::to_string_pretty(&p).unwrap())
    };
    let mut edited = bytecode.clone();
    let last = edited.pop().unwrap();
    edited.push(if last == '0' { '1' } else { '0' });
    let edited_hash = program_hash(&hex_decode(&edited));
    let cases: Vec<(PathBuf, String)> = vec![
        // Before: eval printed the old formula and ran the edited program.
        (
            tampered("bytecode.json", &|p| p["bytecode"] = edited.clone().into()),
            format!("but the bytecode hashes to {edited_hash}"),
        ),
        (
            tampered("bytecode-and-hash.json", &|p| {
                p["bytecode"] = edited.clone().into();
                p["bytecode_sha256"] = edited_hash.clone().into();
            }),
            "is not its genome compiled".to_string(),
        ),
        (
            tampered("formula.json", &|p| p["formula"] = "action = 1".into()),
            "formula is \"action = 1\", but its genome gives".to_string(),
        ),
    ];
    for (path, needle) in &cases {
        let out = eval(path);
        let err = text(&out);
        assert_eq!(out.status.code(), Some(1), "{err}");
        assert!(
            err.contains(&format!("{}: the policy does not match itself", path.display())) && err.contains(needle),
            "{err}"
        );
    }
    // show checks the run's policy.json the same way.
    std::fs::copy(&cases[2].0, out.join("policy.json")).unwrap();
    let err = failed(&["show", arg(&out)]);
    assert!(err.contains("formula is \"action = 1\""), "{err}");
    // A policy.json from before the hash was recorded still evaluates.
    let old = tampered("old.json", &|p| {
        p.as_object_mut().unwrap().remove("bytecode_sha256");
    });
    let reproduced = text(&eval(&old));
    assert!(reproduced.contains("reproduced exactly"), "{reproduced}");
}

#[test]
fn an_edited_front_file_is_refused_naming_the_entry_and_what_differs() {
    let _guard = serial();
    let dir = scratch(TMP, "hardening-front");
    let out = dir.join("run");
    // The preset cut short: a front of two policies, the chosen one listed, with duplicates.
    train_embedded(
        bins!(),
        &["--env", "CartPole-v1", "--generations", "20", "--out", arg(&out)],
    );
    let shown = ok(&["show", arg(&out)]);
    assert!(
        !shown.contains("could not be checked"),
        "every entry has its member: {shown}"
    );
    let path = out.join("front.json");
    let original = json(&path);
    let entries = original["front"].as_array().unwrap().clone();
    assert!(entries.len() >= 2, "a front of two policies at least: {original}");
    let chosen = entries
        .iter()
        .position(|e| e["chosen"] == true)
        .expect("a chosen entry");
    let other = (chosen + 1) % entries.len();
    let id = |i: usize| entries[i]["id"].as_u64().unwrap();
    let mut flipped = entries[other]["bytecode"].as_str().unwrap().to_string();
    let last = flipped.pop().unwrap();
    flipped.push(if last == '0' { '1' } else { '0' });
    let edit = |f: &dyn Fn(&mut serde_json::Value)| {
        let mut v = original.clone();
        f(&mut v);
        v
    };
    // Each edit, and the entry and field the error must name (on 61d0e47 show printed every one of them).
    let cases: Vec<(serde_json::Value, String)> = vec![
        (
            edit(&|v| v["front"][chosen]["formula"] = "action = x > 0".into()),
            format!(
                "entry #{}: formula is \"action = x > 0\", but its member in checkpoint.json gives",
                id(chosen)
            ),
        ),
        (
            edit(&|v| v["front"][other]["mean"] = 499.5.into()),
            format!(
                "entry #{}: mean is 499.5, but its member in checkpoint.json gives",
                id(other)
            ),
        ),
        (
            edit(&|v| v["front"][other]["bytecode"] = flipped.clone().into()),
            format!("entry #{}: bytecode is", id(other)),
        ),
        (
            edit(&|v| v["front"][other]["complexity"] = 1000.into()),
            format!("entry #{}: complexity is 1000", id(other)),
        ),
        (
            edit(&|v| {
                v["front"][chosen]["chosen"] = false.into();
                v["front"][other]["chosen"] = true.into();
            }),
            "chosen is".to_string(),
        ),
        (
            edit(&|v| {
                v["front"].as_array_mut().unwrap().remove(other);
            }),
            format!("front.json leaves out policy #{}", id(other)),
        ),
        (
            edit(&|v| v["front"][other]["id"] = 999_999_999.into()),
            "entry #999999999 is no member of the run's final population".to_string(),
        ),
        (
            edit(&|v| v["seed"] = 12345.into()),
            "front.json's seed is 12345, but policy.json's is 0".to_string(),
        ),
        (
            edit(&|v| {
                let ids = v["front"][chosen]["duplicate_ids"].as_array_mut().unwrap();
                ids.push(id(other).into());
                let n = ids.len();
                v["front"][chosen]["duplicates"] = n.into();
            }),
            format!("checkpoint.json gives #{} as another policy", id(other)),
        ),
    ];
    for (edited, needle) in &cases {
        std::fs::write(&path, serde_json::to_string_pretty(edited).unwrap()).unwrap();
        for args in [
            vec!["show", arg(&out)],
            vec!["show", arg(&out), "--http", "127.0.0.1:0"],
        ] {
            let err = failed(&args);
            assert!(
                err.contains(&format!("{}: the front does not match the run", path.display())) && err.contains(needle),
                "{args:?}: wanted {needle:?} in:\n{err}"
            );
            assert!(!err.contains("page on http://"), "the page is not served: {err}");
        }
    }
    std::fs::write(&path, serde_json::to_string_pretty(&original).unwrap()).unwrap();
    ok(&["show", arg(&out)]);

    // A validated run whose constants are tuned (the preset): its tuned, not chosen policies keep no genome, so
    // show says which entries it could not check; the others are checked all the same.
    let tuned = dir.join("tuned");
    train_embedded(
        bins!(),
        &[
            "--env",
            "MountainCarContinuous-v0",
            "--generations",
            "5",
            "--seed",
            "2",
            "--out",
            arg(&tuned),
        ],
    );
    let front = json(&tuned.join("front.json"));
    let entries = front["front"].as_array().unwrap();
    let shown = ok(&["show", arg(&tuned)]);
    let unchecked: Vec<u64> = entries
        .iter()
        .filter(|e| e["chosen"] == false && e.get("tuned_from").is_some())
        .map(|e| e["id"].as_u64().unwrap())
        .collect();
    assert!(
        !unchecked.is_empty(),
        "the run tuned a policy it did not choose: {front}"
    );
    for id in &unchecked {
        assert!(
            shown.contains(&format!("#{id}")) && shown.contains("could not be checked"),
            "{shown}"
        );
    }
    let untuned = entries
        .iter()
        .position(|e| e.get("tuned_from").is_none())
        .expect("an entry of the population");
    let mut edited = front.clone();
    edited["front"][untuned]["std"] = 0.125.into();
    std::fs::write(tuned.join("front.json"), serde_json::to_string_pretty(&edited).unwrap()).unwrap();
    let err = failed(&["show", arg(&tuned)]);
    assert!(
        err.contains(&format!("entry #{}: std is 0.125", entries[untuned]["id"])),
        "{err}"
    );
}

/// A gymnasium environment with `gprl-test/NaN-v0`'s rewards (`gprl_core::test_envs::nan_reward`), for the
/// Python worker: observation x uniform in [0, 1) from the episode seed; action 0 earns x, action 1 earns NaN,
/// +inf, −inf or 1e308 below x = 0.5 and 2x from there.
const NAN_GYM: &str = r#"
import gymnasium as gym
import numpy as np


class NaNReward(gym.Env):
    observation_space = gym.spaces.Box(0.0, 1.0, (1,), np.float64)
    action_space = gym.spaces.Discrete(2)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.x = float(self.np_random.random())
        return np.array([self.x]), {}

    def step(self, action):
        x = self.x
        if action == 1:
            reward = (float("nan") if x < 0.1 else float("inf") if x < 0.2 else float("-inf") if x < 0.3
                      else 1e308 if x < 0.5 else 2.0 * x)
        else:
            reward = x
        return np.array([x]), reward, True, False, {}


gym.register("GprlHardening/NaN-v0", entry_point=NaNReward, max_episode_steps=10)
"#;

#[test]
fn a_nan_gymnasium_environment_through_the_python_worker_finishes_with_invalid_policies_counted() {
    let _guard = serial();
    let dir = scratch(TMP, "hardening-py-nan");
    write(&dir, "gprl_hardening_envs.py", NAN_GYM);
    let config = NAN_RUN
        .replace("gprl-test/NaN-v0", "GprlHardening/NaN-v0")
        .replace("implementation = \"gprl-test\"\n", "");
    let cfg = write(&dir, "nan.toml", &config);
    let out = dir.join("run");
    let (mut coordinator, port) = start_remote_run(bins!(), &cfg, &out, &[]);
    let mut worker = Command::new(py_worker());
    worker
        .args(["--coordinator", &format!("http://127.0.0.1:{port}"), "--name", "py-nan"])
        .args([
            "--reconnect-timeout",
            "20",
            "--procs",
            "1",
            "--import",
            "gprl_hardening_envs",
        ])
        .env("PYTHONPATH", &dir);
    let worker = Proc::spawn("gprl-py-worker", worker);
    // Before: the coordinator panicked in pick.rs after the last generation (exit 101, no front.json).
    let logs = assert_done_with_workers(&mut coordinator, &mut [worker], Duration::from_secs(240));
    let run = json(&out.join("run.json"));
    assert!(run["invalid_policies"].as_u64().unwrap() > 0, "{run}\n{logs}");
    for file in ["checkpoint.json", "front.json", "policy.json", "run.json"] {
        let text = std::fs::read_to_string(out.join(file)).unwrap();
        assert!(!text.contains("null"), "{file} holds a null:\n{text}");
    }
}

/// Hex to bytes (the tests crate has no hex dependency).
fn hex_decode(s: &str) -> Vec<u8> {
    (0..s.len())
        .step_by(2)
        .map(|i| u8::from_str_radix(&s[i..i + 2], 16).expect("hex"))
        .collect()
}
