//! Observability: the scheduler's gauges and counters in the Prometheus text format, served by a tiny HTTP
//! endpoint (`--metrics 127.0.0.1:9100`, path `/metrics`) on the async runtime.

use std::fmt::Write as _;
use std::future::Future;
use std::sync::Arc;
use std::time::Duration;

use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::{TcpListener, TcpStream};

use super::scheduler::{Scheduler, Snapshot};

/// The Prometheus text exposition of a snapshot.
pub fn render(s: &Snapshot) -> String {
    let mut out = String::new();
    let mut metric = |name: &str, kind: &str, help: &str, value: f64| {
        let _ = writeln!(out, "# HELP {name} {help}\n# TYPE {name} {kind}\n{name} {value}");
    };
    metric(
        "gprl_workers_connected",
        "gauge",
        "Remote workers connected.",
        s.remote_workers as f64,
    );
    metric(
        "gprl_local_workers",
        "gauge",
        "In-process worker threads.",
        s.local_workers as f64,
    );
    metric("gprl_slots", "gauge", "Episode slots of all workers.", s.slots as f64);
    metric(
        "gprl_leases_outstanding",
        "gauge",
        "Jobs leased to workers and not returned yet.",
        s.leases_outstanding as f64,
    );
    metric(
        "gprl_jobs_queued",
        "gauge",
        "Jobs waiting for a worker.",
        s.jobs_queued as f64,
    );
    metric(
        "gprl_episodes_per_second",
        "gauge",
        "Episode results accepted per second (last 5 s).",
        s.episodes_per_second,
    );
    metric(
        "gprl_episodes_total",
        "counter",
        "Episode results accepted (each counted once).",
        s.book.accepted as f64,
    );
    metric(
        "gprl_requeued_leases_total",
        "counter",
        "Leases re-queued (worker lost, lease expired, retry).",
        s.book.requeued as f64,
    );
    metric(
        "gprl_failed_jobs_total",
        "counter",
        "Job attempts that failed on a worker.",
        s.book.failed_jobs as f64,
    );
    metric(
        "gprl_retried_jobs_total",
        "counter",
        "Failed job attempts run again (retryable failures).",
        s.book.retried as f64,
    );
    metric(
        "gprl_dropped_results_total",
        "counter",
        "Results ignored because their lease was no longer live.",
        s.book.dropped as f64,
    );
    metric(
        "gprl_batches_total",
        "counter",
        "Batches submitted by the evolution.",
        s.book.batches as f64,
    );
    metric(
        "gprl_workers_lost_total",
        "counter",
        "Remote worker sessions lost.",
        s.workers_lost as f64,
    );
    metric(
        "gprl_registrations_refused_total",
        "counter",
        "Registrations refused (token, version, spec).",
        s.registrations_refused as f64,
    );
    out
}

/// Serves `/metrics` on `listener` until `shutdown` resolves.
pub async fn serve(listener: TcpListener, scheduler: Arc<Scheduler>, shutdown: impl Future<Output = ()>) {
    tokio::pin!(shutdown);
    loop {
        tokio::select! {
            () = &mut shutdown => return,
            accepted = listener.accept() => {
                let Ok((stream, _)) = accepted else { continue };
                let scheduler = Arc::clone(&scheduler);
                tokio::spawn(async move {
                    // A slow or broken client only loses its own answer.
                    let _ = tokio::time::timeout(Duration::from_secs(5), answer(stream, &scheduler)).await;
                });
            }
        }
    }
}

async fn answer(mut stream: TcpStream, scheduler: &Scheduler) -> std::io::Result<()> {
    let mut buf = vec![0u8; 8192];
    let mut len = 0;
    // Read the request head (bounded); the request line is all that matters.
    while len < buf.len() {
        let n = stream.read(&mut buf[len..]).await?;
        if n == 0 {
            break;
        }
        len += n;
        if buf[..len].windows(4).any(|w| w == b"\r\n\r\n") {
            break;
        }
    }
    let head = String::from_utf8_lossy(&buf[..len]);
    let path = head.split_whitespace().nth(1).unwrap_or("");
    let (status, body) = if head.starts_with("GET ") && (path == "/metrics" || path == "/") {
        ("200 OK", render(&scheduler.snapshot()))
    } else {
        ("404 Not Found", "only GET /metrics is served here\n".to_string())
    };
    let response = format!(
        "HTTP/1.1 {status}\r\nContent-Type: text/plain; version=0.0.4\r\nContent-Length: {}\r\nConnection: close\r\n\r\n{body}",
        body.len()
    );
    stream.write_all(response.as_bytes()).await?;
    stream.shutdown().await
}

#[cfg(test)]
mod tests {
    use super::*;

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
            text.contains("# TYPE gprl_retried_jobs_total counter\ngprl_retried_jobs_total 2\n"),
            "{text}"
        );
        assert!(text.contains("gprl_workers_connected 3\n"), "{text}");
        assert!(text.contains("gprl_slots 24\n"));
        assert!(text.contains("# TYPE gprl_requeued_leases_total counter\ngprl_requeued_leases_total 5\n"));
        assert_eq!(text.matches("# HELP").count(), text.matches("# TYPE").count());
    }
}
