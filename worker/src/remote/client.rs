//! The worker's client loop: connect, register, then serve a Work stream (jobs in as the coordinator queues
//! them, up to the credit granted; results out as they finish) until told to shut down.

use std::sync::Arc;
use std::time::{Duration, Instant};

use gprl_proto::v1::coordinator_client::CoordinatorClient;
use gprl_proto::{PROTOCOL_VERSION, v1};
use tokio_stream::StreamExt;
use tonic::transport::{Certificate, Channel, ClientTlsConfig, Endpoint};
use tonic::{Code, Request, Status};

use super::backoff::Backoff;
use super::chain::error_chain;
use super::convert::{key_from_wire, result_to_wire, spec_to_wire};
use super::probe;
use super::slots::{SlotPool, Task};
use super::url::check_coordinator_url;
use super::{RemoteError, WorkerOptions, WorkerReport};
use gprl_core::{Catalog, FailureKind, JobFailure, ProgramStore};

/// Largest gRPC message accepted or sent (a Poll carries many jobs and programs).
pub const MAX_MESSAGE_BYTES: usize = 64 * 1024 * 1024;
/// Credit granted per slot: the jobs a slot may have queued, so it finds its next job there when it finishes
/// one, even when episodes are far shorter than a round trip. The coordinator's fair share, not this window,
/// keeps one worker from taking a small batch that others could share.
const PREFETCH: usize = 64;
/// How long a finished result may wait, while every slot still has work queued, for others to go back with
/// it in one message: short against any episode that fills a slot for long, long enough to batch the
/// thousands of tiny episodes a second a CartPole slot finishes.
const COALESCE: Duration = Duration::from_micros(100);

/// Longest time a Register call may take before the worker gives up on it.
const CALL_TIMEOUT: Duration = Duration::from_secs(15);
/// How often the HTTP/2 connection is pinged, and how long a ping may go unanswered, so a coordinator that
/// vanished without closing the connection (a host that lost power, a cut link) is noticed although the
/// stream itself may be quiet for long.
const KEEPALIVE_INTERVAL: Duration = Duration::from_secs(10);
const KEEPALIVE_TIMEOUT: Duration = Duration::from_secs(20);

/// Runs a worker until the coordinator ends the run, on a runtime of its own.
pub fn run(opts: WorkerOptions) -> Result<WorkerReport, RemoteError> {
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .map_err(|e| RemoteError::Startup(format!("cannot start the async runtime: {e}")))?;
    let catalog = Arc::new(gprl_core::test_envs::catalog(opts.test_envs, opts.flaky_test_episodes));
    runtime.block_on(run_async(opts, catalog))
}

/// Runs a worker on the current async runtime (several workers can share one, e.g. in a benchmark).
pub async fn run_async(opts: WorkerOptions, catalog: Arc<Catalog>) -> Result<WorkerReport, RemoteError> {
    if opts.slots == 0 {
        return Err(RemoteError::Config("--slots must be at least 1".into()));
    }
    let endpoint = endpoint(&opts)?;
    let pool = SlotPool::start(opts.slots, Arc::clone(&catalog))
        .map_err(|e| RemoteError::Startup(format!("cannot start {} slot threads: {e}", opts.slots)))?;
    let store = ProgramStore::new(opts.program_capacity);
    let mut report = WorkerReport {
        results: 0,
        sessions: 0,
    };
    let mut backoff = Backoff::new(Duration::from_millis(100), Duration::from_secs(5));
    let mut unreachable_since: Option<Instant> = None;
    let mut previous_id = String::new();
    let mut generation = 0u64;
    loop {
        let attempt = register(&endpoint, &opts, &catalog, &previous_id).await;
        let (client, session) = match attempt {
            Ok(ok) => ok,
            Err(Failure::Fatal(e)) => return Err(e),
            Err(Failure::Retry(why)) => {
                if let Some(mismatch) = tls_mismatch(&opts.coordinator, &why).await {
                    return Err(mismatch);
                }
                let since = *unreachable_since.get_or_insert_with(Instant::now);
                let waited = since.elapsed();
                if waited >= opts.reconnect_timeout {
                    return Err(RemoteError::Unreachable {
                        url: opts.coordinator.clone(),
                        waited_s: waited.as_secs_f64(),
                        last_error: why,
                    });
                }
                // The last wait ends at the deadline, so the worker gives up when it said it would.
                let delay = backoff.next_delay_within(opts.reconnect_timeout - waited);
                tracing::warn!(
                    "coordinator {} unreachable ({why}); retrying in {} ms",
                    opts.coordinator,
                    delay.as_millis()
                );
                tokio::time::sleep(delay).await;
                continue;
            }
        };
        unreachable_since = None;
        backoff.reset();
        generation += 1;
        report.sessions += 1;
        pool.clear();
        // The name is the one the user gave (--name); the session id is the coordinator's, named as such.
        tracing::info!(
            "registered with {} as worker {}, session {} ({} slots)",
            opts.coordinator,
            opts.name,
            session.worker_id,
            pool.slots()
        );
        match work_loop(client, &session, generation, &pool, &store, &mut report).await {
            SessionEnd::Shutdown => {
                tracing::info!("the coordinator ended the run; {} results returned", report.results);
                return Ok(report);
            }
            SessionEnd::Fatal(e) => return Err(e),
            SessionEnd::Lost(why) => {
                tracing::warn!("lost the coordinator session ({why}); registering again");
                previous_id = session.worker_id.clone();
            }
        }
    }
}

/// A TLS/plain mismatch or a refused certificate behind a failed registration (`why`), as a configuration error
/// naming the fix; `None` when the failure looks like the network's (then the worker retries).
async fn tls_mismatch(url: &str, why: &str) -> Option<RemoteError> {
    let parsed = check_coordinator_url(url).ok()?;
    if parsed.https && probe::certificate_refused(why) {
        return Some(RemoteError::Config(format!(
            "the TLS certificate of coordinator {url} was refused ({why}): --tls-ca must be the authority that \
             signed the coordinator's --tls-cert (a self-signed certificate marked as a CA cannot serve as its own \
             server certificate), and --tls-domain the name in it when the URL's host differs"
        )));
    }
    if parsed.https {
        return probe::plain_peer(why).then(|| {
            RemoteError::Config(format!(
                "coordinator {url} answered in plain text, not TLS: connect with http://{}:{} and no --tls-ca, or \
                 start the coordinator with --tls-cert and --tls-key",
                url_host(&parsed.host),
                parsed.port
            ))
        });
    }
    match probe::probe(&parsed.host, parsed.port).await? {
        probe::Speaks::Tls => Some(RemoteError::Config(format!(
            "coordinator {url} speaks TLS: connect with https://{}:{} and --tls-ca CA.pem (the authority that \
             signed its certificate)",
            url_host(&parsed.host),
            parsed.port
        ))),
        probe::Speaks::Other => None,
    }
}

/// A host as written in a URL (IPv6 addresses in brackets).
fn url_host(host: &str) -> String {
    if host.contains(':') {
        format!("[{host}]")
    } else {
        host.to_string()
    }
}

/// A registered session.
struct Session {
    /// The session id the coordinator assigned, quoted in the first message of its Work stream and, once the session is lost, sent as
    /// `previous_worker_id` when registering again.
    worker_id: String,
    /// The coordinator's heartbeat period (at least 20 ms); the work loop sends a message at least every half of it.
    heartbeat: Duration,
}

/// A failed attempt: give up, or try again later.
enum Failure {
    /// The coordinator refused the worker (bad token, refused registration): the worker stops with this error.
    Fatal(RemoteError),
    /// The coordinator could not be reached or answered with any other status, described here; the worker
    /// retries with backoff until its reconnect timeout.
    Retry(String),
}

/// How a session ended.
enum SessionEnd {
    /// The coordinator answered `shutdown`: the run is over.
    Shutdown,
    /// The stream failed or closed for another reason, described here; the worker registers again quoting the
    /// old session id.
    Lost(String),
    /// The coordinator rejected the stream as invalid (`InvalidArgument` or `FailedPrecondition`): the worker stops.
    Fatal(RemoteError),
}

fn endpoint(opts: &WorkerOptions) -> Result<Endpoint, RemoteError> {
    let url = opts.coordinator.trim();
    let https = check_coordinator_url(url)?.https;
    let mut ep = Endpoint::from_shared(url.to_string())
        .map_err(|e| RemoteError::Config(format!("coordinator URL `{url}`: {e}")))?
        .connect_timeout(Duration::from_secs(3))
        .tcp_nodelay(true)
        .http2_keep_alive_interval(KEEPALIVE_INTERVAL)
        .keep_alive_timeout(KEEPALIVE_TIMEOUT)
        .keep_alive_while_idle(true);
    match (&opts.tls_ca_pem, https) {
        (Some(ca), true) => {
            let mut tls = ClientTlsConfig::new().ca_certificate(Certificate::from_pem(ca));
            if let Some(domain) = &opts.tls_domain {
                tls = tls.domain_name(domain.clone());
            }
            ep = ep
                .tls_config(tls)
                .map_err(|e| RemoteError::Config(format!("TLS settings: {e}")))?;
        }
        (Some(_), false) => {
            return Err(RemoteError::Config(format!(
                "--tls-ca was given but the coordinator URL `{url}` is not https://"
            )));
        }
        (None, true) => {
            return Err(RemoteError::Config(format!(
                "coordinator URL `{url}` is https:// but no --tls-ca was given to verify its certificate"
            )));
        }
        (None, false) => {}
    }
    Ok(ep)
}

async fn register(
    endpoint: &Endpoint,
    opts: &WorkerOptions,
    catalog: &Catalog,
    previous_id: &str,
) -> Result<(CoordinatorClient<Channel>, Session), Failure> {
    let channel = endpoint.connect().await.map_err(|e| Failure::Retry(error_chain(&e)))?;
    let mut client = CoordinatorClient::new(channel)
        .max_decoding_message_size(MAX_MESSAGE_BYTES)
        .max_encoding_message_size(MAX_MESSAGE_BYTES);
    let request = v1::RegisterRequest {
        protocol_version: PROTOCOL_VERSION,
        kind: v1::WorkerKind::Rust as i32,
        token: opts.token.clone().unwrap_or_default(),
        name: opts.name.clone(),
        slots: u32::try_from(opts.slots).unwrap_or(u32::MAX),
        envs: catalog.specs().iter().map(spec_to_wire).collect(),
        previous_worker_id: previous_id.to_string(),
        unavailable_envs: Vec::new(),
        credential: opts.credential.clone().unwrap_or_default(),
    };
    let mut request = Request::new(request);
    request.set_timeout(CALL_TIMEOUT);
    let response = client.register(request).await.map_err(classify_register)?.into_inner();
    let heartbeat = Duration::from_millis(u64::from(response.heartbeat_ms.max(20)));
    Ok((
        client,
        Session {
            worker_id: response.worker_id,
            heartbeat,
        },
    ))
}

fn classify_register(status: Status) -> Failure {
    match status.code() {
        Code::Unauthenticated => Failure::Fatal(RemoteError::Unauthenticated(status.message().to_string())),
        Code::FailedPrecondition | Code::InvalidArgument | Code::PermissionDenied | Code::OutOfRange => {
            Failure::Fatal(RemoteError::Refused {
                code: format!("{:?}", status.code()),
                message: status.message().to_string(),
            })
        }
        _ => Failure::Retry(format!("{:?}: {}", status.code(), status.message())),
    }
}

/// Serves one session over a Work stream: grants the coordinator `slots × PREFETCH` jobs of credit, runs the
/// jobs it sends, and sends results back as they finish (one credit each), with a message at least twice per
/// heartbeat period.
async fn work_loop(
    mut client: CoordinatorClient<Channel>,
    session: &Session,
    generation: u64,
    pool: &SlotPool,
    store: &ProgramStore,
    report: &mut WorkerReport,
) -> SessionEnd {
    let slots = pool.slots();
    // A message at least twice per heartbeat period, so one late message never costs the leases.
    let heartbeat = session.heartbeat / 2;
    let (tx, rx) = tokio::sync::mpsc::channel::<v1::WorkRequest>(16);
    let window = u32::try_from(slots.saturating_mul(PREFETCH)).unwrap_or(u32::MAX);
    let first = v1::WorkRequest {
        worker_id: session.worker_id.clone(),
        results: Vec::new(),
        credit: window,
        cached_programs: Vec::new(),
    };
    if tx.send(first).await.is_err() {
        return SessionEnd::Lost("the job stream closed before it opened".into());
    }
    let mut inbound = match client.work(tokio_stream::wrappers::ReceiverStream::new(rx)).await {
        Ok(response) => response.into_inner(),
        Err(status) => return lost_or_fatal(&status),
    };
    let mut last_sent = Instant::now();
    // When the oldest result not yet sent was finished.
    let mut ready_since: Option<Instant> = None;
    loop {
        let load = pool.load();
        if load.ready == 0 {
            ready_since = None;
        } else {
            let since = *ready_since.get_or_insert_with(Instant::now);
            // Results go back at once when a slot is about to run dry (their credit brings the next jobs) or
            // the pool is idle; while every slot has work queued, those that finish within COALESCE of the
            // first go back together, in one message.
            if load.queued < slots || since.elapsed() >= COALESCE {
                let results = pool.take_results(generation);
                let n = results.len();
                let message = v1::WorkRequest {
                    worker_id: String::new(),
                    credit: u32::try_from(n).unwrap_or(u32::MAX),
                    results,
                    cached_programs: Vec::new(),
                };
                if tx.send(message).await.is_err() {
                    return SessionEnd::Lost("the job stream closed".into());
                }
                report.results += n as u64;
                last_sent = Instant::now();
                ready_since = None;
                continue;
            }
        }
        if last_sent.elapsed() >= heartbeat {
            let beat = v1::WorkRequest::default();
            if tx.send(beat).await.is_err() {
                return SessionEnd::Lost("the job stream closed".into());
            }
            last_sent = Instant::now();
        }
        let mut left = heartbeat.saturating_sub(last_sent.elapsed());
        if let Some(t) = ready_since {
            left = left.min(COALESCE.saturating_sub(t.elapsed()));
        }
        let message = tokio::select! {
            message = inbound.next() => message,
            () = pool.result_ready() => continue,
            () = tokio::time::sleep(left) => continue,
        };
        let response = match message {
            Some(Ok(response)) => response,
            Some(Err(status)) => return lost_or_fatal(&status),
            None => return SessionEnd::Lost("the coordinator closed the job stream".into()),
        };
        if response.shutdown {
            return SessionEnd::Shutdown;
        }
        for p in response.programs {
            store.insert(p.hash, p.bytecode);
        }
        let mut tasks = Vec::with_capacity(response.jobs.len());
        for job in response.jobs {
            let Some(env) = response.envs.get(job.env_index as usize) else {
                let failure = JobFailure {
                    kind: FailureKind::Malformed,
                    message: format!(
                        "job {} names environment #{} but the response lists {}",
                        job.lease_id,
                        job.env_index,
                        response.envs.len()
                    ),
                    retryable: true,
                };
                pool.push_result(generation, result_to_wire(job.lease_id, Err(failure)));
                continue;
            };
            let Some(program) = store.get(&job.program_hash) else {
                let failure = JobFailure {
                    kind: FailureKind::MissingProgram,
                    message: format!("program {} is not in this worker's cache", job.program_hash),
                    retryable: true,
                };
                pool.push_result(generation, result_to_wire(job.lease_id, Err(failure)));
                continue;
            };
            tasks.push(Task {
                generation,
                lease_id: job.lease_id,
                program,
                env: key_from_wire(env),
                seed: job.seed,
                descriptor: job.descriptor_indices,
            });
        }
        pool.submit(tasks);
    }
}

/// How a failed call or stream ends the session: the coordinator rejected it as invalid (`InvalidArgument`,
/// `FailedPrecondition`: the worker stops), or anything else (register again).
fn lost_or_fatal(status: &Status) -> SessionEnd {
    match status.code() {
        Code::InvalidArgument | Code::FailedPrecondition => SessionEnd::Fatal(RemoteError::Refused {
            code: format!("{:?}", status.code()),
            message: status.message().to_string(),
        }),
        _ => SessionEnd::Lost(format!("{:?}: {}", status.code(), status.message())),
    }
}
