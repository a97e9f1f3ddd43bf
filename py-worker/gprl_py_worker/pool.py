"""N simulation processes behind one connection: the main process talks gRPC and hands jobs to the pool.

Each process runs a :class:`~gprl_py_worker.simulator.Simulator` (its own environments and compiled programs)
and is fed over a pipe, at most :data:`DEPTH` jobs at a time so none waits idle between polls while the rest
stay queued here, where they can go to whichever process frees up first. A process that dies (a segfaulting
simulator) fails its jobs with a retryable ``internal`` error, as the Rust worker reports a panicking simulator
(the protocol's ``JOB_ERROR_KIND_INTERNAL``: "a simulator that crashed"), and is replaced.
"""

from __future__ import annotations

import collections
import importlib
import multiprocessing
import multiprocessing.connection
import signal
from collections.abc import Sequence
from dataclasses import dataclass, field

from .simulator import FailureKind, Job, JobFailure, Result, Simulator

#: Jobs sent ahead to one process: the one it runs and the one it starts next.
DEPTH = 2


def import_modules(modules: Sequence[str], factories: Sequence[tuple[str, str]] = ()) -> None:
    """Imports the ``--import`` modules (which register third-party gymnasium environments), then registers each
    ``--env-factory`` (:func:`register_factory`)."""
    for name in modules:
        importlib.import_module(name)
    for env_id, path in factories:
        register_factory(env_id, path)


def register_factory(env_id: str, path: str) -> None:
    """Registers ``env_id`` with gymnasium from the pickle in ``path`` (``--env-factory ID=FILE``).

    The file holds a dict written with cloudpickle by the ``gprl`` package (``gprl.train(MyEnv, ...)``):
    ``factory``, a callable that returns a ``gymnasium.Env`` (a class or a function), and
    ``max_episode_steps`` (``None``: the environment ends its own episodes). Loading a pickle runs code: only
    files the user's own process wrote are given here.
    """
    import pickle

    import gymnasium as gym

    with open(path, "rb") as f:
        entry = pickle.load(f)
    if env_id in gym.registry:
        return
    gym.register(id=env_id, entry_point=entry["factory"], max_episode_steps=entry.get("max_episode_steps"))


def _serve(
    conn: multiprocessing.connection.Connection, modules: Sequence[str], factories: Sequence[tuple[str, str]] = ()
) -> None:
    """A simulation process: runs each job received until the pipe closes or says ``None``."""
    import_modules(modules, factories)
    sim = Simulator()
    try:
        while True:
            try:
                job = conn.recv()
            except EOFError:
                break
            if job is None:
                break
            conn.send(sim.run(job))
    except KeyboardInterrupt:
        # The terminal's Ctrl-C reaches the whole process group; the main process does the shutting down.
        pass
    finally:
        sim.close()


@dataclass
class _Proc:
    """One simulation process and the jobs it holds."""

    process: multiprocessing.process.BaseProcess
    conn: multiprocessing.connection.Connection
    jobs: dict = field(default_factory=dict)


def _context() -> multiprocessing.context.BaseContext:
    # forkserver starts processes from a clean server (no gRPC threads copied by fork); spawn elsewhere.
    if "forkserver" in multiprocessing.get_all_start_methods():
        return multiprocessing.get_context("forkserver")
    return multiprocessing.get_context("spawn")


class Pool:
    """``procs`` simulation processes; :meth:`submit` jobs, :meth:`collect` results."""

    def __init__(self, procs: int, modules: Sequence[str] = (), factories: Sequence[tuple[str, str]] = ()) -> None:
        if procs < 1:
            raise ValueError(f"--procs must be at least 1, got {procs}")
        self._ctx = _context()
        self._modules = tuple(modules)
        self._factories = tuple(factories)
        self._procs = [self._start() for _ in range(procs)]
        self._queue: collections.deque[Job] = collections.deque()
        self._ready: list[Result] = []

    def _start(self) -> _Proc:
        parent, child = self._ctx.Pipe()
        process = self._ctx.Process(target=_serve, args=(child, self._modules, self._factories), daemon=True, name="gprl-sim")
        process.start()
        child.close()
        return _Proc(process, parent)

    @property
    def size(self) -> int:
        """Number of simulation processes."""
        return len(self._procs)

    @property
    def outstanding(self) -> int:
        """Jobs submitted whose results have not been collected yet."""
        return len(self._queue) + sum(len(p.jobs) for p in self._procs) + len(self._ready)

    def submit(self, job: Job) -> None:
        """Queues a job; it goes to the first process with room."""
        self._queue.append(job)
        self._dispatch()

    def drop_queued(self) -> None:
        """Forgets jobs not yet handed to a process (their session ended; the coordinator re-queues them)."""
        self._queue.clear()

    def fail(self, result: Result) -> None:
        """Adds a result made without simulating (a job refused by the main process)."""
        self._ready.append(result)

    def _dispatch(self) -> None:
        for p in sorted(self._procs, key=lambda p: len(p.jobs)):
            while self._queue and len(p.jobs) < DEPTH:
                job = self._queue.popleft()
                try:
                    p.conn.send(job)
                except (BrokenPipeError, OSError):
                    # The process is gone; its death is noticed (and this job failed) in collect.
                    pass
                p.jobs[job.lease_id] = job

    def _replace(self, index: int) -> None:
        dead = self._procs[index]
        code = dead.process.exitcode
        how = f"exit code {code}"
        if code is not None and code < 0:
            try:
                how += f", {signal.Signals(-code).name}"
            except ValueError:
                pass
        for job in dead.jobs.values():
            # Internal, not env: the simulator crashed, as a panicking one is in the Rust worker.
            message = (
                f"simulation process {dead.process.pid} died ({how}) before finishing this job "
                f"in environment {job.env_id}; the process was replaced"
            )
            failure = JobFailure(FailureKind.INTERNAL, message, retryable=True)
            self._ready.append(Result(job.lease_id, error=failure, session=job.session))
        dead.conn.close()
        self._procs[index] = self._start()

    def collect(self, timeout: float, wake: object | None = None) -> list[Result]:
        """Waits up to ``timeout`` seconds for at least one result, or until ``wake`` (a socket or connection,
        anything :func:`multiprocessing.connection.wait` accepts) is readable, and returns every result
        available."""
        if not self._ready:
            waitables = [p.conn for p in self._procs if p.jobs] + [p.process.sentinel for p in self._procs]
            if wake is not None:
                waitables.append(wake)
            multiprocessing.connection.wait(waitables, timeout)
        for i, p in enumerate(self._procs):
            try:
                while p.jobs and p.conn.poll():
                    result = p.conn.recv()
                    p.jobs.pop(result.lease_id, None)
                    self._ready.append(result)
            except (EOFError, OSError):
                pass
            if not p.process.is_alive():
                self._replace(i)
        self._dispatch()
        ready, self._ready = self._ready, []
        return ready

    def close(self) -> None:
        """Stops every process (jobs still running are abandoned)."""
        for p in self._procs:
            try:
                p.conn.send(None)
            except (BrokenPipeError, OSError):
                pass
        for p in self._procs:
            p.process.join(timeout=2.0)
            if p.process.is_alive():
                p.process.terminate()
                p.process.join(timeout=2.0)
            p.conn.close()
        self._procs = []

    def __enter__(self) -> Pool:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
