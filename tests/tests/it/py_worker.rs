//! End-to-end tests of the Python worker: a real `gprl train` coordinator serving gymnasium environments to
//! real `gprl-py-worker` processes (CartPole-v1 through gymnasium, InvertedPendulum-v5 on MuJoCo,
//! LunarLanderContinuous-v3 on Box2D, a MAP-Elites run on BipedalWalker-v3), and the Python worker's pytest suite, so that the one test command
//! (`cargo test --workspace --release`) covers Python too.
//!
//! The Python environment is `<repo>/.venv` (`scripts/setup-python.sh` makes it); `GPRL_PY_WORKER` may name
//! another `gprl-py-worker`. A missing one fails these tests with the commands that create it.

use std::path::PathBuf;
use std::process::Command;
use std::time::Duration;

use gprl_tests::{
    PY_SETUP, Proc, arg, assert_done_with_workers, assert_same_front, bins, repo, scratch, serial, start_coordinator,
    start_py_worker, write,
};

fn venv_python() -> PathBuf {
    let path = repo().join(".venv/bin/python");
    assert!(
        path.is_file(),
        "the Python environment {} does not exist: {PY_SETUP}",
        path.display()
    );
    path
}

/// What a finished run reported.
struct RunOutcome {
    test_mean: f64,
    coordinator_log: String,
    /// The run directory.
    out: PathBuf,
}

impl RunOutcome {
    /// Asserts that the chosen policy's test mean is at least `floor`.
    fn assert_reached(&self, floor: f64) {
        assert!(
            self.test_mean >= floor,
            "test mean {} < {floor}\n{}",
            self.test_mean,
            self.coordinator_log
        );
    }
}

/// Runs `gprl train` for `env` with `config` (TOML) on an ephemeral port with no local workers, and `workers`
/// Python workers of `procs` processes each; returns the chosen policy's test mean.
fn train_with_py_workers(
    env: &str,
    extra: &[&str],
    config: &str,
    workers: usize,
    procs: usize,
    limit: Duration,
) -> RunOutcome {
    let dir = scratch(env!("CARGO_TARGET_TMPDIR"), &format!("py_worker-{env}"));
    let config_path = write(&dir, "config.toml", config);
    let out = dir.join("run");
    let (config_arg, out_arg) = (config_path.to_string_lossy(), out.to_string_lossy());
    let mut args = vec!["--env", env];
    args.extend_from_slice(extra);
    args.extend(["--local-workers", "0", "--config", &config_arg, "--out", &out_arg]);
    let (mut coordinator, port) = start_coordinator(bins!(), "gprl train", &args);
    let procs = procs.to_string();
    let mut pool: Vec<Proc> = (0..workers)
        .map(|i| start_py_worker(&format!("gprl-py-worker {i}"), port, &["--procs", &procs]))
        .collect();
    // The coordinator tells its workers the run is over; they exit 0.
    let logs = assert_done_with_workers(&mut coordinator, &mut pool, limit);
    let policy = out.join("policy.json");
    let text = std::fs::read_to_string(&policy).unwrap_or_else(|e| panic!("{}: {e}\n{logs}", policy.display()));
    let json: serde_json::Value = serde_json::from_str(&text).expect("policy.json is JSON");
    let test_mean = json["test_mean"]
        .as_f64()
        .unwrap_or_else(|| panic!("no test_mean in {text}"));
    RunOutcome {
        test_mean,
        coordinator_log: logs,
        out,
    }
}

#[test]
fn python_suite_passes() {
    let _serial = serial();
    let output = Command::new(venv_python())
        .args(["-m", "pytest", "py-worker/tests", "-q", "-p", "no:cacheprovider"])
        .current_dir(repo())
        .output()
        .expect("run pytest");
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&output.stdout),
        String::from_utf8_lossy(&output.stderr)
    );
    assert!(output.status.success(), "pytest failed ({})\n{text}", output.status);
    assert!(text.contains(" passed"), "pytest ran no test:\n{text}");
}

#[test]
fn cartpole_through_gymnasium_reaches_475() {
    let _serial = serial();
    // A small run (1 012 training episodes, 1/340 of the preset's) tested on the full 1000 episodes.
    // Runs are deterministic (results depend only on bytecode, environment and seed); with this budget seeds
    // 0–4 all reached 475 (484, 486, 500, 483, 487), so the test does not hang on one lucky seed.
    let config = "seed = 0\n\
                  [evolution]\nmu = 60\nlambda = 60\ngenerations = 10\n\
                  [schedule]\nsteps = []\nlast = 2\n\
                  [test]\nepisodes = 1000\n";
    let run = train_with_py_workers(
        "CartPole-v1",
        &["--env-impl", "gymnasium"],
        config,
        1,
        2,
        Duration::from_secs(120),
    );
    run.assert_reached(475.0);
}

#[test]
fn inverted_pendulum_on_mujoco_reaches_950() {
    let _serial = serial();
    // 5 580 training episodes (about 1/500 of the MuJoCo preset's), the preset's extended function set and the
    // default pick rule. Runs are deterministic; at this budget seeds 0–4 gave 1000, 1000, 1000, 493 and 266
    // on 100 test episodes (GP at 1/500 of the paper's budget does not always find the large angle gain), so
    // the test runs seed 0, and a change that breaks learning on MuJoCo still fails it.
    let config = "seed = 0\n\
                  [evolution]\nmu = 100\nlambda = 100\ngenerations = 30\n\
                  [schedule]\nsteps = []\nlast = 5\n\
                  [test]\nepisodes = 100\n";
    let run = train_with_py_workers("InvertedPendulum-v5", &[], config, 1, 2, Duration::from_secs(240));
    run.assert_reached(950.0);
}

#[test]
fn lunar_lander_continuous_run_completes_with_two_workers() {
    let _serial = serial();
    let config = "seed = 1\n\
                  [evolution]\nmu = 16\nlambda = 16\ngenerations = 2\n\
                  [schedule]\nsteps = []\nlast = 1\n\
                  [test]\nepisodes = 10\n";
    let run = train_with_py_workers("LunarLanderContinuous-v3", &[], config, 2, 1, Duration::from_secs(120));
    assert!(
        run.test_mean.is_finite(),
        "test mean {}\n{}",
        run.test_mean,
        run.coordinator_log
    );
}

#[test]
fn bipedal_walker_map_elites_run_completes_and_plots_its_archive() {
    let _serial = serial();
    // MAP-Elites over the hip angles (the preset's features and grid), at a small budget: 16 random policies,
    // 3 grid generations of 8 offspring (3 episodes each) and 2 of the NSGA-II pass, 5 test episodes.
    let config = "seed = 0\n\
                  [evolution]\nselection = \"map_elites\"\nmu = 8\nlambda = 8\ngenerations = 5\n\
                  [map_elites]\ninitial = 16\nnsga2_generations = 2\n\
                  [ucb]\nk = 2\n\
                  [schedule]\nsteps = []\nlast = 1\n\
                  [test]\nepisodes = 5\n";
    let run = train_with_py_workers("BipedalWalker-v3", &[], config, 1, 2, Duration::from_secs(120));
    assert!(
        run.test_mean.is_finite(),
        "test mean {}\n{}",
        run.test_mean,
        run.coordinator_log
    );
    let svg = std::fs::read_to_string(run.out.join("archive.svg")).expect("archive.svg is written");
    assert!(
        svg.starts_with("<svg") && svg.contains("#FF0000"),
        "a heatmap with the chosen cell marked"
    );
    let text = std::fs::read_to_string(run.out.join("archive.json")).expect("archive.json is written");
    let archive: serde_json::Value = serde_json::from_str(&text).expect("archive.json is JSON");
    assert_eq!(archive["generation"], 5);
    let names: Vec<&str> = archive["features"]
        .as_array()
        .unwrap()
        .iter()
        .map(|f| f["name"].as_str().unwrap())
        .collect();
    assert_eq!(names, ["hip1_angle", "hip2_angle"], "{text}");
    assert!(!archive["cells"].as_array().unwrap().is_empty(), "{text}");
    assert!(archive["chosen"].as_u64().is_some(), "{text}");
}

#[test]
fn an_unknown_environment_is_refused_at_registration_time() {
    let _serial = serial();
    let dir = scratch(env!("CARGO_TARGET_TMPDIR"), "py_worker-unknown");
    // The coordinator waits for a worker that can run the id; the Python worker learns it from RunInfo, cannot
    // make it, reports that to the coordinator (a registration that is only a report) and exits.
    let config = write(
        &dir,
        "config.toml",
        "[evolution]\nmu = 4\nlambda = 4\ngenerations = 1\n",
    );
    let out = dir.join("run");
    let args = [
        "--env",
        "NoSuchEnv-v3",
        "--local-workers",
        "0",
        "--config",
        &config.to_string_lossy(),
        "--out",
        &out.to_string_lossy(),
    ];
    let (mut coordinator, port) = start_coordinator(bins!(), "gprl train", &args);
    coordinator.wait_for_line("waiting for a worker", Duration::from_secs(30));
    let mut worker = start_py_worker("gprl-py-worker", port, &["--procs", "1"]);
    let status = worker.wait(Duration::from_secs(60));
    let transcript = worker.output();
    assert_eq!(status.code(), Some(1), "the worker must fail\n{}", worker.dump());
    assert!(
        transcript.contains("NoSuchEnv-v3") && transcript.contains("doesn't exist"),
        "the worker must say gymnasium has no such environment\n{}",
        worker.dump()
    );
    assert!(
        !transcript.contains("registered with"),
        "the worker must not register\n{}",
        worker.dump()
    );
    // The coordinator was told why: its log names the worker, the environment and gymnasium's error.
    let line = coordinator.wait_for_line("cannot run NoSuchEnv-v3", Duration::from_secs(10));
    assert!(line.contains("doesn't exist"), "{line}");
    drop(coordinator);
}

/// `gprl train` with `--python-workers` and `args`, run to its end within `limit`, with `envs` set for it (and
/// so for its Python processes); returns the process.
fn train_with_pipe_workers(args: &[&str], envs: &[(&str, &str)], limit: Duration) -> Proc {
    let python = venv_python();
    let mut cmd = Command::new(bins!().gprl);
    cmd.arg("train").args(args).args(["--python", arg(&python)]);
    for (k, v) in envs {
        cmd.env(k, v);
    }
    let mut p = Proc::spawn("gprl train --python-workers", cmd);
    p.wait(limit);
    p
}

/// The small CartPole run of the pipe tests, into `out`.
fn pipe_config(dir: &std::path::Path) -> PathBuf {
    write(
        dir,
        "config.toml",
        "seed = 3\n[evolution]\nmu = 16\nlambda = 16\ngenerations = 4\n[schedule]\nsteps = []\nlast = 2\n\
         [test]\nepisodes = 50\n",
    )
}

#[test]
fn python_workers_started_by_the_coordinator_give_the_run_grpc_workers_give() {
    let _serial = serial();
    let dir = scratch(env!("CARGO_TARGET_TMPDIR"), "py_worker-pipe");
    let config = pipe_config(&dir);
    let (piped, remote) = (dir.join("piped"), dir.join("remote"));
    let common = [
        "--env",
        "CartPole-v1",
        "--env-impl",
        "gymnasium",
        "--config",
        arg(&config),
    ];
    let mut args = common.to_vec();
    args.extend(["--python-workers", "2", "--out", arg(&piped)]);
    let mut run = train_with_pipe_workers(&args, &[], Duration::from_secs(120));
    assert!(run.wait(Duration::from_secs(1)).success(), "{}", run.dump());
    assert!(
        run.log.iter().any(|l| l.contains("2 workers (0 remote), 2 slots")),
        "the run starts with both processes\n{}",
        run.dump()
    );
    let mut args = common.to_vec();
    args.extend(["--local-workers", "0", "--out", arg(&remote)]);
    let (mut coordinator, port) = start_coordinator(bins!(), "gprl train", &args);
    let mut pool = vec![start_py_worker("gprl-py-worker", port, &["--procs", "2"])];
    assert_done_with_workers(&mut coordinator, &mut pool, Duration::from_secs(120));
    for file in ["front.json", "policy.json"] {
        let (a, b) = (std::fs::read(piped.join(file)), std::fs::read(remote.join(file)));
        assert!(a.is_ok() && a.as_ref().ok() == b.as_ref().ok(), "{file} differs");
    }
}

#[test]
fn a_python_worker_that_dies_is_started_again_and_the_run_is_the_same() {
    let _serial = serial();
    let dir = scratch(env!("CARGO_TARGET_TMPDIR"), "py_worker-mortal");
    let config = pipe_config(&dir);
    let tests = repo().join("py-worker/tests");
    let run = |out: &std::path::Path, envs: &[(&str, &str)]| {
        let args = [
            "--env",
            "GprlTest/Mortal-v0",
            "--config",
            arg(&config),
            "--python-workers",
            "2",
            "--py-import",
            "gprl_test_envs",
            "--py-path",
            arg(&tests),
            "--out",
            arg(out),
        ];
        let mut p = train_with_pipe_workers(&args, envs, Duration::from_secs(240));
        assert!(p.wait(Duration::from_secs(1)).success(), "{}", p.dump());
        p
    };
    let (mortal, immortal) = (dir.join("mortal"), dir.join("immortal"));
    // Each process dies at its 31st reset: about eight deaths over the run's 290 episodes.
    let p = run(&mortal, &[("GPRL_TEST_DIE_AFTER", "30")]);
    let restarts = p.log.iter().filter(|l| l.contains("starting it again")).count();
    assert!(restarts >= 4, "the processes died and were started again\n{}", p.dump());
    assert!(
        p.log.iter().any(|l| l.contains("exit status: 17")),
        "the death is logged with its status\n{}",
        p.dump()
    );
    run(&immortal, &[]);
    assert_same_front(&mortal, &immortal);
    assert_eq!(
        std::fs::read(mortal.join("policy.json")).ok(),
        std::fs::read(immortal.join("policy.json")).ok()
    );
}

#[test]
fn python_workers_that_cannot_run_the_environment_fail_the_run_saying_why() {
    let _serial = serial();
    let dir = scratch(env!("CARGO_TARGET_TMPDIR"), "py_worker-pipe-errors");
    let out = dir.join("run");
    let limit = Duration::from_secs(60);
    // No such interpreter: one clear line, no retry.
    let args = [
        "--env",
        "Pendulum-v1",
        "--env-impl",
        "gymnasium",
        "--python-workers",
        "2",
        "--out",
        arg(&out),
    ];
    let mut cmd = Command::new(bins!().gprl);
    cmd.arg("train").args(args).args(["--python", "/nonexistent/python3"]);
    let mut p = Proc::spawn("gprl train --python /nonexistent", cmd);
    let status = p.wait(limit);
    let text = p.output();
    assert!(
        !status.success() && text.contains("cannot start `/nonexistent/python3`"),
        "{text}"
    );
    assert!(!text.contains("starting it again"), "{text}");
    // An id gymnasium does not know: gymnasium's own error, named by the environment.
    let mut p = train_with_pipe_workers(
        &["--env", "NoSuchEnv-v3", "--python-workers", "1", "--out", arg(&out)],
        &[],
        limit,
    );
    let (status, text) = (p.wait(limit), p.output());
    assert!(!status.success(), "{text}");
    assert!(
        text.contains("cannot make NoSuchEnv-v3") && text.contains("doesn't exist"),
        "{text}"
    );
    // A native id on Python workers alone: told how to mean it.
    let mut p = train_with_pipe_workers(
        &["--env", "CartPole-v1", "--python-workers", "1", "--out", arg(&out)],
        &[],
        limit,
    );
    let (status, text) = (p.wait(limit), p.output());
    assert!(!status.success() && text.contains("--env-impl gymnasium"), "{text}");
    // A process stuck before it registers (an import that never returns) does not hold the run's end: the
    // run gives up waiting for a worker, and the process is killed.
    let tests = repo().join("py-worker/tests");
    let args = [
        "--env",
        "Pendulum-v1",
        "--env-impl",
        "gymnasium",
        "--python-workers",
        "1",
        "--py-import",
        "gprl_test_hang",
        "--py-path",
        arg(&tests),
        "--worker-wait",
        "3",
        "--out",
        arg(&out),
    ];
    let started = std::time::Instant::now();
    let mut p = train_with_pipe_workers(&args, &[], limit);
    let (status, text) = (p.wait(limit), p.output());
    assert!(!status.success() && text.contains("no worker registered"), "{text}");
    assert!(
        started.elapsed() < Duration::from_secs(30),
        "it took {:?}\n{text}",
        started.elapsed()
    );
    // --py-import without --python-workers.
    let mut cmd = Command::new(bins!().gprl);
    cmd.arg("train")
        .args(["--env", "Pendulum-v1", "--py-import", "m", "--out", arg(&out)]);
    let mut p = Proc::spawn("gprl train --py-import", cmd);
    let (status, text) = (p.wait(limit), p.output());
    assert!(!status.success() && text.contains("--python-workers"), "{text}");
}
