"""Episodes per second of a Python environment trained through ``gprl.train(env, workers=k)`` against ``k``
plain gymnasium loops (one process each, the same environment, a policy of one comparison per step), measured
side by side in one run. Pendulum-v1 in gymnasium's own implementation: every episode is 200 steps, so episodes
per second compare like for like.

    .venv/bin/python coordinator/python/bench/bench_workers.py [--workers 2] [--generations 30] [--repeats 3]
        [--set SECTION.KEY=TOML ...]

``--set`` layers a setting over the preset on the gprl side, as ``gprl train --set`` does (``ucb.lag=1``, say, to
see what the paper's sequential rounds cost). ``--vm-ab`` measures the simulation processes' two VMs instead:
each repeat runs the plain loops, then the same ``gprl train`` twice, its children on compiled Python functions
(``--vm python``) and on the Rust VM (the default), in alternating order.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import os
import statistics
import sys
import tempfile
import time
import tomllib
from pathlib import Path

import gprl
from gprl import _core

ENV = "Pendulum-v1"


def plain_loop(episodes: int, seed: int, out) -> None:
    import gymnasium as gym
    import numpy as np

    env = gym.make(ENV)
    t0 = time.perf_counter()
    for i in range(episodes):
        obs, _ = env.reset(seed=seed + i)
        done = False
        while not done:
            action = np.array([2.0 if obs[2] > 0.0 else -2.0], dtype=np.float32)
            obs, _, term, trunc, _ = env.step(action)
            done = term or trunc
    out.put((episodes, time.perf_counter() - t0))


def plain(workers: int, episodes: int) -> float:
    q = mp.get_context("spawn").Queue()
    procs = [mp.get_context("spawn").Process(target=plain_loop, args=(episodes, 1000 * i, q)) for i in range(workers)]
    for p in procs:
        p.start()
    results = [q.get() for _ in procs]
    for p in procs:
        p.join()
    # Each loop's own rate, summed: the start-up of the processes is not counted.
    return sum(n / s for n, s in results)


def training_rate(run_dir: Path) -> float:
    """A run's training episodes over its training wall time, from its ``run.json``."""
    info = json.loads((run_dir / "run.json").read_text())
    return info["train_episodes"] / info["train_wall_seconds"]


def through_gprl(workers: int, generations: int, settings: dict) -> float:
    with tempfile.TemporaryDirectory() as d:
        # Only training is timed: the final phase is cut to a few episodes, so more pairs fit in the run.
        gprl.train(
            ENV, workers=workers, generations=generations, out=Path(d) / "run", quiet=True, progress=False,
            env__implementation="gymnasium", tensorboard=False, validation__episodes=0, test__episodes=10,
            **settings,
        )
        return training_rate(Path(d) / "run")


def through_cli(workers: int, generations: int, vm: str) -> float:
    """``gprl train`` as ``through_gprl`` runs it, its simulation processes started with ``--vm VM``."""
    with tempfile.TemporaryDirectory() as d:
        python = sys.executable
        if vm != "auto":
            # `--python` names the children's interpreter; this one adds the VM to their command line.
            python = str(Path(d) / "python")
            Path(python).write_text(f'#!/bin/sh\nexec "{sys.executable}" "$@" --vm {vm}\n')
            os.chmod(python, 0o755)
        words = [
            "gprl", "train", "--env", ENV, "--env-impl", "gymnasium", "--python-workers", str(workers),
            "--python", python, "--generations", str(generations), "--out", str(Path(d) / "run"), "--quiet",
            "--no-tensorboard", "--set", "validation.episodes=0", "--set", "test.episodes=10",
        ]
        if _core.cli_main(words) != 0:
            raise SystemExit(f"gprl train failed: {' '.join(words)}")
        return training_rate(Path(d) / "run")


def vm_ab(a: argparse.Namespace) -> None:
    rows = []
    for i in range(a.repeats):
        base = plain(a.workers, a.episodes)
        order = ("python", "auto") if i % 2 == 0 else ("auto", "python")
        got = {vm: through_cli(a.workers, a.generations, vm) for vm in order}
        rows.append((base, got["python"], got["auto"]))
    b = statistics.median(r[0] for r in rows)
    print(f"{ENV} (gymnasium), {a.workers} process(es), {a.repeats} rotations: plain loops median {b:.1f} ep/s")
    for j, name in ((1, "compiled functions (--vm python)"), (2, "the Rust VM (default)")):
        ratios = [r[j] / r[0] for r in rows]
        m = statistics.median(r[j] for r in rows)
        print(f"  {name}: {' / '.join(f'{r[j]:.1f}' for r in rows)} ep/s, median {m:.1f} = {m / b:.2f}x; pairs' "
              f"ratios median {statistics.median(ratios):.2f}x, mean {statistics.mean(ratios):.2f}x")
    ratios = [r[2] / r[1] for r in rows]
    print(f"  Rust VM / compiled: median {statistics.median(ratios):.3f}, mean {statistics.mean(ratios):.3f}")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--generations", type=int, default=30)
    ap.add_argument("--episodes", type=int, default=1500, help="episodes per plain loop")
    ap.add_argument("--repeats", type=int, default=3, help="alternating measurements of each")
    ap.add_argument("--set", dest="settings", action="append", default=[], metavar="SECTION.KEY=TOML")
    ap.add_argument("--vm-ab", action="store_true", help="compare the children's two VMs (see the module doc)")
    a = ap.parse_args()
    if a.vm_ab:
        vm_ab(a)
        return
    settings = {}
    for text in a.settings:
        key, sep, value = text.partition("=")
        if not sep or "." not in key:
            ap.error(f"--set takes SECTION.KEY=VALUE, got {text!r}")
        settings[key.replace(".", "__")] = tomllib.loads(f"v = {value}")["v"]
    # Alternated, so that a slower stretch of a shared machine hits both; medians of each.
    base, ours = [], []
    for _ in range(a.repeats):
        base.append(plain(a.workers, a.episodes))
        ours.append(through_gprl(a.workers, a.generations, settings))
    b, o = statistics.median(base), statistics.median(ours)
    # Each pair ran back to back: its ratio is the one least touched by the machine's drift.
    pairs = statistics.median(x / y for x, y in zip(ours, base))
    extra = "".join(f" --set {t}" for t in a.settings)
    print(f"{ENV} (gymnasium){extra}, {a.workers} process(es): plain loops {' / '.join(f'{x:.1f}' for x in base)} ep/s, "
          f"gprl.train {' / '.join(f'{x:.1f}' for x in ours)} ep/s (training episodes over training wall time); "
          f"medians {o:.1f} / {b:.1f} = {o / b:.2f}x; median of the pairs' ratios {pairs:.2f}x")


if __name__ == "__main__":
    main()
