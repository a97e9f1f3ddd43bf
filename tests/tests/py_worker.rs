//! End-to-end tests of the Python worker: a real `gprl train` coordinator serving gymnasium environments to
//! real `gprl-py-worker` processes (CartPole-v1 through gymnasium, InvertedPendulum-v5 on MuJoCo,
//! LunarLanderContinuous-v3 on Box2D), and the Python worker's pytest suite, so that the one test command
//! (`cargo test --workspace --release`) covers Python too.
//!
//! The Python environment is `<repo>/.venv` (`scripts/setup-python.sh` makes it); `GPRL_PY_WORKER` may name
//! another `gprl-py-worker`. A missing one fails these tests with the commands that create it.

use std::io::{BufRead, BufReader, Read};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::mpsc::{self, Receiver};
use std::sync::{Mutex, MutexGuard};
use std::time::{Duration, Instant};

/// The tests take the two cores each: one at a time.
static SERIAL: Mutex<()> = Mutex::new(());

/// How to make the Python environment, for failure messages.
const SETUP: &str = "create it with `scripts/setup-python.sh` (or: python3 -m venv .venv && \
                     .venv/bin/pip install -r py-worker/requirements.txt && .venv/bin/pip install ./py-worker)";

fn serial() -> MutexGuard<'static, ()> {
    // A failed test poisons the lock; the others still run.
    SERIAL.lock().unwrap_or_else(|e| e.into_inner())
}

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).parent().expect("tests/ has a parent").to_path_buf()
}

/// The `gprl-py-worker` to run: `$GPRL_PY_WORKER`, or the repository's venv's.
fn py_worker() -> PathBuf {
    let path = std::env::var_os("GPRL_PY_WORKER")
        .map(PathBuf::from)
        .unwrap_or_else(|| repo().join(".venv/bin/gprl-py-worker"));
    assert!(path.is_file(), "the Python worker {} does not exist: {SETUP}", path.display());
    path
}

fn venv_python() -> PathBuf {
    let path = repo().join(".venv/bin/python");
    assert!(path.is_file(), "the Python environment {} does not exist: {SETUP}", path.display());
    path
}

/// A fresh scratch directory for one test.
fn scratch(name: &str) -> PathBuf {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("py_worker-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("create a scratch directory");
    dir
}

/// A child process whose stdout and stderr lines are collected (and forwarded to a channel).
struct Proc {
    name: String,
    child: Child,
    lines: Receiver<String>,
    log: Vec<String>,
}

impl Proc {
    fn spawn(name: &str, cmd: &mut Command) -> Proc {
        let mut child = cmd
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap_or_else(|e| panic!("cannot start {name} ({cmd:?}): {e}"));
        let (tx, rx) = mpsc::channel();
        let out: Box<dyn Read + Send> = Box::new(child.stdout.take().expect("piped stdout"));
        let err: Box<dyn Read + Send> = Box::new(child.stderr.take().expect("piped stderr"));
        for stream in [out, err] {
            let tx = tx.clone();
            std::thread::spawn(move || {
                for line in BufReader::new(stream).lines().map_while(Result::ok) {
                    if tx.send(line).is_err() {
                        break;
                    }
                }
            });
        }
        Proc { name: name.to_string(), child, lines: rx, log: Vec::new() }
    }

    /// Collects the lines printed so far.
    fn drain(&mut self) {
        while let Ok(line) = self.lines.try_recv() {
            self.log.push(line);
        }
    }

    fn transcript(&mut self) -> String {
        self.drain();
        format!("--- {} output ---\n{}", self.name, self.log.join("\n"))
    }

    /// Waits for a line containing `needle` and returns it.
    fn wait_for_line(&mut self, needle: &str, timeout: Duration) -> String {
        let deadline = Instant::now() + timeout;
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            match self.lines.recv_timeout(left.min(Duration::from_millis(200))) {
                Ok(line) => {
                    self.log.push(line.clone());
                    if line.contains(needle) {
                        return line;
                    }
                }
                Err(_) if Instant::now() >= deadline => {
                    let _ = self.child.kill();
                    let transcript = self.transcript();
                    panic!("{} printed no `{needle}` within {timeout:?}\n{transcript}", self.name);
                }
                Err(_) => {
                    if let Ok(Some(status)) = self.child.try_wait() {
                        let transcript = self.transcript();
                        panic!("{} exited ({status}) before printing `{needle}`\n{transcript}", self.name);
                    }
                }
            }
        }
    }

    /// Waits for the process to exit, killing it (and failing) after `timeout`.
    fn wait(&mut self, timeout: Duration) -> ExitStatus {
        let deadline = Instant::now() + timeout;
        loop {
            self.drain();
            if let Some(status) = self.child.try_wait().expect("try_wait") {
                // Give the reader threads a moment to pass on the last lines.
                std::thread::sleep(Duration::from_millis(100));
                self.drain();
                return status;
            }
            if Instant::now() >= deadline {
                let _ = self.child.kill();
                let _ = self.child.wait();
                let transcript = self.transcript();
                panic!("{} did not exit within {timeout:?}\n{transcript}", self.name);
            }
            std::thread::sleep(Duration::from_millis(50));
        }
    }
}

impl Drop for Proc {
    fn drop(&mut self) {
        // Never leave a coordinator or worker behind a failed test.
        if let Ok(None) = self.child.try_wait() {
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
    }
}

/// The port in a `listening on 127.0.0.1:PORT` line.
fn port_of(line: &str) -> u16 {
    let addr = line.split("listening on").nth(1).expect("the needle is in the line").trim();
    let port = addr.rsplit(':').next().expect("HOST:PORT");
    port.trim_end_matches(|c: char| !c.is_ascii_digit()).parse().unwrap_or_else(|e| panic!("port in `{line}`: {e}"))
}

/// What a finished run reported.
struct RunOutcome {
    test_mean: f64,
    coordinator_log: String,
}

/// Runs `gprl train` for `env` with `config` (TOML) on an ephemeral port with no local workers, and `workers`
/// Python workers of `procs` processes each; returns the chosen policy's test mean.
fn train_with_py_workers(env: &str, extra: &[&str], config: &str, workers: usize, procs: usize, limit: Duration) -> RunOutcome {
    let dir = scratch(env);
    let config_path = dir.join("config.toml");
    std::fs::write(&config_path, config).expect("write the config");
    let out = dir.join("run");
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_gprl"));
    cmd.args(["train", "--env", env])
        .args(extra)
        .args(["--listen", "127.0.0.1:0", "--local-workers", "0", "--config"])
        .arg(&config_path)
        .arg("--out")
        .arg(&out);
    let mut coordinator = Proc::spawn("gprl train", &mut cmd);
    let port = port_of(&coordinator.wait_for_line("listening on", Duration::from_secs(30)));
    let worker_bin = py_worker();
    let mut pool: Vec<Proc> = (0..workers)
        .map(|i| {
            let mut cmd = Command::new(&worker_bin);
            cmd.args(["--coordinator", &format!("http://127.0.0.1:{port}"), "--procs", &procs.to_string()])
                .args(["--name", &format!("py-{i}"), "--reconnect-timeout", "20"]);
            Proc::spawn(&format!("gprl-py-worker {i}"), &mut cmd)
        })
        .collect();
    let status = coordinator.wait(limit);
    let mut logs = coordinator.transcript();
    for w in &mut pool {
        logs.push('\n');
        logs.push_str(&w.transcript());
    }
    assert!(status.success(), "gprl train failed ({status})\n{logs}");
    // The coordinator tells its workers the run is over; they exit 0.
    for w in &mut pool {
        let st = w.wait(Duration::from_secs(30));
        let transcript = w.transcript();
        assert!(st.success(), "{} exited with {st}\n{transcript}\n{logs}", w.name);
    }
    let policy = out.join("policy.json");
    let text = std::fs::read_to_string(&policy).unwrap_or_else(|e| panic!("{}: {e}\n{logs}", policy.display()));
    let json: serde_json::Value = serde_json::from_str(&text).expect("policy.json is JSON");
    let test_mean = json["test_mean"].as_f64().unwrap_or_else(|| panic!("no test_mean in {text}"));
    RunOutcome { test_mean, coordinator_log: logs }
}

#[test]
fn python_suite_passes() {
    let _serial = serial();
    let output = Command::new(venv_python())
        .args(["-m", "pytest", "py-worker/tests", "-q", "-p", "no:cacheprovider"])
        .current_dir(repo())
        .output()
        .expect("run pytest");
    let text = format!("{}{}", String::from_utf8_lossy(&output.stdout), String::from_utf8_lossy(&output.stderr));
    assert!(output.status.success(), "pytest failed ({})\n{text}", output.status);
    assert!(text.contains(" passed"), "pytest ran no test:\n{text}");
}

#[test]
fn cartpole_through_gymnasium_reaches_475() {
    let _serial = serial();
    let config = "seed = 1\n\
                  [evolution]\nmu = 40\nlambda = 40\ngenerations = 6\n\
                  [schedule]\nsteps = []\nlast = 2\n\
                  [test]\nepisodes = 100\n";
    let run = train_with_py_workers("CartPole-v1", &["--env-impl", "gymnasium"], config, 1, 2, Duration::from_secs(120));
    assert!(run.test_mean >= 475.0, "test mean {} < 475\n{}", run.test_mean, run.coordinator_log);
}

#[test]
fn inverted_pendulum_on_mujoco_reaches_950() {
    let _serial = serial();
    let config = "seed = 1\n\
                  [evolution]\nmu = 40\nlambda = 40\ngenerations = 6\n\
                  [schedule]\nsteps = []\nlast = 2\n\
                  [test]\nepisodes = 50\n";
    let run = train_with_py_workers("InvertedPendulum-v5", &[], config, 1, 2, Duration::from_secs(150));
    assert!(run.test_mean >= 950.0, "test mean {} < 950\n{}", run.test_mean, run.coordinator_log);
}

#[test]
fn lunar_lander_continuous_run_completes_with_two_workers() {
    let _serial = serial();
    let config = "seed = 1\n\
                  [evolution]\nmu = 16\nlambda = 16\ngenerations = 2\n\
                  [schedule]\nsteps = []\nlast = 1\n\
                  [test]\nepisodes = 10\n";
    let run = train_with_py_workers("LunarLanderContinuous-v3", &[], config, 2, 1, Duration::from_secs(120));
    assert!(run.test_mean.is_finite(), "test mean {}\n{}", run.test_mean, run.coordinator_log);
}

#[test]
fn an_unknown_environment_is_refused_at_registration_time() {
    let _serial = serial();
    let dir = scratch("unknown");
    // The coordinator waits for a worker that can run the id; the Python worker asks RunInfo, fails to make it
    // and exits before registering.
    let config = dir.join("config.toml");
    std::fs::write(&config, "[evolution]\nmu = 4\nlambda = 4\ngenerations = 1\n").expect("write the config");
    let mut coordinator = Proc::spawn(
        "gprl train",
        Command::new(env!("CARGO_BIN_EXE_gprl"))
            .args(["train", "--env", "NoSuchEnv-v3", "--listen", "127.0.0.1:0", "--local-workers", "0", "--config"])
            .arg(&config)
            .arg("--out")
            .arg(dir.join("run")),
    );
    let port = port_of(&coordinator.wait_for_line("listening on", Duration::from_secs(30)));
    let mut worker = Proc::spawn(
        "gprl-py-worker",
        Command::new(py_worker()).args(["--coordinator", &format!("http://127.0.0.1:{port}"), "--procs", "1"]),
    );
    let status = worker.wait(Duration::from_secs(60));
    let transcript = worker.transcript();
    assert_eq!(status.code(), Some(1), "the worker must fail\n{transcript}");
    assert!(
        transcript.contains("NoSuchEnv-v3") && transcript.contains("doesn't exist"),
        "the worker must say gymnasium has no such environment\n{transcript}"
    );
    // The coordinator is still waiting for a worker that can run it.
    assert!(coordinator.child.try_wait().expect("try_wait").is_none(), "{}", coordinator.transcript());
}
