"""Trains a policy for an environment of your own, end to end: define it, train it on worker processes, read the
formula, check it on fresh episodes, and export it as C.

    python coordinator/python/examples/custom_env.py [--generations 30] [--workers 2] [--out runs/target]
"""

from __future__ import annotations

import argparse

import gprl
import gymnasium as gym
import numpy as np


class Target(gym.Env):
    """A cart on a line that must reach x = 1 and stay there: observation (x, v), action a push in [-1, 1],
    reward -|x - 1| - 0.01·a² per step."""

    def __init__(self):
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (2,), np.float64)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (1,), np.float32)

    def reset(self, seed=None, options=None):
        super().reset(seed=seed)
        self.x, self.v = float(self.np_random.uniform(-1, 1)), 0.0
        return np.array([self.x, self.v]), {}

    def step(self, action):
        a = float(np.clip(action[0], -1.0, 1.0))
        self.v = 0.9 * self.v + 0.1 * a
        self.x += self.v
        return np.array([self.x, self.v]), -abs(self.x - 1.0) - 0.01 * a * a, False, False, {}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--generations", type=int, default=30)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--out", default="runs/target")
    a = ap.parse_args()
    run = gprl.train(
        Target, workers=a.workers, generations=a.generations, max_episode_steps=100, mu=50, out=a.out, quiet=True
    )
    p = run.policy
    print(p.formula)
    print(f"complexity {p.complexity}, test mean {p.test_mean:.2f}")
    again = gprl.evaluate(p, Target, episodes=100, seed=1)
    print(f"100 more episodes: {again['mean']:.2f} ± {again['std']:.2f}")
    print(p.export("c").splitlines()[0])


if __name__ == "__main__":
    main()
