//! Watching a run: the live page (`gprl train … --http HOST:PORT`, `gprl show DIR --http HOST:PORT`) and the
//! run's event log (`events.jsonl`, [`events`]).
//!
//! The engine thread only ever sends small messages down a channel ([`LiveProgress`], a [`Progress`] that also
//! forwards everything to the line or bar reporter; the scheduler's worker events and the checkpoint writer's
//! "written" callbacks go the same way). One web thread owns the page's state ([`page::PageState`]): it appends
//! to `events.jsonl`, reads `archive.json` and the workers' gauges once a second, serialises the state to JSON
//! and publishes it on a `tokio::sync::watch` channel. The server ([`server`]) only hands the latest JSON to
//! each open page over server-sent events, so neither the engine nor the async runtime does the page's work,
//! and nothing the page or the log do is ever read back by the engine: a run's result is the same with them on
//! or off.

pub(crate) mod events;
pub(crate) mod page;
pub(crate) mod server;

use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::mpsc::{Receiver, RecvTimeoutError, Sender};
use std::thread::JoinHandle;
use std::time::Duration;

use serde_json::{Value, json};

use crate::console::errln;
use crate::output::RunDir;
use crate::output::front::FrontFile;
use crate::output::policy::PolicyFile;
use crate::service::{WorkerEvent, WorkerEventSink};
use gprl_engine::eval::Evaluator;
use gprl_engine::progress::{GenerationDetail, GenerationReport, Progress, RunStart, Written};

use events::EventLog;
use page::{PageState, Workers};
pub(crate) use server::{PageServer, Published, ServerError};

/// How often the web thread refreshes the workers' gauges and `archive.json`.
const TICK: Duration = Duration::from_secs(1);

/// The shortest time between two publications of the page: pages follow a run of fast generations at this rate,
/// and serialisation and network cost stay bounded whatever the run does.
const PUBLISH_EVERY: Duration = Duration::from_millis(250);

/// How a training call ended, for the log's last line and the page's status.
#[derive(Clone, Debug, PartialEq)]
pub enum RunEnd {
    /// Every output was written; the chosen policy and its test mean.
    Finished {
        /// The chosen policy's id.
        policy: u64,
        /// Its test mean.
        test_mean: f64,
    },
    /// Stopped after this generation (`None`: before the initial population was complete).
    Stopped(Option<u32>),
    /// The run failed with this error.
    Failed(String),
}

/// What the web thread is told.
enum Update {
    /// A session starts.
    Start(RunStart),
    /// A generation's detail (the front, the bandit).
    Detail(Box<GenerationDetail>),
    /// A generation's report.
    Generation(Box<GenerationReport>),
    /// A free-form message.
    Message(String),
    /// A checkpoint is on disk.
    Checkpoint(u32),
    /// A worker joined, left or was quarantined.
    Worker(WorkerEvent),
    /// Where the workers' gauges come from.
    Evaluator(Arc<dyn Evaluator>),
    /// The run ended.
    Ended(RunEnd),
    /// The view closes: the thread ends after this (senders held elsewhere, e.g. by the scheduler's sink, do not
    /// keep it alive).
    Close,
}

/// The live view of one run: the web thread, and the page server when one was asked for. Dropping it (or
/// [`Live::close`]) writes what is queued, tells open pages the run is over and stops the server.
pub struct Live {
    /// To the web thread.
    tx: Sender<Update>,
    /// The web thread.
    thread: Option<JoinHandle<()>>,
    /// The page server, if any.
    server: Option<PageServer>,
}

/// Where a [`Live`] writes and serves.
#[derive(Clone, Debug, Default)]
pub struct LiveOptions {
    /// The run directory: `events.jsonl` is appended there, `archive.json` and `front.json` are read from it.
    pub dir: Option<PathBuf>,
    /// Serve the page on this address.
    pub http: Option<SocketAddr>,
    /// The token a page request must present (required where `http` is not loopback).
    pub token: Option<String>,
    /// Also serve `/metrics` on the page's address.
    pub metrics: bool,
}

/// Why the live view did not start.
#[derive(Debug, thiserror::Error)]
pub enum LiveError {
    /// The page server did not start.
    #[error(transparent)]
    Server(#[from] ServerError),
    /// The web thread did not start.
    #[error("cannot start the web thread: {0}")]
    Thread(std::io::Error),
}

impl Live {
    /// Starts the web thread (and the server, with `opts.http`).
    pub fn start(opts: LiveOptions) -> Result<Live, LiveError> {
        let log = opts.dir.as_deref().map(EventLog::new);
        let (published, server) = match opts.http {
            Some(addr) => {
                let (publisher, server) = PageServer::start(addr, opts.token.clone(), opts.metrics)?;
                (Some(publisher), Some(server))
            }
            None => (None, None),
        };
        let (tx, rx) = std::sync::mpsc::channel();
        let dir = opts.dir.clone();
        let thread = std::thread::Builder::new()
            .name("gprl-web".into())
            .spawn(move || WebThread::new(log, published, dir).run(rx))
            .map_err(LiveError::Thread)?;
        Ok(Live {
            tx,
            thread: Some(thread),
            server,
        })
    }

    /// The address the page is served on, if it is.
    pub fn addr(&self) -> Option<SocketAddr> {
        self.server.as_ref().map(PageServer::addr)
    }

    /// A [`Progress`] that forwards every event to `inner` and to this live view.
    pub fn progress(&self, inner: Box<dyn Progress>) -> LiveProgress {
        LiveProgress {
            inner,
            tx: self.tx.clone(),
            detail: self.server.is_some(),
        }
    }

    /// The sink for the scheduler's worker events.
    pub fn worker_sink(&self) -> WorkerEventSink {
        let tx = std::sync::Mutex::new(self.tx.clone());
        WorkerEventSink(Arc::new(move |e| {
            let _ = tx.lock().unwrap_or_else(|e| e.into_inner()).send(Update::Worker(e));
        }))
    }

    /// Shows the workers of `evaluator` (refreshed once a second).
    pub fn set_evaluator(&self, evaluator: Arc<dyn Evaluator>) {
        if let Some(server) = &self.server {
            server.set_evaluator(evaluator.clone());
        }
        let _ = self.tx.send(Update::Evaluator(evaluator));
    }

    /// Records how the run ended.
    pub fn ended(&self, how: RunEnd) {
        let _ = self.tx.send(Update::Ended(how));
    }

    /// Writes what is queued, tells open pages the run is over (waiting up to 3 s for them to hear it) and stops
    /// the server.
    pub fn close(mut self) {
        self.shut();
    }

    /// The body of [`Live::close`] and `Drop`.
    fn shut(&mut self) {
        let _ = self.tx.send(Update::Close);
        if let Some(thread) = self.thread.take() {
            let _ = thread.join();
        }
        if let Some(server) = self.server.take() {
            server.shutdown(Duration::from_secs(3));
        }
    }
}

impl Drop for Live {
    fn drop(&mut self) {
        self.shut();
    }
}

/// A [`Progress`] that forwards to the terminal's reporter and to a [`Live`] view, without ever waiting for it.
pub struct LiveProgress {
    /// The line or bar reporter.
    inner: Box<dyn Progress>,
    /// To the web thread.
    tx: Sender<Update>,
    /// The page is served, so the engine's generation detail (the front's formulas) is worth its cost.
    detail: bool,
}

impl Progress for LiveProgress {
    fn start(&mut self, s: &RunStart) {
        self.inner.start(s);
        let _ = self.tx.send(Update::Start(s.clone()));
    }

    fn generation(&mut self, r: &GenerationReport) {
        // Sent first: whatever a reader of the progress line does next (e.g. kill a worker) is logged after it.
        let _ = self.tx.send(Update::Generation(Box::new(r.clone())));
        self.inner.generation(r);
    }

    fn message(&mut self, text: &str) {
        self.inner.message(text);
        let _ = self.tx.send(Update::Message(text.to_string()));
    }

    fn warning(&mut self, text: &str) {
        self.inner.warning(text);
        let _ = self.tx.send(Update::Message(text.to_string()));
    }

    fn finish(&mut self) {
        self.inner.finish();
    }

    fn wants_detail(&self) -> bool {
        self.detail || self.inner.wants_detail()
    }

    fn detail(&mut self, d: &GenerationDetail) {
        self.inner.detail(d);
        let _ = self.tx.send(Update::Detail(Box::new(d.clone())));
    }

    fn checkpoint_written(&mut self, generation: u32) -> Option<Written> {
        let inner = self.inner.checkpoint_written(generation);
        let tx = self.tx.clone();
        Some(Box::new(move || {
            if let Some(inner) = inner {
                inner();
            }
            let _ = tx.send(Update::Checkpoint(generation));
        }))
    }
}

/// The web thread's state.
struct WebThread {
    /// `events.jsonl`, if written.
    log: Option<EventLog>,
    /// Where the page's JSON goes, if served.
    published: Option<tokio::sync::watch::Sender<Published>>,
    /// The run directory.
    dir: Option<PathBuf>,
    /// The page.
    page: PageState,
    /// The latest generation's detail, until its report arrives.
    detail: Option<Box<GenerationDetail>>,
    /// The generation being evaluated (the events' `generation` for workers).
    current: Option<u32>,
    /// The last completed generation.
    done: Option<u32>,
    /// Where the workers' gauges come from.
    evaluator: Option<Arc<dyn Evaluator>>,
}

impl WebThread {
    /// A thread state writing `log` and publishing on `published`.
    fn new(
        log: Option<EventLog>,
        published: Option<tokio::sync::watch::Sender<Published>>,
        dir: Option<PathBuf>,
    ) -> Self {
        WebThread {
            log,
            published,
            dir,
            page: PageState {
                status: "starting".into(),
                ..PageState::default()
            },
            detail: None,
            current: None,
            done: None,
            evaluator: None,
        }
    }

    /// Handles updates until [`Update::Close`] (or until every sender is gone), refreshing the gauges every
    /// [`TICK`] and publishing at most every [`PUBLISH_EVERY`].
    fn run(mut self, rx: Receiver<Update>) {
        use std::time::Instant;
        self.publish();
        let mut next_tick = Instant::now() + TICK;
        let mut last_publish = Instant::now();
        // The page changed since it was last published.
        let mut dirty = false;
        loop {
            let due = if dirty {
                next_tick.min(last_publish + PUBLISH_EVERY)
            } else {
                next_tick
            };
            let mut closed = false;
            match rx.recv_timeout(due.saturating_duration_since(Instant::now())) {
                Ok(Update::Close) => closed = true,
                Ok(update) => {
                    dirty |= self.handle(update);
                    // Take a burst (e.g. many workers joining) at once.
                    while let Ok(update) = rx.try_recv() {
                        if let Update::Close = update {
                            closed = true;
                            break;
                        }
                        dirty |= self.handle(update);
                    }
                }
                Err(RecvTimeoutError::Timeout) => {}
                Err(RecvTimeoutError::Disconnected) => closed = true,
            }
            let now = Instant::now();
            if now >= next_tick {
                next_tick = now + TICK;
                dirty |= self.tick();
            }
            // At most one publication per PUBLISH_EVERY, however fast generations go; the end goes out at once.
            if dirty && (now >= last_publish + PUBLISH_EVERY || self.page.ended || closed) {
                self.publish();
                dirty = false;
                last_publish = now;
            }
            if closed {
                break;
            }
        }
        if !self.page.ended {
            // No end was recorded (e.g. an error before the engine started): the page must still stop listening.
            self.page.ended = true;
            self.publish();
        }
    }

    /// Appends an event to the log and the page.
    fn event(&mut self, name: &str, generation: Option<u32>, fields: Value) {
        let line = match &mut self.log {
            Some(log) => log.append(name, generation, fields),
            None => events::event_line(std::time::SystemTime::now(), name, generation, fields),
        };
        self.page.event(line);
    }

    /// Applies one update; whether the page changed.
    fn handle(&mut self, update: Update) -> bool {
        match update {
            Update::Start(s) => {
                self.current = Some(s.first_generation);
                if s.first_generation > 0
                    && let Some(dir) = &self.dir
                    && let Ok(ck) = crate::output::checkpoint::load(&RunDir::new(dir))
                {
                    self.page.earlier_history(&ck.history, s.planned_episodes);
                }
                self.page.start(&s);
                // A run that starts without a worker says at once that it waits for one.
                self.refresh_workers();
                self.event(
                    "run_started",
                    Some(s.first_generation),
                    json!({
                        "env": s.env,
                        "generations": s.generations,
                        "planned_episodes": s.planned_episodes,
                        "done_episodes": s.done_episodes,
                        "evaluator": s.evaluator,
                    }),
                );
            }
            Update::Detail(d) => {
                self.page.detail(&d);
                self.detail = Some(d);
            }
            Update::Generation(r) => {
                let detail = self.detail.take().filter(|d| d.generation == r.generation);
                self.page.generation(&r, detail.as_deref());
                self.done = Some(r.generation);
                self.current = Some(r.generation + 1);
                let mut fields = json!({
                    "episodes": r.episodes,
                    "planned_episodes": r.planned_episodes,
                    "best_mean": r.best_mean,
                    "best_complexity": r.best_complexity,
                    "front_size": r.front_size,
                    "episodes_per_second": r.episodes_per_second,
                    "generation_episodes_per_second": r.generation_episodes_per_second,
                });
                if let Some(d) = &detail {
                    fields["budget"] = json!(d.budget);
                    fields["population_mean"] = json!(d.population_mean);
                    fields["pick"] = json!(d.pick);
                }
                self.event("generation_done", Some(r.generation), fields);
            }
            Update::Message(text) => self.page.message(&text),
            Update::Checkpoint(g) => self.event("checkpoint_written", Some(g), Value::Null),
            Update::Worker(e) => {
                let g = self.current;
                // The terminal hears of the workers too (before, only the page and events.jsonl did).
                errln!("gprl: {}", worker_line(&e));
                match e {
                    WorkerEvent::Joined { name, id, kind, slots } => self.event(
                        "worker_joined",
                        g,
                        json!({"worker": name, "id": id, "kind": kind, "slots": slots}),
                    ),
                    WorkerEvent::Left {
                        name,
                        id,
                        why,
                        requeued,
                    } => self.event(
                        "worker_left",
                        g,
                        json!({"worker": name, "id": id, "why": why, "requeued": requeued}),
                    ),
                    WorkerEvent::Quarantined { name, id, why } => {
                        self.event("worker_quarantined", g, json!({"worker": name, "id": id, "why": why}))
                    }
                }
                self.refresh_workers();
            }
            Update::Evaluator(e) => {
                self.evaluator = Some(e);
                self.refresh_workers();
            }
            Update::Ended(how) => self.ended(how),
            // Handled by `run`.
            Update::Close => {}
        }
        true
    }

    /// The run ended: the last event, the final front, the status.
    fn ended(&mut self, how: RunEnd) {
        match how {
            RunEnd::Finished { policy, test_mean } => {
                if let Some(dir) = &self.dir
                    && let Ok(front) = crate::output::read_json::<FrontFile>(&dir.join("front.json"))
                {
                    let policy = crate::output::read_json::<PolicyFile>(&dir.join("policy.json")).ok();
                    self.page.final_front(&front, policy.as_ref());
                }
                self.page.status = "finished".into();
                self.event(
                    "run_finished",
                    self.done,
                    json!({"policy": policy, "test_mean": test_mean}),
                );
            }
            RunEnd::Stopped(g) => {
                self.page.status = "stopped".into();
                self.event("run_stopped", g, Value::Null);
            }
            RunEnd::Failed(error) => {
                self.page.status = "failed".into();
                if self.log.as_ref().is_some_and(EventLog::is_open) {
                    self.event("run_failed", self.done, json!({ "error": error }));
                } else {
                    // A run that failed before it started (a check, no worker) leaves its directory untouched.
                    let line = events::event_line(
                        std::time::SystemTime::now(),
                        "run_failed",
                        None,
                        json!({ "error": error }),
                    );
                    self.page.event(line);
                }
            }
        }
        self.tick();
        // The evaluator holds the cluster: let it end with the caller's last handle, not with this thread.
        self.evaluator = None;
        self.page.ended = true;
    }

    /// Refreshes the workers' gauges and the archive; whether anything changed.
    fn tick(&mut self) -> bool {
        let before = (
            self.page.workers.clone(),
            self.page.archive.clone(),
            self.page.status.clone(),
        );
        self.refresh_workers();
        if let Some(dir) = &self.dir {
            self.page.read_archive(dir);
        }
        before
            != (
                self.page.workers.clone(),
                self.page.archive.clone(),
                self.page.status.clone(),
            )
    }

    /// Reads the workers' gauges from the evaluator, if it has any, and with them whether the run waits for one.
    fn refresh_workers(&mut self) {
        if let Some(snapshot) = self.evaluator.as_ref().and_then(|e| e.workers()) {
            self.page.workers = Some(Workers::of(&snapshot));
            self.page.waiting_for_workers(snapshot.slots == 0);
        }
    }

    /// Serialises the page and hands it to the server.
    fn publish(&self) {
        if let Some(tx) = &self.published {
            publish(tx, &self.page);
        }
    }
}

/// One line for the terminal about a worker's arrival, departure or quarantine.
fn worker_line(e: &WorkerEvent) -> String {
    match e {
        WorkerEvent::Joined { name, id, kind, slots } => {
            format!(
                "worker {name} ({kind}, session {id}) joined with {slots} slot{}",
                if *slots == 1 { "" } else { "s" }
            )
        }
        WorkerEvent::Left {
            name,
            id,
            why,
            requeued,
        } => format!("worker {name} (session {id}) left: {why}; {requeued} lease(s) re-queued"),
        WorkerEvent::Quarantined { name, id, why } => {
            format!("worker {name} (session {id}) quarantined: {why}")
        }
    }
}

/// Hands `page` to every open page (serialised here, off the async runtime).
fn publish(tx: &tokio::sync::watch::Sender<Published>, page: &PageState) {
    let json = serde_json::to_string(page).unwrap_or_else(|e| format!("{{\"error\":\"{e}\"}}"));
    tx.send_replace(Published {
        json: Arc::from(json),
        ended: page.ended,
    });
}

/// Serves the page of the finished or interrupted run in `dir` on `addr` until `stop` resolves (`gprl show
/// DIR --http`); `on_ready` hears the bound address.
pub(crate) fn show(
    dir: &Path,
    addr: SocketAddr,
    token: Option<String>,
    on_ready: impl FnOnce(SocketAddr),
) -> Result<(), ShowError> {
    let page = PageState::from_dir(dir)?;
    let (tx, server) = PageServer::start(addr, token, false)?;
    publish(&tx, &page);
    on_ready(server.addr());
    server.wait_for_signal();
    drop(tx);
    server.shutdown(Duration::from_secs(1));
    Ok(())
}

/// Why `gprl show --http` could not serve.
#[derive(Debug, thiserror::Error)]
pub(crate) enum ShowError {
    /// The run directory cannot be read.
    #[error(transparent)]
    Page(#[from] page::PageError),
    /// The server did not start.
    #[error(transparent)]
    Server(#[from] ServerError),
}
