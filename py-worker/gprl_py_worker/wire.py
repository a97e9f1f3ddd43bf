"""The protocol's messages to and from this worker's own types: what the gRPC client (``client.py``) and the pipe
worker (``pipe.py``) share. Only protobuf messages here, no gRPC: the pipe worker never imports grpc.
"""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Sequence

from . import spec
from ._proto import gprl_pb2 as pb
from .simulator import FailureKind, Job, JobFailure, Result

#: Programs kept in the main process's cache.
PROGRAM_CAPACITY = 100_000


class WorkerError(RuntimeError):
    """Why the worker stopped without the coordinator ending the run (the message says what to do)."""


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


class ProgramStore:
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


def job_from_wire(
    job: pb.Job, response: pb.WorkResponse, store: ProgramStore, served: set, session: int = 0
) -> Job | Result:
    """The :class:`Job` a wire job asks for, or the failed :class:`Result` that answers it at once: an environment
    index outside the response's list, an environment this worker did not register (``served`` holds the
    ``(id, implementation, version)`` of those it did), or a program not in ``store``."""

    def refuse(kind: FailureKind, message: str, retryable: bool) -> Result:
        return Result(job.lease_id, error=JobFailure(kind, message, retryable), session=session)

    if job.env_index >= len(response.envs):
        return refuse(
            FailureKind.MALFORMED,
            f"job {job.lease_id} names environment #{job.env_index} but the response lists {len(response.envs)}",
            True,
        )
    env = response.envs[job.env_index]
    # Empty fields mean "any", as in RunInfo; anything named must be what this worker registered.
    key = (env.id, env.implementation or spec.IMPLEMENTATION, env.version or spec.VERSION)
    if key not in served:
        return refuse(
            FailureKind.ENV,
            f"environment {env.id} ({env.implementation} {env.version}) is not served by this worker",
            True,
        )
    program = store.get(job.program_hash)
    if program is None:
        return refuse(FailureKind.MISSING_PROGRAM, f"program {job.program_hash} is not in this worker's cache", True)
    return Job(
        lease_id=job.lease_id,
        env_id=env.id,
        program_hash=job.program_hash,
        program=program,
        seed=job.seed,
        descriptor_indices=tuple(job.descriptor_indices),
        session=session,
    )
