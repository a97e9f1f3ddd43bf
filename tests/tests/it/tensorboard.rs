//! The TensorBoard event files of a real `gprl train`, read back with TensorBoard's own reader
//! (`tensorboard.backend.event_processing.event_accumulator.EventAccumulator`, from the pinned `tensorboard` in
//! `<repo>/.venv`): one value per generation and tag at steps 0..=G, equal to the run's `history.csv` (as
//! `float32`, what the format holds), the last pick complexity that of `policy.json`; a stopped and resumed run
//! logs the same curves in two files; `--no-tensorboard` writes none, and neither it nor a log that cannot be
//! written changes the run. And `tensorboard --logdir` itself (its server, with its fast data loader) lists two
//! runs of one directory and serves their curves as the reader reads them.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Duration;

use gprl_coordinator::output::tensorboard;
use gprl_engine::progress::GenerationReport;
use gprl_tests::{PY_SETUP, Proc, SMALL_CARTPOLE, arg, assert_same_front, bins, repo, scratch, serial, write};

/// The generations of [`SMALL_CARTPOLE`].
const GENERATIONS: i64 = 6;

/// The tags every generation has with the embedded evaluator, which knows its utilisation.
const TAGS: [&str; 10] = [
    "score/best_mean",
    "score/population_mean",
    "front/size",
    "complexity/pick",
    "complexity/best",
    "speed/episodes_per_second",
    "speed/session_steps_per_second",
    "episodes/total",
    "episodes/fraction_of_plan",
    "workers/utilisation",
];

/// The tags whose values depend on the run's configuration and seed only (not on timing).
const DETERMINISTIC: [&str; 7] = [
    "score/best_mean",
    "score/population_mean",
    "front/size",
    "complexity/pick",
    "complexity/best",
    "episodes/total",
    "episodes/fraction_of_plan",
];

/// Reads a directory of event files with TensorBoard's reader and prints `{tag: [[step, value], ...]}`.
const READER: &str = r#"
import json, sys
from tensorboard.backend.event_processing import event_accumulator
acc = event_accumulator.EventAccumulator(sys.argv[1], size_guidance={event_accumulator.SCALARS: 0})
acc.Reload()
print(json.dumps({tag: [[e.step, e.value] for e in acc.Scalars(tag)] for tag in acc.Tags()["scalars"]}))
"#;

/// Each tag's `(step, value)` points, in the order the reader returns them.
type Curves = BTreeMap<String, Vec<(i64, f64)>>;

fn venv_python() -> PathBuf {
    let path = repo().join(".venv/bin/python");
    assert!(
        path.is_file(),
        "the Python environment {} does not exist: {PY_SETUP}",
        path.display()
    );
    path
}

/// The curves TensorBoard's reader finds in `run/tb`.
fn read_curves(run: &Path) -> Curves {
    let tb = run.join("tb");
    let out = Command::new(venv_python())
        .args(["-c", READER, arg(&tb)])
        .output()
        .expect("running the venv's python");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        out.status.success(),
        "TensorBoard's reader failed on {}:\n{stderr}",
        tb.display()
    );
    let json: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap_or_else(|e| {
        panic!(
            "the reader printed no JSON ({e}):\n{}\n{stderr}",
            String::from_utf8_lossy(&out.stdout)
        )
    });
    json.as_object()
        .expect("an object of tags")
        .iter()
        .map(|(tag, points)| {
            let points = points
                .as_array()
                .expect("a list of points")
                .iter()
                .map(|p| (p[0].as_i64().expect("a step"), p[1].as_f64().expect("a value")))
                .collect();
            (tag.clone(), points)
        })
        .collect()
}

/// Runs `gprl train ARGS`, asserts it succeeds, and returns its output (stdout and stderr).
fn gprl_train(args: &[&str]) -> String {
    let mut cmd = Command::new(bins!().gprl);
    cmd.arg("train").args(args);
    let mut p = Proc::spawn("gprl train", cmd);
    let status = p.wait(Duration::from_secs(120));
    assert!(status.success(), "gprl train {args:?} failed: {status}\n{}", p.dump());
    p.output()
}

/// The columns of `run/history.csv` by name, one value per generation.
fn history(run: &Path) -> BTreeMap<String, Vec<f64>> {
    let text = std::fs::read_to_string(run.join("history.csv")).expect("history.csv");
    let mut lines = text.lines();
    let names: Vec<&str> = lines.next().expect("a header").split(',').collect();
    let mut columns: BTreeMap<String, Vec<f64>> = names.iter().map(|n| (n.to_string(), Vec::new())).collect();
    for line in lines {
        for (name, field) in names.iter().zip(line.split(',')) {
            columns.get_mut(*name).unwrap().push(field.parse().expect("a number"));
        }
    }
    columns
}

/// `x` as TensorBoard stores it (`float32`), back as a double.
fn f32_of(x: f64) -> f64 {
    f64::from(x as f32)
}

/// The values of `tag`, asserting one point per generation at steps 0..=G in order.
fn values(curves: &Curves, tag: &str) -> Vec<f64> {
    let points = curves
        .get(tag)
        .unwrap_or_else(|| panic!("no {tag} curve among {:?}", curves.keys()));
    let steps: Vec<i64> = points.iter().map(|p| p.0).collect();
    assert_eq!(steps, (0..=GENERATIONS).collect::<Vec<_>>(), "{tag}: steps");
    points.iter().map(|p| p.1).collect()
}

/// Checks the curves of the finished run in `run` against its own files.
fn check(run: &Path) -> Curves {
    let curves = read_curves(run);
    let mut tags: Vec<&str> = curves.keys().map(String::as_str).collect();
    tags.sort_unstable();
    let mut want = TAGS.to_vec();
    want.sort_unstable();
    assert_eq!(tags, want, "the tags of {}", run.display());
    let h = history(run);
    for (tag, column) in [
        ("score/best_mean", "best_mean"),
        ("score/population_mean", "population_mean"),
        ("front/size", "front_size"),
        ("complexity/best", "best_complexity"),
        ("episodes/total", "total_episodes"),
    ] {
        let want: Vec<f64> = h[column].iter().copied().map(f32_of).collect();
        assert_eq!(values(&curves, tag), want, "{tag} against history.csv's {column}");
    }
    // The pick rule on the last generation's survivors chose the returned policy.
    let policy: serde_json::Value =
        serde_json::from_slice(&std::fs::read(run.join("policy.json")).expect("policy.json")).unwrap();
    let picks = values(&curves, "complexity/pick");
    assert_eq!(
        picks.last().copied(),
        policy["complexity"].as_f64(),
        "the last pick's complexity"
    );
    for tag in ["workers/utilisation", "episodes/fraction_of_plan"] {
        let v = values(&curves, tag);
        assert!(v.iter().all(|x| (0.0..=1.0).contains(x)), "{tag} outside [0, 1]: {v:?}");
    }
    assert_eq!(
        values(&curves, "episodes/fraction_of_plan").last(),
        Some(&1.0),
        "the plan is spent at the end"
    );
    assert!(values(&curves, "speed/episodes_per_second").iter().all(|&r| r > 0.0));
    curves
}

/// Appends to `file` an event for `generation` with made-up values (-1 everywhere).
fn append_orphan_generation(file: &Path, generation: u32) {
    use std::io::Write;
    let report = GenerationReport {
        generation,
        generations: GENERATIONS as u32,
        episodes: 1,
        planned_episodes: 1,
        episodes_per_second: -1.0,
        steps_per_second: -1.0,
        best_mean: -1.0,
        best_complexity: 1000,
        front_size: 1000,
        generation_episodes_per_second: -1.0,
        evaluator_status: None,
        population_mean: -1.0,
        pick_complexity: 1000,
        utilisation: Some(-1.0),
    };
    let mut bytes = Vec::new();
    tensorboard::frame_event(&tensorboard::generation_event(&report, 0.0), &mut bytes);
    let mut f = std::fs::OpenOptions::new()
        .append(true)
        .open(file)
        .expect("open the event file");
    f.write_all(&bytes).expect("append to the event file");
}

/// The event files in `run/tb`.
fn event_files(run: &Path) -> Vec<PathBuf> {
    let mut files: Vec<PathBuf> = std::fs::read_dir(run.join("tb"))
        .map(|d| d.map(|e| e.expect("a directory entry").path()).collect())
        .unwrap_or_default();
    files.sort();
    files
}

#[test]
fn tensorboard_reads_one_value_per_generation_and_a_resumed_run_continues_the_curves() {
    let _serial = serial();
    let dir = scratch(env!("CARGO_TARGET_TMPDIR"), "tensorboard");
    let cfg = write(&dir, "small.toml", SMALL_CARTPOLE);
    let full = dir.join("full");
    gprl_train(&["--config", arg(&cfg), "--out", arg(&full), "--threads", "2"]);
    let files = event_files(&full);
    assert_eq!(files.len(), 1, "{files:?}");
    let name = files[0].file_name().unwrap().to_string_lossy().into_owned();
    assert!(name.starts_with("events.out.tfevents."), "{name}");
    let uninterrupted = check(&full);
    // The embedded threads time their batches: some of that time was busy.
    let busy = values(&uninterrupted, "workers/utilisation");
    assert!(busy.iter().any(|&u| u > 0.0), "slots never busy: {busy:?}");

    // Stopped after generation 2 and resumed: a second file, the same curves. The first session's file also
    // gets a made-up generation 3, as a session killed after logging it (before its checkpoint was on disk)
    // leaves: the resumed session's restart marker makes the reader drop it.
    let cut = dir.join("cut");
    gprl_train(&[
        "--config",
        arg(&cfg),
        "--out",
        arg(&cut),
        "--threads",
        "2",
        "--stop-after-generations",
        "2",
    ]);
    let files = event_files(&cut);
    assert_eq!(files.len(), 1);
    append_orphan_generation(&files[0], 3);
    gprl_train(&["--resume", arg(&cut), "--threads", "1"]);
    let files = event_files(&cut);
    assert_eq!(files.len(), 2, "{files:?}");
    let resumed = check(&cut);
    for tag in DETERMINISTIC {
        assert_eq!(resumed[tag], uninterrupted[tag], "{tag}: resumed against uninterrupted");
    }

    // The distributed evaluator (here with in-process slots only) estimates its utilisation too; same curves.
    let local = dir.join("local");
    gprl_train(&["--config", arg(&cfg), "--out", arg(&local), "--local-workers", "2"]);
    let distributed = check(&local);
    assert_same_front(&full, &local);
    for tag in DETERMINISTIC {
        assert_eq!(
            distributed[tag], uninterrupted[tag],
            "{tag}: distributed against embedded"
        );
    }

    // The log changes nothing: without it, or when it cannot be written (a warning), the run is the same.
    let off = dir.join("off");
    gprl_train(&[
        "--config",
        arg(&cfg),
        "--out",
        arg(&off),
        "--threads",
        "2",
        "--no-tensorboard",
    ]);
    assert!(
        !off.join("tb").exists(),
        "--no-tensorboard wrote {}",
        off.join("tb").display()
    );
    assert_same_front(&full, &off);
    let blocked = dir.join("blocked");
    std::fs::create_dir_all(&blocked).unwrap();
    write(&blocked, "tb", "a file where the log's directory would go");
    let output = gprl_train(&["--config", arg(&cfg), "--out", arg(&blocked), "--threads", "2"]);
    assert!(
        output.contains("cannot write the TensorBoard log") && output.contains("the run goes on without it"),
        "no warning:\n{output}"
    );
    assert_same_front(&full, &blocked);
    let _ = std::fs::remove_dir_all(&dir);
}

/// The body of `GET path` from the HTTP server on `127.0.0.1:port`, or `None` while it does not answer 200.
fn http_get(port: u16, path: &str) -> Option<String> {
    use std::io::{Read, Write};
    let mut stream = std::net::TcpStream::connect(("127.0.0.1", port)).ok()?;
    stream.set_read_timeout(Some(Duration::from_secs(10))).ok()?;
    write!(stream, "GET {path} HTTP/1.0\r\nHost: 127.0.0.1\r\n\r\n").ok()?;
    let mut response = String::new();
    stream.read_to_string(&mut response).ok()?;
    let (head, body) = response.split_once("\r\n\r\n")?;
    // The status line: `HTTP/1.x 200 OK`.
    (head.split(' ').nth(1) == Some("200")).then(|| body.to_string())
}

#[test]
fn the_tensorboard_server_shows_every_run_of_the_directory_side_by_side() {
    let _serial = serial();
    let dir = scratch(env!("CARGO_TARGET_TMPDIR"), "tensorboard-serve");
    let cfg = write(&dir, "small.toml", SMALL_CARTPOLE);
    let runs = dir.join("runs");
    for (name, seed) in [("a", "7"), ("b", "8")] {
        gprl_train(&["--config", arg(&cfg), "--out", arg(&runs.join(name)), "--seed", seed]);
    }
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .expect("a free port")
        .port();
    let tensorboard = repo().join(".venv/bin/tensorboard");
    assert!(
        tensorboard.is_file(),
        "{} does not exist: {PY_SETUP}",
        tensorboard.display()
    );
    let mut cmd = Command::new(tensorboard);
    cmd.args([
        "--logdir",
        arg(&runs),
        "--host",
        "127.0.0.1",
        "--port",
        &port.to_string(),
    ]);
    let mut server = Proc::spawn("tensorboard", cmd);
    // It loads the directory in the background: bounded polling until both runs are there.
    let deadline = std::time::Instant::now() + Duration::from_secs(90);
    let listed = loop {
        let runs = http_get(port, "/data/runs").unwrap_or_default();
        if runs.contains("a/tb") && runs.contains("b/tb") {
            break runs;
        }
        assert!(
            std::time::Instant::now() < deadline,
            "tensorboard did not list both runs: {runs}\n{}",
            server.output()
        );
        std::thread::sleep(Duration::from_millis(250));
    };
    for name in ["a", "b"] {
        let want = values(&read_curves(&runs.join(name)), "score/best_mean");
        let run = format!("{name}%2Ftb");
        // Its points come as [wall_time, step, value].
        let points: Vec<(i64, f64)> = loop {
            let body = http_get(
                port,
                &format!("/data/plugin/scalars/scalars?run={run}&tag=score%2Fbest_mean"),
            );
            let json: serde_json::Value = body.and_then(|b| serde_json::from_str(&b).ok()).unwrap_or_default();
            let points: Vec<(i64, f64)> = json
                .as_array()
                .map(|a| {
                    a.iter()
                        .map(|p| (p[1].as_i64().unwrap_or(-1), p[2].as_f64().unwrap_or(f64::NAN)))
                        .collect()
                })
                .unwrap_or_default();
            if points.len() as i64 > GENERATIONS || std::time::Instant::now() >= deadline {
                break points;
            }
            std::thread::sleep(Duration::from_millis(250));
        };
        let got: Vec<i64> = points.iter().map(|p| p.0).collect();
        assert_eq!(
            got,
            (0..=GENERATIONS).collect::<Vec<_>>(),
            "run {name} as served (runs: {listed})"
        );
        let served: Vec<f32> = points.iter().map(|p| p.1 as f32).collect();
        let read: Vec<f32> = want.iter().map(|&v| v as f32).collect();
        assert_eq!(served, read, "run {name}: the server against the reader");
    }
    drop(server);
    let _ = std::fs::remove_dir_all(&dir);
}
