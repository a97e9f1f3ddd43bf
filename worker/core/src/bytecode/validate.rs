//! Decoding and validation of the policy bytecode, and the check that a program fits an environment.
//!
//! Every worker runs these before executing anything: [`decode`] turns untrusted bytes into a [`Program`]
//! whose register, input and output indices are all in range, or into the first [`BytecodeError`] found
//! reading front to back. The order of the checks is part of the format (`docs/bytecode.md`) so that the
//! Python worker reports the same error kind for the same bytes.

use super::{ActionKind, BinOp, Cmp, FORMAT_VERSION, Instr, MAGIC, Program, UnOp, opcode};
use crate::envs::{ActionSpace, EnvSpec};

/// Smallest encoded instruction (opcode and two register bytes); bounds the capacity reserved up front.
const MIN_INSTR_BYTES: usize = 3;

/// Bounds enforced on every program, whatever its bytes say.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct Limits {
    /// Most instructions a program may have.
    pub max_instructions: usize,
    /// Most inputs (observation dimensions) a program may declare.
    pub max_inputs: usize,
}

impl Limits {
    /// The default instruction limit.
    pub const DEFAULT_MAX_INSTRUCTIONS: usize = 4096;
    /// The default input limit (well above the largest MuJoCo observation, Humanoid's 348 to 376 dimensions).
    pub const DEFAULT_MAX_INPUTS: usize = 1024;
}

impl Default for Limits {
    fn default() -> Limits {
        Limits {
            max_instructions: Limits::DEFAULT_MAX_INSTRUCTIONS,
            max_inputs: Limits::DEFAULT_MAX_INPUTS,
        }
    }
}

/// Why bytes are not a valid program, or a program does not fit an environment.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum BytecodeError {
    /// The first four bytes are not `GPBC`.
    #[error("bad magic {} at byte 0, expected b\"GPBC\"", magic_text(found))]
    BadMagic {
        /// The four bytes found.
        found: [u8; 4],
    },
    /// The version byte names a format this worker does not read.
    #[error("unsupported bytecode version {version} at byte 4, this worker reads version {supported}")]
    UnsupportedVersion {
        /// The version found.
        version: u8,
        /// The version this worker reads.
        supported: u8,
    },
    /// The bytes end inside a header field.
    #[error("bytecode truncated at byte {offset} reading {what}: {needed} bytes needed, {available} left")]
    Truncated {
        /// Byte offset where the field starts.
        offset: usize,
        /// The field being read.
        what: &'static str,
        /// Bytes the field needs.
        needed: usize,
        /// Bytes left from `offset`.
        available: usize,
    },
    /// The bytes end inside an instruction.
    #[error(
        "bytecode truncated at byte {offset} reading the {what} of instruction {index}: {needed} bytes needed, \
         {available} left"
    )]
    TruncatedInstruction {
        /// Index of the instruction.
        index: usize,
        /// Byte offset where the field starts.
        offset: usize,
        /// The field being read (`opcode` or `operands`).
        what: &'static str,
        /// Bytes the field needs.
        needed: usize,
        /// Bytes left from `offset`.
        available: usize,
    },
    /// Bytes follow the last instruction.
    #[error("{count} trailing bytes after the last instruction, from byte {offset}")]
    TrailingBytes {
        /// Offset of the first extra byte.
        offset: usize,
        /// Number of extra bytes.
        count: usize,
    },
    /// An opcode byte that names no instruction.
    #[error("unknown opcode 0x{opcode:02x} for instruction {index} at byte {offset}")]
    UnknownOpcode {
        /// Index of the instruction.
        index: usize,
        /// Byte offset of the opcode.
        offset: usize,
        /// The byte found.
        opcode: u8,
    },
    /// The action kind byte is not 0, 1 or 2.
    #[error("unknown action kind {byte} at byte 8, expected 0 (continuous), 1 (discrete-2) or 2 (discrete-n)")]
    UnknownActionKind {
        /// The byte found.
        byte: u8,
    },
    /// The program declares more inputs than the limit.
    #[error("program declares {n_inputs} inputs, more than the limit of {max}")]
    TooManyInputs {
        /// The declared count.
        n_inputs: usize,
        /// The limit.
        max: usize,
    },
    /// The program declares zero registers.
    #[error("program declares 0 registers; at least 1 is needed")]
    NoRegisters,
    /// The program has no output registers.
    #[error("program has no outputs")]
    NoOutputs,
    /// More outputs than the wire's one-byte count holds (only for programs built in memory).
    #[error("program has {count} outputs, more than the 255 the format holds")]
    TooManyOutputs {
        /// The number of outputs.
        count: usize,
    },
    /// A discrete-2 program must have exactly one output.
    #[error("discrete-2 program has {n_outputs} outputs, expected exactly 1")]
    Discrete2Outputs {
        /// The number of outputs.
        n_outputs: usize,
    },
    /// An output register is not below `n_regs`.
    #[error("output {position} reads register r{reg}, but the program has {n_regs} registers")]
    OutputRegisterOutOfRange {
        /// Position in the output list.
        position: usize,
        /// The register named.
        reg: u8,
        /// The program's register count.
        n_regs: u8,
    },
    /// The program has more instructions than the limit.
    #[error("program has {count} instructions, more than the limit of {max}")]
    TooManyInstructions {
        /// The declared (or actual) instruction count.
        count: u64,
        /// The limit.
        max: usize,
    },
    /// An instruction names a register not below `n_regs`.
    #[error("instruction {index}: operand {operand} names register r{reg}, but the program has {n_regs} registers")]
    RegisterOutOfRange {
        /// Index of the instruction.
        index: usize,
        /// Which operand (`dst`, `a`, `b` or `cond`).
        operand: &'static str,
        /// The register named.
        reg: u8,
        /// The program's register count.
        n_regs: u8,
    },
    /// A LOAD_INPUT reads an input not below `n_inputs`.
    #[error("instruction {index}: reads input {input}, but the program has {n_inputs} inputs")]
    InputOutOfRange {
        /// Index of the instruction.
        index: usize,
        /// The input named.
        input: u16,
        /// The program's input count.
        n_inputs: u16,
    },
    /// A LOAD_CONST holds NaN or an infinity.
    #[error("instruction {index}: constant is not finite (bits 0x{bits:016x})")]
    NonFiniteConstant {
        /// Index of the instruction.
        index: usize,
        /// The constant's bit pattern.
        bits: u64,
    },
    /// The program reads a different number of inputs than the environment observes.
    #[error("program has {program} inputs, but environment {env} has {env_inputs} observation dimensions")]
    InputCountMismatch {
        /// The environment (id, implementation, version).
        env: String,
        /// The program's input count.
        program: usize,
        /// The environment's observation dimension.
        env_inputs: usize,
    },
    /// The program has the wrong number of outputs for the action space.
    #[error("{kind} program has {program} outputs, but environment {env} needs {expected}")]
    OutputCountMismatch {
        /// The environment (id, implementation, version).
        env: String,
        /// The program's action kind.
        kind: ActionKind,
        /// The program's output count.
        program: usize,
        /// The count the action space needs.
        expected: usize,
    },
    /// The program's action kind does not suit the action space.
    #[error("{kind} program cannot drive environment {env}, whose action space is {space}")]
    ActionKindMismatch {
        /// The environment (id, implementation, version).
        env: String,
        /// The program's action kind.
        kind: ActionKind,
        /// The action space, described.
        space: String,
    },
}

impl BytecodeError {
    /// A stable snake_case name of the problem, shared with the Python worker and the test vectors.
    pub fn kind(&self) -> &'static str {
        match self {
            BytecodeError::BadMagic { .. } => "bad_magic",
            BytecodeError::UnsupportedVersion { .. } => "unsupported_version",
            BytecodeError::Truncated { .. } | BytecodeError::TruncatedInstruction { .. } => "truncated",
            BytecodeError::TrailingBytes { .. } => "trailing_bytes",
            BytecodeError::UnknownOpcode { .. } => "unknown_opcode",
            BytecodeError::UnknownActionKind { .. } => "unknown_action_kind",
            BytecodeError::TooManyInputs { .. } => "too_many_inputs",
            BytecodeError::NoRegisters => "no_registers",
            BytecodeError::NoOutputs => "no_outputs",
            BytecodeError::TooManyOutputs { .. } => "too_many_outputs",
            BytecodeError::Discrete2Outputs { .. } => "discrete2_output_count",
            BytecodeError::OutputRegisterOutOfRange { .. } => "output_register_out_of_range",
            BytecodeError::TooManyInstructions { .. } => "too_many_instructions",
            BytecodeError::RegisterOutOfRange { .. } => "register_out_of_range",
            BytecodeError::InputOutOfRange { .. } => "input_out_of_range",
            BytecodeError::NonFiniteConstant { .. } => "non_finite_constant",
            BytecodeError::InputCountMismatch { .. } => "input_count_mismatch",
            BytecodeError::OutputCountMismatch { .. } => "output_count_mismatch",
            BytecodeError::ActionKindMismatch { .. } => "action_kind_mismatch",
        }
    }
}

/// The four bytes found instead of the magic, as hex that cannot be read as decimal and as an escaped byte
/// string: `0x45 0x4c 0x46 0x7f (b"ELF\x7f")`.
fn magic_text(found: &[u8; 4]) -> String {
    let hex: Vec<String> = found.iter().map(|b| format!("{b:#04x}")).collect();
    let escaped: String = found
        .iter()
        .flat_map(|&b| std::ascii::escape_default(b))
        .map(char::from)
        .collect();
    format!("{} (b\"{escaped}\")", hex.join(" "))
}

/// Hex SHA-256 of wire bytes: the content address under which coordinators and workers know a program.
pub fn program_hash(bytes: &[u8]) -> String {
    use sha2::Digest;
    hex::encode(sha2::Sha256::digest(bytes))
}

/// A cursor over untrusted bytes that reports where it ran out.
struct Reader<'a> {
    /// The whole input.
    bytes: &'a [u8],
    /// Offset of the next unread byte.
    pos: usize,
}

impl<'a> Reader<'a> {
    /// The next `n` bytes of a header field, or a [`BytecodeError::Truncated`] naming it.
    fn header(&mut self, n: usize, what: &'static str) -> Result<&'a [u8], BytecodeError> {
        let available = self.bytes.len() - self.pos;
        if available < n {
            return Err(BytecodeError::Truncated {
                offset: self.pos,
                what,
                needed: n,
                available,
            });
        }
        let field = &self.bytes[self.pos..self.pos + n];
        self.pos += n;
        Ok(field)
    }

    /// The next `n` bytes of instruction `index`, or a [`BytecodeError::TruncatedInstruction`].
    fn instr(&mut self, n: usize, index: usize, what: &'static str) -> Result<&'a [u8], BytecodeError> {
        let available = self.bytes.len() - self.pos;
        if available < n {
            return Err(BytecodeError::TruncatedInstruction {
                index,
                offset: self.pos,
                what,
                needed: n,
                available,
            });
        }
        let field = &self.bytes[self.pos..self.pos + n];
        self.pos += n;
        Ok(field)
    }

    /// The next header byte.
    fn u8(&mut self, what: &'static str) -> Result<u8, BytecodeError> {
        Ok(self.header(1, what)?[0])
    }
}

/// Reads and validates wire bytes (see [`Program::decode`]).
pub fn decode(bytes: &[u8], limits: &Limits) -> Result<Program, BytecodeError> {
    let mut r = Reader { bytes, pos: 0 };
    let magic = r.header(4, "magic")?;
    if magic != MAGIC {
        return Err(BytecodeError::BadMagic {
            found: [magic[0], magic[1], magic[2], magic[3]],
        });
    }
    let version = r.u8("version")?;
    if version != FORMAT_VERSION {
        return Err(BytecodeError::UnsupportedVersion {
            version,
            supported: FORMAT_VERSION,
        });
    }
    let n_inputs_bytes = r.header(2, "n_inputs")?;
    let n_inputs = u16::from_le_bytes([n_inputs_bytes[0], n_inputs_bytes[1]]);
    check_n_inputs(n_inputs, limits)?;
    let n_regs = r.u8("n_regs")?;
    check_n_regs(n_regs)?;
    let action_byte = r.u8("action kind")?;
    let action = ActionKind::from_byte(action_byte).ok_or(BytecodeError::UnknownActionKind { byte: action_byte })?;
    let n_outputs = r.u8("n_outputs")? as usize;
    check_output_count(action, n_outputs)?;
    let outputs = r.header(n_outputs, "output registers")?.to_vec();
    check_output_regs(&outputs, n_regs)?;
    let count_bytes = r.header(4, "n_instr")?;
    let n_instr = u32::from_le_bytes([count_bytes[0], count_bytes[1], count_bytes[2], count_bytes[3]]);
    check_instr_count(u64::from(n_instr), limits)?;
    // The count is within the limit, but the limit is configurable: never reserve more than the remaining
    // bytes could hold, so a lying count cannot make us allocate.
    let n_instr = n_instr as usize;
    let mut code = Vec::with_capacity(n_instr.min((bytes.len() - r.pos) / MIN_INSTR_BYTES));
    for index in 0..n_instr {
        let offset = r.pos;
        let op = r.instr(1, index, "opcode")?[0];
        let ins = match op {
            opcode::LOAD_INPUT => {
                let o = r.instr(3, index, "operands")?;
                Instr::LoadInput {
                    dst: o[0],
                    input: u16::from_le_bytes([o[1], o[2]]),
                }
            }
            opcode::LOAD_CONST => {
                let o = r.instr(9, index, "operands")?;
                let mut bits = [0u8; 8];
                bits.copy_from_slice(&o[1..9]);
                Instr::LoadConst {
                    dst: o[0],
                    value: f64::from_le_bytes(bits),
                }
            }
            opcode::MOV => {
                let o = r.instr(2, index, "operands")?;
                Instr::Mov { dst: o[0], a: o[1] }
            }
            opcode::SELECT => {
                let o = r.instr(4, index, "operands")?;
                Instr::Select {
                    dst: o[0],
                    cond: o[1],
                    a: o[2],
                    b: o[3],
                }
            }
            opcode::SKIP_UNLESS_GT | opcode::SKIP_UNLESS_LT => {
                let o = r.instr(2, index, "operands")?;
                let cmp = if op == opcode::SKIP_UNLESS_GT { Cmp::Gt } else { Cmp::Lt };
                Instr::SkipUnless { cmp, a: o[0], b: o[1] }
            }
            _ => {
                if let Some(un) = UnOp::from_opcode(op) {
                    let o = r.instr(2, index, "operands")?;
                    Instr::Unary {
                        op: un,
                        dst: o[0],
                        a: o[1],
                    }
                } else if let Some(bin) = BinOp::from_opcode(op) {
                    let o = r.instr(3, index, "operands")?;
                    Instr::Binary {
                        op: bin,
                        dst: o[0],
                        a: o[1],
                        b: o[2],
                    }
                } else {
                    return Err(BytecodeError::UnknownOpcode {
                        index,
                        offset,
                        opcode: op,
                    });
                }
            }
        };
        check_instr(index, &ins, n_regs, n_inputs)?;
        code.push(ins);
    }
    if r.pos != bytes.len() {
        return Err(BytecodeError::TrailingBytes {
            offset: r.pos,
            count: bytes.len() - r.pos,
        });
    }
    Ok(Program {
        n_inputs,
        n_regs,
        action,
        outputs,
        code,
    })
}

/// Checks a program built in memory (see [`Program::validate`]).
pub fn validate(program: &Program, limits: &Limits) -> Result<(), BytecodeError> {
    check_n_inputs(program.n_inputs, limits)?;
    check_n_regs(program.n_regs)?;
    if program.outputs.len() > usize::from(u8::MAX) {
        return Err(BytecodeError::TooManyOutputs {
            count: program.outputs.len(),
        });
    }
    check_output_count(program.action, program.outputs.len())?;
    check_output_regs(&program.outputs, program.n_regs)?;
    check_instr_count(program.code.len() as u64, limits)?;
    for (index, ins) in program.code.iter().enumerate() {
        check_instr(index, ins, program.n_regs, program.n_inputs)?;
    }
    Ok(())
}

/// The declared input count is within the limit.
fn check_n_inputs(n_inputs: u16, limits: &Limits) -> Result<(), BytecodeError> {
    if usize::from(n_inputs) > limits.max_inputs {
        return Err(BytecodeError::TooManyInputs {
            n_inputs: usize::from(n_inputs),
            max: limits.max_inputs,
        });
    }
    Ok(())
}

/// At least one register.
fn check_n_regs(n_regs: u8) -> Result<(), BytecodeError> {
    if n_regs == 0 {
        return Err(BytecodeError::NoRegisters);
    }
    Ok(())
}

/// At least one output, exactly one for discrete-2.
fn check_output_count(action: ActionKind, n_outputs: usize) -> Result<(), BytecodeError> {
    if n_outputs == 0 {
        return Err(BytecodeError::NoOutputs);
    }
    if action == ActionKind::Discrete2 && n_outputs != 1 {
        return Err(BytecodeError::Discrete2Outputs { n_outputs });
    }
    Ok(())
}

/// Every output register is below `n_regs`.
fn check_output_regs(outputs: &[u8], n_regs: u8) -> Result<(), BytecodeError> {
    match outputs.iter().position(|&reg| reg >= n_regs) {
        Some(position) => Err(BytecodeError::OutputRegisterOutOfRange {
            position,
            reg: outputs[position],
            n_regs,
        }),
        None => Ok(()),
    }
}

/// The instruction count is within the limit.
fn check_instr_count(count: u64, limits: &Limits) -> Result<(), BytecodeError> {
    if count > limits.max_instructions as u64 {
        return Err(BytecodeError::TooManyInstructions {
            count,
            max: limits.max_instructions,
        });
    }
    Ok(())
}

/// One instruction's operands are in range and its constant is finite. Operands are checked in wire
/// order (destination first), so the first bad one is the one reported.
fn check_instr(index: usize, ins: &Instr, n_regs: u8, n_inputs: u16) -> Result<(), BytecodeError> {
    let reg = |operand: &'static str, reg: u8| {
        if reg >= n_regs {
            Err(BytecodeError::RegisterOutOfRange {
                index,
                operand,
                reg,
                n_regs,
            })
        } else {
            Ok(())
        }
    };
    match *ins {
        Instr::LoadInput { dst, input } => {
            reg("dst", dst)?;
            if input >= n_inputs {
                return Err(BytecodeError::InputOutOfRange { index, input, n_inputs });
            }
        }
        Instr::LoadConst { dst, value } => {
            reg("dst", dst)?;
            if !value.is_finite() {
                return Err(BytecodeError::NonFiniteConstant {
                    index,
                    bits: value.to_bits(),
                });
            }
        }
        Instr::Mov { dst, a } | Instr::Unary { dst, a, .. } => {
            reg("dst", dst)?;
            reg("a", a)?;
        }
        Instr::Binary { dst, a, b, .. } => {
            reg("dst", dst)?;
            reg("a", a)?;
            reg("b", b)?;
        }
        Instr::Select { dst, cond, a, b } => {
            reg("dst", dst)?;
            reg("cond", cond)?;
            reg("a", a)?;
            reg("b", b)?;
        }
        Instr::SkipUnless { a, b, .. } => {
            reg("a", a)?;
            reg("b", b)?;
        }
    }
    Ok(())
}

/// Checks that a (valid) program fits an environment: one input per observation dimension, and outputs
/// that suit the action space (continuous: one per box dimension; discrete-2: a two-action space;
/// discrete-n: one output per action).
pub fn check_env_fit(program: &Program, spec: &EnvSpec) -> Result<(), BytecodeError> {
    let env = spec.to_string();
    if usize::from(program.n_inputs) != spec.obs_dim() {
        return Err(BytecodeError::InputCountMismatch {
            env,
            program: usize::from(program.n_inputs),
            env_inputs: spec.obs_dim(),
        });
    }
    let kind = program.action;
    let n_outputs = program.outputs.len();
    let expected = match (&spec.action, kind) {
        (ActionSpace::Box { low, .. }, ActionKind::Continuous) => low.len(),
        (ActionSpace::Discrete { n: 2, .. }, ActionKind::Discrete2) => 1,
        (ActionSpace::Discrete { n, .. }, ActionKind::DiscreteN) => *n as usize,
        (space, _) => {
            let space = match space {
                ActionSpace::Box { low, .. } => format!("a {}-dimensional box", low.len()),
                ActionSpace::Discrete { n, .. } => format!("discrete with {n} actions"),
            };
            return Err(BytecodeError::ActionKindMismatch { env, kind, space });
        }
    };
    if n_outputs != expected {
        return Err(BytecodeError::OutputCountMismatch {
            env,
            kind,
            program: n_outputs,
            expected,
        });
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bad_magic_names_the_bytes_in_hex_and_as_a_byte_string() {
        let err = decode(b"ELF\x7f", &Limits::default()).expect_err("not bytecode");
        assert_eq!(
            err.to_string(),
            "bad magic 0x45 0x4c 0x46 0x7f (b\"ELF\\x7f\") at byte 0, expected b\"GPBC\""
        );
        assert_eq!(err.kind(), "bad_magic");
    }
}
