"""The work of one simulation process: jobs in, results out, with environments and compiled policies cached.

A :class:`Simulator` keeps one environment instance per id (made on first use, dropped after it raised) and
prepares each program once (by hash, in a bounded LRU cache): on the Rust VM where the ``gprl`` package is
installed, else compiled to a Python function. Every failure becomes a :class:`JobFailure` in the
result, never an exception, so one bad job cannot stop the process serving the next.
"""

from __future__ import annotations

import enum
from collections import OrderedDict
from dataclasses import dataclass, field
from typing import NamedTuple

import gymnasium as gym

from . import action, bytecode, episode, spec, vm
from .vm import PolicyFn

#: Exceptions an environment may raise that running the job again elsewhere could cure.
TRANSIENT_ERRORS = (MemoryError, ConnectionError, TimeoutError, BrokenPipeError)


class Job(NamedTuple):
    """One episode to simulate, as the pool hands it to a process (a named tuple: it crosses the pipes as a plain
    tuple, and one is made per episode in the main process)."""

    #: The coordinator's lease id, quoted in the result.
    lease_id: int
    #: The gymnasium id of the environment.
    env_id: str
    #: Hex SHA-256 of ``program``.
    program_hash: str
    #: The policy's wire bytes.
    program: bytes
    #: The episode seed (a u64).
    seed: int
    #: Observation indices of the behaviour descriptor.
    descriptor_indices: tuple[int, ...] = ()
    #: The worker's session (registration) the job was leased in; results of an older session are dropped.
    session: int = 0


class FailureKind(str, enum.Enum):
    """What kind of failure a job had: the protocol's ``JobErrorKind`` (``client.py`` maps it onto the wire enum).

    Each value is the kind's legacy string, which the deprecated ``JobError.kind`` still carries for older
    coordinators (a kind also compares equal to its string).
    """

    #: The program is invalid or does not fit the environment.
    BYTECODE = "bytecode"
    #: The environment failed or is not available on this worker.
    ENV = "env"
    #: The worker no longer holds the program: the coordinator sends it again.
    MISSING_PROGRAM = "missing_program"
    #: The job itself is bad (e.g. a descriptor index outside the observation).
    MALFORMED = "malformed"
    #: Anything else.
    INTERNAL = "internal"


@dataclass(frozen=True)
class JobFailure:
    """Why a job produced no episode (the protocol's ``JobError``)."""

    #: The kind of failure.
    kind: FailureKind
    #: Human-readable description, with the exception text where there is one.
    message: str
    #: True when running the job again (elsewhere) may succeed.
    retryable: bool = False


class Result(NamedTuple):
    """The outcome of a :class:`Job`: an episode, or a failure (a named tuple, as :class:`Job`)."""

    #: The job's lease id.
    lease_id: int
    #: Undiscounted return (0 on failure).
    episode_return: float = 0.0
    #: Steps taken (0 on failure).
    steps: int = 0
    #: The behaviour descriptor (empty on failure).
    descriptor: tuple[float, ...] = ()
    #: Set when the job failed.
    error: JobFailure | None = None
    #: The session of the job (see :attr:`Job.session`).
    session: int = 0


@dataclass
class _EnvSlot:
    """A made environment and what running episodes in it needs."""

    env: gym.Env
    info: spec.EnvInfo
    convert: episode.ObsConverter
    start: int
    #: The time limit the episode loop applies (gymnasium's ``TimeLimit``, taken off ``env``), if any.
    max_steps: int | None = None


@dataclass
class Simulator:
    """Runs jobs one at a time in this process."""

    #: Bounds applied when decoding programs.
    limits: bytecode.Limits = field(default_factory=bytecode.Limits)
    #: Most prepared programs kept.
    max_programs: int = 4096
    #: Which VM runs the policies (:data:`~gprl_py_worker.vm.VM_CHOICES`): the Rust VM where the ``gprl``
    #: package is installed, unless ``python``.
    vm: str = "auto"
    _envs: dict[str, _EnvSlot] = field(default_factory=dict)
    _programs: OrderedDict = field(default_factory=OrderedDict)
    _rust: bool = field(init=False, default=False)

    def __post_init__(self) -> None:
        self._rust = vm.use_rust(self.vm)

    def _env(self, env_id: str) -> _EnvSlot:
        slot = self._envs.get(env_id)
        if slot is None:
            env = spec.make_env(env_id, checks=False)
            info = spec.describe(env_id, env)
            start = int(env.action_space.start) if isinstance(env.action_space, gym.spaces.Discrete) else 0
            max_steps = None
            if isinstance(env, gym.wrappers.TimeLimit) and env.spec is not None and env.spec.max_episode_steps:
                # The episode loop counts the steps itself: the same truncation as the wrapper's, without a
                # call per step through it.
                max_steps = int(env.spec.max_episode_steps)
                env = env.env
            slot = _EnvSlot(env, info, episode.obs_converter(env.observation_space), start, max_steps)
            self._envs[env_id] = slot
        return slot

    def _policy(self, job: Job, slot: _EnvSlot) -> tuple[PolicyFn, action.Mapper]:
        key = (job.program_hash, job.env_id)
        cached = self._programs.get(key)
        if cached is not None:
            self._programs.move_to_end(key)
            if isinstance(cached, bytecode.BytecodeError):
                raise cached
            return cached
        try:
            actual = bytecode.program_hash(job.program)
            if actual != job.program_hash:
                # Not a format error, but the same verdict: these bytes must not run under this name.
                raise bytecode.BytecodeError("hash_mismatch", f"the bytes sent hash to {actual}")
            program = bytecode.decode(job.program, self.limits)
            bytecode.check_env_fit(program, slot.info.shape())
            info = slot.info
            policy = vm.rust_policy(job.program, self.limits) if self._rust else vm.compile_program(program)
            entry = (
                policy,
                action.make_mapper(program.action, info.action_n, info.action_low, info.action_high, slot.start),
            )
        except bytecode.BytecodeError as err:
            # Remember the verdict too: the same bad program usually comes with many seeds.
            self._remember(key, err)
            raise
        self._remember(key, entry)
        return entry

    def _remember(self, key: tuple[str, str], entry: object) -> None:
        self._programs[key] = entry
        while len(self._programs) > self.max_programs:
            self._programs.popitem(last=False)

    def drop_env(self, env_id: str) -> None:
        """Closes and forgets the environment instance of ``env_id`` (after it failed)."""
        slot = self._envs.pop(env_id, None)
        if slot is not None:
            try:
                slot.env.close()
            except Exception:  # A broken environment may fail to close too; it is dropped either way.
                pass

    def run(self, job: Job) -> Result:
        """Simulates one job; any problem is reported in the result."""
        try:
            slot = self._env(job.env_id)
        except spec.EnvUnavailable as err:
            return Result(job.lease_id, error=JobFailure(FailureKind.ENV, str(err)), session=job.session)
        try:
            policy, mapper = self._policy(job, slot)
        except bytecode.BytecodeError as err:
            failure = JobFailure(FailureKind.BYTECODE, f"program {job.program_hash}: {err}")
            return Result(job.lease_id, error=failure, session=job.session)
        obs_dim = len(slot.info.obs_names)
        bad = [i for i in job.descriptor_indices if not 0 <= i < obs_dim]
        if bad:
            message = f"descriptor indices {bad} out of range for {slot.info.label} with {obs_dim} observations"
            return Result(job.lease_id, error=JobFailure(FailureKind.MALFORMED, message), session=job.session)
        try:
            out = episode.run_episode(
                slot.env, policy, mapper, slot.convert, job.seed, job.descriptor_indices, slot.max_steps
            )
        except Exception as exc:
            self.drop_env(job.env_id)
            message = f"environment {slot.info.label} raised {type(exc).__name__}: {exc}"
            failure = JobFailure(FailureKind.ENV, message, isinstance(exc, TRANSIENT_ERRORS))
            return Result(job.lease_id, error=failure, session=job.session)
        return Result(job.lease_id, out.episode_return, out.steps, out.descriptor, session=job.session)

    def close(self) -> None:
        """Closes every environment."""
        for env_id in list(self._envs):
            self.drop_env(env_id)
