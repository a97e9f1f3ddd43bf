"""One episode: a compiled policy driving a gymnasium environment from a seed (``worker/src/episode.rs``).

The return is the undiscounted sum of the rewards in float64, in step order; the behaviour descriptor is, for
each requested observation index, the mean of ``|obs[i]|`` over the observations after each step (the reset
observation is not counted), as the Rust worker computes them.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import gymnasium as gym
import numpy as np

from .action import Mapper
from .vm import PolicyFn

#: Turns an observation as the environment returns it into the program's inputs (a list of Python floats).
ObsConverter = Callable[[object], list]


@dataclass(frozen=True)
class Outcome:
    """What an episode produced."""

    #: Sum of rewards, undiscounted.
    episode_return: float
    #: Number of steps taken.
    steps: int
    #: Mean of ``|obs[i]|`` over the episode for each requested index.
    descriptor: tuple[float, ...]


def _float_list(obs: np.ndarray) -> list:
    return obs.tolist()


def obs_converter(space: gym.Space) -> ObsConverter:
    """The cheapest exact conversion for an observation space: ``tolist`` for one-dimensional float boxes."""
    if isinstance(space, gym.spaces.Box):
        if len(space.shape) == 1 and np.issubdtype(space.dtype, np.floating):
            # float32 and float64 values become Python floats exactly (float32 widens losslessly).
            return _float_list
        return lambda obs: np.asarray(obs, dtype=np.float64).ravel().tolist()
    if isinstance(space, gym.spaces.Discrete):
        return lambda obs: [float(obs)]
    raise ValueError(f"unsupported observation space {space}")


def seed_for_reset(seed: int) -> int:
    """The seed handed to ``env.reset``: the coordinator's u64 as is (gymnasium seeds numpy's ``SeedSequence``,
    which takes any non-negative integer, so no folding is needed)."""
    if not 0 <= seed < 2**64:
        raise ValueError(f"episode seed {seed} is not a u64")
    return int(seed)


def run_episode(
    env: gym.Env,
    policy: PolicyFn,
    mapper: Mapper,
    convert: ObsConverter,
    seed: int,
    descriptor_indices: Sequence[int] = (),
    max_steps: int | None = None,
) -> Outcome:
    """Runs one episode of ``env`` from ``seed``; ``descriptor_indices`` must be valid observation indices.

    The environment's own time limit (gymnasium's ``TimeLimit``) ends the episode by truncation, or
    ``max_steps`` where the caller took that wrapper off (the same rule: the episode ends after that many
    steps); an environment with neither runs until it terminates.
    """
    # None never equals a step count: no limit of ours.
    limit = max_steps
    obs, _ = env.reset(seed=seed_for_reset(seed))
    x = convert(obs)
    total = 0.0
    steps = 0
    step = env.step
    if descriptor_indices:
        idx = list(descriptor_indices)
        sums = [0.0] * len(idx)
        while True:
            obs, reward, terminated, truncated, _ = step(mapper(policy(x)))
            x = convert(obs)
            # float(): a numpy float32 reward must not turn the float64 sum into float32 arithmetic.
            total += float(reward)
            steps += 1
            for j, i in enumerate(idx):
                sums[j] += abs(x[i])
            if terminated or truncated or steps == limit:
                break
        return Outcome(total, steps, tuple(s / steps for s in sums))
    while True:
        obs, reward, terminated, truncated, _ = step(mapper(policy(x)))
        x = convert(obs)
        total += float(reward)
        steps += 1
        if terminated or truncated or steps == limit:
            break
    return Outcome(total, steps, ())
