//! The pipelined bandit (`[ucb] lag = L`) keeps a run a pure function of its configuration and seed: the same
//! `front.json` embedded with 1 or 2 threads, with 1 or 3 remote workers, and with a worker killed mid-run.

use std::path::Path;
use std::time::Duration;

use gprl_tests::{
    arg, assert_same_front, assert_workers_done, bins, embedded_run, front, scratch, serial, start_remote_run,
    start_worker, start_workers, write,
};

const TMP: &str = env!("CARGO_TARGET_TMPDIR");

/// A CartPole run with three rounds chosen ahead of the committed results.
const PIPELINED: &str = "seed = 3\n\
[env]\nid = \"CartPole-v1\"\n\
[evolution]\nmu = 24\nlambda = 24\ngenerations = 40\n\
[ucb]\nk = 4\nlag = 3\n\
[schedule]\nlast = 8\n\
[test]\nepisodes = 40\n";

/// Runs `cfg` on remote workers (one per argument list) into `out`, killing the first once generation 2 is
/// done when `kill` is set.
fn remote(cfg: &Path, out: &Path, workers: &[&[&str]], kill: bool) {
    let (mut coordinator, port) = start_remote_run(bins!(), cfg, out, &["--heartbeat-ms", "200"]);
    let mut procs = start_workers(bins!(), port, workers);
    if kill {
        coordinator.wait_for_line("gen 2", Duration::from_secs(60));
        procs[0].kill();
        procs.remove(0);
    }
    coordinator.assert_success(Duration::from_secs(120));
    if kill {
        let text = coordinator.output();
        // The killed worker's connection closed, which ended its Work stream and its session.
        assert!(
            text.contains("left: its Work stream"),
            "the kill landed mid-run:\n{text}"
        );
    }
    assert_workers_done(&mut procs);
}

#[test]
fn a_pipelined_run_gives_one_front_for_any_workers_and_failures() {
    let _guard = serial();
    let dir = scratch(TMP, "pipelined");
    let cfg = write(&dir, "run.toml", PIPELINED);
    let one = embedded_run(bins!(), &dir, &cfg, 1);
    let two_dir = dir.join("two");
    std::fs::create_dir_all(&two_dir).unwrap();
    let two = embedded_run(bins!(), &two_dir, &cfg, 2);
    assert_same_front(&one, &two);

    remote(&cfg, &dir.join("remote-1"), &[&["--slots", "1"]], false);
    assert_same_front(&one, &dir.join("remote-1"));
    remote(
        &cfg,
        &dir.join("remote-3"),
        &[&["--slots", "1"], &["--slots", "2"], &["--slots", "3"]],
        false,
    );
    assert_same_front(&one, &dir.join("remote-3"));
    remote(&cfg, &dir.join("killed"), &[&["--slots", "2"], &["--slots", "1"]], true);
    assert_same_front(&one, &dir.join("killed"));

    // The lag is part of the configuration: the paper's sequential rounds choose differently.
    let sequential = write(&dir, "lag0.toml", &PIPELINED.replace("lag = 3", "lag = 0"));
    let lag0 = dir.join("lag0");
    gprl_tests::train_embedded(bins!(), &["--config", arg(&sequential), "--out", arg(&lag0)]);
    assert_ne!(front(&one), front(&lag0), "lag 3 and lag 0 chose the same episodes");
}

#[test]
fn a_remote_worker_beyond_the_lag_is_told_once() {
    let _guard = serial();
    let dir = scratch(TMP, "pipelined-idle");
    // k = 4 and lag 0: at most 4 episodes in flight for 16 slots.
    let cfg = write(&dir, "run.toml", &PIPELINED.replace("lag = 3", "lag = 0"));
    let (mut coordinator, port) = start_remote_run(bins!(), &cfg, &dir.join("out"), &[]);
    let mut worker = vec![start_worker(bins!(), "wide", port, &["--slots", "16"])];
    coordinator.assert_success(Duration::from_secs(120));
    assert_workers_done(&mut worker);
    let text = coordinator.output();
    let note = "16 slots, at most 4 episodes in flight: [ucb] lag = 7 would keep them busy";
    assert_eq!(text.matches(note).count(), 1, "said once:\n{text}");
}
