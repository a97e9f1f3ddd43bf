//! Many hosts on one machine: network namespaces joined by veth pairs, the coordinator in one, Rust and Python
//! workers in others. One worker's link is cut mid-run, another's is taken down and restored after a pause;
//! the run must finish with the embedded run's `front.json`. Needs root and `ip netns` (the test says why it
//! is skipped otherwise).

use std::path::Path;
use std::process::Command;
use std::time::Duration;

use gprl_tests::{Proc, arg, assert_same_front, bins, port_of, py_worker, scratch, serial, write};

const TMP: &str = env!("CARGO_TARGET_TMPDIR");

/// A run long enough for the link events to land in its middle: 10 ms episodes (the `gprl-test` sleep
/// environment, served by workers started with `--test-envs`), about 0.25 s a generation on 3 slots.
const LINKS_SLEEP: &str = "seed = 5\n\
[env]\nid = \"gprl-test/Sleep10ms-v0\"\nimplementation = \"gprl-test\"\n\
[evolution]\nmu = 24\nlambda = 24\ngenerations = 12\n\
[ucb]\nk = 8\n\
[schedule]\nlast = 6\n\
[test]\nepisodes = 10\n";

/// The same shape through gymnasium's CartPole, for the Python workers.
const LINKS_GYMNASIUM: &str = "seed = 5\n\
[env]\nid = \"CartPole-v1\"\nimplementation = \"gymnasium\"\n\
[evolution]\nmu = 12\nlambda = 12\ngenerations = 40\n\
[ucb]\nk = 4\n\
[schedule]\nlast = 4\n\
[test]\nepisodes = 20\n";

fn ip(args: &[&str]) -> Result<(), String> {
    let out = Command::new("ip").args(args).output().map_err(|e| format!("ip: {e}"))?;
    if out.status.success() {
        Ok(())
    } else {
        Err(format!(
            "ip {}: {}",
            args.join(" "),
            String::from_utf8_lossy(&out.stderr).trim()
        ))
    }
}

/// A coordinator namespace and one namespace per worker, each joined to the coordinator's by its own veth
/// pair (10.77.N.1 on the coordinator's side, 10.77.N.2 on the worker's); removed on drop.
struct Hosts {
    /// The namespace names: the coordinator's first.
    names: Vec<String>,
}

impl Hosts {
    fn create(tag: &str, workers: usize) -> Result<Hosts, String> {
        let pid = std::process::id();
        let coordinator = format!("gprl-{tag}-{pid}-c");
        let mut hosts = Hosts {
            names: vec![coordinator.clone()],
        };
        ip(&["netns", "add", &coordinator])?;
        ip(&["-n", &coordinator, "link", "set", "lo", "up"])?;
        for n in 1..=workers {
            let name = format!("gprl-{tag}-{pid}-w{n}");
            ip(&["netns", "add", &name])?;
            hosts.names.push(name.clone());
            let (c_end, w_end) = (format!("gc{n}-{pid}"), format!("gw{n}-{pid}"));
            // Interface names are at most 15 bytes.
            let (c_end, w_end) = (
                c_end[..c_end.len().min(15)].to_string(),
                w_end[..w_end.len().min(15)].to_string(),
            );
            ip(&[
                "link",
                "add",
                &c_end,
                "netns",
                &coordinator,
                "type",
                "veth",
                "peer",
                "name",
                &w_end,
                "netns",
                &name,
            ])?;
            ip(&[
                "-n",
                &coordinator,
                "addr",
                "add",
                &format!("10.77.{n}.1/24"),
                "dev",
                &c_end,
            ])?;
            ip(&["-n", &name, "addr", "add", &format!("10.77.{n}.2/24"), "dev", &w_end])?;
            ip(&["-n", &coordinator, "link", "set", &c_end, "up"])?;
            ip(&["-n", &name, "link", "set", &w_end, "up"])?;
            ip(&["-n", &name, "link", "set", "lo", "up"])?;
        }
        Ok(hosts)
    }

    /// `cmd` to run inside namespace `i` (0: the coordinator's).
    fn command(&self, i: usize, program: &str) -> Command {
        let mut cmd = Command::new("ip");
        cmd.args(["netns", "exec", &self.names[i], program]);
        cmd
    }

    /// Takes worker `n`'s link down (`up = false`) or up again, on the worker's side.
    fn link(&self, n: usize, up: bool) {
        let pid = std::process::id();
        let end = format!("gw{n}-{pid}");
        let end = &end[..end.len().min(15)];
        ip(&["-n", &self.names[n], "link", "set", end, if up { "up" } else { "down" }]).expect("link change");
    }
}

impl Drop for Hosts {
    fn drop(&mut self) {
        // Deleting a namespace deletes its veth ends and their peers.
        for name in &self.names {
            let _ = ip(&["netns", "del", name]);
        }
    }
}

/// Whether namespaces can be made here; the reason if not.
fn netns_available() -> Result<(), String> {
    let probe = format!("gprl-probe-{}", std::process::id());
    ip(&["netns", "add", &probe])?;
    ip(&["netns", "del", &probe])
}

/// Starts `gprl train` in the coordinator's namespace, listening on all its addresses with a token.
fn start_coordinator(hosts: &Hosts, cfg: &Path, out: &Path, token: &Path) -> (Proc, u16) {
    let mut cmd = hosts.command(0, bins!().gprl);
    cmd.args(["train", "--config", arg(cfg), "--out", arg(out), "--local-workers", "0"])
        .args([
            "--listen",
            "0.0.0.0:0",
            "--token-file",
            arg(token),
            "--heartbeat-ms",
            "200",
        ]);
    let mut proc = Proc::spawn("coordinator", cmd);
    let port = port_of(&proc.wait_for_line("listening on", Duration::from_secs(30)));
    (proc, port)
}

#[test]
fn a_run_over_namespaced_hosts_survives_a_cut_and_a_paused_link() {
    let _guard = serial();
    if let Err(why) = netns_available() {
        eprintln!("skipped: network namespaces are not available here ({why}); run as root with iproute2");
        return;
    }
    let dir = scratch(TMP, "netns");
    let token = write(&dir, "token", "namespaced hosts\n");

    // Rust workers: worker 1's link is cut for good, worker 2's paused. The reference is the same run on
    // in-process slots (a run's front does not depend on who runs its episodes).
    let cfg = write(&dir, "run.toml", LINKS_SLEEP);
    let embedded = dir.join("reference");
    let mut cmd = Command::new(bins!().gprl);
    cmd.args([
        "train",
        "--config",
        arg(&cfg),
        "--out",
        arg(&embedded),
        "--listen",
        "127.0.0.1:0",
    ])
    .args(["--local-workers", "2", "--test-envs"]);
    Proc::spawn("reference", cmd).assert_success(Duration::from_secs(120));
    let hosts = Hosts::create("rs", 3).expect("namespaces");
    let out = dir.join("rust");
    let (mut coordinator, port) = start_coordinator(&hosts, &cfg, &out, &token);
    let mut workers: Vec<Proc> = (1..=3)
        .map(|n| {
            let mut cmd = hosts.command(n, bins!().worker);
            cmd.args([
                "--coordinator",
                &format!("http://10.77.{n}.1:{port}"),
                "--name",
                &format!("host-{n}"),
            ])
            .args([
                "--token-file",
                arg(&token),
                "--slots",
                "1",
                "--reconnect-timeout",
                "60",
                "--test-envs",
            ]);
            Proc::spawn(&format!("host-{n}"), cmd)
        })
        .collect();
    coordinator.wait_for_line("gen 2", Duration::from_secs(60));
    hosts.link(1, false);
    coordinator.wait_for_line("worker host-1", Duration::from_secs(30));
    hosts.link(2, false);
    coordinator.wait_for_line("worker host-2", Duration::from_secs(30));
    hosts.link(2, true);
    // Back on the network, worker 2 learns its session is gone and registers again before the run ends.
    workers[1].wait_for_line("lost the coordinator session", Duration::from_secs(30));
    coordinator.assert_success(Duration::from_secs(180));
    assert_eq!(
        workers[1].output().matches("registered with").count(),
        2,
        "{}",
        workers[1].output()
    );
    assert_same_front(&embedded, &out);
    // Worker 3 never lost its link and worker 2 got it back: both are told the run is over. Worker 1 cannot
    // hear it.
    for w in workers.iter_mut().skip(1) {
        w.assert_success(Duration::from_secs(60));
    }
    workers[0].kill();
    drop(hosts);

    // Python workers through gymnasium: one of two pauses and comes back.
    let cfg = write(&dir, "gym.toml", LINKS_GYMNASIUM);
    let embedded_dir = dir.join("gym-embedded");
    std::fs::create_dir_all(&embedded_dir).unwrap();
    let (mut reference, ref_port) = {
        // The reference: the same run with one Python worker on loopback.
        let mut cmd = Command::new(bins!().gprl);
        cmd.args(["train", "--config", arg(&cfg), "--out", arg(&embedded_dir.join("run"))])
            .args(["--listen", "127.0.0.1:0", "--local-workers", "0"]);
        let mut proc = Proc::spawn("reference", cmd);
        let port = port_of(&proc.wait_for_line("listening on", Duration::from_secs(30)));
        (proc, port)
    };
    let mut one = Command::new(py_worker());
    one.args(["--coordinator", &format!("http://127.0.0.1:{ref_port}"), "--procs", "1"]);
    let mut one = Proc::spawn("py reference", one);
    reference.assert_success(Duration::from_secs(180));
    one.assert_success(Duration::from_secs(30));

    let hosts = Hosts::create("py", 2).expect("namespaces");
    let out = dir.join("python");
    let (mut coordinator, port) = start_coordinator(&hosts, &cfg, &out, &token);
    let mut workers: Vec<Proc> = (1..=2)
        .map(|n| {
            let mut cmd = hosts.command(n, py_worker().to_str().unwrap());
            cmd.args([
                "--coordinator",
                &format!("http://10.77.{n}.1:{port}"),
                "--name",
                &format!("py-{n}"),
            ])
            .args(["--token-file", arg(&token), "--procs", "1", "--reconnect-timeout", "60"]);
            Proc::spawn(&format!("py-{n}"), cmd)
        })
        .collect();
    coordinator.wait_for_line("gen 3", Duration::from_secs(120));
    hosts.link(1, false);
    coordinator.wait_for_line("worker py-1", Duration::from_secs(30));
    hosts.link(1, true);
    coordinator.assert_success(Duration::from_secs(180));
    let text = coordinator.output();
    assert!(text.contains("missed its heartbeats"), "{text}");
    assert_same_front(&embedded_dir.join("run"), &out);
    for w in &mut workers {
        w.assert_success(Duration::from_secs(60));
    }
}
