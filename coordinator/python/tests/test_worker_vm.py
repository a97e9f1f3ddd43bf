"""The Rust VM in the Python worker (`gprl._core.StepVm`, what a simulation process runs where this package is
installed) against the worker's compiled functions and its reference interpreter, and whole episodes on each."""

from __future__ import annotations

import random
import sys

import pytest
from conftest import ROOT
from gprl._core import GprlError, StepVm
from gprl_py_worker import bytecode as bc
from gprl_py_worker import vm
from gprl_py_worker.bytecode import Instr, Program
from gprl_py_worker.simulator import Job, Simulator

sys.path.insert(0, str(ROOT / "py-worker" / "tests"))
from programs import SPECIALS, bits, random_program, same  # noqa: E402


def test_the_package_makes_the_worker_use_the_rust_vm():
    assert vm.RUST_VM and vm.use_rust("auto")
    assert Simulator()._rust and not Simulator(vm="python")._rust


def test_rust_vm_equals_compiled_and_interpreted_on_random_programs():
    rng = random.Random(20261225)
    nan_outputs = 0
    for trial in range(600):
        program = random_program(rng, n_inputs=4, n_regs=rng.randint(1, 6), length=rng.randint(0, 40))
        data = program.encode()
        step = vm.rust_policy(data)
        compiled = vm.compile_program(bc.decode(data))
        for _ in range(10):
            x = [rng.choice([rng.gauss(0, 3), rng.choice(SPECIALS)]) for _ in range(4)]
            got, want, ref = step(x), compiled(x), vm.interpret(program, x)
            assert len(got) == len(want) == len(ref)
            assert all(same(g, w) and same(g, r) for g, w, r in zip(got, want, ref)), (trial, program, x, got, want)
            # Every value that is not a NaN is bit for bit the same (`same` compares bits).
            nan_outputs += sum(g != g for g in got)
    assert nan_outputs > 0, "the edge inputs reach NaN outputs, so both sides of `same` are exercised"


def test_a_step_reads_the_first_inputs_and_starts_from_zeroed_registers():
    code = (
        Instr(bc.LOAD_INPUT, dst=1, input=0),
        Instr(bc.ADD, dst=0, a=0, b=1),  # reads r0 before any write: 0.0 on every call
        Instr(bc.LOAD_CONST, dst=2, value=-0.0),
    )
    program = Program(1, 3, bc.CONTINUOUS, (0, 2), code)
    step = vm.rust_policy(program.encode())
    assert step([2.5]) == [2.5, -0.0] and bits(step([2.5])[1]) == bits(-0.0)
    assert step([-1.0, 99.0]) == [-1.0, -0.0], "registers are zeroed on every call; extra values are not read"
    with pytest.raises(IndexError):
        step([])


def test_the_rust_vm_applies_the_workers_limits():
    program = Program(1, 1, bc.CONTINUOUS, (0,), tuple(Instr(bc.LOAD_INPUT, dst=0, input=0) for _ in range(5)))
    with pytest.raises(GprlError, match="5 instructions"):
        StepVm(program.encode(), 4, 8)
    with pytest.raises(bc.BytecodeError, match="the Rust VM refused a program the Python decoder accepted"):
        vm.rust_policy(program.encode(), bc.Limits(max_instructions=4))
    with pytest.raises(GprlError, match="magic"):
        StepVm(b"nope")


@pytest.mark.parametrize("env_id", ["Pendulum-v1", "MountainCarContinuous-v0"])
def test_episodes_on_the_rust_vm_equal_those_on_compiled_functions(env_id):
    rng = random.Random(7)
    n_obs = 3 if env_id == "Pendulum-v1" else 2
    jobs = []
    for i in range(40):
        inner = random_program(rng, n_inputs=n_obs, n_regs=rng.randint(1, 5), length=rng.randint(1, 25))
        data = Program(n_obs, inner.n_regs, bc.CONTINUOUS, inner.outputs[:1], inner.code).encode()
        for seed in (i, 10**12 + i):
            jobs.append(Job(len(jobs), env_id, bc.program_hash(data), data, seed, (0,)))
    rust, python = Simulator(vm="rust"), Simulator(vm="python")
    try:
        for job in jobs:
            a, b = rust.run(job), python.run(job)
            assert a.error is None and b.error is None, (a, b)
            assert same(a.episode_return, b.episode_return), (job, a, b)
            assert (a.steps, a.descriptor) == (b.steps, b.descriptor), (job, a, b)
    finally:
        rust.close()
        python.close()
