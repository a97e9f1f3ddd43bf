"""Python workers on a Ray cluster: one Ray task per node, each running a ``gprl-py-worker`` process (the same
:func:`~gprl._workers.start_workers` the package uses on this machine) until the coordinator ends the run.

Ray is not a dependency of the package: :func:`ray_workers` imports it when called, and the caller has already
connected (``ray.init(address=...)``).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from ._core import GprlError


def _serve(coordinator: str, procs: int, token: str | None, imports: Sequence[str], name: str) -> dict:
    """The body of one Ray task: a worker process on this node; returns its exit code and the end of its log."""
    import socket
    import tempfile
    from pathlib import Path

    from ._workers import start_workers

    scratch = Path(tempfile.mkdtemp(prefix="gprl-ray-"))
    token_file = None
    if token is not None:
        token_file = scratch / "token"
        # The token stays readable by this user only, as `gprl train` writes its own.
        token_file.touch(mode=0o600)
        token_file.write_text(token)
    host = socket.gethostname()
    workers = start_workers(
        coordinator, procs, token_file=token_file, imports=imports, name=f"{name}-{host}", log_dir=scratch
    )
    try:
        code = workers.procs[0].wait()
    finally:
        # A cancelled task (RayWorkers.cancel) or a failure here must not leave the process running.
        workers.close(wait=0)
    return {"node": host, "exit_code": code, "log_tail": workers.log_tail()}


class RayWorkers:
    """The Ray tasks :func:`ray_workers` started; each ends when its worker process does."""

    def __init__(self, refs: list[Any]) -> None:
        #: One ``ray.ObjectRef`` per task.
        self.refs = refs

    def wait(self, timeout: float | None = None) -> list[dict]:
        """Each task's ``{"node", "exit_code", "log_tail"}``, once all have ended (``ray.get``)."""
        import ray

        return ray.get(self.refs, timeout=timeout)

    def cancel(self) -> None:
        """Cancels the tasks (their worker processes are stopped)."""
        import ray

        for ref in self.refs:
            ray.cancel(ref, force=True)


def ray_workers(
    coordinator: str,
    procs: int | None = None,
    *,
    nodes: int | None = None,
    token: str | None = None,
    imports: Sequence[str] = (),
    name: str = "gprl-ray",
) -> RayWorkers:
    """Starts ``gprl-py-worker`` processes on a Ray cluster for the run at ``coordinator`` (``http://HOST:PORT``,
    an address the nodes can reach: the run's ``listen=``): ``nodes`` tasks (default: one per alive node, spread
    over them), each reserving ``procs`` CPUs (default: all of a node's, Ray's count) for that many simulation
    processes. ``token`` is the run's token (its text: each task writes it to a private file on its node);
    ``imports`` are modules that register the environments, importable on every node."""
    try:
        import ray
    except ImportError as err:
        raise GprlError("ray_workers needs Ray: pip install ray, then ray.init(address=...)") from err
    if not ray.is_initialized():
        raise GprlError("ray_workers needs a Ray connection: call ray.init(address=...) first")
    alive = [n for n in ray.nodes() if n.get("Alive")]
    count = nodes if nodes is not None else len(alive)
    if count < 1:
        raise ValueError(f"nodes must be at least 1, got {count}")
    if procs is None:
        procs = min(int(n.get("Resources", {}).get("CPU", 1)) for n in alive) or 1
    if procs < 1:
        raise ValueError(f"procs must be at least 1, got {procs}")
    task = ray.remote(num_cpus=procs, scheduling_strategy="SPREAD", max_retries=0)(_serve)
    refs = [task.remote(coordinator, procs, token, tuple(imports), f"{name}-{i}") for i in range(count)]
    return RayWorkers(refs)


__all__ = ["RayWorkers", "ray_workers"]
