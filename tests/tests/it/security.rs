//! Security end to end: shared tokens (a worker without the token, or with the wrong one, is turned away
//! with UNAUTHENTICATED and the run goes on), protocol-version mismatches (FAILED_PRECONDITION naming both
//! versions), TLS with certificates generated here with rcgen, and malformed requests answered with errors.

use std::io::Write;
use std::time::Duration;

use gprl_coordinator::distributed::{Cluster, ClusterOptions};
use gprl_proto::v1::coordinator_client::CoordinatorClient;
use gprl_proto::{PROTOCOL_VERSION, v1};
use gprl_tests::{SMALL_CARTPOLE, arg, bins, scratch, serial, start_remote_run, start_worker, start_worker_at, write};
use tonic::Code;
use tonic::transport::Channel;

const TMP: &str = env!("CARGO_TARGET_TMPDIR");

#[test]
fn workers_without_the_token_are_rejected_and_the_run_goes_on() {
    let _guard = serial();
    let dir = scratch(TMP, "token");
    let cfg = write(&dir, "run.toml", SMALL_CARTPOLE);
    let token = write(&dir, "token", "correct horse battery staple\n");
    let wrong = write(&dir, "wrong", "incorrect horse\n");
    let out = dir.join("run");
    let (mut coordinator, port) = start_remote_run(bins!(), &cfg, &out, &["--token-file", arg(&token)]);
    for (name, args) in [("no token", vec![]), ("wrong token", vec!["--token-file", arg(&wrong)])] {
        let mut w = start_worker(bins!(), name, port, &args);
        w.assert_failure(Duration::from_secs(30), "a rejected worker exits non-zero");
        let text = w.output();
        assert!(
            text.contains("rejected this worker's token") && text.contains("UNAUTHENTICATED"),
            "{name}:\n{text}"
        );
        // The coordinator's hint to use --token-file is given once, not repeated by the worker.
        assert_eq!(text.matches("--token-file").count(), 1, "{name}:\n{text}");
        // Not a terminal: no colour codes in the worker's log.
        assert!(!text.contains('\u{1b}'), "{name}: ANSI escapes in\n{text}");
    }
    coordinator.wait_for_line("rejected worker wrong token", Duration::from_secs(5));
    let mut good = start_worker(bins!(), "good", port, &["--token-file", arg(&token)]);
    coordinator.assert_success(Duration::from_secs(120));
    good.assert_success(Duration::from_secs(30));
    assert!(out.join("front.json").is_file());
    // Each rejection is logged once.
    let text = coordinator.output();
    for name in ["no token", "wrong token"] {
        let lines = text
            .lines()
            .filter(|l| l.contains(&format!("rejected worker {name} ")))
            .count();
        assert_eq!(lines, 1, "{name}:\n{text}");
    }
}

/// A cluster in this process and a gRPC client for it.
fn cluster_and_client(runtime: &tokio::runtime::Runtime) -> (Cluster, CoordinatorClient<Channel>) {
    let cluster = Cluster::start(ClusterOptions::listening("127.0.0.1:0".parse().unwrap())).expect("start");
    let url = format!("http://{}", cluster.local_addr().unwrap());
    let client = runtime.block_on(async { CoordinatorClient::connect(url).await.expect("connect") });
    (cluster, client)
}

fn registration(version: i32, slots: u32) -> v1::RegisterRequest {
    v1::RegisterRequest {
        protocol_version: version,
        kind: v1::WorkerKind::Rust as i32,
        token: String::new(),
        name: "test".into(),
        slots,
        envs: gprl_core::envs::native_specs()
            .iter()
            .map(gprl_worker::remote::convert::spec_to_wire)
            .collect(),
        previous_worker_id: String::new(),
        unavailable_envs: Vec::new(),
        credential: String::new(),
    }
}

#[test]
fn a_protocol_version_mismatch_is_a_failed_precondition_naming_both_versions() {
    let _guard = serial();
    let runtime = tokio::runtime::Runtime::new().unwrap();
    let (_cluster, mut client) = cluster_and_client(&runtime);
    let status = runtime
        .block_on(client.register(registration(1, 1)))
        .expect_err("version 1 (a worker from before the Work stream) is refused");
    assert_eq!(status.code(), Code::FailedPrecondition);
    assert!(
        status.message().contains("worker speaks version 1")
            && status.message().contains("coordinator speaks version 2"),
        "{}",
        status.message()
    );
    let info = v1::RunInfoRequest {
        protocol_version: 0,
        token: String::new(),
    };
    let status = runtime
        .block_on(client.run_info(info))
        .expect_err("version 0 is refused");
    assert_eq!(status.code(), Code::FailedPrecondition);
}

#[test]
fn malformed_requests_get_errors_and_the_service_survives() {
    let _guard = serial();
    let runtime = tokio::runtime::Runtime::new().unwrap();
    let (cluster, mut client) = cluster_and_client(&runtime);
    let status = runtime
        .block_on(client.register(registration(PROTOCOL_VERSION, 0)))
        .expect_err("0 slots");
    assert_eq!(status.code(), Code::InvalidArgument);
    assert!(status.message().contains("slots is 0"), "{}", status.message());

    // A spec that contradicts the coordinator's own CartPole-v1 is refused, naming the difference.
    let mut conflicting = registration(PROTOCOL_VERSION, 1);
    conflicting.envs[0].max_episode_steps = 200;
    let status = runtime
        .block_on(client.register(conflicting))
        .expect_err("conflicting spec");
    assert_eq!(status.code(), Code::FailedPrecondition);
    assert!(
        status
            .message()
            .contains("max_episode_steps 200 differs from the registered 500"),
        "{}",
        status.message()
    );

    let poll = v1::PollRequest {
        worker_id: "w999-forged".into(),
        results: vec![],
        want: 10,
        cached_programs: vec![],
        wait_ms: 0,
    };
    let status = runtime.block_on(client.poll(poll)).expect_err("unknown worker");
    assert_eq!(status.code(), Code::NotFound);

    // Garbage on the port: the connection fails, the server does not.
    let mut raw = std::net::TcpStream::connect(cluster.local_addr().unwrap()).unwrap();
    let _ = raw.write_all(&[0xff; 4096]);
    drop(raw);

    let registered = runtime
        .block_on(client.register(registration(PROTOCOL_VERSION, 1)))
        .expect("a valid registration")
        .into_inner();
    // A result for a lease this worker never had is dropped, not counted.
    let forged = v1::PollRequest {
        worker_id: registered.worker_id,
        results: vec![v1::JobResult {
            lease_id: 12345,
            episode_return: 1.0,
            steps: 1,
            descriptor: vec![],
            error: None,
        }],
        want: 0,
        cached_programs: vec![],
        wait_ms: 0,
    };
    runtime
        .block_on(client.poll(forged.clone()))
        .expect("a poll with a stale result is fine");
    let snap = cluster.snapshot();
    assert_eq!((snap.book.accepted, snap.book.dropped), (0, 1));

    // The same on a Work stream: a forged result is dropped and the stream stays open.
    let first = v1::WorkRequest {
        worker_id: forged.worker_id.clone(),
        results: forged.results.clone(),
        credit: 0,
        cached_programs: vec![],
    };
    let (tx, rx) = tokio::sync::mpsc::channel(4);
    tx.blocking_send(first).unwrap();
    let mut responses = runtime
        .block_on(client.work(tokio_stream::wrappers::ReceiverStream::new(rx)))
        .expect("a stream of a registered session opens")
        .into_inner();
    let snap = cluster.snapshot();
    assert_eq!((snap.book.accepted, snap.book.dropped), (0, 2));
    // Closing our side ends the session at once (its leases would be re-queued).
    drop(tx);
    let end =
        runtime.block_on(async { tokio::time::timeout(std::time::Duration::from_secs(10), responses.message()).await });
    assert!(
        matches!(end, Ok(Ok(None))),
        "the stream ends when the worker closes it: {end:?}"
    );
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(10);
    while cluster.snapshot().workers_lost == 0 && std::time::Instant::now() < deadline {
        std::thread::sleep(std::time::Duration::from_millis(10));
    }
    assert_eq!(
        cluster.snapshot().workers_lost,
        1,
        "the closed stream ended its session"
    );

    // A stream quoting a session the coordinator does not know is NOT_FOUND (register again), and one that
    // ends before its first message is INVALID_ARGUMENT.
    let (tx, rx) = tokio::sync::mpsc::channel(4);
    tx.blocking_send(v1::WorkRequest {
        worker_id: "w99-000000000000000000000000".into(),
        ..Default::default()
    })
    .unwrap();
    let status = runtime
        .block_on(client.work(tokio_stream::wrappers::ReceiverStream::new(rx)))
        .expect_err("unknown session");
    assert_eq!(status.code(), Code::NotFound, "{}", status.message());
    let (tx, rx) = tokio::sync::mpsc::channel::<v1::WorkRequest>(1);
    drop(tx);
    let status = runtime
        .block_on(client.work(tokio_stream::wrappers::ReceiverStream::new(rx)))
        .expect_err("empty stream");
    assert_eq!(status.code(), Code::InvalidArgument, "{}", status.message());
}

/// A CA and a certificate for `localhost` signed by it: (ca pem, cert pem, key pem).
fn certificates() -> (String, String, String) {
    use rcgen::{BasicConstraints, CertificateParams, CertifiedIssuer, DnType, IsCa, KeyPair};
    let mut ca_params = CertificateParams::new(Vec::<String>::new()).unwrap();
    ca_params.is_ca = IsCa::Ca(BasicConstraints::Unconstrained);
    ca_params.distinguished_name.push(DnType::CommonName, "gprl test CA");
    let ca = CertifiedIssuer::self_signed(ca_params, KeyPair::generate().unwrap()).unwrap();
    let key = KeyPair::generate().unwrap();
    let cert = CertificateParams::new(vec!["localhost".to_string()])
        .unwrap()
        .signed_by(&key, &ca)
        .unwrap();
    (ca.pem(), cert.pem(), key.serialize_pem())
}

#[test]
fn tls_with_generated_certificates() {
    let _guard = serial();
    let dir = scratch(TMP, "tls");
    let cfg = write(&dir, "run.toml", SMALL_CARTPOLE);
    let (ca, cert, key) = certificates();
    let ca = write(&dir, "ca.pem", &ca);
    let cert = write(&dir, "cert.pem", &cert);
    let key = write(&dir, "key.pem", &key);
    let out = dir.join("run");
    let (mut coordinator, port) =
        start_remote_run(bins!(), &cfg, &out, &["--tls-cert", arg(&cert), "--tls-key", arg(&key)]);
    // Plain text against a TLS server: named at once, not retried as "unreachable" (the reconnect timeout is
    // far longer than the test waits).
    let mut plain = start_worker_at(
        bins!(),
        "plain",
        &format!("http://127.0.0.1:{port}"),
        &["--reconnect-timeout", "300"],
    );
    plain.assert_failure(Duration::from_secs(20), "a plain worker against TLS stops at once");
    let text = plain.output();
    assert!(
        text.contains("speaks TLS") && text.contains("https://") && !text.contains("unreachable"),
        "{text}"
    );

    // A CA that did not sign the coordinator's certificate: named at once, not retried as "unreachable" (on
    // main 61d0e47 it was retried for the whole reconnect timeout).
    let (other_ca, _, _) = certificates();
    let other_ca = write(&dir, "other-ca.pem", &other_ca);
    let mut wrong = start_worker_at(
        bins!(),
        "wrong ca",
        &format!("https://127.0.0.1:{port}"),
        &[
            "--tls-domain",
            "localhost",
            "--tls-ca",
            arg(&other_ca),
            "--reconnect-timeout",
            "300",
        ],
    );
    wrong.assert_failure(
        Duration::from_secs(20),
        "a worker refusing the certificate stops at once",
    );
    let text = wrong.output();
    assert!(
        text.contains("certificate of coordinator") && text.contains("--tls-ca") && !text.contains("unreachable"),
        "{text}"
    );

    let mut worker = start_worker_at(
        bins!(),
        "tls worker",
        &format!("https://127.0.0.1:{port}"),
        &[
            "--tls-domain",
            "localhost",
            "--tls-ca",
            arg(&ca),
            "--slots",
            "2",
            "--reconnect-timeout",
            "20",
        ],
    );
    coordinator.assert_success(Duration::from_secs(120));
    worker.assert_success(Duration::from_secs(30));
    assert!(out.join("front.json").is_file());
}

#[test]
fn a_coordinator_url_without_a_port_is_refused_before_connecting() {
    let _guard = serial();
    for (url, why) in [
        ("http://127.0.0.1:", "has no port"),
        ("http://127.0.0.1", "has no port"),
        ("127.0.0.1:50051", "must start with http:// or https://"),
        ("http://:50051", "has no host"),
    ] {
        let mut w = start_worker_at(bins!(), "bad url", url, &[]);
        w.assert_failure(Duration::from_secs(10), "a bad URL is an error");
        let text = w.output();
        assert!(
            text.contains(&format!("coordinator URL `{url}` {why}")),
            "{url}:\n{text}"
        );
        assert!(
            !text.contains("connecting to"),
            "{url}: checked before connecting:\n{text}"
        );
    }
}

#[test]
fn an_unreachable_coordinator_is_reported_without_repeated_causes() {
    let _guard = serial();
    // A port nobody listens on: bind one, note it, and close it again.
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .expect("a free port")
        .port();
    let mut w = start_worker_at(
        bins!(),
        "lonely",
        &format!("http://127.0.0.1:{port}"),
        &["--reconnect-timeout", "0.3"],
    );
    w.assert_failure(Duration::from_secs(30), "nobody listens");
    let text = w.output();
    assert!(
        text.contains("giving up: transport error: tcp connect error: Connection refused"),
        "each cause once:\n{text}"
    );
    assert!(!text.contains('\u{1b}'), "ANSI escapes in\n{text}");
}

#[test]
fn a_tls_worker_against_a_plain_coordinator_is_told_at_once() {
    let _guard = serial();
    let dir = scratch(TMP, "tls-reverse");
    let (ca, _, _) = certificates();
    let ca = write(&dir, "ca.pem", &ca);
    let cluster = Cluster::start(ClusterOptions::listening("127.0.0.1:0".parse().unwrap())).expect("start");
    let port = cluster.local_addr().unwrap().port();
    let mut worker = start_worker_at(
        bins!(),
        "tls",
        &format!("https://127.0.0.1:{port}"),
        &["--tls-ca", arg(&ca), "--reconnect-timeout", "300"],
    );
    worker.assert_failure(Duration::from_secs(20), "a TLS worker against plain text stops at once");
    let text = worker.output();
    assert!(
        text.contains("answered in plain text") && text.contains("http://127.0.0.1:"),
        "{text}"
    );
}

#[test]
fn a_listen_address_other_machines_reach_gets_a_generated_token() {
    let _guard = serial();
    let dir = scratch(TMP, "generated-token");
    let cfg = write(&dir, "run.toml", SMALL_CARTPOLE);
    let out = dir.join("run");
    let args = ["--config", arg(&cfg), "--out", arg(&out), "--local-workers", "0"];
    let (mut coordinator, port) = gprl_tests::start_coordinator_on(bins!(), "coordinator", &args, "0.0.0.0:0");
    let token = out.join("worker-token");
    let text = coordinator.output();
    assert!(
        text.contains("no --token-file was given") && text.contains("--token-file worker-token"),
        "{text}"
    );
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        let mode = std::fs::metadata(&token).expect("the token file").permissions().mode();
        assert_eq!(mode & 0o077, 0, "the token file is readable by others: {mode:o}");
    }
    let mut anyone = start_worker(bins!(), "anyone", port, &[]);
    anyone.assert_failure(Duration::from_secs(30), "a worker without the token is refused");
    assert!(anyone.output().contains("UNAUTHENTICATED"), "{}", anyone.output());
    let mut good = start_worker(bins!(), "good", port, &["--token-file", arg(&token)]);
    coordinator.assert_success(Duration::from_secs(120));
    good.assert_success(Duration::from_secs(30));
}

/// The metrics endpoint has no token, so serving it on an address other machines reach is said at once. On main
/// 61d0e47 it was served so without a word.
#[test]
fn metrics_open_to_other_machines_are_announced() {
    let _guard = serial();
    let dir = scratch(TMP, "open-metrics");
    let cfg = write(&dir, "run.toml", SMALL_CARTPOLE);
    let out = dir.join("run");
    let (mut coordinator, _) = start_remote_run(bins!(), &cfg, &out, &["--metrics", "0.0.0.0:0"]);
    // Said before the service listens, so among the lines read up to `listening on`.
    let line = coordinator.log.iter().find(|l| l.contains("without a token")).cloned();
    coordinator.kill();
    let line = line.unwrap_or_else(|| panic!("no warning:\n{}", coordinator.dump()));
    assert!(
        line.contains("--metrics 0.0.0.0:") && line.contains("127.0.0.1"),
        "{line}"
    );
}
