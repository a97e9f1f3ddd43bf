"""The shared bytecode vectors (``proto/testdata/vm_vectors.json``): every valid case bit for bit through both
the compiled function and the reference interpreter, and every invalid case with the same error kind."""

from __future__ import annotations

import json
import math
import struct

import pytest
from conftest import VECTORS

from gprl_py_worker import bytecode as bc
from gprl_py_worker import vm

DATA = json.loads(VECTORS.read_text())


def from_bits(hex_bits: str) -> float:
    return struct.unpack("<d", struct.pack("<Q", int(hex_bits, 16)))[0]


def to_bits(x: float) -> int:
    return struct.unpack("<Q", struct.pack("<d", x))[0]


def ordered(x: float) -> int:
    """The float's position on the integer line of doubles, so ulp distance is a difference."""
    b = to_bits(x)
    return -(b & 0x7FFF_FFFF_FFFF_FFFF) if b >> 63 else b


def assert_matches(got: float, want: float, ulps: int, where: str) -> None:
    # Exact cases compare bit patterns, NaN's sign and payload included (NEG and ABS change a NaN's sign bit);
    # cases through libm functions accept any NaN for a NaN.
    if ulps == 0:
        assert to_bits(got) == to_bits(want), f"{where}: expected {want!r} ({to_bits(want):016x}), got {got!r} ({to_bits(got):016x})"
        return
    if math.isnan(want):
        assert math.isnan(got), f"{where}: expected NaN, got {got!r}"
        return
    assert not math.isnan(got), f"{where}: expected {want!r}, got NaN"
    if ulps == 0:
        assert to_bits(got) == to_bits(want), f"{where}: expected {want!r} ({to_bits(want):016x}), got {got!r}"
    else:
        distance = abs(ordered(got) - ordered(want))
        assert distance <= ulps, f"{where}: expected {want!r}, got {got!r} ({distance} ulps apart)"


def test_file_is_the_version_this_worker_reads():
    assert DATA["format"] == "gprl-bytecode-vectors"
    assert DATA["bytecode_version"] == bc.FORMAT_VERSION
    assert DATA["limits"] == {"max_instructions": bc.DEFAULT_MAX_INSTRUCTIONS, "max_inputs": bc.DEFAULT_MAX_INPUTS}
    assert len(DATA["valid"]) > 100 and len(DATA["invalid"]) > 50


@pytest.mark.parametrize("case", DATA["valid"], ids=[c["name"] for c in DATA["valid"]])
def test_valid_vector(case):
    program = bc.decode(bytes.fromhex(case["program"]))
    assert program.encode().hex() == case["program"], "decode/encode must round-trip"
    inputs = [from_bits(x["bits"]) for x in case["inputs"]]
    expected = [from_bits(y["bits"]) for y in case["outputs"]]
    compiled = vm.compile_program(program)(inputs)
    reference = vm.interpret(program, inputs)
    assert len(compiled) == len(expected) == len(reference)
    for i, (c, r, e) in enumerate(zip(compiled, reference, expected)):
        assert_matches(c, e, case["ulp_tolerance"], f"{case['name']} output {i} (compiled)")
        assert_matches(r, e, case["ulp_tolerance"], f"{case['name']} output {i} (interpreter)")


@pytest.mark.parametrize("case", DATA["invalid"], ids=[c["name"] for c in DATA["invalid"]])
def test_invalid_vector(case):
    assert case["error"] in bc.ERROR_KINDS
    with pytest.raises(bc.BytecodeError) as err:
        bc.decode(bytes.fromhex(case["program"]))
    assert err.value.kind == case["error"], f"{case['name']}: {err.value}"
