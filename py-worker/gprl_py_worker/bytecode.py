"""Decoding and validation of gprl's policy bytecode (format in ``docs/bytecode.md``).

This mirrors ``worker/src/bytecode/validate.rs`` check for check and in the same order, so that the same bytes
give the same error kind (the snake_case names of ``BytecodeError::kind`` in Rust and of the shared vectors in
``proto/testdata/``) in both workers. :func:`decode` never raises anything but :class:`BytecodeError` for any
input, and the objects it returns only hold register and input indices that are in range and finite constants,
which is what lets :mod:`gprl_py_worker.vm` compile them without further checks.
"""

from __future__ import annotations

import hashlib
import math
import struct
from collections.abc import Sequence
from dataclasses import dataclass, field

#: First four bytes of every program.
MAGIC = b"GPBC"
#: The format version this worker reads.
FORMAT_VERSION = 1
#: The default instruction limit (``Limits::DEFAULT_MAX_INSTRUCTIONS``).
DEFAULT_MAX_INSTRUCTIONS = 4096
#: The default input limit (``Limits::DEFAULT_MAX_INPUTS``).
DEFAULT_MAX_INPUTS = 1024

# Action kinds (the byte at offset 8).
#: One value per action dimension, cast to float32 and clipped to the bounds.
CONTINUOUS = 0
#: One output: action 1 when it is > 0, else 0.
DISCRETE_2 = 1
#: One output per action: the first largest wins, NaN never does.
DISCRETE_N = 2
#: The names used in documents and errors, by action kind byte.
ACTION_KIND_NAMES = {CONTINUOUS: "continuous", DISCRETE_2: "discrete-2", DISCRETE_N: "discrete-n"}

# Opcodes (``worker/src/bytecode/mod.rs``, module ``opcode``).
LOAD_INPUT = 0x01
LOAD_CONST = 0x02
MOV = 0x03
ADD = 0x10
SUB = 0x11
MUL = 0x12
DIV = 0x13
MIN = 0x14
MAX = 0x15
GT = 0x16
LT = 0x17
NEG = 0x20
ABS = 0x21
EXP = 0x22
LOG = 0x23
SIN = 0x24
COS = 0x25
TANH = 0x26
SELECT = 0x30
SKIP_UNLESS_GT = 0x40
SKIP_UNLESS_LT = 0x41

#: Unary opcodes and their mnemonics.
UNARY = {NEG: "neg", ABS: "abs", EXP: "exp", LOG: "log", SIN: "sin", COS: "cos", TANH: "tanh"}
#: Binary opcodes and their mnemonics.
BINARY = {ADD: "add", SUB: "sub", MUL: "mul", DIV: "div", MIN: "min", MAX: "max", GT: "gt", LT: "lt"}
#: Skip opcodes and their comparison.
SKIPS = {SKIP_UNLESS_GT: "gt", SKIP_UNLESS_LT: "lt"}

#: Operand bytes after the opcode, by opcode.
OPERAND_BYTES = {LOAD_INPUT: 3, LOAD_CONST: 9, MOV: 2, SELECT: 4, SKIP_UNLESS_GT: 2, SKIP_UNLESS_LT: 2}
OPERAND_BYTES.update({op: 2 for op in UNARY})
OPERAND_BYTES.update({op: 3 for op in BINARY})

#: The stable error kinds, shared with the Rust worker and the test vectors.
ERROR_KINDS = (
    "bad_magic",
    "unsupported_version",
    "truncated",
    "trailing_bytes",
    "unknown_opcode",
    "unknown_action_kind",
    "too_many_inputs",
    "no_registers",
    "no_outputs",
    "too_many_outputs",
    "discrete2_output_count",
    "output_register_out_of_range",
    "too_many_instructions",
    "register_out_of_range",
    "input_out_of_range",
    "non_finite_constant",
    "input_count_mismatch",
    "output_count_mismatch",
    "action_kind_mismatch",
)


class BytecodeError(ValueError):
    """Bytes that are not a valid program, or a program that does not fit an environment."""

    def __init__(self, kind: str, message: str) -> None:
        super().__init__(message)
        #: One of :data:`ERROR_KINDS`.
        self.kind = kind
        #: The human-readable description (the same wording as the Rust worker's).
        self.message = message

    def __str__(self) -> str:
        return f"{self.kind}: {self.message}"


@dataclass(frozen=True)
class Limits:
    """Bounds enforced on every program, whatever its bytes say."""

    #: Most instructions a program may have.
    max_instructions: int = DEFAULT_MAX_INSTRUCTIONS
    #: Most inputs (observation dimensions) a program may declare.
    max_inputs: int = DEFAULT_MAX_INPUTS


#: The limits every worker applies unless told otherwise.
DEFAULT_LIMITS = Limits()


@dataclass(frozen=True)
class Instr:
    """One decoded instruction; unused operands are 0.

    ``op`` is the wire opcode; ``dst``, ``a``, ``b`` and ``cond`` are register indices (``a``/``b`` are the
    compared registers of a skip), ``input`` the observation index of a ``LOAD_INPUT`` and ``value`` the
    constant of a ``LOAD_CONST``.
    """

    #: The wire opcode.
    op: int
    #: Destination register (unused by skips).
    dst: int = 0
    #: First operand register.
    a: int = 0
    #: Second operand register.
    b: int = 0
    #: Condition register of a ``SELECT``.
    cond: int = 0
    #: Observation index of a ``LOAD_INPUT``.
    input: int = 0
    #: The constant of a ``LOAD_CONST`` (finite).
    value: float = 0.0


@dataclass(frozen=True)
class Program:
    """A decoded, validated policy program."""

    #: Number of inputs (observation dimensions) the program reads.
    n_inputs: int
    #: Number of registers; all are 0.0 at the start of every call.
    n_regs: int
    #: How the outputs become an action (:data:`CONTINUOUS`, :data:`DISCRETE_2` or :data:`DISCRETE_N`).
    action: int
    #: The registers read, in order, as the outputs after the last instruction.
    outputs: tuple[int, ...]
    #: The instructions, executed in order.
    code: tuple[Instr, ...] = field(default_factory=tuple)

    def encode(self) -> bytes:
        """The wire bytes of this program (the inverse of :func:`decode`, like Rust's ``Program::encode``)."""
        out = bytearray(MAGIC)
        out.append(FORMAT_VERSION)
        out += struct.pack("<HBBB", self.n_inputs, self.n_regs, self.action, len(self.outputs))
        out += bytes(self.outputs)
        out += struct.pack("<I", len(self.code))
        for ins in self.code:
            out.append(ins.op)
            if ins.op == LOAD_INPUT:
                out += struct.pack("<BH", ins.dst, ins.input)
            elif ins.op == LOAD_CONST:
                out += struct.pack("<Bd", ins.dst, ins.value)
            elif ins.op == MOV or ins.op in UNARY:
                out += bytes((ins.dst, ins.a))
            elif ins.op in BINARY:
                out += bytes((ins.dst, ins.a, ins.b))
            elif ins.op == SELECT:
                out += bytes((ins.dst, ins.cond, ins.a, ins.b))
            else:
                out += bytes((ins.a, ins.b))
        return bytes(out)


def program_hash(data: bytes) -> str:
    """Hex SHA-256 of wire bytes: the name under which coordinators and workers know a program."""
    return hashlib.sha256(data).hexdigest()


def _truncated(offset: int, what: str, needed: int, available: int) -> BytecodeError:
    return BytecodeError(
        "truncated", f"bytecode truncated at byte {offset} reading {what}: {needed} bytes needed, {available} left"
    )



_ESCAPES = {0x09: "\\t", 0x0D: "\\r", 0x0A: "\\n", 0x27: "\\'", 0x22: '\\"', 0x5C: "\\\\"}


def _magic_text(found: bytes) -> str:
    """The bytes found instead of the magic as the Rust worker writes them: ``0x45 0x4c 0x46 0x7f (b"ELF\\x7f")``."""
    hexes = " ".join(f"0x{b:02x}" for b in found)
    escaped = "".join(_ESCAPES.get(b) or (chr(b) if 0x20 <= b < 0x7F else f"\\x{b:02x}") for b in found)
    return f'{hexes} (b"{escaped}")'

def decode(data: bytes, limits: Limits = DEFAULT_LIMITS) -> Program:
    """Reads and validates wire bytes; the first problem found, front to back, raises :class:`BytecodeError`.

    The order of the checks is that of ``validate::decode`` in Rust: header fields in wire order, each checked as
    soon as it is read, then the instructions one by one (operands checked in wire order), then trailing bytes.
    """
    data = bytes(data)
    n = len(data)
    pos = 0

    def header(size: int, what: str) -> bytes:
        nonlocal pos
        if n - pos < size:
            raise _truncated(pos, what, size, n - pos)
        chunk = data[pos : pos + size]
        pos += size
        return chunk

    magic = header(4, "magic")
    if magic != MAGIC:
        raise BytecodeError("bad_magic", f'bad magic {_magic_text(magic)} at byte 0, expected b"GPBC"')
    version = header(1, "version")[0]
    if version != FORMAT_VERSION:
        raise BytecodeError(
            "unsupported_version",
            f"unsupported bytecode version {version} at byte 4, this worker reads version {FORMAT_VERSION}",
        )
    (n_inputs,) = struct.unpack("<H", header(2, "n_inputs"))
    _check_n_inputs(n_inputs, limits)
    n_regs = header(1, "n_regs")[0]
    _check_n_regs(n_regs)
    action = header(1, "action kind")[0]
    if action not in ACTION_KIND_NAMES:
        raise BytecodeError(
            "unknown_action_kind",
            f"unknown action kind {action} at byte 8, expected 0 (continuous), 1 (discrete-2) or 2 (discrete-n)",
        )
    n_outputs = header(1, "n_outputs")[0]
    _check_output_count(action, n_outputs)
    outputs = tuple(header(n_outputs, "output registers"))
    _check_output_regs(outputs, n_regs)
    (n_instr,) = struct.unpack("<I", header(4, "n_instr"))
    _check_instr_count(n_instr, limits)
    code = []
    for index in range(n_instr):
        offset = pos
        if n - pos < 1:
            raise _truncated_instr(index, pos, "opcode", 1, n - pos)
        op = data[pos]
        pos += 1
        size = OPERAND_BYTES.get(op)
        if size is None:
            raise BytecodeError("unknown_opcode", f"unknown opcode 0x{op:02x} for instruction {index} at byte {offset}")
        if n - pos < size:
            raise _truncated_instr(index, pos, "operands", size, n - pos)
        o = data[pos : pos + size]
        pos += size
        if op == LOAD_INPUT:
            ins = Instr(op, dst=o[0], input=o[1] | (o[2] << 8))
        elif op == LOAD_CONST:
            ins = Instr(op, dst=o[0], value=struct.unpack("<d", o[1:9])[0])
        elif op == MOV or op in UNARY:
            ins = Instr(op, dst=o[0], a=o[1])
        elif op in BINARY:
            ins = Instr(op, dst=o[0], a=o[1], b=o[2])
        elif op == SELECT:
            ins = Instr(op, dst=o[0], cond=o[1], a=o[2], b=o[3])
        else:
            ins = Instr(op, a=o[0], b=o[1])
        _check_instr(index, ins, n_regs, n_inputs)
        code.append(ins)
    if pos != n:
        raise BytecodeError("trailing_bytes", f"{n - pos} trailing bytes after the last instruction, from byte {pos}")
    return Program(n_inputs, n_regs, action, outputs, tuple(code))


def validate(program: Program, limits: Limits = DEFAULT_LIMITS) -> None:
    """Checks a program built in memory against the rules :func:`decode` enforces, in the same order."""
    _check_n_inputs(program.n_inputs, limits)
    _check_n_regs(program.n_regs)
    if program.action not in ACTION_KIND_NAMES:
        raise BytecodeError("unknown_action_kind", f"unknown action kind {program.action}")
    if len(program.outputs) > 255:
        raise BytecodeError(
            "too_many_outputs", f"program has {len(program.outputs)} outputs, more than the 255 the format holds"
        )
    _check_output_count(program.action, len(program.outputs))
    _check_output_regs(program.outputs, program.n_regs)
    _check_instr_count(len(program.code), limits)
    for index, ins in enumerate(program.code):
        _check_instr(index, ins, program.n_regs, program.n_inputs)


def _truncated_instr(index: int, offset: int, what: str, needed: int, available: int) -> BytecodeError:
    return BytecodeError(
        "truncated",
        f"bytecode truncated at byte {offset} reading the {what} of instruction {index}: {needed} bytes needed, "
        f"{available} left",
    )


def _check_n_inputs(n_inputs: int, limits: Limits) -> None:
    if n_inputs > limits.max_inputs:
        raise BytecodeError(
            "too_many_inputs", f"program declares {n_inputs} inputs, more than the limit of {limits.max_inputs}"
        )


def _check_n_regs(n_regs: int) -> None:
    if n_regs == 0:
        raise BytecodeError("no_registers", "program declares 0 registers; at least 1 is needed")


def _check_output_count(action: int, n_outputs: int) -> None:
    if n_outputs == 0:
        raise BytecodeError("no_outputs", "program has no outputs")
    if action == DISCRETE_2 and n_outputs != 1:
        raise BytecodeError("discrete2_output_count", f"discrete-2 program has {n_outputs} outputs, expected exactly 1")


def _check_output_regs(outputs: Sequence[int], n_regs: int) -> None:
    for position, reg in enumerate(outputs):
        if reg >= n_regs:
            raise BytecodeError(
                "output_register_out_of_range",
                f"output {position} reads register r{reg}, but the program has {n_regs} registers",
            )


def _check_instr_count(count: int, limits: Limits) -> None:
    if count > limits.max_instructions:
        raise BytecodeError(
            "too_many_instructions",
            f"program has {count} instructions, more than the limit of {limits.max_instructions}",
        )


def _check_instr(index: int, ins: Instr, n_regs: int, n_inputs: int) -> None:
    def reg(operand: str, r: int) -> None:
        if r >= n_regs:
            raise BytecodeError(
                "register_out_of_range",
                f"instruction {index}: operand {operand} names register r{r}, but the program has {n_regs} registers",
            )

    op = ins.op
    if op == LOAD_INPUT:
        reg("dst", ins.dst)
        if ins.input >= n_inputs:
            raise BytecodeError(
                "input_out_of_range",
                f"instruction {index}: reads input {ins.input}, but the program has {n_inputs} inputs",
            )
    elif op == LOAD_CONST:
        reg("dst", ins.dst)
        if not math.isfinite(ins.value):
            bits = struct.unpack("<Q", struct.pack("<d", ins.value))[0]
            raise BytecodeError(
                "non_finite_constant", f"instruction {index}: constant is not finite (bits 0x{bits:016x})"
            )
    elif op == MOV or op in UNARY:
        reg("dst", ins.dst)
        reg("a", ins.a)
    elif op in BINARY:
        reg("dst", ins.dst)
        reg("a", ins.a)
        reg("b", ins.b)
    elif op == SELECT:
        reg("dst", ins.dst)
        reg("cond", ins.cond)
        reg("a", ins.a)
        reg("b", ins.b)
    elif op in SKIPS:
        reg("a", ins.a)
        reg("b", ins.b)
    else:
        raise BytecodeError("unknown_opcode", f"unknown opcode 0x{op:02x} for instruction {index}")


@dataclass(frozen=True)
class SpaceShape:
    """What :func:`check_env_fit` needs of an environment: its name, observation size and action space."""

    #: The environment, for messages: ``id (implementation version)``.
    env: str
    #: Number of observation dimensions.
    obs_dim: int
    #: Number of discrete actions, or 0 for a box.
    discrete_n: int
    #: Number of box dimensions (0 for a discrete space).
    box_dim: int


def check_env_fit(program: Program, shape: SpaceShape) -> None:
    """Checks that a valid program fits an environment, as ``validate::check_env_fit`` does in Rust."""
    if program.n_inputs != shape.obs_dim:
        raise BytecodeError(
            "input_count_mismatch",
            f"program has {program.n_inputs} inputs, but environment {shape.env} has {shape.obs_dim} observation "
            "dimensions",
        )
    kind = ACTION_KIND_NAMES[program.action]
    if shape.discrete_n == 0 and program.action == CONTINUOUS:
        expected = shape.box_dim
    elif shape.discrete_n == 2 and program.action == DISCRETE_2:
        expected = 1
    elif shape.discrete_n > 0 and program.action == DISCRETE_N:
        expected = shape.discrete_n
    else:
        if shape.discrete_n == 0:
            space = f"a {shape.box_dim}-dimensional box"
        else:
            space = f"discrete with {shape.discrete_n} actions"
        raise BytecodeError(
            "action_kind_mismatch",
            f"{kind} program cannot drive environment {shape.env}, whose action space is {space}",
        )
    if len(program.outputs) != expected:
        raise BytecodeError(
            "output_count_mismatch",
            f"{kind} program has {len(program.outputs)} outputs, but environment {shape.env} needs {expected}",
        )
