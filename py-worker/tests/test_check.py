"""``gprl-py-worker --check``: one line per environment the worker would offer, the failures with their exception
text, and a non-zero exit status when any fails."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

from conftest import REPO
from fake_coordinator import FakeCoordinator, serve

from gprl_py_worker import check
from gprl_py_worker._proto import gprl_pb2 as pb

TESTS = Path(__file__).resolve().parent


def run_check(*args: str) -> tuple[int, str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(REPO / "py-worker"), str(TESTS), env.get("PYTHONPATH", "")])
    proc = subprocess.run(
        [sys.executable, "-m", "gprl_py_worker", "--check", *args],
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )
    return proc.returncode, proc.stdout, proc.stderr


def verdict_lines(out: str) -> dict[str, str]:
    """``{env id: line}`` of the ok/FAIL lines."""
    lines = {}
    for line in out.splitlines():
        if line.startswith(("ok ", "FAIL ")):
            env_id = line.split()[1].rstrip(":")
            lines[env_id] = line
    return lines


def test_mujoco_and_box2d_environments_pass_the_check():
    code, out, err = run_check("--env", "InvertedPendulum-v5", "--env", "LunarLander-v3")
    assert code == 0, out + err
    lines = verdict_lines(out)
    assert lines["InvertedPendulum-v5"].startswith("ok"), out
    # The spec the coordinator would receive, with the observation names of the paper's table.
    assert "4 observations (cart_x, pole_angle, cart_vel, pole_angular_vel)" in lines["InvertedPendulum-v5"]
    assert "4 discrete actions" in lines["LunarLander-v3"], out
    assert "2 of 2 environment(s) work; 0 failed" in out


def test_every_failure_is_named_with_its_exception_and_the_exit_status_is_one():
    code, out, err = run_check(
        "--import",
        "gprl_test_envs",
        "--env",
        "CartPole-v1",
        "--env",
        "NoSuchEnv-v0",
        "--env",
        "GprlTest/Raise-v0",
        "--env",
        "GprlTest/Crash-v0",
    )
    assert code == 1, out + err
    lines = verdict_lines(out)
    assert lines["CartPole-v1"].startswith("ok"), out
    # gymnasium's own message for an unknown id.
    assert lines["NoSuchEnv-v0"].startswith("FAIL") and "NameNotFound" in lines["NoSuchEnv-v0"], out
    # A simulator that raises only when stepped is caught by the steps after the reset.
    assert "step raised RuntimeError: simulated physics blew up" in lines["GprlTest/Raise-v0"], out
    # One that kills its process is reported, and the check goes on to the next.
    assert "the simulation process died (exit status 17)" in lines["GprlTest/Crash-v0"], out
    assert "1 of 4 environment(s) work; 3 failed" in out


def test_without_env_the_check_covers_what_the_imports_register():
    code, out, _ = run_check("--import", "gprl_test_envs")
    assert code == 1, out
    registered = {"GprlTest/Count-v0", "GprlTest/Raise-v0", "GprlTest/Crash-v0", "GprlTest/Mortal-v0"}
    assert set(verdict_lines(out)) == registered, out


def test_a_failing_import_fails_the_check():
    code, out, _ = run_check("--import", "no_such_module_for_gprl")
    assert code == 1
    assert "--import failed: ModuleNotFoundError" in out


def test_with_a_coordinator_the_check_covers_the_runs_environments():
    coord = FakeCoordinator(envs=[pb.EnvRef(id="CartPole-v1", implementation="gymnasium")])
    server, port = serve(coord)
    try:
        code, out, err = run_check("--coordinator", f"http://127.0.0.1:{port}")
    finally:
        server.stop(0)
    assert code == 0, out + err
    assert list(verdict_lines(out)) == ["CartPole-v1"], out
    assert "the coordinator's run" in out
    # A check only looks: it never registers.
    assert coord.registrations == []


def test_the_default_list_is_the_papers_environments():
    assert "Hopper-v5" in check.DEFAULT_ENVS and "LunarLander-v3" in check.DEFAULT_ENVS


def test_without_check_the_coordinator_is_still_required():
    env = dict(os.environ, PYTHONPATH=str(REPO / "py-worker"))
    proc = subprocess.run([sys.executable, "-m", "gprl_py_worker"], env=env, capture_output=True, text=True)
    assert proc.returncode == 2
    assert "--coordinator" in proc.stderr
