"""``gprl.train`` and ``gprl.evaluate``.

:func:`train` turns its keywords into the words of ``gprl train`` and runs that command's own code in this
process (``_core.start_train``), so a run started here writes what the command writes, byte for byte. Native
environments run on in-process threads; any other environment runs in Python simulation processes that the
in-process coordinator starts and feeds over pipes (``gprl train --python-workers``); an environment object (a
``gymnasium.Env`` subclass or a factory) travels to them pickled with cloudpickle.
"""

from __future__ import annotations

import difflib
import json
import os
import shutil
import sys
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

from . import _core
from ._core import GprlError
from ._display import Display
from ._policy import Policy, Run

#: The keywords of :func:`train` that are flags of ``gprl train`` (every other keyword is a configuration key).
FLAGS = (
    "seed",
    "generations",
    "episodes",
    "time",
    "genome",
    "config",
    "out",
    "workers",
    "threads",
    "http",
    "listen",
    "token_file",
    "quiet",
    "progress",
    "tensorboard",
    "resume",
    "env_id",
    "max_episode_steps",
)

def _toml(value: Any) -> str:
    """``value`` as a TOML literal (for ``--set KEY=VALUE``)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if value != value:
            return "nan"
        if abs(value) == float("inf"):
            return "inf" if value > 0 else "-inf"
        return repr(value)
    if isinstance(value, str):
        return json.dumps(value)
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_toml(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{" + ", ".join(f"{k} = {_toml(v)}" for k, v in value.items()) + "}"
    raise TypeError(f"cannot write {value!r} as a configuration value")


def _settings(settings: dict[str, Any], env_id: str, genome: str | None) -> list[str]:
    """``--set`` words for configuration keywords: ``section__key`` (``evolution__mu=50``) or a key whose name
    is unique in the configuration (``mu=50``)."""
    if not settings:
        return []
    keys = _core.config_keys(env_id, genome)
    by_leaf: dict[str, list[str]] = {}
    for k in keys:
        by_leaf.setdefault(k.rsplit(".", 1)[-1], []).append(k)
    words = []
    for name, value in settings.items():
        if "__" in name:
            key = name.replace("__", ".")
        elif len(by_leaf.get(name, [])) == 1:
            key = by_leaf[name][0]
        elif name in by_leaf:
            options = ", ".join(k.replace(".", "__") for k in by_leaf[name])
            raise TypeError(f"train() keyword {name!r} is a key of several sections: write one of {options}")
        else:
            valid = sorted(set(FLAGS) | {k.replace(".", "__") for k in keys} | {leaf for leaf, ks in by_leaf.items() if len(ks) == 1})
            close = difflib.get_close_matches(name, valid, n=3)
            hint = f" (did you mean {', '.join(close)}?)" if close else ""
            raise TypeError(
                f"train() got an unexpected keyword {name!r}{hint}; the keywords are {', '.join(FLAGS)}, and any "
                f"configuration key as SECTION__KEY (e.g. evolution__mu) or by its own name where unique: "
                f"{', '.join(valid)}"
            )
        words += ["--set", f"{key}={_toml(value)}"]
    return words


def _gymnasium_id(env_id: str) -> None:
    """Raises :class:`GprlError` unless gymnasium knows ``env_id``, suggesting what it likely meant."""
    import gymnasium as gym

    if env_id in gym.registry:
        return
    native = _core.close_native_id(env_id)
    close = [native] if native else difflib.get_close_matches(env_id, list(gym.registry), n=3)
    hint = f"; did you mean {' or '.join(close)}?" if close else ""
    raise GprlError(
        f"{env_id} is neither one of gprl's native environments ({', '.join(_core.native_ids())}) nor registered "
        f"with gymnasium{hint} (an environment of your own can be given as its class or a factory: "
        f"gprl.train(MyEnv))"
    )


def _pickle_factory(factory: Callable[[], Any], max_episode_steps: int | None, path: Path) -> None:
    """Writes ``factory`` for the workers (``gprl-py-worker --env-factory``), or raises :class:`GprlError`."""
    import cloudpickle

    try:
        data = cloudpickle.dumps({"factory": factory, "max_episode_steps": max_episode_steps})
    except Exception as err:  # cloudpickle raises whatever the object's __reduce__ raises
        raise GprlError(
            f"the environment {factory!r} cannot be pickled for the worker processes ({type(err).__name__}: "
            f"{err}); give a class or a function that builds the environment, or register it with gymnasium in "
            f"an importable module"
        ) from err
    path.write_bytes(data)


def _check_factory(factory: Callable[[], Any], env_id: str, max_episode_steps: int | None) -> None:
    """Makes the environment once here, so a broken factory fails now with its own error, not in a worker."""
    try:
        env = factory()
    except Exception as err:
        raise GprlError(f"cannot make the environment {env_id} with {factory!r}: {type(err).__name__}: {err}") from err
    try:
        import gymnasium as gym

        if not isinstance(env, gym.Env):
            raise GprlError(f"{factory!r} returned {type(env).__name__}, not a gymnasium.Env")
        limit = getattr(getattr(env, "spec", None), "max_episode_steps", None)
        if max_episode_steps is None and not limit:
            raise GprlError(
                f"{env_id} has no time limit: give max_episode_steps=N (gprl needs every episode to end; the "
                f"environment may still end its episodes earlier)"
            )
    finally:
        close = getattr(env, "close", None)
        if callable(close):
            close()


def _env_arg(env: Any, env_id: str | None = None) -> tuple[Callable[[], Any] | None, str]:
    """``(factory, id)`` of an ``env`` argument: a gymnasium id (no factory), or an Env subclass or factory named
    ``env_id`` or else by its own name."""
    if isinstance(env, str):
        return None, env
    if callable(env):
        return env, env_id or getattr(env, "__name__", None) or type(env).__name__
    raise TypeError(f"env must be a gymnasium id, an Env subclass or a factory, not {type(env).__name__}")


def _resumed_env(resume: str) -> str:
    ck = Path(resume) / "checkpoint.json"
    try:
        return str(json.loads(ck.read_text())["env"]["id"])
    except (OSError, ValueError, KeyError) as err:
        raise GprlError(f"{resume} holds no gprl run to resume ({ck}: {err})") from None


def train(env: Any = None, **kwargs: Any) -> Run:
    """Evolves a policy for ``env`` and returns the finished :class:`Run` (see docs/python.md).

    ``env`` is a gymnasium id (a native one runs in-process, any other in Python worker processes), or a
    ``gymnasium.Env`` subclass or factory. Keywords: ``seed``, ``generations``, ``episodes`` (a budget),
    ``time`` (a wall-clock limit on the training: seconds, or ``"30m"``, ``"2h"``),
    ``genome`` (``"tree"``/``"linear"``), ``config`` (a TOML file), ``out`` (the run directory), ``workers``
    (threads for a native environment, worker processes otherwise), ``http`` (``True`` or ``"HOST:PORT"``: the
    live page), ``listen`` (``"HOST:PORT"``: accept remote workers too), ``token_file``, ``quiet``, ``progress``,
    ``tensorboard``, ``resume`` (a run directory to continue), ``env_id`` and ``max_episode_steps`` (for an
    environment object), and any configuration key (``mu=50``, ``ucb__c=0.5``).

    Ctrl-C (KeyboardInterrupt) stops the run with a checkpoint and re-raises; ``train(resume=dir)`` goes on.
    """
    flags = {k: kwargs.pop(k) for k in list(kwargs) if k in FLAGS}
    settings = kwargs
    resume = flags.get("resume")
    factory = None
    if env is None:
        if resume is None:
            raise TypeError("train() needs an environment: a gymnasium id, an Env subclass or a factory")
        env_id = _resumed_env(str(resume))
    else:
        factory, env_id = _env_arg(env, flags.get("env_id"))
    # `env__implementation="gymnasium"` asks for gymnasium's own copy of a native id, on Python workers.
    python_copy = settings.get("env__implementation") == "gymnasium"
    native = env_id in _core.native_ids() and factory is None and not python_copy
    if not native and factory is None:
        _gymnasium_id(env_id)
    if factory is not None:
        _check_factory(factory, env_id, flags.get("max_episode_steps"))
    if resume is not None and (settings or any(k in flags for k in ("seed", "genome", "config", "out", "episodes"))):
        given = sorted(set(settings) | ({"seed", "genome", "config", "out", "episodes"} & set(flags)))
        raise TypeError(f"train(resume=...) continues a run as it was configured: drop {', '.join(given)}")

    words: list[str] = []
    if resume is not None:
        words += ["--resume", str(resume)]
    else:
        words += ["--env", env_id]
    for flag in ("seed", "generations", "episodes", "time", "genome", "config", "out"):
        if flags.get(flag) is not None:
            words += [f"--{flag}", str(flags[flag])]
    if resume is None:
        words += _settings(settings, env_id, flags.get("genome"))
    if flags.get("quiet"):
        words.append("--quiet")
    if flags.get("tensorboard") is False:
        words.append("--no-tensorboard")
    http = flags.get("http")
    if http:
        words += ["--http", "127.0.0.1:0" if http is True else str(http)]
    workers = flags.get("workers")
    threads = flags.get("threads")
    if workers is not None and (not isinstance(workers, int) or workers < 1):
        raise ValueError(f"workers must be a positive int, not {workers!r}")
    scratch = Path(tempfile.mkdtemp(prefix="gprl-train-"))
    token_file = flags.get("token_file")
    listen = flags.get("listen")
    if native:
        n = threads if threads is not None else workers
        if n is not None:
            words += ["--threads", str(n)]
    else:
        # The coordinator starts the simulation processes itself and feeds them over pipes; they import what
        # this process can (its sys.path: a notebook's directory, a test's).
        words += ["--python-workers", str(workers or os.cpu_count() or 1), "--python", sys.executable]
        words += ["--local-workers", "0", "--py-path", os.pathsep.join(p for p in sys.path if p)]
        if factory is not None:
            path = scratch / "env.pkl"
            _pickle_factory(factory, flags.get("max_episode_steps"), path)
            words += ["--py-env-factory", f"{env_id}={path}"]
    if listen is not None:
        words += ["--listen", str(listen)]
        if token_file is not None:
            words += ["--token-file", str(token_file)]

    display = Display(enabled=flags.get("progress", True) and not flags.get("quiet"))
    training = _core.start_train(words)
    interrupted = False
    try:
        while True:
            try:
                display.show(training.poll(0.2))
                if training.done():
                    display.show(training.poll(0.0))
                    break
            except KeyboardInterrupt:
                if interrupted:
                    raise
                interrupted = True
                display.note("interrupted: stopping after the current batch (Ctrl-C again to stop waiting)")
                training.stop()
        kind, run_dir, generation = training.join()
    finally:
        display.close()
        shutil.rmtree(scratch, ignore_errors=True)
    if kind == "printed":
        return None  # type: ignore[return-value]
    if kind == "stopped":
        if generation is None:
            message = "stopped before the initial population was evaluated; nothing to resume"
        else:
            message = f"stopped after generation {generation}; continue with gprl.train(resume={run_dir!r})"
        if interrupted:
            display.note(message)
            raise KeyboardInterrupt(message)
        raise GprlError(message)
    return Run(run_dir)


def evaluate(
    policy: Policy,
    env: Any = None,
    *,
    episodes: int = 1000,
    seed: int | None = None,
    workers: int | None = None,
) -> dict[str, float]:
    """Re-tests ``policy`` on ``episodes`` fresh episodes, as ``gprl eval`` does: episode ``i`` runs with the
    seed ``gprl eval --seed SEED`` gives it (default: the run's test seed, which reproduces ``test_mean``).
    ``env`` defaults to the policy's; a native one runs in-process threads (``workers`` of them), any other in
    this process or ``workers`` simulation processes. Returns ``mean``, ``std``, ``episodes``, ``rejected``
    (non-finite returns, not in the mean) and ``steps``."""
    if episodes < 1:
        raise ValueError(f"episodes must be at least 1, not {episodes}")
    factory, env_id = (None, policy.env_id) if env is None else _env_arg(env)
    if env_id != policy.env_id:
        raise GprlError(f"the policy was trained on {policy.env_id}, not {env_id}")
    seed = int(policy.data.get("test_seed", 0)) if seed is None else seed
    if factory is None and policy.env.get("implementation") == "gprl-native":
        mean, std, n, rejected, steps, _ = _core.evaluate_native(
            policy.data["bytecode"], json.dumps(policy.env), policy.id, episodes, seed, workers
        )
        return {"mean": mean, "std": std, "episodes": n, "rejected": rejected, "steps": steps}
    return _evaluate_python(policy, env_id, factory, episodes, seed, workers)


def _evaluate_python(
    policy: Policy, env_id: str, factory: Any, episodes: int, seed: int, workers: int | None
) -> dict[str, float]:
    import math

    import gymnasium as gym
    from gprl_py_worker import bytecode as bc
    from gprl_py_worker.pool import Pool
    from gprl_py_worker.simulator import Job, Simulator

    if factory is not None and env_id not in gym.registry:
        # The time limit the policy was trained under (its spec records it): an episode must end.
        gym.register(id=env_id, entry_point=factory, max_episode_steps=int(policy.env["max_episode_steps"]))
    program = policy.bytecode
    digest = bc.program_hash(program)
    jobs = [
        Job(lease_id=i, env_id=env_id, program_hash=digest, program=program, seed=_core.test_seed(seed, policy.id, i))
        for i in range(episodes)
    ]
    results = []
    if workers is None or workers <= 1:
        sim = Simulator()
        try:
            results = [sim.run(j) for j in jobs]
        finally:
            sim.close()
    else:
        with Pool(workers) as pool:
            for j in jobs:
                pool.submit(j)
            while len(results) < len(jobs):
                results += pool.collect(1.0)
    returns, rejected, steps = [], 0, 0
    for r in sorted(results, key=lambda r: r.lease_id):
        if r.error is not None:
            raise GprlError(f"episode {r.lease_id} of {env_id} failed: {r.error.message}")
        steps += r.steps
        if math.isfinite(r.episode_return) and abs(r.episode_return) <= 1e100:
            returns.append(r.episode_return)
        else:
            rejected += 1
    n = len(returns)
    mean = sum(returns) / n if n else float("nan")
    std = math.sqrt(sum((x - mean) ** 2 for x in returns) / n) if n else float("nan")
    return {"mean": mean, "std": std, "episodes": n, "rejected": rejected, "steps": steps}
