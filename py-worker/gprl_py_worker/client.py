"""The worker's session with a coordinator: RunInfo, then Register, then Poll until the run is over.

The flow follows the Rust worker's (``worker/src/remote/client.rs``) so both behave alike:

1. ``RunInfo`` tells which environments the run needs (``--env`` overrides it, and is needed when the
   coordinator does not implement RunInfo). Each is made with ``gymnasium.make`` here, so an id this machine
   cannot run is refused before registering, with gymnasium's message.
2. ``Register`` advertises their specs with ``slots = --procs``.
3. ``Poll`` is the heartbeat and the job channel: results go in, jobs and the programs they need come out.
   The worker polls at least twice per heartbeat period, long-polls (``wait_ms``) only when idle, and asks for
   :data:`PREFETCH` jobs per process so none waits for the network.

An unreachable coordinator is retried with capped exponential backoff for ``reconnect_timeout`` seconds; a lost
session (coordinator restarted, poll failed) registers again, quoting the previous worker id. Refusals
(token, protocol version, conflicting spec) are fatal, with the coordinator's message.
"""

from __future__ import annotations

import logging
import os
import socket
import time
from collections import OrderedDict
from collections.abc import Sequence
from dataclasses import dataclass, field

import grpc

from . import spec
from ._proto import gprl_pb2 as pb
from ._proto import gprl_pb2_grpc as pb_grpc
from .pool import Pool, import_modules
from .simulator import FailureKind, Job, JobFailure, Result

log = logging.getLogger("gprl_py_worker")

#: Largest gRPC message accepted or sent (a Poll carries many jobs and programs).
MAX_MESSAGE_BYTES = 64 * 1024 * 1024
#: Jobs asked for per process, so each finds its next job queued when it finishes one.
PREFETCH = 8
#: How long the coordinator may hold a poll of an idle worker (ms).
IDLE_WAIT_MS = 100
#: Shortest pause between two polls of an idle worker that got no job (ms).
IDLE_FLOOR_MS = 10
#: Time one call may take beyond its long-poll before the worker gives up on it (s).
CALL_TIMEOUT = 15.0
#: Programs kept in the main process's cache.
PROGRAM_CAPACITY = 100_000

_FATAL_CODES = {
    grpc.StatusCode.UNAUTHENTICATED,
    grpc.StatusCode.FAILED_PRECONDITION,
    grpc.StatusCode.INVALID_ARGUMENT,
    grpc.StatusCode.PERMISSION_DENIED,
    grpc.StatusCode.OUT_OF_RANGE,
}


class WorkerError(RuntimeError):
    """Why the worker stopped without the coordinator ending the run (the message says what to do)."""


@dataclass
class Options:
    """How the worker connects and what it runs."""

    #: ``http://HOST:PORT`` or ``https://HOST:PORT``.
    coordinator: str
    #: Number of simulation processes (the slots advertised).
    procs: int = 1
    #: The run's shared secret, if it has one.
    token: str = ""
    #: PEM bytes of the authority that signed the coordinator's certificate (for https).
    tls_ca_pem: bytes | None = None
    #: Name to check the certificate against instead of the URL's host.
    tls_domain: str | None = None
    #: Modules imported first (third-party gymnasium registrations).
    imports: Sequence[str] = ()
    #: Environment ids to advertise instead of the run's (RunInfo's).
    envs: Sequence[str] = ()
    #: Seconds to keep retrying an unreachable coordinator.
    reconnect_timeout: float = 300.0
    #: The name shown in the coordinator's logs.
    name: str = field(default_factory=lambda: f"{socket.gethostname()}:{os.getpid()}")


class Backoff:
    """Delays that double from ``initial`` up to ``cap``; :meth:`reset` after a success."""

    def __init__(self, initial: float = 0.1, cap: float = 5.0) -> None:
        self.initial = initial
        self.cap = cap
        self._next = initial

    def next_delay(self) -> float:
        """The delay to wait now; the following one doubles."""
        delay = self._next
        self._next = min(self._next * 2, self.cap)
        return delay

    def reset(self) -> None:
        """Back to the initial delay."""
        self._next = self.initial


def channel_for(opts: Options) -> grpc.Channel:
    """A channel to the coordinator URL (plain for ``http://``, TLS with ``--tls-ca`` for ``https://``)."""
    url = opts.coordinator.strip()
    if url.startswith("http://"):
        https, target = False, url[len("http://") :]
    elif url.startswith("https://"):
        https, target = True, url[len("https://") :]
    else:
        raise WorkerError(f"coordinator URL {url!r} must start with http:// or https://")
    target = target.rstrip("/")
    if not target or "/" in target:
        raise WorkerError(f"coordinator URL {url!r} must be http://HOST:PORT (no path)")
    options = [
        ("grpc.max_receive_message_length", MAX_MESSAGE_BYTES),
        ("grpc.max_send_message_length", MAX_MESSAGE_BYTES),
        # Fail fast while the coordinator is down; the worker's own backoff does the retrying.
        ("grpc.initial_reconnect_backoff_ms", 100),
        ("grpc.max_reconnect_backoff_ms", 1000),
    ]
    if https:
        if opts.tls_ca_pem is None:
            raise WorkerError(
                f"coordinator URL {url!r} is https:// but no --tls-ca was given to verify its certificate"
            )
        if opts.tls_domain:
            options.append(("grpc.ssl_target_name_override", opts.tls_domain))
        return grpc.secure_channel(target, grpc.ssl_channel_credentials(root_certificates=opts.tls_ca_pem), options)
    if opts.tls_ca_pem is not None:
        raise WorkerError(f"--tls-ca was given but the coordinator URL {url!r} is not https://")
    return grpc.insecure_channel(target, options)


def _describe(err: grpc.RpcError) -> str:
    code = err.code() if hasattr(err, "code") else None
    details = err.details() if hasattr(err, "details") else str(err)
    return f"{code.name if code else 'ERROR'}: {details}"


def _refused(err: grpc.RpcError, what: str) -> WorkerError:
    code = err.code()
    if code == grpc.StatusCode.UNAUTHENTICATED:
        details = err.details() or ""
        # The coordinator's message usually names --token-file already; say it once.
        hint = "" if "--token-file" in details else "; pass the run's token with --token-file"
        return WorkerError(f"the coordinator rejected this worker's token (UNAUTHENTICATED): {details}{hint}")
    return WorkerError(f"the coordinator refused this worker's {what} ({code.name}): {err.details()}")


def env_info_to_wire(info: spec.EnvInfo) -> pb.EnvSpec:
    """The protocol's ``EnvSpec`` for an environment."""
    return pb.EnvSpec(
        id=info.id,
        implementation=info.implementation,
        version=info.version,
        observation=pb.Space(discrete_n=0, low=info.obs_low, high=info.obs_high, names=info.obs_names),
        action=pb.Space(discrete_n=info.action_n, low=info.action_low, high=info.action_high, names=info.action_names),
        max_episode_steps=info.max_episode_steps,
    )


#: The wire enum ``JobErrorKind`` of each failure kind.
KIND_TO_WIRE: dict[FailureKind, int] = {
    FailureKind.BYTECODE: pb.JOB_ERROR_KIND_BYTECODE,
    FailureKind.ENV: pb.JOB_ERROR_KIND_ENV,
    FailureKind.MISSING_PROGRAM: pb.JOB_ERROR_KIND_MISSING_PROGRAM,
    FailureKind.MALFORMED: pb.JOB_ERROR_KIND_MALFORMED,
    FailureKind.INTERNAL: pb.JOB_ERROR_KIND_INTERNAL,
}


def error_to_wire(failure: JobFailure) -> pb.JobError:
    """The protocol's ``JobError`` for a failure: the ``error_kind`` enum, and the deprecated ``kind`` string too,
    for coordinators older than the enum."""
    kind = FailureKind(failure.kind)
    return pb.JobError(
        message=failure.message,
        retryable=failure.retryable,
        kind=kind.value,
        error_kind=KIND_TO_WIRE[kind],
    )


def result_to_wire(result: Result) -> pb.JobResult:
    """The protocol's ``JobResult`` for a result."""
    if result.error is not None:
        return pb.JobResult(lease_id=result.lease_id, error=error_to_wire(result.error))
    return pb.JobResult(
        lease_id=result.lease_id,
        episode_return=result.episode_return,
        steps=result.steps,
        descriptor=result.descriptor,
    )


def choose_envs(refs: Sequence[pb.EnvRef]) -> list[str]:
    """The ids of the run's environments this worker implements; any other implementation or gymnasium
    version is an error naming both (a run that needs gprl's native CartPole is no job for gymnasium's)."""
    ids = []
    for ref in refs:
        if ref.implementation not in ("", spec.IMPLEMENTATION):
            raise WorkerError(
                f"the run needs {ref.id} implemented by {ref.implementation!r}; this Python worker runs gymnasium's "
                f"(start the coordinator with --env-impl gymnasium, or use gprl-worker)"
            )
        if ref.version not in ("", spec.VERSION):
            raise WorkerError(
                f"the run needs {ref.id} from gymnasium {ref.version}, but this worker has gymnasium {spec.VERSION}"
            )
        if ref.id not in ids:
            ids.append(ref.id)
    if not ids:
        raise WorkerError("the coordinator's run lists no environments; pass --env ID")
    return ids


class _ProgramStore:
    """The programs the coordinator sent this worker, by hash, least recently used evicted first."""

    def __init__(self, capacity: int = PROGRAM_CAPACITY) -> None:
        self._items: OrderedDict[str, bytes] = OrderedDict()
        self._capacity = capacity

    def insert(self, hash_hex: str, data: bytes) -> None:
        self._items[hash_hex] = data
        self._items.move_to_end(hash_hex)
        while len(self._items) > self._capacity:
            self._items.popitem(last=False)

    def get(self, hash_hex: str) -> bytes | None:
        data = self._items.get(hash_hex)
        if data is not None:
            self._items.move_to_end(hash_hex)
        return data


class _SessionLost(Exception):
    """The coordinator no longer answers this session's polls; register again."""


class Worker:
    """One worker process: the connection, the program store and the simulation pool."""

    def __init__(self, opts: Options) -> None:
        self.opts = opts
        self.results_sent = 0
        self.sessions = 0
        self._store = _ProgramStore()
        self._backoff = Backoff()
        self._unreachable_since: float | None = None
        self._channel: grpc.Channel | None = None
        self._stub: pb_grpc.CoordinatorStub | None = None

    # -- connection -------------------------------------------------------------------------------------

    def _connect(self) -> pb_grpc.CoordinatorStub:
        if self._stub is None:
            self._channel = channel_for(self.opts)
            self._stub = pb_grpc.CoordinatorStub(self._channel)
        return self._stub

    def _disconnect(self) -> None:
        if self._channel is not None:
            self._channel.close()
        self._channel = None
        self._stub = None

    def _retry_later(self, why: str) -> None:
        """Sleeps before the next attempt, or raises once the coordinator was unreachable for too long."""
        now = time.monotonic()
        if self._unreachable_since is None:
            self._unreachable_since = now
        waited = now - self._unreachable_since
        if waited >= self.opts.reconnect_timeout:
            raise WorkerError(f"coordinator {self.opts.coordinator} unreachable for {waited:.0f} s, giving up: {why}")
        # The last wait ends at the deadline, so the worker gives up when --reconnect-timeout says, not a
        # whole backoff step later.
        delay = min(self._backoff.next_delay(), self.opts.reconnect_timeout - waited)
        log.warning("coordinator %s unreachable (%s); retrying in %.1f s", self.opts.coordinator, why, delay)
        self._disconnect()
        time.sleep(delay)

    def _reached(self) -> None:
        self._unreachable_since = None
        self._backoff.reset()

    # -- the run ----------------------------------------------------------------------------------------

    def run_info(self) -> list[str]:
        """The environment ids to advertise: ``--env``, or the run's from RunInfo."""
        while True:
            stub = self._connect()
            request = pb.RunInfoRequest(protocol_version=pb.PROTOCOL_VERSION_CURRENT, token=self.opts.token)
            try:
                response = stub.RunInfo(request, timeout=CALL_TIMEOUT)
            except grpc.RpcError as err:
                code = err.code()
                if code == grpc.StatusCode.UNIMPLEMENTED and self.opts.envs:
                    self._reached()
                    return list(self.opts.envs)
                if code == grpc.StatusCode.UNIMPLEMENTED:
                    raise WorkerError(
                        f"coordinator {self.opts.coordinator} does not tell its run's environments (RunInfo is "
                        "unimplemented); pass them with --env ID"
                    ) from err
                if code in _FATAL_CODES:
                    raise _refused(err, "run-info request") from err
                self._retry_later(_describe(err))
                continue
            self._reached()
            if self.opts.envs:
                return list(self.opts.envs)
            return choose_envs(response.envs)

    def register(self, infos: Sequence[spec.EnvInfo], slots: int, previous_id: str) -> pb.RegisterResponse:
        """Registers (retrying while the coordinator is unreachable) and returns the session."""
        request = pb.RegisterRequest(
            protocol_version=pb.PROTOCOL_VERSION_CURRENT,
            kind=pb.WORKER_KIND_PYTHON,
            token=self.opts.token,
            name=self.opts.name,
            slots=slots,
            envs=[env_info_to_wire(i) for i in infos],
            previous_worker_id=previous_id,
        )
        while True:
            stub = self._connect()
            try:
                response = stub.Register(request, timeout=CALL_TIMEOUT)
            except grpc.RpcError as err:
                if err.code() in _FATAL_CODES:
                    raise _refused(err, "registration") from err
                self._retry_later(_describe(err))
                continue
            self._reached()
            return response

    def run(self) -> int:
        """Serves the run until the coordinator ends it; returns the number of results sent."""
        try:
            import_modules(self.opts.imports)
        except Exception as err:  # any failure of a user's module: report it in one line, not a traceback
            raise WorkerError(f"--import failed: {type(err).__name__}: {err}") from err
        env_ids = self.run_info()
        infos = []
        for env_id in env_ids:
            try:
                infos.append(spec.probe(env_id))
            except spec.EnvUnavailable as err:
                raise WorkerError(str(err)) from err
        served = {(i.id, i.implementation, i.version) for i in infos}
        log.info("running %s with %d simulation process(es)", ", ".join(i.label for i in infos), self.opts.procs)
        with Pool(self.opts.procs, self.opts.imports) as pool:
            previous_id = ""
            while True:
                session = self.register(infos, pool.size, previous_id)
                self.sessions += 1
                log.info("registered with %s as %s", self.opts.coordinator, session.worker_id)
                try:
                    self._poll_loop(session, pool, served)
                    log.info("the coordinator ended the run; %d results returned", self.results_sent)
                    return self.results_sent
                except _SessionLost as lost:
                    log.warning("lost the coordinator session (%s); registering again", lost)
                    previous_id = session.worker_id
                    pool.drop_queued()

    def _poll_loop(self, session: pb.RegisterResponse, pool: Pool, served: set[tuple[str, str, str]]) -> None:
        stub = self._connect()
        generation = self.sessions
        # Poll at least twice per heartbeat period, so one late poll never costs the leases.
        heartbeat = max(session.heartbeat_ms, 20) / 1000.0 / 2
        max_batch = session.max_batch or 1 << 30
        pending: list[Result] = []
        last_poll = 0.0
        while True:
            # Wait until a poll is useful: the heartbeat is due, the worker is idle, or results are ready while
            # a process is about to run dry.
            while True:
                in_flight = pool.outstanding
                elapsed = time.monotonic() - last_poll
                if elapsed >= heartbeat or in_flight == 0 or (pending and in_flight < pool.size):
                    break
                pending.extend(r for r in pool.collect(heartbeat - elapsed) if r.session == generation)
            pending.extend(r for r in pool.collect(0.0) if r.session == generation)
            in_flight = pool.outstanding
            wait_ms = IDLE_WAIT_MS if in_flight == 0 and not pending else 0
            want = max(0, min(max_batch, pool.size * PREFETCH - in_flight))
            request = pb.PollRequest(
                worker_id=session.worker_id,
                results=[result_to_wire(r) for r in pending],
                want=want,
                wait_ms=wait_ms,
            )
            try:
                response = stub.Poll(request, timeout=CALL_TIMEOUT + wait_ms / 1000.0)
            except grpc.RpcError as err:
                if err.code() in (grpc.StatusCode.INVALID_ARGUMENT, grpc.StatusCode.FAILED_PRECONDITION):
                    raise _refused(err, "poll") from err
                raise _SessionLost(_describe(err)) from err
            last_poll = time.monotonic()
            self.results_sent += len(pending)
            pending = []
            if response.shutdown:
                return
            for program in response.programs:
                self._store.insert(program.hash, bytes(program.bytecode))
            for job in response.jobs:
                self._dispatch(job, response, pool, served, generation)
            if not response.jobs and pool.outstanding == 0:
                # The coordinator's hint, or a short pause so a coordinator that ignores wait_ms is not spun on.
                time.sleep(min(max(response.retry_after_ms, IDLE_FLOOR_MS), 5000) / 1000.0)

    def _dispatch(self, job: pb.Job, response: pb.PollResponse, pool: Pool, served: set, generation: int) -> None:
        def refuse(kind: FailureKind, message: str, retryable: bool) -> None:
            pool.fail(Result(job.lease_id, error=JobFailure(kind, message, retryable), session=generation))

        if job.env_index >= len(response.envs):
            refuse(
                FailureKind.MALFORMED,
                f"job {job.lease_id} names environment #{job.env_index} but the response lists {len(response.envs)}",
                True,
            )
            return
        env = response.envs[job.env_index]
        # Empty fields mean "any", as in RunInfo; anything named must be what this worker registered.
        key = (env.id, env.implementation or spec.IMPLEMENTATION, env.version or spec.VERSION)
        if key not in served:
            refuse(
                FailureKind.ENV,
                f"environment {env.id} ({env.implementation} {env.version}) is not served by this worker",
                True,
            )
            return
        program = self._store.get(job.program_hash)
        if program is None:
            refuse(FailureKind.MISSING_PROGRAM, f"program {job.program_hash} is not in this worker's cache", True)
            return
        pool.submit(
            Job(
                lease_id=job.lease_id,
                env_id=env.id,
                program_hash=job.program_hash,
                program=program,
                seed=job.seed,
                descriptor_indices=tuple(job.descriptor_indices),
                session=generation,
            )
        )

    def close(self) -> None:
        """Closes the connection."""
        self._disconnect()
