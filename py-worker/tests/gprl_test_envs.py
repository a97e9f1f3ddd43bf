"""Gymnasium environments for the worker's tests, registered on import (``--import gprl_test_envs``).

* ``GprlTest/Raise-v0``: a one-dimensional task whose ``step`` raises once the action is positive.
* ``GprlTest/Crash-v0``: kills its own process in ``step`` when the action is positive (a simulator segfault).
* ``GprlTest/Count-v0``: observation ``[t, -t]`` for ``t`` steps taken, reward 1 per step, 5 steps long.
* ``GprlTest/Mortal-v0``: gymnasium's CartPole, except that with ``GPRL_TEST_DIE_AFTER=N`` in the environment
  the process exits (status 17) at its (N+1)-th reset: a simulator that dies now and then, whose episodes are
  CartPole's whenever it lives.
"""

from __future__ import annotations

import os

import gymnasium as gym
import numpy as np
from gymnasium.envs.classic_control import CartPoleEnv


class _Base(gym.Env):
    observation_space = gym.spaces.Box(-np.inf, np.inf, (2,), np.float32)
    action_space = gym.spaces.Discrete(2)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.t = 0
        return np.array([0.0, 0.0], dtype=np.float32), {}

    def step(self, action):
        self.t += 1
        obs = np.array([self.t, -self.t], dtype=np.float32)
        return obs, 1.0, self.t >= 5, False, {}


class Raise(_Base):
    """Raises from step when asked to take action 1."""

    def step(self, action):
        if action == 1:
            raise RuntimeError("simulated physics blew up")
        return super().step(action)


class Crash(_Base):
    """Exits the process abruptly when asked to take action 1."""

    def step(self, action):
        if action == 1:
            os._exit(17)
        return super().step(action)


class Mortal(CartPoleEnv):
    """CartPole whose process dies at its (N+1)-th reset, N from ``GPRL_TEST_DIE_AFTER`` (never without it)."""

    resets = 0

    def reset(self, *, seed=None, options=None):
        limit = os.environ.get("GPRL_TEST_DIE_AFTER")
        if limit is not None and Mortal.resets >= int(limit):
            os._exit(17)
        Mortal.resets += 1
        return super().reset(seed=seed, options=options)


gym.register("GprlTest/Raise-v0", entry_point=Raise, max_episode_steps=100)
gym.register("GprlTest/Crash-v0", entry_point=Crash, max_episode_steps=100)
gym.register("GprlTest/Count-v0", entry_point=_Base, max_episode_steps=100)
gym.register("GprlTest/Mortal-v0", entry_point=Mortal, max_episode_steps=500)
