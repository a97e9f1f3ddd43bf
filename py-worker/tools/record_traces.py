#!/usr/bin/env python3
"""Record gymnasium step traces for gprl's native-environment conformance check.

Each output file is JSON Lines: a header ``{"env": ID, "gymnasium": VERSION, "seed": S}``, then one line per
step ``{"state", "action", "next_state", "obs", "reward", "terminated", "truncated"}`` where ``state`` and
``next_state`` are ``env.unwrapped.state`` (as float64 lists) before and after ``env.step(action)``. Steps of
one episode follow each other; the next episode (a fresh reset) starts after a line that terminated or was
truncated. Python's json writes shortest round-trip float reprs, so every value is exact.

Several episodes per environment mix random actions with structured controllers (balancing, energy pumping)
so that every file holds truncations at the time limit and, where the task allows it, terminations; continuous
actions are sometimes outside the action bounds.

Usage: ``python record_traces.py --out worker/testdata/traces [--seed 0] [--env CartPole-v1 ...]``
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path
from typing import Callable

import gymnasium as gym
import numpy as np

# A policy maps (observation, rng, step index) to an action (int, or a float for 1-D box spaces).
Policy = Callable[[np.ndarray, np.random.Generator, int], object]


def random_discrete(n: int) -> Policy:
    return lambda obs, rng, t: int(rng.integers(n))


def cartpole_balance(noise: float) -> Policy:
    """A PD controller on pole angle and cart position that survives 500 steps; `noise` is the chance of a
    random action."""

    def act(obs, rng, t):
        if rng.random() < noise:
            return int(rng.integers(2))
        x, x_dot, theta, theta_dot = obs
        return int(theta + 0.5 * theta_dot + 0.05 * x + 0.1 * x_dot > 0)

    return act


def cartpole_drift(obs, rng, t):
    """Mostly one direction, so the cart leaves the track or the pole falls quickly."""
    return int(rng.random() < 0.8)


def acrobot_pump(noise: float) -> Policy:
    """Torque along the second joint's velocity: pumps energy until the tip swings above the bar."""

    def act(obs, rng, t):
        if rng.random() < noise:
            return int(rng.integers(3))
        return 2 if obs[5] > 0 else 0

    return act


def mountain_car_pump(noise: float) -> Policy:
    """Push along the velocity: reaches the goal."""

    def act(obs, rng, t):
        if rng.random() < noise:
            return int(rng.integers(3))
        return 2 if obs[1] >= 0 else 0

    return act


def mountain_car_dive(threshold: float) -> Policy:
    """Pump along the velocity until the car passes `threshold` moving right, then push left for good: the
    dive reaches the speed limit and the left wall (where the velocity is zeroed)."""
    diving = False

    def act(obs, rng, t):
        nonlocal diving
        diving = diving or (obs[0] > threshold and obs[1] > 0)
        return 0 if diving else (2 if obs[1] >= 0 else 0)

    return act


def random_box(low: float, high: float) -> Policy:
    return lambda obs, rng, t: float(rng.uniform(low, high))


def mcc_pump(scale: float, noise: float) -> Policy:
    """Force along the velocity with magnitude `scale` (above 1 means clipped), plus Gaussian noise."""

    def act(obs, rng, t):
        direction = 1.0 if obs[1] >= 0 else -1.0
        return float(direction * scale + noise * rng.standard_normal())

    return act


def mcc_bounds(obs, rng, t):
    """Exactly the bounds, just outside them, and zero, in turn."""
    return [-1.0, 1.0, -1.0000001, 1.25, 0.0, -3.0, 0.5][t % 7] * (1.0 if obs[1] >= 0 else -1.0)


def pendulum_pump(obs, rng, t):
    """Energy pumping with out-of-bounds torques (the env clips to ±2)."""
    cos_t, sin_t, theta_dot = obs
    return float(3.0 * np.sign(theta_dot) if cos_t < 0.9 else -6.0 * sin_t - 1.5 * theta_dot)


def constant(value: float) -> Policy:
    return lambda obs, rng, t: value


# Per environment: the policy of each episode to record, in order.
PLANS: dict[str, list[Policy]] = {
    "CartPole-v1": [
        cartpole_balance(0.0),
        random_discrete(2),
        cartpole_balance(0.1),
        cartpole_drift,
        random_discrete(2),
        cartpole_balance(0.25),
        random_discrete(2),
    ],
    "Acrobot-v1": [
        acrobot_pump(0.0),
        random_discrete(3),
        acrobot_pump(0.3),
        acrobot_pump(0.1),
        random_discrete(3),
    ],
    "MountainCar-v0": [
        mountain_car_pump(0.0),
        random_discrete(3),
        mountain_car_dive(-0.2),
        mountain_car_pump(0.2),
        random_discrete(3),
        mountain_car_pump(0.05),
    ],
    "MountainCarContinuous-v0": [
        mcc_pump(1.0, 0.0),
        random_box(-1.5, 1.5),
        mcc_pump(1.5, 0.3),
        mcc_bounds,
        mcc_pump(0.7, 0.5),
        random_box(-0.3, 0.3),
    ],
    "Pendulum-v1": [
        random_box(-3.0, 3.0),
        pendulum_pump,
        constant(2.0),
        random_box(-2.0, 2.0),
        pendulum_pump,
        constant(-2.5),
        random_box(-0.5, 0.5),
    ],
}


def as_floats(values) -> list[float]:
    """A state or observation as a list of Python floats (exact: float32 and float64 both fit)."""
    return [float(v) for v in np.asarray(values, dtype=np.float64).reshape(-1)]


def to_env_action(env: gym.Env, action):
    """The action as gymnasium expects it, and as it is written in the trace."""
    if isinstance(env.action_space, gym.spaces.Discrete):
        return action, action
    arr = np.array([action], dtype=np.float32)
    return arr, as_floats(arr)


def record(env_id: str, seed: int, out: Path) -> dict[str, int]:
    env = gym.make(env_id)
    rng = np.random.default_rng(seed)
    counts = {"steps": 0, "episodes": 0, "terminated": 0, "truncated": 0}
    with out.open("w") as f:
        f.write(json.dumps({"env": env_id, "gymnasium": gym.__version__, "seed": seed}) + "\n")
        for episode, policy in enumerate(PLANS[env_id]):
            obs, _ = env.reset(seed=seed + episode)
            counts["episodes"] += 1
            t = 0
            while True:
                action, recorded = to_env_action(env, policy(obs, rng, t))
                state = as_floats(env.unwrapped.state)
                obs, reward, terminated, truncated, _ = env.step(action)
                line = {
                    "state": state,
                    "action": recorded,
                    "next_state": as_floats(env.unwrapped.state),
                    "obs": as_floats(obs),
                    "reward": float(reward),
                    "terminated": bool(terminated),
                    "truncated": bool(truncated),
                }
                assert all(math.isfinite(v) for v in line["state"] + line["next_state"] + [line["reward"]])
                f.write(json.dumps(line) + "\n")
                counts["steps"] += 1
                t += 1
                if terminated or truncated:
                    counts["terminated"] += int(terminated)
                    counts["truncated"] += int(truncated)
                    break
    env.close()
    return counts


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--out", type=Path, required=True, help="directory for the <env>.jsonl files")
    parser.add_argument("--seed", type=int, default=0, help="base seed (episode i resets with seed + i)")
    parser.add_argument("--env", action="append", choices=sorted(PLANS), help="environments (default: all)")
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    for env_id in args.env or list(PLANS):
        path = args.out / f"{env_id}.jsonl"
        counts = record(env_id, args.seed, path)
        print(f"{path}: {counts}, {path.stat().st_size} bytes")


if __name__ == "__main__":
    main()
