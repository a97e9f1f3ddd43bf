//! The page server: an axum router on its own small async runtime, serving the embedded page (`/`, `/app.js`,
//! `/app.css`), the page's state as JSON (`/state`), its updates as server-sent events (`/events`, an event
//! `state` carrying the whole state each time it changes, at most as often as the web thread publishes), and,
//! when asked, the Prometheus metrics (`/metrics`) on the same address.
//!
//! Read-only: every route is a `GET`. On an address other than loopback every request must present the run's
//! token, as `?token=…` (then a cookie keeps it for the page's other requests), a `gprl_token` cookie or an
//! `Authorization: Bearer …` header.

use std::collections::HashMap;
use std::convert::Infallible;
use std::net::{IpAddr, SocketAddr};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use axum::Router;
use axum::extract::{Request, State};
use axum::http::{HeaderMap, HeaderValue, StatusCode, header};
use axum::middleware::{self, Next};
use axum::response::sse::{Event, Sse};
use axum::response::{IntoResponse, Response};
use axum::routing::get;
use futures_util::stream::{self, Stream};
use hyper::server::conn::http1;
use hyper_util::rt::{TokioIo, TokioTimer};
use hyper_util::service::TowerToHyperService;
use tokio::sync::watch;

use crate::service::Auth;
use gprl_engine::eval::Evaluator;

/// The page, its script and its style, embedded in the binary (no network needed).
const INDEX_HTML: &str = include_str!("assets/index.html");
/// The page's script: draws SVG from the state JSON.
const APP_JS: &str = include_str!("assets/app.js");
/// The page's style.
const APP_CSS: &str = include_str!("assets/app.css");

/// The cookie that keeps a page's token.
const TOKEN_COOKIE: &str = "gprl_token";

/// Most connections served at once (pages, their assets, scrapes); one more waits for a free place.
const MAX_CONNECTIONS: usize = 128;

/// Most connections from one address at once: a browser opens a handful, so one host that holds more (half-sent
/// heads, before any token check) cannot take every place.
const MAX_PER_ADDRESS: usize = 16;

/// How long a request head may take to arrive: short, since it comes before the token is checked.
const HEAD_TIMEOUT: Duration = Duration::from_secs(2);

/// A comment line sent to an idle event stream this often keeps proxies from closing it.
const KEEP_ALIVE: Duration = Duration::from_secs(15);

/// One publication of the page's state.
#[derive(Clone, Debug, Default)]
pub(crate) struct Published {
    /// The state as JSON.
    pub json: Arc<str>,
    /// The run is over: streams send this one and close.
    pub ended: bool,
}

/// Why the server did not start.
#[derive(Debug, thiserror::Error)]
pub enum ServerError {
    /// The async runtime did not start.
    #[error("cannot start the page server's runtime: {0}")]
    Runtime(std::io::Error),
    /// The address could not be bound.
    #[error("--http {addr}: cannot listen: {error}")]
    Bind {
        /// The address.
        addr: SocketAddr,
        /// Why.
        error: std::io::Error,
    },
}

/// Where `/metrics` reads the workers' gauges, once the evaluator exists (`None` inside until then).
type MetricsSource = Arc<Mutex<Option<Arc<dyn Evaluator>>>>;

/// What the handlers share.
#[derive(Clone)]
struct App {
    /// The latest state.
    state: watch::Receiver<Published>,
    /// The token policy (none required on loopback).
    auth: Arc<Auth>,
    /// Open event streams.
    streams: Arc<AtomicUsize>,
    /// Where `/metrics` comes from (`None`: not served here).
    metrics: Option<MetricsSource>,
}

/// The running page server.
pub(crate) struct PageServer {
    /// Its runtime (one worker thread).
    runtime: Option<tokio::runtime::Runtime>,
    /// The bound address.
    addr: SocketAddr,
    /// Ends the accept loop.
    stop: watch::Sender<bool>,
    /// Open event streams.
    streams: Arc<AtomicUsize>,
    /// The evaluator `/metrics` reads, when served here.
    metrics: Option<MetricsSource>,
}

impl PageServer {
    /// Binds `addr` and serves; returns the sender the state is published on. `token` is required of every request
    /// (give it for an address other than loopback); `metrics` also serves `/metrics` from the evaluator given
    /// to [`PageServer::set_evaluator`].
    pub(crate) fn start(
        addr: SocketAddr,
        token: Option<String>,
        metrics: bool,
    ) -> Result<(watch::Sender<Published>, PageServer), ServerError> {
        let runtime = tokio::runtime::Builder::new_multi_thread()
            .worker_threads(1)
            .thread_name("gprl-page")
            .enable_all()
            .build()
            .map_err(ServerError::Runtime)?;
        let listener = runtime
            .block_on(tokio::net::TcpListener::bind(addr))
            .map_err(|error| ServerError::Bind { addr, error })?;
        let bound = listener
            .local_addr()
            .map_err(|error| ServerError::Bind { addr, error })?;
        let (tx, rx) = watch::channel(Published::default());
        let streams = Arc::new(AtomicUsize::new(0));
        let metrics = metrics.then(|| Arc::new(Mutex::new(None)));
        let app = App {
            state: rx,
            auth: Arc::new(Auth::new(token)),
            streams: streams.clone(),
            metrics: metrics.clone(),
        };
        let (stop, stopped) = watch::channel(false);
        runtime.spawn(accept(listener, router(app), stopped));
        Ok((
            tx,
            PageServer {
                runtime: Some(runtime),
                addr: bound,
                stop,
                streams,
                metrics,
            },
        ))
    }

    /// The bound address (the actual port when 0 was asked for).
    pub(crate) fn addr(&self) -> SocketAddr {
        self.addr
    }

    /// Where `/metrics` reads the workers' gauges (when it is served here).
    pub(crate) fn set_evaluator(&self, evaluator: Arc<dyn Evaluator>) {
        if let Some(m) = &self.metrics {
            *m.lock().unwrap_or_else(|e| e.into_inner()) = Some(evaluator);
        }
    }

    /// Blocks until SIGINT or SIGTERM (`gprl show --http`).
    pub(crate) fn wait_for_signal(&self) {
        if let Some(rt) = &self.runtime {
            rt.block_on(crate::distributed::stop_signal());
        }
    }

    /// Waits up to `grace` for the open event streams to end (they end once they sent an ended state), then
    /// stops serving.
    pub(crate) fn shutdown(mut self, grace: Duration) {
        let deadline = Instant::now() + grace;
        while self.streams.load(Ordering::SeqCst) > 0 && Instant::now() < deadline {
            std::thread::sleep(Duration::from_millis(20));
        }
        self.stop_now();
    }

    /// Stops the accept loop and the runtime.
    fn stop_now(&mut self) {
        let _ = self.stop.send(true);
        if let Some(rt) = self.runtime.take() {
            rt.shutdown_timeout(Duration::from_secs(1));
        }
    }
}

impl Drop for PageServer {
    fn drop(&mut self) {
        self.stop_now();
    }
}

/// The routes, behind the token check.
fn router(app: App) -> Router {
    Router::new()
        .route("/", get(index))
        .route("/app.js", get(script))
        .route("/app.css", get(style))
        .route("/state", get(state))
        .route("/events", get(events))
        .route("/metrics", get(metrics))
        .fallback(not_found)
        .layer(middleware::from_fn_with_state(app.clone(), authorise))
        .with_state(app)
}

/// Accepts connections until `stopped`, each served by hyper on a task of its own (at most
/// [`MAX_CONNECTIONS`] at once, [`MAX_PER_ADDRESS`] of one address: more are closed at once).
async fn accept(listener: tokio::net::TcpListener, app: Router, mut stopped: watch::Receiver<bool>) {
    let places = Arc::new(tokio::sync::Semaphore::new(MAX_CONNECTIONS));
    let by_address: Arc<Mutex<HashMap<IpAddr, usize>>> = Arc::default();
    loop {
        let place = tokio::select! {
            _ = stopped.changed() => return,
            place = places.clone().acquire_owned() => match place {
                Ok(place) => place,
                Err(_) => return,
            },
        };
        let accepted = tokio::select! {
            _ = stopped.changed() => return,
            accepted = listener.accept() => accepted,
        };
        let Ok((stream, peer)) = accepted else {
            // E.g. out of file descriptors: wait a little instead of spinning.
            tokio::time::sleep(Duration::from_millis(50)).await;
            continue;
        };
        let ip = peer.ip();
        {
            let mut held = by_address.lock().unwrap_or_else(|e| e.into_inner());
            let n = held.entry(ip).or_default();
            if *n >= MAX_PER_ADDRESS {
                // Dropping the stream closes it; the place goes back at once.
                continue;
            }
            *n += 1;
        }
        let service = TowerToHyperService::new(app.clone());
        let by_address = Arc::clone(&by_address);
        tokio::spawn(async move {
            let connection = http1::Builder::new()
                .timer(TokioTimer::new())
                .header_read_timeout(HEAD_TIMEOUT)
                .serve_connection(TokioIo::new(stream), service);
            let _ = connection.await;
            let mut held = by_address.lock().unwrap_or_else(|e| e.into_inner());
            if let Some(n) = held.get_mut(&ip) {
                *n -= 1;
                if *n == 0 {
                    held.remove(&ip);
                }
            }
            drop(place);
        });
    }
}

/// The token a request presents: `?token=`, the cookie, or a bearer header; and whether it came in the query
/// (then the answer sets the cookie).
fn presented(req: &Request) -> (String, bool) {
    if let Some(query) = req.uri().query() {
        for pair in query.split('&') {
            if let Some(t) = pair.strip_prefix("token=") {
                return (t.to_string(), true);
            }
        }
    }
    let headers: &HeaderMap = req.headers();
    for value in headers.get_all(header::COOKIE) {
        let Ok(text) = value.to_str() else { continue };
        for part in text.split(';') {
            if let Some(t) = part.trim().strip_prefix(TOKEN_COOKIE).and_then(|r| r.strip_prefix('=')) {
                return (t.to_string(), false);
            }
        }
    }
    if let Some(t) = headers
        .get(header::AUTHORIZATION)
        .and_then(|v| v.to_str().ok())
        .and_then(|v| v.strip_prefix("Bearer "))
    {
        return (t.trim().to_string(), false);
    }
    (String::new(), false)
}

/// Lets a request through when no token is required or it presents the right one; only `GET` (and `HEAD`).
async fn authorise(State(app): State<App>, req: Request, next: Next) -> Response {
    if req.method() != axum::http::Method::GET && req.method() != axum::http::Method::HEAD {
        return (StatusCode::METHOD_NOT_ALLOWED, "this page is read-only\n").into_response();
    }
    let (token, in_query) = presented(&req);
    if app.auth.required() && app.auth.check(&token).is_err() {
        return (
            StatusCode::UNAUTHORIZED,
            "this page needs the run's token: open it once as /?token=TOKEN (the token is in the file gprl named \
             when it started, e.g. the run directory's worker-token)\n",
        )
            .into_response();
    }
    let mut response = next.run(req).await;
    if in_query && app.auth.required() {
        let cookie = format!("{TOKEN_COOKIE}={token}; Path=/; HttpOnly; SameSite=Strict");
        if let Ok(value) = HeaderValue::from_str(&cookie) {
            response.headers_mut().insert(header::SET_COOKIE, value);
        }
    }
    response
}

/// `GET /`.
async fn index() -> impl IntoResponse {
    ([(header::CONTENT_TYPE, "text/html; charset=utf-8")], INDEX_HTML)
}

/// `GET /app.js`.
async fn script() -> impl IntoResponse {
    ([(header::CONTENT_TYPE, "text/javascript; charset=utf-8")], APP_JS)
}

/// `GET /app.css`.
async fn style() -> impl IntoResponse {
    ([(header::CONTENT_TYPE, "text/css; charset=utf-8")], APP_CSS)
}

/// `GET /state`: the latest state as JSON.
async fn state(State(app): State<App>) -> impl IntoResponse {
    let json = app.state.borrow().json.clone();
    ([(header::CONTENT_TYPE, "application/json")], json.to_string())
}

/// `GET /metrics`, when served here.
async fn metrics(State(app): State<App>) -> Response {
    let Some(source) = &app.metrics else {
        return not_found().await.into_response();
    };
    let evaluator = source.lock().unwrap_or_else(|e| e.into_inner()).clone();
    let snapshot = evaluator.and_then(|e| e.workers()).unwrap_or_default();
    (
        [(header::CONTENT_TYPE, crate::service::metrics::CONTENT_TYPE)],
        crate::service::metrics::render(&snapshot),
    )
        .into_response()
}

/// Counts an open event stream while it lives.
struct StreamGuard(Arc<AtomicUsize>);

impl Drop for StreamGuard {
    fn drop(&mut self) {
        self.0.fetch_sub(1, Ordering::SeqCst);
    }
}

/// `GET /events`: the state now, then each time it changes; after an ended state the stream closes.
async fn events(State(app): State<App>) -> Sse<impl Stream<Item = Result<Event, Infallible>>> {
    app.streams.fetch_add(1, Ordering::SeqCst);
    let guard = StreamGuard(app.streams.clone());
    let mut rx = app.state.clone();
    rx.mark_changed();
    // (receiver, guard, done): `done` once the ended state went out.
    let stream = stream::unfold((rx, guard, false), |(mut rx, guard, done)| async move {
        if done {
            return None;
        }
        loop {
            tokio::select! {
                changed = rx.changed() => {
                    changed.ok()?;
                    let p = rx.borrow_and_update().clone();
                    if p.json.is_empty() {
                        // Nothing published yet.
                        continue;
                    }
                    let event = Event::default().event("state").data(&*p.json);
                    return Some((Ok(event), (rx, guard, p.ended)));
                }
                () = tokio::time::sleep(KEEP_ALIVE) => {
                    return Some((Ok(Event::default().comment("")), (rx, guard, false)));
                }
            }
        }
    });
    Sse::new(stream)
}

/// Anything else.
async fn not_found() -> impl IntoResponse {
    (StatusCode::NOT_FOUND, "not found: the page is at /\n")
}

#[cfg(test)]
mod tests {
    use super::*;

    fn request(uri: &str, headers: &[(&str, &str)]) -> Request {
        let mut b = Request::builder().uri(uri);
        for (k, v) in headers {
            b = b.header(*k, *v);
        }
        b.body(axum::body::Body::empty()).unwrap()
    }

    fn check(uri: &str, headers: &[(&str, &str)], token: &str, from_query: bool) {
        assert_eq!(
            presented(&request(uri, headers)),
            (token.to_string(), from_query),
            "{uri} {headers:?}"
        );
    }

    #[test]
    fn a_token_comes_from_the_query_a_cookie_or_a_bearer_header() {
        check("/?token=abc", &[], "abc", true);
        check("/events?x=1&token=abc", &[], "abc", true);
        check("/", &[("cookie", "a=b; gprl_token=xyz")], "xyz", false);
        check("/", &[("authorization", "Bearer t0k")], "t0k", false);
        check("/", &[("cookie", "gprl_tokenx=1")], "", false);
        check("/", &[], "", false);
    }
}
