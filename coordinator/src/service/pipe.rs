//! Python simulation processes the coordinator starts itself (`gprl train --python-workers N`, and what
//! `gprl.train` uses for a Python environment): each is a local slot of the lease table whose episodes run in a
//! child `python -m gprl_py_worker.pipe`, fed over the child's stdin and stdout. Between the lease table and
//! the simulation there is then no gRPC, no port and no worker process: the Work stream's own messages cross a
//! pipe, converted by `convert.rs` like every other message of the wire.
//!
//! The protocol (`docs/python-worker.md`, "Pipe workers"): each message is a little-endian u32 length and that
//! many bytes of one `gprl.v1` protobuf message. The coordinator writes a `RunInfoResponse` (the run's
//! environments); the child answers with a `RegisterRequest` (their specs; where it can make none, only why);
//! then the coordinator writes `WorkResponse`s and the child `WorkRequest`s with the results of its finished
//! jobs (one at a time: see [`REFILL`]). Closing the child's stdin ends it.
//!
//! A slot is a session of kind [`WorkerKind::Local`]: trusted (its results are the coordinator's own), never
//! reaped for silence (an episode may take long) and never quarantined. It keeps [`DEPTH`] jobs in the pipe,
//! so the child finds its next job waiting when it finishes one. Two threads serve it: the reader hands each
//! result to the scheduler and leases the next job in the same call and writes it, so an episode wakes one
//! coordinator thread; the writer leases only what the reader could not (no job was queued), waiting for the
//! next batch. A child that dies is noticed at once (its
//! stdout ends): its leases are re-queued and it is started again if it had returned a result since it last
//! started; a child that fails [`FRUITLESS_STARTS`] times in a row without one is given up, and when every slot
//! has given up and no other worker can join ([`PipeOptions::alone`]), the run is interrupted with the child's
//! last words, not left waiting.

use std::collections::VecDeque;
use std::io::{BufRead, BufReader, Read, Write};
use std::process::{Child, ChildStdin, ChildStdout, Command, Stdio};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Condvar, Mutex, MutexGuard, mpsc};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use gprl_proto::v1;
use prost::Message;

use crate::console::errln;

use super::convert::{answer_to_work, key_to_wire, registration_from_wire, result_from_wire};
use super::scheduler::{PollAnswer, Scheduler, WorkerKind};
use super::status::ServiceError;

/// Jobs kept in a child's pipe: the one it runs and the next, so it never waits for the coordinator. No more:
/// a job in a pipe cannot move, so at the end of a batch (each of the bandit's rounds at `lag = 0`) every job
/// a child holds beyond the one it runs may keep another child idle. With two children, a depth of 4 left them
/// idle 3.5% of the time on Pendulum-v1 and 6.0% on InvertedDoublePendulum-v5; a depth of 2, 2.4% and 4.6%
/// (docs/results.md, "The Python package").
pub(crate) const DEPTH: usize = 2;
/// The room a writer waits for before it leases more jobs, and the results a child gathers into one message
/// (the child's `RESULTS_PER_MESSAGE`; the two must agree, or the writer waits for room that a held result
/// keeps). Pairs would halve the reader's wake-ups, but at [`DEPTH`] 2 a child would then run dry while its
/// next pair is on its way, and a wake-up costs less than the idle ends of the rounds that a deeper pipe
/// costs.
pub(crate) const REFILL: usize = 1;
/// Starts in a row without a single result after which a slot gives up.
pub(crate) const FRUITLESS_STARTS: usize = 2;
/// Largest message accepted from a child (the gRPC limit).
const MAX_MESSAGE_BYTES: usize = 64 * 1024 * 1024;
/// Lines of a child's stderr kept to say why it failed.
const TAIL_LINES: usize = 20;
/// How often a slot waiting on its child looks whether the run has ended.
const STOP_CHECK: Duration = Duration::from_millis(200);
/// How long a child may take to exit after its stdin closed before it is killed.
const EXIT_GRACE: Duration = Duration::from_secs(5);

/// How to start the Python simulation processes.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct PipeOptions {
    /// Processes to keep running (one slot each).
    pub procs: usize,
    /// The interpreter, e.g. `python3` or a virtual environment's `bin/python`.
    pub python: String,
    /// Arguments after `-m gprl_py_worker.pipe` (`--import M`, `--env-factory ID=FILE`, `--path DIRS`).
    pub args: Vec<String>,
    /// No other worker can join the run (no `--listen`): when every slot has given up, the run is interrupted.
    pub alone: bool,
}

/// How many slots have settled: registered their first child, or given up.
#[derive(Debug, Default)]
pub(crate) struct Settled {
    /// Slots settled so far.
    count: Mutex<usize>,
    /// Signalled at each change of `count`.
    changed: Condvar,
}

impl Settled {
    fn add(&self) {
        *self.count.lock().unwrap_or_else(|e| e.into_inner()) += 1;
        self.changed.notify_all();
    }

    /// Waits until `n` slots have settled or `timeout` passed; true when they have.
    pub(crate) fn wait(&self, n: usize, timeout: Duration) -> bool {
        let deadline = Instant::now() + timeout;
        let mut count = self.count.lock().unwrap_or_else(|e| e.into_inner());
        while *count < n {
            let now = Instant::now();
            if now >= deadline {
                return false;
            }
            count = self
                .changed
                .wait_timeout(count, deadline - now)
                .unwrap_or_else(|e| e.into_inner())
                .0;
        }
        true
    }
}

/// Starts one slot thread per process; each registers once its child has described the run's environments,
/// and exits when the scheduler finishes (or it gave up). `settled` counts the slots that registered or gave up.
pub(crate) fn spawn(
    scheduler: &Arc<Scheduler>,
    opts: &PipeOptions,
) -> Result<(Vec<JoinHandle<()>>, Arc<Settled>), ServiceError> {
    let opts = Arc::new(opts.clone());
    let given_up = Arc::new(AtomicUsize::new(0));
    let settled = Arc::new(Settled::default());
    let mut handles = Vec::with_capacity(opts.procs);
    for i in 0..opts.procs {
        let (scheduler, opts, given_up, settled) = (
            Arc::clone(scheduler),
            Arc::clone(&opts),
            Arc::clone(&given_up),
            Arc::clone(&settled),
        );
        let spawned = std::thread::Builder::new()
            .name(format!("gprl-python-{i}"))
            .spawn(move || slot(&scheduler, &opts, i, &given_up, &settled));
        match spawned {
            Ok(h) => handles.push(h),
            Err(e) => {
                return Err(ServiceError::InvalidArgument(format!(
                    "cannot start the thread of Python worker {i}: {e}"
                )));
            }
        }
    }
    Ok((handles, settled))
}

/// How one child's life ended.
enum Ended {
    /// The run is over (or interrupted): the child was told to exit.
    RunOver,
    /// The interpreter could not be started at all.
    NotStarted(String),
    /// The child cannot make the run's environments, or its registration was refused.
    Refused(String),
    /// The child died or refused the run, having returned `results` before.
    Failed {
        /// What happened, for the log.
        why: String,
        /// Results it returned.
        results: u64,
    },
}

/// One slot: starts its child again after a death that followed some work, gives up after
/// [`FRUITLESS_STARTS`] fruitless starts in a row.
fn slot(scheduler: &Arc<Scheduler>, opts: &PipeOptions, index: usize, given_up: &AtomicUsize, settled: &Settled) {
    let name = format!("python-{index}");
    let mut fruitless = 0;
    // Settled once, at its first registration or when it gives up.
    let mut unsettled = Some(settled);
    let mut registered = || {
        if let Some(s) = unsettled.take() {
            s.add();
        }
    };
    loop {
        let why = match life(scheduler, opts, &name, &mut registered) {
            Ended::RunOver => {
                registered();
                return;
            }
            Ended::Failed { why, results } => {
                fruitless = if results > 0 { 0 } else { fruitless + 1 };
                why
            }
            // Starting it again would fail the same way.
            Ended::NotStarted(why) | Ended::Refused(why) => {
                fruitless = FRUITLESS_STARTS;
                why
            }
        };
        if scheduler.is_stopping() {
            registered();
            return;
        }
        if fruitless < FRUITLESS_STARTS {
            tracing::warn!("Python worker {name} failed ({why}); starting it again");
            continue;
        }
        errln!("gprl: Python worker {name} gave up: {why}");
        if given_up.fetch_add(1, Ordering::SeqCst) + 1 == opts.procs && opts.alone {
            scheduler.interrupt(&format!(
                "every Python worker process failed (`{} -m gprl_py_worker.pipe`); the last: {why}",
                opts.python
            ));
        }
        registered();
        return;
    }
}

/// What the slot's writer (its own thread) and the reader of the child's results share, behind one lock
/// (taken before the stdin's where a thread holds both).
#[derive(Debug, Default)]
struct Flow {
    /// Jobs written to the child and not yet answered.
    in_flight: usize,
    /// The writer or the reader is leasing jobs and writing them: the other leases none meanwhile, so the
    /// messages reach the child in the order of their leases (a program's bytes go with its first lease).
    leasing: bool,
    /// The child's stdout ended (it died, or exited after the run).
    closed: bool,
    /// The writer is ending the child because the run is over: its end is expected, not a failure.
    ending: bool,
    /// Results the child returned.
    results: u64,
}

impl Flow {
    /// Room for [`REFILL`] jobs, what the writer waits for and the reader wakes it for (one rule for both).
    fn has_room(&self) -> bool {
        self.in_flight <= DEPTH - REFILL
    }
}

/// A slot's state, shared by its writer and its reader.
struct Slot {
    /// The flow.
    flow: Mutex<Flow>,
    /// Signalled when the writer may have work to do: room the reader could not fill, or the child's end.
    wake: Condvar,
    /// The child's stdin; the writer takes it out (closing it) when the run ends.
    stdin: Mutex<Option<ChildStdin>>,
}

type Shared = Arc<Slot>;

fn lock(shared: &Shared) -> MutexGuard<'_, Flow> {
    shared.flow.lock().unwrap_or_else(|e| e.into_inner())
}

/// The last lines of a child's stderr.
type Tail = Arc<Mutex<VecDeque<String>>>;

/// One child's life: start, describe, register, serve until the run ends or the child fails; then reaped.
fn life(scheduler: &Arc<Scheduler>, opts: &PipeOptions, name: &str, registered: &mut dyn FnMut()) -> Ended {
    let mut command = Command::new(&opts.python);
    command
        .args(["-m", "gprl_py_worker.pipe"])
        .args(&opts.args)
        .args(["--name", name])
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped());
    #[cfg(unix)]
    {
        // Its own process group: a Ctrl-C in the terminal reaches the coordinator, which checkpoints and then
        // ends its children; it must not kill them mid-batch.
        use std::os::unix::process::CommandExt;
        command.process_group(0);
    }
    let mut child = match command.spawn() {
        Ok(c) => c,
        Err(e) => return Ended::NotStarted(format!("cannot start `{}`: {e}", opts.python)),
    };
    let tail: Tail = Arc::new(Mutex::new(VecDeque::new()));
    let stderr_thread = child.stderr.take().map(|err| {
        let (tail, name) = (Arc::clone(&tail), name.to_string());
        std::thread::spawn(move || keep_stderr(err, &name, &tail))
    });
    let served = match (child.stdin.take(), child.stdout.take()) {
        (Some(stdin), Some(stdout)) => serve(scheduler, stdin, stdout, name, registered),
        _ => Served::failed("its pipes were not opened".into()),
    };
    // Its stdin is closed by now: a child that ends well exits at once; a failed one is killed outright.
    let grace = if served.outcome.is_ok() {
        EXIT_GRACE
    } else {
        Duration::ZERO
    };
    let status = reap(&mut child, grace);
    let read_end = served.reader.and_then(|r| r.join().ok()).flatten();
    if let Some(t) = stderr_thread {
        let _ = t.join();
    }
    let results = served.flow.as_ref().map_or(0, |f| lock(f).results);
    match served.outcome {
        Ok(()) => Ended::RunOver,
        Err(why) if served.refused => Ended::Refused(format!("{why}{}", last_words(&tail))),
        Err(why) => {
            // The reader saw the child go first when it died; its account is the better one.
            let why = read_end.unwrap_or(why);
            let status = status.map_or_else(String::new, |s| format!(" ({s})"));
            Ended::Failed {
                why: format!("{why}{status}{}", last_words(&tail)),
                results,
            }
        }
    }
}

/// What serving a child left: how it ended, the flow (results counted) and the reader thread to join once the
/// child is gone (it returns why the child's stdout ended, when that was not expected).
struct Served {
    /// `Ok` when the run ended; the failure otherwise.
    outcome: Result<(), String>,
    /// The child was refused (it cannot make the environments, or its spec conflicts): it would be again.
    refused: bool,
    /// The flow, once the child registered.
    flow: Option<Shared>,
    /// The reader of the child's results.
    reader: Option<JoinHandle<Option<String>>>,
}

impl Served {
    fn failed(why: String) -> Served {
        Served {
            outcome: Err(why),
            refused: false,
            flow: None,
            reader: None,
        }
    }
}

/// Describes the run to the child, registers its slot and writes it jobs while a reader thread returns its
/// results, until the run ends (its stdin is closed then, by dropping it) or the child fails.
fn serve(
    scheduler: &Arc<Scheduler>,
    mut stdin: ChildStdin,
    mut stdout: ChildStdout,
    name: &str,
    registered: &mut dyn FnMut(),
) -> Served {
    let run = v1::RunInfoResponse {
        envs: scheduler.run_envs().iter().map(key_to_wire).collect(),
        protocol_version: v1::ProtocolVersion::Current as i32,
    };
    if let Err(e) = write_message(&mut stdin, &run) {
        return Served::failed(format!("it did not take the run's environments: {e}"));
    }
    // The reader thread reads the child's registration, then (once registered) its results: the slot waits for
    // the registration with an eye on the run, so a child that hangs before registering (a user's module that
    // never returns) cannot hold the run's end. Dropping `session_tx` unregistered ends the reader.
    let (first_tx, first_rx) = mpsc::channel();
    let (session_tx, session_rx) = mpsc::channel::<(String, Shared)>();
    let reader = {
        let scheduler = Arc::clone(scheduler);
        std::thread::Builder::new()
            .name(format!("gprl-{name}-results"))
            .spawn(move || {
                let first = read_message::<v1::RegisterRequest>(&mut stdout);
                let described = matches!(first, Ok(Some(_)));
                if first_tx.send(first).is_err() || !described {
                    return None;
                }
                let (worker_id, flow) = session_rx.recv().ok()?;
                read_results(&scheduler, stdout, &worker_id, &flow)
            })
    };
    let reader = match reader {
        Ok(r) => r,
        Err(e) => return Served::failed(format!("cannot start its reader thread: {e}")),
    };
    let failed = |why: String| Served {
        reader: Some(reader),
        ..Served::failed(why)
    };
    let first = loop {
        match first_rx.recv_timeout(STOP_CHECK) {
            Ok(first) => break first,
            Err(mpsc::RecvTimeoutError::Timeout) if scheduler.is_stopping() => {
                // The run ended while this child was still starting: it is ended like a served one.
                return Served {
                    outcome: Ok(()),
                    ..failed(String::new())
                };
            }
            Err(mpsc::RecvTimeoutError::Timeout) => {}
            Err(mpsc::RecvTimeoutError::Disconnected) => return failed("its reader thread ended".into()),
        }
    };
    let request = match first {
        Ok(Some(r)) => r,
        Ok(None) => return failed("it exited before describing the run's environments".into()),
        Err(e) => return failed(e),
    };
    let mut registration = match registration_from_wire(&request) {
        Ok(r) => r,
        Err(e) => return failed(format!("its description was refused: {e}")),
    };
    // The coordinator's own child: one slot, trusted, named by its slot.
    registration.kind = WorkerKind::Local;
    registration.slots = 1;
    registration.name = name.to_string();
    registration.previous_id = None;
    registration.credential.clear();
    let unavailable: Vec<String> = registration
        .unavailable
        .iter()
        .map(|(id, e)| format!("{id}: {e}"))
        .collect();
    let worker_id = match scheduler.register(registration) {
        Ok(r) => r.worker_id,
        Err(e) => {
            let why = if unavailable.is_empty() {
                format!("its registration was refused: {e}")
            } else {
                format!("it cannot make {}", unavailable.join("; "))
            };
            return Served {
                refused: true,
                ..failed(why)
            };
        }
    };
    registered();
    let flow: Shared = Arc::new(Slot {
        flow: Mutex::new(Flow::default()),
        wake: Condvar::new(),
        stdin: Mutex::new(Some(stdin)),
    });
    if session_tx.send((worker_id.clone(), Arc::clone(&flow))).is_err() {
        scheduler.end_session(&worker_id, "its reader thread ended");
        return failed("its reader thread ended".into());
    }
    let outcome = write_jobs(scheduler, &worker_id, &flow);
    Served {
        outcome,
        flow: Some(flow),
        ..failed(String::new())
    }
}

/// The writer: leases jobs while the pipe has room that the reader left, waiting for queued work where there is
/// none, and writes them, until the run ends (`Ok`, after marking the child's end as expected and closing its
/// stdin) or the child stops taking or answering them.
fn write_jobs(scheduler: &Scheduler, worker_id: &str, flow: &Shared) -> Result<(), String> {
    let outcome = write_until_end(scheduler, worker_id, flow);
    // Closing the child's stdin ends it.
    flow.stdin.lock().unwrap_or_else(|e| e.into_inner()).take();
    outcome
}

fn write_until_end(scheduler: &Scheduler, worker_id: &str, flow: &Shared) -> Result<(), String> {
    loop {
        let want = {
            let mut f = lock(flow);
            // Waits for room for REFILL jobs that the reader is not filling: the child keeps at least
            // DEPTH - REFILL jobs meanwhile.
            while (!f.has_room() || f.leasing) && !f.closed {
                if scheduler.is_stopping() {
                    // The run ended with jobs still in the child (one that hangs in an episode, say): it is ended
                    // like one that answered them.
                    f.ending = true;
                    return Ok(());
                }
                f = flow
                    .wake
                    .wait_timeout(f, STOP_CHECK)
                    .unwrap_or_else(|e| e.into_inner())
                    .0;
            }
            if f.closed {
                return Err("its stdout ended".into());
            }
            f.leasing = true;
            DEPTH - f.in_flight
        };
        // Blocks until jobs are queued; the reader leases none meanwhile.
        let taken = scheduler.local_take(worker_id, want);
        let mut f = lock(flow);
        let Some(answer) = taken else {
            f.leasing = false;
            if f.closed {
                // The session ended because the child did (the reader ended it), not because the run did.
                return Err("its stdout ended".into());
            }
            f.ending = true;
            return Ok(());
        };
        f.in_flight += answer.jobs.len();
        if let Err(e) = write_leased(flow, f, answer) {
            scheduler.end_session(worker_id, "its Python process stopped taking jobs");
            return Err(format!("it stopped taking jobs: {e}"));
        }
    }
}

/// Ends a lease (`f` is the flow's guard, `leasing` set by the caller) by writing its jobs to the child. The
/// stdin lock is taken before `leasing` is cleared (the flow's lock, then stdin's, on both sides), so a lease
/// made after this one is written after it.
fn write_leased(flow: &Shared, mut f: MutexGuard<'_, Flow>, answer: PollAnswer) -> std::io::Result<()> {
    let mut stdin = flow.stdin.lock().unwrap_or_else(|e| e.into_inner());
    f.leasing = false;
    drop(f);
    match stdin.as_mut() {
        Some(pipe) => write_message(pipe, &answer_to_work(answer)),
        None => Err(std::io::Error::new(
            std::io::ErrorKind::BrokenPipe,
            "its stdin is closed",
        )),
    }
}

/// The reader: hands each result to the scheduler and, in the same call, leases jobs into the room the results
/// freed and writes them, so an episode costs the coordinator one thread's wake-up; where no job is queued it
/// wakes the writer, which waits for one. Until the child's stdout ends: an end the writer did not ask for ends
/// the session at once (its leases are re-queued) and is returned.
fn read_results(scheduler: &Scheduler, stdout: ChildStdout, worker_id: &str, flow: &Shared) -> Option<String> {
    // Buffered: a message's length and body come in one read, not two.
    let mut stdout = BufReader::new(stdout);
    loop {
        let why = match read_message::<v1::WorkRequest>(&mut stdout) {
            Ok(Some(message)) => {
                let n = message.results.len();
                let results = message.results.into_iter().map(result_from_wire).collect();
                let want = {
                    let mut f = lock(flow);
                    f.in_flight = f.in_flight.saturating_sub(n);
                    f.results += n as u64;
                    let room = DEPTH.saturating_sub(f.in_flight);
                    // `leasing` is set exactly when `want > 0`, and cleared below on the same condition.
                    if f.leasing || f.ending || room == 0 {
                        0
                    } else {
                        f.leasing = true;
                        room
                    }
                };
                // An error here is a session the run already ended; the child learns it when its stdin closes.
                let answer = scheduler.poll_once(worker_id, results, want, &[]).ok();
                let mut f = lock(flow);
                let got = answer.as_ref().map_or(0, |a| a.jobs.len());
                if want > 0 {
                    f.in_flight += got;
                }
                let wake = f.has_room() || answer.as_ref().is_some_and(|a| a.shutdown);
                match answer {
                    Some(a) if got > 0 => {
                        // A child that stopped reading is found out by this loop's next read (its stdout ends).
                        let _ = write_leased(flow, f, a);
                    }
                    _ => {
                        if want > 0 {
                            f.leasing = false;
                        }
                        drop(f);
                    }
                }
                if wake {
                    // Room left that the reader could not fill (no job queued) or the run's end: the writer's.
                    flow.wake.notify_all();
                }
                continue;
            }
            Ok(None) => "it exited".to_string(),
            Err(e) => e,
        };
        let mut f = lock(flow);
        f.closed = true;
        let expected = f.ending;
        drop(f);
        flow.wake.notify_all();
        if expected {
            return None;
        }
        scheduler.end_session(worker_id, &format!("its Python process ended: {why}"));
        return Some(why);
    }
}

/// Waits up to `grace` for the child to exit, then kills it; its status when it was not a success.
fn reap(child: &mut Child, grace: Duration) -> Option<String> {
    let deadline = Instant::now() + grace;
    loop {
        match child.try_wait() {
            Ok(Some(status)) if status.success() => return None,
            Ok(Some(status)) => return Some(status.to_string()),
            Ok(None) if Instant::now() < deadline => std::thread::sleep(Duration::from_millis(10)),
            Ok(None) | Err(_) => {
                let _ = child.kill();
                return child.wait().ok().filter(|s| !s.success()).map(|s| s.to_string());
            }
        }
    }
}

/// Logs each line of the child's stderr and keeps the last [`TAIL_LINES`].
fn keep_stderr(err: impl Read, name: &str, tail: &Tail) {
    for line in BufReader::new(err).split(b'\n') {
        let Ok(line) = line else { return };
        let line = String::from_utf8_lossy(&line).trim_end().to_string();
        tracing::info!(target: "gprl::python", "{name}: {line}");
        let mut t = tail.lock().unwrap_or_else(|e| e.into_inner());
        if t.len() == TAIL_LINES {
            t.pop_front();
        }
        t.push_back(line);
    }
}

/// The child's last stderr lines, on lines of their own after a colon; empty when it wrote none.
fn last_words(tail: &Tail) -> String {
    let t = tail.lock().unwrap_or_else(|e| e.into_inner());
    let lines: Vec<&str> = t.iter().map(String::as_str).filter(|l| !l.is_empty()).collect();
    if lines.is_empty() {
        return String::new();
    }
    format!("; its last words:\n  {}", lines.join("\n  "))
}

/// Writes one message with its length.
fn write_message(out: &mut impl Write, message: &impl Message) -> std::io::Result<()> {
    let len = u32::try_from(message.encoded_len())
        .map_err(|_| std::io::Error::new(std::io::ErrorKind::InvalidInput, "message over 4 GiB"))?;
    let mut buf = Vec::with_capacity(4 + len as usize);
    buf.extend_from_slice(&len.to_le_bytes());
    message
        .encode(&mut buf)
        .map_err(|e| std::io::Error::new(std::io::ErrorKind::InvalidInput, e))?;
    out.write_all(&buf)?;
    out.flush()
}

/// Reads one message; `Ok(None)` at the end of the stream between messages, `Err` (saying what was wrong) for
/// a stream that ends inside one, a length over [`MAX_MESSAGE_BYTES`] or bytes that do not decode.
fn read_message<M: Message + Default>(input: &mut impl Read) -> Result<Option<M>, String> {
    let mut head = [0u8; 4];
    let mut got = 0;
    while got < head.len() {
        match input.read(&mut head[got..]) {
            Ok(0) if got == 0 => return Ok(None),
            Ok(0) => return Err(format!("its output ended inside a message's length ({got} of 4 bytes)")),
            Ok(n) => got += n,
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
            Err(e) => return Err(format!("reading its output: {e}")),
        }
    }
    let len = u32::from_le_bytes(head) as usize;
    if len > MAX_MESSAGE_BYTES {
        return Err(format!(
            "it sent a message of {len} bytes, more than the {MAX_MESSAGE_BYTES} allowed (is something else writing to its stdout?)"
        ));
    }
    let mut body = vec![0u8; len];
    input
        .read_exact(&mut body)
        .map_err(|e| format!("its output ended inside a message of {len} bytes: {e}"))?;
    M::decode(body.as_slice())
        .map(Some)
        .map_err(|e| format!("it sent a message that does not decode: {e}"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn messages_round_trip_and_bad_streams_are_named() {
        let message = v1::WorkRequest {
            worker_id: "w".into(),
            credit: 3,
            ..Default::default()
        };
        let mut buf = Vec::new();
        write_message(&mut buf, &message).unwrap();
        write_message(&mut buf, &message).unwrap();
        let mut input = buf.as_slice();
        assert_eq!(
            read_message::<v1::WorkRequest>(&mut input).unwrap(),
            Some(message.clone())
        );
        assert_eq!(read_message::<v1::WorkRequest>(&mut input).unwrap(), Some(message));
        assert_eq!(read_message::<v1::WorkRequest>(&mut input).unwrap(), None);
        let cut = &buf[..buf.len() / 2 - 1];
        let mut input = &cut[cut.len() - 2..];
        assert!(
            read_message::<v1::WorkRequest>(&mut input)
                .unwrap_err()
                .contains("inside a message's length")
        );
        let mut input = &buf[..buf.len() / 2 - 1];
        assert!(
            read_message::<v1::WorkRequest>(&mut input)
                .unwrap_err()
                .contains("ended inside a message")
        );
        let huge = (MAX_MESSAGE_BYTES as u32 + 1).to_le_bytes();
        assert!(
            read_message::<v1::WorkRequest>(&mut huge.as_slice())
                .unwrap_err()
                .contains("more than")
        );
        let mut garbage: &[u8] = &[2, 0, 0, 0, 0xff, 0xff];
        assert!(
            read_message::<v1::WorkRequest>(&mut garbage)
                .unwrap_err()
                .contains("does not decode")
        );
    }
}
