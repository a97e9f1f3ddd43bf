"""How much of the MAP-Elites grid a finished run covers: for a MAP-Elites run, the cells its archive filled
(archive.json); for any run, the cells its Pareto front spans (front.json), each front member's behaviour
measured on fresh gymnasium episodes with the Python worker's VM.

Usage: python scripts/map_elites_spread.py RUN_DIR [RUN_DIR ...] [--episodes N]

The grid is MountainCarContinuous-v0's MAP-Elites preset (mean |position| over [0, 1.2], mean |velocity| over
[0, 0.07], 10 x 10, values clamped to the edge cells), the grid `gprl train` uses with `selection = "map_elites"`.
The descriptor of a policy is the mean over N episodes (seeds 0..N-1) of each episode's mean |obs[i]|, as the
workers compute it. Prints one line per run: test mean, archive cells (or -), front size and front cells.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "py-worker"))

import gymnasium as gym  # noqa: E402

from gprl_py_worker import action, episode, spec, vm  # noqa: E402
from gprl_py_worker import bytecode as bc  # noqa: E402

ENV = "MountainCarContinuous-v0"
#: (observation index, low, high, bins) of each axis.
GRID = ((0, 0.0, 1.2, 10), (1, 0.0, 0.07, 10))


def cell(descriptor: tuple[float, ...]) -> tuple[int, ...]:
    """The grid cell of a mean descriptor, clamped as the coordinator clamps it."""
    out = []
    for v, (_, low, high, bins) in zip(descriptor, GRID):
        x = math.floor((v - low) / (high - low) * bins)
        out.append(min(max(x, 0), bins - 1))
    return tuple(out)


def front_cells(run: Path, episodes: int) -> tuple[int, set[tuple[int, ...]]]:
    """The front's size and the cells its members' descriptors fall in."""
    front = json.loads((run / "front.json").read_text())["front"]
    env = gym.make(ENV)
    info = spec.describe(ENV, env)
    convert = episode.obs_converter(env.observation_space)
    indices = tuple(i for i, *_ in GRID)
    cells = set()
    for member in front:
        program = bc.decode(bytes.fromhex(member["bytecode"]))
        bc.check_env_fit(program, info.shape())
        mapper = action.make_mapper(program.action, info.action_n, info.action_low, info.action_high)
        policy = vm.compile_program(program)
        sums = [0.0] * len(indices)
        for seed in range(episodes):
            out = episode.run_episode(env, policy, mapper, convert, seed, indices)
            sums = [s + d for s, d in zip(sums, out.descriptor)]
        cells.add(cell(tuple(s / episodes for s in sums)))
    return len(front), cells


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("runs", nargs="+", type=Path)
    parser.add_argument("--episodes", type=int, default=10)
    args = parser.parse_args()
    for run in args.runs:
        policy = json.loads((run / "policy.json").read_text())
        archive = run / "archive.json"
        filled = len(json.loads(archive.read_text())["cells"]) if archive.exists() else "-"
        size, cells = front_cells(run, args.episodes)
        episodes = json.loads((run / "run.json").read_text())["train_episodes"]
        print(
            f"{run}: test {policy['test_mean']:.2f} ± {policy['test_std']:.2f} (complexity {policy['complexity']}), "
            f"training episodes {episodes}, archive cells {filled}, front {size} members in {len(cells)} cells"
        )


if __name__ == "__main__":
    main()
