//! The live page and the event log end to end: a real headless Chromium (the distribution's, driven through its
//! chromedriver) opens the page of a running `gprl train --http` and of `gprl show --http`, and `events.jsonl`
//! records a run with a killed worker. Where the browser is not installed the browser tests say so and skip.

use std::io::{Read, Write};
use std::path::Path;
use std::process::Command;
use std::time::{Duration, Instant};

use gprl_tests::webdriver::Browser;
use gprl_tests::{Proc, arg, bins, port_of, scratch, serial, start_worker, write};
use serde_json::Value;

const TMP: &str = env!("CARGO_TARGET_TMPDIR");

/// A run of 10 ms episodes, about 0.2 s a generation on one slot: slow enough for the page to be seen changing.
const SLOW_RUN: &str = "seed = 1\n\
[env]\nid = \"gprl-test/Sleep10ms-v0\"\nimplementation = \"gprl-test\"\n\
[evolution]\nmu = 8\nlambda = 8\ngenerations = 12\n\
[ucb]\nk = 4\n\
[schedule]\nsteps = []\nlast = 2\n\
[test]\nepisodes = 8\n";

/// A CartPole run long enough for a worker to be killed in the middle of it.
const WATCHED_CARTPOLE: &str = "seed = 11\n\
[env]\nid = \"CartPole-v1\"\n\
[evolution]\nmu = 24\nlambda = 24\ngenerations = 30\n\
[ucb]\nk = 8\n\
[schedule]\nlast = 6\n\
[test]\nepisodes = 40\n";

/// What the page shows, read in the browser: status, generations drawn, front points, points of the best-mean
/// curve.
const READ_PAGE: &str = "const b = document.body.dataset; \
    const best = document.querySelector('#curves path.best'); \
    return [b.status, Number(b.generations), document.querySelectorAll('#front circle.pt').length, \
            best ? Number(best.dataset.n) : 0];";

/// The page's figures.
#[derive(Clone, Debug, PartialEq)]
struct Seen {
    /// `data-status` of the body.
    status: String,
    /// Generations on the curves.
    generations: u64,
    /// Points of the current front.
    front: u64,
    /// Points of the best-mean curve.
    curve: u64,
}

fn read_page(b: &Browser) -> Seen {
    let v = b.execute(READ_PAGE);
    Seen {
        status: v[0].as_str().unwrap_or("").to_string(),
        generations: v[1].as_u64().unwrap_or(0),
        front: v[2].as_u64().unwrap_or(0),
        curve: v[3].as_u64().unwrap_or(0),
    }
}

/// The browser, or `None` after printing why this machine cannot run the test.
fn browser(dir: &Path) -> Option<Browser> {
    match Browser::start(&dir.join("profile")) {
        Ok(b) => Some(b),
        Err(why) => {
            println!("SKIPPED: no browser for the page tests: {why}");
            None
        }
    }
}

/// The address in a `page on http://ADDR/` line.
fn page_url(line: &str) -> String {
    let url = line
        .split("page on ")
        .nth(1)
        .expect("page line")
        .split_whitespace()
        .next()
        .unwrap();
    url.to_string()
}

/// Starts `gprl train` of `cfg` into `out` for remote workers only, with its page: the coordinator, the page's
/// URL and the port workers connect to.
fn watched_remote_run(cfg: &Path, out: &Path) -> (Proc, String, u16) {
    let mut cmd = Command::new(bins!().gprl);
    cmd.args(["train", "--config", arg(cfg), "--out", arg(out), "--local-workers", "0"])
        .args(["--listen", "127.0.0.1:0", "--http", "127.0.0.1:0"]);
    let mut coordinator = Proc::spawn("coordinator", cmd);
    let url = page_url(&coordinator.wait_for_line("page on http://", Duration::from_secs(30)));
    let port = port_of(&coordinator.wait_for_line("listening on", Duration::from_secs(30)));
    (coordinator, url, port)
}

/// Asserts the browser's console logged no error (a script error, a failed request).
fn assert_no_js_errors(b: &Browser) {
    let errors: Vec<Value> = b.logs().into_iter().filter(|e| e["level"] == "SEVERE").collect();
    assert!(errors.is_empty(), "the page logged errors: {errors:#?}");
}

/// Asserts the page's charts are legible (`when`: the window, for the message): every chart text is drawn at 11
/// px or more on the screen (on 61d0e47 the front's was 7 px in an 800 px window, its chart scaled down), and no
/// axis label overlaps a tick label.
fn assert_legible_charts(b: &Browser, when: &str) {
    let v = b.execute(
        "const small = [], overlaps = [];          for (const svg of document.querySelectorAll('#front svg, #curves svg, #bandit svg, #archive svg')) {            const k = svg.getBoundingClientRect().width / svg.viewBox.baseVal.width;            for (const t of svg.querySelectorAll('text')) {              const px = parseFloat(getComputedStyle(t).fontSize) * k;              if (px < 11) small.push(t.textContent + ': ' + px.toFixed(1) + ' px'); }            const box = (t) => t.getBoundingClientRect();            const meet = (a, c) => a.left < c.right && c.left < a.right && a.top < c.bottom && c.top < a.bottom;            for (const l of svg.querySelectorAll('text.xlabel, text.ylabel'))              for (const t of svg.querySelectorAll('text.xtick, text.ytick'))                if (meet(box(l), box(t))) overlaps.push(l.textContent + ' over ' + t.textContent); }          return [small, overlaps, document.querySelectorAll('#front svg text, #curves svg text').length];",
    );
    assert!(v[2].as_u64().unwrap() > 10, "the charts have text {when}: {v}");
    assert_eq!(v[0], serde_json::json!([]), "chart text smaller than 11 px {when}");
    assert_eq!(v[1], serde_json::json!([]), "axis labels over tick labels {when}");
}

/// Policies `front.json` of `dir` lists.
fn front_len(dir: &Path) -> u64 {
    let text = std::fs::read_to_string(dir.join("front.json")).expect("front.json");
    let v: Value = serde_json::from_str(&text).unwrap();
    v["front"].as_array().unwrap().len() as u64
}

/// Polls the page until `done` holds for what it shows (at most `limit`), returning every distinct view seen.
fn watch(b: &Browser, limit: Duration, done: impl Fn(&Seen) -> bool) -> Vec<Seen> {
    let deadline = Instant::now() + limit;
    let mut seen: Vec<Seen> = Vec::new();
    loop {
        let now = read_page(b);
        if seen.last() != Some(&now) {
            seen.push(now.clone());
        }
        if done(&now) {
            return seen;
        }
        assert!(
            Instant::now() < deadline,
            "the page did not get there in {limit:?}: {seen:?}\nconsole: {:#?}",
            b.logs()
        );
        std::thread::sleep(Duration::from_millis(30));
    }
}

#[test]
fn the_live_page_follows_a_run_and_the_show_page_shows_it_after() {
    let _guard = serial();
    let dir = scratch(TMP, "web-live");
    let Some(b) = browser(&dir) else { return };
    let cfg = write(&dir, "run.toml", SLOW_RUN);
    let out = dir.join("run");
    // Remote workers only: the run waits for the worker started once the page is open.
    let (mut coordinator, url, port) = watched_remote_run(&cfg, &out);
    b.goto(&url);
    let first = watch(&b, Duration::from_secs(30), |s| s.status == "starting");
    assert_eq!(
        first.last().unwrap().generations,
        0,
        "no generation before a worker came: {first:?}"
    );

    let mut worker = start_worker(bins!(), "w", port, &["--slots", "1", "--test-envs"]);
    let seen = watch(&b, Duration::from_secs(120), |s| s.status == "finished");
    coordinator.assert_success(Duration::from_secs(60));
    worker.assert_success(Duration::from_secs(30));
    let last = seen.last().unwrap().clone();
    // Every generation, 0 to 12, on the curves; the page changed while the run went on, not only at its end.
    assert_eq!(last.generations, 13, "{seen:?}");
    assert_eq!(last.curve, 13, "{seen:?}");
    let middle = seen
        .iter()
        .filter(|s| s.generations > 0 && s.generations < 13 && s.front > 0)
        .count();
    assert!(
        middle >= 2,
        "the front and curves were seen changing during the run: {seen:?}"
    );
    assert_eq!(last.front, front_len(&out), "the final front is front.json's: {seen:?}");
    assert_no_js_errors(&b);

    // The same run's page from its files.
    let archive = write(&out, "archive.json", ARCHIVE);
    let mut show = Command::new(bins!().gprl);
    show.args(["show", arg(&out), "--http", "127.0.0.1:0"]);
    let mut shown = Proc::spawn("gprl show", show);
    let url = page_url(&shown.wait_for_line("page on http://", Duration::from_secs(30)));
    b.set_window(1000, 1600);
    b.goto(&url);
    let seen = watch(&b, Duration::from_secs(30), |s| s.status == "finished");
    b.execute("document.getElementById('archive-panel').scrollIntoView(); return 0;");
    b.screenshot(&dir.join("archive-1000.png"));
    let last = seen.last().unwrap();
    assert_eq!((last.generations, last.curve), (13, 13), "{seen:?}");
    assert_eq!(last.front, front_len(&out), "{seen:?}");
    // The heatmap as archive.svg draws it (on 61d0e47: another palette, no scale, no y ticks, no mark on a chosen
    // policy that is not its cell's best): the lowest best mean (12.5, cell [0, 0]) dark blue, the highest (200,
    // cell [4, 5]) yellow, a scale of 20 bands labelled 12.5 to 200, ticks at both features' ends and middles, and
    // the chosen #3, second in cell [0, 0], crossed there.
    let heat = b.execute(
        "const q = (s) => Array.from(document.querySelectorAll('#archive ' + s));          const fill = (t) => q('rect.cell').find((r) => r.querySelector('title').textContent.startsWith(t)).getAttribute('fill');          const mark = document.querySelector('#archive g.chosen-mark');          return [fill('cell [0, 0]'), fill('cell [4, 5]'), q('g.scale rect').length,                  q('text.scale-lo').map((t) => t.textContent), q('text.scale-hi').map((t) => t.textContent),                  q('text.ytick').map((t) => t.textContent), q('text.xtick').map((t) => t.textContent),                  mark ? mark.dataset.cell : null];",
    );
    assert_eq!(heat[0], "rgb(68, 1, 84)", "{heat}");
    assert_eq!(heat[1], "rgb(253, 231, 37)", "{heat}");
    assert_eq!(heat[2], 20, "{heat}");
    assert_eq!(heat[3], serde_json::json!(["12.5"]), "{heat}");
    assert_eq!(heat[4], serde_json::json!(["200"]), "{heat}");
    assert_eq!(heat[5], serde_json::json!(["-0.210", "0.00", "0.210"]), "{heat}");
    assert_eq!(heat[6], serde_json::json!(["-2.40", "0.00", "2.40"]), "{heat}");
    assert_eq!(heat[7], "0,0", "{heat}");
    // The hand-written archive: three occupied cells of a 10 × 10 grid, the chosen one outlined.
    let cells = b.execute(
        "return [document.querySelectorAll('#archive rect.cell').length, document.getElementById('archive-panel').hidden, \
         document.querySelector('#archive rect.cell title').textContent];",
    );
    assert_eq!(cells[0], 3, "{cells}");
    assert_eq!(cells[1], false, "{cells}");
    assert!(
        cells[2]
            .as_str()
            .unwrap()
            .contains("cell [0, 0]: 2 member(s); best #7 mean 12.5"),
        "{cells}"
    );
    assert_no_js_errors(&b);
    shown.kill();
    std::fs::remove_file(archive).unwrap();

    // The page changes no result: the same run without it gives the same front.
    let plain = dir.join("plain");
    let mut cmd = Command::new(bins!().gprl);
    cmd.args(["train", "--config", arg(&cfg), "--out", arg(&plain)]).args([
        "--listen",
        "127.0.0.1:0",
        "--test-envs",
        "--local-workers",
        "1",
    ]);
    Proc::spawn("run without the page", cmd).assert_success(Duration::from_secs(120));
    gprl_tests::assert_same_front(&out, &plain);
}

/// A MAP-Elites archive in the shape `archive.json` has: two features of 10 bins, three occupied cells, the chosen
/// policy the second of its cell.
const ARCHIVE: &str = r#"{"format":1,"generation":30,
 "features":[{"name":"x","index":0,"low":-2.4,"high":2.4,"bins":10},{"name":"theta","index":2,"low":-0.21,"high":0.21,"bins":10}],
 "cells":[
  {"cell":[0,0],"members":[{"id":3,"mean":10.0,"episodes":4,"complexity":3,"formula":"action = x > 0"},
                           {"id":7,"mean":12.5,"episodes":6,"complexity":5,"formula":"action = theta > x"}]},
  {"cell":[4,5],"members":[{"id":11,"mean":200.0,"episodes":20,"complexity":1,"formula":"action = theta_dot > 0"}]},
  {"cell":[9,2],"members":[{"id":12,"mean":50.0,"episodes":8,"complexity":9,"formula":"action = x_dot > theta"}]},
  {"cell":[3,3],"members":[]}],
 "chosen":3}"#;

/// One HTTP/1.0 GET of `path` on loopback port `port` with `headers`; the whole answer.
fn get(port: u16, path: &str, headers: &str) -> String {
    let mut s = std::net::TcpStream::connect(("127.0.0.1", port)).unwrap();
    s.set_read_timeout(Some(Duration::from_secs(10))).unwrap();
    write!(s, "GET {path} HTTP/1.0\r\nHost: x\r\n{headers}\r\n").unwrap();
    let mut answer = String::new();
    let _ = s.read_to_string(&mut answer);
    answer
}

#[test]
fn the_page_says_the_run_waits_for_workers_while_it_has_none() {
    let _guard = serial();
    let dir = scratch(TMP, "web-waiting");
    let Some(b) = browser(&dir) else { return };
    let cfg = write(&dir, "small.toml", gprl_tests::SMALL_CARTPOLE);
    let out = dir.join("run");
    // A native environment and remote workers only: the run starts at once and its first batch waits.
    let (mut coordinator, url, port) = watched_remote_run(&cfg, &out);
    b.goto(&url);
    // On 61d0e47 the page said "running" here.
    let seen = watch(&b, Duration::from_secs(30), |s| s.status == "waiting for workers");
    assert_eq!(seen.last().unwrap().generations, 0, "{seen:?}");
    let summary = b.execute("return document.getElementById('summary').textContent;");
    assert!(
        summary.as_str().unwrap().contains("status: waiting for workers"),
        "{summary}"
    );
    b.screenshot(&dir.join("waiting.png"));
    // Two seconds more of waiting, then the worker: generation 0's rate counts from it, not from the start (on
    // 61d0e47 its 56 episodes were over the wait: at most 56 / 2 = 28 ep/s).
    let waited_from = Instant::now();
    std::thread::sleep(Duration::from_secs(2));
    let waited = waited_from.elapsed().as_secs_f64();
    let mut worker = start_worker(bins!(), "gpu-box", port, &["--slots", "2"]);
    let seen = watch(&b, Duration::from_secs(120), |s| s.status == "finished");
    coordinator.assert_success(Duration::from_secs(60));
    worker.assert_success(Duration::from_secs(30));
    assert!(
        !seen
            .iter()
            .any(|s| s.status == "waiting for workers" && s.generations > 0),
        "it waited only before the worker came: {seen:?}"
    );
    // The worker and the coordinator name the worker by its --name and say which id is the session's (on
    // 61d0e47 the worker logged `registered with URL as w1-…`, as if w1-… were its name).
    let told = worker.output();
    assert!(told.contains("as worker gpu-box, session w"), "{told}");
    let heard = coordinator.output();
    assert!(heard.contains("worker gpu-box (Rust, session w"), "{heard}");
    let line = heard
        .lines()
        .find(|l| l.starts_with("gen 0/"))
        .unwrap_or_else(|| panic!("{heard}"));
    // `gen 0/6 (ETA …)  episodes 56  35 ep/s  …`
    let episodes: f64 = line
        .split("episodes ")
        .nth(1)
        .and_then(|t| t.split_whitespace().next())
        .unwrap()
        .parse()
        .unwrap();
    let rate: f64 = line
        .split(" ep/s")
        .next()
        .and_then(|t| t.split_whitespace().last())
        .unwrap()
        .parse()
        .unwrap();
    assert!(
        rate > episodes / waited,
        "generation 0's {rate} ep/s counts the {waited:.1} s without a worker: {line}"
    );
    assert_no_js_errors(&b);
}

#[test]
fn a_page_on_an_open_address_needs_the_runs_token() {
    let _guard = serial();
    let dir = scratch(TMP, "web-token");
    let cfg = write(&dir, "small.toml", gprl_tests::SMALL_CARTPOLE);
    let out = dir.join("run");
    gprl_tests::train_embedded(bins!(), &["--config", arg(&cfg), "--out", arg(&out), "--threads", "2"]);
    let mut show = Command::new(bins!().gprl);
    show.args(["show", arg(&out), "--http", "0.0.0.0:0"]);
    let mut shown = Proc::spawn("gprl show", show);
    let warned = shown.wait_for_line("needs the run's token", Duration::from_secs(30));
    let line = shown.wait_for_line("page on http://", Duration::from_secs(30));
    let url = page_url(&line);
    let port: u16 = url
        .trim_end_matches('/')
        .rsplit(':')
        .next()
        .unwrap()
        .parse()
        .expect("a port");
    // The warning names the port the page got, not the 0 that was asked for (on 61d0e47: "HOST:0").
    assert!(warned.contains(&format!("http://HOST:{port}/?token=TOKEN")), "{warned}");
    let token = std::fs::read_to_string(out.join("worker-token")).expect("a generated token");
    let token = token.trim();
    let refused = get(port, "/", "");
    assert!(refused.starts_with("HTTP/1.0 401"), "{refused}");
    assert!(refused.contains("needs the run's token"), "{refused}");
    let wrong = get(port, "/state?token=nope", "");
    assert!(wrong.starts_with("HTTP/1.0 401"), "{wrong}");
    let opened = get(port, &format!("/?token={token}"), "");
    assert!(opened.starts_with("HTTP/1.0 200"), "{opened}");
    assert!(
        opened.contains(&format!(
            "set-cookie: gprl_token={token}; Path=/; HttpOnly; SameSite=Strict"
        )),
        "{opened}"
    );
    let state = get(port, "/state", &format!("Cookie: gprl_token={token}\r\n"));
    assert!(state.starts_with("HTTP/1.0 200"), "{state}");
    assert!(state.contains("\"status\":\"finished\""), "{state}");
    let bearer = get(port, "/app.js", &format!("Authorization: Bearer {token}\r\n"));
    assert!(bearer.starts_with("HTTP/1.0 200"), "{bearer}");
    shown.kill();
}

#[test]
fn the_page_of_an_interrupted_run_shows_its_front_from_the_checkpoint() {
    let _guard = serial();
    let dir = scratch(TMP, "web-stopped");
    let cfg = write(&dir, "small.toml", gprl_tests::SMALL_CARTPOLE);
    let out = dir.join("run");
    gprl_tests::train_embedded(
        bins!(),
        &[
            "--config",
            arg(&cfg),
            "--out",
            arg(&out),
            "--threads",
            "2",
            "--stop-after-generations",
            "2",
        ],
    );
    let mut show = Command::new(bins!().gprl);
    show.args(["show", arg(&out), "--http", "127.0.0.1:0"]);
    let mut shown = Proc::spawn("gprl show", show);
    let url = page_url(&shown.wait_for_line("page on http://", Duration::from_secs(30)));
    let port: u16 = url
        .trim_end_matches('/')
        .rsplit(':')
        .next()
        .unwrap()
        .parse()
        .expect("a port");
    let answer = get(port, "/state", "");
    let (_, body) = answer.split_once("\r\n\r\n").expect("a body");
    let state: Value = serde_json::from_str(body).unwrap_or_else(|e| panic!("{e}: {body}"));
    shown.kill();
    assert_eq!(state["status"], "stopped", "{state}");
    assert_eq!(state["ended"], true);
    let generations: Vec<u64> = state["history"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| p["generation"].as_u64().unwrap())
        .collect();
    assert_eq!(generations, [0, 1, 2]);
    let front = state["front"].as_array().unwrap();
    assert!(!front.is_empty(), "{state}");
    assert!(
        front
            .iter()
            .all(|p| p["formula"].as_str().is_some_and(|f| f.starts_with("action = "))),
        "{state}"
    );
    // The log of the stopped session ends with its stop after generation 2.
    let log = events(&out);
    assert_eq!(log.last().unwrap()["event"], "run_stopped");
    assert_eq!(log.last().unwrap()["generation"], 2);
}

/// The events of `dir/events.jsonl`, each line checked to be an object with a time, an event and a generation.
fn events(dir: &Path) -> Vec<Value> {
    let text = std::fs::read_to_string(dir.join("events.jsonl")).expect("events.jsonl");
    text.lines()
        .map(|l| {
            let v: Value = serde_json::from_str(l).unwrap_or_else(|e| panic!("{e}: {l}"));
            assert!(
                v["time"].as_str().is_some_and(|t| t.ends_with('Z') && t.len() == 24),
                "{l}"
            );
            assert!(v["event"].is_string() && v.get("generation").is_some(), "{l}");
            v
        })
        .collect()
}

#[test]
fn the_event_log_holds_every_event_of_a_run_with_a_killed_worker() {
    let _guard = serial();
    let dir = scratch(TMP, "web-events");
    let cfg = write(&dir, "run.toml", WATCHED_CARTPOLE);
    let out = dir.join("run");
    let (mut coordinator, port) = gprl_tests::start_remote_run(bins!(), &cfg, &out, &["--heartbeat-ms", "200"]);
    let mut victim = start_worker(bins!(), "victim", port, &["--slots", "2"]);
    let mut survivor = start_worker(bins!(), "survivor", port, &["--slots", "1"]);
    coordinator.wait_for_line("gen 2", Duration::from_secs(60));
    victim.kill();
    coordinator.assert_success(Duration::from_secs(120));
    survivor.assert_success(Duration::from_secs(30));
    let log = events(&out);
    let names: Vec<&str> = log.iter().map(|v| v["event"].as_str().unwrap()).collect();
    // Workers may join before the engine starts (the run waits for them), nothing else may come first.
    let first = names.iter().find(|n| !n.starts_with("worker_"));
    assert_eq!(first, Some(&"run_started"), "{names:?}");
    assert_eq!(names.last(), Some(&"run_finished"), "{names:?}");
    let generations: Vec<u64> = log
        .iter()
        .filter(|v| v["event"] == "generation_done")
        .map(|v| v["generation"].as_u64().unwrap())
        .collect();
    assert_eq!(
        generations,
        (0..=30).collect::<Vec<u64>>(),
        "one event per generation, in order"
    );
    // Checkpoints coalesce when the disk is slower than a generation, but the last one is always written.
    let checkpoints: Vec<u64> = log
        .iter()
        .filter(|v| v["event"] == "checkpoint_written")
        .map(|v| v["generation"].as_u64().unwrap())
        .collect();
    assert_eq!(checkpoints.last(), Some(&30), "{checkpoints:?}");
    assert!(checkpoints.windows(2).all(|w| w[0] < w[1]), "{checkpoints:?}");
    let joined: Vec<&str> = log
        .iter()
        .filter(|v| v["event"] == "worker_joined")
        .map(|v| v["worker"].as_str().unwrap())
        .collect();
    assert_eq!(joined.len(), 2, "{joined:?}");
    assert!(joined.contains(&"victim") && joined.contains(&"survivor"), "{joined:?}");
    let left: Vec<&Value> = log.iter().filter(|v| v["event"] == "worker_left").collect();
    assert_eq!(left.len(), 1, "only the victim left before the end: {left:?}");
    assert_eq!(left[0]["worker"], "victim");
    // It left while generation 3 or later was being evaluated (it was killed after generation 2's line).
    assert!(left[0]["generation"].as_u64().unwrap() >= 3, "{left:?}");
    let policy = std::fs::read_to_string(out.join("policy.json")).unwrap();
    let policy: Value = serde_json::from_str(&policy).unwrap();
    assert_eq!(log.last().unwrap()["policy"], policy["id"]);
    assert_eq!(log.last().unwrap()["test_mean"], policy["test_mean"]);
}

#[test]
fn the_page_rings_the_pick_and_shows_its_test_when_the_front_does_not_list_it() {
    let _guard = serial();
    let dir = scratch(TMP, "web-off-front");
    let Some(b) = browser(&dir) else { return };
    let out = dir.join("run");
    // A real pick off the front (as the pick's evaluation floor often makes in Acrobot): this short run returns
    // policy #285, which members with fewer episodes dominate. (`gprl show` checks front.json and policy.json
    // against the run, so they cannot be edited into this.)
    gprl_tests::train_embedded(
        bins!(),
        &[
            "--env",
            "Acrobot-v1",
            "--generations",
            "10",
            "--seed",
            "1",
            "--threads",
            "2",
            "--out",
            arg(&out),
        ],
    );
    let policy: Value = serde_json::from_str(&std::fs::read_to_string(out.join("policy.json")).unwrap()).unwrap();
    let front: Value = serde_json::from_str(&std::fs::read_to_string(out.join("front.json")).unwrap()).unwrap();
    let pick = policy["id"].as_u64().unwrap();
    assert!(
        front["front"]
            .as_array()
            .unwrap()
            .iter()
            .all(|e| e["id"] != pick && e["chosen"] == false),
        "the pick is off the front: {pick} {front}"
    );
    let mut show = Command::new(bins!().gprl);
    show.args(["show", arg(&out), "--http", "127.0.0.1:0"]);
    let mut shown = Proc::spawn("gprl show", show);
    // A narrow window, where text in scaled charts got small (7 px at 800 px wide).
    b.set_window(800, 1400);
    b.goto(&page_url(
        &shown.wait_for_line("page on http://", Duration::from_secs(30)),
    ));
    watch(&b, Duration::from_secs(30), |s| s.status == "finished" && s.front > 0);
    b.screenshot(&dir.join("acrobot-800.png"));
    assert_legible_charts(&b, "at 800 px");
    // Generation 0's population mean is far below every later generation's (Acrobot's random policies time
    // out at -500): the score axis spans generation 1 on and says what it leaves off (on 61d0e47 the axis went
    // down to it, and the curves that matter were a flat line at the top).
    let history = std::fs::read_to_string(out.join("history.csv")).unwrap();
    let header: Vec<&str> = history.lines().next().unwrap().split(',').collect();
    let column = header
        .iter()
        .position(|h| *h == "population_mean")
        .expect("a population_mean column");
    let first: f64 = history
        .lines()
        .nth(1)
        .unwrap()
        .split(',')
        .nth(column)
        .unwrap()
        .parse()
        .unwrap();
    let score = b.execute(
        "const f = document.querySelector('#curves figure'); const c = f.querySelector('.clipped');          return [c ? c.textContent : null,                  Math.min(...Array.from(f.querySelectorAll('text.ytick')).map((t) => Number(t.textContent)))];",
    );
    let note = score[0]
        .as_str()
        .unwrap_or_else(|| panic!("no note of what the score axis leaves off: {score}"));
    assert!(
        note.contains("population mean at generation 0") && note.contains("below"),
        "{note}"
    );
    let lowest = score[1].as_f64().unwrap();
    assert!(
        lowest > first + 50.0,
        "the score axis starts at {lowest}, generation 0's population mean is {first}"
    );
    b.set_window(1600, 1400);
    b.screenshot(&dir.join("acrobot-1600.png"));
    assert_legible_charts(&b, "at 1600 px");
    let seen = b.execute(
        "const r = document.querySelector('#front circle.pick'); \
         const p = document.querySelector('#front circle.off-front'); \
         return [r ? r.dataset.id : null, p ? p.dataset.id : null, \
                 r && p ? r.getAttribute('cx') === p.getAttribute('cx') && r.getAttribute('cy') === p.getAttribute('cy') : false, \
                 document.getElementById('formula').textContent];",
    );
    shown.kill();
    assert_eq!(seen[0], pick.to_string(), "the ring is on the pick: {seen}");
    assert_eq!(
        seen[1],
        pick.to_string(),
        "the pick is drawn apart from the front: {seen}"
    );
    assert_eq!(seen[2], true, "{seen}");
    let text = seen[3].as_str().unwrap();
    assert!(text.starts_with(&format!("chosen #{pick}")), "{text}");
    // policy.json's test, as the page writes numbers (three significant digits).
    let test = format!(
        "test {:.1} ± {:.1} over {} episodes",
        policy["test_mean"].as_f64().unwrap(),
        policy["test_std"].as_f64().unwrap(),
        policy["test_episodes"]
    );
    assert!(text.contains(&test), "{test}: {text}");
    assert!(
        text.contains("not on the front") && text.contains("min_evaluations"),
        "{text}"
    );
    assert!(text.contains("action = "), "the formula: {text}");

    // Whole-number axes (generation, complexity, policies) have whole ticks; ids and counts in the events list
    // are written in full.
    let page = b.execute(
        "return [Array.from(document.querySelectorAll('#curves text.xtick, #front text.xtick')).map((t) => t.textContent), \
                 Array.from(document.querySelectorAll('#events div')).map((d) => d.textContent).join('\\n'), \
                 getComputedStyle(document.querySelector('#events div')).whiteSpace];",
    );
    let ticks: Vec<&str> = page[0]
        .as_array()
        .unwrap()
        .iter()
        .map(|t| t.as_str().unwrap())
        .collect();
    assert!(!ticks.is_empty());
    assert!(ticks.iter().all(|t| t.parse::<i64>().is_ok()), "{ticks:?}");
    let events = page[1].as_str().unwrap();
    assert!(events.contains("front_size="), "{events}");
    for field in [" front_size=", " episodes=", " policy="] {
        for value in events.split(field).skip(1) {
            let value = value.split_whitespace().next().unwrap_or("");
            assert!(value.parse::<u64>().is_ok(), "{field}{value}: {events}");
        }
    }
    assert_eq!(page[2], "normal", "long events wrap instead of running off the edge");
    assert_no_js_errors(&b);
}

#[test]
fn the_page_says_it_is_loading_before_the_first_data() {
    let _guard = serial();
    let dir = scratch(TMP, "web-loading");
    let cfg = write(&dir, "small.toml", gprl_tests::SMALL_CARTPOLE);
    let out = dir.join("run");
    gprl_tests::train_embedded(bins!(), &["--config", arg(&cfg), "--out", arg(&out), "--threads", "2"]);
    let mut show = Command::new(bins!().gprl);
    show.args(["show", arg(&out), "--http", "127.0.0.1:0"]);
    let mut shown = Proc::spawn("gprl show", show);
    let url = page_url(&shown.wait_for_line("page on http://", Duration::from_secs(30)));
    let port: u16 = url.trim_end_matches('/').rsplit(':').next().unwrap().parse().unwrap();
    let html = get(port, "/", "");
    shown.kill();
    assert!(
        html.contains("<div id=\"summary\"><span>loading…</span></div>"),
        "{html}"
    );
}

/// A short MAP-Elites run: the grid spends `episodes` per offspring, more than the schedule's plan counts.
const MAP_ELITES_SHORT: &str = "seed = 3\n\
[env]\nid = \"MountainCarContinuous-v0\"\n\
[evolution]\nselection = \"map_elites\"\nmu = 8\nlambda = 12\ngenerations = 6\n\
[map_elites]\ninitial = 20\nnsga2_generations = 2\n\
[ucb]\nk = 4\n\
[schedule]\nsteps = []\nlast = 2\n\
[test]\nepisodes = 10\n";

#[test]
fn the_show_page_of_a_map_elites_run_plans_the_episodes_the_run_printed() {
    let _guard = serial();
    let dir = scratch(TMP, "web-map-elites-plan");
    let cfg = write(&dir, "run.toml", MAP_ELITES_SHORT);
    let out = dir.join("run");
    let mut cmd = Command::new(bins!().gprl);
    cmd.args(["train", "--config", arg(&cfg), "--out", arg(&out), "--threads", "2"]);
    let mut run = Proc::spawn("gprl train", cmd);
    let line = run.wait_for_line("planned episodes", Duration::from_secs(60));
    run.assert_success(Duration::from_secs(120));
    // `training … for 6 generations from generation 0 (N planned episodes, …)`.
    let printed: u64 = line
        .split(" planned episodes")
        .next()
        .and_then(|head| head.rsplit('(').next())
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("no plan in {line:?}"));
    let mut show = Command::new(bins!().gprl);
    show.args(["show", arg(&out), "--http", "127.0.0.1:0"]);
    let mut shown = Proc::spawn("gprl show", show);
    let url = page_url(&shown.wait_for_line("page on http://", Duration::from_secs(30)));
    let port: u16 = url.trim_end_matches('/').rsplit(':').next().unwrap().parse().unwrap();
    let answer = get(port, "/state", "");
    shown.kill();
    let (_, body) = answer.split_once("\r\n\r\n").expect("a body");
    let state: Value = serde_json::from_str(body).unwrap();
    assert_eq!(state["planned_episodes"], printed, "{}", state["planned_episodes"]);
    let last = state["history"].as_array().unwrap().last().unwrap().clone();
    assert_eq!(last["planned_episodes"], printed);
}
