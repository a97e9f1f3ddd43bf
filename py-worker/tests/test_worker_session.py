"""The ``gprl-py-worker`` command against a scripted coordinator: registration, jobs, errors, shutdown, refusals
and reconnecting."""

from __future__ import annotations

import os
import shutil
import socket
import subprocess
import sys
import time
from pathlib import Path

import gymnasium as gym
import programs
import pytest
from conftest import REPO
from fake_coordinator import FakeCoordinator, FakeJob, serve

from gprl_py_worker import bytecode as bc
from gprl_py_worker import client
from gprl_py_worker._proto import gprl_pb2 as pb
from gprl_py_worker.simulator import FailureKind, Job, JobFailure, Result, Simulator

TESTS = Path(__file__).resolve().parent


def start_worker(port: int, *args: str) -> subprocess.Popen:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(REPO / "py-worker"), str(TESTS), env.get("PYTHONPATH", "")])
    cmd = [sys.executable, "-m", "gprl_py_worker", "--coordinator", f"http://127.0.0.1:{port}", *args]
    return subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def finish(proc: subprocess.Popen, timeout: float = 60.0) -> tuple[int, str]:
    try:
        _, err = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        _, err = proc.communicate()
        raise AssertionError(f"worker did not exit within {timeout} s; stderr:\n{err}")
    return proc.returncode, err


def run_worker(coord: FakeCoordinator, *args: str) -> tuple[int, str]:
    """Serves ``coord`` on a free port, runs a worker with ``args`` against it to its end, and returns the worker's
    exit code and stderr."""
    server, port = serve(coord)
    try:
        return finish(start_worker(port, *args))
    finally:
        server.stop(None)


def gym_ref(env_id: str) -> pb.EnvRef:
    return pb.EnvRef(id=env_id, implementation="gymnasium", version=gym.__version__)


def fake_job(program: bc.Program, seed: int, env_index: int = 0, indices=(), send: bool = True) -> FakeJob:
    data = program.encode()
    return FakeJob(env_index, bc.program_hash(data), data if send else None, seed, tuple(indices))


def test_worker_serves_a_run_and_exits_zero_on_shutdown():
    balancer = programs.cartpole_balancer()
    jobs = [fake_job(balancer, seed, indices=(0, 2)) for seed in range(6)]
    jobs.append(fake_job(programs.constant(3, bc.DISCRETE_2, [1.0]), 1))  # does not fit CartPole
    jobs.append(fake_job(programs.constant(4, bc.DISCRETE_2, [1.0]), 2, send=False))  # never sent
    jobs.append(fake_job(programs.constant(2, bc.DISCRETE_2, [1.0]), 3, env_index=1))  # raises in step
    jobs.append(fake_job(programs.constant(2, bc.DISCRETE_2, [0.0]), 4, env_index=1))  # fine after that
    coord = FakeCoordinator(envs=[gym_ref("CartPole-v1"), gym_ref("GprlTest/Raise-v0")], jobs=jobs)
    code, err = run_worker(
        coord, "--procs", "2", "--import", "gprl_test_envs", "--env", "CartPole-v1", "--env", "GprlTest/Raise-v0"
    )
    assert code == 0, err
    assert "run over; returned 10 results" in err

    (reg,) = coord.registrations
    assert reg.kind == pb.WORKER_KIND_PYTHON and reg.slots == 2
    # Credit: the window first (PREFETCH per process), then one back per result sent.
    assert coord.credits[0] == 2 * client.PREFETCH
    assert sum(coord.credits[1:]) == 10
    assert reg.protocol_version == pb.PROTOCOL_VERSION_CURRENT
    cart = {e.id: e for e in reg.envs}["CartPole-v1"]
    assert (cart.implementation, cart.version, cart.max_episode_steps) == ("gymnasium", gym.__version__, 500)
    assert list(cart.observation.names) == ["x", "x_dot", "theta", "theta_dot"]
    assert cart.action.discrete_n == 2 and list(cart.action.names) == ["push_left", "push_right"]

    local = Simulator()
    for lease in range(6):
        want = local.run(Job(lease, "CartPole-v1", jobs[lease].program_hash, jobs[lease].program, lease, (0, 2)))
        got = coord.results[lease]
        assert not got.HasField("error")
        assert (got.episode_return, got.steps, tuple(got.descriptor)) == (
            want.episode_return,
            want.steps,
            want.descriptor,
        )
    unfit, missing, raised, after = (coord.results[i] for i in (6, 7, 8, 9))
    assert unfit.error.error_kind == pb.JOB_ERROR_KIND_BYTECODE
    assert "input_count_mismatch" in unfit.error.message and not unfit.error.retryable
    assert missing.error.error_kind == pb.JOB_ERROR_KIND_MISSING_PROGRAM and missing.error.retryable
    assert raised.error.error_kind == pb.JOB_ERROR_KIND_ENV and "simulated physics blew up" in raised.error.message
    # The deprecated string goes along for coordinators older than the enum.
    assert [r.error.kind for r in (unfit, missing, raised)] == ["bytecode", "missing_program", "env"]
    assert not after.HasField("error") and after.steps == 5


def test_every_failure_kind_goes_on_the_wire_as_the_enum_and_the_legacy_string():
    wire = {v.name: v.number for v in pb.JobErrorKind.DESCRIPTOR.values}
    assert set(client.KIND_TO_WIRE.values()) == set(wire.values()) - {pb.JOB_ERROR_KIND_UNSPECIFIED}
    for kind in FailureKind:
        result = client.result_to_wire(Result(7, error=JobFailure(kind, "why", retryable=True)))
        error = result.error
        assert result.lease_id == 7 and (error.message, error.retryable) == ("why", True)
        assert error.error_kind == wire[f"JOB_ERROR_KIND_{kind.name}"]
        assert error.kind == kind.value
        # Both fields survive serialization (the enum is field 4, the string field 3).
        again = pb.JobResult.FromString(result.SerializeToString()).error
        assert (again.error_kind, again.kind) == (error.error_kind, error.kind)


def test_the_runs_environment_comes_from_run_info():
    coord = FakeCoordinator(envs=[pb.EnvRef(id="CartPole-v1")], jobs=[fake_job(programs.cartpole_balancer(), 9)])
    code, err = run_worker(coord, "--procs", "1")
    assert code == 0, err
    assert [e.id for e in coord.registrations[0].envs] == ["CartPole-v1"]
    assert coord.results[0].steps > 0


def test_unknown_environment_is_reported_to_the_coordinator_and_ends_the_worker():
    coord = FakeCoordinator(envs=[gym_ref("NoSuchEnv-v7")])
    code, err = run_worker(coord, "--procs", "1")
    assert code == 1
    assert "NoSuchEnv-v7" in err and "doesn't exist" in err
    # Only a report: no environment to serve, the one it could not make and why.
    (report,) = coord.registrations
    assert list(report.envs) == []
    (failure,) = report.unavailable_envs
    assert failure.id == "NoSuchEnv-v7" and "doesn't exist" in failure.error


def test_a_failing_import_is_one_clear_line_and_nothing_registers():
    coord = FakeCoordinator(envs=[gym_ref("CartPole-v1")])
    code, err = run_worker(coord, "--procs", "1", "--import", "no_such_module_for_gprl")
    assert code == 1
    assert "--import failed: ModuleNotFoundError: No module named 'no_such_module_for_gprl'" in err
    assert "Traceback" not in err
    assert coord.registrations == []


def test_native_implementation_and_other_gymnasium_versions_are_refused():
    for ref, words in [
        (pb.EnvRef(id="CartPole-v1", implementation="gprl-native", version="1"), "--env-impl gymnasium"),
        (pb.EnvRef(id="CartPole-v1", implementation="gymnasium", version="0.29.1"), "0.29.1"),
    ]:
        coord = FakeCoordinator(envs=[ref])
        code, err = run_worker(coord, "--procs", "1")
        assert code == 1 and words in err, err


def test_a_wrong_token_is_fatal_and_says_how_to_fix_it(tmp_path):
    token = tmp_path / "token"
    token.write_text("not-the-token\n")
    coord = FakeCoordinator(envs=[gym_ref("CartPole-v1")], token="s3cret")
    server, port = serve(coord)
    try:
        code, err = finish(start_worker(port, "--procs", "1", "--token-file", str(token)))
        token.write_text("  s3cret \n")
        coord.jobs = [fake_job(programs.cartpole_balancer(), 1)]
        code_ok, err_ok = finish(start_worker(port, "--procs", "1", "--token-file", str(token)))
    finally:
        server.stop(None)
    assert code == 1 and "UNAUTHENTICATED" in err and "--token-file" in err
    assert err.count("--token-file") == 1, err
    assert code_ok == 0, err_ok


def test_the_worker_waits_for_a_coordinator_that_starts_later():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    proc = start_worker(port, "--procs", "1")
    time.sleep(1.5)
    assert proc.poll() is None, "the worker must keep retrying"
    coord = FakeCoordinator(envs=[gym_ref("CartPole-v1")], jobs=[fake_job(programs.cartpole_balancer(), 5)])
    server, _ = serve(coord, port)
    try:
        code, err = finish(proc)
    finally:
        server.stop(None)
    assert code == 0, err
    assert "unreachable" in err and len(coord.registrations) == 1


def test_a_lost_session_registers_again_quoting_the_old_id():
    jobs = [fake_job(programs.cartpole_balancer(), seed) for seed in range(30)]
    coord = FakeCoordinator(envs=[gym_ref("CartPole-v1")], jobs=jobs, lose_session_at_poll=3)
    code, err = run_worker(coord, "--procs", "2")
    assert code == 0, err
    assert "lost the coordinator session" in err
    first, second = coord.registrations
    assert first.previous_worker_id == "" and second.previous_worker_id == "w1"
    assert sorted(coord.results) == list(range(30))
    assert all(not r.HasField("error") for r in coord.results.values())


def test_an_unreachable_coordinator_is_given_up_after_the_reconnect_timeout():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    code, err = finish(start_worker(port, "--procs", "1", "--reconnect-timeout", "1"))
    assert code == 1 and "unreachable" in err and "giving up" in err


def test_tls_with_the_authority_given(tmp_path):
    openssl = shutil.which("openssl")
    if openssl is None:
        pytest.skip("needs the openssl command to make a test certificate")
    key, cert = tmp_path / "key.pem", tmp_path / "cert.pem"
    subprocess.run(
        [
            openssl,
            "req",
            "-x509",
            "-newkey",
            "rsa:2048",
            "-nodes",
            "-keyout",
            key,
            "-out",
            cert,
            "-days",
            "1",
            "-subj",
            "/CN=gprl-test",
            "-addext",
            "subjectAltName=DNS:gprl-test,IP:127.0.0.1",
        ],
        check=True,
        capture_output=True,
    )
    coord = FakeCoordinator(envs=[gym_ref("CartPole-v1")], jobs=[fake_job(programs.cartpole_balancer(), 2)])
    server, port = serve(coord, tls=(key.read_bytes(), cert.read_bytes()))
    try:
        env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(REPO / "py-worker"), str(TESTS)]))
        cmd = [sys.executable, "-m", "gprl_py_worker", "--coordinator", f"https://127.0.0.1:{port}", "--procs", "1"]
        proc = subprocess.Popen([*cmd, "--tls-ca", str(cert)], env=env, stderr=subprocess.PIPE, text=True)
        code, err = finish(proc)
    finally:
        server.stop(None)
    assert code == 0, err
    assert coord.results[0].steps > 0

    # A mismatch is named at once, not retried as an unreachable coordinator for --reconnect-timeout.
    server, port = serve(FakeCoordinator(envs=[gym_ref("CartPole-v1")]), tls=(key.read_bytes(), cert.read_bytes()))
    try:
        cmd = [sys.executable, "-m", "gprl_py_worker", "--coordinator", f"http://127.0.0.1:{port}"]
        proc = subprocess.Popen([*cmd, "--reconnect-timeout", "300"], env=env, stderr=subprocess.PIPE, text=True)
        code, err = finish(proc, timeout=30)
    finally:
        server.stop(None)
    assert code != 0 and "speaks TLS" in err and f"https://127.0.0.1:{port}" in err, err
    server, port = serve(FakeCoordinator(envs=[gym_ref("CartPole-v1")]))
    try:
        cmd = [sys.executable, "-m", "gprl_py_worker", "--coordinator", f"https://127.0.0.1:{port}"]
        cmd += ["--tls-ca", str(cert), "--reconnect-timeout", "300"]
        proc = subprocess.Popen(cmd, env=env, stderr=subprocess.PIPE, text=True)
        code, err = finish(proc, timeout=30)
    finally:
        server.stop(None)
    assert code != 0 and "answered in plain text" in err, err


def test_https_needs_an_authority_and_http_refuses_one(tmp_path):
    ca = tmp_path / "ca.pem"
    ca.write_text("not used")
    env = dict(os.environ, PYTHONPATH=str(REPO / "py-worker"))
    for url, extra, words in [
        ("https://127.0.0.1:1", [], "no --tls-ca"),
        ("http://127.0.0.1:1", ["--tls-ca", str(ca)], "not https://"),
        ("ftp://127.0.0.1:1", [], "must start with http:// or https://"),
    ]:
        cmd = [sys.executable, "-m", "gprl_py_worker", "--coordinator", url, "--procs", "1", *extra]
        code, err = finish(subprocess.Popen(cmd, env=env, stderr=subprocess.PIPE, text=True))
        assert code == 1 and words in err, err


def test_bad_arguments_exit_2():
    proc = start_worker(1, "--procs", "0")
    code, err = finish(proc)
    assert code == 2 and "--procs" in err


def test_results_wait_for_company_but_never_starve_the_processes_or_wait_long():
    credit = 2 * client.PREFETCH
    # Half the credit back: sent.
    assert client._flush_due(credit // 2, in_hand=8, procs=2, credit=credit, held=0.0)
    # Fewer, with the processes still stocked and the first result fresh: held.
    assert not client._flush_due(credit // 2 - 1, in_hand=8, procs=2, credit=credit, held=0.0)
    # No job waits behind the running ones (the end of a generation): sent at once, even one.
    assert client._flush_due(1, in_hand=2, procs=2, credit=credit, held=0.0)
    # Held long enough: sent.
    assert client._flush_due(1, in_hand=8, procs=2, credit=credit, held=client.MAX_HOLD)
    # One process with the credit of one: every result goes at once.
    assert client._flush_due(1, in_hand=5, procs=1, credit=1, held=0.0)
