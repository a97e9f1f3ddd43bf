//! Security end to end: shared tokens (a worker without the token, or with the wrong one, is turned away
//! with UNAUTHENTICATED and the run goes on), protocol-version mismatches (FAILED_PRECONDITION naming both
//! versions), TLS with certificates generated here with rcgen, and malformed requests answered with errors.

use std::io::Write;
use std::time::Duration;

use gprl_coordinator::distributed::{Cluster, ClusterOptions};
use gprl_proto::v1;
use gprl_proto::v1::coordinator_client::CoordinatorClient;
use gprl_tests::{Proc, SMALL_CARTPOLE, bins, scratch, serial, start_coordinator, start_worker, write};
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
            "--token-file",
            token.to_str().unwrap(),
        ],
    );
    for (name, args) in [
        ("no token", vec![]),
        ("wrong token", vec!["--token-file", wrong.to_str().unwrap()]),
    ] {
        let mut w = start_worker(bins!(), name, port, &args);
        let status = w.wait(Duration::from_secs(30));
        assert!(
            !status.success(),
            "{name}: a rejected worker exits non-zero\n{}",
            w.dump()
        );
        let text = w.output();
        assert!(
            text.contains("rejected this worker's token") && text.contains("UNAUTHENTICATED"),
            "{name}:\n{text}"
        );
    }
    coordinator.wait_for_line("rejected worker", Duration::from_secs(5));
    let mut good = start_worker(bins!(), "good", port, &["--token-file", token.to_str().unwrap()]);
    assert!(
        coordinator.wait(Duration::from_secs(120)).success(),
        "{}",
        coordinator.dump()
    );
    assert!(good.wait(Duration::from_secs(30)).success(), "{}", good.dump());
    assert!(out.join("front.json").is_file());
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
        envs: gprl_worker::envs::native_specs()
            .iter()
            .map(gprl_worker::remote::convert::spec_to_wire)
            .collect(),
        previous_worker_id: String::new(),
    }
}

#[test]
fn a_protocol_version_mismatch_is_a_failed_precondition_naming_both_versions() {
    let _guard = serial();
    let runtime = tokio::runtime::Runtime::new().unwrap();
    let (_cluster, mut client) = cluster_and_client(&runtime);
    let status = runtime
        .block_on(client.register(registration(2, 1)))
        .expect_err("version 2 is refused");
    assert_eq!(status.code(), Code::FailedPrecondition);
    assert!(
        status.message().contains("worker speaks version 2")
            && status.message().contains("coordinator speaks version 1"),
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
        .block_on(client.register(registration(1, 0)))
        .expect_err("0 slots");
    assert_eq!(status.code(), Code::InvalidArgument);
    assert!(status.message().contains("slots is 0"), "{}", status.message());

    // A spec that contradicts the coordinator's own CartPole-v1 is refused, naming the difference.
    let mut conflicting = registration(1, 1);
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
        .block_on(client.register(registration(1, 1)))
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
        .block_on(client.poll(forged))
        .expect("a poll with a stale result is fine");
    let snap = cluster.snapshot();
    assert_eq!((snap.book.accepted, snap.book.dropped), (0, 1));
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
            "--tls-cert",
            cert.to_str().unwrap(),
            "--tls-key",
            key.to_str().unwrap(),
        ],
    );
    // Plain text against a TLS server: no session, and the worker gives up after its reconnect timeout.
    let mut plain = Proc::spawn("plain", {
        let mut c = std::process::Command::new(bins!().worker);
        c.args([
            "--coordinator",
            &format!("http://127.0.0.1:{port}"),
            "--reconnect-timeout",
            "1",
        ]);
        c
    });
    let status = plain.wait(Duration::from_secs(30));
    assert!(!status.success(), "{}", plain.dump());
    assert!(plain.output().contains("unreachable"), "{}", plain.dump());

    let mut worker = Proc::spawn("tls worker", {
        let mut c = std::process::Command::new(bins!().worker);
        c.args([
            "--coordinator",
            &format!("https://127.0.0.1:{port}"),
            "--tls-domain",
            "localhost",
        ])
        .args([
            "--tls-ca",
            ca.to_str().unwrap(),
            "--slots",
            "2",
            "--reconnect-timeout",
            "20",
        ]);
        c
    });
    assert!(
        coordinator.wait(Duration::from_secs(120)).success(),
        "{}",
        coordinator.dump()
    );
    assert!(worker.wait(Duration::from_secs(30)).success(), "{}", worker.dump());
    assert!(out.join("front.json").is_file());
}
