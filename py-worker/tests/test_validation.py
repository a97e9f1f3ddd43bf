"""Bytecode validation beyond the shared vectors: the messages, the order of checks and environment fit."""

from __future__ import annotations

import math
import struct

import pytest

from gprl_py_worker import bytecode as bc
from gprl_py_worker.bytecode import Instr, Program


def good() -> Program:
    return Program(2, 2, bc.CONTINUOUS, (1,), (Instr(bc.LOAD_INPUT, dst=0, input=1), Instr(bc.NEG, dst=1, a=0)))


def kind_of(data: bytes, limits: bc.Limits | None = None) -> str:
    with pytest.raises(bc.BytecodeError) as err:
        bc.decode(data, limits or bc.Limits())
    return err.value.kind


def test_round_trip_and_hash():
    data = good().encode()
    assert bc.decode(data) == good()
    assert bc.program_hash(data) == __import__("hashlib").sha256(data).hexdigest()


def test_every_truncation_is_reported_as_truncated_with_the_offset():
    data = good().encode()
    for n in range(len(data)):
        assert kind_of(data[:n]) == "truncated"
    with pytest.raises(bc.BytecodeError, match=r"truncated at byte 0 reading magic: 4 bytes needed, 0 left"):
        bc.decode(b"")
    with pytest.raises(bc.BytecodeError, match=r"reading the operands of instruction 1"):
        bc.decode(data[:-1])


def test_header_checks_come_in_wire_order():
    data = bytearray(good().encode())
    assert kind_of(b"GPBX" + bytes(data[4:])) == "bad_magic"
    bad = bytearray(data)
    bad[4] = 2
    assert kind_of(bytes(bad)) == "unsupported_version"
    bad = bytearray(data)
    bad[7] = 0  # no registers: reported before the bad action kind that follows
    bad[8] = 9
    assert kind_of(bytes(bad)) == "no_registers"
    bad = bytearray(data)
    bad[8] = 3
    assert kind_of(bytes(bad)) == "unknown_action_kind"
    assert kind_of(data, bc.Limits(max_inputs=1)) == "too_many_inputs"
    assert kind_of(data, bc.Limits(max_instructions=1)) == "too_many_instructions"
    assert kind_of(bytes(data) + b"\x00") == "trailing_bytes"


def test_instruction_checks():
    def one(ins: Instr, n_regs: int = 2) -> str:
        return kind_of(Program(2, n_regs, bc.CONTINUOUS, (0,), (ins,)).encode())

    assert one(Instr(bc.ADD, dst=0, a=1, b=2)) == "register_out_of_range"
    assert one(Instr(bc.LOAD_INPUT, dst=0, input=2)) == "input_out_of_range"
    assert one(Instr(bc.LOAD_CONST, dst=0, value=math.inf)) == "non_finite_constant"
    with pytest.raises(bc.BytecodeError, match="operand cond names register r5"):
        bc.decode(Program(2, 2, bc.CONTINUOUS, (0,), (Instr(bc.SELECT, dst=0, cond=5, a=7),)).encode())
    raw = bytearray(Program(2, 2, bc.CONTINUOUS, (0,), (Instr(bc.MOV, dst=0, a=1),)).encode())
    raw[-3] = 0x99
    with pytest.raises(bc.BytecodeError, match="unknown opcode 0x99 for instruction 0 at byte 15"):
        bc.decode(bytes(raw))
    nan_bits = struct.pack("<d", math.nan)
    raw = Program(2, 2, bc.CONTINUOUS, (0,), (Instr(bc.LOAD_CONST, dst=0, value=1.0),)).encode()
    with pytest.raises(bc.BytecodeError, match="constant is not finite"):
        bc.decode(raw[:-8] + nan_bits)


def test_output_checks():
    assert kind_of(Program(1, 1, bc.DISCRETE_2, (0, 0), ()).encode()) == "discrete2_output_count"
    assert kind_of(Program(1, 1, bc.CONTINUOUS, (), ()).encode()) == "no_outputs"
    assert kind_of(Program(1, 1, bc.CONTINUOUS, (1,), ()).encode()) == "output_register_out_of_range"
    with pytest.raises(bc.BytecodeError) as err:
        bc.validate(Program(1, 1, bc.CONTINUOUS, (0,) * 256, ()))
    assert err.value.kind == "too_many_outputs"


def test_env_fit():
    box3 = bc.SpaceShape("Hopper-v5 (gymnasium 1.4.0)", 11, 0, 3)
    two = bc.SpaceShape("CartPole-v1 (gymnasium 1.4.0)", 4, 2, 0)
    prog = lambda n_in, kind, n_out: Program(n_in, 1, kind, (0,) * n_out, ())
    bc.check_env_fit(prog(11, bc.CONTINUOUS, 3), box3)
    bc.check_env_fit(prog(4, bc.DISCRETE_2, 1), two)
    bc.check_env_fit(prog(4, bc.DISCRETE_N, 2), two)
    cases = [
        (prog(4, bc.CONTINUOUS, 3), box3, "input_count_mismatch"),
        (prog(11, bc.CONTINUOUS, 2), box3, "output_count_mismatch"),
        (prog(11, bc.DISCRETE_N, 3), box3, "action_kind_mismatch"),
        (prog(4, bc.CONTINUOUS, 2), two, "action_kind_mismatch"),
        (prog(4, bc.DISCRETE_N, 3), two, "output_count_mismatch"),
    ]
    for program, shape, kind in cases:
        with pytest.raises(bc.BytecodeError) as err:
            bc.check_env_fit(program, shape)
        assert err.value.kind == kind
        assert shape.env in err.value.message


def test_bad_magic_reads_as_hex_and_bytes_like_the_rust_worker():
    # The same text as worker/src/bytecode/validate.rs's bad-magic test, so both workers say the same thing.
    with pytest.raises(bc.BytecodeError) as err:
        bc.decode(b"ELF\x7f" + bytes(20))
    assert err.value.kind == "bad_magic"
    assert 'bad magic 0x45 0x4c 0x46 0x7f (b"ELF\\x7f") at byte 0, expected b"GPBC"' in str(err.value)
