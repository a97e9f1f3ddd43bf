"""Policies as objects: calling them, sympy, export, load, evaluate."""

from __future__ import annotations

import warnings

import gprl
import numpy as np
import pytest
import sympy as sp
from gprl_py_worker import bytecode as bc
from gprl_py_worker import vm


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    d = tmp_path_factory.mktemp("runs")
    tree = gprl.train("CartPole-v1", seed=1, generations=8, out=d / "tree", quiet=True)
    linear = gprl.train("Pendulum-v1", seed=2, generations=8, genome="linear", out=d / "linear", quiet=True)
    return tree, linear


def observations(policy, n=1000, seed=0):
    rng = np.random.default_rng(seed)
    k = len(policy.obs_names)
    scale = np.concatenate([rng.standard_normal((n // 2, k)), 50.0 * rng.standard_normal((n - n // 2, k))])
    return scale


def test_a_policy_computes_the_reference_vm_and_its_sympy_form(runs):
    for run in runs:
        for p in [run.policy, *run.front]:
            obs = observations(p)
            outputs = p.outputs(obs)
            program = bc.decode(p.bytecode)
            reference = np.array([vm.interpret(program, list(map(float, row))) for row in obs])
            assert np.array_equal(outputs, reference), f"{p}: the VM from Python differs from the reference"
            for i, row in enumerate(obs[:50]):
                assert np.array_equal(p.outputs(row), outputs[i]), "one observation = a row of the batch"
            symbols = [sp.Symbol(n, real=True) for n in p.obs_names]
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", RuntimeWarning)
                for j, expr in enumerate(p.sympy()):
                    f = sp.lambdify(symbols, expr, "numpy")
                    got = np.broadcast_to(np.asarray(f(*obs.T), dtype=np.float64), (len(obs),))
                    assert np.allclose(got, outputs[:, j], rtol=1e-12, atol=1e-12), f"{p}: output {j}: {expr}"


def test_actions_are_what_the_environment_receives(runs):
    tree, linear = runs
    obs = observations(tree.policy, 200)
    acts = tree.policy(obs)
    assert acts.dtype == np.int64 and set(np.unique(acts)) <= {0, 1}
    assert np.array_equal(acts, (tree.policy.outputs(obs)[:, 0] > 0).astype(np.int64))
    assert isinstance(tree.policy(obs[0]), int)
    cont = linear.policy(observations(linear.policy, 200))
    assert cont.dtype == np.float32 and cont.shape == (200, 1)
    assert np.all(cont >= -2.0) and np.all(cont <= 2.0), "clipped to Pendulum's torque bounds"
    with pytest.raises(ValueError, match="observations have 4 values"):
        tree.policy(np.zeros(3))


def test_export_is_the_commands_and_checks(runs, tmp_path, gprl_bin):
    import subprocess

    tree, linear = runs
    for run in runs:
        for lang in ("python", "c"):
            cli = subprocess.run(
                [gprl_bin, "export", str(run.dir), "--lang", lang], check=True, capture_output=True, text=True
            ).stdout
            assert run.policy.export(lang) == cli
            assert run.policy.export(lang, check=True, observations=300) == cli
    member = tree.front[0]
    assert "def " in member.export("python", check=True, observations=200)
    with pytest.raises(ValueError, match="lang must be one of"):
        tree.policy.export("cobol")


def test_load_gives_back_the_run_and_the_policy(runs):
    tree, _ = runs
    again = gprl.load(tree.dir)
    assert again.policy.formula == tree.policy.formula
    assert [p.formula for p in again.front] == [p.formula for p in tree.front]
    assert again.history[-1]["generation"] == 8
    alone = gprl.load(tree.dir / "policy.json")
    assert alone.test_mean == tree.policy.test_mean
    assert "complexity" in repr(alone) and "<pre>" in alone._repr_html_()
    with pytest.raises(gprl.GprlError, match="not a gprl run directory"):
        gprl.load(tree.dir / "tb")


def test_evaluate_reproduces_the_test_mean(runs):
    tree, _ = runs
    p = tree.policy
    r = gprl.evaluate(p, episodes=p.data["test_episodes"])
    assert r["mean"] == p.test_mean
    other = gprl.evaluate(p, "CartPole-v1", episodes=50, seed=9)
    assert other["episodes"] == 50
    with pytest.raises(gprl.GprlError, match="trained on CartPole-v1"):
        gprl.evaluate(p, "Acrobot-v1")
