"""gprl.ray_workers: Python workers started as Ray tasks join a run, on a local Ray head (loopback addresses)."""

from __future__ import annotations

import json
import socket

import gprl
import pytest
import ray

from test_train import files

SMALL = {"evolution__mu": 20, "evolution__lambda": 20}


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture
def local_ray():
    ray.init(num_cpus=2, include_dashboard=False, _node_ip_address="127.0.0.1", log_to_driver=False)
    try:
        yield
    finally:
        ray.shutdown()


def test_ray_workers_serve_a_run_and_end_with_it_giving_the_same_run(tmp_path, local_ray):
    port = free_port()
    url = f"http://127.0.0.1:{port}"
    # The run's token, given to both: the tasks write it to a file of their own on their node.
    token = "a-token-for-the-ray-test-0123456789"
    (tmp_path / "token").write_text(token)
    handle = gprl.ray_workers(url, procs=1, token=token)
    assert len(handle.refs) == 1, "one task per alive node"
    run = gprl.train(
        "Pendulum-v1", env__implementation="gymnasium", workers=1, listen=f"127.0.0.1:{port}", generations=12,
        token_file=tmp_path / "token", seed=4, out=tmp_path / "ray", quiet=True, progress=False, tensorboard=False, **SMALL,
    )
    (task,) = handle.wait(timeout=120)
    assert task["exit_code"] == 0, task["log_tail"]
    served = [line for line in task["log_tail"].splitlines() if "results returned" in line]
    assert served and not served[0].rstrip().endswith("; 0 results returned"), task["log_tail"]
    joined = [json.loads(line) for line in (run.dir / "events.jsonl").read_text().splitlines()]
    # The run's own Python process is a local slot of the coordinator (no session of the wire): only the
    # Ray task's worker joins over gRPC.
    names = [e["worker"] for e in joined if e["event"] == "worker_joined"]
    assert len(names) == 1 and names[0].startswith("gprl-ray-0-"), names
    # However many workers joined, the run is the one a single local worker gives.
    alone = gprl.train(
        "Pendulum-v1", env__implementation="gymnasium", workers=1, generations=12, seed=4, out=tmp_path / "alone",
        quiet=True, progress=False, tensorboard=False, **SMALL,
    )
    assert files(run.dir) == files(alone.dir)


def test_ray_workers_need_a_connection():
    assert not ray.is_initialized()
    with pytest.raises(gprl.GprlError, match=r"ray\.init"):
        gprl.ray_workers("http://127.0.0.1:1")
