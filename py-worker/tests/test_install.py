"""The package installs from its own metadata alone (issue 11): ``python -m venv v && v/bin/pip install
./py-worker``, with no requirements file, gives a worker that runs a MuJoCo and a Box2D environment.

The test venv (``.venv``) cannot show this: ``requirements.txt`` also installs pytest, which brought
``packaging``, without which gymnasium cannot make a MuJoCo environment. So this test builds a fresh venv the way
a new user would, then runs ``gprl-py-worker --check`` and a real session of the installed worker against the
scripted coordinator, with one InvertedPendulum-v5 (MuJoCo) and one LunarLander-v3 (Box2D) episode, whose results
must equal what the source tree computes. pip reads the package index (or its cache) as CI's setup does; the
install takes about 30 s here.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import programs
from conftest import REPO
from fake_coordinator import FakeCoordinator, FakeJob, serve

from gprl_py_worker import bytecode as bc
from gprl_py_worker._proto import gprl_pb2 as pb
from gprl_py_worker.simulator import Job, Simulator

MUJOCO, BOX2D = "InvertedPendulum-v5", "LunarLander-v3"


def clean_env() -> dict[str, str]:
    """The environment without anything that points Python at this repository or at another venv."""
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONHOME", "VIRTUAL_ENV")}
    env["PYTHONNOUSERSITE"] = "1"
    return env


def install(tmp: Path) -> Path:
    """A fresh venv in ``tmp`` with ``pip install ./py-worker`` alone; returns its bin directory."""
    # A copy of the package's own files: pip's in-tree build writes build/ and *.egg-info beside the sources,
    # and the copy proves the install needs nothing else from the repository.
    src = tmp / "py-worker"
    shutil.copytree(
        REPO / "py-worker",
        src,
        ignore=shutil.ignore_patterns("build", "*.egg-info", "__pycache__", "tests", "bench", "tools"),
    )
    venv = tmp / "v"
    # The base interpreter, not .venv's: nothing of the test venv may leak into the new one.
    base = getattr(sys, "_base_executable", sys.executable)
    subprocess.run([base, "-m", "venv", str(venv)], check=True, env=clean_env(), timeout=120)
    pip = subprocess.run(
        [str(venv / "bin" / "pip"), "install", "--quiet", "--disable-pip-version-check", str(src)],
        env=clean_env(),
        cwd=tmp,
        capture_output=True,
        text=True,
        timeout=900,
    )
    assert pip.returncode == 0, f"pip install ./py-worker failed:\n{pip.stdout}\n{pip.stderr}"
    # The dependency set is consistent as pip sees it (no extra left unsatisfied).
    checked = subprocess.run(
        [str(venv / "bin" / "pip"), "check"], env=clean_env(), capture_output=True, text=True, timeout=120
    )
    assert checked.returncode == 0, checked.stdout + checked.stderr
    return venv / "bin"


def job_for(program: bc.Program, seed: int, env_index: int) -> FakeJob:
    data = program.encode()
    return FakeJob(env_index, bc.program_hash(data), data, seed)


def test_pip_install_of_the_package_alone_runs_mujoco_and_box2d(tmp_path):
    bin_dir = install(tmp_path)
    # Run from outside the repository, so only the installed package can be imported.
    where = subprocess.run(
        [str(bin_dir / "python"), "-c", "import gprl_py_worker; print(gprl_py_worker.__file__)"],
        env=clean_env(),
        cwd=tmp_path,
        capture_output=True,
        text=True,
        check=True,
    ).stdout.strip()
    assert Path(where).is_relative_to(tmp_path / "v"), where

    check = subprocess.run(
        [str(bin_dir / "gprl-py-worker"), "--check", "--env", MUJOCO, "--env", BOX2D],
        env=clean_env(),
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert check.returncode == 0, check.stdout + check.stderr
    assert "2 of 2 environment(s) work" in check.stdout, check.stdout

    # A real session of the installed worker: RunInfo, Register, one episode in each environment, shutdown.
    pendulum = programs.constant(4, bc.CONTINUOUS, [0.5])
    lander = programs.constant(8, bc.DISCRETE_N, [0.0, 0.0, 1.0, 0.0])
    jobs = [job_for(pendulum, 11, 0), job_for(lander, 12, 1)]
    refs = [pb.EnvRef(id=e, implementation="gymnasium", version=gym.__version__) for e in (MUJOCO, BOX2D)]
    coord = FakeCoordinator(envs=refs, jobs=jobs)
    server, port = serve(coord)
    try:
        worker = subprocess.run(
            [str(bin_dir / "gprl-py-worker"), "--coordinator", f"http://127.0.0.1:{port}", "--procs", "1"],
            env=clean_env(),
            cwd=tmp_path,
            capture_output=True,
            text=True,
            timeout=300,
        )
    finally:
        server.stop(None)
    assert worker.returncode == 0, worker.stderr
    assert "run over; returned 2 results" in worker.stderr, worker.stderr
    (registration,) = coord.registrations
    assert [e.id for e in registration.envs] == [MUJOCO, BOX2D]

    # The installed worker's episodes are the source tree's, bit for bit.
    sim = Simulator()
    try:
        for lease, (job, env_id) in enumerate(zip(jobs, (MUJOCO, BOX2D))):
            got = coord.results[lease]
            assert not got.HasField("error"), got.error
            want = sim.run(Job(lease, env_id, job.program_hash, job.program, job.seed))
            assert want.error is None, want.error
            assert (got.episode_return, got.steps) == (want.episode_return, want.steps), env_id
            assert got.steps > 0
    finally:
        sim.close()
