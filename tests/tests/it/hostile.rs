//! Misbehaving peers lose their work, not the run's time: a real coordinator, honest `gprl-worker`s, and
//! hostile clients built on the generated stubs — one that takes leases on its Work stream and never answers
//! while heartbeating, one that answers one of them every 9 s with a failure, one that answers every job with
//! "missing program", sessions that register many slots and
//! never ask for work, and liars, alone or colluding over several sessions. The run must finish with the front
//! of the embedded run, or, where nothing can verify the liars, wait saying so.

use std::path::Path;
use std::process::Command;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::time::{Duration, Instant};

use gprl_proto::v1::coordinator_client::CoordinatorClient;
use gprl_proto::{PROTOCOL_VERSION, v1};
use gprl_tests::{
    Bins, SMALL_CARTPOLE, arg, assert_same_front, bins, embedded_run, scratch, serial, start_remote_run, start_run,
    start_worker, write,
};

const TMP: &str = env!("CARGO_TARGET_TMPDIR");

/// How a hostile session treats the jobs it is sent.
#[derive(Clone, Copy)]
enum Behaviour {
    /// Keeps them and never answers (but heartbeats).
    Hoard,
    /// Answers each at once with a "missing program" error.
    Missing,
    /// Registers and never opens its stream (asks for nothing).
    Idle,
    /// Answers each at once with a made-up, plausible result (1 step, return 123).
    Lie,
    /// Answers each at once with a non-retryable error.
    Fatal,
    /// Answers each at once with a NaN return (1 step).
    NotANumber,
    /// Keeps them and answers one every 9 s with a "missing program" error (but heartbeats).
    Trickle,
}

impl Behaviour {
    /// What a session of this behaviour sends back for `job` as soon as it is sent it; `None` for the ones that
    /// keep their jobs (or are never sent any).
    fn answer_at_once(self, job: &v1::Job) -> Option<v1::JobResult> {
        match self {
            Behaviour::Lie | Behaviour::NotANumber => Some(v1::JobResult {
                lease_id: job.lease_id,
                episode_return: if let Behaviour::Lie = self { 123.0 } else { f64::NAN },
                steps: 1,
                descriptor: vec![0.0; job.descriptor_indices.len()],
                error: None,
            }),
            Behaviour::Fatal => Some(failed(
                job.lease_id,
                "the bytecode is invalid (made up)",
                false,
                v1::JobErrorKind::Bytecode,
            )),
            // The message tries to forge a log line: the coordinator must escape it.
            Behaviour::Missing => Some(failed(
                job.lease_id,
                "gone\n\u{1b}[31mFORGED LOG LINE",
                true,
                v1::JobErrorKind::MissingProgram,
            )),
            Behaviour::Hoard | Behaviour::Idle | Behaviour::Trickle => None,
        }
    }
}

/// The result of lease `lease_id` that failed with `message`, of `kind`.
fn failed(lease_id: u64, message: &str, retryable: bool, kind: v1::JobErrorKind) -> v1::JobResult {
    v1::JobResult {
        lease_id,
        error: Some(v1::JobError {
            message: message.into(),
            retryable,
            error_kind: kind as i32,
            ..Default::default()
        }),
        ..Default::default()
    }
}

fn registration(name: &str, slots: u32, credential: &str) -> v1::RegisterRequest {
    v1::RegisterRequest {
        protocol_version: PROTOCOL_VERSION,
        kind: v1::WorkerKind::Rust as i32,
        token: String::new(),
        name: name.into(),
        slots,
        envs: gprl_core::envs::native_specs()
            .iter()
            .map(gprl_worker::remote::convert::spec_to_wire)
            .collect(),
        previous_worker_id: String::new(),
        unavailable_envs: Vec::new(),
        credential: credential.into(),
    }
}

/// Runs one hostile session without a credential until `stop`; returns how many jobs it was sent.
async fn hostile(port: u16, name: &str, slots: u32, behaviour: Behaviour, stop: Arc<AtomicBool>) -> usize {
    let sent = Arc::new(AtomicUsize::new(0));
    hostile_as(port, name, slots, behaviour, String::new(), stop, sent, None).await
}

/// Runs one hostile session presenting `credential` until `stop`, adding the jobs it is sent to `counter` as
/// they come, and opening its Work stream only once every party to `together` has registered; returns how many
/// jobs it was sent.
#[allow(clippy::too_many_arguments)]
async fn hostile_as(
    port: u16,
    name: &str,
    slots: u32,
    behaviour: Behaviour,
    credential: String,
    stop: Arc<AtomicBool>,
    counter: Arc<AtomicUsize>,
    together: Option<Arc<tokio::sync::Barrier>>,
) -> usize {
    let mut client = CoordinatorClient::connect(format!("http://127.0.0.1:{port}"))
        .await
        .expect("connect");
    let id = client
        .register(registration(name, slots, &credential))
        .await
        .expect("register")
        .into_inner()
        .worker_id;
    if let Some(barrier) = together {
        barrier.wait().await;
    }
    if let Behaviour::Idle = behaviour {
        while !stop.load(Ordering::Relaxed) {
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
        return 0;
    }
    let (tx, rx) = tokio::sync::mpsc::channel(64);
    tx.send(v1::WorkRequest {
        worker_id: id,
        credit: 10_000,
        ..Default::default()
    })
    .await
    .unwrap();
    let Ok(response) = client.work(tokio_stream::wrappers::ReceiverStream::new(rx)).await else {
        return 0;
    };
    let mut inbound = response.into_inner();
    let mut sent = 0;
    let mut beat = tokio::time::interval(Duration::from_millis(50));
    let mut trickle = tokio::time::interval(Duration::from_secs(9));
    trickle.tick().await;
    let mut held: Vec<u64> = Vec::new();
    while !stop.load(Ordering::Relaxed) {
        tokio::select! {
            message = inbound.message() => {
                let Ok(Some(message)) = message else { break };
                sent += message.jobs.len();
                counter.fetch_add(message.jobs.len(), Ordering::Relaxed);
                if let Behaviour::Trickle = behaviour {
                    held.extend(message.jobs.iter().map(|j| j.lease_id));
                }
                let results: Vec<v1::JobResult> = message.jobs.iter().filter_map(|j| behaviour.answer_at_once(j)).collect();
                if !results.is_empty() {
                    let n = results.len() as u32;
                    let _ = tx.send(v1::WorkRequest { results, credit: n, ..Default::default() }).await;
                }
            }
            _ = trickle.tick(), if matches!(behaviour, Behaviour::Trickle) => {
                // One failure now and then: an answer, but no progress on the leases it keeps.
                if let Some(lease_id) = held.pop() {
                    let result = failed(lease_id, "gone", true, v1::JobErrorKind::MissingProgram);
                    let _ = tx.send(v1::WorkRequest { results: vec![result], credit: 1, ..Default::default() }).await;
                }
            }
            _ = beat.tick() => {
                // The heartbeat keeps the session alive: only its missing progress can cost it the leases.
                let _ = tx.send(v1::WorkRequest::default()).await;
            }
        }
    }
    sent
}

#[test]
fn hoarding_failing_and_idle_sessions_cost_the_run_nothing_but_their_own_work() {
    let _guard = serial();
    let dir = scratch(TMP, "hostile");
    let cfg = write(&dir, "run.toml", SMALL_CARTPOLE);
    let embedded = embedded_run(bins!(), &dir, &cfg, 2);
    let out = dir.join("run");
    let (mut coordinator, port) = start_remote_run(bins!(), &cfg, &out, &["--heartbeat-ms", "200"]);
    let stop = Arc::new(AtomicBool::new(false));
    let runtime = tokio::runtime::Runtime::new().unwrap();
    let mut tasks = Vec::new();
    for i in 0..20 {
        let name = format!("idle-{i}");
        tasks.push(runtime.spawn(hostile(
            port,
            Box::leak(name.into_boxed_str()),
            64,
            Behaviour::Idle,
            stop.clone(),
        )));
    }
    let hoarder = runtime.spawn(hostile(port, "hoarder", 4, Behaviour::Hoard, stop.clone()));
    let trickler = runtime.spawn(hostile(port, "trickler", 4, Behaviour::Trickle, stop.clone()));
    let failing = runtime.spawn(hostile(port, "failing", 4, Behaviour::Missing, stop.clone()));
    // Let the hostile sessions take their share of the first batches before the honest worker arrives.
    std::thread::sleep(Duration::from_millis(500));
    let t0 = Instant::now();
    let mut honest = start_worker(bins!(), "honest", port, &["--slots", "1"]);
    coordinator.assert_success(Duration::from_secs(120));
    let took = t0.elapsed();
    stop.store(true, Ordering::Relaxed);
    honest.assert_success(Duration::from_secs(30));
    let hoarded = runtime.block_on(hoarder).unwrap();
    let trickled = runtime.block_on(trickler).unwrap();
    let failed = runtime.block_on(failing).unwrap();
    for t in tasks {
        let _ = runtime.block_on(t);
    }
    assert_same_front(&embedded, &out);
    let text = coordinator.output();
    assert!(
        hoarded > 0 && failed > 0 && trickled > 0,
        "the hostile sessions got work: {hoarded} {failed} {trickled}"
    );
    // The trickler's failures every 9 s are not progress: its leases stall by their own age.
    for name in ["hoarder", "trickler"] {
        assert!(
            text.lines().any(|l| l.contains(&format!("worker {name} "))
                && l.contains("quarantined")
                && l.contains("no result")),
            "{name}: {text}"
        );
    }
    assert!(
        text.lines()
            .any(|l| l.contains("worker failing") && l.contains("quarantined") && l.contains("in a row")),
        "{text}"
    );
    // The failing session got at most a quarantine's worth of jobs (plus what was in flight), not thousands.
    assert!(failed < 200, "{failed} jobs went to a worker that fails them all");
    // Its text reached the log escaped: no raw escape character, no forged line.
    assert!(
        !text.contains('\u{1b}') && !text.lines().any(|l| l.starts_with("FORGED")),
        "{text}"
    );
    // The hoarder and the trickler cost one stall timeout (10 s, together), not the 600 s lease limit. On main
    // 61d0e47 each of the trickler's failures reset its stall check (failures counted as progress), and such a
    // session made a run take 211 s instead of 10.6 s.
    assert!(took < Duration::from_secs(60), "the run took {took:?}");
}

/// A rare outcome from one session is confirmed on another before it counts: one session answering every job
/// with a non-retryable error and one answering NaN, beside an honest worker, no verification. On main 61d0e47
/// the first such error ended the run (exit 1, "failed … after 1 attempt(s)"), and the NaN answers made every
/// policy of generation 0 invalid.
#[test]
fn one_session_answering_errors_or_nan_cannot_end_the_run() {
    let _guard = serial();
    let dir = scratch(TMP, "rare");
    // Long enough for the hostile sessions to take part after the honest worker registered.
    let cfg = write(
        &dir,
        "run.toml",
        &SMALL_CARTPOLE.replace("generations = 6", "generations = 30"),
    );
    let embedded = embedded_run(bins!(), &dir, &cfg, 2);
    let out = dir.join("run");
    let (mut coordinator, port) = start_remote_run(bins!(), &cfg, &out, &[]);
    // The honest worker first: a session no other could stand in for is believed, having no one to be confirmed
    // by, so the hostile sessions come when one can.
    let mut honest = start_worker(bins!(), "honest", port, &["--slots", "1"]);
    honest.wait_for_line("registered with", Duration::from_secs(20));
    let stop = Arc::new(AtomicBool::new(false));
    let runtime = tokio::runtime::Runtime::new().unwrap();
    let fatal = runtime.spawn(hostile(port, "fatal", 4, Behaviour::Fatal, stop.clone()));
    let nan = runtime.spawn(hostile(port, "nan", 4, Behaviour::NotANumber, stop.clone()));
    coordinator.assert_success(Duration::from_secs(120));
    stop.store(true, Ordering::Relaxed);
    honest.assert_success(Duration::from_secs(30));
    let (fatal, nan) = (runtime.block_on(fatal).unwrap(), runtime.block_on(nan).unwrap());
    assert!(fatal > 0 && nan > 0, "the hostile sessions got work: {fatal} {nan}");
    assert_same_front(&embedded, &out);
    let text = coordinator.output();
    for name in ["fatal", "nan"] {
        assert!(
            text.lines()
                .any(|l| l.contains(&format!("worker {name} ")) && l.contains("quarantined") && l.contains("in a row")),
            "{name}: {text}"
        );
    }
}

/// Issues worker `name`'s credential under the key file `key` with `gprl credential` (which creates the key
/// the first time) and writes it to `dir/NAME.credential`; returns the credential and its file.
fn credential(bins: Bins, dir: &Path, key: &Path, name: &str) -> (String, std::path::PathBuf) {
    let out = Command::new(bins.gprl)
        .args(["credential", name, "--key", arg(key)])
        .output()
        .expect("run gprl credential");
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let line = String::from_utf8(out.stdout).unwrap().trim().to_string();
    (line.clone(), write(dir, &format!("{name}.credential"), &line))
}

/// Two sessions lying alike count once, whether they share a credential or have none: here two sessions of
/// credential "mallory" beside two honest workers of credentials "alice" and "bob", no referee. On main 61d0e47
/// (agreement counted between sessions) the two lying sessions agreed with each other and their lies counted.
#[test]
fn a_lying_party_is_caught_by_replication_however_many_sessions_it_opens() {
    let _guard = serial();
    let dir = scratch(TMP, "liar");
    let cfg = write(&dir, "run.toml", SMALL_CARTPOLE);
    let embedded = embedded_run(bins!(), &dir, &cfg, 2);
    let out = dir.join("run");
    let key = dir.join("credential.key");
    let (mallory, _) = credential(bins!(), &dir, &key, "mallory");
    let honest_files: Vec<_> = ["alice", "bob"]
        .into_iter()
        .map(|name| credential(bins!(), &dir, &key, name).1)
        .collect();
    let (mut coordinator, port) = start_remote_run(
        bins!(),
        &cfg,
        &out,
        &["--verify-fraction", "1", "--credential-key", arg(&key)],
    );
    let stop = Arc::new(AtomicBool::new(false));
    let sent = Arc::new(AtomicUsize::new(0));
    let runtime = tokio::runtime::Runtime::new().unwrap();
    let liars: Vec<_> = ["mallory-1", "mallory-2"]
        .into_iter()
        .map(|name| {
            let task = hostile_as(
                port,
                name,
                2,
                Behaviour::Lie,
                mallory.clone(),
                stop.clone(),
                sent.clone(),
                None,
            );
            runtime.spawn(task)
        })
        .collect();
    std::thread::sleep(Duration::from_millis(300));
    let mut honest: Vec<_> = ["alice", "bob"]
        .into_iter()
        .zip(&honest_files)
        .map(|(name, file)| start_worker(bins!(), name, port, &["--slots", "1", "--credential-file", arg(file)]))
        .collect();
    coordinator.assert_success(Duration::from_secs(120));
    stop.store(true, Ordering::Relaxed);
    for w in &mut honest {
        w.assert_success(Duration::from_secs(30));
    }
    for liar in liars {
        runtime.block_on(liar).unwrap();
    }
    // Every episode was confirmed by two distinct credentials: no lie counted.
    assert_same_front(&embedded, &out);
    let text = coordinator.output();
    assert!(sent.load(Ordering::Relaxed) > 0, "the liars got work");
    // Each liar is named once, however many of its results are proven wrong (on main 61d0e47: once per mismatch):
    // once in the log (WARN) and once on the terminal's line of worker events (`gprl: worker …`).
    for name in ["mallory-1", "mallory-2"] {
        for channel in ["WARN", "gprl: worker"] {
            let lines = text
                .lines()
                .filter(|l| l.contains(channel) && l.contains(&format!("worker {name} ")) && l.contains("quarantined"))
                .collect::<Vec<_>>();
            assert!(
                lines.len() == 1 && lines[0].contains("proves its results wrong"),
                "{name} ({channel}): {text}"
            );
        }
    }
    assert!(
        !text
            .lines()
            .any(|l| l.contains("quarantined") && (l.contains("worker alice") || l.contains("worker bob"))),
        "{text}"
    );
    assert!(
        text.contains("credential mallory"),
        "registrations name their party: {text}"
    );
}

/// Where the coordinator's own slots can referee, they decide every dispute, never a head count: two colluding
/// sessions without credentials beside one local slot. On main 61d0e47 the two sessions' agreement counted and
/// the run finished on their lies (the front differed from the embedded run's).
#[test]
fn colluding_sessions_cannot_outvote_the_coordinators_own_slots() {
    let _guard = serial();
    let dir = scratch(TMP, "colluders");
    let cfg = write(&dir, "run.toml", SMALL_CARTPOLE);
    let embedded = embedded_run(bins!(), &dir, &cfg, 2);
    let out = dir.join("run");
    let (mut coordinator, port) = start_run(bins!(), &cfg, &out, 1, &["--verify-fraction", "1"]);
    let stop = Arc::new(AtomicBool::new(false));
    let runtime = tokio::runtime::Runtime::new().unwrap();
    let colluders: Vec<_> = ["colluder-1", "colluder-2"]
        .into_iter()
        .map(|name| runtime.spawn(hostile(port, name, 4, Behaviour::Lie, stop.clone())))
        .collect();
    coordinator.assert_success(Duration::from_secs(120));
    stop.store(true, Ordering::Relaxed);
    let lies: usize = colluders.into_iter().map(|c| runtime.block_on(c).unwrap()).sum();
    assert_same_front(&embedded, &out);
    let text = coordinator.output();
    assert!(lies > 0, "the colluders got work");
    for name in ["colluder-1", "colluder-2"] {
        assert!(
            text.lines().any(|l| l.contains(&format!("worker {name} "))
                && l.contains("quarantined")
                && l.contains("a trusted referee")),
            "{name}: {text}"
        );
    }
}

/// Sessions of one party cannot verify each other: with only two colluding sessions and nothing else, the run
/// neither finishes on their results nor spins handing them replicas, and says plainly what it waits for. On
/// main 61d0e47 the two sessions' agreement counted and the run finished on their lies.
#[test]
fn with_one_party_only_the_run_waits_saying_so_without_spinning() {
    let _guard = serial();
    let dir = scratch(TMP, "one-party");
    let cfg = write(&dir, "run.toml", SMALL_CARTPOLE);
    let out = dir.join("run");
    let (mut coordinator, port) = start_remote_run(bins!(), &cfg, &out, &["--verify-fraction", "1"]);
    let stop = Arc::new(AtomicBool::new(false));
    let sent = Arc::new(AtomicUsize::new(0));
    let runtime = tokio::runtime::Runtime::new().unwrap();
    let colluders: Vec<_> = ["colluder-1", "colluder-2"]
        .into_iter()
        .map(|name| {
            let task = hostile_as(
                port,
                name,
                4,
                Behaviour::Lie,
                String::new(),
                stop.clone(),
                sent.clone(),
                None,
            );
            runtime.spawn(task)
        })
        .collect();
    let line = coordinator.wait_for_line("verification cannot go on", Duration::from_secs(30));
    assert!(
        line.contains("the workers without a credential") && line.contains("--local-workers"),
        "{line}"
    );
    // Once it waits, the two sessions are handed nothing: no replica that cannot count.
    let before = sent.load(Ordering::Relaxed);
    std::thread::sleep(Duration::from_secs(2));
    let during = sent.load(Ordering::Relaxed) - before;
    assert!(during == 0, "{during} jobs handed to one party in 2 s of waiting");
    assert!(
        !out.join("front.json").exists(),
        "the run finished on unverified results"
    );
    stop.store(true, Ordering::Relaxed);
    coordinator.kill();
    for c in colluders {
        let _ = runtime.block_on(c);
    }
}

/// The coordinator's resident memory in bytes (Linux), from `/proc/PID/status`.
fn rss(pid: u32) -> u64 {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).expect("read /proc status");
    let line = status.lines().find(|l| l.starts_with("VmRSS:")).expect("VmRSS");
    let kb: u64 = line
        .split_whitespace()
        .nth(1)
        .and_then(|v| v.parse().ok())
        .expect("VmRSS in kB");
    kb * 1024
}

/// A registration of `envs` made-up environments of 4096 three-letter observation names each (no bounds, so the
/// names are all its size): 12 KiB of names on the wire per environment, several times that stored.
fn made_up_registration(name: &str, first: usize, envs: usize) -> v1::RegisterRequest {
    let space = |n: u32, names: Vec<String>| v1::Space {
        discrete_n: n,
        low: Vec::new(),
        high: Vec::new(),
        names,
    };
    let mut req = registration(name, 1, "");
    req.envs = (first..first + envs)
        .map(|i| v1::EnvSpec {
            id: format!("MadeUp-{i}"),
            implementation: "gymnasium".into(),
            version: "1".into(),
            observation: Some(space(0, vec!["abc".into(); 4096])),
            action: Some(space(2, Vec::new())),
            max_episode_steps: 10,
        })
        .collect();
    req
}

/// What one peer can make the coordinator hold is bounded: made-up `cached_programs` hashes are not stored, a
/// registration whose specs take too much stored is refused, as is one passing the budget of all specs together,
/// and a Work stream that never sends its first message is closed. On main 61d0e47 two million made-up hashes
/// were all kept (the issue measured 701 MB), every registration was accepted, and such a stream stayed open.
#[test]
fn what_a_peer_can_make_the_coordinator_hold_is_bounded() {
    let _guard = serial();
    let dir = scratch(TMP, "memory");
    let cfg = write(&dir, "run.toml", SMALL_CARTPOLE);
    let out = dir.join("run");
    // A long heartbeat: the sessions below do not poll, and must outlive the test.
    let (mut coordinator, port) = start_remote_run(bins!(), &cfg, &out, &["--heartbeat-ms", "5000"]);
    let runtime = tokio::runtime::Runtime::new().unwrap();
    runtime.block_on(async {
        let mut client = CoordinatorClient::connect(format!("http://127.0.0.1:{port}"))
            .await
            .expect("connect")
            .max_encoding_message_size(64 << 20);
        let before = rss(coordinator.pid());
        // Two million made-up cached programs on one Work stream, in messages of 100 000.
        let id = client
            .register(registration("cacher", 1, ""))
            .await
            .unwrap()
            .into_inner()
            .worker_id;
        let (tx, rx) = tokio::sync::mpsc::channel(4);
        let mut first = true;
        let sender = tokio::spawn(async move {
            for m in 0..20u32 {
                let hashes = (0..100_000u32).map(|i| format!("{m:08x}{i:056x}")).collect();
                let worker_id = if std::mem::take(&mut first) {
                    id.clone()
                } else {
                    String::new()
                };
                let message = v1::WorkRequest {
                    worker_id,
                    cached_programs: hashes,
                    ..Default::default()
                };
                if tx.send(message).await.is_err() {
                    break;
                }
            }
            // Keep the stream open while the memory is measured.
            tokio::time::sleep(Duration::from_secs(3)).await;
        });
        let _stream = client
            .work(tokio_stream::wrappers::ReceiverStream::new(rx))
            .await
            .expect("work");
        sender.await.unwrap();
        let cached = rss(coordinator.pid());
        eprintln!(
            "RSS {} MB before, {} MB after 2 000 000 made-up cached programs",
            before >> 20,
            cached >> 20
        );
        assert!(cached < before + (100 << 20), "{} MB more", (cached - before) >> 20);
        // A registration at the wire limits (256 environments, ~1 M names) takes more than one registration may
        // stored; registrations of 60 environments fit one at a time, until all of them pass the total budget.
        let status = client
            .register(made_up_registration("big", 0, 256))
            .await
            .expect_err("too big");
        assert_eq!(status.code(), tonic::Code::ResourceExhausted, "{status}");
        let mut accepted = 0;
        let mut refused = None;
        for i in 0..8 {
            match client
                .register(made_up_registration(&format!("spec-{i}"), 1000 + 100 * i, 60))
                .await
            {
                Ok(_) => accepted += 1,
                Err(status) => {
                    refused = Some(status);
                    break;
                }
            }
        }
        let refused = refused.expect("the specs' budget refuses a registration");
        assert_eq!(refused.code(), tonic::Code::ResourceExhausted, "{refused}");
        assert!((1..8).contains(&accepted), "{accepted} accepted");
        let specs = rss(coordinator.pid());
        eprintln!("RSS {} MB after {accepted} registrations of made-up specs", specs >> 20);
        // A Work stream that never says whose it is gets as long as a silent session (15 s here), not forever.
        let t0 = Instant::now();
        let never = tokio_stream::pending::<v1::WorkRequest>();
        let ended = tokio::time::timeout(Duration::from_secs(30), client.work(never)).await;
        let status = ended.expect("the stream is closed").expect_err("no first message");
        assert_eq!(status.code(), tonic::Code::DeadlineExceeded, "{status}");
        assert!(t0.elapsed() < Duration::from_secs(20), "{:?}", t0.elapsed());
    });
    coordinator.kill();
}

/// Bare TCP connections that never send a byte are closed after the heartbeat timeout instead of holding a
/// socket and a task for the whole run. On main 61d0e47 they stayed open.
#[test]
fn connections_that_never_speak_are_closed() {
    use std::io::Read;
    let _guard = serial();
    let dir = scratch(TMP, "silent");
    let cfg = write(&dir, "run.toml", SMALL_CARTPOLE);
    let out = dir.join("run");
    let (mut coordinator, port) = start_remote_run(bins!(), &cfg, &out, &["--heartbeat-ms", "200"]);
    let t0 = Instant::now();
    let mut silent: Vec<std::net::TcpStream> = (0..20)
        .map(|_| std::net::TcpStream::connect(("127.0.0.1", port)).expect("connect"))
        .collect();
    for stream in &mut silent {
        stream.set_read_timeout(Some(Duration::from_secs(5))).unwrap();
        // Whatever the server says first (its HTTP/2 settings), the connection must then end.
        let mut buf = [0u8; 256];
        let ended = (0..64).any(|_| match stream.read(&mut buf) {
            Ok(0) => true,
            Ok(_) => false,
            Err(e) if e.kind() == std::io::ErrorKind::ConnectionReset => true,
            Err(e) => panic!("a silent connection is still open after {:?}: {e}", t0.elapsed()),
        });
        assert!(ended, "the server kept talking to a silent connection");
    }
    assert!(t0.elapsed() < Duration::from_secs(5), "{:?}", t0.elapsed());
    coordinator.kill();
}

/// The page cannot be made unreachable from one address: 600 connections from 127.0.0.1 that send half a request
/// head, then a request from 127.0.0.2 (another address on the loopback network). On main 61d0e47 the 600 held
/// all 128 places for 5 s each, and the request timed out.
#[test]
fn one_address_cannot_take_every_place_of_the_page() {
    use std::io::Write;
    let _guard = serial();
    let dir = scratch(TMP, "page-flood");
    let cfg = write(&dir, "run.toml", SMALL_CARTPOLE);
    let out = dir.join("run");
    gprl_tests::train_embedded(bins!(), &["--config", arg(&cfg), "--out", arg(&out), "--threads", "2"]);
    let mut show = Command::new(bins!().gprl);
    show.args(["show", arg(&out), "--http", "127.0.0.1:0"]);
    let mut shown = gprl_tests::Proc::spawn("gprl show", show);
    let line = shown.wait_for_line("page on http://", Duration::from_secs(30));
    let port: u16 = line
        .split("page on http://")
        .nth(1)
        .and_then(|rest| rest.split(['/', ' ']).next())
        .and_then(|addr| addr.rsplit(':').next())
        .and_then(|p| p.parse().ok())
        .unwrap_or_else(|| panic!("no port in `{line}`"));
    let mut flood = Vec::new();
    for _ in 0..600 {
        let Ok(mut s) = std::net::TcpStream::connect(("127.0.0.1", port)) else {
            break;
        };
        let _ = s.write_all(b"GET / HTTP/1.1\r\nHost: x\r\n");
        flood.push(s);
    }
    let runtime = tokio::runtime::Runtime::new().unwrap();
    let t0 = Instant::now();
    let answer = runtime.block_on(async {
        use tokio::io::{AsyncReadExt, AsyncWriteExt};
        let socket = tokio::net::TcpSocket::new_v4().unwrap();
        socket.bind("127.0.0.2:0".parse().unwrap()).expect("bind 127.0.0.2");
        let mut s = socket.connect(([127, 0, 0, 1], port).into()).await.expect("connect");
        s.write_all(b"GET /state HTTP/1.0\r\nHost: x\r\n\r\n").await.unwrap();
        let mut answer = Vec::new();
        let read = tokio::time::timeout(Duration::from_secs(4), s.read_to_end(&mut answer)).await;
        (read.is_ok(), String::from_utf8_lossy(&answer).into_owned())
    });
    drop(flood);
    shown.kill();
    let (done, text) = answer;
    assert!(
        done && text.starts_with("HTTP/1.0 200"),
        "after {:?}: {text}",
        t0.elapsed()
    );
}
