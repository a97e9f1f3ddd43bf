//! Linear GP genomes (paper §4.1, after Brameier and Banzhaf): a policy is a sequence of register
//! instructions `r[dst] = op(r[a], r[b])` over one register space laid out as
//! `[calculation | inputs | constants]`. Only calculation registers are written; inputs (the observation) and
//! constants (the program's own, evolved by Gaussian noise) are read-only. Every calculation register is 0.0
//! at the start of every step, and after the last instruction registers `0 … n−1` are the outputs, mapped to
//! the action as for every genome (the bytecode's action kinds: the sign for two discrete actions, argmax
//! for more, the values for a box). A comparison instruction (`if a > b`, `if a < b`) runs the next
//! instruction only when it holds, exactly as the bytecode's `SKIP_UNLESS_GT`/`SKIP_UNLESS_LT`, so a skipped
//! comparison has no effect (`docs/bytecode.md`, Execution).
//!
//! The parts: the instructions and the reference interpreter are here; effective-code analysis and
//! compilation to bytecode in [`compile`] (only the effective instructions, those that can change an output,
//! are compiled, shipped and counted in the complexity); random programs and variation in [`variation`];
//! the readable straight-line code and the one-expression form in [`readable`].

pub(crate) mod compile;
pub(crate) mod constants;
pub mod readable;
pub mod variation;

use std::collections::BTreeSet;

use gprl_core::bytecode::vm::{protected_div, protected_exp, protected_log};
use serde::{Deserialize, Serialize};

use crate::genome::shape::Shape;
use crate::genome::tree::FunctionSet;

pub use compile::{LinearError, effective};

/// One operation of an instruction.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Op {
    /// `r[dst] = r[a] + r[b]`.
    Add,
    /// `r[dst] = r[a] - r[b]`.
    Sub,
    /// `r[dst] = r[a] * r[b]`.
    Mul,
    /// `r[dst] = div(r[a], r[b])`, the protected division of the bytecode.
    Div,
    /// `r[dst] = exp(r[a])`, protected (`b` is ignored).
    Exp,
    /// `r[dst] = log(r[a])`, protected, `ln|x|` (`b` is ignored).
    Log,
    /// `r[dst] = sin(r[a])` (`b` is ignored).
    Sin,
    /// Run the next instruction only if `r[a] > r[b]` (`dst` is ignored).
    IfGt,
    /// Run the next instruction only if `r[a] < r[b]` (`dst` is ignored).
    IfLt,
}

impl Op {
    /// The operations a function set offers: {+, −, ×, ÷} and both comparisons for classic control, plus
    /// {exp, log, sin} for the extended set (the same families as tree GP's sets). The authors' table also
    /// prices `^` and `%`; the bytecode has neither, so they are not offered (see `docs/bytecode.md`).
    pub fn set(set: FunctionSet) -> &'static [Op] {
        match set {
            FunctionSet::Classic => &[Op::Add, Op::Sub, Op::Mul, Op::Div, Op::IfGt, Op::IfLt],
            FunctionSet::Extended => &[
                Op::Add,
                Op::Sub,
                Op::Mul,
                Op::Div,
                Op::IfGt,
                Op::IfLt,
                Op::Exp,
                Op::Log,
                Op::Sin,
            ],
        }
    }

    /// The elementary cost of an effective instruction (the authors' linear-GP table: + − × 1, ÷ 2, log 3;
    /// exp, sin and the conditionals 4).
    pub(crate) fn cost(self) -> u32 {
        match self {
            Op::Add | Op::Sub | Op::Mul => 1,
            Op::Div => 2,
            Op::Log => 3,
            Op::Exp | Op::Sin | Op::IfGt | Op::IfLt => 4,
        }
    }

    /// Whether this is a comparison that guards the next instruction.
    pub fn is_branch(self) -> bool {
        matches!(self, Op::IfGt | Op::IfLt)
    }

    /// Whether the operation reads its second operand `b` (binary operations and comparisons).
    pub fn reads_b(self) -> bool {
        !matches!(self, Op::Exp | Op::Log | Op::Sin)
    }
}

/// One instruction: operation, destination and two operands. Operands index the whole register space
/// `[calculation | inputs | constants]`; the destination is a calculation register.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Instruction {
    /// The operation.
    pub op: Op,
    /// The calculation register written (ignored by comparisons, kept so that an opcode mutation can turn
    /// one into an assignment).
    pub dst: u8,
    /// The first operand's register.
    pub a: u16,
    /// The second operand's register (ignored by unary operations, kept for the same reason as `dst`).
    pub b: u16,
}

/// A linear GP policy: its register layout, its constants and its instructions.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LinearProgram {
    /// Calculation registers `0 … calc−1`.
    pub calc: u8,
    /// Output registers `0 … outputs−1` (at most `calc`): one per output of the policy's action kind.
    pub outputs: u8,
    /// Input registers `calc … calc+inputs−1`: the observation.
    pub inputs: u16,
    /// The constant registers' values, after the inputs (finite).
    pub constants: Vec<f64>,
    /// The instructions, run in order on every step.
    pub code: Vec<Instruction>,
}

impl LinearProgram {
    /// Size of the register space operands index.
    pub(crate) fn n_registers(&self) -> usize {
        usize::from(self.calc) + usize::from(self.inputs) + self.constants.len()
    }

    /// What register `r` is.
    pub fn register(&self, r: u16) -> Register {
        let r = usize::from(r);
        let calc = usize::from(self.calc);
        let inputs = usize::from(self.inputs);
        if r < calc {
            Register::Calc(r as u8)
        } else if r < calc + inputs {
            Register::Input((r - calc) as u16)
        } else {
            Register::Const(r - calc - inputs)
        }
    }

    /// The outputs for `inputs` by the reference interpreter: every instruction (effective or not) runs with the
    /// bytecode's semantics, calculation registers starting at 0.0; the output registers are returned.
    ///
    /// # Panics
    /// If the program is not valid ([`LinearProgram::check`]) or `inputs` is shorter than its input count.
    pub fn eval(&self, inputs: &[f64]) -> Vec<f64> {
        let mut regs = vec![0.0f64; usize::from(self.calc)];
        let read = |regs: &[f64], r: u16| match self.register(r) {
            Register::Calc(c) => regs[usize::from(c)],
            Register::Input(i) => inputs[usize::from(i)],
            Register::Const(k) => self.constants[k],
        };
        let mut skip = false;
        for ins in &self.code {
            if std::mem::take(&mut skip) {
                continue;
            }
            let a = read(&regs, ins.a);
            let b = read(&regs, ins.b);
            let value = match ins.op {
                Op::Add => a + b,
                Op::Sub => a - b,
                Op::Mul => a * b,
                Op::Div => protected_div(a, b),
                Op::Exp => protected_exp(a),
                Op::Log => protected_log(a),
                Op::Sin => a.sin(),
                // IEEE comparisons: false with a NaN, so the next instruction is skipped.
                Op::IfGt => {
                    let holds = a > b;
                    skip = !holds;
                    continue;
                }
                Op::IfLt => {
                    let holds = a < b;
                    skip = !holds;
                    continue;
                }
            };
            regs[usize::from(ins.dst)] = value;
        }
        regs.truncate(usize::from(self.outputs));
        regs
    }

    /// Which instructions are effective (see [`effective`]).
    pub fn effective(&self) -> Vec<bool> {
        effective(&self.code, self.calc, self.outputs)
    }

    /// The complexity objective: the summed [`Op::cost`] of the effective instructions (registers and
    /// constants cost nothing).
    pub fn complexity(&self) -> u32 {
        let eff = self.effective();
        self.code
            .iter()
            .zip(&eff)
            .filter(|(_, e)| **e)
            .map(|(ins, _)| ins.op.cost())
            .sum()
    }

    /// The observation indices the effective instructions read.
    pub(crate) fn features(&self) -> BTreeSet<u16> {
        let eff = self.effective();
        let mut out = BTreeSet::new();
        for (ins, _) in self.code.iter().zip(&eff).filter(|(_, e)| **e) {
            for r in operands(ins) {
                if let Register::Input(i) = self.register(r) {
                    out.insert(i);
                }
            }
        }
        out
    }

    /// Checks that the program can run as a policy of `shape`: the layout matches, every register is in range,
    /// every constant is finite (files can be edited).
    pub fn check(&self, shape: &Shape) -> Result<(), LinearError> {
        compile::check(self, shape)
    }
}

/// The registers an instruction reads.
pub(crate) fn operands(ins: &Instruction) -> impl Iterator<Item = u16> {
    let n = if ins.op.reads_b() { 2 } else { 1 };
    [ins.a, ins.b].into_iter().take(n)
}

/// What a register index names.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Register {
    /// A calculation register.
    Calc(u8),
    /// An observation dimension.
    Input(u16),
    /// A constant, by its index in [`LinearProgram::constants`].
    Const(usize),
}

/// Most instructions a program may grow to (`max_length`): the compiled program adds at most 255 register loads
/// to the effective instructions, and must stay under the bytecode's default limit of 4096 instructions.
pub(crate) const MAX_LENGTH_LIMIT: usize = 2048;

/// Most calculation registers or constants: with the inputs' loads they must fit the bytecode's 255 registers.
pub(crate) const MAX_REGISTERS: usize = 128;

/// Default number of constant registers. The authors' code had 10, but here operands are drawn uniformly from
/// the whole register space, so with 10 constants, 4 calculation registers and Pendulum's 3 inputs 10 of 17
/// operands are constants, and most random instructions compute nothing from the state: at the preset budget
/// (seeds 0–2, 1000 test episodes) Pendulum-v1 reached −220/−606/−482 with 10 and −160/−162/−166 with 3 (the
/// paper: −164.66), while CartPole-v1 and Acrobot-v1 did as well with 3 (docs/results.md). The code's 10 is the
/// option `[linear] constants = 10`.
pub(crate) const DEFAULT_CONSTANTS: usize = 3;

/// Linear GP settings (the `[linear]` section). The defaults are the linear-GP settings of Videau, Leite,
/// Teytaud and Schoenauer, "Multi-Objective Genetic Programming for Explainable Reinforcement Learning"
/// (EuroGP 2022, §4.1, and the authors' published code), written out below, except the number of constants,
/// see [`DEFAULT_CONSTANTS`].
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LinearConfig {
    /// Operations instructions may use (`classic`: + − × ÷ and the comparisons; `extended` adds exp, log, sin).
    pub function_set: FunctionSet,
    /// Calculation registers (4); raised to the output count where an environment needs more.
    pub calc_registers: usize,
    /// Constant registers ([`DEFAULT_CONSTANTS`] = 3; the authors' code had 10), initialised to 1, 2, …, n.
    pub constants: usize,
    /// Standard deviation of the Gaussian noise a constant mutation adds (1.0: the authors' N(0, 1)).
    pub const_sigma: f64,
    /// Smallest initial length, in instructions (2).
    pub init_length_min: usize,
    /// Largest initial length (5).
    pub init_length_max: usize,
    /// Longest program: an insertion into a program this long does nothing. The paper has no limit; this one
    /// (1024) keeps every compiled program inside the bytecode's instruction limit.
    pub max_length: usize,
    /// A mutation's macro step is a deletion with this weight (0.6)…
    pub p_delete: f64,
    /// …an insertion of a random instruction with this one (0.3)…
    pub p_insert: f64,
    /// …or the swap of two instructions with this one (0.1).
    pub p_swap: f64,
    /// Probability that a mutation also changes one instruction (a register, the operation or a constant it
    /// reads, each a third of the time) (0.5).
    pub p_micro: f64,
}

impl Default for LinearConfig {
    fn default() -> LinearConfig {
        LinearConfig {
            function_set: FunctionSet::Classic,
            calc_registers: 4,
            constants: DEFAULT_CONSTANTS,
            const_sigma: 1.0,
            init_length_min: 2,
            init_length_max: 5,
            max_length: 1024,
            p_delete: 0.6,
            p_insert: 0.3,
            p_swap: 0.1,
            p_micro: 0.5,
        }
    }
}

/// A linear configuration that cannot work.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum LinearConfigError {
    /// A count outside its range.
    #[error("{field} = {value} must be between {min} and {max}")]
    Count {
        /// The field.
        field: &'static str,
        /// Its value.
        value: usize,
        /// The smallest allowed.
        min: usize,
        /// The largest allowed.
        max: usize,
    },
    /// `init_length_min` above `init_length_max`, or `init_length_max` above `max_length`.
    #[error("init_length_min = {min}, init_length_max = {max} and max_length = {limit} must be in order")]
    Lengths {
        /// `init_length_min`.
        min: usize,
        /// `init_length_max`.
        max: usize,
        /// `max_length`.
        limit: usize,
    },
    /// A number that must be finite and non-negative is not.
    #[error("{field} = {value} must be finite and non-negative")]
    BadNumber {
        /// The field.
        field: &'static str,
        /// Its value.
        value: f64,
    },
    /// The macro weights are all zero.
    #[error("p_delete + p_insert + p_swap must be positive")]
    NoMacro,
    /// `p_micro` outside [0, 1].
    #[error("p_micro = {0} is not a probability in [0, 1]")]
    Micro(f64),
}

impl LinearConfig {
    /// Checks that the settings are usable.
    pub(crate) fn validate(&self) -> Result<(), LinearConfigError> {
        let count = |field, value, min, max| {
            if (min..=max).contains(&value) {
                Ok(())
            } else {
                Err(LinearConfigError::Count { field, value, min, max })
            }
        };
        count("calc_registers", self.calc_registers, 1, MAX_REGISTERS)?;
        count("constants", self.constants, 0, MAX_REGISTERS)?;
        count("max_length", self.max_length, 1, MAX_LENGTH_LIMIT)?;
        if self.init_length_min < 1
            || self.init_length_min > self.init_length_max
            || self.init_length_max > self.max_length
        {
            return Err(LinearConfigError::Lengths {
                min: self.init_length_min,
                max: self.init_length_max,
                limit: self.max_length,
            });
        }
        for (field, value) in [
            ("const_sigma", self.const_sigma),
            ("p_delete", self.p_delete),
            ("p_insert", self.p_insert),
            ("p_swap", self.p_swap),
        ] {
            if !value.is_finite() || value < 0.0 {
                return Err(LinearConfigError::BadNumber { field, value });
            }
        }
        if self.p_delete + self.p_insert + self.p_swap <= 0.0 {
            return Err(LinearConfigError::NoMacro);
        }
        if !(0.0..=1.0).contains(&self.p_micro) {
            return Err(LinearConfigError::Micro(self.p_micro));
        }
        Ok(())
    }

    /// The calculation registers of a policy with `n_outputs` outputs: the outputs are calculation registers.
    pub(crate) fn calc_for(&self, n_outputs: usize) -> usize {
        self.calc_registers.max(n_outputs)
    }
}
