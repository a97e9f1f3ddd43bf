//! Observability: the scheduler's gauges and counters in the OpenMetrics text format (which Prometheus
//! scrapes), rendered by `prometheus-client` and served by an axum router (`--metrics 127.0.0.1:9100`, path
//! `/metrics`) on the async runtime.

use std::future::Future;
use std::sync::Arc;
use std::time::Duration;

use axum::Router;
use axum::extract::State;
use axum::http::{StatusCode, header};
use axum::response::IntoResponse;
use axum::routing::get;
use hyper::server::conn::http1;
use hyper_util::rt::{TokioIo, TokioTimer};
use hyper_util::service::TowerToHyperService;
use prometheus_client::encoding::text::encode;
use prometheus_client::metrics::counter::ConstCounter;
use prometheus_client::metrics::gauge::ConstGauge;
use prometheus_client::registry::Registry;
use tokio::net::TcpListener;

use super::scheduler::{Scheduler, Snapshot};

/// The content type of what [`render`] writes.
pub(crate) const CONTENT_TYPE: &str = "application/openmetrics-text; version=1.0.0; charset=utf-8";

/// How long one connection may take, request head included; a slow or broken client only loses its own answer.
const CONNECTION_TIMEOUT: Duration = Duration::from_secs(5);

/// The most a connection buffers of its request (hyper's smallest read buffer); a longer head is refused.
const MAX_REQUEST_BUFFER: usize = 8192;

/// The OpenMetrics text exposition of a snapshot (ending in `# EOF`).
///
/// Counters are registered without their `_total` suffix, which the encoder appends to the sample: the
/// samples are `gprl_episodes_total` and so on. The encoder appends the full stop to each help text.
pub(crate) fn render(s: &Snapshot) -> String {
    let mut r = Registry::default();
    r.register(
        "gprl_workers_connected",
        "Remote workers connected",
        ConstGauge::new(s.remote_workers),
    );
    r.register(
        "gprl_local_workers",
        "In-process worker threads",
        ConstGauge::new(s.local_workers),
    );
    r.register("gprl_slots", "Episode slots of all workers", ConstGauge::new(s.slots));
    r.register(
        "gprl_leases_outstanding",
        "Jobs leased to workers and not returned yet",
        ConstGauge::new(s.leases_outstanding),
    );
    r.register(
        "gprl_jobs_queued",
        "Jobs waiting for a worker",
        ConstGauge::new(s.jobs_queued),
    );
    r.register(
        "gprl_episodes_per_second",
        "Episode results accepted per second (last 5 s)",
        ConstGauge::new(s.episodes_per_second),
    );
    let counters = [
        (
            "gprl_episodes",
            "Episode results accepted (each counted once)",
            s.book.accepted,
        ),
        (
            "gprl_requeued_leases",
            "Leases re-queued (worker lost, lease expired, retry)",
            s.book.requeued,
        ),
        (
            "gprl_failed_jobs",
            "Job attempts that failed on a worker",
            s.book.failed_jobs,
        ),
        (
            "gprl_retried_jobs",
            "Failed job attempts run again (retryable failures)",
            s.book.retried,
        ),
        (
            "gprl_dropped_results",
            "Results ignored because their lease was no longer live",
            s.book.dropped,
        ),
        ("gprl_batches", "Batches submitted by the evolution", s.book.batches),
        (
            "gprl_verified_episodes",
            "Episodes replicated for verification (--verify-fraction)",
            s.book.verifications,
        ),
        (
            "gprl_verification_mismatches",
            "Replicated episodes on which two workers disagreed",
            s.book.mismatches,
        ),
        ("gprl_workers_lost", "Remote worker sessions lost", s.workers_lost),
        (
            "gprl_registrations_refused",
            "Registrations refused (token, version, spec)",
            s.registrations_refused,
        ),
        (
            "gprl_workers_quarantined",
            "Worker sessions given no more jobs after failing jobs in a row",
            s.workers_quarantined,
        ),
        (
            "gprl_workers_stalled",
            "Times a worker session's leases were re-queued because it returned no result for too long",
            s.workers_stalled,
        ),
    ];
    for (name, help, value) in counters {
        r.register(name, help, ConstCounter::new(value));
    }
    let mut out = String::new();
    encode(&mut out, &r).expect("writing to a String cannot fail");
    out
}

/// The routes: `GET /metrics` (and `GET /`); anything else is a 404.
pub(crate) fn router(scheduler: Arc<Scheduler>) -> Router {
    let metrics = get(scrape).fallback(not_found);
    Router::new()
        .route("/metrics", metrics.clone())
        .route("/", metrics)
        .fallback(not_found)
        .with_state(scheduler)
}

async fn scrape(State(scheduler): State<Arc<Scheduler>>) -> impl IntoResponse {
    ([(header::CONTENT_TYPE, CONTENT_TYPE)], render(&scheduler.snapshot()))
}

async fn not_found() -> impl IntoResponse {
    (StatusCode::NOT_FOUND, "only GET /metrics is served here\n")
}

/// Serves `/metrics` on `listener` until `shutdown` resolves.
///
/// One request per connection (HTTP/1.1, closed after the answer), with a bounded request buffer and a
/// deadline, so a connection holds a few kilobytes for at most [`CONNECTION_TIMEOUT`].
pub(crate) async fn serve(listener: TcpListener, scheduler: Arc<Scheduler>, shutdown: impl Future<Output = ()>) {
    let app = router(scheduler);
    tokio::pin!(shutdown);
    loop {
        tokio::select! {
            () = &mut shutdown => return,
            accepted = listener.accept() => {
                let Ok((stream, _)) = accepted else {
                    // E.g. out of file descriptors: wait a little instead of spinning.
                    tokio::time::sleep(Duration::from_millis(50)).await;
                    continue;
                };
                let service = TowerToHyperService::new(app.clone());
                tokio::spawn(async move {
                    let connection = http1::Builder::new()
                        .keep_alive(false)
                        .max_buf_size(MAX_REQUEST_BUFFER)
                        .timer(TokioTimer::new())
                        .header_read_timeout(CONNECTION_TIMEOUT)
                        .serve_connection(TokioIo::new(stream), service);
                    let _ = tokio::time::timeout(CONNECTION_TIMEOUT, connection).await;
                });
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::service::SchedulerConfig;
    use tokio::io::{AsyncReadExt, AsyncWriteExt};

    #[test]
    fn renders_every_metric_with_help_and_type() {
        let mut s = Snapshot {
            remote_workers: 3,
            slots: 24,
            ..Snapshot::default()
        };
        s.book.requeued = 5;
        s.book.retried = 2;
        let text = render(&s);
        assert!(
            text.contains("# HELP gprl_retried_jobs Failed job attempts run again (retryable failures).\n"),
            "{text}"
        );
        assert!(
            text.contains("# TYPE gprl_retried_jobs counter\ngprl_retried_jobs_total 2\n"),
            "{text}"
        );
        assert!(text.contains("gprl_workers_connected 3\n"), "{text}");
        assert!(text.contains("gprl_slots 24\n"));
        assert!(text.contains("gprl_episodes_per_second 0.0\n"), "{text}");
        assert!(text.contains("# TYPE gprl_requeued_leases counter\ngprl_requeued_leases_total 5\n"));
        assert_eq!(text.matches("# HELP").count(), 18);
        assert_eq!(text.matches("# HELP").count(), text.matches("# TYPE").count());
        assert!(text.ends_with("# EOF\n"), "{text}");
    }

    #[test]
    fn sample_names_are_the_ones_dashboards_use() {
        let text = render(&Snapshot::default());
        let samples: Vec<&str> = text
            .lines()
            .filter(|l| !l.starts_with('#'))
            .filter_map(|l| l.split(' ').next())
            .collect();
        assert_eq!(
            samples,
            [
                "gprl_workers_connected",
                "gprl_local_workers",
                "gprl_slots",
                "gprl_leases_outstanding",
                "gprl_jobs_queued",
                "gprl_episodes_per_second",
                "gprl_episodes_total",
                "gprl_requeued_leases_total",
                "gprl_failed_jobs_total",
                "gprl_retried_jobs_total",
                "gprl_dropped_results_total",
                "gprl_batches_total",
                "gprl_verified_episodes_total",
                "gprl_verification_mismatches_total",
                "gprl_workers_lost_total",
                "gprl_registrations_refused_total",
                "gprl_workers_quarantined_total",
                "gprl_workers_stalled_total",
            ]
        );
    }

    /// Sends `request` on a fresh connection and reads until the server closes it.
    async fn exchange(addr: std::net::SocketAddr, request: &[u8]) -> String {
        let mut s = tokio::net::TcpStream::connect(addr).await.unwrap();
        s.write_all(request).await.unwrap();
        let mut answer = String::new();
        tokio::time::timeout(Duration::from_secs(5), s.read_to_string(&mut answer))
            .await
            .expect("the server closes the connection after its answer")
            .unwrap();
        answer
    }

    #[tokio::test]
    async fn serves_metrics_and_404_over_tcp() {
        let listener = TcpListener::bind("127.0.0.1:0").await.unwrap();
        let addr = listener.local_addr().unwrap();
        let scheduler = Scheduler::new(SchedulerConfig::default(), Vec::new());
        let (stop, stopped) = tokio::sync::oneshot::channel::<()>();
        let server = tokio::spawn(serve(listener, scheduler, async {
            let _ = stopped.await;
        }));

        // A keep-alive HTTP/1.1 request still gets one answer and a closed connection.
        let ok = exchange(addr, b"GET /metrics HTTP/1.1\r\nHost: x\r\n\r\n").await;
        assert!(ok.starts_with("HTTP/1.1 200 OK\r\n"), "{ok}");
        assert!(ok.contains(&format!("content-type: {CONTENT_TYPE}\r\n")), "{ok}");
        let (_, body) = ok.split_once("\r\n\r\n").unwrap();
        assert!(
            body.starts_with("# HELP gprl_workers_connected Remote workers connected.\n"),
            "{body}"
        );
        assert!(body.contains("\ngprl_workers_connected 0\n"), "{body}");
        assert!(body.contains("\ngprl_workers_lost_total 0\n"), "{body}");
        assert!(body.ends_with("# EOF\n"), "{body}");

        let root = exchange(addr, b"GET / HTTP/1.0\r\n\r\n").await;
        assert!(root.starts_with("HTTP/1.0 200 OK\r\n"), "{root}");

        for request in [
            &b"GET /nope HTTP/1.1\r\nHost: x\r\n\r\n"[..],
            b"POST /metrics HTTP/1.1\r\nHost: x\r\nContent-Length: 0\r\n\r\n",
        ] {
            let missing = exchange(addr, request).await;
            assert!(missing.starts_with("HTTP/1.1 404 Not Found\r\n"), "{missing}");
            assert!(
                missing.ends_with("\r\n\r\nonly GET /metrics is served here\n"),
                "{missing}"
            );
        }

        // An oversized request head is refused without being buffered whole.
        let mut huge = b"GET /metrics HTTP/1.1\r\nX: ".to_vec();
        huge.resize(64 * 1024, b'a');
        let mut s = tokio::net::TcpStream::connect(addr).await.unwrap();
        let _ = s.write_all(&huge).await;
        let mut answer = Vec::new();
        let _ = tokio::time::timeout(Duration::from_secs(5), s.read_to_end(&mut answer))
            .await
            .expect("closed");
        assert!(
            !answer.starts_with(b"HTTP/1.1 200"),
            "{}",
            String::from_utf8_lossy(&answer)
        );

        stop.send(()).unwrap();
        tokio::time::timeout(Duration::from_secs(5), server)
            .await
            .expect("serve returns on shutdown")
            .unwrap();
    }
}
