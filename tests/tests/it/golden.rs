//! Results do not drift: every classic-control preset with seeds 0–2 at reduced generations, and one
//! distributed run (a remote `gprl-worker` plus the coordinator's local slots), must write the very
//! `front.json` and `policy.json` recorded in `tests/golden/` (byte for byte, up to the `"genome"` line that
//! the genome seam added and the `"bytecode_sha256"` line that policy files carry since; the hash is a function
//! of the `"bytecode"` line, which is compared). A refactor that changes any result fails here.
//!
//! To record the files again after a deliberate change of results, run this test with
//! `GPRL_RECORD_GOLDEN=1` and commit `tests/golden/` with the reason.

use std::path::{Path, PathBuf};
use std::time::Duration;

use gprl_tests::{
    arg, assert_workers_done, bins, repo, scratch, serial, start_run, start_worker, train_embedded, write,
};

const TMP: &str = env!("CARGO_TARGET_TMPDIR");

/// The presets the golden files cover.
const PRESETS: [&str; 5] = [
    "CartPole-v1",
    "Acrobot-v1",
    "MountainCar-v0",
    "MountainCarContinuous-v0",
    "Pendulum-v1",
];

/// The presets, cut short: ten generations after the initial one and a 200-episode test, with the final phases
/// the files were recorded without (validation and tuning, on in some presets since) off. Everything else
/// (population sizes, bandit, schedule, function set) is the preset's own.
const REDUCED: &str =
    "[evolution]\ngenerations = 10\n[test]\nepisodes = 200\n[validation]\nepisodes = 0\n[tuning]\nmembers = 0\n";

/// The files compared.
const FILES: [&str; 2] = ["front.json", "policy.json"];

/// Where the recorded files live.
fn golden_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("golden")
}

/// The keys added to the files after they were recorded, whose lines the comparison leaves out: the genome's
/// name (the genome seam) and the bytecode's hash (derived from the bytecode, which is compared).
const ADDED_KEYS: [&str; 2] = ["\"genome\":", "\"bytecode_sha256\":"];

/// `text` without the lines of [`ADDED_KEYS`].
fn without_genome(text: &str) -> String {
    text.lines()
        .filter(|l| !ADDED_KEYS.iter().any(|k| l.trim_start().starts_with(k)))
        .map(|l| format!("{l}\n"))
        .collect()
}

/// Compares (or, with `GPRL_RECORD_GOLDEN=1`, records) the outputs of the run in `out` as `name`.
fn check(name: &str, out: &Path) {
    let golden = golden_dir().join(name);
    let record = std::env::var_os("GPRL_RECORD_GOLDEN").is_some_and(|v| v == "1");
    for file in FILES {
        let got = std::fs::read_to_string(out.join(file)).unwrap_or_else(|e| panic!("{name}/{file}: {e}"));
        let path = golden.join(file);
        if record {
            std::fs::create_dir_all(&golden).expect("create the golden directory");
            std::fs::write(&path, &got).expect("write a golden file");
            continue;
        }
        let want = std::fs::read_to_string(&path)
            .unwrap_or_else(|e| panic!("{}: {e} (record with GPRL_RECORD_GOLDEN=1)", path.display()));
        let (got, want) = (without_genome(&got), without_genome(&want));
        if got != want {
            let line = got
                .lines()
                .zip(want.lines())
                .position(|(a, b)| a != b)
                .map_or_else(|| "(lengths differ)".to_string(), |i| format!("line {}", i + 1));
            panic!(
                "{name}/{file} differs from {} at {line}:\n--- got\n{got}\n--- recorded\n{want}",
                path.display()
            );
        }
    }
}

#[test]
fn every_preset_gives_its_recorded_front_and_policy() {
    let _guard = serial();
    let dir = scratch(TMP, "golden");
    let cfg = write(&dir, "reduced.toml", REDUCED);
    for env in PRESETS {
        for seed in 0..3u64 {
            let name = format!("{env}-{seed}");
            let out = dir.join(&name);
            let seed = seed.to_string();
            train_embedded(
                bins!(),
                &["--env", env, "--seed", &seed, "--config", arg(&cfg), "--out", arg(&out)],
            );
            check(&name, &out);
        }
    }
}

#[test]
fn a_distributed_run_gives_its_recorded_front_and_policy() {
    let _guard = serial();
    let dir = scratch(TMP, "golden-distributed");
    let cfg = write(&dir, "reduced.toml", REDUCED);
    let out = dir.join("run");
    let (mut coordinator, port) = start_run(bins!(), &cfg, &out, 1, &["--env", "Acrobot-v1", "--seed", "4"]);
    let mut workers = vec![start_worker(bins!(), "worker-0", port, &["--slots", "2"])];
    coordinator.assert_success(Duration::from_secs(300));
    assert_workers_done(&mut workers);
    check("distributed-Acrobot-v1-4", &out);
}

/// Counts each policy's symbols on the recorded fronts, exact formula against the readable form
/// (`gprl_coordinator::export::readable`), and checks the readable form is shorter overall. A readable form
/// that is not shorter is not printed: `shown` counts what a user reads, the shorter of the two.
#[test]
fn the_readable_forms_of_the_recorded_fronts_are_shorter() {
    let (mut exact, mut readable, mut shown) = (0, 0, 0);
    let (mut policies, mut shorter, mut longer) = (0, 0, 0);
    let mut dirs: Vec<_> = std::fs::read_dir(repo().join("tests/golden"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    dirs.sort();
    for dir in dirs {
        let front: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(dir.join("front.json")).unwrap()).unwrap();
        let env = gprl_core::envs::make(front["env"].as_str().unwrap())
            .unwrap()
            .spec()
            .clone();
        for e in front["front"].as_array().unwrap() {
            let formula = e["formula"].as_str().unwrap();
            let r = gprl_coordinator::export::readable::of_bytecode(e["bytecode"].as_str().unwrap(), &env)
                .unwrap_or_else(|| panic!("{}: no readable form of #{}", dir.display(), e["id"]));
            let (a, b) = (symbols(formula), symbols(&r.text));
            policies += 1;
            shorter += usize::from(b < a);
            longer += usize::from(b > a);
            exact += a;
            readable += b;
            shown += a.min(b);
        }
    }
    println!(
        "readable forms over the golden fronts: {policies} policies, {exact} symbols exact, {readable} readable \
         ({:.1}%), {shown} shown ({:.1}%); {shorter} shorter, {longer} longer",
        100.0 * readable as f64 / exact as f64,
        100.0 * shown as f64 / exact as f64
    );
    assert!(readable < exact && shorter > longer);
}

fn symbols(text: &str) -> usize {
    gprl_coordinator::export::readable::symbols(text)
}
