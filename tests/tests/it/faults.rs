//! Faults end to end: a worker SIGKILLed in the middle of a generation, a coordinator interrupted with
//! SIGINT or SIGTERM and resumed, a coordinator killed and restarted with its workers reconnecting, a flaky
//! worker whose failed jobs are retried on another, and jobs that fail on every worker. Every run that
//! finishes must give the same `front.json` as the run without the fault.

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::{Duration, Instant};

use gprl_coordinator::distributed::{Cluster, ClusterOptions};
use gprl_coordinator::service::SchedulerConfig;
use gprl_engine::eval::{EpisodeJob, EvalError, Evaluator, PolicyCode};
use gprl_tests::{
    assert_same_front, assert_workers_done, bins, embedded_run, scratch, serial, start_remote_run, start_resumed_run,
    start_worker, write,
};

const TMP: &str = env!("CARGO_TARGET_TMPDIR");

/// A longer CartPole run, so that a kill lands in the middle of it.
const LONGER_CARTPOLE: &str = "seed = 11\n\
[env]\nid = \"CartPole-v1\"\n\
[evolution]\nmu = 24\nlambda = 24\ngenerations = 30\n\
[ucb]\nk = 8\n\
[schedule]\nlast = 6\n\
[test]\nepisodes = 40\n";

/// A scratch directory named `name` holding the longer run's config, and the front of its embedded run.
fn longer_run(name: &str) -> (PathBuf, PathBuf, PathBuf) {
    let dir = scratch(TMP, name);
    let cfg = write(&dir, "run.toml", LONGER_CARTPOLE);
    let embedded = embedded_run(bins!(), &dir, &cfg, 2);
    (dir, cfg, embedded)
}

#[test]
fn a_worker_killed_mid_generation_changes_nothing() {
    let _guard = serial();
    let (dir, cfg, embedded) = longer_run("sigkill");
    let out = dir.join("killed");
    let (mut coordinator, port) = start_remote_run(bins!(), &cfg, &out, &["--heartbeat-ms", "200"]);
    let mut victim = start_worker(bins!(), "victim", port, &["--slots", "2"]);
    let mut survivor = start_worker(bins!(), "survivor", port, &["--slots", "1"]);
    // Generation lines come once each generation is done; kill while generation 3 is being evaluated.
    coordinator.wait_for_line("gen 2", Duration::from_secs(60));
    victim.kill();
    coordinator.assert_success(Duration::from_secs(120));
    let text = coordinator.output();
    // A killed worker's connection closes, which ends its Work stream and its session at once (no wait for
    // the heartbeat timeout).
    assert!(
        text.lines()
            .any(|l| l.contains("worker victim") && l.contains("left: its Work stream") && l.contains("re-queued")),
        "the loss was noticed:\n{text}"
    );
    survivor.assert_success(Duration::from_secs(30));
    assert_same_front(&embedded, &out);
}

/// Sends `signal` to a remote-worker run after generation 2: it must checkpoint, exit non-zero saying how
/// to `--resume`, and tell its worker to stop (which exits 0); the resumed run must give the embedded front.
fn interrupt_and_resume(name: &str, signal: &str) {
    let (dir, cfg, embedded) = longer_run(name);
    let out = dir.join("interrupted");
    let (mut coordinator, port) = start_remote_run(bins!(), &cfg, &out, &[]);
    let mut worker = start_worker(bins!(), "w", port, &["--slots", "2"]);
    coordinator.wait_for_line("gen 2", Duration::from_secs(60));
    coordinator.signal(signal);
    coordinator.assert_failure(Duration::from_secs(30), "an interrupted run exits non-zero");
    let text = coordinator.output();
    // How to resume, with the flags that make the resumed run distributed again.
    let hint = format!(
        "continue with: gprl train --resume {} --listen 127.0.0.1:0 --local-workers 0",
        out.display()
    );
    assert!(
        text.contains(&hint),
        "the coordinator says how to resume ({hint}):\n{text}"
    );
    assert!(
        out.join("checkpoint.json").is_file(),
        "SIG{signal} left a checkpoint\n{text}"
    );
    // The worker is told to stop, and exits 0.
    worker.assert_success(Duration::from_secs(30));

    let (mut resumed, port) = start_resumed_run(bins!(), &out, "127.0.0.1:0");
    let mut worker = start_worker(bins!(), "w2", port, &["--slots", "2"]);
    resumed.assert_success(Duration::from_secs(120));
    worker.assert_success(Duration::from_secs(30));
    assert_same_front(&embedded, &out);
}

#[test]
fn sigint_checkpoints_tells_workers_to_stop_and_resume_gives_the_same_front() {
    let _guard = serial();
    interrupt_and_resume("sigint", "INT");
}

#[test]
fn sigterm_checkpoints_tells_workers_to_stop_and_resume_gives_the_same_front() {
    let _guard = serial();
    interrupt_and_resume("sigterm", "TERM");
}

#[test]
fn workers_reconnect_to_a_restarted_coordinator() {
    let _guard = serial();
    let (dir, cfg, embedded) = longer_run("restart");
    let out = dir.join("restarted");
    let (mut first, port) = start_remote_run(bins!(), &cfg, &out, &[]);
    let mut worker = start_worker(bins!(), "w", port, &["--slots", "2"]);
    first.wait_for_line("gen 2", Duration::from_secs(60));
    // Checkpoints are written in the background (a newer one may replace one not yet written), so on a loaded
    // machine "gen 2" can come before any checkpoint is on disk: kill only once one is, or nothing resumes.
    let checkpoint = out.join("checkpoint.json");
    for _ in 0..600 {
        if checkpoint.exists() {
            break;
        }
        std::thread::sleep(Duration::from_millis(100));
    }
    assert!(checkpoint.exists(), "no checkpoint within 60 s of generation 2");
    first.kill();
    // The same port again (it was free a moment ago): the worker, retrying, finds the new coordinator.
    let (mut second, _) = start_resumed_run(bins!(), &out, &format!("127.0.0.1:{port}"));
    second.assert_success(Duration::from_secs(120));
    worker.assert_success(Duration::from_secs(30));
    let text = worker.output();
    assert!(text.contains("in 2 session(s)"), "the worker registered twice:\n{text}");
    assert_same_front(&embedded, &out);
}

/// A small run of the 10 ms test environment: long enough (about a second) for a second worker to join.
const SLEEPY_RUN: &str = "seed = 5\n\
[evolution]\nmu = 8\nlambda = 8\ngenerations = 4\n\
[ucb]\nk = 4\n\
[schedule]\nlast = 2\n\
[test]\nepisodes = 10\n";

/// Runs [`SLEEPY_RUN`] into `out` on a steady worker, joined by `second` (a worker started with these extra
/// arguments) once the run is under way; returns the coordinator's output.
fn sleepy_run(cfg: &Path, out: &Path, second: Option<&[&str]>) -> String {
    let env = ["--env", "gprl-test/Sleep10ms-v0", "--env-impl", "gprl-test"];
    let (mut coordinator, port) = start_remote_run(bins!(), cfg, out, &env);
    let mut workers = vec![start_worker(bins!(), "steady", port, &["--slots", "2", "--test-envs"])];
    // The steady worker is registered once the spec is known: jobs failing on the second can go to it.
    coordinator.wait_for_line("running gprl-test/Sleep10ms-v0", Duration::from_secs(30));
    if let Some(args) = second {
        let mut args = args.to_vec();
        args.extend(["--slots", "1", "--test-envs"]);
        workers.push(start_worker(bins!(), "flaky", port, &args));
    }
    coordinator.assert_success(Duration::from_secs(120));
    assert_workers_done(&mut workers);
    coordinator.output()
}

#[test]
fn jobs_failing_on_a_flaky_worker_are_retried_on_another_and_change_nothing() {
    let _guard = serial();
    let dir = scratch(TMP, "flaky");
    let cfg = write(&dir, "run.toml", SLEEPY_RUN);
    let steady = dir.join("steady");
    sleepy_run(&cfg, &steady, None);
    let out = dir.join("flaky");
    // Two failures at most: a job retried on the flaky worker itself could not use up its three attempts.
    let text = sleepy_run(&cfg, &out, Some(&["--flaky-test-episodes", "2"]));
    assert_eq!(
        text.matches("a job failed on worker flaky (attempt 1 of 3: internal error: the simulator panicked: ")
            .count(),
        1,
        "the first retry is logged, once:\n{text}"
    );
    assert!(text.contains("failed on purpose"), "{text}");
    assert!(
        text.contains("2 failed job attempt(s) were retried during the run"),
        "the retries are counted:\n{text}"
    );
    assert_same_front(&steady, &out);
}

#[test]
fn a_job_failing_everywhere_fails_the_batch_naming_the_policy() {
    let _guard = serial();
    let mut opts = ClusterOptions::listening("127.0.0.1:0".parse().unwrap());
    opts.scheduler = SchedulerConfig::with_heartbeat(Duration::from_millis(200));
    let cluster = Cluster::start(opts).expect("start the service");
    let port = cluster.local_addr().expect("listening").port();
    let mut worker = start_worker(bins!(), "w", port, &["--slots", "2"]);
    let evaluator = cluster.evaluator();
    let env = gprl_core::envs::make("CartPole-v1").unwrap().spec().clone();
    let bad = Arc::new(PolicyCode::new(b"GPBC not really bytecode".to_vec()));
    let jobs: Vec<EpisodeJob> = (0..4)
        .map(|i| EpisodeJob {
            policy: Arc::clone(&bad),
            seed: i,
            descriptor_indices: vec![],
        })
        .collect();
    let t0 = Instant::now();
    let err = evaluator
        .evaluate(&env, &jobs)
        .expect_err("invalid bytecode cannot succeed");
    assert!(t0.elapsed() < Duration::from_secs(20), "failure must not hang");
    match &err {
        EvalError::JobFailed {
            policy_hash, message, ..
        } => {
            assert_eq!(policy_hash, bad.hash());
            assert!(message.contains("bytecode"), "{message}");
        }
        other => panic!("expected JobFailed, got {other:?}"),
    }
    assert!(err.to_string().contains(bad.hash()), "{err}");
    // The cluster still works for good jobs afterwards.
    let snapshot = cluster.snapshot();
    assert!(snapshot.book.failed_jobs >= 1, "{snapshot:?}");
    drop(evaluator);
    drop(cluster);
    worker.assert_success(Duration::from_secs(30));
}
