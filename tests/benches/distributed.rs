//! Distributed-evaluation benchmarks, each reported as a ratio from one run (`cargo bench -p
//! gprl-coordinator --bench distributed [-- cartpole|dispatch|scale]`):
//!
//! - `cartpole`: the CartPole preset trained with 2 remote workers on loopback (1 slot each, no local
//!   workers) vs. the embedded evaluator with 2 threads: throughput ratio (target ≥ 0.90;
//!   `GPRL_CARTPOLE_LAG=L` runs both with `[ucb] lag = L`);
//! - `dispatch`: episode results per second through the coordinator with the instant test environment and
//!   one remote worker (target ≥ 100 000/s);
//! - `scale`: 256 remote workers (256 connections, 1 slot each, all in this process) running 10 ms-sleep
//!   episodes: achieved vs. ideal throughput (target ≥ 0.95), and vs. the floor the OS alone sets (the same
//!   256 × 20 sleeps on bare threads, no gprl code: on 2 cores, 256 threads waking in lockstep queue);
//! - `latency`: the round trip of one small batch (16 instant episodes, as a CartPole UCB round) through 2
//!   remote workers × 1 slot, and of one instant episode through 1 worker: the floor under `cartpole`.
//!
//! - `page`: a run on 256 remote workers (10 ms episodes) with the live view (`events.jsonl`, the page server,
//!   10 open pages reading its event stream) against the same run without it: slowdown (target ≤ 2 %).
//!
//! The remote workers are the real client loop (`gprl_worker::remote::run_async`) talking gRPC over
//! loopback, run on their own async runtime inside this process, so one command measures everything.

use std::sync::Arc;
use std::time::{Duration, Instant};

use gprl_coordinator::distributed::{Cluster, ClusterOptions};
use gprl_coordinator::embedded::EmbeddedEvaluator;
use gprl_coordinator::output::RunDir;
use gprl_coordinator::session::{self, StopFlag, TrainOutcome};
use gprl_core::bytecode::{ActionKind, Instr, Program};
use gprl_core::envs::EnvSpec;
use gprl_core::{Catalog, test_envs};
use gprl_engine::config::RunConfig;
use gprl_engine::eval::{EpisodeJob, Evaluator, PolicyCode};
use gprl_engine::progress::Silent;
use gprl_worker::remote::WorkerOptions;

/// Starts `n` remote workers with `slots` each for the cluster at `addr`, on a runtime of their own.
fn spawn_workers(addr: std::net::SocketAddr, n: usize, slots: usize) -> std::thread::JoinHandle<()> {
    std::thread::spawn(move || {
        let rt = tokio::runtime::Builder::new_multi_thread()
            .worker_threads(1)
            .enable_all()
            .build()
            .expect("runtime");
        let catalog = Arc::new(test_envs::add_to(Catalog::native(), 0));
        rt.block_on(async move {
            let mut tasks = Vec::new();
            for i in 0..n {
                let mut opts = WorkerOptions::new(format!("http://{addr}"));
                opts.slots = slots;
                opts.test_envs = true;
                opts.name = format!("bench-{i}");
                opts.reconnect_timeout = Duration::from_secs(5);
                tasks.push(tokio::spawn(gprl_worker::remote::run_async(opts, Arc::clone(&catalog))));
            }
            for t in tasks {
                let _ = t.await;
            }
        });
    })
}

fn wait_workers(cluster: &Cluster, n: usize) {
    let t0 = Instant::now();
    while cluster.snapshot().remote_workers < n {
        assert!(t0.elapsed() < Duration::from_secs(60), "workers did not register");
        std::thread::sleep(Duration::from_millis(10));
    }
}

fn train_steps_per_second(cfg: &RunConfig, env: &EnvSpec, evaluator: &dyn Evaluator) -> (f64, f64) {
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos());
    let tmp = std::env::temp_dir().join(format!("gprl-dist-bench-{}-{nanos}", std::process::id()));
    let outcome = session::train(cfg, env, evaluator, &RunDir::new(&tmp), &StopFlag::new(), &mut Silent);
    let _ = std::fs::remove_dir_all(&tmp);
    let Ok(TrainOutcome::Finished(summary)) = outcome else {
        panic!("the benchmark run did not finish")
    };
    let r = &summary.run;
    (r.train_steps as f64 / r.train_wall_seconds, r.train_wall_seconds)
}

fn cartpole() {
    let mut cfg = RunConfig::build(Some("CartPole-v1"), None, Some(0)).expect("preset");
    cfg.test.episodes = 1;
    // `GPRL_CARTPOLE_LAG=L`: both sides run the preset with `[ucb] lag = L` (rounds chosen ahead hide the
    // round trip; the preset itself has lag 0).
    if let Some(lag) = std::env::var("GPRL_CARTPOLE_LAG").ok().and_then(|l| l.parse().ok()) {
        cfg.ucb.lag = lag;
    }
    let env = gprl_core::envs::make("CartPole-v1").expect("native").spec().clone();
    let (embedded, t_e) = train_steps_per_second(&cfg, &env, &EmbeddedEvaluator::new(2));
    let cluster = Cluster::start(ClusterOptions::listening("127.0.0.1:0".parse().unwrap())).expect("cluster");
    let workers = spawn_workers(cluster.local_addr().unwrap(), 2, 1);
    wait_workers(&cluster, 2);
    let (remote, t_r) = train_steps_per_second(&cfg, &env, &cluster.evaluator());
    let snap = cluster.snapshot();
    println!(
        "cartpole: {} batches, {} episodes: {:.0} µs per batch with the remote workers",
        snap.book.batches,
        snap.book.accepted,
        t_r * 1e6 / snap.book.batches as f64
    );
    drop(cluster);
    let _ = workers.join();
    println!(
        "cartpole (lag {}): embedded 2 threads {embedded:.3e} steps/s ({t_e:.2} s); 2 loopback workers x 1 slot {remote:.3e} steps/s ({t_r:.2} s); ratio {:.3} (target >= 0.90)",
        cfg.ucb.lag,
        remote / embedded
    );
}

/// A one-output program for the one-dimensional test environments.
fn test_policy() -> Arc<PolicyCode> {
    let p = Program {
        n_inputs: 1,
        n_regs: 1,
        action: ActionKind::Discrete2,
        outputs: vec![0],
        code: vec![Instr::LoadInput { dst: 0, input: 0 }],
    };
    Arc::new(PolicyCode::new(p.encode()))
}

fn test_spec(id: &str) -> EnvSpec {
    test_envs::make(id).expect("test env").spec().clone()
}

fn jobs(policy: &Arc<PolicyCode>, n: usize, offset: u64) -> Vec<EpisodeJob> {
    (0..n)
        .map(|i| EpisodeJob {
            policy: Arc::clone(policy),
            seed: offset + i as u64,
            descriptor_indices: vec![],
        })
        .collect()
}

fn dispatch() {
    let cluster = Cluster::start(ClusterOptions::listening("127.0.0.1:0".parse().unwrap())).expect("cluster");
    let workers = spawn_workers(cluster.local_addr().unwrap(), 1, 2);
    wait_workers(&cluster, 1);
    let evaluator = cluster.evaluator();
    let env = test_spec(test_envs::INSTANT_ID);
    let policy = test_policy();
    let batch = 50_000;
    evaluator.evaluate(&env, &jobs(&policy, batch, 0)).expect("warm-up");
    let rounds = 8;
    let t0 = Instant::now();
    for r in 0..rounds {
        let out = evaluator
            .evaluate(&env, &jobs(&policy, batch, (r as u64 + 1) * 1_000_000))
            .expect("batch");
        assert_eq!(out.len(), batch);
    }
    let secs = t0.elapsed().as_secs_f64();
    let rate = (rounds * batch) as f64 / secs;
    drop(evaluator);
    drop(cluster);
    let _ = workers.join();
    println!(
        "dispatch: {} instant episodes in {secs:.2} s through 1 loopback worker x 2 slots: {rate:.0} results/s (target >= 100000)",
        rounds * batch
    );
}

/// Seconds that `threads` bare threads, started together, take to sleep `episodes` 10 ms episodes each with
/// the test environment's own [`test_envs::sleep_until`]: the floor the OS sets under `scale` on this
/// machine, with no gprl code involved. (On 2 cores, 256 threads waking in lockstep queue for the CPU.)
fn sleep_floor(threads: usize, episodes: usize) -> f64 {
    let start = Arc::new(std::sync::Barrier::new(threads + 1));
    let handles: Vec<_> = (0..threads)
        .map(|_| {
            let start = Arc::clone(&start);
            std::thread::spawn(move || {
                let mut lateness = Duration::from_micros(100);
                start.wait();
                for _ in 0..episodes {
                    test_envs::sleep_until(Instant::now() + Duration::from_millis(10), &mut lateness);
                }
            })
        })
        .collect();
    start.wait();
    let t0 = Instant::now();
    for h in handles {
        h.join().expect("sleeping thread");
    }
    t0.elapsed().as_secs_f64()
}

fn scale() {
    let n_workers = 256;
    let per_worker = 20;
    let rounds = 3;
    let floor: f64 = (0..rounds).map(|_| sleep_floor(n_workers, per_worker)).sum();
    let mut opts = ClusterOptions::listening("127.0.0.1:0".parse().unwrap());
    opts.runtime_threads = 2;
    let cluster = Cluster::start(opts).expect("cluster");
    let workers = spawn_workers(cluster.local_addr().unwrap(), n_workers, 1);
    wait_workers(&cluster, n_workers);
    let evaluator = cluster.evaluator();
    let env = test_spec(test_envs::SLEEP_ID);
    let policy = test_policy();
    let batch = n_workers * per_worker;
    evaluator.evaluate(&env, &jobs(&policy, n_workers, 0)).expect("warm-up");
    let t0 = Instant::now();
    let mut per_batch = Vec::new();
    let mut leased = Vec::new();
    for r in 0..rounds {
        let tb = Instant::now();
        // Watches the queue: the time until every job is leased is the dispatch skew across the workers.
        let watcher = {
            let cluster = cluster.clone();
            std::thread::spawn(move || {
                while tb.elapsed() < Duration::from_secs(5) {
                    let s = cluster.snapshot();
                    if s.jobs_queued == 0 && s.leases_outstanding > 0 {
                        return tb.elapsed().as_secs_f64() * 1e3;
                    }
                    std::thread::sleep(Duration::from_micros(200));
                }
                f64::NAN
            })
        };
        evaluator
            .evaluate(&env, &jobs(&policy, batch, (r as u64 + 1) * 1_000_000))
            .expect("batch");
        per_batch.push(format!("{:.1}", tb.elapsed().as_secs_f64() * 1e3));
        leased.push(format!("{:.1}", watcher.join().unwrap_or(f64::NAN)));
    }
    let secs = t0.elapsed().as_secs_f64();
    println!(
        "scale: batches of {batch} took {} ms (ideal {:.0} ms each); all jobs leased after {} ms",
        per_batch.join(", "),
        per_worker as f64 * 10.0,
        leased.join(", ")
    );
    let episodes = rounds * batch;
    let ideal = (episodes / n_workers) as f64 * 0.010;
    drop(evaluator);
    drop(cluster);
    let _ = workers.join();
    println!(
        "scale: {episodes} 10 ms episodes on {n_workers} loopback workers x 1 slot (one process, {n_workers} connections) in {secs:.3} s; ideal {ideal:.3} s; achieved/ideal {:.3} (target >= 0.95)",
        ideal / secs
    );
    println!(
        "scale: OS floor: {n_workers} bare threads sleeping the same {} episodes each take {floor:.3} s (ideal/floor {:.3}); achieved/floor {:.3}",
        rounds * per_worker,
        ideal / floor,
        floor / secs
    );
}

/// Mean and median microseconds per batch of `rounds` batches of `size` instant jobs.
fn batch_latency(evaluator: &dyn Evaluator, size: usize, rounds: usize) -> (f64, f64) {
    let env = test_spec(test_envs::INSTANT_ID);
    let policy = test_policy();
    evaluator.evaluate(&env, &jobs(&policy, size, 0)).expect("warm-up");
    let mut us: Vec<f64> = (0..rounds)
        .map(|r| {
            let t = Instant::now();
            evaluator
                .evaluate(&env, &jobs(&policy, size, (r as u64 + 1) * 1000))
                .expect("batch");
            t.elapsed().as_secs_f64() * 1e6
        })
        .collect();
    let mean = us.iter().sum::<f64>() / us.len() as f64;
    us.sort_by(f64::total_cmp);
    (mean, us[us.len() / 2])
}

fn latency() {
    for (n_workers, size) in [(2, 16), (1, 1)] {
        let cluster = Cluster::start(ClusterOptions::listening("127.0.0.1:0".parse().unwrap())).expect("cluster");
        let workers = spawn_workers(cluster.local_addr().unwrap(), n_workers, 1);
        wait_workers(&cluster, n_workers);
        let (mean, median) = batch_latency(&cluster.evaluator(), size, 3000);
        drop(cluster);
        let _ = workers.join();
        println!(
            "latency: batch of {size} instant episode(s) through {n_workers} loopback worker(s) x 1 slot: {mean:.0} µs mean, {median:.0} µs median per batch"
        );
    }
}

/// An evaluator that adds up the slot-time its episodes take (their durations are pure functions of the
/// seeds, so the sum is known exactly without timing the workers).
struct Metered<'a> {
    /// The evaluator that runs the episodes.
    inner: &'a dyn Evaluator,
    /// Nanoseconds of episode time submitted so far.
    busy_ns: std::sync::atomic::AtomicU64,
    /// When the last batch was submitted.
    last_submit: std::sync::Mutex<Option<Instant>>,
}

impl Metered<'_> {
    fn add(&self, env: &EnvSpec, jobs: &[EpisodeJob]) {
        let ns: u64 = jobs
            .iter()
            .map(|j| {
                test_envs::episode_duration(&env.id, j.seed)
                    .expect("a test env")
                    .as_nanos() as u64
            })
            .sum();
        self.busy_ns.fetch_add(ns, std::sync::atomic::Ordering::Relaxed);
    }
}

impl Evaluator for Metered<'_> {
    fn evaluate(
        &self,
        env: &EnvSpec,
        jobs: &[EpisodeJob],
    ) -> Result<Vec<gprl_engine::eval::EpisodeResult>, gprl_engine::eval::EvalError> {
        self.add(env, jobs);
        self.inner.evaluate(env, jobs)
    }
    fn submit(
        &self,
        env: &EnvSpec,
        jobs: Vec<EpisodeJob>,
    ) -> Result<gprl_engine::eval::Ticket, gprl_engine::eval::EvalError> {
        self.add(env, &jobs);
        *self.last_submit.lock().unwrap() = Some(Instant::now());
        self.inner.submit(env, jobs)
    }
    fn wait(
        &self,
        ticket: gprl_engine::eval::Ticket,
    ) -> Result<Vec<gprl_engine::eval::EpisodeResult>, gprl_engine::eval::EvalError> {
        self.inner.wait(ticket)
    }
    fn describe(&self) -> String {
        self.inner.describe()
    }
    fn slots(&self) -> Option<usize> {
        self.inner.slots()
    }
}

/// Per generation after the first: (busy slot-seconds, wall seconds, drain seconds: from the last submission to
/// the generation's end, when selection has every result).
struct GenerationMeter<'a> {
    meter: &'a Metered<'a>,
    /// Busy nanoseconds and time at the last report.
    last: (u64, Instant),
    rows: Vec<(f64, f64, f64)>,
}

impl gprl_engine::progress::Progress for GenerationMeter<'_> {
    fn start(&mut self, _: &gprl_engine::progress::RunStart) {
        self.last = (0, Instant::now());
    }
    fn generation(&mut self, r: &gprl_engine::progress::GenerationReport) {
        let busy = self.meter.busy_ns.load(std::sync::atomic::Ordering::Relaxed);
        let now = Instant::now();
        if r.generation > 0 {
            let submitted = self.meter.last_submit.lock().unwrap().unwrap_or(now);
            self.rows.push((
                (busy - self.last.0) as f64 * 1e-9,
                now.duration_since(self.last.1).as_secs_f64(),
                now.duration_since(submitted).as_secs_f64(),
            ));
        }
        self.last = (busy, now);
    }
    fn message(&mut self, _: &str) {}
    fn finish(&mut self) {}
}

/// Utilisation = busy slot-time / (slots × wall) of the generations after the first, for MuJoCo-preset-shaped
/// generations (μ = λ = 500, k = 16, budget `t`) of the test environment `env_id` on one remote worker with
/// `slots` slots, at bandit lag `lag`.
fn utilisation(env_id: &str, t: u32, slots: usize, lag: u32, generations: u32) -> (f64, f64, f64) {
    let mut cfg = RunConfig::build(Some(env_id), None, Some(0)).expect("preset");
    cfg.env.implementation = test_envs::TEST_IMPLEMENTATION.to_string();
    cfg.evolution.generations = generations;
    cfg.schedule = gprl_engine::eval::schedule::Schedule::new(&[], t);
    cfg.ucb.lag = lag;
    cfg.test.episodes = 1;
    let env = test_spec(env_id);
    let mut opts = ClusterOptions::listening("127.0.0.1:0".parse().unwrap());
    opts.test_envs = true;
    let cluster = Cluster::start(opts).expect("cluster");
    let workers = spawn_workers(cluster.local_addr().unwrap(), 1, slots);
    wait_workers(&cluster, 1);
    let inner = cluster.evaluator();
    let metered = Metered {
        inner: &inner,
        busy_ns: Default::default(),
        last_submit: Default::default(),
    };
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos());
    let tmp = std::env::temp_dir().join(format!("gprl-pipe-bench-{}-{nanos}", std::process::id()));
    let mut progress = GenerationMeter {
        meter: &metered,
        last: (0, Instant::now()),
        rows: Vec::new(),
    };
    let outcome = session::train(
        &cfg,
        &env,
        &metered,
        &RunDir::new(&tmp),
        &StopFlag::new(),
        &mut progress,
    );
    let _ = std::fs::remove_dir_all(&tmp);
    assert!(
        matches!(outcome, Ok(TrainOutcome::Finished(_))),
        "the benchmark run did not finish"
    );
    let rows = progress.rows;
    // The cluster ends the run (its workers are told to exit) when its last evaluator handle goes.
    drop(inner);
    drop(cluster);
    let _ = workers.join();
    let (busy, wall, drain) = rows
        .iter()
        .fold((0.0, 0.0, 0.0), |(b, w, d), (rb, rw, rd)| (b + rb, w + rw, d + rd));
    let n = rows.len() as f64;
    (busy / (slots as f64 * wall), wall / n, drain / n)
}

/// The lag the sizing guide (`docs/scaling.md`) recommends for `slots` slots, rounds of `k` and episodes whose
/// longest lasts `ratio` times the mean: enough rounds in flight to keep every slot busy for two of the longest
/// episodes, one running and one covering the results' way back and the next rounds' way out.
fn recommended_lag(slots: usize, k: usize, ratio: f64) -> u32 {
    ((2.0 * slots as f64 * ratio / k as f64).ceil() as u32).saturating_sub(1)
}

fn pipeline() {
    // The longest heavy-tailed episode over the mean: 100 ms / (0.4 · 11 ms + 0.6 · 100 ms).
    let envs = [(test_envs::SLEEP_ID, 1.0), (test_envs::HEAVY_TAIL_ID, 100.0 / 64.4)];
    let filter = std::env::var("GPRL_PIPELINE_SLOTS").ok();
    for (env_id, ratio) in envs {
        for t in [25, 250] {
            for slots in [16, 64, 256] {
                if filter
                    .as_deref()
                    .is_some_and(|f| !f.split(',').any(|s| s == slots.to_string()))
                {
                    continue;
                }
                let lag = std::env::var("GPRL_PIPELINE_LAG")
                    .ok()
                    .and_then(|l| l.parse().ok())
                    .unwrap_or_else(|| recommended_lag(slots, 16, ratio));
                let (u, g, d) = utilisation(env_id, t, slots, lag, 1);
                if std::env::var_os("GPRL_PIPELINE_SKIP_LAG0").is_some() {
                    println!(
                        "pipeline: {env_id} T = {t} W = {slots}: utilisation {u:.3} at lag {lag} ({g:.2} s/gen, drain {:.1} ms = {:.3} of the generation)",
                        d * 1e3,
                        d / g
                    );
                    continue;
                }
                let (u0, g0, _) = utilisation(env_id, t, slots, 0, 1);
                println!(
                    "pipeline: {env_id} T = {t} W = {slots}: utilisation {u0:.3} at lag 0 ({g0:.2} s/gen), {u:.3} at lag {lag} ({g:.2} s/gen, drain {:.1} ms = {:.3} of the generation)",
                    d * 1e3,
                    d / g
                );
            }
        }
    }
}

/// Keeps `n` pages open on the page server at `addr`: each loads the page and its script, then reads the event
/// stream as a browser's `EventSource` does, until the server closes it or `stop` is set.
fn open_pages(
    addr: std::net::SocketAddr,
    n: usize,
    stop: Arc<std::sync::atomic::AtomicBool>,
) -> std::thread::JoinHandle<u64> {
    use tokio::io::{AsyncReadExt, AsyncWriteExt};
    std::thread::spawn(move || {
        let rt = tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .build()
            .expect("runtime");
        rt.block_on(async move {
            let mut tasks = Vec::new();
            for _ in 0..n {
                let stop = stop.clone();
                tasks.push(tokio::spawn(async move {
                    let mut read = 0u64;
                    for path in ["/", "/app.js", "/app.css", "/events"] {
                        let Ok(mut s) = tokio::net::TcpStream::connect(addr).await else {
                            return read;
                        };
                        let request = format!("GET {path} HTTP/1.1\r\nHost: bench\r\nConnection: close\r\n\r\n");
                        if s.write_all(request.as_bytes()).await.is_err() {
                            return read;
                        }
                        let mut buf = vec![0u8; 64 * 1024];
                        while !stop.load(std::sync::atomic::Ordering::Relaxed) {
                            match tokio::time::timeout(Duration::from_millis(200), s.read(&mut buf)).await {
                                Ok(Ok(0)) | Ok(Err(_)) => break,
                                Ok(Ok(k)) => read += k as u64,
                                Err(_) => {}
                            }
                        }
                    }
                    read
                }));
            }
            let mut total = 0;
            for t in tasks {
                total += t.await.unwrap_or(0);
            }
            total
        })
    })
}

/// One training run of `cfg` on `evaluator`, with the live view (`events.jsonl`, the page served on loopback,
/// `pages` open pages, the cluster's worker events) or without; its training wall seconds and the bytes the pages
/// read.
fn page_run(cfg: &RunConfig, env: &EnvSpec, cluster: &Cluster, pages: Option<usize>) -> (f64, u64) {
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos());
    let tmp = std::env::temp_dir().join(format!("gprl-page-bench-{}-{nanos}", std::process::id()));
    std::fs::create_dir_all(&tmp).expect("run dir");
    let evaluator: Arc<dyn Evaluator> = Arc::new(cluster.evaluator());
    let (outcome, read) = match pages {
        None => (
            session::train(
                cfg,
                env,
                evaluator.as_ref(),
                &RunDir::new(&tmp),
                &StopFlag::new(),
                &mut Silent,
            ),
            0,
        ),
        Some(n) => {
            let live = gprl_coordinator::web::Live::start(gprl_coordinator::web::LiveOptions {
                dir: Some(tmp.clone()),
                http: Some("127.0.0.1:0".parse().unwrap()),
                ..Default::default()
            })
            .expect("live view");
            cluster.scheduler().set_event_sink(live.worker_sink());
            live.set_evaluator(evaluator.clone());
            let stop = Arc::new(std::sync::atomic::AtomicBool::new(false));
            let readers = open_pages(live.addr().expect("served"), n, stop.clone());
            let mut progress = live.progress(Box::new(Silent));
            let outcome = session::train(
                cfg,
                env,
                evaluator.as_ref(),
                &RunDir::new(&tmp),
                &StopFlag::new(),
                &mut progress,
            );
            live.ended(gprl_coordinator::web::RunEnd::Stopped(None));
            live.close();
            stop.store(true, std::sync::atomic::Ordering::Relaxed);
            (outcome, readers.join().unwrap_or(0))
        }
    };
    let _ = std::fs::remove_dir_all(&tmp);
    let Ok(TrainOutcome::Finished(summary)) = outcome else {
        panic!("the benchmark run did not finish")
    };
    (summary.run.train_wall_seconds, read)
}

/// `page`: a run on 256 remote workers × 1 slot (10 ms episodes) with the live view and 10 open pages, against
/// the same run without: the slowdown (target ≤ 2 %). Runs alternate (off, on, off, on) so drift hits both.
fn page() {
    let n_workers = 256;
    let mut cfg = RunConfig::build(Some(test_envs::SLEEP_ID), None, Some(0)).expect("preset");
    cfg.env.implementation = test_envs::TEST_IMPLEMENTATION.to_string();
    cfg.evolution.mu = 128;
    cfg.evolution.lambda = 128;
    cfg.evolution.generations = 10;
    cfg.ucb.k = 16;
    cfg.ucb.lag = recommended_lag(n_workers, 16, 1.0);
    cfg.schedule = gprl_engine::eval::schedule::Schedule::new(&[], 250);
    cfg.test.episodes = 1;
    let env = test_spec(test_envs::SLEEP_ID);
    let mut opts = ClusterOptions::listening("127.0.0.1:0".parse().unwrap());
    opts.test_envs = true;
    let cluster = Cluster::start(opts).expect("cluster");
    let workers = spawn_workers(cluster.local_addr().unwrap(), n_workers, 1);
    wait_workers(&cluster, n_workers);
    let (mut off, mut on, mut read) = (0.0, 0.0, 0);
    for _ in 0..2 {
        off += page_run(&cfg, &env, &cluster, None).0;
        let (t, r) = page_run(&cfg, &env, &cluster, Some(10));
        on += t;
        read += r;
    }
    drop(cluster);
    let _ = workers.join();
    println!(
        "page: {n_workers} loopback workers x 1 slot, 10 ms episodes, 2 x {} generations: {off:.2} s without the live view, {on:.2} s with it and 10 open pages ({} kB read by the pages); slowdown {:.2} % (target <= 2 %)",
        cfg.evolution.generations,
        read / 1000,
        (on / off - 1.0) * 100.0
    );
}

fn main() {
    let which: Vec<String> = std::env::args().skip(1).filter(|a| !a.starts_with('-')).collect();
    let wants = |name: &str| which.is_empty() || which.iter().any(|w| w == name);
    if wants("cartpole") {
        cartpole();
    }
    if wants("dispatch") {
        dispatch();
    }
    if wants("scale") {
        scale();
    }
    if wants("latency") {
        latency();
    }
    if wants("pipeline") {
        pipeline();
    }
    if wants("page") {
        page();
    }
}
