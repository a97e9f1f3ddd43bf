"""gprl.train: the command's run from Python, custom environments on worker processes, interrupts, errors."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
from pathlib import Path

import gprl
import pytest
from small_envs import BrokenInWorkers, Drift

SMALL = {"evolution__mu": 20, "evolution__lambda": 20}


def files(d: Path) -> tuple[bytes, bytes]:
    return (d / "front.json").read_bytes(), (d / "policy.json").read_bytes()


def test_train_writes_what_the_command_writes_byte_for_byte(tmp_path, gprl_bin):
    cli = tmp_path / "cli"
    subprocess.run(
        [gprl_bin, "train", "--env", "CartPole-v1", "--seed", "3", "--out", str(cli), "--quiet"],
        check=True,
        capture_output=True,
    )
    run = gprl.train("CartPole-v1", seed=3, out=tmp_path / "py", quiet=True)
    assert files(run.dir) == files(cli)
    two = gprl.train("CartPole-v1", seed=3, out=tmp_path / "py2", workers=2, quiet=True)
    assert files(two.dir) == files(cli), "two threads give the same run"
    assert run.policy.test_mean == gprl.load(cli).policy.test_mean


def test_time_ends_the_run_as_the_run_of_the_generations_it_reached(tmp_path):
    timed = gprl.train("CartPole-v1", seed=3, time=0.001, out=tmp_path / "timed", quiet=True, **SMALL)
    info = json.loads((timed.dir / "run.json").read_text())
    assert (info["generations"], info["planned_generations"], info["time_limit_seconds"]) == (1, 500, 0.001)
    one = gprl.train("CartPole-v1", seed=3, generations=1, out=tmp_path / "one", quiet=True, **SMALL)
    assert files(timed.dir) == files(one.dir)
    with pytest.raises(ValueError, match="has the unit \"minutes\"; give s, m or h"):
        gprl.train("CartPole-v1", time="5 minutes", out=tmp_path / "bad", quiet=True)


def test_a_configuration_keyword_is_the_commands_set(tmp_path, gprl_bin):
    cli = tmp_path / "cli"
    subprocess.run(
        [gprl_bin, "train", "--env", "Acrobot-v1", "--generations", "3", "--set", "evolution.mu=30",
         "--set", "ucb.c=0.5", "--out", str(cli), "--quiet"],
        check=True,
        capture_output=True,
    )
    run = gprl.train("Acrobot-v1", generations=3, mu=30, ucb__c=0.5, out=tmp_path / "py", quiet=True)
    assert files(run.dir) == files(cli)
    assert (run.dir / "config.toml").read_bytes() == (cli / "config.toml").read_bytes()
    # --set is a configuration file's line: the same run as the file that says it.
    conf = tmp_path / "run.toml"
    conf.write_text("[evolution]\nmu = 30\n\n[ucb]\nc = 0.5\n")
    by_file = tmp_path / "file"
    subprocess.run(
        [gprl_bin, "train", "--env", "Acrobot-v1", "--generations", "3", "--config", str(conf), "--out",
         str(by_file), "--quiet"],
        check=True,
        capture_output=True,
    )
    assert files(by_file) == files(cli)


def children() -> list[str]:
    """The command lines of this process's live children."""
    found = []
    for pid in filter(str.isdigit, os.listdir("/proc")):
        try:
            stat = Path(f"/proc/{pid}/stat").read_text()
            cmdline = Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode()
        except OSError:
            continue
        # Field 4 of stat, after the parenthesised command name, is the parent's pid.
        state, ppid = stat.rsplit(")", 1)[1].split()[:2]
        if int(ppid) == os.getpid() and state != "Z":
            found.append(cmdline)
    return found


def test_a_custom_environment_trains_on_worker_processes_the_same_with_one_or_two(tmp_path):
    one = gprl.train(Drift, workers=1, generations=3, max_episode_steps=50, out=tmp_path / "w1", quiet=True, **SMALL)
    assert not children(), "the worker processes end with the run"
    two = gprl.train(Drift, workers=2, generations=3, max_episode_steps=50, out=tmp_path / "w2", quiet=True, **SMALL)
    assert files(one.dir) == files(two.dir)
    assert not children()
    assert one.policy.env_id == "Drift"
    assert one.policy.test_mean is not None and one.policy.test_mean > -5.0


def interrupt_once_checkpointed(out: Path) -> threading.Thread:
    """SIGINT to this process (what Ctrl-C sends) once the run in `out` has checkpointed a generation."""

    def watch():
        for _ in range(600):
            if (out / "checkpoint.json").is_file():
                os.kill(os.getpid(), signal.SIGINT)
                return
            threading.Event().wait(0.05)

    t = threading.Thread(target=watch, daemon=True)
    t.start()
    return t


def test_ctrl_c_checkpoints_and_resume_finishes_the_same_run(tmp_path):
    whole = gprl.train("Pendulum-v1", seed=5, generations=150, out=tmp_path / "whole", quiet=True, **SMALL)
    out = tmp_path / "cut"
    watcher = interrupt_once_checkpointed(out)
    with pytest.raises(KeyboardInterrupt, match="continue with gprl.train"):
        gprl.train("Pendulum-v1", seed=5, generations=150, out=out, quiet=True, **SMALL)
    watcher.join()
    assert (out / "checkpoint.json").is_file() and not (out / "policy.json").exists()
    resumed = gprl.train(resume=out, quiet=True)
    assert files(resumed.dir) == files(whole.dir)


def test_an_unknown_id_names_the_native_one_it_likely_meant():
    with pytest.raises(gprl.GprlError, match="did you mean CartPole-v1"):
        gprl.train("CartPol-v1")


def test_an_environment_that_cannot_be_pickled_is_refused_saying_why():
    lock = threading.Lock()

    def make():
        with lock:
            return Drift()

    with pytest.raises(gprl.GprlError, match="cannot be pickled"):
        gprl.train(make, max_episode_steps=50, generations=1)


def test_workers_that_cannot_make_the_environment_stop_the_run_with_their_error(tmp_path, monkeypatch):
    monkeypatch.setenv("GPRL_TEST_PARENT", str(os.getpid()))
    with pytest.raises(gprl.GprlError, match="cannot be made here"):
        gprl.train(BrokenInWorkers, workers=1, generations=2, max_episode_steps=50, out=tmp_path / "b", quiet=True)
    assert not children(), "nothing is left running when train raises"


def test_an_environment_without_a_time_limit_is_refused():
    with pytest.raises(gprl.GprlError, match="max_episode_steps"):
        gprl.train(Drift, generations=1)


def test_a_bad_keyword_names_the_valid_ones():
    with pytest.raises(TypeError, match="did you mean mu") as err:
        gprl.train("CartPole-v1", mux=3)
    assert "generations" in str(err.value) and "evolution__mu" in str(err.value)
    with pytest.raises(TypeError, match="several sections"):
        gprl.train("CartPole-v1", const_sigma=1.0)
    with pytest.raises(gprl.GprlError, match="evolution.mu = 0: must be at least 1"):
        gprl.train("CartPole-v1", mu=0, quiet=True)


def test_the_gprl_command_comes_with_the_package():
    bindir = Path(sys.executable).parent
    out = subprocess.run([str(bindir / "gprl"), "--help"], check=True, capture_output=True, text=True).stdout
    assert "train" in out and "export" in out


def test_http_prints_the_live_pages_address(tmp_path, capfd):
    gprl.train("CartPole-v1", generations=2, http=True, out=tmp_path / "h", quiet=True)
    err = capfd.readouterr().err
    assert "page on http://127.0.0.1:" in err, err


def test_plot_needs_matplotlib_or_draws_the_front(tmp_path):
    run = gprl.train("CartPole-v1", generations=2, out=tmp_path / "p", quiet=True)
    try:
        import matplotlib  # noqa: F401
    except ImportError:
        with pytest.raises(gprl.GprlError, match="pip install matplotlib"):
            run.plot()
    else:
        matplotlib.use("Agg")
        assert run.plot().axes[0].get_xlabel() == "complexity"


def test_settings_are_checked_together_and_a_bad_one_is_named(gprl_bin):
    def config(*sets):
        words = [gprl_bin, "train", "--env", "CartPole-v1", "--print-config"]
        for s in sets:
            words += ["--set", s]
        return subprocess.run(words, capture_output=True, text=True)

    # Tuning needs validation: each alone is refused, the two together are a valid run.
    both = config("tuning.members=2", "validation.episodes=20")
    assert both.returncode == 0, both.stderr
    assert "[tuning]\nmembers = 2" in both.stdout and "[validation]\nepisodes = 20" in both.stdout
    alone = config("tuning.members=2")
    assert alone.returncode != 0 and "tuning needs validation" in alone.stderr
    # With a third setting at fault, the error is that setting's own.
    bad = config("tuning.members=2", "validation.episodes=20", "evolution.mu=0")
    assert bad.returncode != 0 and "evolution.mu = 0" in bad.stderr and "tuning" not in bad.stderr
