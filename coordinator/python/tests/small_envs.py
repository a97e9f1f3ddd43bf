"""Environments defined here, not registered with gymnasium: what a user's own environment looks like."""

from __future__ import annotations

import gymnasium as gym
import numpy as np


class Drift(gym.Env):
    """A point at x in [-1, 1] that each step pushes left or right by 0.1; the reward is -|x|."""

    def __init__(self) -> None:
        self.observation_space = gym.spaces.Box(-10.0, 10.0, (1,), np.float64)
        self.action_space = gym.spaces.Discrete(2)
        self.x = 0.0

    def reset(self, seed=None, options=None):
        super().reset(seed=seed)
        self.x = float(self.np_random.uniform(-1.0, 1.0))
        return np.array([self.x]), {}

    def step(self, action):
        self.x += 0.1 if action == 1 else -0.1
        return np.array([self.x]), -abs(self.x), False, False, {}


class BrokenInWorkers(Drift):
    """Makes itself in the process named by the environment variable GPRL_TEST_PARENT only: in any other (a
    worker process) it raises, as an environment missing a dependency there would."""

    def __init__(self) -> None:
        import os

        if os.environ.get("GPRL_TEST_PARENT") != str(os.getpid()):
            raise RuntimeError("this environment cannot be made here")
        super().__init__()
