"""``python -m gprl_py_worker.pipe``: the simulation process a coordinator starts itself, driven over its real
stdin and stdout by this test as the coordinator does (length-prefixed ``gprl.v1`` messages)."""

from __future__ import annotations

import io
import os
import struct
import subprocess
import sys
from pathlib import Path

import programs
import pytest
from conftest import REPO

from gprl_py_worker import bytecode as bc
from gprl_py_worker import pipe
from gprl_py_worker._proto import gprl_pb2 as pb
from gprl_py_worker.simulator import Job, Simulator

TESTS = Path(__file__).resolve().parent


def frame(message) -> bytes:
    data = message.SerializeToString()
    return struct.pack("<I", len(data)) + data


def start(*args: str) -> subprocess.Popen:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(REPO / "py-worker"), env.get("PYTHONPATH", "")])
    cmd = [sys.executable, "-m", "gprl_py_worker.pipe", "--path", str(TESTS), *args]
    return subprocess.Popen(cmd, env=env, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE)


def messages(data: bytes) -> list[bytes]:
    stream, out = io.BytesIO(data), []
    while (m := pipe.read_message(stream)) is not None:
        out.append(m)
    return out


def run_info(env_id: str, implementation: str = "") -> pb.RunInfoResponse:
    return pb.RunInfoResponse(envs=[pb.EnvRef(id=env_id, implementation=implementation)])


def groups(jobs_per_message: list[int], per_message: int) -> list[int]:
    """The sizes of the result messages for messages of these many jobs: full groups, then each one's rest."""
    return [g for n in jobs_per_message for g in [per_message] * (n // per_message) + [n % per_message][: n % per_message]]


def test_it_describes_the_run_then_answers_each_job_with_the_simulators_result():
    prog = programs.cartpole_balancer().encode()
    digest = bc.program_hash(prog)
    work = pb.WorkResponse(
        jobs=[pb.Job(lease_id=10 + i, program_hash=digest, env_index=0, seed=7 + i) for i in range(3)]
        + [pb.Job(lease_id=13, program_hash="ab" * 32, env_index=0, seed=1)],
        programs=[pb.Program(hash=digest, bytecode=prog)],
        envs=[pb.EnvRef(id="CartPole-v1", implementation="gymnasium")],
    )
    # A second message with one job: its result goes alone, once that message's jobs are done (whatever the
    # grouping, a result never waits for a later message).
    more = pb.WorkResponse(
        jobs=[pb.Job(lease_id=14, program_hash=digest, env_index=0, seed=11)],
        envs=[pb.EnvRef(id="CartPole-v1", implementation="gymnasium")],
    )
    p = start("--import", "gprl_test_envs", "--name", "pipe-test")
    out, err = p.communicate(frame(run_info("CartPole-v1", "gymnasium")) + frame(work) + frame(more), timeout=60)
    assert p.returncode == 0, err.decode()
    first, *rest = messages(out)
    reg = pb.RegisterRequest.FromString(first)
    assert (reg.name, reg.slots, reg.kind) == ("pipe-test", 1, pb.WORKER_KIND_PYTHON)
    assert [e.id for e in reg.envs] == ["CartPole-v1"] and reg.envs[0].max_episode_steps == 500
    answers = [pb.WorkRequest.FromString(m).results for m in rest]
    assert [len(a) for a in answers] == groups([4, 1], pipe.RESULTS_PER_MESSAGE), "results in groups, then the rest"
    assert groups([4, 1], 1) == [1] * 5 and groups([4, 1], 2) == [2, 2, 1] and groups([3], 2) == [2, 1]
    results = [r for a in answers for r in a]
    assert [r.lease_id for r in results] == [10, 11, 12, 13, 14], "one result per job, in the jobs' order"
    sim = Simulator()
    for r in results[:3] + results[4:]:
        want = sim.run(Job(r.lease_id, "CartPole-v1", digest, prog, 7 + r.lease_id - 10))
        assert (r.episode_return, r.steps) == (want.episode_return, want.steps) and not r.HasField("error")
    assert results[3].error.error_kind == pb.JOB_ERROR_KIND_MISSING_PROGRAM


def test_prints_of_an_environment_cannot_corrupt_the_stream():
    # A module that prints on import (`this` prints the Zen of Python) does it before any message is written.
    p = start("--import", "gprl_test_envs", "--import", "this")
    out, err = p.communicate(frame(run_info("GprlTest/Count-v0")), timeout=60)
    assert p.returncode == 0, err.decode()
    (reg,) = messages(out)
    assert [e.id for e in pb.RegisterRequest.FromString(reg).envs] == ["GprlTest/Count-v0"]
    assert b"Beautiful is better than ugly" in err


def test_an_environment_it_cannot_make_is_reported_and_it_exits_1():
    p = start()
    out, err = p.communicate(frame(run_info("NoSuchEnv-v3")), timeout=60)
    assert p.returncode == 1
    (reg,) = messages(out)
    reg = pb.RegisterRequest.FromString(reg)
    assert not reg.envs and reg.unavailable_envs[0].id == "NoSuchEnv-v3"
    assert "doesn't exist" in reg.unavailable_envs[0].error


def test_a_failing_import_is_reported_for_each_environment():
    p = start("--import", "no_such_module_for_gprl")
    out, _ = p.communicate(frame(run_info("CartPole-v1")), timeout=60)
    assert p.returncode == 1
    (reg,) = messages(out)
    failure = pb.RegisterRequest.FromString(reg).unavailable_envs[0]
    assert failure.id == "CartPole-v1" and failure.error.startswith("--import failed: ModuleNotFoundError")


def test_the_end_of_its_input_ends_it_at_once():
    p = start()
    out, _ = p.communicate(b"", timeout=60)
    assert (p.returncode, out) == (0, b"")


def test_a_broken_stream_is_named():
    with pytest.raises(pipe.PipeError, match="inside a message's length"):
        pipe.read_message(io.BytesIO(b"\x01\x00"))
    with pytest.raises(pipe.PipeError, match="inside a message"):
        pipe.read_message(io.BytesIO(b"\x09\x00\x00\x00abc"))
    with pytest.raises(pipe.PipeError, match="more than"):
        pipe.read_message(io.BytesIO(struct.pack("<I", pipe.MAX_MESSAGE_BYTES + 1)))

