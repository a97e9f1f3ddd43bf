//! The worker's client loop: connect, register, then poll (results in, jobs out) until told to shut down.

use std::sync::Arc;
use std::time::{Duration, Instant};

use gprl_proto::v1::coordinator_client::CoordinatorClient;
use gprl_proto::{PROTOCOL_VERSION, v1};
use tonic::transport::{Certificate, Channel, ClientTlsConfig, Endpoint};
use tonic::{Code, Request, Status};

use super::backoff::Backoff;
use super::chain::error_chain;
use super::convert::{key_from_wire, result_to_wire, spec_to_wire};
use super::slots::{SlotPool, Task};
use super::url::check_coordinator_url;
use super::{RemoteError, WorkerOptions, WorkerReport};
use gprl_core::{Catalog, FailureKind, JobFailure, ProgramStore};

/// Largest gRPC message accepted or sent (a Poll carries many jobs and programs).
pub const MAX_MESSAGE_BYTES: usize = 64 * 1024 * 1024;
/// Jobs asked for per free slot, so a slot finds its next job queued when it finishes one.
const PREFETCH: usize = 64;
/// How long the coordinator may hold a poll of an idle worker.
const IDLE_WAIT_MS: u32 = 100;
/// How long results may wait, once the coordinator had no more work for this worker, before they go back
/// with slots still busy: long enough that a batch's last short episodes go back in one poll, short against
/// the episodes that fill many slots.
const STARVED_COALESCE: Duration = Duration::from_micros(100);

/// Extra time, beyond the long-poll, that one Poll may take before the worker gives up on it.
const POLL_TIMEOUT: Duration = Duration::from_secs(15);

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
        tracing::info!(
            "registered with {} as {} ({} slots)",
            opts.coordinator,
            session.worker_id,
            pool.slots()
        );
        match poll_loop(client, &session, generation, &pool, &store, &mut report).await {
            PollEnd::Shutdown => {
                tracing::info!("the coordinator ended the run; {} results returned", report.results);
                return Ok(report);
            }
            PollEnd::Fatal(e) => return Err(e),
            PollEnd::Lost(why) => {
                tracing::warn!("lost the coordinator session ({why}); registering again");
                previous_id = session.worker_id.clone();
            }
        }
    }
}

/// A registered session.
struct Session {
    /// The session id the coordinator assigned, quoted in every poll and, once the session is lost, sent as
    /// `previous_worker_id` when registering again.
    worker_id: String,
    /// The coordinator's heartbeat period (at least 20 ms); the poll loop polls at least every half of it.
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
enum PollEnd {
    /// The coordinator answered `shutdown`: the run is over.
    Shutdown,
    /// A poll failed for another reason, described here; the worker registers again quoting the old session id.
    Lost(String),
    /// The coordinator rejected a poll as invalid (`InvalidArgument` or `FailedPrecondition`): the worker stops.
    Fatal(RemoteError),
}

fn endpoint(opts: &WorkerOptions) -> Result<Endpoint, RemoteError> {
    let url = opts.coordinator.trim();
    let https = check_coordinator_url(url)?.https;
    let mut ep = Endpoint::from_shared(url.to_string())
        .map_err(|e| RemoteError::Config(format!("coordinator URL `{url}`: {e}")))?
        .connect_timeout(Duration::from_secs(3))
        .tcp_nodelay(true);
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
    };
    let mut request = Request::new(request);
    request.set_timeout(POLL_TIMEOUT);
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

async fn poll_loop(
    mut client: CoordinatorClient<Channel>,
    session: &Session,
    generation: u64,
    pool: &SlotPool,
    store: &ProgramStore,
    report: &mut WorkerReport,
) -> PollEnd {
    let slots = pool.slots();
    // Poll at least twice per heartbeat period, so one late poll never costs the leases.
    let heartbeat = session.heartbeat / 2;
    let mut last_poll: Option<Instant> = None;
    // The last poll got fewer jobs than it asked for: the coordinator has nothing more queued for us now, so
    // polling again before we are idle would only cost a round trip (new work comes with the next batch,
    // which waits for our results; the heartbeat covers anything else).
    let mut starved = false;
    loop {
        // Wait until a poll is useful: the heartbeat is due, the worker is idle (long-poll for work), or
        // results are ready while a slot is about to run dry and more work may be waiting. The slots wake
        // this loop only for those results (set before looking, so none is missed).
        // Results go back while slots are about to run dry, and also when the coordinator had no more work
        // for us (a pipelined bandit chooses its next rounds from them, so holding them until we are idle
        // would stall every worker of the run) once they have waited STARVED_COALESCE: a batch's last short
        // episodes then still go back together, in one poll.
        pool.set_eager(true);
        let mut ready_since: Option<Instant> = None;
        loop {
            let load = pool.load();
            if load.ready == 0 {
                ready_since = None;
            } else if ready_since.is_none() {
                ready_since = Some(Instant::now());
            }
            let coalesced = ready_since.is_some_and(|t| t.elapsed() >= STARVED_COALESCE);
            let due = last_poll.is_none_or(|t| t.elapsed() >= heartbeat)
                || load.queued + load.running == 0
                || (load.ready > 0 && load.queued < slots && (!starved || coalesced));
            if due {
                break;
            }
            let mut left = heartbeat.saturating_sub(last_poll.map_or(Duration::ZERO, |t| t.elapsed()));
            if let (true, Some(t)) = (starved && load.ready > 0 && load.queued < slots, ready_since) {
                left = left.min(STARVED_COALESCE.saturating_sub(t.elapsed()));
            }
            tokio::select! {
                () = pool.result_ready() => {}
                () = tokio::time::sleep(left) => {}
            }
        }
        let results = pool.take_results(generation);
        let load = pool.load();
        let in_flight = load.queued + load.running;
        // Long-poll only when nothing is running: the results sent now are recorded before the coordinator
        // waits, and no later result can be held back by the wait.
        let wait_ms = if in_flight == 0 { IDLE_WAIT_MS } else { 0 };
        let n_results = results.len() as u64;
        let want = u32::try_from((slots * PREFETCH).saturating_sub(in_flight)).unwrap_or(u32::MAX);
        let mut request = Request::new(v1::PollRequest {
            worker_id: session.worker_id.clone(),
            results,
            want,
            cached_programs: Vec::new(),
            wait_ms,
        });
        request.set_timeout(POLL_TIMEOUT + Duration::from_millis(u64::from(wait_ms)));
        let sent = Instant::now();
        let response = match client.poll(request).await {
            Ok(r) => r.into_inner(),
            Err(status) => {
                return match status.code() {
                    Code::InvalidArgument | Code::FailedPrecondition => PollEnd::Fatal(RemoteError::Refused {
                        code: format!("{:?}", status.code()),
                        message: status.message().to_string(),
                    }),
                    _ => PollEnd::Lost(format!("{:?}: {}", status.code(), status.message())),
                };
            }
        };
        last_poll = Some(Instant::now());
        report.results += n_results;
        if response.shutdown {
            return PollEnd::Shutdown;
        }
        for p in response.programs {
            store.insert(p.hash, p.bytecode);
        }
        starved = response.jobs.len() < want as usize;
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
        let got_jobs = !tasks.is_empty();
        pool.submit(tasks);
        // An empty answer to a poll the coordinator held open means "nothing yet": poll again at once, so a
        // batch queued now reaches this worker without delay. Only an empty answer that came back quicker
        // than the wait asked for (a coordinator that does not hold polls) is followed by the suggested pause.
        let held = sent.elapsed() >= Duration::from_millis(u64::from(wait_ms / 2));
        if !got_jobs && in_flight == 0 && response.retry_after_ms > 0 && !(wait_ms > 0 && held) {
            tokio::time::sleep(Duration::from_millis(u64::from(response.retry_after_ms.min(5_000)))).await;
        }
    }
}
