"""The shared action and descriptor vectors (``proto/testdata/action_vectors.json``), bit for bit: every action
through the worker's mappers (float32 actions with the sign of zero), every descriptor and return through the
worker's ``run_episode`` on an environment that replays the recorded observations (an expected NaN matches any
NaN)."""

from __future__ import annotations

import json
import math
import struct

import gymnasium as gym
import numpy as np
import pytest
from conftest import ACTION_VECTORS

from gprl_py_worker import action, episode
from gprl_py_worker import bytecode as bc

DATA = json.loads(ACTION_VECTORS.read_text())
ACTIONS = DATA["actions"]
DESCRIPTORS = DATA["descriptors"]


def f64(n: dict) -> float:
    x = struct.unpack("<d", struct.pack("<Q", int(n["bits"], 16)))[0]
    readable = float(n["value"])
    assert (math.isnan(x) and math.isnan(readable)) or f64_bits(x) == f64_bits(readable), n
    return x


def f32(n: dict) -> float:
    x = struct.unpack("<f", struct.pack("<I", int(n["bits"], 16)))[0]
    assert f64_bits(x) == f64_bits(float(n["value"])), n
    return x


def f64_bits(x: float) -> int:
    return struct.unpack("<Q", struct.pack("<d", x))[0]


def f32_bits(values) -> list[str]:
    return [f"{b:08x}" for b in np.asarray(values, dtype=np.float32).view(np.uint32).tolist()]


def same(got: float, want: float) -> bool:
    return (math.isnan(want) and math.isnan(got)) or f64_bits(got) == f64_bits(want)


def test_file_format_and_coverage():
    assert DATA["format"] == "gprl-action-vectors"
    kinds = [c["kind"] for c in ACTIONS]
    assert all(kinds.count(k) > 10 for k in ("continuous", "discrete2", "discrete_n"))
    assert len(ACTIONS) > 200 and len(DESCRIPTORS) > 20


@pytest.mark.parametrize("case", ACTIONS, ids=[c["name"] for c in ACTIONS])
def test_action_vector(case):
    outputs = [f64(n) for n in case["outputs"]]
    if case["kind"] == "discrete2":
        assert action.discrete2(outputs) == case["action"]
        assert action.make_mapper(bc.DISCRETE_2, 2, (), ())(outputs) == case["action"]
        return
    if case["kind"] == "discrete_n":
        assert action.discrete_n(outputs) == case["action"]
        assert action.make_mapper(bc.DISCRETE_N, len(outputs), (), ())(outputs) == case["action"]
        return
    assert case["kind"] == "continuous"
    low = [f32(n) for n in case["low"]]
    high = [f32(n) for n in case["high"]]
    want = [n["bits"] for n in case["action"]]
    mapped = action.make_mapper(bc.CONTINUOUS, 0, low, high)(outputs)
    assert mapped.dtype == np.float32 and mapped.shape == (len(outputs),)
    assert f32_bits(mapped) == want, f"mapper gave {mapped.tolist()}"
    # The rule as written (the mapper above compares float64 outputs with thresholds instead).
    clipped = action.clip_box(outputs, low, high)
    assert f32_bits(clipped) == want, f"clip_box gave {clipped.tolist()}"


class Replay(gym.Env):
    """Gives back recorded observations and rewards, terminating at the last step."""

    action_space = gym.spaces.Discrete(2)

    def __init__(self, case: dict) -> None:
        dtype = np.float32 if case["float32"] else np.float64
        self.dtype = dtype
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (len(case["reset"]),), dtype)
        self.first = np.array([f64(n) for n in case["reset"]], dtype=dtype)
        self.observations = [np.array([f64(n) for n in o], dtype=dtype) for o in case["observations"]]
        if case["float32"]:
            # The recorded values are float32 values: the float32 array holds them exactly.
            for o, recorded in zip(self.observations, case["observations"]):
                assert [f64_bits(x) for x in o.tolist()] == [int(n["bits"], 16) for n in recorded]
        # Rewards as gymnasium environments give them: Python floats (or numpy float64).
        self.rewards = [f64(n) for n in case["rewards"]]
        self.k = 0

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.k = 0
        return self.first.copy(), {}

    def step(self, act):
        assert act in (0, 1)
        obs, reward = self.observations[self.k], self.rewards[self.k]
        self.k += 1
        return obs.copy(), reward, self.k == len(self.observations), False, {}


@pytest.mark.parametrize("case", DESCRIPTORS, ids=[c["name"] for c in DESCRIPTORS])
def test_descriptor_vector(case):
    env = Replay(case)
    convert = episode.obs_converter(env.observation_space)
    out = episode.run_episode(env, lambda x: [0.0], action.discrete2, convert, 0, tuple(case["indices"]))
    want = [f64(n) for n in case["descriptor"]]
    assert out.steps == case["steps"]
    assert same(out.episode_return, f64(case["return"])), f"return {out.episode_return!r}"
    assert len(out.descriptor) == len(want)
    for j, (g, w) in enumerate(zip(out.descriptor, want)):
        assert same(g, w), f"descriptor[{j}]: got {g!r} ({f64_bits(g):016x}), expected {w!r} ({f64_bits(w):016x})"
