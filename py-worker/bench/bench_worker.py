#!/usr/bin/env python3
"""Steps per second of the Python worker's episode loop against a plain gymnasium loop.

Both loops run the same policy from the same seeds in the same ``gymnasium.make`` environment, episode after
episode until ``--steps`` steps:

* worker: :func:`gprl_py_worker.episode.run_episode` with the policy as bytecode, decoded, validated and
  compiled by :mod:`gprl_py_worker.vm`, its outputs mapped by :mod:`gprl_py_worker.action` (the real path of
  every job);
* plain: ``env.step(policy(obs))`` with the same policy written by hand as a Python function over the numpy
  observation.

The ratio worker/plain is the cost of running policies as bytecode (target: at least 0.90 on Hopper-v5).
Times are this process's CPU time (less disturbed by other load than wall time); the two loops alternate
``--repeat`` times and the best of each counts. Both loops must take the same number of steps and episodes (the
same trajectories), which is checked. Also printed: the cost of one policy call, compiled and through the
reference interpreter.

Run: ``.venv/bin/python py-worker/bench/bench_worker.py [--steps 20000] [--repeat 5]``.
"""

from __future__ import annotations

import argparse
import functools
import math
import sys
import time
from pathlib import Path

import gymnasium as gym
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from gprl_py_worker import action, episode, spec, vm
from gprl_py_worker import bytecode as bc
from gprl_py_worker.bytecode import Instr, Program


def hopper_program() -> Program:
    """A Hopper policy of the size evolution finds (15 effective instructions, a few introns).

    thigh = tanh(-2.1 * leg_angle + foot_vel / 3.0); leg = 0.5 while z < 1.1, else sin(4 * torso_angle) -
    0.3 * thigh_vel; foot = max(-0.8, min(0.8, exp(torso_vel) - 1.0)).
    """
    I, C = bc.LOAD_INPUT, bc.LOAD_CONST
    code = (
        Instr(I, dst=0, input=3),
        Instr(C, dst=1, value=-2.1),
        Instr(bc.MUL, dst=0, a=0, b=1),
        Instr(I, dst=2, input=10),
        Instr(C, dst=3, value=3.0),
        Instr(bc.DIV, dst=2, a=2, b=3),
        Instr(bc.ADD, dst=0, a=0, b=2),
        Instr(bc.TANH, dst=0, a=0),
        Instr(C, dst=7, value=12.0),  # intron
        Instr(I, dst=1, input=1),
        Instr(C, dst=2, value=4.0),
        Instr(bc.MUL, dst=1, a=1, b=2),
        Instr(bc.SIN, dst=1, a=1),
        Instr(I, dst=3, input=8),
        Instr(C, dst=4, value=0.3),
        Instr(bc.MUL, dst=3, a=3, b=4),
        Instr(bc.SUB, dst=1, a=1, b=3),
        Instr(I, dst=5, input=0),
        Instr(C, dst=6, value=1.1),
        Instr(C, dst=4, value=0.5),
        Instr(bc.SKIP_UNLESS_GT, a=6, b=5),
        Instr(bc.MOV, dst=1, a=4),
        Instr(I, dst=2, input=7),
        Instr(bc.EXP, dst=2, a=2),
        Instr(C, dst=3, value=1.0),
        Instr(bc.SUB, dst=2, a=2, b=3),
        Instr(C, dst=3, value=0.8),
        Instr(bc.MIN, dst=2, a=2, b=3),
        Instr(bc.NEG, dst=3, a=3),
        Instr(bc.MAX, dst=2, a=2, b=3),
        Instr(bc.COS, dst=7, a=7),  # intron
    )
    return Program(11, 8, bc.CONTINUOUS, (0, 1, 2), code)


def hopper_by_hand(obs: np.ndarray) -> np.ndarray:
    """The same policy, as a person would write it for gymnasium."""
    thigh = math.tanh(-2.1 * obs[3] + obs[10] / 3.0)
    leg = 0.5 if 1.1 > obs[0] else math.sin(obs[1] * 4.0) - obs[8] * 0.3
    foot = max(-0.8, min(0.8, math.exp(obs[7]) - 1.0))
    return np.clip(np.array([thigh, leg, foot], dtype=np.float32), -1.0, 1.0)


def cartpole_program() -> Program:
    """Push right when ``theta + 0.5 * theta_dot + 0.01 * x_dot`` > 0."""
    code = (
        Instr(bc.LOAD_INPUT, dst=0, input=3),
        Instr(bc.LOAD_CONST, dst=1, value=0.5),
        Instr(bc.MUL, dst=0, a=0, b=1),
        Instr(bc.LOAD_INPUT, dst=1, input=2),
        Instr(bc.ADD, dst=0, a=0, b=1),
        Instr(bc.LOAD_INPUT, dst=1, input=1),
        Instr(bc.LOAD_CONST, dst=2, value=0.01),
        Instr(bc.MUL, dst=1, a=1, b=2),
        Instr(bc.ADD, dst=0, a=0, b=1),
    )
    return Program(4, 3, bc.DISCRETE_2, (0,), code)


def cartpole_by_hand(obs: np.ndarray) -> int:
    """The same policy by hand."""
    return 1 if obs[3] * 0.5 + obs[2] + obs[1] * 0.01 > 0 else 0


def worker_loop(env_id: str, program: Program, steps: int) -> tuple[float, int, int]:
    """CPU seconds, steps and episodes of the worker's path, from wire bytes to the last step."""
    env = gym.make(env_id)
    info = spec.describe(env_id, env)
    data = program.encode()
    start = time.process_time()
    decoded = bc.decode(data)
    bc.check_env_fit(decoded, info.shape())
    policy = vm.compile_program(decoded)
    mapper = action.make_mapper(decoded.action, info.action_n, info.action_low, info.action_high)
    convert = episode.obs_converter(env.observation_space)
    done, seed = 0, 0
    while done < steps:
        done += episode.run_episode(env, policy, mapper, convert, seed, ()).steps
        seed += 1
    return time.process_time() - start, done, seed


def plain_loop(env_id: str, policy, steps: int) -> tuple[float, int, int]:
    """CPU seconds, steps and episodes of a plain gymnasium loop over the same seeds."""
    env = gym.make(env_id)
    start = time.process_time()
    done, seed = 0, 0
    while done < steps:
        obs, _ = env.reset(seed=seed)
        while True:
            obs, _reward, terminated, truncated, _ = env.step(policy(obs))
            done += 1
            if terminated or truncated:
                break
        seed += 1
    return time.process_time() - start, done, seed


def numpy_batched(program: Program):
    """The alternative design, for comparison: one numpy operation per instruction over a batch of observations
    (as several environments stepped in lockstep would need). Skips become masked updates."""
    un = {
        bc.NEG: np.negative,
        bc.ABS: np.abs,
        bc.EXP: lambda a: np.where(np.abs(a) < 32.0, np.exp(np.clip(a, -32, 32)), 100000.0),
        bc.LOG: lambda a: np.where(np.abs(a) > 1e-5, np.log(np.maximum(np.abs(a), 1e-5)), 10000.0),
        bc.SIN: np.sin,
        bc.COS: np.cos,
        bc.TANH: np.tanh,
    }
    bi = {
        bc.ADD: np.add,
        bc.SUB: np.subtract,
        bc.MUL: np.multiply,
        bc.DIV: lambda a, b: np.where(np.abs(b) > 1e-4, a / np.where(np.abs(b) > 1e-4, b, 1.0), 10000.0),
        bc.MIN: lambda a, b: np.where(a < b, a, b),
        bc.MAX: lambda a, b: np.where(a > b, a, b),
        bc.GT: lambda a, b: (a > b).astype(np.float64),
        bc.LT: lambda a, b: (a < b).astype(np.float64),
    }

    def run(obs: np.ndarray) -> np.ndarray:
        regs = np.zeros((program.n_regs, obs.shape[0]))
        guard = None
        for ins in program.code:
            if ins.op in bc.SKIPS:
                guard = regs[ins.a] > regs[ins.b] if ins.op == bc.SKIP_UNLESS_GT else regs[ins.a] < regs[ins.b]
                continue
            if ins.op == bc.LOAD_INPUT:
                value = obs[:, ins.input]
            elif ins.op == bc.LOAD_CONST:
                value = ins.value
            elif ins.op == bc.MOV:
                value = regs[ins.a]
            elif ins.op == bc.SELECT:
                value = np.where(regs[ins.cond] > 0.0, regs[ins.a], regs[ins.b])
            elif ins.op in un:
                value = un[ins.op](regs[ins.a])
            else:
                value = bi[ins.op](regs[ins.a], regs[ins.b])
            regs[ins.dst] = value if guard is None else np.where(guard, value, regs[ins.dst])
            guard = None
        return regs[list(program.outputs)]

    return run


def per_call(fn, x, n: int = 200_000) -> float:
    """CPU microseconds per call of ``fn(x)``."""
    start = time.process_time()
    for _ in range(n):
        fn(x)
    return (time.process_time() - start) / n * 1e6


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--steps", type=int, default=20_000, help="steps per measurement (default 20000)")
    parser.add_argument("--repeat", type=int, default=5, help="measurements per loop; the best counts (default 5)")
    args = parser.parse_args()
    cases = [
        ("Hopper-v5", hopper_program(), hopper_by_hand),
        ("CartPole-v1", cartpole_program(), cartpole_by_hand),
    ]
    print(f"gymnasium {gym.__version__}, numpy {np.__version__}, Python {sys.version.split()[0]}")
    for env_id, program, by_hand in cases:
        # Same policy: the bytecode and the hand-written function agree on a real observation.
        obs, _ = gym.make(env_id).reset(seed=0)
        compiled = vm.compile_program(program)
        x = obs.tolist()
        info = spec.probe(env_id)
        mapped = action.make_mapper(program.action, info.action_n, info.action_low, info.action_high)(compiled(x))
        assert np.array_equal(np.asarray(mapped), np.asarray(by_hand(obs))), (env_id, mapped, by_hand(obs))
        worker, plain = math.inf, math.inf
        for _ in range(args.repeat):
            w_time, w_steps, w_eps = worker_loop(env_id, program, args.steps)
            p_time, p_steps, p_eps = plain_loop(env_id, by_hand, args.steps)
            assert (w_steps, w_eps) == (p_steps, p_eps), "both loops must follow the same trajectories"
            worker, plain = min(worker, w_time / w_steps), min(plain, p_time / p_steps)
        print(
            f"{env_id:12s} worker {1 / worker:9.0f} steps/s   plain gymnasium {1 / plain:9.0f} steps/s   "
            f"ratio {plain / worker:.3f}"
        )
        print(
            f"{'':12s} policy call: compiled {per_call(compiled, x):.2f} us, "
            f"interpreted {per_call(functools.partial(vm.interpret, program), x, 20_000):.2f} us"
        )
        batched = numpy_batched(program)
        per_obs = {n: per_call(batched, np.tile(obs, (n, 1)), 2_000) / n for n in (8, 64)}
        print(
            f"{'':12s} numpy-batched alternative: {per_obs[8]:.2f} us per observation in batches of 8, "
            f"{per_obs[64]:.2f} us in batches of 64"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
