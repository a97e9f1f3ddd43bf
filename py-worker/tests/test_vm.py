"""The compiler against the reference interpreter on random programs, skip chains and intron removal."""

from __future__ import annotations

import math
import random
import struct

from gprl_py_worker import bytecode as bc
from gprl_py_worker import vm
from gprl_py_worker.bytecode import Instr, Program

OPS = [bc.LOAD_INPUT, bc.LOAD_CONST, bc.MOV, bc.SELECT, *bc.UNARY, *bc.BINARY, *bc.SKIPS]
SPECIALS = [0.0, -0.0, 1e-4, -1e-4, 1e-5, 32.0, -32.0, math.inf, -math.inf, math.nan, 5e-324, 1.7976931348623157e308]


def bits(x: float) -> int:
    return struct.unpack("<Q", struct.pack("<d", x))[0]


def same(a: float, b: float) -> bool:
    return (math.isnan(a) and math.isnan(b)) or bits(a) == bits(b)


def random_program(rng: random.Random, n_inputs: int, n_regs: int, length: int) -> Program:
    code = []
    for _ in range(length):
        op = rng.choice(OPS)
        r = lambda: rng.randrange(n_regs)
        if op == bc.LOAD_INPUT:
            code.append(Instr(op, dst=r(), input=rng.randrange(n_inputs)))
        elif op == bc.LOAD_CONST:
            value = rng.choice([rng.uniform(-20, 20), rng.choice(SPECIALS[:7])])
            code.append(Instr(op, dst=r(), value=value))
        elif op == bc.SELECT:
            code.append(Instr(op, dst=r(), cond=r(), a=r(), b=r()))
        elif op in bc.SKIPS:
            code.append(Instr(op, a=r(), b=r()))
        else:
            code.append(Instr(op, dst=r(), a=r(), b=r() if op in bc.BINARY else 0))
    outputs = tuple(rng.randrange(n_regs) for _ in range(rng.randint(1, 3)))
    program = Program(n_inputs, n_regs, bc.CONTINUOUS, outputs, tuple(code))
    bc.validate(program)
    return program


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
