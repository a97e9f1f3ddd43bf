//! The `gprl-health` binary against a real gRPC health service: exit 0 only for a service reported as serving;
//! 1 for one not serving, one the server does not know, and a port nobody listens on.

use std::process::{Command, Output};
use std::time::{Duration, Instant};

use tonic_health::ServingStatus;

/// Serves the health service on a free loopback port: `gprl.v1.Coordinator` serving, `paused` not serving.
fn serve() -> (tokio::runtime::Runtime, u16) {
    let runtime = tokio::runtime::Runtime::new().expect("runtime");
    let port = runtime.block_on(async {
        let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.expect("bind");
        let port = listener.local_addr().expect("address").port();
        let (reporter, service) = tonic_health::server::health_reporter();
        reporter
            .set_service_status(gprl_health::DEFAULT_SERVICE, ServingStatus::Serving)
            .await;
        reporter.set_service_status("paused", ServingStatus::NotServing).await;
        let incoming = tokio_stream::wrappers::TcpListenerStream::new(listener);
        tokio::spawn(async move {
            // The reporter must outlive the server, or the statuses it set are dropped with it.
            let _reporter = reporter;
            tonic::transport::Server::builder()
                .add_service(service)
                .serve_with_incoming(incoming)
                .await
        });
        port
    });
    (runtime, port)
}

fn probe(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_gprl-health"))
        .args(args)
        .output()
        .expect("run gprl-health")
}

fn text(out: &Output) -> String {
    format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    )
}

#[test]
fn exit_status_follows_the_serving_status() {
    let (_runtime, port) = serve();
    let url = format!("http://127.0.0.1:{port}");

    let serving = probe(&[&url]);
    assert_eq!(serving.status.code(), Some(0), "{}", text(&serving));
    assert!(
        text(&serving).contains("is serving gprl.v1.Coordinator"),
        "{}",
        text(&serving)
    );

    let paused = probe(&[&url, "--service", "paused"]);
    assert_eq!(paused.status.code(), Some(1), "{}", text(&paused));
    assert!(text(&paused).contains("NOT_SERVING"), "{}", text(&paused));

    let unknown = probe(&[&url, "--service", "no.such.Service"]);
    assert_eq!(unknown.status.code(), Some(1), "{}", text(&unknown));
    assert!(text(&unknown).contains("NotFound"), "{}", text(&unknown));
}

#[test]
fn nobody_listening_fails_within_the_timeout() {
    // A port that was free a moment ago: nothing listens on it now.
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let started = Instant::now();
    let out = probe(&[&format!("http://127.0.0.1:{port}"), "--timeout", "2"]);
    assert_eq!(out.status.code(), Some(1), "{}", text(&out));
    assert!(text(&out).contains("cannot connect"), "{}", text(&out));
    assert!(started.elapsed() < Duration::from_secs(10));
}

#[test]
fn bad_arguments_exit_two() {
    assert_eq!(probe(&[]).status.code(), Some(2), "a URL or --of-worker is required");
    let both = probe(&["--of-worker", "http://127.0.0.1:1"]);
    assert_eq!(both.status.code(), Some(2), "{}", text(&both));
    let scheme = probe(&["ftp://127.0.0.1:1"]);
    assert_eq!(scheme.status.code(), Some(1), "{}", text(&scheme));
}
