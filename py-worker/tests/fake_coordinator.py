"""A scripted in-process coordinator for the worker's tests: it serves RunInfo, Register, Poll and the Work
stream, hands out the jobs it was given (sending each program once per session, at most the credit the worker
granted on a stream), records what comes back and ends the run when every job has a result."""

from __future__ import annotations

import threading
from concurrent import futures
from dataclasses import dataclass, field

import grpc

from gprl_py_worker._proto import gprl_pb2 as pb
from gprl_py_worker._proto import gprl_pb2_grpc as pb_grpc


@dataclass
class FakeJob:
    """A job to hand out: the env (index into ``envs``), the program bytes (``None``: never sent), the seed."""

    env_index: int
    program_hash: str
    program: bytes | None
    seed: int
    descriptor_indices: tuple[int, ...] = ()


@dataclass
class FakeCoordinator(pb_grpc.CoordinatorServicer):
    """The scripted service; start it with :func:`serve`."""

    envs: list[pb.EnvRef]
    jobs: list[FakeJob] = field(default_factory=list)
    token: str = ""
    heartbeat_ms: int = 2000
    registrations: list[pb.RegisterRequest] = field(default_factory=list)
    results: dict[int, pb.JobResult] = field(default_factory=dict)
    #: Polls and Work-stream messages received.
    polls: int = 0
    #: Answer this poll or stream message (1-based count) with NOT_FOUND, as a restarted coordinator would;
    #: 0: never.
    lose_session_at_poll: int = 0
    #: The credit granted on each stream message received, in order.
    credits: list[int] = field(default_factory=list)
    done: threading.Event = field(default_factory=threading.Event)
    _lock: threading.Lock = field(default_factory=threading.Lock)
    _leased: set = field(default_factory=set)
    _sent: set = field(default_factory=set)

    def RunInfo(self, request, context):
        if self.token and request.token != self.token:
            context.abort(grpc.StatusCode.UNAUTHENTICATED, "wrong token")
        return pb.RunInfoResponse(envs=self.envs, protocol_version=pb.PROTOCOL_VERSION_CURRENT)

    def Register(self, request, context):
        if self.token and request.token != self.token:
            context.abort(grpc.StatusCode.UNAUTHENTICATED, "wrong token")
        with self._lock:
            self.registrations.append(request)
            # A new session: what the old one held but did not return is handed out again.
            self._sent = set()
            self._leased = set()
            return pb.RegisterResponse(
                worker_id=f"w{len(self.registrations)}", heartbeat_ms=self.heartbeat_ms, max_batch=8
            )

    def Poll(self, request, context):
        with self._lock:
            self.polls += 1
            if self.polls == self.lose_session_at_poll:
                context.abort(grpc.StatusCode.NOT_FOUND, f"unknown worker {request.worker_id}")
            for r in request.results:
                self.results[r.lease_id] = r
            if len(self.results) == len(self.jobs):
                self.done.set()
                return pb.PollResponse(shutdown=True)
            response = pb.PollResponse(envs=self.envs, retry_after_ms=20)
            self._lease(response, request.want)
            return response

    def Work(self, request_iterator, context):
        credit = 0
        for request in request_iterator:
            with self._lock:
                self.polls += 1
                self.credits.append(request.credit)
                if self.polls == self.lose_session_at_poll:
                    context.abort(grpc.StatusCode.NOT_FOUND, f"unknown worker {request.worker_id}")
                credit += request.credit
                for r in request.results:
                    self.results[r.lease_id] = r
                if len(self.results) == len(self.jobs):
                    self.done.set()
                    yield pb.WorkResponse(shutdown=True)
                    return
                response = pb.PollResponse(envs=self.envs)
                self._lease(response, credit)
                credit -= len(response.jobs)
            if response.jobs:
                yield pb.WorkResponse(jobs=response.jobs, programs=response.programs, envs=response.envs)

    def _lease(self, response, want: int) -> None:
        """Adds up to ``want`` jobs not yet leased in this session (and their programs) to ``response``."""
        for lease, job in enumerate(self.jobs):
            if len(response.jobs) >= want:
                break
            if lease in self.results or lease in self._leased:
                continue
            self._leased.add(lease)
            response.jobs.append(
                pb.Job(
                    lease_id=lease,
                    program_hash=job.program_hash,
                    env_index=job.env_index,
                    seed=job.seed,
                    descriptor_indices=job.descriptor_indices,
                )
            )
            if job.program is not None and job.program_hash not in self._sent:
                self._sent.add(job.program_hash)
                response.programs.append(pb.Program(hash=job.program_hash, bytecode=job.program))


def serve(servicer: FakeCoordinator, port: int = 0, tls: tuple[bytes, bytes] | None = None) -> tuple[grpc.Server, int]:
    """Starts a server for ``servicer`` on 127.0.0.1 (``port`` 0: any free one; ``tls``: PEM key and certificate)
    and returns it and its port."""
    server = grpc.server(futures.ThreadPoolExecutor(max_workers=4))
    pb_grpc.add_CoordinatorServicer_to_server(servicer, server)
    if tls is None:
        bound = server.add_insecure_port(f"127.0.0.1:{port}")
    else:
        bound = server.add_secure_port(f"127.0.0.1:{port}", grpc.ssl_server_credentials([tls]))
    server.start()
    return server, bound
