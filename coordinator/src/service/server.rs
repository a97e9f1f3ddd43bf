//! The gRPC face of the scheduler: `RunInfo`, `Register`, the `Work` stream (credit-based: jobs go out as
//! they are queued, up to the credit the worker granted, and results come back as they finish), `Poll` (the
//! same exchange as a long-poll, for simple clients), plus the standard health service, served by tonic over
//! plain TCP or rustls TLS. Every message of a worker is its heartbeat.

use std::future::Future;
use std::pin::Pin;
use std::sync::Arc;
use std::time::{Duration, Instant};

use gprl_proto::v1::coordinator_server::{Coordinator, CoordinatorServer};
use gprl_proto::{PROTOCOL_VERSION, v1};
use tokio::net::TcpListener;
use tokio_stream::StreamExt;
use tonic::transport::{Identity, Server, ServerTlsConfig};
use tonic::{Request, Response, Status, Streaming};

use super::auth::Auth;
use super::convert::{answer_to_wire, answer_to_work, key_to_wire, registration_from_wire, result_from_wire};
use super::scheduler::{PollAnswer, Scheduler};
use super::status::ServiceError;

/// Largest gRPC message accepted or sent.
pub(crate) const MAX_MESSAGE_BYTES: usize = 64 * 1024 * 1024;
/// Most results accepted in one poll.
const MAX_RESULTS: usize = 1 << 20;
/// Suggested wait before the next poll of a worker that got nothing, for workers that do not long-poll.
const RETRY_AFTER_MS: u32 = 20;
/// How often a Work stream that holds credit looks for jobs on its own, besides the wake-ups of queued work and
/// the worker's messages: jobs it could not take at a wake-up (its fair share was used, or they failed on it
/// before and wait for another worker) are looked at again this often, not only at the worker's next message.
const STREAM_RECHECK: Duration = Duration::from_millis(100);

/// The shortest wait for a connection's first byte and a Work stream's first message, however short the
/// heartbeat: a loaded machine's scheduling hiccups stay far below it.
const MIN_FIRST_MESSAGE: Duration = Duration::from_secs(1);

/// The response stream of `Work`.
type WorkStream = Pin<Box<dyn tokio_stream::Stream<Item = Result<v1::WorkResponse, Status>> + Send + 'static>>;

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
pub(crate) enum ServeError {
    /// TLS setup failed (bad certificate or key).
    #[error("TLS setup failed: {0}")]
    Tls(String),
    /// The server stopped with a transport error.
    #[error("gRPC server failed: {0}")]
    Transport(String),
}

/// The `Coordinator` service.
pub(crate) struct CoordinatorService {
    /// The scheduler the RPCs act on, shared with the evaluator, the local workers and the reaper.
    scheduler: Arc<Scheduler>,
    /// Checks the token of `RunInfo` and `Register` requests (a poll carries no token, only its session id).
    auth: Auth,
}

impl CoordinatorService {
    /// A service over `scheduler` checking tokens with `auth`.
    pub(crate) fn new(scheduler: Arc<Scheduler>, auth: Auth) -> CoordinatorService {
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

    type WorkStream = WorkStream;

    async fn work(&self, request: Request<Streaming<v1::WorkRequest>>) -> Result<Response<WorkStream>, Status> {
        let mut inbound = request.into_inner();
        // A stream that never says whose it is holds a connection and a task: it gets as long as a session may
        // stay silent.
        let deadline = self.scheduler.config().heartbeat_timeout.max(MIN_FIRST_MESSAGE);
        let first = match tokio::time::timeout(deadline, inbound.next()).await {
            Ok(Some(message)) => message?,
            Ok(None) => {
                return Err(
                    ServiceError::InvalidArgument("the Work stream ended before its first message".into()).into(),
                );
            }
            Err(_) => {
                return Err(Status::deadline_exceeded(format!(
                    "no first message on the Work stream within {:.1} s (the heartbeat timeout, at least 1 s)",
                    deadline.as_secs_f64()
                )));
            }
        };
        check_results(first.results.len())?;
        let worker_id = first.worker_id.clone();
        let mut stream = StreamState {
            worker_id,
            credit: u64::from(first.credit),
        };
        // The first grant happens here, so a session id the coordinator does not know is the call's status
        // (NOT_FOUND: register again), as it is for a poll.
        let results = first.results.into_iter().map(result_from_wire).collect();
        let answer = stream.heard(&self.scheduler, results, &first.cached_programs)?;
        let served = Served {
            scheduler: Arc::clone(&self.scheduler),
            stream,
            inbound,
            answer: Some(answer),
            just_granted: false,
            done: false,
            guard: EndGuard {
                scheduler: Arc::clone(&self.scheduler),
                worker_id: first.worker_id,
                why: Some("its Work stream was closed"),
            },
        };
        // The response stream drives the session itself (no task of its own): it is polled by the transport's
        // task for this call, which the worker's messages and the scheduler's wake-ups wake directly, one
        // hand-off fewer per event than a task feeding a channel.
        let responses = futures_util::stream::unfold(served, Served::next_response);
        Ok(Response::new(Box::pin(responses)))
    }

    async fn poll(&self, request: Request<v1::PollRequest>) -> Result<Response<v1::PollResponse>, Status> {
        let req = request.into_inner();
        check_results(req.results.len())?;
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

/// Refuses a message carrying more results than [`MAX_RESULTS`].
fn check_results(n: usize) -> Result<(), Status> {
    if n > MAX_RESULTS {
        return Err(ServiceError::InvalidArgument(format!(
            "{n} results in one message, more than the {MAX_RESULTS} allowed"
        ))
        .into());
    }
    Ok(())
}

/// One open Work stream.
struct StreamState {
    /// The session the stream serves, from its first message.
    worker_id: String,
    /// Jobs the worker can still take: the sum of its grants minus the jobs sent on this stream.
    credit: u64,
}

impl StreamState {
    /// On a message from the worker (its heartbeat): records `results` and leases as many jobs as the credit
    /// allows (and the scheduler's fair share gives).
    fn heard(
        &mut self,
        scheduler: &Scheduler,
        results: Vec<(u64, Result<gprl_engine::eval::EpisodeResult, gprl_core::JobFailure>)>,
        cached: &[String],
    ) -> Result<PollAnswer, ServiceError> {
        let want = usize::try_from(self.credit).unwrap_or(usize::MAX);
        let answer = scheduler.poll_once(&self.worker_id, results, want, cached)?;
        self.credit -= answer.jobs.len() as u64;
        Ok(answer)
    }

    /// On the coordinator's initiative (work queued): leases as many jobs as the credit allows. Not a heartbeat.
    fn offer(&mut self, scheduler: &Scheduler) -> Result<PollAnswer, ServiceError> {
        let want = usize::try_from(self.credit).unwrap_or(usize::MAX);
        let answer = scheduler.grant(&self.worker_id, want)?;
        self.credit -= answer.jobs.len() as u64;
        Ok(answer)
    }
}

/// One open Work stream, driven by the transport polling its responses: it records the worker's messages,
/// leases jobs up to the credit and sends them, until the run ends (it sends `shutdown`), the worker closes its
/// side, or the transport fails.
struct Served {
    /// The scheduler the stream acts on.
    scheduler: Arc<Scheduler>,
    /// The session and its credit.
    stream: StreamState,
    /// The worker's messages.
    inbound: Streaming<v1::WorkRequest>,
    /// An answer to send before anything else (jobs granted, or shutdown).
    answer: Option<PollAnswer>,
    /// The last answer sent leased jobs: the next grant waits for an event, since the fair share is computed
    /// from the open jobs and granting again at once would take more than the share.
    just_granted: bool,
    /// The stream is over; the next poll ends it.
    done: bool,
    /// Ends the session when the stream goes, however it goes, unless the run told it to shut down.
    guard: EndGuard,
}

/// Ends a Work stream's session when dropped (the worker closed the stream, the transport failed, or the call
/// was cancelled), so its leases are re-queued at once: a worker whose stream broke registers again and would
/// not answer for them.
struct EndGuard {
    /// The scheduler holding the session.
    scheduler: Arc<Scheduler>,
    /// The session.
    worker_id: String,
    /// Why the stream ended, for the log; `None` once the session needs no ending (the run told it to stop).
    why: Option<&'static str>,
}

impl Drop for EndGuard {
    fn drop(&mut self) {
        if let Some(why) = self.why {
            self.scheduler.end_session(&self.worker_id, why);
        }
    }
}

impl Served {
    /// The next response of the stream, or `None` when it ends.
    async fn next_response(mut self) -> Option<(Result<v1::WorkResponse, Status>, Served)> {
        loop {
            if self.done {
                return None;
            }
            if let Some(a) = self.answer.take() {
                if a.shutdown {
                    self.done = true;
                    self.guard.why = None;
                    return Some((Ok(answer_to_work(a)), self));
                }
                if !a.jobs.is_empty() {
                    self.just_granted = true;
                    return Some((Ok(answer_to_work(a)), self));
                }
            }
            let scheduler = Arc::clone(&self.scheduler);
            // Register for wake-ups before granting, so a batch queued in between is not missed.
            let notified = scheduler.work_notify().notified();
            tokio::pin!(notified);
            notified.as_mut().enable();
            if self.stream.credit > 0 && !self.just_granted {
                match self.stream.offer(&scheduler) {
                    Ok(a) if a.shutdown || !a.jobs.is_empty() => {
                        self.answer = Some(a);
                        continue;
                    }
                    Ok(_) => {}
                    Err(e) => {
                        self.done = true;
                        return Some((Err(e.into()), self));
                    }
                }
            }
            self.just_granted = false;
            let credit = self.stream.credit;
            let message = tokio::select! {
                message = self.inbound.next() => message,
                () = &mut notified => continue,
                () = tokio::time::sleep(STREAM_RECHECK), if credit > 0 => continue,
            };
            let request = match message {
                Some(Ok(request)) => request,
                Some(Err(status)) => {
                    tracing::debug!("Work stream of {} failed: {status}", self.stream.worker_id);
                    self.guard.why = Some("its Work stream failed");
                    return None;
                }
                None => {
                    self.guard.why = Some("it closed its Work stream");
                    return None;
                }
            };
            if let Err(status) = check_results(request.results.len()) {
                self.guard.why = Some("it sent an oversized message");
                self.done = true;
                return Some((Err(status), self));
            }
            self.stream.credit = self.stream.credit.saturating_add(u64::from(request.credit));
            let results = request.results.into_iter().map(result_from_wire).collect();
            match self.stream.heard(&scheduler, results, &request.cached_programs) {
                Ok(a) => self.answer = Some(a),
                Err(e) => {
                    self.done = true;
                    return Some((Err(e.into()), self));
                }
            }
        }
    }
}

/// The connections `listener` accepts, each closed unless its peer sends a first byte within `first_byte` (a
/// bare TCP connection would hold a socket and a task forever otherwise).
fn incoming(
    listener: TcpListener,
    first_byte: Duration,
) -> impl tokio_stream::Stream<Item = std::io::Result<FirstByteDeadline>> {
    futures_util::stream::unfold(listener, move |listener| async move {
        let accepted = match listener.accept().await {
            Ok((stream, _)) => {
                // Without TCP_NODELAY, small responses wait for delayed ACKs (~40 ms per batch).
                let _ = stream.set_nodelay(true);
                Ok(FirstByteDeadline {
                    inner: stream,
                    deadline: Some(Box::pin(tokio::time::sleep(first_byte))),
                })
            }
            Err(e) => {
                // Out of file descriptors and the like: the server skips it; do not spin on it.
                tokio::time::sleep(Duration::from_millis(10)).await;
                Err(e)
            }
        };
        Some((accepted, listener))
    })
}

/// An accepted connection that fails its reads with `TimedOut` if no byte has come when its deadline passes;
/// after the first byte it is the plain stream.
pub(crate) struct FirstByteDeadline {
    /// The connection.
    inner: tokio::net::TcpStream,
    /// When the first byte is due; `None` once it came.
    deadline: Option<Pin<Box<tokio::time::Sleep>>>,
}

impl tokio::io::AsyncRead for FirstByteDeadline {
    fn poll_read(
        mut self: Pin<&mut Self>,
        cx: &mut std::task::Context<'_>,
        buf: &mut tokio::io::ReadBuf<'_>,
    ) -> std::task::Poll<std::io::Result<()>> {
        use std::task::Poll;
        let before = buf.filled().len();
        let this = &mut *self;
        let read = Pin::new(&mut this.inner).poll_read(cx, buf);
        if let Some(deadline) = &mut this.deadline {
            match &read {
                Poll::Ready(Ok(())) if buf.filled().len() > before => this.deadline = None,
                Poll::Pending if deadline.as_mut().poll(cx).is_ready() => {
                    return Poll::Ready(Err(std::io::Error::new(
                        std::io::ErrorKind::TimedOut,
                        "no byte within the first-byte deadline",
                    )));
                }
                _ => {}
            }
        }
        read
    }
}

impl tokio::io::AsyncWrite for FirstByteDeadline {
    fn poll_write(
        mut self: Pin<&mut Self>,
        cx: &mut std::task::Context<'_>,
        buf: &[u8],
    ) -> std::task::Poll<std::io::Result<usize>> {
        Pin::new(&mut self.inner).poll_write(cx, buf)
    }

    fn poll_flush(mut self: Pin<&mut Self>, cx: &mut std::task::Context<'_>) -> std::task::Poll<std::io::Result<()>> {
        Pin::new(&mut self.inner).poll_flush(cx)
    }

    fn poll_shutdown(
        mut self: Pin<&mut Self>,
        cx: &mut std::task::Context<'_>,
    ) -> std::task::Poll<std::io::Result<()>> {
        Pin::new(&mut self.inner).poll_shutdown(cx)
    }

    fn poll_write_vectored(
        mut self: Pin<&mut Self>,
        cx: &mut std::task::Context<'_>,
        bufs: &[std::io::IoSlice<'_>],
    ) -> std::task::Poll<std::io::Result<usize>> {
        Pin::new(&mut self.inner).poll_write_vectored(cx, bufs)
    }

    fn is_write_vectored(&self) -> bool {
        self.inner.is_write_vectored()
    }
}

impl tonic::transport::server::Connected for FirstByteDeadline {
    type ConnectInfo = tonic::transport::server::TcpConnectInfo;

    fn connect_info(&self) -> Self::ConnectInfo {
        self.inner.connect_info()
    }
}

/// Serves the coordinator and health services on `listener` (TLS when `tls` is given), and runs the
/// heartbeat reaper, until `shutdown` resolves.
pub(crate) async fn run(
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
    let first_byte = scheduler.config().heartbeat_timeout.max(MIN_FIRST_MESSAGE);
    let served = builder
        .add_service(health_service)
        .add_service(service)
        .serve_with_incoming_shutdown(incoming(listener, first_byte), shutdown)
        .await;
    reaper.abort();
    served.map_err(|e| ServeError::Transport(e.to_string()))
}
