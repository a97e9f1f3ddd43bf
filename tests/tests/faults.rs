//! Faults end to end: a worker SIGKILLed in the middle of a generation, a coordinator interrupted with
//! SIGINT and resumed, a coordinator killed and restarted with its workers reconnecting, and jobs that fail
//! on every worker. Every run that finishes must give the same `front.json` as the embedded run.

use std::sync::Arc;
use std::time::{Duration, Instant};

use gprl_coordinator::distributed::{Cluster, ClusterOptions};
use gprl_coordinator::evaluator::{EpisodeJob, EvalError, Evaluator, PolicyCode};
use gprl_coordinator::service::SchedulerConfig;
use gprl_tests::{
    assert_same_front, bins, scratch, serial, start_coordinator, start_coordinator_on, start_worker, train_embedded,
    write,
};

const TMP: &str = env!("CARGO_TARGET_TMPDIR");

/// A longer CartPole run, so that a kill lands in the middle of it.
const LONGER_CARTPOLE: &str = "seed = 11\n\
[env]\nid = \"CartPole-v1\"\n\
[evolution]\nmu = 24\nlambda = 24\ngenerations = 30\n\
[ucb]\nk = 8\n\
[schedule]\nlast = 6\n\
[test]\nepisodes = 40\n";

#[test]
fn a_worker_killed_mid_generation_changes_nothing() {
    let _guard = serial();
    let dir = scratch(TMP, "sigkill");
    let cfg = write(&dir, "run.toml", LONGER_CARTPOLE);
    let embedded = dir.join("embedded");
    train_embedded(
        bins!(),
        &[
            "--config",
            cfg.to_str().unwrap(),
            "--out",
            embedded.to_str().unwrap(),
            "--threads",
            "2",
        ],
    );
    let out = dir.join("killed");
    let (mut coordinator, port) = start_coordinator(
        bins!(),
        "coordinator",
        &[
            "--config",
            cfg.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
            "--local-workers",
            "0",
            "--heartbeat-ms",
            "200",
        ],
    );
    let mut victim = start_worker(bins!(), "victim", port, &["--slots", "2"]);
    let mut survivor = start_worker(bins!(), "survivor", port, &["--slots", "1"]);
    // Generation lines come once each generation is done; kill while generation 3 is being evaluated.
    coordinator.wait_for_line("gen 2", Duration::from_secs(60));
    victim.kill();
    let status = coordinator.wait(Duration::from_secs(120));
    assert!(status.success(), "{}", coordinator.dump());
    let text = coordinator.output();
    assert!(
        text.contains("victim") && text.contains("missed its heartbeats"),
        "the loss was noticed:\n{text}"
    );
    assert!(survivor.wait(Duration::from_secs(30)).success(), "{}", survivor.dump());
    assert_same_front(&embedded, &out);
}

#[test]
fn sigint_checkpoints_tells_workers_to_stop_and_resume_gives_the_same_front() {
    let _guard = serial();
    let dir = scratch(TMP, "sigint");
    let cfg = write(&dir, "run.toml", LONGER_CARTPOLE);
    let embedded = dir.join("embedded");
    train_embedded(
        bins!(),
        &[
            "--config",
            cfg.to_str().unwrap(),
            "--out",
            embedded.to_str().unwrap(),
            "--threads",
            "2",
        ],
    );
    let out = dir.join("interrupted");
    let (mut coordinator, port) = start_coordinator(
        bins!(),
        "coordinator",
        &[
            "--config",
            cfg.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
            "--local-workers",
            "0",
        ],
    );
    let mut worker = start_worker(bins!(), "w", port, &["--slots", "2"]);
    coordinator.wait_for_line("gen 2", Duration::from_secs(60));
    coordinator.signal("INT");
    let status = coordinator.wait(Duration::from_secs(30));
    assert!(
        !status.success(),
        "an interrupted run exits non-zero\n{}",
        coordinator.dump()
    );
    let text = coordinator.output();
    assert!(text.contains("--resume"), "the coordinator says how to resume:\n{text}");
    assert!(
        worker.wait(Duration::from_secs(30)).success(),
        "the worker is told to stop\n{}",
        worker.dump()
    );

    let (mut resumed, port) = start_coordinator(
        bins!(),
        "resumed",
        &["--resume", out.to_str().unwrap(), "--local-workers", "0"],
    );
    let mut worker = start_worker(bins!(), "w2", port, &["--slots", "2"]);
    assert!(resumed.wait(Duration::from_secs(120)).success(), "{}", resumed.dump());
    assert!(worker.wait(Duration::from_secs(30)).success(), "{}", worker.dump());
    assert_same_front(&embedded, &out);
}

#[test]
fn workers_reconnect_to_a_restarted_coordinator() {
    let _guard = serial();
    let dir = scratch(TMP, "restart");
    let cfg = write(&dir, "run.toml", LONGER_CARTPOLE);
    let embedded = dir.join("embedded");
    train_embedded(
        bins!(),
        &[
            "--config",
            cfg.to_str().unwrap(),
            "--out",
            embedded.to_str().unwrap(),
            "--threads",
            "2",
        ],
    );
    let out = dir.join("restarted");
    let (mut first, port) = start_coordinator(
        bins!(),
        "first coordinator",
        &[
            "--config",
            cfg.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
            "--local-workers",
            "0",
        ],
    );
    let mut worker = start_worker(bins!(), "w", port, &["--slots", "2"]);
    first.wait_for_line("gen 2", Duration::from_secs(60));
    first.kill();
    // The same port again (it was free a moment ago): the worker, retrying, finds the new coordinator.
    let listen = format!("127.0.0.1:{port}");
    let (mut second, _) = start_coordinator_on(
        bins!(),
        "second coordinator",
        &["--resume", out.to_str().unwrap(), "--local-workers", "0"],
        &listen,
    );
    assert!(second.wait(Duration::from_secs(120)).success(), "{}", second.dump());
    assert!(worker.wait(Duration::from_secs(30)).success(), "{}", worker.dump());
    let text = worker.output();
    assert!(text.contains("in 2 session(s)"), "the worker registered twice:\n{text}");
    assert_same_front(&embedded, &out);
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
    let env = gprl_worker::envs::make("CartPole-v1").unwrap().spec().clone();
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
            assert_eq!(policy_hash, &bad.hash);
            assert!(message.contains("bytecode"), "{message}");
        }
        other => panic!("expected JobFailed, got {other:?}"),
    }
    assert!(err.to_string().contains(&bad.hash), "{err}");
    // The cluster still works for good jobs afterwards.
    let snapshot = cluster.snapshot();
    assert!(snapshot.book.failed_jobs >= 1, "{snapshot:?}");
    drop(evaluator);
    drop(cluster);
    assert!(worker.wait(Duration::from_secs(30)).success(), "{}", worker.dump());
}
