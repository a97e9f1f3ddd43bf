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
import select
import selectors
import signal
from collections.abc import Sequence
from dataclasses import dataclass, field

from .simulator import FailureKind, Job, JobFailure, Result, Simulator
from .vm import use_rust

#: Jobs a process holds at most, the one it runs included: enough that it still has work while the main process
#: handles a message of its results and sends it more.
DEPTH = 4
#: Results a process gathers before sending them in one message (fewer wake-ups of the main process); it sends
#: fewer when no job waits on its pipe, so a result waits at most for one episode.
RESULTS_PER_MESSAGE = 2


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


def _job_to_pipe(job: Job) -> tuple:
    # Plain tuples over the pipes: pickling a class instance (and unpickling it) cost more than the rest of a
    # job's handling in the main process.
    return tuple(job)


def _job_from_pipe(m: tuple) -> Job:
    return Job._make(m)


def _result_to_pipe(r: Result) -> tuple:
    error = None if r.error is None else (r.error.kind.value, r.error.message, r.error.retryable)
    return (r.lease_id, r.episode_return, r.steps, r.descriptor, error, r.session)


def _result_from_pipe(m: tuple) -> Result:
    if m[4] is None:
        return Result._make(m)
    return Result(m[0], m[1], m[2], m[3], JobFailure(FailureKind(m[4][0]), m[4][1], m[4][2]), m[5])


def _serve(
    conn: multiprocessing.connection.Connection,
    modules: Sequence[str],
    factories: Sequence[tuple[str, str]] = (),
    vm: str = "auto",
) -> None:
    """A simulation process: runs the jobs of each message received (a list), sending each result as it is
    made, until the pipe closes or says ``None``."""
    import_modules(modules, factories)
    sim = Simulator(vm=vm)
    held: list = []
    try:
        while True:
            try:
                jobs = conn.recv()
            except EOFError:
                break
            if jobs is None:
                break
            for job in jobs:
                held.append(_result_to_pipe(sim.run(_job_from_pipe(job))))
                if len(held) >= RESULTS_PER_MESSAGE or not select.select([conn], [], [], 0)[0]:
                    conn.send(held)
                    held = []
            if held:
                conn.send(held)
                held = []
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

    def __init__(
        self, procs: int, modules: Sequence[str] = (), factories: Sequence[tuple[str, str]] = (), vm: str = "auto"
    ) -> None:
        if procs < 1:
            raise ValueError(f"--procs must be at least 1, got {procs}")
        # Checked here, where the caller sees it, not in each simulation process.
        use_rust(vm)
        self._vm = vm
        self._ctx = _context()
        self._modules = tuple(modules)
        self._factories = tuple(factories)
        # One selector for the whole life of the pool: every process's pipe and exit sentinel, and the caller's
        # wake object. Building one per wait (as ``multiprocessing.connection.wait`` and ``Connection.poll`` do)
        # cost more of the main process than anything else it did per job.
        self._selector = selectors.DefaultSelector()
        self._wake: object | None = None
        self._procs = [self._start() for _ in range(procs)]
        self._queue: collections.deque[Job] = collections.deque()
        self._ready: list[Result] = []

    def _start(self) -> _Proc:
        parent, child = self._ctx.Pipe()
        args = (child, self._modules, self._factories, self._vm)
        process = self._ctx.Process(target=_serve, args=args, daemon=True, name="gprl-sim")
        process.start()
        child.close()
        proc = _Proc(process, parent)
        # The data says which process and what: its pipe has results, or its sentinel says it exited.
        self._selector.register(parent, selectors.EVENT_READ, (proc, "pipe"))
        self._selector.register(process.sentinel, selectors.EVENT_READ, (proc, "exit"))
        return proc

    @property
    def size(self) -> int:
        """Number of simulation processes."""
        return len(self._procs)

    @property
    def outstanding(self) -> int:
        """Jobs submitted whose results have not been collected yet."""
        return len(self._queue) + sum(len(p.jobs) for p in self._procs) + len(self._ready)

    def submit(self, job: Job) -> None:
        """Queues a job; the next :meth:`collect` hands it to the first process with room (jobs submitted
        together go to a process in one message)."""
        self._queue.append(job)

    def drop_queued(self) -> None:
        """Forgets jobs not yet handed to a process (their session ended; the coordinator re-queues them)."""
        self._queue.clear()

    def fail(self, result: Result) -> None:
        """Adds a result made without simulating (a job refused by the main process)."""
        self._ready.append(result)

    def _dispatch(self) -> None:
        if not self._queue:
            return
        for p in sorted(self._procs, key=lambda p: len(p.jobs)):
            batch = []
            while self._queue and len(p.jobs) < DEPTH:
                job = self._queue.popleft()
                batch.append(_job_to_pipe(job))
                p.jobs[job.lease_id] = job
            if batch:
                try:
                    p.conn.send(batch)
                except (BrokenPipeError, OSError):
                    # The process is gone; its death is noticed (and these jobs failed) in collect.
                    pass

    def _replace(self, dead: _Proc) -> None:
        index = self._procs.index(dead)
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
        self._selector.unregister(dead.conn)
        self._selector.unregister(dead.process.sentinel)
        dead.conn.close()
        self._procs[index] = self._start()

    def _set_wake(self, wake: object | None) -> None:
        if wake is self._wake:
            return
        if self._wake is not None:
            try:
                self._selector.unregister(self._wake)
            except (KeyError, ValueError):
                # Closed by its owner since (a session's stream): nothing to wait on any more.
                pass
        self._wake = wake
        if wake is not None:
            self._selector.register(wake, selectors.EVENT_READ, (None, "wake"))

    def _drain(self, proc: _Proc) -> bool:
        """Receives one result from ``proc``'s pipe; False once the pipe is closed (the process died)."""
        try:
            results = [_result_from_pipe(m) for m in proc.conn.recv()]
        except (EOFError, OSError):
            return False
        for result in results:
            proc.jobs.pop(result.lease_id, None)
            self._ready.append(result)
        return True

    def collect(self, timeout: float, wake: object | None = None) -> list[Result]:
        """Waits up to ``timeout`` seconds for at least one result, or until ``wake`` (a socket or connection,
        anything with a ``fileno``) is readable, and returns every result available."""
        self._set_wake(wake)
        self._dispatch()
        wait = 0.0 if self._ready else timeout
        dead: list[_Proc] = []
        while True:
            events = self._selector.select(wait)
            pipes = False
            for key, _ in events:
                proc, what = key.data
                if proc is None or proc in dead:
                    continue
                if what == "pipe":
                    pipes = True
                    if not self._drain(proc):
                        dead.append(proc)
                elif proc.conn.poll(0):
                    # Exited, but results it sent before dying come first; the pipe is read on the next pass.
                    pipes = True
                else:
                    dead.append(proc)
            if not pipes:
                break
            # Level-triggered: look again at once for messages still in the pipes, without waiting.
            wait = 0.0
        for proc in dead:
            proc.process.join(timeout=1.0)
            self._replace(proc)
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
        self._selector.close()

    def __enter__(self) -> Pool:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

