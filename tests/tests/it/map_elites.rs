//! MAP-Elites through the real binaries: a run on remote `gprl-worker`s, one of them killed mid-run, writes the
//! very files of the embedded run (front, policy, archive and its plot), so the grid is the same for any worker
//! count and across worker deaths.

use std::time::Duration;

use gprl_tests::{bins, embedded_run, scratch, serial, start_remote_run, start_worker, write};

const TMP: &str = env!("CARGO_TARGET_TMPDIR");

/// A MAP-Elites run on MountainCarContinuous-v0 long enough for a kill to land in it: 30 grid generations and
/// 6 of the NSGA-II pass.
const MAP_ELITES_MCC: &str = "seed = 3\n\
[env]\nid = \"MountainCarContinuous-v0\"\n\
[evolution]\nselection = \"map_elites\"\nmu = 16\nlambda = 24\ngenerations = 36\n\
[map_elites]\ninitial = 60\nnsga2_generations = 6\n\
[ucb]\nk = 4\n\
[schedule]\nsteps = []\nlast = 2\n\
[test]\nepisodes = 30\n";

#[test]
fn remote_workers_and_a_killed_one_give_the_embedded_archive() {
    let _guard = serial();
    let dir = scratch(TMP, "map-elites-remote");
    let cfg = write(&dir, "run.toml", MAP_ELITES_MCC);
    let embedded = embedded_run(bins!(), &dir, &cfg, 2);
    let out = dir.join("remote");
    let (mut coordinator, port) = start_remote_run(bins!(), &cfg, &out, &["--heartbeat-ms", "200"]);
    let mut victim = start_worker(bins!(), "victim", port, &["--slots", "2"]);
    let mut survivor = start_worker(bins!(), "survivor", port, &["--slots", "1"]);
    coordinator.wait_for_line("gen 2/36", Duration::from_secs(60));
    victim.kill();
    coordinator.assert_success(Duration::from_secs(120));
    survivor.assert_success(Duration::from_secs(30));
    for f in ["front.json", "policy.json", "archive.json", "archive.svg"] {
        let (a, b) = (
            std::fs::read(embedded.join(f)).unwrap(),
            std::fs::read(out.join(f)).unwrap(),
        );
        assert!(a == b, "{f} differs between the embedded and the remote run");
    }
}
