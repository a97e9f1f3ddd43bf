"""The simulation pool: several processes give the same results as one simulator, and a dying process fails
its job with a retryable error and is replaced."""

from __future__ import annotations

import time

import programs

from gprl_py_worker import bytecode as bc
from gprl_py_worker.pool import Pool
from gprl_py_worker.simulator import FailureKind, Job, Simulator


def job(program, env_id, seed, lease):
    data = program.encode()
    return Job(lease, env_id, bc.program_hash(data), data, seed, (0,))


def collect_all(pool, n, timeout=60.0):
    got = {}
    deadline = time.monotonic() + timeout
    while len(got) < n and time.monotonic() < deadline:
        for r in pool.collect(0.5):
            got[r.lease_id] = r
    assert len(got) == n, f"only {len(got)} of {n} results arrived"
    return got


def test_pool_results_equal_a_local_simulator():
    jobs = [job(programs.cartpole_balancer(), "CartPole-v1", seed, lease) for lease, seed in enumerate(range(12))]
    local = Simulator()
    want = {j.lease_id: local.run(j) for j in jobs}
    with Pool(2) as pool:
        assert pool.size == 2
        for j in jobs:
            pool.submit(j)
        assert pool.outstanding == 12
        got = collect_all(pool, 12)
        assert pool.outstanding == 0
    assert got == want


def test_a_dying_process_fails_its_job_and_is_replaced():
    crash = job(programs.constant(2, bc.DISCRETE_2, [1.0]), "GprlTest/Crash-v0", 0, 1)
    fine = job(programs.constant(2, bc.DISCRETE_2, [0.0]), "GprlTest/Crash-v0", 0, 2)
    with Pool(1, ["gprl_test_envs"]) as pool:
        pool.submit(crash)
        (dead,) = collect_all(pool, 1).values()
        assert dead.error.kind is FailureKind.INTERNAL and dead.error.retryable
        assert "died (exit code 17)" in dead.error.message and "GprlTest/Crash-v0" in dead.error.message
        pool.submit(fine)
        (ok,) = collect_all(pool, 1).values()
        assert ok.error is None and ok.steps == 5
