//! Distributed evaluation end to end: a real `gprl train --listen` coordinator and real `gprl-worker`
//! processes. The same run gives byte-identical `front.json` embedded, with one remote worker and with
//! three; an environment the coordinator has no copy of is learned from the registering worker; metrics and
//! the gRPC health service answer.

use std::io::{Read, Write};
use std::path::Path;
use std::time::Duration;

use gprl_tests::{
    SMALL_CARTPOLE, assert_same_front, assert_workers_done, bins, embedded_run, scratch, serial, start_remote_run,
    start_run, start_worker, start_workers, write,
};

const TMP: &str = env!("CARGO_TARGET_TMPDIR");

/// Runs the small CartPole config with `n` remote workers (and no local ones) into `out`.
fn run_with_workers(dir: &Path, out: &str, workers: &[&[&str]]) {
    let cfg = write(dir, "run.toml", SMALL_CARTPOLE);
    let (mut coordinator, port) = start_remote_run(bins!(), &cfg, &dir.join(out), &[]);
    let mut procs = start_workers(bins!(), port, workers);
    coordinator.assert_success(Duration::from_secs(120));
    assert_workers_done(&mut procs);
    for w in &mut procs {
        assert!(w.output().contains("run over"), "{}", w.dump());
    }
    let text = coordinator.output();
    assert!(
        text.contains(&format!("{} worker", workers.len())),
        "the summary names the workers:\n{text}"
    );
    // The coordinator's terminal says when each worker joins.
    let joined = text
        .lines()
        .filter(|l| l.starts_with("gprl: worker ") && l.contains(" joined with "))
        .count();
    assert_eq!(joined, workers.len(), "{text}");
    // The plain progress line of the last generation names the connected workers, their slots and the
    // generation's episode rate.
    let n = workers.len();
    let slots: usize = workers
        .iter()
        .map(|args| {
            args.iter()
                .skip_while(|a| **a != "--slots")
                .nth(1)
                .map_or(1, |s| s.parse().unwrap())
        })
        .sum();
    let last = text
        .lines()
        .find(|l| l.starts_with("gen 6/6"))
        .unwrap_or_else(|| panic!("no line for the last generation:\n{text}"));
    let plural = if n == 1 { "" } else { "s" };
    let slots_plural = if slots == 1 { "" } else { "s" };
    let live = format!("[{n} worker{plural} ({n} remote), {slots} slot{slots_plural}; ");
    assert!(
        last.contains(&live) && last.ends_with(" ep/s this gen]"),
        "expected `{live}… ep/s this gen]` in: {last}"
    );
}

#[test]
fn embedded_one_and_three_remote_workers_give_identical_fronts() {
    let _guard = serial();
    let dir = scratch(TMP, "identical");
    let cfg = write(&dir, "run.toml", SMALL_CARTPOLE);
    let embedded = embedded_run(bins!(), &dir, &cfg, 2);
    run_with_workers(&dir, "one", &[&["--slots", "2"]]);
    assert_same_front(&embedded, &dir.join("one"));
    run_with_workers(
        &dir,
        "three",
        &[&["--slots", "1"], &["--slots", "2"], &["--slots", "3"]],
    );
    assert_same_front(&embedded, &dir.join("three"));
}

#[test]
fn local_and_remote_workers_together_give_the_embedded_front() {
    let _guard = serial();
    let dir = scratch(TMP, "mixed");
    let cfg = write(&dir, "run.toml", SMALL_CARTPOLE);
    let embedded = embedded_run(bins!(), &dir, &cfg, 1);
    let out = dir.join("mixed");
    let (mut coordinator, port) = start_run(bins!(), &cfg, &out, 1, &[]);
    let mut worker = start_worker(bins!(), "remote", port, &["--slots", "1"]);
    coordinator.assert_success(Duration::from_secs(120));
    worker.assert_success(Duration::from_secs(30));
    assert_same_front(&embedded, &out);
}

#[test]
fn a_non_native_environment_is_learned_from_the_registering_worker() {
    let _guard = serial();
    let dir = scratch(TMP, "learned");
    // A gprl-test environment: the coordinator has no copy of it and must take its spec from the worker.
    let cfg = write(
        &dir,
        "run.toml",
        "seed = 1\n[evolution]\nmu = 8\nlambda = 8\ngenerations = 2\n[ucb]\nk = 4\n[schedule]\nlast = 2\n[test]\nepisodes = 10\n",
    );
    let out = dir.join("run");
    let (mut coordinator, port) = start_remote_run(
        bins!(),
        &cfg,
        &out,
        &["--env", "gprl-test/Instant-v0", "--env-impl", "gprl-test"],
    );
    coordinator.wait_for_line("waiting for a worker to register", Duration::from_secs(10));
    // A worker without the test environments cannot serve the run; one with them can.
    let mut worker = start_worker(bins!(), "test-envs", port, &["--slots", "1", "--test-envs"]);
    coordinator.assert_success(Duration::from_secs(60));
    let text = coordinator.output();
    assert!(text.contains("running gprl-test/Instant-v0 (gprl-test 1)"), "{text}");
    worker.assert_success(Duration::from_secs(30));
    let policy = std::fs::read_to_string(out.join("policy.json")).expect("policy.json");
    assert!(policy.contains("gprl-test/Instant-v0"), "{policy}");
}

/// `GET /metrics` on `addr`.
fn scrape(addr: &str) -> String {
    let mut s = std::net::TcpStream::connect(addr).expect("connect to the metrics endpoint");
    s.set_read_timeout(Some(Duration::from_secs(5))).unwrap();
    s.write_all(b"GET /metrics HTTP/1.1\r\nHost: x\r\n\r\n").unwrap();
    let mut body = String::new();
    s.read_to_string(&mut body).expect("read the metrics");
    body
}

#[test]
fn metrics_and_health_answer_while_a_run_waits_for_workers() {
    let _guard = serial();
    let dir = scratch(TMP, "metrics");
    let cfg = write(&dir, "run.toml", SMALL_CARTPOLE);
    let (mut coordinator, port) = start_remote_run(bins!(), &cfg, &dir.join("run"), &["--metrics", "127.0.0.1:0"]);
    let line = coordinator.wait_for_line("metrics on http://", Duration::from_secs(10));
    let addr = line
        .split("http://")
        .nth(1)
        .and_then(|s| s.strip_suffix("/metrics"))
        .expect("address")
        .to_string();
    let body = scrape(&addr);
    assert!(body.starts_with("HTTP/1.1 200 OK"), "{body}");
    assert!(body.contains("gprl_workers_connected 0"), "{body}");
    assert!(body.contains("gprl_leases_outstanding"), "{body}");

    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap();
    let serving = runtime.block_on(async {
        let channel = tonic::transport::Endpoint::from_shared(format!("http://127.0.0.1:{port}"))
            .unwrap()
            .connect()
            .await
            .expect("connect");
        let mut health = tonic_health::pb::health_client::HealthClient::new(channel);
        let answer = health
            .check(tonic_health::pb::HealthCheckRequest {
                service: "gprl.v1.Coordinator".into(),
            })
            .await
            .expect("health check");
        answer.into_inner().status
    });
    assert_eq!(
        serving,
        tonic_health::pb::health_check_response::ServingStatus::Serving as i32
    );

    let mut worker = start_worker(bins!(), "w", port, &["--slots", "2"]);
    coordinator.assert_success(Duration::from_secs(120));
    worker.assert_success(Duration::from_secs(30));
}

#[test]
fn the_configs_env_implementation_chooses_what_the_run_waits_for() {
    let _guard = serial();
    let dir = scratch(TMP, "config-impl");
    // gymnasium's CartPole, chosen in the config file: the coordinator must not fall back to its native copy.
    let cfg = write(
        &dir,
        "run.toml",
        "[env]\nid = \"CartPole-v1\"\nimplementation = \"gymnasium\"\n",
    );
    let (mut coordinator, _port) = start_remote_run(bins!(), &cfg, &dir.join("run"), &["--worker-wait", "1"]);
    coordinator.wait_for_line(
        "waiting for a worker to register CartPole-v1 (gymnasium)",
        Duration::from_secs(10),
    );
    coordinator.assert_failure(Duration::from_secs(30), "no gymnasium worker came: the run must fail");
    assert!(
        coordinator.output().contains("no worker registered it"),
        "{}",
        coordinator.dump()
    );
}
