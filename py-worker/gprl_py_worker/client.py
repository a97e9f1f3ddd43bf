"""The worker's session with a coordinator: RunInfo, then Register, then a Work stream until the run is over.

The flow follows the Rust worker's (``worker/src/remote/client.rs``) so both behave alike:

1. ``RunInfo`` tells which environments the run needs (``--env`` overrides it, and is needed when the
   coordinator does not implement RunInfo). Each is made with ``gymnasium.make`` here, so an id this machine
   cannot run is refused before registering, with gymnasium's message.
2. ``Register`` advertises their specs with ``slots = --procs``.
3. ``Work`` (a bidirectional stream) is the heartbeat and the job channel. The worker grants credit for
   :data:`PREFETCH` jobs per process, so none waits for the network; the coordinator sends jobs and the programs
   they need as they are queued, up to that credit; results go back a few per message (``_flush_due``), each
   returning one credit. The worker sends a message at least twice per heartbeat period. A thread reads the coordinator's
   side of the stream and wakes the main loop through a socket pair, so the main loop waits on the
   simulation processes and the network at once.

An unreachable coordinator is retried with capped exponential backoff for ``reconnect_timeout`` seconds; a lost
session (coordinator restarted, stream broken) registers again, quoting the previous worker id. Refusals
(token, protocol version, conflicting spec) are fatal, with the coordinator's message.
"""

from __future__ import annotations

import logging
import os
import queue
import socket
import ssl
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass, field

import grpc

from . import spec
from ._proto import gprl_pb2 as pb
from ._proto import gprl_pb2_grpc as pb_grpc
from .pool import Pool, import_modules
from .simulator import Job, Result
from .wire import (  # noqa: F401 (re-exported: the client's names before wire.py)
    KIND_TO_WIRE,
    ProgramStore,
    WorkerError,
    choose_envs,
    env_info_to_wire,
    error_to_wire,
    job_from_wire,
    result_to_wire,
)

log = logging.getLogger("gprl_py_worker")

#: Largest gRPC message accepted or sent (a message can carry many jobs and programs).
MAX_MESSAGE_BYTES = 64 * 1024 * 1024
#: Credit granted per process, so each finds its next job queued when it finishes one.
PREFETCH = 8
#: Longest a collected result waits for others to share its message (s).
MAX_HOLD = 0.05
#: Time a unary call (RunInfo, Register) may take before the worker gives up on it (s).
CALL_TIMEOUT = 15.0

_FATAL_CODES = {
    grpc.StatusCode.UNAUTHENTICATED,
    grpc.StatusCode.FAILED_PRECONDITION,
    grpc.StatusCode.INVALID_ARGUMENT,
    grpc.StatusCode.PERMISSION_DENIED,
    grpc.StatusCode.OUT_OF_RANGE,
}


@dataclass
class Options:
    """How the worker connects and what it runs."""

    #: ``http://HOST:PORT`` or ``https://HOST:PORT``.
    coordinator: str
    #: Number of simulation processes (the slots advertised).
    procs: int = 1
    #: The run's shared secret, if it has one.
    token: str = ""
    #: This worker's credential for verification (the line ``gprl credential`` printed), if it has one.
    credential: str = ""
    #: PEM bytes of the authority that signed the coordinator's certificate (for https).
    tls_ca_pem: bytes | None = None
    #: Name to check the certificate against instead of the URL's host.
    tls_domain: str | None = None
    #: Modules imported first (third-party gymnasium registrations).
    imports: Sequence[str] = ()
    #: Environments registered from pickled factories first (``--env-factory ID=FILE``): ``(id, file)``.
    factories: Sequence[tuple[str, str]] = ()
    #: Environment ids to advertise instead of the run's (RunInfo's).
    envs: Sequence[str] = ()
    #: Which VM runs the policies (``--vm``: ``auto``, ``rust`` or ``python``).
    vm: str = "auto"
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
        # Ping the connection, so a coordinator that vanished without closing it (power loss, a cut link) ends
        # the stream although it may be quiet for long.
        ("grpc.keepalive_time_ms", 10_000),
        ("grpc.keepalive_timeout_ms", 20_000),
        ("grpc.keepalive_permit_without_calls", 1),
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


def speaks_tls(host: str, port: int, timeout: float = 2.0) -> bool | None:
    """Whether ``host:port`` completes a TLS handshake (certificates are not checked: this only asks what the
    port speaks); ``None`` when the port cannot be reached or does not answer in time."""
    context = ssl.SSLContext(ssl.PROTOCOL_TLS_CLIENT)
    context.check_hostname = False
    context.verify_mode = ssl.CERT_NONE
    try:
        with socket.create_connection((host, port), timeout=timeout) as raw:
            raw.settimeout(timeout)
            try:
                with context.wrap_socket(raw):
                    return True
            except ssl.SSLError:
                # Not TLS: a plain-text server answered with something else, or closed the connection.
                return False
            except ConnectionResetError:
                return False
    except OSError:
        return None


def tls_mismatch(url: str) -> str | None:
    """The fix for a TLS/plain-text mismatch behind a failed call, or ``None`` when the port speaks what ``url``
    says (then the failure is the network's). gRPC reports both mismatches only as an unavailable socket, which would otherwise be
    retried for the whole reconnect timeout."""
    url = url.strip().rstrip("/")
    https = url.startswith("https://")
    target = url.split("://", 1)[-1]
    host, _, port_text = target.rpartition(":")
    host = host.strip("[]")
    if not port_text.isdigit():
        return None
    if https:
        if speaks_tls(host, int(port_text)) is False:
            return (
                f"coordinator {url} answered in plain text, not TLS: connect with http://{target} and no "
                "--tls-ca, or start the coordinator with --tls-cert and --tls-key"
            )
        return None
    if speaks_tls(host, int(port_text)):
        return (
            f"coordinator {url} speaks TLS: connect with https://{target} and --tls-ca CA.pem (the authority "
            "that signed its certificate)"
        )
    return None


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


def _flush_due(pending: int, in_hand: int, procs: int, credit: int, held: float) -> bool:
    """Whether results collected so far go to the coordinator now.

    Each message costs the worker's main process (protobuf, gRPC's threads) and the coordinator about as much
    as the results in it, so results are sent together: when half the credit has come back (the processes
    still hold the other half, enough to cover the round trip to the next jobs), when no job waits behind the
    ones running (the processes would soon be idle: the end of a generation), or when the first of them has
    waited :data:`MAX_HOLD`. None of this changes what the run computes, only when the coordinator hears it.
    """
    return pending >= max(1, credit // 2) or in_hand <= procs or held >= MAX_HOLD


class _SessionLost(Exception):
    """The coordinator no longer serves this session (stream broken or refused); register again."""


class _Stream:
    """One Work stream: :meth:`send` queues a message for gRPC's request thread; a reader thread puts every
    response (or the error or end that closed the stream) in :attr:`inbox` and writes a byte to :attr:`wake`'s
    peer, so the main loop can wait on it beside the simulation processes."""

    _END = object()

    def __init__(self, stub: pb_grpc.CoordinatorStub, first: pb.WorkRequest) -> None:
        self._outbox: queue.SimpleQueue = queue.SimpleQueue()
        self._outbox.put(first)
        self.inbox: queue.SimpleQueue = queue.SimpleQueue()
        self.wake, self._wake_tx = socket.socketpair()
        #: Bytes written to ``wake`` by the reader (a count only it changes), and how many of them the main
        #: loop has seen: :meth:`drain_wake` reads the socket only when there is something to read.
        self.pokes = 0
        self._seen = 0
        self.wake.setblocking(False)
        self._call = stub.Work(self._requests())
        self._reader = threading.Thread(target=self._read, name="gprl-stream-reader", daemon=True)
        self._reader.start()

    def _requests(self):
        while True:
            message = self._outbox.get()
            if message is self._END:
                return
            yield message

    def _read(self) -> None:
        try:
            for response in self._call:
                self.inbox.put(response)
                self._poke()
            self.inbox.put(None)
        except grpc.RpcError as err:
            self.inbox.put(err)
        except Exception as err:  # noqa: BLE001 - anything else also ends the session, with its text
            self.inbox.put(RuntimeError(f"{type(err).__name__}: {err}"))
        self._poke()

    def _poke(self) -> None:
        try:
            self._wake_tx.send(b"x")
        except OSError:
            pass
        # Counted once written: a drain that sees this count finds the byte there.
        self.pokes += 1

    def send(self, message: pb.WorkRequest) -> None:
        """Queues ``message`` for the coordinator."""
        self._outbox.put(message)

    def drain_wake(self) -> None:
        """Empties the wake socket (the inbox is what counts)."""
        pokes = self.pokes
        if pokes == self._seen:
            return
        self._seen = pokes
        try:
            while self.wake.recv(4096):
                pass
        except (BlockingIOError, OSError):
            pass

    def close(self) -> None:
        """Ends our side of the stream and cancels the call."""
        self._outbox.put(self._END)
        self._call.cancel()
        self._reader.join(timeout=2.0)
        self.wake.close()
        self._wake_tx.close()


class Worker:
    """One worker process: the connection, the program store and the simulation pool."""

    def __init__(self, opts: Options) -> None:
        self.opts = opts
        self.results_sent = 0
        self.sessions = 0
        self._store = ProgramStore()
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
        """Sleeps before the next attempt, or raises once the coordinator was unreachable for too long (or at
        once, when the failure is a TLS/plain-text mismatch rather than the network's)."""
        mismatch = tls_mismatch(self.opts.coordinator)
        if mismatch is not None:
            raise WorkerError(mismatch)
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

    def register(
        self,
        infos: Sequence[spec.EnvInfo],
        slots: int,
        previous_id: str,
        unavailable: Sequence[tuple[str, str]] = (),
    ) -> pb.RegisterResponse:
        """Registers (retrying while the coordinator is unreachable) and returns the session. ``unavailable``
        lists (id, error) of environments this machine cannot make, so the coordinator can say why it waits."""
        request = pb.RegisterRequest(
            protocol_version=pb.PROTOCOL_VERSION_CURRENT,
            kind=pb.WORKER_KIND_PYTHON,
            token=self.opts.token,
            name=self.opts.name,
            slots=slots,
            envs=[env_info_to_wire(i) for i in infos],
            previous_worker_id=previous_id,
            unavailable_envs=[pb.EnvFailure(id=i, error=e) for i, e in unavailable],
            credential=self.opts.credential,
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

    def report_unavailable(self, unavailable: Sequence[tuple[str, str]]) -> None:
        """Sends a registration that only reports environments this worker cannot make; the coordinator
        records it and refuses the session, as expected. A coordinator that cannot be reached is not waited for."""
        request = pb.RegisterRequest(
            protocol_version=pb.PROTOCOL_VERSION_CURRENT,
            kind=pb.WORKER_KIND_PYTHON,
            token=self.opts.token,
            name=self.opts.name,
            slots=self.opts.procs,
            unavailable_envs=[pb.EnvFailure(id=i, error=e) for i, e in unavailable],
        )
        try:
            self._connect().Register(request, timeout=CALL_TIMEOUT)
        except grpc.RpcError as err:
            log.debug("the coordinator answered the report with %s", _describe(err))

    def run(self) -> int:
        """Serves the run until the coordinator ends it; returns the number of results sent."""
        try:
            import_modules(self.opts.imports, self.opts.factories)
        except Exception as err:  # any failure of a user's module: report it in one line, not a traceback
            raise WorkerError(f"--import failed: {type(err).__name__}: {err}") from err
        env_ids = self.run_info()
        infos = []
        unavailable: list[tuple[str, str]] = []
        for env_id in env_ids:
            try:
                infos.append(spec.probe(env_id))
            except spec.EnvUnavailable as err:
                log.warning("%s", err)
                unavailable.append((env_id, str(err)))
        if not infos:
            # Tell the coordinator why this worker cannot help (its log and its wait message name us and the
            # error), then stop with the same error.
            self.report_unavailable(unavailable)
            raise WorkerError(unavailable[0][1])
        served = {(i.id, i.implementation, i.version) for i in infos}
        log.info("running %s with %d simulation process(es)", ", ".join(i.label for i in infos), self.opts.procs)
        with Pool(self.opts.procs, self.opts.imports, self.opts.factories, self.opts.vm) as pool:
            previous_id = ""
            while True:
                session = self.register(infos, pool.size, previous_id, unavailable)
                self.sessions += 1
                # The name is the one the user gave (--name); the session id is the coordinator's.
                log.info(
                    "registered with %s as worker %s, session %s",
                    self.opts.coordinator,
                    self.opts.name,
                    session.worker_id,
                )
                try:
                    self._work_loop(session, pool, served)
                    log.info("the coordinator ended the run; %d results returned", self.results_sent)
                    return self.results_sent
                except _SessionLost as lost:
                    log.warning("lost the coordinator session (%s); registering again", lost)
                    previous_id = session.worker_id
                    pool.drop_queued()

    def _work_loop(self, session: pb.RegisterResponse, pool: Pool, served: set[tuple[str, str, str]]) -> None:
        stub = self._connect()
        generation = self.sessions
        # A message at least twice per heartbeat period, so one late message never costs the leases.
        heartbeat = max(session.heartbeat_ms, 20) / 1000.0 / 2
        credit = pool.size * PREFETCH
        first = pb.WorkRequest(worker_id=session.worker_id, credit=credit)
        stream = _Stream(stub, first)
        # Results wait here until enough have come to send them in one message (see `_flush_due`).
        pending: list[Result] = []
        held_since = 0.0
        try:
            last_sent = time.monotonic()
            while True:
                now = time.monotonic()
                wait = max(0.0, heartbeat - (now - last_sent))
                if pending:
                    wait = min(wait, max(0.0, MAX_HOLD - (now - held_since)))
                results = [r for r in pool.collect(wait, wake=stream.wake) if r.session == generation]
                stream.drain_wake()
                now = time.monotonic()
                if results and not pending:
                    held_since = now
                pending.extend(results)
                if pending and _flush_due(len(pending), pool.outstanding, pool.size, credit, now - held_since):
                    # Every result was one credit; granting it back brings the next jobs.
                    stream.send(pb.WorkRequest(results=[result_to_wire(r) for r in pending], credit=len(pending)))
                    self.results_sent += len(pending)
                    pending = []
                    last_sent = now
                elif now - last_sent >= heartbeat:
                    stream.send(pb.WorkRequest())
                    last_sent = now
                while True:
                    try:
                        item = stream.inbox.get_nowait()
                    except queue.Empty:
                        break
                    if item is None:
                        raise _SessionLost("the coordinator closed the job stream")
                    if isinstance(item, grpc.RpcError):
                        if item.code() in (grpc.StatusCode.INVALID_ARGUMENT, grpc.StatusCode.FAILED_PRECONDITION):
                            raise _refused(item, "job stream")
                        raise _SessionLost(_describe(item))
                    if isinstance(item, Exception):
                        raise _SessionLost(str(item))
                    if item.shutdown:
                        return
                    for program in item.programs:
                        self._store.insert(program.hash, bytes(program.bytecode))
                    for job in item.jobs:
                        self._dispatch(job, item, pool, served, generation)
        finally:
            stream.close()

    def _dispatch(self, job: pb.Job, response: pb.WorkResponse, pool: Pool, served: set, generation: int) -> None:
        item = job_from_wire(job, response, self._store, served, generation)
        if isinstance(item, Job):
            pool.submit(item)
        else:
            pool.fail(item)

    def close(self) -> None:
        """Closes the connection."""
        self._disconnect()
