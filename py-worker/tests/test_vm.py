"""The compiler against the reference interpreter on random programs, skip chains and intron removal; the choice
between it and the Rust VM (which the gprl package's tests compare with both)."""

from __future__ import annotations

import math
import random

import pytest
from gprl_py_worker import bytecode as bc
from gprl_py_worker import pipe, vm
from gprl_py_worker.bytecode import Instr, Program
from gprl_py_worker.simulator import Simulator
from programs import SPECIALS, bits, random_program, same


def test_compiled_equals_interpreter_on_random_programs():
    rng = random.Random(20240605)
    for trial in range(400):
        program = random_program(rng, n_inputs=4, n_regs=rng.randint(1, 6), length=rng.randint(0, 40))
        decoded = bc.decode(program.encode())
        assert decoded == program
        fn = vm.compile_program(decoded)
        for _ in range(8):
            x = [rng.choice([rng.gauss(0, 3), rng.choice(SPECIALS)]) for _ in range(4)]
            got, want = fn(x), vm.interpret(decoded, x)
            assert len(got) == len(want)
            assert all(same(g, w) for g, w in zip(got, want)), (trial, program, x, got, want)


def test_skip_chains_follow_the_sequential_rule():
    # skip(a>b) skip(c>d) mov: a skipped skip is not executed, so the mov runs when the first test fails or the
    # second holds.
    code = (
        Instr(bc.LOAD_INPUT, dst=0, input=0),
        Instr(bc.LOAD_INPUT, dst=1, input=1),
        Instr(bc.LOAD_CONST, dst=3, value=7.0),
        Instr(bc.SKIP_UNLESS_GT, a=0, b=2),
        Instr(bc.SKIP_UNLESS_GT, a=1, b=2),
        Instr(bc.MOV, dst=2, a=3),
        Instr(bc.SKIP_UNLESS_LT, a=0, b=1),
    )
    program = Program(2, 4, bc.CONTINUOUS, (2,), code)
    fn = vm.compile_program(program)
    for x0 in (-1.0, 1.0):
        for x1 in (-1.0, 1.0):
            runs = (not x0 > 0.0) or (x1 > 0.0)
            assert fn([x0, x1]) == [7.0 if runs else 0.0] == vm.interpret(program, [x0, x1])


def test_introns_are_dropped_and_registers_start_at_zero():
    code = (
        Instr(bc.LOAD_INPUT, dst=1, input=0),
        Instr(bc.EXP, dst=2, a=1),  # never reaches the output
        Instr(bc.ADD, dst=0, a=0, b=1),  # reads r0 before any write: 0.0
    )
    program = Program(1, 3, bc.CONTINUOUS, (0,), code)
    kept, live_in = vm.effective_units(program)
    assert [u.ins.op for u in kept] == [bc.LOAD_INPUT, bc.ADD]
    assert live_in == {0}
    fn = vm.compile_program(program)
    assert fn([2.5]) == [2.5]
    assert fn([-1.0]) == [-1.0], "registers are zeroed on every call"


def test_protected_operations_at_their_edges():
    assert vm.protected_div(1.0, 1e-4) == 10000.0
    assert vm.protected_div(1.0, math.nextafter(1e-4, 1.0)) == 1.0 / math.nextafter(1e-4, 1.0)
    assert vm.protected_div(1.0, math.nan) == 10000.0
    assert vm.protected_exp(32.0) == 100000.0 and vm.protected_exp(-32.0) == 100000.0
    assert vm.protected_exp(math.nan) == 100000.0
    assert vm.protected_exp(31.5) == math.exp(31.5)
    assert vm.protected_log(1e-5) == 10000.0 and vm.protected_log(-2.0) == math.log(2.0)
    assert vm.protected_log(math.inf) == math.inf
    program = Program(1, 1, bc.CONTINUOUS, (0,), (Instr(bc.LOAD_INPUT, dst=0, input=0), Instr(bc.SIN, dst=0, a=0)))
    assert math.isnan(vm.compile_program(program)([math.inf])[0]), "sin(inf) is NaN, as in C"


def test_negative_zero_constants_survive_compilation():
    program = Program(0, 1, bc.CONTINUOUS, (0,), (Instr(bc.LOAD_CONST, dst=0, value=-0.0),))
    (out,) = vm.compile_program(program)([])
    assert bits(out) == bits(-0.0)


def test_vm_choice_is_checked(monkeypatch):
    with pytest.raises(ValueError, match="unknown VM 'fast': choose one of auto, rust, python"):
        vm.use_rust("fast")
    assert vm.use_rust("python") is False
    assert vm.use_rust("auto") is vm.RUST_VM
    # Without the gprl package, `rust` is refused with what to do, and `auto` means compiled functions.
    monkeypatch.setattr(vm, "RUST_VM", False)
    with pytest.raises(ValueError, match="the Rust VM needs the gprl package"):
        vm.use_rust("rust")
    assert vm.use_rust("auto") is False
    assert pipe.main(["--vm", "rust"]) == 2
    with pytest.raises(ValueError, match="the Rust VM needs the gprl package"):
        Simulator(vm="rust")
