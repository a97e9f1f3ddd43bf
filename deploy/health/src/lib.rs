//! `gprl-health`: asks a gprl coordinator's gRPC health service (`grpc.health.v1.Health/Check`) whether it is
//! serving, and exits 0 if it is, 1 if not (with the reason on stderr), 2 for bad arguments.
//!
//! It exists for container health checks: Docker's `HEALTHCHECK` and compose's `healthcheck` run a command inside
//! the container, and the images carry nothing else that speaks gRPC. (Kubernetes needs no binary: its native
//! `grpc` probes ask the same service.) The coordinator reports `gprl.v1.Coordinator` as serving from the moment
//! it listens, while it waits for workers too.
//!
//! `gprl-health --of-worker` probes the coordinator that this container's worker (`gprl-worker` or
//! `gprl-py-worker`) was pointed at, read from that process's command line under `/proc`, so a worker image's
//! health check needs no second copy of the URL: a worker whose coordinator does not answer is not doing its job.

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Duration;

use clap::Parser;
use tonic::transport::{Certificate, ClientTlsConfig, Endpoint};
use tonic_health::pb::health_check_response::ServingStatus;
use tonic_health::pb::{HealthCheckRequest, health_client::HealthClient};

/// The service name the coordinator reports (`CoordinatorServer`'s).
pub const DEFAULT_SERVICE: &str = "gprl.v1.Coordinator";

/// The command line.
#[derive(Debug, Parser)]
#[command(
    name = "gprl-health",
    version,
    about = "Check a gprl coordinator's gRPC health service; exit 0 when it is serving, 1 otherwise"
)]
pub struct Args {
    /// The coordinator, e.g. `http://127.0.0.1:50051` (`https://` needs --tls-ca).
    #[arg(required_unless_present = "of_worker")]
    pub url: Option<String>,
    /// The service whose status is asked.
    #[arg(long, default_value = DEFAULT_SERVICE)]
    pub service: String,
    /// Seconds to wait for the connection and the answer together.
    #[arg(long, value_name = "SECONDS", default_value_t = 3.0)]
    pub timeout: f64,
    /// PEM file of the authority that signed the coordinator's certificate.
    #[arg(long, value_name = "FILE")]
    pub tls_ca: Option<PathBuf>,
    /// The name to check the certificate against (default: the URL's host).
    #[arg(long, value_name = "NAME")]
    pub tls_domain: Option<String>,
    /// Probe the coordinator of the gprl worker running in this container: its `--coordinator`, `--tls-ca` and
    /// `--tls-domain` are read from its command line in /proc.
    #[arg(long, conflicts_with_all = ["url", "tls_ca", "tls_domain"])]
    pub of_worker: bool,
}

/// What to probe.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Target {
    /// `http://HOST:PORT` or `https://HOST:PORT`.
    pub url: String,
    /// The CA file for `https://`.
    pub tls_ca: Option<PathBuf>,
    /// The certificate name, if not the URL's host.
    pub tls_domain: Option<String>,
}

/// The value of `--flag VALUE` or `--flag=VALUE` in `argv` (the last one, as clap and argparse take it).
fn flag_value(argv: &[String], flag: &str) -> Option<String> {
    let mut found = None;
    let prefix = format!("{flag}=");
    let mut words = argv.iter();
    while let Some(word) = words.next() {
        if word == flag {
            found = words.next().cloned();
        } else if let Some(value) = word.strip_prefix(&prefix) {
            found = Some(value.to_string());
        }
    }
    found
}

/// The coordinator a worker's command line points at, if it has `--coordinator`.
pub fn target_in_argv(argv: &[String]) -> Option<Target> {
    Some(Target {
        url: flag_value(argv, "--coordinator")?,
        tls_ca: flag_value(argv, "--tls-ca").map(PathBuf::from),
        tls_domain: flag_value(argv, "--tls-domain"),
    })
}

/// The coordinator of the first process under `proc_root` (normally `/proc`) whose command line has
/// `--coordinator`: PID 1 first (the worker is the container's main process), then the others in PID order (a
/// container started with an init process).
pub fn worker_target(proc_root: &Path) -> Result<Target, String> {
    let mut pids: Vec<u32> = std::fs::read_dir(proc_root)
        .map_err(|e| format!("cannot list {}: {e}", proc_root.display()))?
        .filter_map(|entry| entry.ok()?.file_name().to_str()?.parse().ok())
        .collect();
    pids.sort_by_key(|&pid| (pid != 1, pid));
    for pid in pids {
        let Ok(raw) = std::fs::read(proc_root.join(pid.to_string()).join("cmdline")) else {
            continue; // gone already, or not ours to read
        };
        let argv: Vec<String> = raw
            .split(|&b| b == 0)
            .filter(|w| !w.is_empty())
            .map(|w| String::from_utf8_lossy(w).into_owned())
            .collect();
        if let Some(target) = target_in_argv(&argv) {
            return Ok(target);
        }
    }
    Err(format!(
        "no process under {} was started with --coordinator (is the worker running in this container?)",
        proc_root.display()
    ))
}

/// Asks `target` for the status of `service`; `Ok` when it is serving.
pub async fn check(target: &Target, service: &str, timeout: Duration) -> Result<(), String> {
    let url = &target.url;
    let mut endpoint = Endpoint::from_shared(url.clone())
        .map_err(|e| format!("{url} is not a URL: {e}"))?
        .connect_timeout(timeout)
        .timeout(timeout);
    if url.starts_with("https://") {
        let Some(ca) = &target.tls_ca else {
            return Err(format!(
                "{url} is https:// but no --tls-ca was given to verify its certificate"
            ));
        };
        let pem = std::fs::read(ca).map_err(|e| format!("cannot read {}: {e}", ca.display()))?;
        let mut tls = ClientTlsConfig::new().ca_certificate(Certificate::from_pem(pem));
        if let Some(domain) = &target.tls_domain {
            tls = tls.domain_name(domain.clone());
        }
        endpoint = endpoint
            .tls_config(tls)
            .map_err(|e| format!("TLS setup for {url}: {e}"))?;
    } else if !url.starts_with("http://") {
        return Err(format!("{url} must start with http:// or https://"));
    }
    let asked = async {
        let channel = endpoint
            .connect()
            .await
            .map_err(|e| format!("cannot connect to {url}: {e}"))?;
        let request = HealthCheckRequest {
            service: service.to_string(),
        };
        let answer = HealthClient::new(channel)
            .check(request)
            .await
            .map_err(|s| format!("{url} answered {:?}: {}", s.code(), s.message()))?;
        Ok::<i32, String>(answer.into_inner().status)
    };
    let status = tokio::time::timeout(timeout, asked)
        .await
        .map_err(|_| format!("{url} did not answer within {timeout:?}"))??;
    match ServingStatus::try_from(status) {
        Ok(ServingStatus::Serving) => Ok(()),
        Ok(other) => Err(format!("{url} reports {service} as {}", other.as_str_name())),
        Err(_) => Err(format!("{url} reports {service} with unknown status {status}")),
    }
}

/// Entry point of the `gprl-health` binary.
pub fn main() -> ExitCode {
    let args = Args::parse();
    let target = if args.of_worker {
        worker_target(Path::new("/proc"))
    } else {
        Ok(Target {
            url: args.url.clone().unwrap_or_default(),
            tls_ca: args.tls_ca.clone(),
            tls_domain: args.tls_domain.clone(),
        })
    };
    let timeout = Duration::try_from_secs_f64(args.timeout).unwrap_or(Duration::from_secs(3));
    let outcome = target.and_then(|target| {
        let runtime = tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .build()
            .map_err(|e| format!("cannot start the runtime: {e}"))?;
        runtime
            .block_on(check(&target, &args.service, timeout))
            .map(|()| target)
    });
    match outcome {
        Ok(target) => {
            println!("{} is serving {}", target.url, args.service);
            ExitCode::SUCCESS
        }
        Err(why) => {
            eprintln!("gprl-health: {why}");
            ExitCode::FAILURE
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn argv(words: &[&str]) -> Vec<String> {
        words.iter().map(|w| w.to_string()).collect()
    }

    #[test]
    fn the_coordinator_is_read_from_either_flag_form() {
        let spaced = argv(&["gprl-worker", "--slots", "4", "--coordinator", "http://c:50051"]);
        assert_eq!(target_in_argv(&spaced).unwrap().url, "http://c:50051");
        let joined = argv(&[
            "python",
            "gprl-py-worker",
            "--coordinator=https://c:1",
            "--tls-ca",
            "/ca.pem",
        ]);
        let target = target_in_argv(&joined).unwrap();
        assert_eq!(target.url, "https://c:1");
        assert_eq!(target.tls_ca, Some(PathBuf::from("/ca.pem")));
        assert_eq!(target.tls_domain, None);
        assert_eq!(target_in_argv(&argv(&["gprl", "train", "--env", "CartPole-v1"])), None);
    }

    #[test]
    fn the_worker_is_found_among_the_processes_pid_one_first() {
        let root = std::env::temp_dir().join(format!("gprl-health-proc-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&root);
        let write = |pid: &str, words: &[&str]| {
            std::fs::create_dir_all(root.join(pid)).unwrap();
            let mut raw = words.join("\0").into_bytes();
            raw.push(0);
            std::fs::write(root.join(pid).join("cmdline"), raw).unwrap();
        };
        std::fs::create_dir_all(root.join("self")).unwrap(); // not a PID: skipped
        write(
            "1",
            &[
                "/sbin/docker-init",
                "--",
                "gprl-worker",
                "--coordinator",
                "http://one:1",
            ],
        );
        write("7", &["gprl-worker", "--coordinator", "http://seven:7"]);
        assert_eq!(worker_target(&root).unwrap().url, "http://one:1");
        write("1", &["/sbin/tini", "--", "sleep"]);
        assert_eq!(worker_target(&root).unwrap().url, "http://seven:7");
        std::fs::remove_dir_all(root.join("7")).unwrap();
        let err = worker_target(&root).unwrap_err();
        assert!(err.contains("--coordinator"), "{err}");
        std::fs::remove_dir_all(&root).unwrap();
    }
}
