//! The Rust worker's connection to a coordinator: `gprl-worker --coordinator http://HOST:PORT` registers the
//! environments this process can run, then opens a Work stream: it grants credit for `slots × 64` jobs, the
//! coordinator sends jobs as they are queued, the worker simulates them on `slots` blocking threads and sends
//! each result back as it finishes (every message is also its heartbeat), until the coordinator says the run
//! is over.
//!
//! An unreachable coordinator is retried with capped exponential backoff for `reconnect_timeout`; a
//! coordinator that restarted (it no longer knows this worker's id) is registered with again.

pub mod backoff;
pub mod chain;
pub mod cli;
pub mod client;
pub mod convert;
pub mod probe;
pub mod slots;
pub mod url;

use std::time::Duration;

pub use client::{run, run_async};

/// How a worker connects and what it offers.
#[derive(Clone, Debug)]
pub struct WorkerOptions {
    /// The coordinator's URL, `http://HOST:PORT` (or `https://` with [`WorkerOptions::tls_ca_pem`]).
    pub coordinator: String,
    /// Number of episodes simulated at once (one thread each).
    pub slots: usize,
    /// The shared secret, when the coordinator requires one.
    pub token: Option<String>,
    /// This worker's credential for verification (`gprl credential`), when it has one.
    pub credential: Option<String>,
    /// PEM certificate(s) of the authority that signed the coordinator's TLS certificate.
    pub tls_ca_pem: Option<Vec<u8>>,
    /// The name to verify the coordinator's certificate against (default: the URL's host).
    pub tls_domain: Option<String>,
    /// The name shown in the coordinator's logs and metrics.
    pub name: String,
    /// Also offer the `gprl-test` environments (benchmarks and tests).
    pub test_envs: bool,
    /// How long to keep retrying an unreachable coordinator before giving up.
    pub reconnect_timeout: Duration,
    /// Most programs kept in the cache.
    pub program_capacity: usize,
    /// Fail this many test-environment episodes (retryably) before running them normally: a flaky worker,
    /// for tests of the coordinator's retries (applied by [`run`]; [`run_async`] uses the catalog it is given).
    pub flaky_test_episodes: u32,
}

impl WorkerOptions {
    /// Options for `coordinator` with one slot per core and no token or TLS.
    pub fn new(coordinator: impl Into<String>) -> WorkerOptions {
        WorkerOptions {
            coordinator: coordinator.into(),
            slots: std::thread::available_parallelism().map_or(1, |n| n.get()),
            token: None,
            credential: None,
            tls_ca_pem: None,
            tls_domain: None,
            name: default_name(),
            test_envs: false,
            reconnect_timeout: Duration::from_secs(300),
            program_capacity: 100_000,
            flaky_test_episodes: 0,
        }
    }
}

/// `HOST:PID` for logs: the host name from the environment or `/etc/hostname`.
pub fn default_name() -> String {
    let host = std::env::var("HOSTNAME")
        .ok()
        .filter(|h| !h.is_empty())
        .or_else(|| {
            std::fs::read_to_string("/etc/hostname")
                .ok()
                .map(|h| h.trim().to_string())
        })
        .filter(|h| !h.is_empty())
        .unwrap_or_else(|| "worker".to_string());
    format!("{host}:{}", std::process::id())
}

/// What a worker did before the coordinator ended the run.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct WorkerReport {
    /// Episode results returned to the coordinator (including failed jobs).
    pub results: u64,
    /// Number of sessions (registrations) it took.
    pub sessions: u32,
}

/// Why a worker stopped without being told the run is over.
#[derive(Debug, thiserror::Error)]
pub enum RemoteError {
    /// The coordinator URL or TLS settings are unusable.
    #[error("invalid connection settings: {0}")]
    Config(String),
    /// The coordinator rejected our token (the hint to use `--token-file` is added unless its message has one).
    #[error("the coordinator rejected this worker's token (UNAUTHENTICATED): {0}{hint}", hint = token_hint(.0))]
    Unauthenticated(String),
    /// The coordinator refused the registration (protocol version, conflicting environment spec, bad request).
    #[error("the coordinator refused this worker ({code}): {message}")]
    Refused {
        /// The gRPC status code name.
        code: String,
        /// The coordinator's message.
        message: String,
    },
    /// The coordinator stayed unreachable for the whole reconnect timeout.
    #[error("coordinator {url} unreachable for {waited_s:.0} s, giving up: {last_error}")]
    Unreachable {
        /// The URL tried.
        url: String,
        /// Seconds spent retrying.
        waited_s: f64,
        /// The last connection error.
        last_error: String,
    },
    /// The worker could not start its threads or runtime.
    #[error("worker start-up failed: {0}")]
    Startup(String),
}

/// The `--token-file` hint for a token rejection, unless the coordinator's message already gives it.
fn token_hint(message: &str) -> &'static str {
    if message.contains("--token-file") {
        ""
    } else {
        "; pass the run's token with --token-file"
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_token_hint_is_given_once() {
        let gprl = RemoteError::Unauthenticated(
            "the worker's token does not match the coordinator's (check --token-file on both sides)".into(),
        )
        .to_string();
        assert_eq!(gprl.matches("--token-file").count(), 1, "{gprl}");
        let other = RemoteError::Unauthenticated("bad token".into()).to_string();
        assert!(
            other.ends_with("bad token; pass the run's token with --token-file"),
            "{other}"
        );
    }
}
