"""Small programs used across the tests."""

from __future__ import annotations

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
