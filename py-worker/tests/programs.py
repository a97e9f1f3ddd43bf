"""Small programs used across the tests."""

from __future__ import annotations

import math
import random
import struct

from gprl_py_worker import bytecode as bc
from gprl_py_worker.bytecode import Instr, Program


def cartpole_balancer() -> Program:
    """Discrete-2 on CartPole: push right when ``theta + theta_dot`` > 0 (balances for hundreds of steps)."""
    code = (
        Instr(bc.LOAD_INPUT, dst=0, input=2),
        Instr(bc.LOAD_INPUT, dst=1, input=3),
        Instr(bc.ADD, dst=0, a=0, b=1),
    )
    return Program(4, 2, bc.DISCRETE_2, (0,), code)


def constant(n_inputs: int, kind: int, values: list[float], n_regs: int = 4) -> Program:
    """Outputs the given constants."""
    code = tuple(Instr(bc.LOAD_CONST, dst=i, value=v) for i, v in enumerate(values))
    return Program(n_inputs, max(n_regs, len(values)), kind, tuple(range(len(values))), code)


def hopper_linear() -> Program:
    """Continuous with 3 outputs on Hopper: a fixed linear-ish feedback with protected ops (never NaN-free by
    luck: it exercises div, sin and select on real observations)."""
    code = (
        Instr(bc.LOAD_INPUT, dst=0, input=2),
        Instr(bc.LOAD_INPUT, dst=1, input=8),
        Instr(bc.LOAD_CONST, dst=2, value=-0.7),
        Instr(bc.MUL, dst=3, a=0, b=2),
        Instr(bc.DIV, dst=4, a=1, b=0),
        Instr(bc.SIN, dst=4, a=4),
        Instr(bc.LOAD_INPUT, dst=5, input=3),
        Instr(bc.SELECT, dst=5, cond=5, a=2, b=4),
        Instr(bc.SKIP_UNLESS_GT, a=0, b=2),
        Instr(bc.NEG, dst=3, a=3),
    )
    return Program(11, 6, bc.CONTINUOUS, (3, 4, 5), code)


#: Every opcode, for random programs.
OPS = [bc.LOAD_INPUT, bc.LOAD_CONST, bc.MOV, bc.SELECT, *bc.UNARY, *bc.BINARY, *bc.SKIPS]
SPECIALS = [0.0, -0.0, 1e-4, -1e-4, 1e-5, 32.0, -32.0, math.inf, -math.inf, math.nan, 5e-324, 1.7976931348623157e308]


def bits(x: float) -> int:
    """The float's 64 bits."""
    return struct.unpack("<Q", struct.pack("<d", x))[0]


def same(a: float, b: float) -> bool:
    """Bit for bit the same, or both NaN (of any sign: the VMs differ there, see ``vm.rust_policy``)."""
    return (math.isnan(a) and math.isnan(b)) or bits(a) == bits(b)


def random_program(rng: random.Random, n_inputs: int, n_regs: int, length: int) -> Program:
    """A valid continuous-action program of ``length`` instructions of every kind, constants often at the
    protected operations' edges."""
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
