"""A policy's program as sympy expressions: the bytecode executed on symbols instead of numbers.

Each register holds an expression; the VM's semantics (docs/bytecode.md, as ``gprl_py_worker.vm.interpret``
reads them) become sympy's: the protected operators and comparisons are ``Piecewise``, and a skip (linear GP's
``if``) makes the instruction it guards a ``Piecewise`` between the new value and the old. Registers start at 0,
as every VM call does.
"""

from __future__ import annotations

from collections.abc import Sequence

import sympy as sp
from gprl_py_worker import bytecode as bc
from gprl_py_worker import vm

# The protected operators' thresholds and fallbacks, the Python VM's own (one definition of the semantics).
_DIV_EPS = sp.Float(vm._DIV_EPS)
_EXP_LIMIT = sp.Float(vm._EXP_LIMIT)
_LOG_EPS = sp.Float(vm._LOG_EPS)
_DIV_PROTECTED = sp.Float(vm._DIV_PROTECTED)
_EXP_PROTECTED = sp.Float(vm._EXP_PROTECTED)
_LOG_PROTECTED = sp.Float(vm._LOG_PROTECTED)
_ONE = sp.Float(1.0)
_ZERO = sp.Float(0.0)


def _unary(op: int, a: sp.Expr) -> sp.Expr:
    if op == bc.NEG:
        return -a
    if op == bc.ABS:
        return sp.Abs(a)
    if op == bc.EXP:
        return sp.Piecewise((sp.exp(a), sp.Abs(a) < _EXP_LIMIT), (_EXP_PROTECTED, True))
    if op == bc.LOG:
        return sp.Piecewise((sp.log(sp.Abs(a)), sp.Abs(a) > _LOG_EPS), (_LOG_PROTECTED, True))
    if op == bc.SIN:
        return sp.sin(a)
    if op == bc.COS:
        return sp.cos(a)
    if op == bc.TANH:
        return sp.tanh(a)
    raise ValueError(f"unknown unary opcode 0x{op:02x}")


def _binary(op: int, a: sp.Expr, b: sp.Expr) -> sp.Expr:
    if op == bc.ADD:
        return a + b
    if op == bc.SUB:
        return a - b
    if op == bc.MUL:
        return a * b
    if op == bc.DIV:
        return sp.Piecewise((a / b, sp.Abs(b) > _DIV_EPS), (_DIV_PROTECTED, True))
    if op == bc.MIN:
        return sp.Piecewise((a, a < b), (b, True))
    if op == bc.MAX:
        return sp.Piecewise((a, a > b), (b, True))
    if op == bc.GT:
        return sp.Piecewise((_ONE, a > b), (_ZERO, True))
    if op == bc.LT:
        return sp.Piecewise((_ONE, a < b), (_ZERO, True))
    raise ValueError(f"unknown binary opcode 0x{op:02x}")


def expressions(program_bytes: bytes, names: Sequence[str]) -> list[sp.Expr]:
    """One expression per output of the program in ``program_bytes``, over symbols ``names`` (one per input)."""
    program = bc.decode(program_bytes)
    x = [sp.Symbol(n, real=True) for n in names[: program.n_inputs]]
    regs: list[sp.Expr] = [_ZERO] * program.n_regs
    # The condition under which the next instruction runs (None: it runs), from the skips before it.
    guard = None
    for ins in program.code:
        op = ins.op
        if op in bc.SKIPS:
            a, b = regs[ins.a], regs[ins.b]
            holds = (a > b) if op == bc.SKIP_UNLESS_GT else (a < b)
            # A skip that is itself skipped does nothing: the next instruction runs unless this skip runs and
            # its comparison fails.
            guard = holds if guard is None else sp.Or(sp.Not(guard), holds)
            continue
        if op == bc.LOAD_INPUT:
            value = x[ins.input]
        elif op == bc.LOAD_CONST:
            value = sp.Float(ins.value)
        elif op == bc.MOV:
            value = regs[ins.a]
        elif op in bc.UNARY:
            value = _unary(op, regs[ins.a])
        elif op in bc.BINARY:
            value = _binary(op, regs[ins.a], regs[ins.b])
        elif op == bc.SELECT:
            value = sp.Piecewise((regs[ins.a], regs[ins.cond] > 0), (regs[ins.b], True))
        else:
            raise ValueError(f"unknown opcode 0x{op:02x}")
        regs[ins.dst] = value if guard is None else sp.Piecewise((value, guard), (regs[ins.dst], True))
        guard = None
    return [regs[r] for r in program.outputs]
