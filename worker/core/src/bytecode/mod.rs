//! The policy bytecode: a straight-line register program over f64 (format and semantics in
//! `docs/bytecode.md`).
//!
//! [`Program`] is the decoded, validated form; [`Program::encode`] writes the wire bytes and
//! [`Program::decode`] reads and validates them. Execution lives in [`vm`], the human-readable form in
//! [`disasm`].

pub mod disasm;
pub mod validate;
pub mod vm;

pub use disasm::disassemble;
pub use validate::{BytecodeError, Limits};
pub use vm::Vm;

/// First four bytes of every program.
pub const MAGIC: [u8; 4] = *b"GPBC";
/// The format version written after the magic.
pub const FORMAT_VERSION: u8 = 1;

/// How a program's output registers become an environment action.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ActionKind {
    /// One value per action dimension, cast to float32 and clipped to the action bounds.
    Continuous = 0,
    /// One output: action 1 when it is > 0, else 0 (NaN gives 0).
    Discrete2 = 1,
    /// One output per action: the index of the largest (first on ties, NaN never wins).
    DiscreteN = 2,
}

impl ActionKind {
    /// The name used in documents, errors and the disassembly: `continuous`, `discrete-2`, `discrete-n`.
    pub fn name(self) -> &'static str {
        match self {
            ActionKind::Continuous => "continuous",
            ActionKind::Discrete2 => "discrete-2",
            ActionKind::DiscreteN => "discrete-n",
        }
    }

    /// The kind for a wire byte, if any.
    pub fn from_byte(b: u8) -> Option<ActionKind> {
        match b {
            0 => Some(ActionKind::Continuous),
            1 => Some(ActionKind::Discrete2),
            2 => Some(ActionKind::DiscreteN),
            _ => None,
        }
    }
}

impl std::fmt::Display for ActionKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// Unary operations: `r[dst] = f(r[a])`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum UnOp {
    /// `-x` (flips the sign bit, also of zeros and NaN).
    Neg,
    /// `|x|` (clears the sign bit).
    Abs,
    /// Protected: `e^x` if `|x| < 32`, else 100000.
    Exp,
    /// Protected: `ln|x|` if `|x| > 1e-5`, else 10000.
    Log,
    /// `sin x` (libm).
    Sin,
    /// `cos x` (libm).
    Cos,
    /// `tanh x` (libm).
    Tanh,
}

/// Binary operations: `r[dst] = f(r[a], r[b])`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum BinOp {
    /// `a + b`.
    Add,
    /// `a - b`.
    Sub,
    /// `a * b`.
    Mul,
    /// Protected: `a / b` if `|b| > 1e-4`, else 10000.
    Div,
    /// `a` if `a < b`, else `b`.
    Min,
    /// `a` if `a > b`, else `b`.
    Max,
    /// 1.0 if `a > b`, else 0.0.
    Gt,
    /// 1.0 if `a < b`, else 0.0.
    Lt,
}

/// Comparisons that guard the next instruction (linear GP's conditional instructions).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Cmp {
    /// Run the next instruction only if `r[a] > r[b]`.
    Gt,
    /// Run the next instruction only if `r[a] < r[b]`.
    Lt,
}

/// One instruction. Register operands index the program's `n_regs` registers.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Instr {
    /// `r[dst] = input[input]`.
    LoadInput {
        /// Destination register.
        dst: u8,
        /// Index of the input (observation dimension) read.
        input: u16,
    },
    /// `r[dst] = value` (a finite f64).
    LoadConst {
        /// Destination register.
        dst: u8,
        /// The constant; validation rejects NaN and infinities.
        value: f64,
    },
    /// `r[dst] = r[a]`.
    Mov {
        /// Destination register.
        dst: u8,
        /// Source register.
        a: u8,
    },
    /// `r[dst] = op(r[a])`.
    Unary {
        /// The operation.
        op: UnOp,
        /// Destination register.
        dst: u8,
        /// Operand register.
        a: u8,
    },
    /// `r[dst] = op(r[a], r[b])`.
    Binary {
        /// The operation.
        op: BinOp,
        /// Destination register.
        dst: u8,
        /// First operand register.
        a: u8,
        /// Second operand register.
        b: u8,
    },
    /// `r[dst] = if r[cond] > 0 { r[a] } else { r[b] }` (NaN picks `b`).
    Select {
        /// Destination register.
        dst: u8,
        /// Register tested for `> 0`.
        cond: u8,
        /// Register taken when the test holds.
        a: u8,
        /// Register taken otherwise.
        b: u8,
    },
    /// Skip the next instruction unless `r[a] cmp r[b]` holds.
    SkipUnless {
        /// The comparison.
        cmp: Cmp,
        /// Left operand register.
        a: u8,
        /// Right operand register.
        b: u8,
    },
}

/// Wire opcodes, one byte each (the table in `docs/bytecode.md`).
pub mod opcode {
    /// `LOAD_INPUT dst:u8 input:u16`.
    pub const LOAD_INPUT: u8 = 0x01;
    /// `LOAD_CONST dst:u8 value:f64`.
    pub const LOAD_CONST: u8 = 0x02;
    /// `MOV dst:u8 a:u8`.
    pub const MOV: u8 = 0x03;
    /// `ADD dst a b`.
    pub const ADD: u8 = 0x10;
    /// `SUB dst a b`.
    pub const SUB: u8 = 0x11;
    /// `MUL dst a b`.
    pub const MUL: u8 = 0x12;
    /// `DIV dst a b` (protected).
    pub const DIV: u8 = 0x13;
    /// `MIN dst a b`.
    pub const MIN: u8 = 0x14;
    /// `MAX dst a b`.
    pub const MAX: u8 = 0x15;
    /// `GT dst a b` (1.0 or 0.0).
    pub const GT: u8 = 0x16;
    /// `LT dst a b` (1.0 or 0.0).
    pub const LT: u8 = 0x17;
    /// `NEG dst a`.
    pub const NEG: u8 = 0x20;
    /// `ABS dst a`.
    pub const ABS: u8 = 0x21;
    /// `EXP dst a` (protected).
    pub const EXP: u8 = 0x22;
    /// `LOG dst a` (protected).
    pub const LOG: u8 = 0x23;
    /// `SIN dst a`.
    pub const SIN: u8 = 0x24;
    /// `COS dst a`.
    pub const COS: u8 = 0x25;
    /// `TANH dst a`.
    pub const TANH: u8 = 0x26;
    /// `SELECT dst cond a b`.
    pub const SELECT: u8 = 0x30;
    /// `SKIP_UNLESS_GT a b`: skip the next instruction unless `r[a] > r[b]`.
    pub const SKIP_UNLESS_GT: u8 = 0x40;
    /// `SKIP_UNLESS_LT a b`: skip the next instruction unless `r[a] < r[b]`.
    pub const SKIP_UNLESS_LT: u8 = 0x41;
}

impl UnOp {
    /// All unary operations, in opcode order.
    pub const ALL: [UnOp; 7] = [
        UnOp::Neg,
        UnOp::Abs,
        UnOp::Exp,
        UnOp::Log,
        UnOp::Sin,
        UnOp::Cos,
        UnOp::Tanh,
    ];

    /// The operation for a wire opcode, if it is a unary one.
    pub fn from_opcode(op: u8) -> Option<UnOp> {
        UnOp::ALL.into_iter().find(|u| u.opcode() == op)
    }

    /// The lower-case mnemonic used by the disassembler (`neg`, `abs`, `exp`, …).
    pub fn mnemonic(self) -> &'static str {
        match self {
            UnOp::Neg => "neg",
            UnOp::Abs => "abs",
            UnOp::Exp => "exp",
            UnOp::Log => "log",
            UnOp::Sin => "sin",
            UnOp::Cos => "cos",
            UnOp::Tanh => "tanh",
        }
    }

    /// The wire opcode.
    pub fn opcode(self) -> u8 {
        use opcode::*;
        match self {
            UnOp::Neg => NEG,
            UnOp::Abs => ABS,
            UnOp::Exp => EXP,
            UnOp::Log => LOG,
            UnOp::Sin => SIN,
            UnOp::Cos => COS,
            UnOp::Tanh => TANH,
        }
    }
}

impl BinOp {
    /// All binary operations, in opcode order.
    pub const ALL: [BinOp; 8] = [
        BinOp::Add,
        BinOp::Sub,
        BinOp::Mul,
        BinOp::Div,
        BinOp::Min,
        BinOp::Max,
        BinOp::Gt,
        BinOp::Lt,
    ];

    /// The operation for a wire opcode, if it is a binary one.
    pub fn from_opcode(op: u8) -> Option<BinOp> {
        BinOp::ALL.into_iter().find(|b| b.opcode() == op)
    }

    /// The lower-case mnemonic used by the disassembler (`add`, `div`, `gt`, …).
    pub fn mnemonic(self) -> &'static str {
        match self {
            BinOp::Add => "add",
            BinOp::Sub => "sub",
            BinOp::Mul => "mul",
            BinOp::Div => "div",
            BinOp::Min => "min",
            BinOp::Max => "max",
            BinOp::Gt => "gt",
            BinOp::Lt => "lt",
        }
    }

    /// The wire opcode.
    pub fn opcode(self) -> u8 {
        use opcode::*;
        match self {
            BinOp::Add => ADD,
            BinOp::Sub => SUB,
            BinOp::Mul => MUL,
            BinOp::Div => DIV,
            BinOp::Min => MIN,
            BinOp::Max => MAX,
            BinOp::Gt => GT,
            BinOp::Lt => LT,
        }
    }
}

/// A decoded policy program. Build one directly (compilers do) and call [`Program::validate`], or obtain a
/// validated one from [`Program::decode`].
#[derive(Clone, Debug, PartialEq)]
pub struct Program {
    /// Number of inputs (observation dimensions) the program reads.
    pub n_inputs: u16,
    /// Number of registers; all are 0.0 at the start of every call.
    pub n_regs: u8,
    /// How the outputs become an action.
    pub action: ActionKind,
    /// The registers read, in order, as the program's outputs after the last instruction.
    pub outputs: Vec<u8>,
    /// The instructions, executed in order (a skip only ever jumps forward by one).
    pub code: Vec<Instr>,
}

impl Program {
    /// Reads and validates wire bytes: the first problem found, front to back, is the error (the order is
    /// part of the format, see `docs/bytecode.md`). Never panics, and allocates at most in proportion to
    /// `bytes.len()`.
    pub fn decode(bytes: &[u8], limits: &Limits) -> Result<Program, BytecodeError> {
        validate::decode(bytes, limits)
    }

    /// Checks a program built in memory against the rules [`Program::decode`] enforces (plus the counts
    /// that must fit the wire's fields), reporting the first problem in the same order.
    pub fn validate(&self, limits: &Limits) -> Result<(), BytecodeError> {
        validate::validate(self, limits)
    }

    /// The wire bytes of this program (little-endian; layout in `docs/bytecode.md`). The program should be
    /// valid: counts beyond the wire's field widths (more than 255 outputs) would be truncated.
    pub fn encode(&self) -> Vec<u8> {
        use opcode::*;
        let mut out = Vec::with_capacity(12 + self.outputs.len() + self.code.len() * 4);
        out.extend_from_slice(&MAGIC);
        out.push(FORMAT_VERSION);
        out.extend_from_slice(&self.n_inputs.to_le_bytes());
        out.push(self.n_regs);
        out.push(self.action as u8);
        out.push(self.outputs.len() as u8);
        out.extend_from_slice(&self.outputs);
        out.extend_from_slice(&(self.code.len() as u32).to_le_bytes());
        for ins in &self.code {
            match *ins {
                Instr::LoadInput { dst, input } => {
                    out.extend_from_slice(&[LOAD_INPUT, dst]);
                    out.extend_from_slice(&input.to_le_bytes());
                }
                Instr::LoadConst { dst, value } => {
                    out.extend_from_slice(&[LOAD_CONST, dst]);
                    out.extend_from_slice(&value.to_le_bytes());
                }
                Instr::Mov { dst, a } => out.extend_from_slice(&[MOV, dst, a]),
                Instr::Unary { op, dst, a } => out.extend_from_slice(&[op.opcode(), dst, a]),
                Instr::Binary { op, dst, a, b } => out.extend_from_slice(&[op.opcode(), dst, a, b]),
                Instr::Select { dst, cond, a, b } => out.extend_from_slice(&[SELECT, dst, cond, a, b]),
                Instr::SkipUnless { cmp, a, b } => {
                    let op = match cmp {
                        Cmp::Gt => SKIP_UNLESS_GT,
                        Cmp::Lt => SKIP_UNLESS_LT,
                    };
                    out.extend_from_slice(&[op, a, b]);
                }
            }
        }
        out
    }

    /// Content hash of the wire bytes (hex SHA-256 in the protocol; see `validate::program_hash`).
    pub fn hash_hex(&self) -> String {
        validate::program_hash(&self.encode())
    }
}
