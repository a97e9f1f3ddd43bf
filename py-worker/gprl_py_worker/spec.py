"""What a gymnasium environment looks like to gprl: its identity, spaces, names and time limit.

The worker advertises one :class:`EnvInfo` per environment at registration, so the coordinator learns
environments it has no native copy of. An environment's identity is ``(id, "gymnasium", gymnasium.__version__)``.
Observation names come from :data:`OBS_NAMES` for the paper's environments (when the observation has the
documented size, i.e. the default keyword arguments) and are ``obs_0``, ``obs_1``, … otherwise; action names
likewise from :data:`ACTION_NAMES` or ``action_0``, …
"""

from __future__ import annotations


import math
from dataclasses import dataclass, replace

import gymnasium as gym
import numpy as np

from .bytecode import SpaceShape

#: The implementation name of every environment this worker runs.
IMPLEMENTATION = "gymnasium"
#: The implementation version: the installed gymnasium's.
VERSION = gym.__version__

_BIPEDAL_OBS = [
    "hull_angle",
    "hull_angular_vel",
    "vel_x",
    "vel_y",
    "hip1_angle",
    "hip1_speed",
    "knee1_angle",
    "knee1_speed",
    "leg1_contact",
    "hip2_angle",
    "hip2_speed",
    "knee2_angle",
    "knee2_speed",
    "leg2_contact",
] + [f"lidar_{i}" for i in range(10)]

#: Observation names of the paper's environments (from gymnasium's documentation of each).
OBS_NAMES: dict[str, list[str]] = {
    "CartPole-v1": ["x", "x_dot", "theta", "theta_dot"],
    "Hopper-v5": [
        "z",
        "torso_angle",
        "thigh_angle",
        "leg_angle",
        "foot_angle",
        "x_vel",
        "z_vel",
        "torso_angular_vel",
        "thigh_angular_vel",
        "leg_angular_vel",
        "foot_angular_vel",
    ],
    "InvertedPendulum-v5": ["cart_x", "pole_angle", "cart_vel", "pole_angular_vel"],
    "InvertedDoublePendulum-v5": [
        "cart_x",
        "sin_hinge1",
        "sin_hinge2",
        "cos_hinge1",
        "cos_hinge2",
        "cart_vel",
        "hinge1_angular_vel",
        "hinge2_angular_vel",
        "constraint_force_x",
    ],
    "LunarLanderContinuous-v3": ["x", "y", "vx", "vy", "angle", "angular_vel", "leg1_contact", "leg2_contact"],
    "LunarLander-v3": ["x", "y", "vx", "vy", "angle", "angular_vel", "leg1_contact", "leg2_contact"],
    "BipedalWalker-v3": _BIPEDAL_OBS,
    "BipedalWalkerHardcore-v3": _BIPEDAL_OBS,
}

_BIPEDAL_ACTIONS = ["hip1_torque", "knee1_torque", "hip2_torque", "knee2_torque"]

#: Action names of the paper's environments.
ACTION_NAMES: dict[str, list[str]] = {
    "CartPole-v1": ["push_left", "push_right"],
    "Hopper-v5": ["thigh_torque", "leg_torque", "foot_torque"],
    "InvertedPendulum-v5": ["cart_force"],
    "InvertedDoublePendulum-v5": ["cart_force"],
    "LunarLanderContinuous-v3": ["main_engine", "lateral_engine"],
    "LunarLander-v3": ["noop", "fire_left", "fire_main", "fire_right"],
    "BipedalWalker-v3": _BIPEDAL_ACTIONS,
    "BipedalWalkerHardcore-v3": _BIPEDAL_ACTIONS,
}


class EnvUnavailable(RuntimeError):
    """An environment this worker cannot make or cannot describe to gprl (the message says why)."""


@dataclass(frozen=True)
class EnvInfo:
    """One environment as advertised to the coordinator (the protocol's ``EnvSpec``)."""

    #: The gymnasium id, e.g. ``Hopper-v5``.
    id: str
    #: Always :data:`IMPLEMENTATION`.
    implementation: str
    #: The gymnasium version.
    version: str
    #: Lower bounds of the (flattened) observation, one per dimension.
    obs_low: tuple[float, ...]
    #: Upper bounds of the observation.
    obs_high: tuple[float, ...]
    #: One name per observation dimension.
    obs_names: tuple[str, ...]
    #: Number of discrete actions; 0 for a box.
    action_n: int
    #: Lower bounds of a box action (float32 values widened), empty for discrete.
    action_low: tuple[float, ...]
    #: Upper bounds of a box action.
    action_high: tuple[float, ...]
    #: One name per action (discrete) or box dimension.
    action_names: tuple[str, ...]
    #: The time limit in steps (0: none).
    max_episode_steps: int

    @property
    def label(self) -> str:
        """``id (implementation version)``, as the Rust worker names environments in messages."""
        return f"{self.id} ({self.implementation} {self.version})"

    def shape(self) -> SpaceShape:
        """What bytecode validation checks a program against."""
        return SpaceShape(self.label, len(self.obs_names), self.action_n, len(self.action_low))


def make_env(env_id: str, checks: bool = True) -> gym.Env:
    """``gymnasium.make(env_id)``, with any failure (unknown id, missing dependency) as :class:`EnvUnavailable`.

    ``checks=False`` leaves out the two wrappers that only check how the environment is used, gymnasium's
    ``PassiveEnvChecker`` (it looks at the first reset and step) and ``OrderEnforcing`` (a step before a reset
    raises): they change no value, and on a classic-control environment they are 4% of every step. The
    simulation processes make their environments so; the probe before registering keeps the checks, so what
    they report still reaches the user once.
    """
    try:
        known = gym.registry.get(env_id)
        if not checks and known is not None:
            # (An id gymnasium does not know yet, "module:Env-v0", is made the usual way: with the checks.)
            return gym.make(replace(known, order_enforce=False, disable_env_checker=True))
        return gym.make(env_id)
    except Exception as exc:  # gymnasium raises many kinds (Error, ImportError, DependencyNotInstalled, …).
        raise EnvUnavailable(f"cannot make gymnasium environment {env_id!r}: {type(exc).__name__}: {exc}") from exc


def _names(table: dict[str, list[str]], env_id: str, n: int, prefix: str) -> tuple[str, ...]:
    names = table.get(env_id)
    if names is not None and len(names) == n:
        return tuple(names)
    return tuple(f"{prefix}_{i}" for i in range(n))


def _widen(values: np.ndarray) -> tuple[float, ...]:
    return tuple(float(v) for v in np.asarray(values, dtype=np.float64).ravel())


def describe(env_id: str, env: gym.Env) -> EnvInfo:
    """The spec of a made environment; spaces gprl cannot drive raise :class:`EnvUnavailable`.

    Observations may be any :class:`~gymnasium.spaces.Box` (flattened) or a :class:`~gymnasium.spaces.Discrete`
    (one input, its index). Actions must be a one-dimensional Box or a Discrete.
    """
    obs_space = env.observation_space
    if isinstance(obs_space, gym.spaces.Box):
        obs_low, obs_high = _widen(obs_space.low), _widen(obs_space.high)
    elif isinstance(obs_space, gym.spaces.Discrete):
        start = int(obs_space.start)
        obs_low, obs_high = (float(start),), (float(start + int(obs_space.n) - 1),)
    else:
        raise EnvUnavailable(
            f"environment {env_id}: unsupported observation space {obs_space} (need a Box or Discrete)"
        )
    act_space = env.action_space
    if isinstance(act_space, gym.spaces.Box):
        if len(act_space.shape) != 1:
            raise EnvUnavailable(f"environment {env_id}: action box of shape {act_space.shape}, need one dimension")
        action_n = 0
        low = np.asarray(act_space.low, dtype=np.float32)
        high = np.asarray(act_space.high, dtype=np.float32)
        action_low, action_high = _widen(low), _widen(high)
        n_actions = len(action_low)
    elif isinstance(act_space, gym.spaces.Discrete):
        action_n = int(act_space.n)
        action_low, action_high = (), ()
        n_actions = action_n
    else:
        raise EnvUnavailable(f"environment {env_id}: unsupported action space {act_space} (need a Box or Discrete)")
    if len(obs_low) == 0 or n_actions == 0:
        raise EnvUnavailable(f"environment {env_id}: empty observation or action space")
    steps = env.spec.max_episode_steps if env.spec is not None else None
    return EnvInfo(
        id=env_id,
        implementation=IMPLEMENTATION,
        version=VERSION,
        obs_low=obs_low,
        obs_high=obs_high,
        obs_names=_names(OBS_NAMES, env_id, len(obs_low), "obs"),
        action_n=action_n,
        action_low=action_low,
        action_high=action_high,
        action_names=_names(ACTION_NAMES, env_id, n_actions, "action"),
        max_episode_steps=int(steps) if steps is not None and not math.isinf(steps) else 0,
    )


def probe(env_id: str) -> EnvInfo:
    """Makes the environment once to read its spec, then closes it."""
    env = make_env(env_id)
    try:
        return describe(env_id, env)
    finally:
        env.close()
