//! Misbehaving peers lose their work, not the run's time: a real coordinator, one honest `gprl-worker`, and
//! hostile clients built on the generated stubs — one that takes leases on its Work stream and never answers
//! while heartbeating, one that answers every job with "missing program", and sessions that register many
//! slots and never ask for work. The run must finish with the front of the embedded run.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use gprl_proto::v1::coordinator_client::CoordinatorClient;
use gprl_proto::{PROTOCOL_VERSION, v1};
use gprl_tests::{
    SMALL_CARTPOLE, assert_same_front, bins, embedded_run, scratch, serial, start_remote_run, start_worker, write,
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
}

fn registration(name: &str, slots: u32) -> v1::RegisterRequest {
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
    }
}

/// Runs one hostile session until `stop`; returns how many jobs it was sent.
async fn hostile(port: u16, name: &str, slots: u32, behaviour: Behaviour, stop: Arc<AtomicBool>) -> usize {
    let mut client = CoordinatorClient::connect(format!("http://127.0.0.1:{port}"))
        .await
        .expect("connect");
    let id = client
        .register(registration(name, slots))
        .await
        .expect("register")
        .into_inner()
        .worker_id;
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
    while !stop.load(Ordering::Relaxed) {
        tokio::select! {
            message = inbound.message() => {
                let Ok(Some(message)) = message else { break };
                sent += message.jobs.len();
                if let Behaviour::Lie = behaviour {
                    let results = message.jobs.iter().map(|j| v1::JobResult {
                        lease_id: j.lease_id,
                        episode_return: 123.0,
                        steps: 1,
                        descriptor: vec![0.0; j.descriptor_indices.len()],
                        error: None,
                    });
                    let n = message.jobs.len() as u32;
                    let _ = tx.send(v1::WorkRequest { results: results.collect(), credit: n, ..Default::default() }).await;
                }
                if let Behaviour::Missing = behaviour {
                    let results = message.jobs.iter().map(|j| v1::JobResult {
                        lease_id: j.lease_id,
                        error: Some(v1::JobError {
                            message: "gone\n\u{1b}[31mFORGED LOG LINE".into(),
                            retryable: true,
                            error_kind: v1::JobErrorKind::MissingProgram as i32,
                            ..Default::default()
                        }),
                        ..Default::default()
                    });
                    let n = message.jobs.len() as u32;
                    let _ = tx.send(v1::WorkRequest { results: results.collect(), credit: n, ..Default::default() }).await;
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
    let failed = runtime.block_on(failing).unwrap();
    for t in tasks {
        let _ = runtime.block_on(t);
    }
    assert_same_front(&embedded, &out);
    let text = coordinator.output();
    assert!(
        hoarded > 0 && failed > 0,
        "the hostile sessions got work: {hoarded} {failed}"
    );
    assert!(
        text.lines()
            .any(|l| l.contains("worker hoarder") && l.contains("quarantined") && l.contains("no result")),
        "{text}"
    );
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
    // The hoarder cost one stall timeout (10 s), not the 600 s lease limit.
    assert!(took < Duration::from_secs(60), "the run took {took:?}");
}

#[test]
fn a_lying_worker_is_caught_by_replication_and_changes_nothing() {
    let _guard = serial();
    let dir = scratch(TMP, "liar");
    let cfg = write(&dir, "run.toml", SMALL_CARTPOLE);
    let embedded = embedded_run(bins!(), &dir, &cfg, 2);
    let out = dir.join("run");
    let (mut coordinator, port) = start_remote_run(bins!(), &cfg, &out, &["--verify-fraction", "1"]);
    let stop = Arc::new(AtomicBool::new(false));
    let runtime = tokio::runtime::Runtime::new().unwrap();
    let liar = runtime.spawn(hostile(port, "liar", 2, Behaviour::Lie, stop.clone()));
    std::thread::sleep(Duration::from_millis(300));
    let mut honest: Vec<_> = ["honest-1", "honest-2"]
        .into_iter()
        .map(|name| start_worker(bins!(), name, port, &["--slots", "1"]))
        .collect();
    coordinator.assert_success(Duration::from_secs(120));
    stop.store(true, Ordering::Relaxed);
    for w in &mut honest {
        w.assert_success(Duration::from_secs(30));
    }
    let lies = runtime.block_on(liar).unwrap();
    // Every episode ran on two workers that agreed: the liar's answers never counted.
    assert_same_front(&embedded, &out);
    let text = coordinator.output();
    assert!(lies > 0, "the liar got work");
    assert!(
        text.lines()
            .any(|l| l.contains("worker liar") && l.contains("quarantined") && l.contains("proves its results wrong")),
        "{text}"
    );
}
