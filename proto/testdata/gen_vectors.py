#!/usr/bin/env python3
"""Generates ``vm_vectors.json``, the shared test vectors of gprl's policy bytecode (``docs/bytecode.md``).

The encoder and the interpreter below are written from the specification alone, with Python floats and the
``math`` module, independently of the Rust VM: the Rust tests (``worker/tests/vectors.rs``) and the Python
worker check their VMs against this file bit for bit (NaN matches any NaN; cases marked ``ulp_tolerance: 1``
go through exp/log/sin/cos/tanh, whose libm results may differ by one ulp between platforms).

Run from the repository root: ``python3 proto/testdata/gen_vectors.py`` (rewrites the JSON next to this
script). The output is deterministic: random programs come from ``random.Random`` with a fixed seed.
"""

from __future__ import annotations

import json
import math
import random
import struct
from pathlib import Path

MAGIC = b"GPBC"
VERSION = 1
DEFAULT_MAX_INSTRUCTIONS = 4096
DEFAULT_MAX_INPUTS = 1024

CONTINUOUS, DISCRETE_2, DISCRETE_N = 0, 1, 2

# Opcode, then the operand layout: "r" is a register byte, "i" a u16 input index, "f" an f64 constant.
OPCODES = {
    "load_input": (0x01, "ri"),
    "load_const": (0x02, "rf"),
    "mov": (0x03, "rr"),
    "add": (0x10, "rrr"),
    "sub": (0x11, "rrr"),
    "mul": (0x12, "rrr"),
    "div": (0x13, "rrr"),
    "min": (0x14, "rrr"),
    "max": (0x15, "rrr"),
    "gt": (0x16, "rrr"),
    "lt": (0x17, "rrr"),
    "neg": (0x20, "rr"),
    "abs": (0x21, "rr"),
    "exp": (0x22, "rr"),
    "log": (0x23, "rr"),
    "sin": (0x24, "rr"),
    "cos": (0x25, "rr"),
    "tanh": (0x26, "rr"),
    "select": (0x30, "rrrr"),
    "skip_unless_gt": (0x40, "rr"),
    "skip_unless_lt": (0x41, "rr"),
}
BINARY = ["add", "sub", "mul", "div", "min", "max", "gt", "lt"]
EXACT_UNARY = ["neg", "abs"]
TRANSCENDENTAL = ["exp", "log", "sin", "cos", "tanh"]

NAN = float("nan")
INF = float("inf")
MAX = 1.7976931348623157e308
TINY = 5e-324  # the smallest subnormal


def bits(x: float) -> int:
    return struct.unpack("<Q", struct.pack("<d", x))[0]


def from_bits(b: int) -> float:
    return struct.unpack("<d", struct.pack("<Q", b))[0]


def encode_instr(ins: tuple) -> bytes:
    name, *operands = ins
    op, layout = OPCODES[name]
    assert len(layout) == len(operands), ins
    out = bytes([op])
    for kind, value in zip(layout, operands):
        if kind == "r":
            out += bytes([value])
        elif kind == "i":
            out += struct.pack("<H", value)
        else:
            out += struct.pack("<d", value)
    return out


def encode(n_inputs: int, n_regs: int, action: int, outputs: list[int], code: list[tuple]) -> bytes:
    head = MAGIC + bytes([VERSION]) + struct.pack("<H", n_inputs) + bytes([n_regs, action, len(outputs)])
    head += bytes(outputs) + struct.pack("<I", len(code))
    return head + b"".join(encode_instr(i) for i in code)


# --- Semantics, exactly as docs/bytecode.md states them. ---


def p_div(a: float, b: float) -> float:
    return a / b if abs(b) > 1e-4 else 10000.0


def p_exp(x: float) -> float:
    return math.exp(x) if abs(x) < 32.0 else 100000.0


def p_log(x: float) -> float:
    return math.log(abs(x)) if abs(x) > 1e-5 else 10000.0


def libm(f):
    # Python raises for sin/cos of an infinity where C's libm returns NaN.
    def g(x: float) -> float:
        return NAN if math.isinf(x) else f(x)

    return g


UNARY_FN = {
    "neg": lambda x: -x,
    "abs": abs,
    "exp": p_exp,
    "log": p_log,
    "sin": libm(math.sin),
    "cos": libm(math.cos),
    "tanh": math.tanh,
}
BINARY_FN = {
    "add": lambda a, b: a + b,
    "sub": lambda a, b: a - b,
    "mul": lambda a, b: a * b,
    "div": p_div,
    "min": lambda a, b: a if a < b else b,
    "max": lambda a, b: a if a > b else b,
    "gt": lambda a, b: 1.0 if a > b else 0.0,
    "lt": lambda a, b: 1.0 if a < b else 0.0,
}


def run(n_regs: int, outputs: list[int], code: list[tuple], inputs: list[float]) -> list[float]:
    r = [0.0] * n_regs
    pc = 0
    while pc < len(code):
        name, *o = code[pc]
        pc += 1
        if name == "load_input":
            r[o[0]] = inputs[o[1]]
        elif name == "load_const":
            r[o[0]] = o[1]
        elif name == "mov":
            r[o[0]] = r[o[1]]
        elif name in UNARY_FN:
            r[o[0]] = UNARY_FN[name](r[o[1]])
        elif name in BINARY_FN:
            r[o[0]] = BINARY_FN[name](r[o[1]], r[o[2]])
        elif name == "select":
            r[o[0]] = r[o[2]] if r[o[1]] > 0.0 else r[o[3]]
        elif name == "skip_unless_gt":
            if not r[o[0]] > r[o[1]]:
                pc += 1
        elif name == "skip_unless_lt":
            if not r[o[0]] < r[o[1]]:
                pc += 1
        else:
            raise ValueError(name)
    return [r[i] for i in outputs]


# --- Cases. ---


def num(x: float) -> dict:
    return {"bits": f"{bits(x):016x}", "value": repr(x)}


valid: list[dict] = []
invalid: list[dict] = []


def case(name: str, n_inputs: int, n_regs: int, outputs: list[int], code: list[tuple], inputs: list[float],
         action: int = CONTINUOUS, ulp: int | None = None) -> None:
    assert len(inputs) == n_inputs
    if ulp is None:
        ulp = 1 if any(ins[0] in TRANSCENDENTAL for ins in code) else 0
    out = run(n_regs, outputs, code, inputs)
    valid.append({
        "name": name,
        "program": encode(n_inputs, n_regs, action, outputs, code).hex(),
        "inputs": [num(x) for x in inputs],
        "outputs": [num(y) for y in out],
        "ulp_tolerance": ulp,
    })


def label(x: float) -> str:
    return repr(x).replace("-", "m").replace("+", "").replace(".", "_")


def unary(op: str, x: float) -> None:
    case(f"{op}({label(x)})", 1, 2, [1], [("load_input", 0, 0), (op, 1, 0)], [x])


def binary(op: str, a: float, b: float) -> None:
    code = [("load_input", 0, 0), ("load_input", 1, 1), (op, 2, 0, 1)]
    case(f"{op}({label(a)},{label(b)})", 2, 3, [2], code, [a, b])


SPECIALS = [0.0, -0.0, 1.5, -2.5, TINY, MAX, INF, -INF, NAN]

# Every binary op over every pair of special values, one program computing all eight at once.
all_binary = [("load_input", 0, 0), ("load_input", 1, 1)] + [(op, 2 + k, 0, 1) for k, op in enumerate(BINARY)]
for a in SPECIALS:
    for b in SPECIALS:
        case(f"all_binary({label(a)},{label(b)})", 2, 10, list(range(2, 10)), all_binary, [a, b])

# Every unary op over the special values: the exact ones, then the transcendental ones (1 ulp).
exact_unary = [("load_input", 0, 0)] + [(op, 1 + k, 0) for k, op in enumerate(EXACT_UNARY)]
trans_unary = [("load_input", 0, 0)] + [(op, 1 + k, 0) for k, op in enumerate(TRANSCENDENTAL)]
for x in SPECIALS + [1.0, -1.0, 0.5, math.pi, 1e-300, -1e300]:
    case(f"exact_unary({label(x)})", 1, 3, [1, 2], exact_unary, [x])
    case(f"transcendental({label(x)})", 1, 6, [1, 2, 3, 4, 5], trans_unary, [x])

# Protected division: divisors at, just above and just below 1e-4 (the double nearest it), zeros, NaN, inf.
E4 = 1e-4
for b in [E4, -E4, math.nextafter(E4, INF), math.nextafter(-E4, -INF), math.nextafter(E4, 0.0),
          math.nextafter(-E4, 0.0), 1e-5, 0.0, -0.0, TINY, NAN, INF, -INF, 3.0]:
    for a in [1.0, -3.0, 0.0, INF, NAN]:
        binary("div", a, b)
binary("div", MAX, 0.5)  # overflow to inf
binary("div", 1.0, MAX)  # underflow towards zero

# Protected exp: |x| < 32 is computed, the rest (NaN included) is 100000.
for x in [32.0, -32.0, math.nextafter(32.0, 0.0), math.nextafter(-32.0, 0.0), math.nextafter(32.0, INF),
          31.5, -31.5, 0.0, -0.0, 1.0, -1.0, 709.0, -745.0, 1e-300, NAN, INF, -INF]:
    unary("exp", x)

# Protected log: |x| > 1e-5 gives ln|x|, the rest (NaN included) is 10000.
E5 = 1e-5
for x in [0.0, -0.0, E5, -E5, math.nextafter(E5, INF), math.nextafter(-E5, -INF), math.nextafter(E5, 0.0),
          TINY, 1.0, -1.0, math.e, -100.0, 1e300, MAX, INF, -INF, NAN]:
    unary("log", x)

for op in ["sin", "cos", "tanh"]:
    for x in [0.0, -0.0, 1.0, -1.0, math.pi, 1e6, 20.0, -20.0, 1e-300, INF, -INF, NAN]:
        unary(op, x)

# Select: only cond > 0 picks a; zeros, negatives and NaN pick b.
select_code = [("load_input", 0, 0), ("load_const", 1, 10.0), ("load_const", 2, 20.0), ("select", 3, 0, 1, 2)]
for c in [1.0, TINY, INF, 0.0, -0.0, -1.0, -INF, NAN]:
    case(f"select(cond={label(c)})", 1, 4, [3], select_code, [c])

# min/max with NaN in either place and with signed zeros: NaN or equality picks the second operand.
for op in ["min", "max"]:
    for a, b in [(NAN, 1.0), (1.0, NAN), (NAN, NAN), (0.0, -0.0), (-0.0, 0.0), (2.0, 2.0), (-INF, INF)]:
        binary(op, a, b)
for op in ["gt", "lt"]:
    for a, b in [(NAN, 1.0), (1.0, NAN), (0.0, -0.0), (-0.0, 0.0), (1.0, 2.0), (2.0, 1.0), (INF, INF)]:
        binary(op, a, b)

# Skips: r1 = 5 only when the guard holds; r2 = 7 always.
for cmp in ["gt", "lt"]:
    skip = [("load_input", 0, 0), ("load_input", 1, 1), (f"skip_unless_{cmp}", 0, 1), ("load_const", 2, 5.0),
            ("load_const", 3, 7.0)]
    for a, b in [(1.0, 2.0), (2.0, 1.0), (1.0, 1.0), (NAN, 1.0), (1.0, NAN), (0.0, -0.0)]:
        case(f"skip_unless_{cmp}({label(a)},{label(b)})", 2, 4, [2, 3], skip, [a, b])
    # A skip as the last instruction skips nothing and ends the program normally.
    last = [("load_input", 0, 0), ("load_const", 1, 3.0), (f"skip_unless_{cmp}", 0, 1)]
    for a in [0.0, 5.0]:
        case(f"skip_unless_{cmp}_last(r0={label(a)})", 1, 2, [0, 1], last, [a])

# Consecutive skips: a skipped skip is just skipped; a skip that runs guards the one after it.
chain = [("load_input", 0, 0), ("load_input", 1, 1), ("load_const", 2, 0.0),
         ("skip_unless_gt", 0, 2),  # runs the next only if in0 > 0
         ("skip_unless_gt", 1, 2),  # runs the next only if in1 > 0
         ("load_const", 3, 1.0),
         ("load_const", 4, 2.0)]
for a, b in [(1.0, 1.0), (1.0, -1.0), (-1.0, 1.0), (-1.0, -1.0)]:
    case(f"skip_chain({label(a)},{label(b)})", 2, 5, [3, 4], chain, [a, b])
triple = [("load_input", 0, 0), ("skip_unless_lt", 0, 1), ("skip_unless_lt", 0, 1), ("skip_unless_lt", 0, 1),
          ("load_const", 1, 9.0)]
for a in [-1.0, 1.0]:
    case(f"skip_triple({label(a)})", 1, 2, [0, 1], triple, [a])

# Loads, moves, registers that start at zero, repeated outputs, other action kinds.
consts = [0.0, -0.0, TINY, MAX, -MAX, 0.1, -123456.789, 1e-300]
case("load_const_values", 0, len(consts), list(range(len(consts))),
     [("load_const", k, v) for k, v in enumerate(consts)], [])
case("mov_and_load_input", 3, 4, [0, 1, 2, 3],
     [("load_input", 0, 2), ("load_input", 1, 0), ("mov", 2, 1), ("mov", 1, 0)], [1.25, -7.0, 3.5])
case("registers_start_at_zero", 1, 4, [3, 2, 0], [("load_input", 0, 0)], [42.0])
case("empty_program", 2, 1, [0], [], [1.0, 2.0])
case("repeated_outputs", 1, 2, [1, 1, 0], [("load_input", 1, 0), ("neg", 0, 1)], [2.0])
case("overwrite_in_place", 1, 1, [0], [("load_input", 0, 0), ("add", 0, 0, 0), ("mul", 0, 0, 0)], [3.0])
case("discrete2_program", 1, 2, [1], [("load_input", 0, 0), ("gt", 1, 0, 0)], [1.0], action=DISCRETE_2)
case("discrete_n_program", 2, 3, [0, 1, 2], [("load_input", 0, 0), ("load_input", 1, 1), ("sub", 2, 0, 1)],
     [1.0, 4.0], action=DISCRETE_N)
case("input_index_255_and_up", 300, 2, [0, 1], [("load_input", 0, 299), ("load_input", 1, 256)],
     [float(k) for k in range(300)])
case("register_255", 1, 255, [254, 0], [("load_input", 254, 0), ("abs", 0, 254)], [-8.0])

# Random programs of exact operations (GP-like mixes), checked bit for bit.
rng = random.Random(20240531)
EXACT_OPS = BINARY + EXACT_UNARY + ["mov", "select", "skip_unless_gt", "skip_unless_lt", "load_const",
                                    "load_input"]
for p in range(40):
    n_inputs = rng.randint(1, 6)
    n_regs = rng.randint(2, 12)
    code = []
    for _ in range(rng.randint(8, 64)):
        name = rng.choice(EXACT_OPS)
        reg = lambda: rng.randrange(n_regs)  # noqa: E731
        if name == "load_input":
            code.append((name, reg(), rng.randrange(n_inputs)))
        elif name == "load_const":
            code.append((name, reg(), rng.choice([round(rng.uniform(-10, 10), 3), 0.0, 1.0, -1.0, 1e-4])))
        else:
            width = len(OPCODES[name][1])
            code.append((name, *[reg() for _ in range(width)]))
    outputs = [rng.randrange(n_regs) for _ in range(rng.randint(1, 4))]
    for k in range(3):
        if k == 2:
            inputs = [rng.choice([NAN, INF, -INF, 0.0, -0.0, 1e-5, rng.gauss(0, 1)]) for _ in range(n_inputs)]
        else:
            inputs = [rng.gauss(0, 2) for _ in range(n_inputs)]
        case(f"random_{p}_{k}", n_inputs, n_regs, outputs, code, inputs)

# --- Invalid bytecode: each with the error kind the decoder reports first. ---


def bad(name: str, program: bytes, error: str) -> None:
    invalid.append({"name": name, "program": program.hex(), "error": error})


def header(n_inputs=1, n_regs=2, action=CONTINUOUS, outputs=(0,), n_instr=None, code=()):
    n_instr = len(code) if n_instr is None else n_instr
    head = MAGIC + bytes([VERSION]) + struct.pack("<H", n_inputs) + bytes([n_regs, action, len(outputs)])
    return head + bytes(outputs) + struct.pack("<I", n_instr) + b"".join(encode_instr(i) for i in code)


ok = header(code=[("load_input", 0, 0), ("neg", 1, 0)])
bad("empty", b"", "truncated")
for cut in range(1, len(ok)):
    bad(f"prefix_{cut}_of_{len(ok)}", ok[:cut], "truncated")
bad("bad_magic", b"GPBX" + ok[4:], "bad_magic")
bad("bad_magic_only", b"ELF\x7f", "bad_magic")
bad("version_0", ok[:4] + b"\x00" + ok[5:], "unsupported_version")
bad("version_2", ok[:4] + b"\x02" + ok[5:], "unsupported_version")
bad("action_kind_3", header(action=3), "unknown_action_kind")
bad("action_kind_255", header(action=255), "unknown_action_kind")
bad("no_registers", header(n_regs=0), "no_registers")
bad("no_registers_before_action_kind", header(n_regs=0, action=9), "no_registers")
bad("no_outputs", header(outputs=()), "no_outputs")
bad("discrete2_two_outputs", header(action=DISCRETE_2, outputs=(0, 1)), "discrete2_output_count")
bad("output_register_out_of_range", header(n_regs=2, outputs=(0, 2)), "output_register_out_of_range")
bad("too_many_inputs", header(n_inputs=DEFAULT_MAX_INPUTS + 1), "too_many_inputs")
bad("too_many_inputs_65535", header(n_inputs=65535), "too_many_inputs")
bad("too_many_instructions", header(n_instr=DEFAULT_MAX_INSTRUCTIONS + 1), "too_many_instructions")
bad("too_many_instructions_u32_max", header(n_instr=0xFFFFFFFF), "too_many_instructions")
bad("instruction_count_exceeds_bytes", header(n_instr=3, code=[("neg", 0, 0)]), "truncated")
bad("trailing_byte", ok + b"\x00", "trailing_bytes")
bad("trailing_instruction", header(n_instr=1, code=[("neg", 0, 0), ("neg", 0, 0)]), "trailing_bytes")
for op in [0x00, 0x04, 0x18, 0x27, 0x31, 0x42, 0xFF]:
    bad(f"unknown_opcode_{op:02x}", header(n_instr=1) + bytes([op, 0, 0, 0, 0]), "unknown_opcode")
for name, (op, layout) in OPCODES.items():
    full = encode_instr((name, *[0 if k != "f" else 1.0 for k in layout]))
    bad(f"truncated_operands_{name}", header(n_instr=1) + full[:-1], "truncated")
    # A register operand out of range, in each register position.
    for pos, k in enumerate(layout):
        if k == "r":
            operands = [0 if j != pos else 2 for j in range(len(layout))]
            operands = [1.0 if layout[j] == "f" else v for j, v in enumerate(operands)]
            bad(f"register_out_of_range_{name}_operand_{pos}", header(code=[(name, *operands)]),
                "register_out_of_range")
bad("input_out_of_range", header(n_inputs=2, code=[("load_input", 0, 2)]), "input_out_of_range")
bad("input_out_of_range_no_inputs", header(n_inputs=0, code=[("load_input", 0, 0)]), "input_out_of_range")
for v in [NAN, INF, -INF]:
    bad(f"non_finite_constant_{label(v)}", header(code=[("load_const", 0, v)]), "non_finite_constant")
bad("non_finite_constant_nan_payload", header(n_instr=1) + bytes([0x02, 0]) + struct.pack("<Q", 0xFFF0000000000001),
    "non_finite_constant")
# Order: the first problem front to back wins; an instruction is read whole before it is checked.
bad("first_error_wins_register_before_opcode", header(n_instr=2, code=[("neg", 5, 0)]) + b"\xee\x00\x00",
    "register_out_of_range")
bad("first_error_wins_register_before_trailing", header(code=[("neg", 0, 9)]) + b"\x00", "register_out_of_range")
bad("truncated_before_register_check", header(n_instr=1) + bytes([0x10, 9, 9]), "truncated")
bad("too_many_instructions_before_truncation", header(n_instr=5000), "too_many_instructions")

document = {
    "format": "gprl-bytecode-vectors",
    "bytecode_version": VERSION,
    "generator": "proto/testdata/gen_vectors.py",
    "limits": {"max_instructions": DEFAULT_MAX_INSTRUCTIONS, "max_inputs": DEFAULT_MAX_INPUTS},
    "notes": [
        "Numbers are f64 bit patterns as 16 hex digits of the u64, most significant first ('bits'), with Python's repr ('value').",
        "An expected NaN matches any NaN (payload and sign are not specified).",
        "ulp_tolerance 1 marks cases through exp/log/sin/cos/tanh: libm results may differ by 1 ulp.",
        "Invalid cases are decoded with the default limits; 'error' is BytecodeError::kind().",
    ],
    "valid": valid,
    "invalid": invalid,
}


def dump(doc: dict) -> str:
    # One case per line keeps the file diffable and still readable.
    lines = ["{"]
    items = list(doc.items())
    for n, (key, value) in enumerate(items):
        comma = "," if n + 1 < len(items) else ""
        if isinstance(value, list) and value and isinstance(value[0], dict):
            lines.append(f"  {json.dumps(key)}: [")
            for m, item in enumerate(value):
                lines.append("    " + json.dumps(item, separators=(", ", ": ")) + ("," if m + 1 < len(value) else ""))
            lines.append("  ]" + comma)
        else:
            lines.append(f"  {json.dumps(key)}: {json.dumps(value)}{comma}")
    lines.append("}")
    return "\n".join(lines) + "\n"


def write(filename: str, doc: dict, *groups: list[dict]) -> Path:
    """Writes ``doc`` as ``filename`` next to this script (also for ``gen_action_vectors.py``), after checking
    that the case names within each group are unique; returns the path."""
    for group in groups:
        names = [c["name"] for c in group]
        assert len(names) == len(set(names)), sorted(n for n in names if names.count(n) > 1)
    path = Path(__file__).with_name(filename)
    path.write_text(dump(doc))
    return path


if __name__ == "__main__":
    path = write("vm_vectors.json", document, valid, invalid)
    print(f"wrote {path}: {len(valid)} valid cases, {len(invalid)} invalid cases")
