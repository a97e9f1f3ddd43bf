"""The bytecode VM: a validated :class:`~gprl_py_worker.bytecode.Program` as a fast Python function.

:func:`compile_program` turns a program into a plain Python function ``f(inputs) -> list[float]`` once per
policy, so each environment step costs one call with registers held in local variables, the protected
operations written inline and the instructions that cannot reach an output (introns) dropped. The function is
built from :mod:`ast` nodes that this module writes itself: register and input indices (checked in range by
validation), float constants (checked finite) and a fixed set of operators. Nothing that came over the wire is
parsed or evaluated as source text.

:func:`interpret` is the reference: a direct, instruction-by-instruction reading of the semantics in
``docs/bytecode.md`` (the Rust VM's), used by the tests to check the compiler on random programs.

Semantics (bit-for-bit those of ``worker/src/bytecode/vm.rs``): all arithmetic is IEEE-754 binary64 as both
languages do it in hardware; ``div`` gives ``a / b`` if ``|b| > 1e-4`` else 10000; ``exp`` gives ``e**x`` if
``|x| < 32`` else 100000; ``log`` gives ``ln|x|`` if ``|x| > 1e-5`` else 10000; ``min``/``max``/``gt``/``lt``
and ``select`` are the comparisons written in ``bytecode.py`` (NaN compares false); a skip runs the next
instruction only when its comparison holds. ``sin``, ``cos``, ``tanh``, ``exp`` and ``log`` call the C
library's functions (CPython's :mod:`math` and Rust's ``f64`` methods both do), so they agree bit-for-bit on one
machine and within the libraries' ulp error across platforms; ``sin``/``cos`` of an infinity give NaN as C does
(CPython's :mod:`math` would raise instead).
"""

from __future__ import annotations

import ast
import math
import sys
import types
from collections.abc import Callable, Sequence

from . import bytecode as bc
from .bytecode import Instr, Program

#: A compiled policy: observation values (Python floats) in, output register values out.
PolicyFn = Callable[[Sequence[float]], list]

_DIV_EPS = 1e-4
_EXP_LIMIT = 32.0
_LOG_EPS = 1e-5
_DIV_PROTECTED = 10000.0
_EXP_PROTECTED = 100000.0
_LOG_PROTECTED = 10000.0


def _sin(x: float) -> float:
    # C's sin(±inf) is NaN (x - x gives the same default NaN as the libm's x / x); CPython would raise.
    return math.sin(x) if x - x == 0.0 else x - x


def _cos(x: float) -> float:
    return math.cos(x) if x - x == 0.0 else x - x


def protected_div(a: float, b: float) -> float:
    """``a / b`` if ``|b| > 1e-4``, else 10000 (also when ``b`` is NaN)."""
    return a / b if abs(b) > _DIV_EPS else _DIV_PROTECTED


def protected_exp(x: float) -> float:
    """``e**x`` if ``|x| < 32``, else 100000 (also for NaN)."""
    return math.exp(x) if abs(x) < _EXP_LIMIT else _EXP_PROTECTED


def protected_log(x: float) -> float:
    """``ln|x|`` if ``|x| > 1e-5``, else 10000 (also for NaN)."""
    return math.log(abs(x)) if abs(x) > _LOG_EPS else _LOG_PROTECTED


_UNARY_FNS: dict[int, Callable[[float], float]] = {
    bc.NEG: lambda x: -x,
    bc.ABS: abs,
    bc.EXP: protected_exp,
    bc.LOG: protected_log,
    bc.SIN: _sin,
    bc.COS: _cos,
    bc.TANH: math.tanh,
}

_BINARY_FNS: dict[int, Callable[[float, float], float]] = {
    bc.ADD: lambda a, b: a + b,
    bc.SUB: lambda a, b: a - b,
    bc.MUL: lambda a, b: a * b,
    bc.DIV: protected_div,
    bc.MIN: lambda a, b: a if a < b else b,
    bc.MAX: lambda a, b: a if a > b else b,
    bc.GT: lambda a, b: 1.0 if a > b else 0.0,
    bc.LT: lambda a, b: 1.0 if a < b else 0.0,
}


def interpret(program: Program, inputs: Sequence[float]) -> list[float]:
    """Runs ``program`` once on ``inputs`` instruction by instruction and returns its outputs (the reference)."""
    regs = [0.0] * program.n_regs
    skip = False
    for ins in program.code:
        if skip:
            # A skipped instruction is not executed, whatever it is (a skipped skip skips nothing).
            skip = False
            continue
        op = ins.op
        if op == bc.LOAD_INPUT:
            regs[ins.dst] = float(inputs[ins.input])
        elif op == bc.LOAD_CONST:
            regs[ins.dst] = ins.value
        elif op == bc.MOV:
            regs[ins.dst] = regs[ins.a]
        elif op in _UNARY_FNS:
            regs[ins.dst] = _UNARY_FNS[op](regs[ins.a])
        elif op in _BINARY_FNS:
            regs[ins.dst] = _BINARY_FNS[op](regs[ins.a], regs[ins.b])
        elif op == bc.SELECT:
            regs[ins.dst] = regs[ins.a] if regs[ins.cond] > 0.0 else regs[ins.b]
        elif op == bc.SKIP_UNLESS_GT:
            skip = not regs[ins.a] > regs[ins.b]
        elif op == bc.SKIP_UNLESS_LT:
            skip = not regs[ins.a] < regs[ins.b]
    return [regs[r] for r in program.outputs]


# ----------------------------------------------------------------------------------------------------------
# The compiler.


def _reads(ins: Instr) -> tuple[int, ...]:
    """Registers an instruction reads."""
    op = ins.op
    if op in (bc.LOAD_INPUT, bc.LOAD_CONST):
        return ()
    if op == bc.MOV or op in bc.UNARY:
        return (ins.a,)
    if op == bc.SELECT:
        return (ins.cond, ins.a, ins.b)
    return (ins.a, ins.b)


class _Unit:
    """A non-skip instruction and the chain of skips right before it that decide whether it runs."""

    __slots__ = ("guards", "ins")

    def __init__(self, guards: list[Instr], ins: Instr) -> None:
        self.guards = guards
        self.ins = ins


def _units(code: Sequence[Instr]) -> list[_Unit]:
    """Groups instructions into units; skips that guard nothing (at the end) are dropped, being no-ops."""
    units = []
    guards: list[Instr] = []
    for ins in code:
        if ins.op in bc.SKIPS:
            guards.append(ins)
        else:
            units.append(_Unit(guards, ins))
            guards = []
    return units


def effective_units(program: Program) -> tuple[list[_Unit], set[int]]:
    """The units that can influence an output, in order, and the registers read before being written.

    A backward liveness pass: a unit is effective when it writes a live register. An unconditional write kills
    the register; a guarded one may not happen, so the old value stays live too, and the guards' operands become
    live. Registers live at the start are the ones the compiled function must set to 0.0.
    """
    live = set(program.outputs)
    kept = []
    for unit in reversed(_units(program.code)):
        ins = unit.ins
        if ins.dst not in live:
            continue
        kept.append(unit)
        if not unit.guards:
            live.discard(ins.dst)
        for g in unit.guards:
            live.update((g.a, g.b))
        live.update(_reads(ins))
    kept.reverse()
    return kept, live


#: The source position every node gets, given at construction: ``ast.fix_missing_locations`` walking the tree
#: afterwards took two thirds of a compilation, and a simulation process compiles every new policy it meets.
_AT = {"lineno": 1, "col_offset": 0, "end_lineno": 1, "end_col_offset": 0}

# Nodes that carry no value of their own are built once and shared by every tree: `compile` only reads the tree,
# so one node may stand in many places, and building them was half the cost of a compilation.
_LOAD, _STORE = ast.Load(), ast.Store()
_OPS = {name: getattr(ast, name)() for name in ("Add", "Sub", "Mult", "Div", "Gt", "Lt", "USub", "Or", "Not")}
_X = ast.Name(**_AT, id="x", ctx=_LOAD)
_RUN_LOAD = ast.Name(**_AT, id="_run", ctx=_LOAD)
_RUN_STORE = ast.Name(**_AT, id="_run", ctx=_STORE)
_LOADS: list[ast.Name] = []
_STORES: list[ast.Name] = []
_INPUTS: dict[int, ast.Subscript] = {}
_ARGS = ast.arguments(
    posonlyargs=[], args=[ast.arg(**_AT, arg="x")], vararg=None, kwonlyargs=[], kw_defaults=[], kwarg=None, defaults=[]
)


def _reg(r: int, store: bool = False) -> ast.Name:
    """Register ``r`` as a local variable: read, or written when ``store``."""
    names = _STORES if store else _LOADS
    while len(names) <= r:
        names.append(ast.Name(**_AT, id=f"r{len(names)}", ctx=_STORE if store else _LOAD))
    return names[r]


def _const(v: float) -> ast.Constant:
    return ast.Constant(**_AT, value=float(v))


def _input(i: int) -> ast.Subscript:
    node = _INPUTS.get(i)
    if node is None:
        node = _INPUTS[i] = ast.Subscript(**_AT, value=_X, slice=ast.Constant(**_AT, value=i), ctx=_LOAD)
    return node


def _cmp(left: ast.expr, op: str, right: ast.expr) -> ast.Compare:
    return ast.Compare(**_AT, left=left, ops=[_OPS[op]], comparators=[right])


def _ifexp(test: ast.expr, body: ast.expr, orelse: ast.expr) -> ast.IfExp:
    return ast.IfExp(**_AT, test=test, body=body, orelse=orelse)


def _abs_gt(x: ast.expr, eps: float) -> ast.expr:
    """``x > eps or x < -eps``: the same truth as ``|x| > eps`` (false for NaN) without a call."""
    return ast.BoolOp(**_AT, op=_OPS["Or"], values=[_cmp(x, "Gt", _const(eps)), _cmp(x, "Lt", _const(-eps))])


def _call(name: str, *args: ast.expr) -> ast.Call:
    return ast.Call(**_AT, func=_FUNCS[name], args=list(args), keywords=[])


def _binop(a: ast.expr, op: str, b: ast.expr) -> ast.BinOp:
    return ast.BinOp(**_AT, left=a, op=_OPS[op], right=b)


def _expr(ins: Instr) -> ast.expr:
    """The value an instruction assigns, as an expression over register locals and the input list ``x``."""
    op = ins.op
    a = _reg(ins.a)
    b = _reg(ins.b)
    if op == bc.LOAD_INPUT:
        return _input(ins.input)
    if op == bc.LOAD_CONST:
        return _const(ins.value)
    if op == bc.MOV:
        return a
    if op == bc.NEG:
        return ast.UnaryOp(**_AT, op=_OPS["USub"], operand=a)
    if op == bc.ABS:
        return _call("abs", a)
    if op == bc.EXP:
        # -32 < x < 32 is |x| < 32, false for NaN.
        test = ast.Compare(
            **_AT, left=_const(-_EXP_LIMIT), ops=[_OPS["Lt"], _OPS["Lt"]], comparators=[a, _const(_EXP_LIMIT)]
        )
        return _ifexp(test, _call("exp", a), _const(_EXP_PROTECTED))
    if op == bc.LOG:
        # ln|x|: the two signs written apart so no call to abs is needed.
        neg = _ifexp(
            _cmp(a, "Lt", _const(-_LOG_EPS)),
            _call("log", ast.UnaryOp(**_AT, op=_OPS["USub"], operand=a)),
            _const(_LOG_PROTECTED),
        )
        return _ifexp(_cmp(a, "Gt", _const(_LOG_EPS)), _call("log", a), neg)
    if op == bc.SIN:
        return _call("sin", a)
    if op == bc.COS:
        return _call("cos", a)
    if op == bc.TANH:
        return _call("tanh", a)
    if op == bc.ADD:
        return _binop(a, "Add", b)
    if op == bc.SUB:
        return _binop(a, "Sub", b)
    if op == bc.MUL:
        return _binop(a, "Mult", b)
    if op == bc.DIV:
        return _ifexp(_abs_gt(b, _DIV_EPS), _binop(a, "Div", b), _const(_DIV_PROTECTED))
    if op == bc.MIN:
        return _ifexp(_cmp(a, "Lt", b), a, b)
    if op == bc.MAX:
        return _ifexp(_cmp(a, "Gt", b), a, b)
    if op == bc.GT:
        return _ifexp(_cmp(a, "Gt", b), _const(1.0), _const(0.0))
    if op == bc.LT:
        return _ifexp(_cmp(a, "Lt", b), _const(1.0), _const(0.0))
    if op == bc.SELECT:
        return _ifexp(_cmp(_reg(ins.cond), "Gt", _const(0.0)), a, b)
    raise bc.BytecodeError("unknown_opcode", f"unknown opcode 0x{op:02x}")


def _guard_test(g: Instr) -> ast.Compare:
    return _cmp(_reg(g.a), "Gt" if g.op == bc.SKIP_UNLESS_GT else "Lt", _reg(g.b))


def _unit_stmts(unit: _Unit) -> list[ast.stmt]:
    assign = ast.Assign(**_AT, targets=[_reg(unit.ins.dst, store=True)], value=_expr(unit.ins))
    if not unit.guards:
        return [assign]
    if len(unit.guards) == 1:
        return [ast.If(**_AT, test=_guard_test(unit.guards[0]), body=[assign], orelse=[])]
    # A chain of skips: the first one that runs decides whether the next runs, and so on. With e_k "skip k
    # runs": e_1 = True, e_{k+1} = (not e_k) or cond_k, and the instruction runs when e_{n+1} holds.
    stmts: list[ast.stmt] = [ast.Assign(**_AT, targets=[_RUN_STORE], value=_guard_test(unit.guards[0]))]
    for g in unit.guards[1:]:
        ran = ast.UnaryOp(**_AT, op=_OPS["Not"], operand=_RUN_LOAD)
        value = ast.BoolOp(**_AT, op=_OPS["Or"], values=[ran, _guard_test(g)])
        stmts.append(ast.Assign(**_AT, targets=[_RUN_STORE], value=value))
    stmts.append(ast.If(**_AT, test=_RUN_LOAD, body=[assign], orelse=[]))
    return stmts


_GLOBALS = {"exp": math.exp, "log": math.log, "sin": _sin, "cos": _cos, "tanh": math.tanh, "abs": abs}
#: The functions' names, one shared node each (see above).
_FUNCS = {name: ast.Name(**_AT, id=name, ctx=_LOAD) for name in _GLOBALS}


def compile_program(program: Program) -> PolicyFn:
    """Compiles a validated program into ``f(x) -> list`` of its outputs; ``x`` holds Python floats.

    ``program`` must come from :func:`~gprl_py_worker.bytecode.decode` (or have passed
    :func:`~gprl_py_worker.bytecode.validate`): the generated code indexes ``x`` and the registers without checks.
    """
    units, live_in = effective_units(program)
    body: list[ast.stmt] = []
    if live_in:
        # Registers read before any write start at 0.0, as every VM call does.
        targets = [_reg(r, store=True) for r in sorted(live_in)]
        body.append(ast.Assign(**_AT, targets=targets, value=_const(0.0)))
    for unit in units:
        body.extend(_unit_stmts(unit))
    body.append(ast.Return(**_AT, value=ast.List(**_AT, elts=[_reg(r) for r in program.outputs], ctx=_LOAD)))
    fn = ast.FunctionDef(
        **_AT,
        name="policy",
        args=_ARGS,
        body=body,
        decorator_list=[],
        returns=None,
        **({"type_params": []} if sys.version_info >= (3, 12) else {}),
    )
    module = ast.Module(body=[fn], type_ignores=[])
    module_code = compile(module, "<gprl-policy>", "exec")
    # The function's code object is the module's only code constant; binding it to the globals directly means
    # nothing is executed here at all.
    (fn_code,) = [c for c in module_code.co_consts if isinstance(c, types.CodeType)]
    return types.FunctionType(fn_code, dict(_GLOBALS), "policy")


# ----------------------------------------------------------------------------------------------------------
# The Rust VM, where the gprl package is installed.

try:
    from gprl._core import GprlError as _GprlError
    from gprl._core import StepVm as _StepVm

    _NO_RUST = ""
except Exception as err:  # noqa: BLE001 - whatever stops the import, the worker runs on compiled functions
    # This worker without the gprl package (its own wheel), or with one too old for it or broken: said by `rust`.
    _StepVm = None
    _NO_RUST = f"{type(err).__name__}: {err}"

#: Which VM runs the policies: ``auto`` (the Rust VM where the ``gprl`` package is installed, else compiled
#: functions), ``rust`` or ``python``.
VM_CHOICES = ("auto", "rust", "python")

#: Whether this process can run programs on the Rust VM.
RUST_VM = _StepVm is not None


def use_rust(choice: str) -> bool:
    """Whether ``choice`` (one of :data:`VM_CHOICES`) means the Rust VM in this process; a clear error for an
    unknown choice, or for ``rust`` where the ``gprl`` package is not installed."""
    if choice not in VM_CHOICES:
        raise ValueError(f"unknown VM {choice!r}: choose one of {', '.join(VM_CHOICES)}")
    if choice == "rust" and not RUST_VM:
        raise ValueError(
            f"the Rust VM needs the gprl package's core, which this Python cannot import ({_NO_RUST}): install the "
            "gprl package of this version, or use --vm python or auto"
        )
    return choice == "rust" or (choice == "auto" and RUST_VM)


def rust_policy(data: bytes, limits: bc.Limits = bc.DEFAULT_LIMITS) -> PolicyFn:
    """The program in ``data`` (already decoded and checked here) on the workers' Rust VM: ``f(x) -> list`` as
    :func:`compile_program` gives, prepared in microseconds instead of compiled, at about the same cost a step.
    ``x`` must be a list of floats (what ``episode.obs_converter`` gives), of which the first ``n_inputs`` are read.

    The outputs are those of the compiled function, bit for bit, except the sign of a NaN that adds or multiplies
    two NaNs of opposite signs. There the Rust VM is the native workers' and gives the same NaN every call, while
    CPython's gives one sign until its interpreter specialises the operation (the eighth call) and the other
    after it. No episode can tell them apart: comparisons and protected operations treat every NaN alike, and the
    action mapping turns a NaN output into 0.0 (a box) or compares it (discrete), so the environment never sees
    one (``action.py``).

    Every program a worker meets is run this way where it can be: a simulation process meets each new offspring,
    most get one or two episodes, and compiling one cost more than its episode's policy steps.
    """
    assert _StepVm is not None, "use_rust() said no Rust VM"
    try:
        return _StepVm(data, limits.max_instructions, limits.max_inputs).run
    except (_GprlError, TypeError, ValueError, OverflowError) as err:
        # Both decoders apply the same rules (proto/testdata's vectors): this is a disagreement, not a bad job,
        # and it fails the job like one rather than the process.
        raise bc.BytecodeError("rust_vm", f"the Rust VM refused a program the Python decoder accepted: {err}")
