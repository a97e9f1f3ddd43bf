"""Episodes, specs and the simulator: against hand-written gymnasium loops."""

from __future__ import annotations

import math

import gprl_test_envs  # noqa: F401  (registers GprlTest/*)
import gymnasium as gym
import numpy as np
import programs
import pytest

from gprl_py_worker import action, episode, spec, vm
from gprl_py_worker import bytecode as bc
from gprl_py_worker.simulator import FailureKind, Job, Simulator


def plain_loop(env_id, policy, seed, indices):
    """The reference: a plain gymnasium loop with a hand-written policy."""
    env = gym.make(env_id)
    obs, _ = env.reset(seed=seed)
    total, steps, sums = 0.0, 0, [0.0] * len(indices)
    while True:
        obs, r, term, trunc, _ = env.step(policy(obs))
        total += float(r)
        steps += 1
        for j, i in enumerate(indices):
            sums[j] += abs(float(obs[i]))
        if term or trunc:
            return total, steps, tuple(s / steps for s in sums)


def run(env_id, program, seed, indices=()):
    env = gym.make(env_id)
    info = spec.describe(env_id, env)
    bc.check_env_fit(program, info.shape())
    mapper = action.make_mapper(program.action, info.action_n, info.action_low, info.action_high)
    return episode.run_episode(
        env, vm.compile_program(program), mapper, episode.obs_converter(env.observation_space), seed, indices
    )


def test_cartpole_episode_equals_the_plain_loop():
    program = programs.cartpole_balancer()
    for seed in (0, 1, 2**63 + 5):
        out = run("CartPole-v1", program, seed, (0, 2))
        want = plain_loop("CartPole-v1", lambda o: int(float(o[2]) + float(o[3]) > 0), seed, (0, 2))
        assert (out.episode_return, out.steps, out.descriptor) == want
    assert out.steps > 100


def test_hopper_episode_equals_the_plain_loop_bit_for_bit():
    program = programs.hopper_linear()
    fn = vm.compile_program(program)

    def hand_written(obs):
        x = obs.tolist()
        outputs = vm.interpret(program, x)
        return np.clip(
            np.nan_to_num(np.array(outputs, dtype=np.float32), nan=0.0, posinf=np.inf, neginf=-np.inf), -1, 1
        )

    out = run("Hopper-v5", program, 123, (3, 4))
    want = plain_loop("Hopper-v5", hand_written, 123, (3, 4))
    assert (out.episode_return, out.steps, out.descriptor) == want
    assert out.steps > 5 and fn is not None


def test_seeds_are_deterministic_and_matter():
    program = programs.constant(11, bc.CONTINUOUS, [0.3, -0.2, 0.1])
    a, b, c = (run("Hopper-v5", program, s) for s in (7, 7, 8))
    assert a == b
    assert a.episode_return != c.episode_return


def test_descriptor_is_the_mean_absolute_observation_after_each_step():
    out = run("GprlTest/Count-v0", programs.constant(2, bc.DISCRETE_2, [0.0]), 0, (0, 1, 0))
    assert out.steps == 5 and out.episode_return == 5.0
    assert out.descriptor == (3.0, 3.0, 3.0)  # mean of 1..5; the reset observation is not counted


def test_seed_must_be_a_u64():
    with pytest.raises(ValueError, match="u64"):
        episode.seed_for_reset(2**64)
    assert episode.seed_for_reset(2**64 - 1) == 2**64 - 1


def test_specs_of_the_papers_environments():
    cart = spec.probe("CartPole-v1")
    assert cart.obs_names == ("x", "x_dot", "theta", "theta_dot")
    assert (cart.action_n, cart.max_episode_steps, cart.version) == (2, 500, gym.__version__)
    hop = spec.probe("Hopper-v5")
    assert len(hop.obs_names) == 11 and hop.obs_names[3:5] == ("leg_angle", "foot_angle")
    assert hop.action_low == (-1.0, -1.0, -1.0) and hop.max_episode_steps == 1000
    lunar = spec.probe("LunarLanderContinuous-v3")
    assert lunar.action_names == ("main_engine", "lateral_engine") and lunar.obs_names[6] == "leg1_contact"
    walker = spec.probe("BipedalWalker-v3")
    assert walker.obs_names[4] == "hip1_angle" and walker.obs_names[9] == "hip2_angle"
    assert len(spec.probe("InvertedDoublePendulum-v5").obs_names) == 9
    assert spec.probe("InvertedPendulum-v5").action_high == (3.0,)
    other = spec.probe("Acrobot-v1")
    assert other.obs_names[0] == "obs_0" and other.action_names == ("action_0", "action_1", "action_2")


def test_unknown_ids_are_refused_with_gymnasiums_message():
    with pytest.raises(spec.EnvUnavailable, match="NoSuchEnv-v0.*(doesn't exist|not found)"):
        spec.probe("NoSuchEnv-v0")


def job(program, env_id="CartPole-v1", seed=0, indices=(), lease=1):
    data = program.encode()
    return Job(lease, env_id, bc.program_hash(data), data, seed, tuple(indices))


def test_simulator_runs_jobs_and_reports_each_failure_kind():
    sim = Simulator()
    ok = sim.run(job(programs.cartpole_balancer(), indices=(2,)))
    want = run("CartPole-v1", programs.cartpole_balancer(), 0, (2,))
    assert ok.error is None and (ok.episode_return, ok.steps, ok.descriptor) == (
        want.episode_return,
        want.steps,
        want.descriptor,
    )
    bad = sim.run(job(programs.constant(3, bc.DISCRETE_2, [1.0])))
    assert bad.error.kind is FailureKind.BYTECODE and "input_count_mismatch" in bad.error.message
    assert not bad.error.retryable
    garbage = Job(2, "CartPole-v1", bc.program_hash(b"GPBC"), b"GPBC", 0)
    assert sim.run(garbage).error.kind is FailureKind.BYTECODE
    lying = Job(3, "CartPole-v1", "0" * 64, programs.cartpole_balancer().encode(), 0)
    assert "hash" in sim.run(lying).error.message
    out_of_range = sim.run(job(programs.cartpole_balancer(), indices=(4,)))
    assert out_of_range.error.kind is FailureKind.MALFORMED
    boom = sim.run(job(programs.constant(2, bc.DISCRETE_2, [1.0]), env_id="GprlTest/Raise-v0"))
    assert boom.error.kind is FailureKind.ENV and "simulated physics blew up" in boom.error.message
    assert not boom.error.retryable
    # The simulator keeps serving, with a fresh environment instance.
    again = sim.run(job(programs.constant(2, bc.DISCRETE_2, [0.0]), env_id="GprlTest/Raise-v0"))
    assert again.error is None and again.steps == 5
    unknown = sim.run(job(programs.cartpole_balancer(), env_id="NoSuchEnv-v0"))
    assert unknown.error.kind is FailureKind.ENV and "NoSuchEnv-v0" in unknown.error.message
    sim.close()


def test_nan_outputs_still_drive_a_box_environment():
    program = bc.Program(
        11,
        2,
        bc.CONTINUOUS,
        (0, 0, 1),
        (
            bc.Instr(bc.LOAD_CONST, dst=0, value=1e308),
            bc.Instr(bc.MUL, dst=0, a=0, b=0),
            bc.Instr(bc.SUB, dst=1, a=0, b=0),
        ),
    )
    assert math.isnan(vm.interpret(program, [0.0] * 11)[2])
    out = run("Hopper-v5", program, 3)
    assert out.steps >= 1 and math.isfinite(out.episode_return)


def _wrappers(env):
    names = []
    while isinstance(env, gym.Wrapper):
        names.append(type(env).__name__)
        env = env.env
    return names


def test_simulation_environments_leave_out_the_wrappers_and_give_the_same_episodes():
    # Pendulum's one action goes through the loop-free mapper; Hopper's three through the general one.
    swing = bc.Program(
        3,
        2,
        bc.CONTINUOUS,
        (0,),
        (bc.Instr(bc.LOAD_INPUT, dst=0, input=2), bc.Instr(bc.LOAD_CONST, dst=1, value=3.0), bc.Instr(bc.MUL, dst=0, a=0, b=1)),
    )
    cases = [
        ("Pendulum-v1", swing, 7, lambda o: np.clip(np.array([float(o[2]) * 3.0], dtype=np.float32), -2, 2)),
        ("Hopper-v5", programs.hopper_linear(), 123, None),
    ]
    sim = Simulator()
    for env_id, program, seed, hand_written in cases:
        data = program.encode()
        got = sim.run(Job(1, env_id, bc.program_hash(data), data, seed, (0,)))
        assert got.error is None
        # No wrapper left: the checks are not made, and the loop applies the time limit itself.
        assert _wrappers(sim._envs[env_id].env) == []
        assert sim._envs[env_id].max_steps == gym.spec(env_id).max_episode_steps
        assert "PassiveEnvChecker" in _wrappers(gym.make(env_id))
        # The same episode as the usual gymnasium.make (with its checks), bit for bit.
        want = run(env_id, program, seed, (0,)) if hand_written is None else plain_loop(env_id, hand_written, seed, (0,))
        if hand_written is None:
            want = (want.episode_return, want.steps, want.descriptor)
        assert (got.episode_return, got.steps, got.descriptor) == want
        assert got.steps > 5
    sim.close()
