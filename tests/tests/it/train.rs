//! `gprl train`, `eval`, `show` and `--resume` through the real binary on CartPole-v1 with a small
//! configuration: the run directory's files, their fields, resume giving the uninterrupted result, and the
//! messages for what cannot be done (non-native ids, unfinished runs, other directories).

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

const GPRL: &str = env!("CARGO_BIN_EXE_e2e-gprl");

const SMALL: &str = "
seed = 3
[evolution]
mu = 24
lambda = 24
generations = 10
[ucb]
k = 6
[schedule]
last = 4
steps = [{ until = 5, budget = 2 }]
[test]
episodes = 60
";

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("gprl-e2e-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn gprl(args: &[&str]) -> Output {
    Command::new(GPRL).args(args).output().expect("running gprl")
}

fn ok(args: &[&str]) -> String {
    let out = gprl(args);
    let stdout = String::from_utf8_lossy(&out.stdout).into_owned();
    assert!(
        out.status.success(),
        "gprl {args:?} failed: {}\nstdout:\n{stdout}\nstderr:\n{}",
        out.status,
        String::from_utf8_lossy(&out.stderr)
    );
    stdout
}

/// Runs `gprl ARGS`, asserts that it fails, and returns its stderr.
fn failed(args: &[&str]) -> String {
    let out = gprl(args);
    let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
    assert!(!out.status.success(), "gprl {args:?} should have failed:\n{stderr}");
    stderr
}

fn json(path: &Path) -> serde_json::Value {
    serde_json::from_slice(&std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))).unwrap()
}

fn write_config(dir: &Path) -> String {
    let path = dir.join("small.toml");
    std::fs::write(&path, SMALL).unwrap();
    path.display().to_string()
}

/// The arguments of `gprl train` on CartPole-v1 with the config file `cfg` into `out`, then `extra`.
fn train_small<'a>(cfg: &'a str, out: &'a str, extra: &[&'a str]) -> Vec<&'a str> {
    let mut args = vec!["train", "--env", "CartPole-v1", "--config", cfg, "--out", out];
    args.extend_from_slice(extra);
    args
}

#[test]
fn train_writes_the_run_directory_and_eval_reproduces_the_test() {
    let base = scratch("train");
    let cfg = write_config(&base);
    let out = base.join("run");
    let out_s = out.display().to_string();
    let stdout = ok(&train_small(&cfg, &out_s, &["--threads", "2"]));
    assert!(stdout.contains("action = "), "no formula in the summary:\n{stdout}");
    assert!(stdout.contains("gen 10/10"), "no progress lines:\n{stdout}");
    assert!(stdout.contains("over 60 fresh episodes"), "{stdout}");

    let policy = json(&out.join("policy.json"));
    for key in [
        "formula",
        "complexity",
        "features",
        "bytecode",
        "test_mean",
        "test_std",
        "test_episodes",
        "env",
        "obs_names",
        "action_kind",
    ] {
        assert!(policy.get(key).is_some(), "policy.json lacks {key}: {policy}");
    }
    assert_eq!(policy["test_episodes"], 60);
    assert_eq!(policy["action_kind"], "discrete2");
    assert_eq!(policy["env"]["id"], "CartPole-v1");
    assert!(policy["formula"].as_str().unwrap().starts_with("action = "));
    let obs: Vec<&str> = policy["obs_names"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_str().unwrap())
        .collect();
    for f in policy["features"].as_array().unwrap() {
        assert!(
            obs.contains(&f.as_str().unwrap()),
            "feature {f} is not an observation name"
        );
    }
    let test_mean = policy["test_mean"].as_f64().unwrap();
    assert!((8.0..=500.0).contains(&test_mean), "test mean {test_mean}");

    let front = json(&out.join("front.json"));
    let members = front["front"].as_array().unwrap();
    assert!(!members.is_empty());
    for m in members {
        for key in [
            "id",
            "mean",
            "std",
            "evaluations",
            "complexity",
            "features",
            "formula",
            "bytecode",
        ] {
            assert!(m.get(key).is_some(), "front member lacks {key}: {m}");
        }
    }
    let csv = std::fs::read_to_string(out.join("front.csv")).unwrap();
    assert_eq!(csv.lines().count(), members.len() + 1);
    assert!(csv.starts_with("id,mean,std,evaluations,complexity"));

    let run = json(&out.join("run.json"));
    assert!(run["episodes"].as_u64().unwrap() > 60);
    assert!(run["steps"].as_u64().unwrap() >= run["episodes"].as_u64().unwrap());
    assert!(run["wall_seconds"].as_f64().unwrap() > 0.0);
    let history = std::fs::read_to_string(out.join("history.csv")).unwrap();
    assert_eq!(history.lines().count(), 1 + 11, "header + generations 0..=10");
    let svg = std::fs::read_to_string(out.join("pareto.svg")).unwrap();
    assert!(svg.starts_with("<svg") && svg.trim_end().ends_with("</svg>"));
    let config = std::fs::read_to_string(out.join("config.toml")).unwrap();
    assert!(
        config.contains("mu = 24") && config.contains("id = \"CartPole-v1\""),
        "{config}"
    );

    // eval with the recorded seed and count reproduces the test exactly; another seed runs too.
    let policy_path = out.join("policy.json").display().to_string();
    let eval = ok(&["eval", &policy_path, "--episodes", "60"]);
    assert!(eval.contains("reproduced exactly"), "{eval}");
    let other = ok(&[
        "eval",
        &policy_path,
        "--episodes",
        "5",
        "--seed",
        "99",
        "--threads",
        "1",
    ]);
    assert!(other.contains("over 5 episodes"), "{other}");

    // eval takes the run directory for its policy, as show and export do.
    let by_dir = ok(&["eval", &out_s, "--episodes", "60"]);
    assert_eq!(by_dir.lines().next(), eval.lines().next(), "{by_dir}");
    assert!(by_dir.contains("reproduced exactly"), "{by_dir}");

    // show prints the front and the chosen formula.
    let shown = ok(&["show", &out_s]);
    assert!(
        shown.contains(policy["formula"].as_str().unwrap().lines().next().unwrap()),
        "{shown}"
    );

    // This run's pick is on the front: its row is starred and there is no note.
    let starred: Vec<&str> = shown.lines().filter(|l| l.starts_with('*')).collect();
    assert_eq!(starred.len(), 1, "{shown}");
    assert!(
        !shown.contains("not on the front") && !stdout.contains("not on the front"),
        "{shown}"
    );

    // show lists each distinct policy once; the run's members add up to the front.
    assert!(shown.contains("dups"), "{shown}");
    assert!(stdout.contains("distinct policies"), "{stdout}");

    // A second train into the same directory is refused.
    let err = failed(&train_small(&cfg, &out_s, &[]));
    assert!(err.contains("already holds a run"), "{err}");

    // A policy whose environment differs from the native one in a field other than id/implementation/version:
    // the error names that field.
    let mut edited = policy.clone();
    edited["env"]["max_episode_steps"] = serde_json::json!(200);
    let edited_path = base.join("edited-policy.json");
    std::fs::write(&edited_path, serde_json::to_string(&edited).unwrap()).unwrap();
    let err = failed(&["eval", &edited_path.display().to_string(), "--episodes", "5"]);
    assert!(
        err.contains("differs in max_episode_steps (200 vs 500)") && err.contains("--listen"),
        "{err}"
    );
}

#[test]
fn messages_for_non_native_envs_unfinished_runs_and_other_directories() {
    let base = scratch("messages");
    // An id with no native copy: how to run it.
    let err = failed(&[
        "train",
        "--env",
        "Hopper-v5",
        "--out",
        &base.join("hopper").display().to_string(),
    ]);
    assert!(
        err.contains("Hopper-v5 is not one of gprl's native environments")
            && err.contains("--listen")
            && err.contains("gprl-py-worker")
            && !err.contains("did you mean"),
        "{err}"
    );
    assert!(
        !base.join("hopper").exists(),
        "nothing is written for a run that cannot start"
    );

    // A typo of a native id: the one meant.
    for typo in ["CartPol-v1", "cartpole-v1"] {
        let err = failed(&[
            "train",
            "--env",
            typo,
            "--out",
            &base.join("typo").display().to_string(),
        ]);
        assert!(err.contains("did you mean `CartPole-v1`?"), "{err}");
    }

    // show on a directory that is not a run, and on one that does not exist.
    let err = failed(&["show", &base.display().to_string()]);
    let expected = format!(
        "{} is not a gprl run directory (no config.toml / checkpoint.json)",
        base.display()
    );
    assert!(err.contains(&expected), "{err}");
    let err = failed(&["show", &base.join("nowhere").display().to_string()]);
    assert!(err.contains("no such directory"), "{err}");
}

#[test]
fn tracing_output_has_no_colour_escapes_when_stderr_is_not_a_terminal() {
    let base = scratch("ansi");
    let cfg = write_config(&base);
    let out = Command::new(GPRL)
        .args(train_small(&cfg, &base.join("run").display().to_string(), &[]))
        .env("RUST_LOG", "gprl_coordinator=debug,gprl_engine=debug")
        .output()
        .expect("running gprl");
    assert!(out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("generation done"), "debug logs are on: {err}");
    assert!(!err.contains('\u{1b}'), "ANSI escapes in piped logs: {err:?}");
}

#[test]
fn resume_after_a_stop_matches_the_uninterrupted_run() {
    let base = scratch("resume");
    let cfg = write_config(&base);
    let whole = base.join("whole").display().to_string();
    let cut = base.join("cut").display().to_string();
    ok(&train_small(&cfg, &whole, &["--threads", "1"]));
    let stopped = ok(&train_small(&cfg, &cut, &["--stop-after-generations", "4"]));
    assert!(stopped.contains("stopped after generation 4"), "{stopped}");
    assert!(!Path::new(&cut).join("front.json").exists());
    // show says what to do with an interrupted run.
    let err = failed(&["show", &cut]);
    let expected = format!("run not finished (generation 4 of 10); resume with `gprl train --resume {cut}`");
    assert!(err.contains(&expected), "{err}");
    ok(&["train", "--resume", &cut, "--threads", "2"]);
    let a = std::fs::read(Path::new(&whole).join("front.json")).unwrap();
    let b = std::fs::read(Path::new(&cut).join("front.json")).unwrap();
    assert_eq!(a, b, "resumed front.json differs from the uninterrupted one");
    assert_eq!(json(&Path::new(&cut).join("run.json"))["sessions"], 2);

    // Resuming a finished run says so, succeeds, and leaves every output as it was (run.json holds timings,
    // so a rewrite would change its bytes; the modification times would change too).
    let files = [
        "run.json",
        "policy.json",
        "front.json",
        "pareto.svg",
        "checkpoint.json",
        "config.toml",
    ];
    let before: Vec<(Vec<u8>, std::time::SystemTime)> = files
        .iter()
        .map(|f| {
            let p = Path::new(&cut).join(f);
            (
                std::fs::read(&p).unwrap(),
                std::fs::metadata(&p).unwrap().modified().unwrap(),
            )
        })
        .collect();
    let again = ok(&["train", "--resume", &cut]);
    assert!(
        again.contains("is a finished run") && again.contains("nothing to resume"),
        "{again}"
    );
    for (f, (bytes, mtime)) in files.iter().zip(before) {
        let p = Path::new(&cut).join(f);
        assert_eq!(std::fs::read(&p).unwrap(), bytes, "{f} was rewritten");
        assert_eq!(
            std::fs::metadata(&p).unwrap().modified().unwrap(),
            mtime,
            "{f} was rewritten"
        );
    }
}

#[test]
fn generations_sets_the_total_and_takes_a_finished_run_further() {
    let base = scratch("generations");
    let cfg = write_config(&base);
    let whole = base.join("whole").display().to_string();
    let short = base.join("short").display().to_string();
    ok(&train_small(&cfg, &whole, &[]));
    ok(&train_small(&cfg, &short, &["--generations", "6"]));
    assert_eq!(json(&Path::new(&short).join("front.json"))["generations"], 6);
    let more = ok(&["train", "--resume", &short, "--generations", "10"]);
    assert!(
        more.contains("6 → 10 generations (the finished run goes on; its final files are replaced when it finishes)"),
        "{more}"
    );
    for f in ["front.json", "policy.json", "config.toml"] {
        assert!(
            std::fs::read(Path::new(&whole).join(f)).unwrap() == std::fs::read(Path::new(&short).join(f)).unwrap(),
            "{f}: a 6-generation run taken to 10 differs from the 10-generation run"
        );
    }
    let err = failed(&["train", "--resume", &short, "--generations", "9"]);
    assert!(
        err.contains(&format!(
            "--generations 9 for {short}: the run has completed generation 10; its total cannot be less (9 asked)"
        )),
        "{err}"
    );
    let same = ok(&["train", "--resume", &short, "--generations", "10"]);
    assert!(same.contains("is a finished run"), "{same}");
    // Taken further, stopped, and ended where it stopped: the files of that end, not the earlier end's.
    ok(&[
        "train",
        "--resume",
        &short,
        "--generations",
        "14",
        "--stop-after-generations",
        "12",
    ]);
    let shown = ok(&["show", &short]);
    assert!(
        shown.contains("note: the run now goes to 14 generations (at generation 12;") && shown.contains("after 10"),
        "{shown}"
    );
    let ended = ok(&["train", "--resume", &short, "--generations", "12"]);
    assert!(
        ended.contains("14 → 12 generations") && ended.contains("test:"),
        "{ended}"
    );
    let twelve = base.join("twelve").display().to_string();
    ok(&train_small(&cfg, &twelve, &["--generations", "12"]));
    for f in ["front.json", "policy.json"] {
        assert!(
            std::fs::read(Path::new(&twelve).join(f)).unwrap() == std::fs::read(Path::new(&short).join(f)).unwrap(),
            "{f}: a 10-generation run taken to 14, stopped at 12 and ended there differs from the 12-generation run"
        );
    }
    assert!(!ok(&["show", &short]).contains("note:"));
    assert!(ok(&["train", "--resume", &short]).contains("is a finished run (12 generations"));
    let err = failed(&train_small(
        &cfg,
        &base.join("zero").display().to_string(),
        &["--generations", "0"],
    ));
    assert!(err.contains("evolution.generations"), "{err}");
    let _ = std::fs::remove_dir_all(&base);
}

#[test]
fn time_ends_the_run_as_the_run_of_the_generations_it_reached() {
    let base = scratch("time");
    let cfg = write_config(&base);
    let timed = base.join("timed").display().to_string();
    let one = base.join("one").display().to_string();
    // A millisecond: the run ends early (at generation 1 unless a generation takes less than a millisecond on
    // this machine), and says so.
    let stdout = ok(&train_small(&cfg, &timed, &["--time", "0.001"]));
    assert!(stdout.contains("test:"), "{stdout}");
    let info = json(&Path::new(&timed).join("run.json"));
    let reached = info["generations"].as_u64().unwrap_or(0);
    assert!((1..10).contains(&reached), "{info}");
    assert_eq!(
        (
            info["planned_generations"].as_u64(),
            info["time_limit_seconds"].as_f64()
        ),
        (Some(10), Some(0.001)),
        "{info}"
    );
    ok(&train_small(&cfg, &one, &["--generations", &reached.to_string()]));
    for f in ["front.json", "policy.json", "config.toml"] {
        assert!(
            std::fs::read(Path::new(&timed).join(f)).unwrap() == std::fs::read(Path::new(&one).join(f)).unwrap(),
            "{f}: the run ended by --time at generation {reached} differs from the {reached}-generation run"
        );
    }
    for (bad, why) in [
        ("5x", "\"5x\" has the unit \"x\"; give s, m or h (90s, 30m, 2h)"),
        ("0", "\"0\" is not a time more than 0"),
        ("soon", "\"soon\" has the unit \"soon\""),
        ("2e9", "\"2e9\" is not a time more than 0 (and at most 1e9 s)"),
    ] {
        let err = failed(&train_small(
            &cfg,
            &base.join("bad").display().to_string(),
            &["--time", bad],
        ));
        assert!(
            err.contains(&format!("invalid value '{bad}' for '--time <DURATION>'")) && err.contains(why),
            "{err}"
        );
    }
    let _ = std::fs::remove_dir_all(&base);
}

#[test]
fn print_config_and_config_errors() {
    let base = scratch("config");
    let printed = ok(&["train", "--env", "Acrobot-v1", "--seed", "5", "--print-config"]);
    assert!(
        printed.contains("seed = 5") && printed.contains("[evolution]") && printed.contains("Acrobot-v1"),
        "{printed}"
    );
    // What is printed is a valid config file.
    let path = base.join("printed.toml");
    std::fs::write(&path, &printed).unwrap();
    let again = ok(&["train", "--config", &path.display().to_string(), "--print-config"]);
    assert_eq!(printed, again);

    let bad = base.join("bad.toml");
    std::fs::write(&bad, "[evolution]\nmu = 10\nlamda = 5\n").unwrap();
    let err = failed(&["train", "--env", "CartPole-v1", "--config", &bad.display().to_string()]);
    assert!(err.contains("lamda") && err.contains("line 3"), "{err}");

    let err = failed(&["train", "--print-config"]);
    assert!(err.contains("--env"), "{err}");
}

#[test]
fn env_implementation_comes_from_the_config_and_the_flag_overrides_it() {
    let base = scratch("env-impl");
    let printed = ok(&["train", "--env", "CartPole-v1", "--print-config"]);
    assert!(printed.contains("implementation = \"auto\""), "{printed}");
    let cfg = base.join("gym.toml");
    std::fs::write(&cfg, "[env]\nid = \"CartPole-v1\"\nimplementation = \"gymnasium\"\n").unwrap();
    let cfg = cfg.display().to_string();
    let printed = ok(&["train", "--config", &cfg, "--print-config"]);
    assert!(printed.contains("implementation = \"gymnasium\""), "{printed}");
    let printed = ok(&["train", "--config", &cfg, "--env-impl", "gprl-native", "--print-config"]);
    assert!(printed.contains("implementation = \"gprl-native\""), "{printed}");

    // gymnasium runs only on (Python) workers: without --listen the run is refused before it starts.
    let err = failed(&[
        "train",
        "--config",
        &cfg,
        "--out",
        &base.join("run").display().to_string(),
    ]);
    assert!(err.contains("gymnasium") && err.contains("--listen"), "{err}");

    let bad = base.join("bad.toml");
    std::fs::write(&bad, "[env]\nimplementation = \"bullet\"\n").unwrap();
    let err = failed(&["train", "--env", "CartPole-v1", "--config", &bad.display().to_string()]);
    assert!(err.contains("env.implementation") && err.contains("bullet"), "{err}");
    let err = failed(&[
        "train",
        "--env",
        "CartPole-v1",
        "--env-impl",
        "bullet",
        "--print-config",
    ]);
    assert!(err.contains("--env-impl bullet") && err.contains("gymnasium"), "{err}");
}

#[test]
fn linear_gp_trains_shows_and_evals_through_the_binary() {
    let base = scratch("linear");
    let config = write_config(&base);
    let out = base.join("run");
    let out_s = out.display().to_string();
    let printed = ok(&["train", "--env", "CartPole-v1", "--genome", "linear", "--print-config"]);
    assert!(
        printed.contains("kind = \"linear\"")
            && printed.contains("selection = \"tournament\"")
            && printed.contains("[linear]"),
        "{printed}"
    );
    ok(&[
        "train",
        "--env",
        "CartPole-v1",
        "--genome",
        "linear",
        "--config",
        &config,
        "--out",
        &out_s,
    ]);
    let policy = json(&out.join("policy.json"));
    assert_eq!(policy["genome"], "linear");
    assert!(policy["linear"]["code"].is_array(), "{policy}");
    assert!(policy["formula"].as_str().unwrap().contains("action = "), "{policy}");
    // show prints the straight-line code; eval re-derives it from the program and reproduces the test.
    let shown = ok(&["show", &out_s]);
    assert!(shown.contains("action = ") && shown.contains("chosen"), "{shown}");
    let policy_path = out.join("policy.json").display().to_string();
    let eval = ok(&["eval", &policy_path, "--episodes", "60"]);
    assert!(eval.contains("reproduced exactly"), "{eval}");
    // A resumed linear run is refused a genome flag (the checkpoint names its genome).
    let err = failed(&["train", "--resume", &out_s, "--genome", "tree"]);
    assert!(err.contains("--genome"), "{err}");
}

/// `gprl ARGS` with stdout a pipe whose reader is already gone: every write to stdout fails (EPIPE), as in
/// `gprl train … | head -1` once head has its line. Returns the exit status and stderr.
fn with_closed_stdout(args: &[&str]) -> (std::process::ExitStatus, String) {
    let (reader, writer) = std::io::pipe().expect("a pipe");
    drop(reader);
    let out = Command::new(GPRL)
        .args(args)
        .stdout(writer)
        .output()
        .expect("running gprl");
    (out.status, String::from_utf8_lossy(&out.stderr).into_owned())
}

#[test]
fn a_closed_stdout_ends_printing_and_the_run_goes_on_to_its_end() {
    let base = scratch("pipe");
    let cfg = write_config(&base);
    let out = base.join("run");
    let out_s = out.display().to_string();
    // Closed from the start: the run trains, tests and writes its directory, and ends as it would have.
    let (status, err) = with_closed_stdout(&train_small(&cfg, &out_s, &[]));
    assert!(status.success(), "{status}: {err}");
    assert!(!err.contains("panicked"), "{err}");
    assert!(out.join("policy.json").is_file() && out.join("front.json").is_file());
    // The same result as a run whose output is read.
    let read = base.join("read");
    ok(&train_small(&cfg, &read.display().to_string(), &[]));
    assert_eq!(
        std::fs::read(out.join("front.json")).unwrap(),
        std::fs::read(read.join("front.json")).unwrap()
    );
    // show and eval stop printing and succeed.
    for args in [
        vec!["show", out_s.as_str()],
        vec!["eval", &format!("{out_s}/policy.json"), "--episodes", "5"],
    ] {
        let (status, err) = with_closed_stdout(&args);
        assert!(
            status.success() && !err.contains("panicked"),
            "{args:?}: {status}: {err}"
        );
    }
    // A reader that goes away after the first line, as `| head -1` does.
    let script = format!(
        "set -o pipefail; '{GPRL}' train --env CartPole-v1 --config '{cfg}' --out '{}' | head -1",
        base.join("head").display()
    );
    let piped = Command::new("bash").args(["-c", &script]).output().expect("bash");
    let err = String::from_utf8_lossy(&piped.stderr);
    assert!(
        piped.status.success() && !err.contains("panicked"),
        "{}: {err}",
        piped.status
    );
    assert_eq!(String::from_utf8_lossy(&piped.stdout).lines().count(), 1);
    assert!(base.join("head/policy.json").is_file());
}

#[test]
fn bench_says_where_its_python_reference_comes_from() {
    let out = ok(&["bench", "--generations", "1", "--threads", "1"]);
    let reference = out
        .lines()
        .find(|l| l.contains("Python reference"))
        .unwrap_or_else(|| panic!("{out}"));
    assert!(
        reference.starts_with("recorded Python reference 17.8 µs/step → ")
            && reference.contains("measured 2026-12-13 on the project's 2-core machine, not on this one"),
        "{reference}"
    );
    let given = ok(&[
        "bench",
        "--generations",
        "1",
        "--threads",
        "1",
        "--python-us-per-step",
        "9.5",
    ]);
    assert!(
        given.contains("Python reference 9.5 µs/step (given with --python-us-per-step) → "),
        "{given}"
    );
    let other = ok(&["bench", "--env", "Pendulum-v1", "--generations", "1", "--threads", "1"]);
    assert!(other.contains("no Python reference for Pendulum-v1"), "{other}");
    assert!(!other.contains('×'), "{other}");
}

/// A short Acrobot run whose pick (the evaluation floor: 80 % of the most episodes) is a member the front
/// dominates: chosen complexity 86 at about -80.5 over 21 episodes, a front member of complexity 7 at -79.0 over 5.
const ACROBOT_OFF_FRONT: &str = "
seed = 2
[env]
id = \"Acrobot-v1\"
[evolution]
mu = 24
lambda = 24
generations = 10
[ucb]
k = 6
[schedule]
last = 4
steps = [{ until = 5, budget = 2 }]
[test]
episodes = 20
";

#[test]
fn a_chosen_policy_off_the_front_is_starred_and_its_floor_explained() {
    let base = scratch("off-front");
    let cfg = base.join("acrobot.toml");
    std::fs::write(&cfg, ACROBOT_OFF_FRONT).unwrap();
    let out = base.join("run");
    let out_s = out.display().to_string();
    let summary = ok(&[
        "train",
        "--config",
        &cfg.display().to_string(),
        "--out",
        &out_s,
        "--threads",
        "2",
    ]);
    let policy = json(&out.join("policy.json"));
    let front = json(&out.join("front.json"));
    let id = policy["id"].as_u64().unwrap();
    assert!(
        front["front"]
            .as_array()
            .unwrap()
            .iter()
            .all(|e| e["id"] != id && e["chosen"] == false),
        "the run this test is about picks off the front: {front}"
    );
    let note = "the chosen policy is not on the front: the pick considers only policies evaluated on at least 80% as \
                many episodes as the most-evaluated member (pick.min_evaluations = 0.8)";
    assert!(summary.contains(&format!("note: {note}")), "{summary}");

    let shown = ok(&["show", &out_s]);
    let starred: Vec<&str> = shown.lines().filter(|l| l.starts_with('*')).collect();
    assert_eq!(starred.len(), 1, "{shown}");
    assert!(
        starred[0].split_whitespace().nth(1) == Some(id.to_string().as_str())
            && starred[0].ends_with("(not on the front)"),
        "{shown}"
    );
    assert!(shown.contains(note), "{shown}");
    let svg = std::fs::read_to_string(out.join("pareto.svg")).unwrap();
    assert!(
        svg.contains("chosen: off the front (pick.min_evaluations = 0.8"),
        "pareto.svg's legend"
    );
}

#[test]
fn quiet_runs_quoted_resume_hints_and_export_by_extension() {
    let base = scratch("polish");
    let cfg = write_config(&base);
    // --quiet: the start and the summary, no line per generation.
    let quiet = base.join("quiet run");
    let out = ok(&train_small(&cfg, &quiet.display().to_string(), &["--quiet"]));
    assert!(
        out.contains("training CartPole-v1") && out.contains("chosen policy #"),
        "{out}"
    );
    assert!(!out.lines().any(|l| l.starts_with("gen ")), "{out}");
    // A stopped run in a directory with a space: the hint pastes as one argument.
    let stopped = base.join("stopped run");
    let out = ok(&train_small(
        &cfg,
        &stopped.display().to_string(),
        &["--stop-after-generations", "2", "--threads", "1"],
    ));
    let hint = format!("continue with: gprl train --resume '{}' --threads 1", stopped.display());
    assert!(out.contains(&hint), "{hint}\n{out}");
    // export -o FILE infers the language from the extension.
    let policy = quiet.join("policy.json").display().to_string();
    for (name, marker) in [
        ("p.rs", "pub fn "),
        ("p.py", "def "),
        ("p.c", "#include <math.h>"),
        ("p.tex", "\\"),
    ] {
        let file = base.join(name);
        ok(&["export", &policy, "-o", &file.display().to_string()]);
        let text = std::fs::read_to_string(&file).unwrap();
        assert!(text.contains(marker), "{name}: {text}");
    }
    let err = failed(&["export", &policy, "-o", &base.join("p.txt").display().to_string()]);
    assert!(err.contains("--lang is required"), "{err}");
}
