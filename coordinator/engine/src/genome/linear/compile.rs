//! Effective-code analysis and compilation of a linear program to the policy bytecode.
//!
//! An instruction is *effective* when it can change an output: an assignment whose destination is read, on
//! some path, by a later effective instruction or as an output before being overwritten; a comparison whose
//! guarded instruction (the next one) is effective. Only effective instructions are compiled, shipped and
//! counted in the complexity.
//!
//! The bytecode already has everything linear GP needs: registers, the four arithmetic operations and the
//! protected unary functions with the same semantics, and `SKIP_UNLESS_GT`/`SKIP_UNLESS_LT`, which skip the
//! next instruction exactly as a linear-GP comparison does. Bytecode operands are registers only, so the
//! inputs and constants the effective code reads are first loaded into registers of their own (after the
//! calculation registers, which keep their numbers: register `k` is output `k`).

use gprl_core::bytecode::{BinOp, Cmp, Instr, Program, UnOp};

use super::{Instruction, LinearProgram, Op, Register, operands};
use crate::genome::shape::Shape;

/// Registers a program may use (`n_regs` is a byte).
const MAX_BYTECODE_REGS: usize = 255;

/// Why a linear program cannot be compiled for a policy shape.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum LinearError {
    /// The program was made for another observation size.
    #[error("the program reads {program} inputs, but the policy has {policy}")]
    Inputs {
        /// The program's input count.
        program: u16,
        /// The policy's.
        policy: usize,
    },
    /// The program was made for another output count.
    #[error("the program has {program} outputs, but the policy needs {policy}")]
    Outputs {
        /// The program's output count.
        program: u8,
        /// The policy's.
        policy: usize,
    },
    /// The output registers are not all calculation registers.
    #[error("the program has {outputs} outputs but only {calc} calculation registers")]
    TooFewCalc {
        /// Outputs.
        outputs: u8,
        /// Calculation registers.
        calc: u8,
    },
    /// An instruction names a register outside the program's layout.
    #[error("instruction {index}: {operand} names register {reg}, but the program has {limit}")]
    Register {
        /// Index of the instruction.
        index: usize,
        /// Which operand (`dst`, `a`, `b`).
        operand: &'static str,
        /// The register named.
        reg: u16,
        /// Registers of that kind available.
        limit: usize,
    },
    /// A constant is NaN or infinite.
    #[error("constant {index} is not finite ({value})")]
    NonFiniteConstant {
        /// Its index.
        index: usize,
        /// Its value.
        value: f64,
    },
    /// The effective code reads more inputs and constants than the bytecode's registers hold.
    #[error("the effective code needs {needed} registers, more than the {MAX_BYTECODE_REGS} a program can have")]
    TooManyRegisters {
        /// Registers it would need.
        needed: usize,
    },
}

/// Which of `code`'s instructions are effective for `outputs` output registers (`0 … outputs−1`) among
/// `calc` calculation registers, by one backward pass over the liveness of the calculation registers:
///
/// - a comparison is effective when the instruction after it is (the last one guards nothing);
/// - an assignment is effective when its destination is live; it then makes its operands live, and its
///   destination dead unless a comparison guards it (a skipped write leaves the old value, which is then
///   still needed).
///
/// Removing the rest keeps every effective comparison right before the instruction it guards, so the
/// effective code alone computes the same outputs.
pub fn effective(code: &[Instruction], calc: u8, outputs: u8) -> Vec<bool> {
    let mut live = vec![false; usize::from(calc)];
    for l in live.iter_mut().take(usize::from(outputs)) {
        *l = true;
    }
    let mut eff = vec![false; code.len()];
    for i in (0..code.len()).rev() {
        let ins = &code[i];
        if ins.op.is_branch() {
            eff[i] = i + 1 < code.len() && eff[i + 1];
        } else if live.get(usize::from(ins.dst)).copied().unwrap_or(false) {
            eff[i] = true;
            let guarded = i > 0 && code[i - 1].op.is_branch();
            if !guarded {
                live[usize::from(ins.dst)] = false;
            }
        }
        if eff[i] {
            for r in operands(ins) {
                if let Some(l) = live.get_mut(usize::from(r)) {
                    *l = true;
                }
            }
        }
    }
    eff
}

/// Checks that `p` can run as a policy of `shape` (see [`LinearProgram::check`]).
pub(crate) fn check(p: &LinearProgram, shape: &Shape) -> Result<(), LinearError> {
    if usize::from(p.inputs) != shape.n_inputs {
        return Err(LinearError::Inputs {
            program: p.inputs,
            policy: shape.n_inputs,
        });
    }
    if usize::from(p.outputs) != shape.n_outputs {
        return Err(LinearError::Outputs {
            program: p.outputs,
            policy: shape.n_outputs,
        });
    }
    if p.outputs > p.calc {
        return Err(LinearError::TooFewCalc {
            outputs: p.outputs,
            calc: p.calc,
        });
    }
    for (index, &value) in p.constants.iter().enumerate() {
        if !value.is_finite() {
            return Err(LinearError::NonFiniteConstant { index, value });
        }
    }
    let n = p.n_registers();
    for (index, ins) in p.code.iter().enumerate() {
        if usize::from(ins.dst) >= usize::from(p.calc) {
            return Err(LinearError::Register {
                index,
                operand: "dst",
                reg: ins.dst.into(),
                limit: p.calc.into(),
            });
        }
        for (operand, reg) in [("a", ins.a), ("b", ins.b)] {
            if usize::from(reg) >= n {
                return Err(LinearError::Register {
                    index,
                    operand,
                    reg,
                    limit: n,
                });
            }
        }
    }
    Ok(())
}

/// The bytecode of `p`'s effective code for `shape`: loads of the inputs and constants it reads (in register
/// order), then the effective instructions; outputs are registers `0 … n−1`.
pub(crate) fn compile(p: &LinearProgram, shape: &Shape) -> Result<Program, LinearError> {
    check(p, shape)?;
    let eff = p.effective();
    let kept: Vec<&Instruction> = p.code.iter().zip(&eff).filter(|(_, e)| **e).map(|(i, _)| i).collect();
    // The read-only registers the effective code reads, in register order: each gets one bytecode register.
    let mut read: Vec<u16> = kept
        .iter()
        .flat_map(|ins| operands(ins))
        .filter(|&r| !matches!(p.register(r), Register::Calc(_)))
        .collect();
    read.sort_unstable();
    read.dedup();
    let calc = usize::from(p.calc);
    let needed = calc + read.len();
    if needed > MAX_BYTECODE_REGS {
        return Err(LinearError::TooManyRegisters { needed });
    }
    let mut code = Vec::with_capacity(read.len() + kept.len());
    for (j, &r) in read.iter().enumerate() {
        let dst = (calc + j) as u8;
        code.push(match p.register(r) {
            Register::Input(input) => Instr::LoadInput { dst, input },
            Register::Const(k) => Instr::LoadConst {
                dst,
                value: p.constants[k],
            },
            Register::Calc(_) => unreachable!("calculation registers were filtered out"),
        });
    }
    // Where the value of register `r` lives in the bytecode.
    let reg = |r: u16| -> u8 {
        match p.register(r) {
            Register::Calc(c) => c,
            _ => (calc + read.binary_search(&r).expect("every operand read was loaded")) as u8,
        }
    };
    for ins in kept {
        // A unary operation's `b` is not read, so it was not loaded.
        let b = if ins.op.reads_b() { reg(ins.b) } else { 0 };
        let (dst, a) = (ins.dst, reg(ins.a));
        let binary = |op| Instr::Binary { op, dst, a, b };
        let unary = |op| Instr::Unary { op, dst, a };
        code.push(match ins.op {
            Op::Add => binary(BinOp::Add),
            Op::Sub => binary(BinOp::Sub),
            Op::Mul => binary(BinOp::Mul),
            Op::Div => binary(BinOp::Div),
            Op::Exp => unary(UnOp::Exp),
            Op::Log => unary(UnOp::Log),
            Op::Sin => unary(UnOp::Sin),
            Op::IfGt => Instr::SkipUnless { cmp: Cmp::Gt, a, b },
            Op::IfLt => Instr::SkipUnless { cmp: Cmp::Lt, a, b },
        });
    }
    Ok(Program {
        n_inputs: p.inputs,
        n_regs: needed.max(1) as u8,
        action: shape.kind,
        outputs: (0..p.outputs).collect(),
        code,
    })
}
