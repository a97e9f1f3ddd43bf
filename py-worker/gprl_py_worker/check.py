"""``gprl-py-worker --check``: makes every environment the worker would offer and says which work.

For a user setting up a new machine: instead of joining a run and learning from the coordinator's log that an
environment cannot be made here (a missing ``mujoco``, ``box2d`` or ``packaging``), the check makes each one the
way the worker does before it registers (:func:`gprl_py_worker.spec.probe`: ``gymnasium.make`` and the spec the
coordinator would receive), then resets it and takes a few steps, converting each observation as an episode
does, so a simulator that fails only when it runs is caught too. Each environment is checked in a process of its
own, started as the worker's simulation processes are (with the ``--import`` modules imported there too), so one
whose simulator kills its process is reported as such and the check goes on. Each environment gets one line,
``ok`` with its spec or ``FAIL`` with the exception's type and text; the exit status is 1 if any failed.

Which environments: ``--env`` ids when given (what the worker would advertise); otherwise, with
``--coordinator``, the run's (RunInfo, as the worker asks); otherwise those the ``--import`` modules register;
otherwise :data:`DEFAULT_ENVS`, the paper's environments.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TextIO

import gymnasium as gym

from . import episode, spec
from .pool import _context, import_modules

#: Checked when nothing says which environments the worker would offer: the paper's (MuJoCo, Box2D, classic).
DEFAULT_ENVS: tuple[str, ...] = tuple(spec.OBS_NAMES)
#: Steps taken after the reset: enough to run the simulator, short enough to check many environments quickly.
STEPS = 10


@dataclass(frozen=True)
class Verdict:
    """Whether one environment works here."""

    #: The gymnasium id.
    env_id: str
    #: True when the environment was made, described, reset and stepped.
    ok: bool
    #: The spec in one line when ``ok``; the failure (exception type and text) otherwise. Neither repeats the id.
    detail: str


def _bounds(low: Sequence[float], high: Sequence[float]) -> str:
    if len(set(low)) == 1 and len(set(high)) == 1:
        return f"[{low[0]:g}, {high[0]:g}]"
    return "per-dimension bounds"


def summary(info: spec.EnvInfo) -> str:
    """The spec as the coordinator would receive it, in one line (after the id)."""
    names = ", ".join(info.obs_names[:6]) + (", …" if len(info.obs_names) > 6 else "")
    obs = f"{len(info.obs_names)} observations ({names})"
    if info.action_n:
        act = f"{info.action_n} discrete actions"
    else:
        act = f"{len(info.action_low)}-dimensional action box {_bounds(info.action_low, info.action_high)}"
    limit = f"time limit {info.max_episode_steps} steps" if info.max_episode_steps else "no time limit"
    return f"{info.implementation} {info.version}, {obs}, {act}, {limit}"


def check_env(env_id: str, steps: int = STEPS) -> Verdict:
    """Makes, describes, resets and steps ``env_id``; never raises for the environment's own failures."""
    try:
        info = spec.probe(env_id)
    except spec.EnvUnavailable as err:
        return Verdict(env_id, False, str(err))
    try:
        env = spec.make_env(env_id)
    except spec.EnvUnavailable as err:
        return Verdict(env_id, False, str(err))
    stage = "reset"
    try:
        convert = episode.obs_converter(env.observation_space)
        obs, _ = env.reset(seed=0)
        convert(obs)
        env.action_space.seed(0)
        for _ in range(steps):
            stage = "step"
            obs, _, terminated, truncated, _ = env.step(env.action_space.sample())
            convert(obs)
            if terminated or truncated:
                stage = "reset"
                obs, _ = env.reset()
                convert(obs)
    except Exception as exc:  # any failure of the simulator is this environment's verdict, not the check's end
        return Verdict(env_id, False, f"{stage} raised {type(exc).__name__}: {exc}")
    finally:
        try:
            env.close()
        except Exception:  # a broken environment may fail to close too; the verdict above stands
            pass
    return Verdict(env_id, True, summary(info))


def _check_in_child(conn, env_id: str, imports: Sequence[str], steps: int) -> None:
    try:
        import_modules(imports)
        conn.send(check_env(env_id, steps))
    except Exception as exc:  # only an import can raise here; check_env reports everything else itself
        conn.send(Verdict(env_id, False, f"--import failed: {type(exc).__name__}: {exc}"))
    finally:
        conn.close()


#: Longest one environment's check may take (making a MuJoCo model or a Box2D world takes well under a second).
CHILD_TIMEOUT = 120.0


def check_isolated(env_id: str, imports: Sequence[str] = (), steps: int = STEPS) -> Verdict:
    """:func:`check_env` in a process of its own; a process that dies or hangs is that environment's failure."""
    ctx = _context()
    parent, child = ctx.Pipe(duplex=False)
    proc = ctx.Process(target=_check_in_child, args=(child, env_id, tuple(imports), steps), daemon=True)
    proc.start()
    child.close()
    try:
        if parent.poll(CHILD_TIMEOUT):
            try:
                return parent.recv()
            except EOFError:
                pass  # the process died before it answered: its exit status says how, below
        else:
            proc.kill()
            return Verdict(env_id, False, f"no answer within {CHILD_TIMEOUT:.0f} s (the check was stopped)")
    finally:
        parent.close()
        proc.join(5)
    code = proc.exitcode
    how = f"killed by signal {-code}" if code is not None and code < 0 else f"exit status {code}"
    return Verdict(env_id, False, f"the simulation process died ({how}) while checking it")


def registered_by(imports: Sequence[str]) -> tuple[list[str], str | None]:
    """Imports ``imports`` and returns the environment ids they registered, and the import's failure if any."""
    before = set(gym.registry)
    try:
        import_modules(imports)
    except Exception as err:  # a user's module: report it as the worker would, in one line
        return [], f"--import failed: {type(err).__name__}: {err}"
    return sorted(set(gym.registry) - before), None


def run_check(
    envs: Sequence[str],
    imports: Sequence[str],
    out: TextIO,
    run_envs: Callable[[], list[str]] | None = None,
) -> int:
    """Checks what the worker would offer and prints one line per environment; returns the exit status.

    ``run_envs`` asks the coordinator for the run's environments (used when ``envs`` is empty).
    """
    new_ids, import_error = registered_by(imports)
    if import_error is not None:
        print(f"FAIL  {import_error}", file=out)
        return 1
    if envs:
        ids, source = list(envs), "--env"
    elif run_envs is not None:
        ids, source = run_envs(), "the coordinator's run"
    elif new_ids:
        ids, source = new_ids, "--import " + " ".join(imports)
    else:
        ids, source = list(DEFAULT_ENVS), "the paper's environments (no --env given)"
    print(f"checking {len(ids)} environment(s) from {source} with gymnasium {spec.VERSION}", file=out)
    failed = 0
    for env_id in ids:
        verdict = check_isolated(env_id, imports)
        failed += not verdict.ok
        print(f"{'ok  ' if verdict.ok else 'FAIL'}  {env_id}: {verdict.detail}", file=out, flush=True)
    print(f"{len(ids) - failed} of {len(ids)} environment(s) work; {failed} failed", file=out)
    return 1 if failed else 0
