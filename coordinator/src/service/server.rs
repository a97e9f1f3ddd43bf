//! The gRPC face of the scheduler: `RunInfo`, `Register` and `Poll` (a long-poll that is also the
//! heartbeat), plus the standard health service, served by tonic over plain TCP or rustls TLS.

use std::future::Future;
use std::sync::Arc;
use std::time::{Duration, Instant};

use gprl_proto::v1::coordinator_server::{Coordinator, CoordinatorServer};
use gprl_proto::{PROTOCOL_VERSION, v1};
use tokio::net::TcpListener;
use tonic::transport::server::TcpIncoming;
use tonic::transport::{Identity, Server, ServerTlsConfig};
use tonic::{Request, Response, Status};

use super::auth::Auth;
use super::convert::{answer_to_wire, key_to_wire, registration_from_wire, result_from_wire};
use super::scheduler::Scheduler;
use super::status::ServiceError;

/// Largest gRPC message accepted or sent.
pub const MAX_MESSAGE_BYTES: usize = 64 * 1024 * 1024;
/// Most results accepted in one poll.
const MAX_RESULTS: usize = 1 << 20;
/// Suggested wait before the next poll of a worker that got nothing, for workers that do not long-poll.
const RETRY_AFTER_MS: u32 = 20;

/// A TLS certificate chain and key, PEM-encoded.
#[derive(Clone)]
pub struct TlsIdentity {
    /// The certificate chain (PEM).
    pub cert_pem: Vec<u8>,
    /// The private key (PEM).
    pub key_pem: Vec<u8>,
}

impl std::fmt::Debug for TlsIdentity {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("TlsIdentity(<pem>)")
    }
}

/// Why the server could not run.
#[derive(Debug, thiserror::Error)]
pub enum ServeError {
    /// TLS setup failed (bad certificate or key).
    #[error("TLS setup failed: {0}")]
    Tls(String),
    /// The server stopped with a transport error.
    #[error("gRPC server failed: {0}")]
    Transport(String),
}

/// The `Coordinator` service.
pub struct CoordinatorService {
    /// The scheduler the RPCs act on, shared with the evaluator, the local workers and the reaper.
    scheduler: Arc<Scheduler>,
    /// Checks the token of `RunInfo` and `Register` requests (a poll carries no token, only its session id).
    auth: Auth,
}

impl CoordinatorService {
    /// A service over `scheduler` checking tokens with `auth`.
    pub fn new(scheduler: Arc<Scheduler>, auth: Auth) -> CoordinatorService {
        CoordinatorService { scheduler, auth }
    }

    fn admit<T>(&self, request: &Request<T>, version: i32, token: &str, name: &str) -> Result<(), Status> {
        let peer = request
            .remote_addr()
            .map_or_else(|| "unknown address".to_string(), |a| a.to_string());
        // Each rejection is logged once, as a warning (the coordinator's log shows warnings by default).
        if let Err(e) = self.auth.check(token) {
            tracing::warn!("rejected worker {name} from {peer}: {e}");
            self.scheduler.count_refused();
            return Err(e.into());
        }
        if version != PROTOCOL_VERSION {
            let e = ServiceError::VersionMismatch {
                worker: version,
                coordinator: PROTOCOL_VERSION,
            };
            tracing::warn!("rejected worker {name} from {peer}: {e}");
            self.scheduler.count_refused();
            return Err(e.into());
        }
        Ok(())
    }
}

#[tonic::async_trait]
impl Coordinator for CoordinatorService {
    async fn run_info(&self, request: Request<v1::RunInfoRequest>) -> Result<Response<v1::RunInfoResponse>, Status> {
        let (version, token) = (request.get_ref().protocol_version, request.get_ref().token.clone());
        self.admit(&request, version, &token, "(run info)")?;
        Ok(Response::new(v1::RunInfoResponse {
            envs: self.scheduler.run_envs().iter().map(key_to_wire).collect(),
            protocol_version: PROTOCOL_VERSION,
        }))
    }

    async fn register(&self, request: Request<v1::RegisterRequest>) -> Result<Response<v1::RegisterResponse>, Status> {
        let req = request.get_ref();
        self.admit(&request, req.protocol_version, &req.token, &req.name)?;
        let registration = registration_from_wire(req).inspect_err(|e| {
            tracing::warn!("refused registration of {}: {e}", req.name);
            self.scheduler.count_refused();
        })?;
        let name = registration.name.clone();
        let registered = self.scheduler.register(registration).inspect_err(|e| {
            tracing::warn!("refused registration of {name}: {e}");
        })?;
        Ok(Response::new(v1::RegisterResponse {
            worker_id: registered.worker_id,
            heartbeat_ms: registered.heartbeat_ms,
            max_batch: registered.max_batch,
        }))
    }

    async fn poll(&self, request: Request<v1::PollRequest>) -> Result<Response<v1::PollResponse>, Status> {
        let req = request.into_inner();
        if req.results.len() > MAX_RESULTS {
            return Err(ServiceError::InvalidArgument(format!(
                "{} results in one poll, more than the {MAX_RESULTS} allowed",
                req.results.len()
            ))
            .into());
        }
        let wait = Duration::from_millis(u64::from(req.wait_ms)).min(self.scheduler.config().max_wait);
        let deadline = Instant::now() + wait;
        let want = req.want as usize;
        let mut results: Vec<_> = req.results.into_iter().map(result_from_wire).collect();
        let mut cached = req.cached_programs;
        loop {
            // Register for wake-ups before looking, so a batch queued in between is not missed.
            let notified = self.scheduler.work_notify().notified();
            tokio::pin!(notified);
            notified.as_mut().enable();
            let answer = self
                .scheduler
                .poll_once(&req.worker_id, std::mem::take(&mut results), want, &cached)?;
            cached.clear();
            if !answer.jobs.is_empty() || answer.shutdown || want == 0 || Instant::now() >= deadline {
                return Ok(Response::new(answer_to_wire(answer, RETRY_AFTER_MS)));
            }
            let _ = tokio::time::timeout_at(deadline.into(), notified).await;
        }
    }
}

/// Serves the coordinator and health services on `listener` (TLS when `tls` is given), and runs the
/// heartbeat reaper, until `shutdown` resolves.
pub async fn run(
    listener: TcpListener,
    scheduler: Arc<Scheduler>,
    auth: Auth,
    tls: Option<TlsIdentity>,
    shutdown: impl Future<Output = ()>,
) -> Result<(), ServeError> {
    let (health_reporter, health_service) = tonic_health::server::health_reporter();
    health_reporter
        .set_serving::<CoordinatorServer<CoordinatorService>>()
        .await;
    let service = CoordinatorServer::new(CoordinatorService::new(Arc::clone(&scheduler), auth))
        .max_decoding_message_size(MAX_MESSAGE_BYTES)
        .max_encoding_message_size(MAX_MESSAGE_BYTES);
    let mut builder = Server::builder();
    if let Some(tls) = tls {
        let identity = Identity::from_pem(tls.cert_pem, tls.key_pem);
        builder = builder
            .tls_config(ServerTlsConfig::new().identity(identity))
            .map_err(|e| ServeError::Tls(e.to_string()))?;
    }
    let reaper = {
        let scheduler = Arc::clone(&scheduler);
        let period = (scheduler.config().heartbeat / 4).max(Duration::from_millis(10));
        tokio::spawn(async move {
            let mut tick = tokio::time::interval(period);
            tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
            loop {
                tick.tick().await;
                scheduler.reap(Instant::now());
            }
        })
    };
    let served = builder
        .add_service(health_service)
        .add_service(service)
        // Without TCP_NODELAY on accepted sockets, small responses wait for delayed ACKs (~40 ms per batch).
        .serve_with_incoming_shutdown(TcpIncoming::from(listener).with_nodelay(Some(true)), shutdown)
        .await;
    reaper.abort();
    served.map_err(|e| ServeError::Transport(e.to_string()))
}
