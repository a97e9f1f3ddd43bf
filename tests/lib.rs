//! Helpers for gprl's end-to-end tests, which live in `tests/tests/` and start the real `gprl` and
//! `gprl-worker` binaries: child processes whose output is collected line by line, a coordinator started on
//! `127.0.0.1:0` whose port is read from its `listening on` line, workers pointed at it, and small run
//! configurations. Every wait is bounded, so a broken build fails a test instead of hanging it.

pub mod webdriver;

use std::io::{BufRead, BufReader, Read};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::mpsc::{self, Receiver, RecvTimeoutError};
use std::sync::{Mutex, MutexGuard};
use std::time::{Duration, Instant};

/// The paths of the two binaries (from `env!("CARGO_BIN_EXE_…")` in the test crate, see [`bins!`]).
#[derive(Clone, Copy, Debug)]
pub struct Bins {
    /// The `gprl` binary.
    pub gprl: &'static str,
    /// The `gprl-worker` binary.
    pub worker: &'static str,
}

/// The [`Bins`] of the calling test crate.
#[macro_export]
macro_rules! bins {
    () => {
        $crate::Bins {
            gprl: env!("CARGO_BIN_EXE_e2e-gprl"),
            worker: env!("CARGO_BIN_EXE_e2e-gprl-worker"),
        }
    };
}

/// The end-to-end tests use both cores each: one at a time within a test binary.
static SERIAL: Mutex<()> = Mutex::new(());

/// Holds the one-test-at-a-time lock (a failed test poisons it; the others still run).
pub fn serial() -> MutexGuard<'static, ()> {
    SERIAL.lock().unwrap_or_else(|e| e.into_inner())
}

/// A fresh scratch directory for one test, under the target directory.
pub fn scratch(tmp_root: &str, name: &str) -> PathBuf {
    let dir = Path::new(tmp_root).join(format!("{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("create a scratch directory");
    dir
}

/// A small CartPole run: a few generations of a small population, so a run takes about a second.
pub const SMALL_CARTPOLE: &str = "seed = 7\n\
[env]\nid = \"CartPole-v1\"\n\
[evolution]\nmu = 16\nlambda = 16\ngenerations = 6\n\
[ucb]\nk = 8\n\
[schedule]\nlast = 4\n\
[test]\nepisodes = 40\n";

/// Writes `text` as `name` in `dir` and returns its path.
pub fn write(dir: &Path, name: &str, text: &str) -> PathBuf {
    let path = dir.join(name);
    std::fs::write(&path, text).expect("write a test file");
    path
}

/// A child process whose stdout and stderr lines are collected.
pub struct Proc {
    /// A name for failure messages.
    pub name: String,
    child: Child,
    lines: Receiver<String>,
    /// Every line seen so far.
    pub log: Vec<String>,
}

impl Proc {
    /// Starts `cmd` with both output streams captured.
    pub fn spawn(name: &str, mut cmd: Command) -> Proc {
        cmd.stdout(Stdio::piped()).stderr(Stdio::piped()).stdin(Stdio::null());
        let mut child = cmd.spawn().unwrap_or_else(|e| panic!("cannot start {name}: {e}"));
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
        Proc {
            name: name.to_string(),
            child,
            lines: rx,
            log: Vec::new(),
        }
    }

    /// The process id.
    pub fn pid(&self) -> u32 {
        self.child.id()
    }

    /// Waits for a line containing `needle` and returns it; panics with the output so far on timeout.
    pub fn wait_for_line(&mut self, needle: &str, timeout: Duration) -> String {
        let deadline = Instant::now() + timeout;
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            match self.lines.recv_timeout(left) {
                Ok(line) => {
                    self.log.push(line.clone());
                    if line.contains(needle) {
                        return line;
                    }
                }
                Err(RecvTimeoutError::Timeout) => panic!(
                    "{}: no line with `{needle}` within {timeout:?}\n{}",
                    self.name,
                    self.dump()
                ),
                Err(RecvTimeoutError::Disconnected) => {
                    panic!("{}: exited without a line with `{needle}`\n{}", self.name, self.dump())
                }
            }
        }
    }

    fn drain(&mut self) {
        while let Ok(line) = self.lines.try_recv() {
            self.log.push(line);
        }
    }

    /// Waits for the process to exit (killing it and panicking after `timeout`); collects its output.
    pub fn wait(&mut self, timeout: Duration) -> ExitStatus {
        let deadline = Instant::now() + timeout;
        loop {
            if let Some(status) = self.child.try_wait().expect("try_wait") {
                // Let the reader threads deliver the last lines.
                let grace = Instant::now() + Duration::from_millis(500);
                while Instant::now() < grace {
                    match self.lines.recv_timeout(Duration::from_millis(50)) {
                        Ok(line) => self.log.push(line),
                        Err(RecvTimeoutError::Disconnected) => break,
                        Err(RecvTimeoutError::Timeout) => {}
                    }
                }
                return status;
            }
            if Instant::now() >= deadline {
                let _ = self.child.kill();
                let _ = self.child.wait();
                self.drain();
                panic!("{} did not exit within {timeout:?}\n{}", self.name, self.dump());
            }
            self.drain();
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    /// Kills the process with SIGKILL and reaps it.
    pub fn kill(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
        self.drain();
    }

    /// Sends a signal by name (`INT`, `TERM`) with the system's `kill` command.
    pub fn signal(&self, name: &str) {
        let status = Command::new("kill")
            .args([format!("-{name}"), self.pid().to_string()])
            .status()
            .expect("run kill");
        assert!(status.success(), "kill -{name} {} failed", self.pid());
    }

    /// Waits for the process to exit 0 (see [`Proc::wait`]); panics with its output otherwise.
    pub fn assert_success(&mut self, timeout: Duration) {
        let status = self.wait(timeout);
        assert!(status.success(), "{} failed: {status}\n{}", self.name, self.dump());
    }

    /// Waits for the process to exit non-zero (see [`Proc::wait`]); panics with `why` and its output if it
    /// succeeded.
    pub fn assert_failure(&mut self, timeout: Duration, why: &str) {
        let status = self.wait(timeout);
        assert!(!status.success(), "{}: {why}, got {status}\n{}", self.name, self.dump());
    }

    /// Every line seen so far, as one string.
    pub fn output(&mut self) -> String {
        self.drain();
        self.log.join("\n")
    }

    /// The output for a failure message.
    pub fn dump(&self) -> String {
        format!("--- {} output ---\n{}\n--- end ---", self.name, self.log.join("\n"))
    }
}

impl Drop for Proc {
    fn drop(&mut self) {
        // Never leave a process behind when a test fails.
        if let Ok(None) = self.child.try_wait() {
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
    }
}

/// The port in a `listening on HOST:PORT` line.
pub fn port_of(line: &str) -> u16 {
    let addr = line.rsplit("listening on").next().expect("split").trim();
    addr.rsplit(':')
        .next()
        .and_then(|p| p.parse().ok())
        .unwrap_or_else(|| panic!("no port in `{line}`"))
}

/// Starts `gprl train` with `args` plus `--listen 127.0.0.1:0` and returns it with its port.
pub fn start_coordinator(bins: Bins, name: &str, args: &[&str]) -> (Proc, u16) {
    start_coordinator_on(bins, name, args, "127.0.0.1:0")
}

/// Starts `gprl train` with `args` plus `--listen ADDR` and returns it with its port.
pub fn start_coordinator_on(bins: Bins, name: &str, args: &[&str], listen: &str) -> (Proc, u16) {
    let mut cmd = Command::new(bins.gprl);
    cmd.arg("train").args(args).args(["--listen", listen]);
    let mut proc = Proc::spawn(name, cmd);
    let port = port_of(&proc.wait_for_line("listening on", Duration::from_secs(30)));
    (proc, port)
}

/// Starts a `gprl-worker` for the coordinator on `port` with `args` (e.g. `--slots 1`), retrying an
/// unreachable coordinator for 20 s.
pub fn start_worker(bins: Bins, name: &str, port: u16, args: &[&str]) -> Proc {
    let url = format!("http://127.0.0.1:{port}");
    let mut all = vec!["--reconnect-timeout", "20"];
    all.extend_from_slice(args);
    start_worker_at(bins, name, &url, &all)
}

/// Starts `gprl-worker --coordinator URL --name NAME` with `args` and nothing else.
pub fn start_worker_at(bins: Bins, name: &str, url: &str, args: &[&str]) -> Proc {
    let mut cmd = Command::new(bins.worker);
    cmd.args(["--coordinator", url, "--name", name]).args(args);
    Proc::spawn(name, cmd)
}

/// Starts `gprl-worker`s for the coordinator on `port`, one per argument list, named `worker-0`, `worker-1`, ….
pub fn start_workers(bins: Bins, port: u16, workers: &[&[&str]]) -> Vec<Proc> {
    workers
        .iter()
        .enumerate()
        .map(|(i, args)| start_worker(bins, &format!("worker-{i}"), port, args))
        .collect()
}

/// Waits for each worker to exit 0, as workers do once the coordinator ended the run.
pub fn assert_workers_done(workers: &mut [Proc]) {
    for w in workers {
        let status = w.wait(Duration::from_secs(30));
        assert!(
            status.success(),
            "{} should exit 0 when the run ends: {status}\n{}",
            w.name,
            w.dump()
        );
    }
}

/// Waits up to `limit` for `main` (a coordinator, or `gprl eval --listen`) to exit 0, then for its `workers` to
/// exit 0 (see [`assert_workers_done`]); returns the output of all of them, for later failure messages.
pub fn assert_done_with_workers(main: &mut Proc, workers: &mut [Proc], limit: Duration) -> String {
    let status = main.wait(limit);
    let mut logs = main.dump();
    for w in workers.iter_mut() {
        w.output();
        logs.push('\n');
        logs.push_str(&w.dump());
    }
    assert!(status.success(), "{} failed ({status})\n{logs}", main.name);
    assert_workers_done(workers);
    logs
}

/// The repository's root directory.
pub fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("tests/ has a parent")
        .to_path_buf()
}

/// How to make the Python environment, for failure messages.
pub const PY_SETUP: &str = "create it with `scripts/setup-python.sh` (or: python3 -m venv .venv && \
                            .venv/bin/pip install -r py-worker/requirements.txt && .venv/bin/pip install ./py-worker)";

/// The `gprl-py-worker` to run: `$GPRL_PY_WORKER`, or the repository's venv's.
pub fn py_worker() -> PathBuf {
    let path = std::env::var_os("GPRL_PY_WORKER")
        .map(PathBuf::from)
        .unwrap_or_else(|| repo().join(".venv/bin/gprl-py-worker"));
    assert!(
        path.is_file(),
        "the Python worker {} does not exist: {PY_SETUP}",
        path.display()
    );
    path
}

/// Starts a `gprl-py-worker` for the coordinator on `port` with `args` (e.g. `--procs 1`), retrying an
/// unreachable coordinator for 20 s.
pub fn start_py_worker(name: &str, port: u16, args: &[&str]) -> Proc {
    let mut cmd = Command::new(py_worker());
    cmd.args([
        "--coordinator",
        &format!("http://127.0.0.1:{port}"),
        "--name",
        name,
        "--reconnect-timeout",
        "20",
    ])
    .args(args);
    Proc::spawn(name, cmd)
}

/// A path as a command-line argument (test directories are UTF-8).
pub fn arg(path: &Path) -> &str {
    path.to_str().expect("a UTF-8 test path")
}

/// Starts a coordinator running `cfg` into `out` for remote workers only (`--local-workers 0`), with
/// `extra` flags, and returns it with its port.
pub fn start_remote_run(bins: Bins, cfg: &Path, out: &Path, extra: &[&str]) -> (Proc, u16) {
    start_run(bins, cfg, out, 0, extra)
}

/// Starts a coordinator running `cfg` into `out` with `local_workers` slots of its own beside the remote
/// workers, and `extra` flags, and returns it with its port.
pub fn start_run(bins: Bins, cfg: &Path, out: &Path, local_workers: usize, extra: &[&str]) -> (Proc, u16) {
    let local_workers = local_workers.to_string();
    let mut args = vec![
        "--config",
        arg(cfg),
        "--out",
        arg(out),
        "--local-workers",
        &local_workers,
    ];
    args.extend_from_slice(extra);
    start_coordinator(bins, "coordinator", &args)
}

/// Starts a coordinator resuming the checkpointed run in `out` for remote workers only, listening on
/// `listen` (`127.0.0.1:0` for any port), and returns it with its port.
pub fn start_resumed_run(bins: Bins, out: &Path, listen: &str) -> (Proc, u16) {
    start_coordinator_on(
        bins,
        "resumed coordinator",
        &["--resume", arg(out), "--local-workers", "0"],
        listen,
    )
}

/// Runs `cfg` embedded with `threads` threads into `dir/embedded` and returns that directory: the front a
/// distributed run of the same config must reproduce.
pub fn embedded_run(bins: Bins, dir: &Path, cfg: &Path, threads: usize) -> PathBuf {
    let out = dir.join("embedded");
    let threads = threads.to_string();
    train_embedded(bins, &["--config", arg(cfg), "--out", arg(&out), "--threads", &threads]);
    out
}

/// Runs the configuration `cfg` embedded on 2 threads, then for two remote workers (1 and 2 slots) into
/// `dir/remote`, asserts both give the same `front.json`, and returns the remote run's directory and its
/// (finished) coordinator.
pub fn remote_run_gives_the_embedded_front(bins: Bins, dir: &Path, cfg: &Path) -> (PathBuf, Proc) {
    let embedded = embedded_run(bins, dir, cfg, 2);
    let out = dir.join("remote");
    let (mut coordinator, port) = start_remote_run(bins, cfg, &out, &[]);
    let mut workers = start_workers(bins, port, &[&["--slots", "1"], &["--slots", "2"]]);
    coordinator.assert_success(Duration::from_secs(120));
    assert_workers_done(&mut workers);
    assert_same_front(&embedded, &out);
    (out, coordinator)
}

/// Runs `gprl train` embedded (no service) with `args` and asserts it succeeds.
pub fn train_embedded(bins: Bins, args: &[&str]) {
    let mut cmd = Command::new(bins.gprl);
    cmd.arg("train").args(args);
    let mut p = Proc::spawn("embedded gprl", cmd);
    let status = p.wait(Duration::from_secs(120));
    assert!(status.success(), "embedded run failed: {status}\n{}", p.dump());
}

/// The bytes of `dir/front.json`.
pub fn front(dir: &Path) -> Vec<u8> {
    std::fs::read(dir.join("front.json")).unwrap_or_else(|e| panic!("reading {}/front.json: {e}", dir.display()))
}

/// Asserts two runs wrote byte-identical fronts.
pub fn assert_same_front(a: &Path, b: &Path) {
    let (fa, fb) = (front(a), front(b));
    assert!(
        fa == fb,
        "front.json differs between {} and {}:\n{}\n---\n{}",
        a.display(),
        b.display(),
        String::from_utf8_lossy(&fa),
        String::from_utf8_lossy(&fb)
    );
}
