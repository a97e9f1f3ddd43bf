//! The bytecode VM: runs a validated [`Program`] once per environment step.
//!
//! [`Vm::new`] flattens the program into one enum per instruction (operation and operands together, so
//! dispatch is a single jump table), allocates the register file once and works out which registers can be
//! read before the call has written them although an earlier call may have: only those are cleared per call
//! (usually none or a few, instead of a memset of the whole file). [`Vm::eval`] then runs without
//! allocating. The register file is a fixed array of 256 f64 indexed by `u8`, so register accesses need no
//! bounds checks and stay in bounds even for a program that skipped validation; only `LOAD_INPUT` indexes
//! the caller's slice with a check. No `unsafe`.

use super::{ActionKind, BinOp, Cmp, Instr, Program, UnOp};

/// Divisors at most this large in magnitude make the protected division return [`DIV_FALLBACK`].
pub const DIV_EPSILON: f64 = 1e-4;
/// The protected division's result for a (near-)zero or NaN divisor.
pub const DIV_FALLBACK: f64 = 10000.0;
/// Exponents at least this large in magnitude make the protected exp return [`EXP_FALLBACK`].
pub const EXP_LIMIT: f64 = 32.0;
/// The protected exp's result for a large or NaN exponent.
pub const EXP_FALLBACK: f64 = 100000.0;
/// Arguments at most this large in magnitude make the protected log return [`LOG_FALLBACK`].
pub const LOG_EPSILON: f64 = 1e-5;
/// The protected log's result for a (near-)zero or NaN argument.
pub const LOG_FALLBACK: f64 = 10000.0;

/// Protected division: `a / b` if `|b| > 1e-4`, else 10000 (also for a NaN divisor).
#[inline(always)]
pub fn protected_div(a: f64, b: f64) -> f64 {
    if b.abs() > DIV_EPSILON { a / b } else { DIV_FALLBACK }
}

/// Protected exponential: `e^x` if `|x| < 32`, else 100000 (also for NaN).
#[inline(always)]
pub fn protected_exp(x: f64) -> f64 {
    if x.abs() < EXP_LIMIT { x.exp() } else { EXP_FALLBACK }
}

/// Protected logarithm: `ln|x|` if `|x| > 1e-5`, else 10000 (also for NaN).
#[inline(always)]
pub fn protected_log(x: f64) -> f64 {
    if x.abs() > LOG_EPSILON {
        x.abs().ln()
    } else {
        LOG_FALLBACK
    }
}

/// `a` if `a < b`, else `b` (so NaN in either place gives `b`, and `min(-0, 0)` is `0`).
#[inline(always)]
fn min_op(a: f64, b: f64) -> f64 {
    if a < b { a } else { b }
}

/// `a` if `a > b`, else `b`.
#[inline(always)]
fn max_op(a: f64, b: f64) -> f64 {
    if a > b { a } else { b }
}

/// 1.0 if the comparison holds, else 0.0.
#[inline(always)]
fn truth(holds: bool) -> f64 {
    if holds { 1.0 } else { 0.0 }
}

/// One pre-decoded instruction: operation and operands in one flat enum.
#[derive(Clone, Copy, Debug)]
enum Op {
    LoadInput { dst: u8, input: u16 },
    LoadConst { dst: u8, value: f64 },
    Mov { dst: u8, a: u8 },
    Add { dst: u8, a: u8, b: u8 },
    Sub { dst: u8, a: u8, b: u8 },
    Mul { dst: u8, a: u8, b: u8 },
    Div { dst: u8, a: u8, b: u8 },
    Min { dst: u8, a: u8, b: u8 },
    Max { dst: u8, a: u8, b: u8 },
    Gt { dst: u8, a: u8, b: u8 },
    Lt { dst: u8, a: u8, b: u8 },
    Neg { dst: u8, a: u8 },
    Abs { dst: u8, a: u8 },
    Exp { dst: u8, a: u8 },
    Log { dst: u8, a: u8 },
    Sin { dst: u8, a: u8 },
    Cos { dst: u8, a: u8 },
    Tanh { dst: u8, a: u8 },
    Select { dst: u8, cond: u8, a: u8, b: u8 },
    SkipUnlessGt { a: u8, b: u8 },
    SkipUnlessLt { a: u8, b: u8 },
}

impl Op {
    /// The flat form of an instruction.
    fn from_instr(ins: &Instr) -> Op {
        match *ins {
            Instr::LoadInput { dst, input } => Op::LoadInput { dst, input },
            Instr::LoadConst { dst, value } => Op::LoadConst { dst, value },
            Instr::Mov { dst, a } => Op::Mov { dst, a },
            Instr::Unary { op, dst, a } => match op {
                UnOp::Neg => Op::Neg { dst, a },
                UnOp::Abs => Op::Abs { dst, a },
                UnOp::Exp => Op::Exp { dst, a },
                UnOp::Log => Op::Log { dst, a },
                UnOp::Sin => Op::Sin { dst, a },
                UnOp::Cos => Op::Cos { dst, a },
                UnOp::Tanh => Op::Tanh { dst, a },
            },
            Instr::Binary { op, dst, a, b } => match op {
                BinOp::Add => Op::Add { dst, a, b },
                BinOp::Sub => Op::Sub { dst, a, b },
                BinOp::Mul => Op::Mul { dst, a, b },
                BinOp::Div => Op::Div { dst, a, b },
                BinOp::Min => Op::Min { dst, a, b },
                BinOp::Max => Op::Max { dst, a, b },
                BinOp::Gt => Op::Gt { dst, a, b },
                BinOp::Lt => Op::Lt { dst, a, b },
            },
            Instr::Select { dst, cond, a, b } => Op::Select { dst, cond, a, b },
            Instr::SkipUnless { cmp: Cmp::Gt, a, b } => Op::SkipUnlessGt { a, b },
            Instr::SkipUnless { cmp: Cmp::Lt, a, b } => Op::SkipUnlessLt { a, b },
        }
    }
}

/// The registers an instruction reads.
fn reads(ins: &Instr) -> impl Iterator<Item = u8> {
    let (regs, n): ([u8; 3], usize) = match *ins {
        Instr::LoadInput { .. } | Instr::LoadConst { .. } => ([0; 3], 0),
        Instr::Mov { a, .. } | Instr::Unary { a, .. } => ([a, 0, 0], 1),
        Instr::Binary { a, b, .. } | Instr::SkipUnless { a, b, .. } => ([a, b, 0], 2),
        Instr::Select { cond, a, b, .. } => ([cond, a, b], 3),
    };
    regs.into_iter().take(n)
}

/// The register an instruction writes, if any.
fn writes(ins: &Instr) -> Option<u8> {
    match *ins {
        Instr::LoadInput { dst, .. }
        | Instr::LoadConst { dst, .. }
        | Instr::Mov { dst, .. }
        | Instr::Unary { dst, .. }
        | Instr::Binary { dst, .. }
        | Instr::Select { dst, .. } => Some(dst),
        Instr::SkipUnless { .. } => None,
    }
}

/// The registers that must be cleared before each call: those that some run of `program` may read (as an
/// operand or an output) before writing them, and that some instruction does write, so a previous call may
/// have left a value there.
///
/// A skip only ever steps over the instruction right after it, so an instruction runs on every call unless
/// a skip precedes it; only writes by such unconditional instructions count as done for later reads. A
/// register that no instruction writes keeps the 0.0 it was created with forever and needs no clearing
/// (random and linear-GP programs read many such registers; clearing them cost ~3 ns per call).
fn registers_read_before_written(program: &Program) -> Box<[u8]> {
    let mut written = [false; 256];
    let mut ever_written = [false; 256];
    let mut read_early = [false; 256];
    let mut after_skip = false;
    for ins in &program.code {
        for a in reads(ins) {
            read_early[a as usize] |= !written[a as usize];
        }
        if let Some(dst) = writes(ins) {
            ever_written[dst as usize] = true;
            written[dst as usize] |= !after_skip;
        }
        after_skip = matches!(ins, Instr::SkipUnless { .. });
    }
    for &o in &program.outputs {
        read_early[o as usize] |= !written[o as usize];
    }
    (0..=255u8)
        .filter(|&r| read_early[r as usize] && ever_written[r as usize])
        .collect()
}

/// A program prepared for execution, with its register file.
#[derive(Clone, Debug)]
pub struct Vm {
    /// The flattened instructions.
    ops: Box<[Op]>,
    /// The register file; only the first `n_regs` are ever touched by a valid program.
    regs: Box<[f64; 256]>,
    /// Registers that may be read before this call writes them and that the program writes somewhere,
    /// cleared at the start of each call; every other read sees a value written earlier in the same call or
    /// a register nothing ever writes (still 0.0), so all reads see what they would if every register
    /// started at 0.0.
    zero: Box<[u8]>,
    /// The program's input count.
    n_inputs: usize,
    /// The output registers, in order.
    outputs: Box<[u8]>,
    /// How the outputs become an action.
    action: ActionKind,
}

impl Vm {
    /// Prepares `program` for execution. The program should have passed [`Program::validate`] or come from
    /// [`Program::decode`]; an invalid one cannot corrupt memory but may panic in [`Vm::eval`] (an input
    /// index beyond the inputs given).
    pub fn new(program: &Program) -> Vm {
        Vm {
            ops: program.code.iter().map(Op::from_instr).collect(),
            regs: Box::new([0.0; 256]),
            zero: registers_read_before_written(program),
            n_inputs: usize::from(program.n_inputs),
            outputs: program.outputs.clone().into_boxed_slice(),
            action: program.action,
        }
    }

    /// Number of outputs each call writes.
    pub fn n_outputs(&self) -> usize {
        self.outputs.len()
    }

    /// Number of inputs each call reads.
    pub fn n_inputs(&self) -> usize {
        self.n_inputs
    }

    /// How the outputs become an action.
    pub fn action_kind(&self) -> ActionKind {
        self.action
    }

    /// Runs the program once: registers start at 0.0, `inputs` are the observation, and the output registers
    /// are copied to `outputs`. Does not allocate.
    ///
    /// # Panics
    /// If `inputs.len() != self.n_inputs()` or `outputs.len() != self.n_outputs()` (the episode runner
    /// guarantees both through `check_env_fit`).
    pub fn eval(&mut self, inputs: &[f64], outputs: &mut [f64]) {
        assert_eq!(
            inputs.len(),
            self.n_inputs,
            "VM given {} inputs, program reads {}",
            inputs.len(),
            self.n_inputs
        );
        assert_eq!(
            outputs.len(),
            self.outputs.len(),
            "VM given room for {} outputs, program writes {}",
            outputs.len(),
            self.outputs.len()
        );
        let r: &mut [f64; 256] = &mut self.regs;
        for &z in self.zero.iter() {
            r[z as usize] = 0.0;
        }
        let ops: &[Op] = &self.ops;
        let mut pc = 0usize;
        // `u8` operands index a 256-entry array: the compiler drops those bounds checks, and `get` is the
        // loop's only other check.
        while let Some(&op) = ops.get(pc) {
            pc += 1;
            match op {
                Op::LoadInput { dst, input } => r[dst as usize] = inputs[input as usize],
                Op::LoadConst { dst, value } => r[dst as usize] = value,
                Op::Mov { dst, a } => r[dst as usize] = r[a as usize],
                Op::Add { dst, a, b } => r[dst as usize] = r[a as usize] + r[b as usize],
                Op::Sub { dst, a, b } => r[dst as usize] = r[a as usize] - r[b as usize],
                Op::Mul { dst, a, b } => r[dst as usize] = r[a as usize] * r[b as usize],
                Op::Div { dst, a, b } => r[dst as usize] = protected_div(r[a as usize], r[b as usize]),
                Op::Min { dst, a, b } => r[dst as usize] = min_op(r[a as usize], r[b as usize]),
                Op::Max { dst, a, b } => r[dst as usize] = max_op(r[a as usize], r[b as usize]),
                Op::Gt { dst, a, b } => r[dst as usize] = truth(r[a as usize] > r[b as usize]),
                Op::Lt { dst, a, b } => r[dst as usize] = truth(r[a as usize] < r[b as usize]),
                Op::Neg { dst, a } => r[dst as usize] = -r[a as usize],
                Op::Abs { dst, a } => r[dst as usize] = r[a as usize].abs(),
                Op::Exp { dst, a } => r[dst as usize] = protected_exp(r[a as usize]),
                Op::Log { dst, a } => r[dst as usize] = protected_log(r[a as usize]),
                Op::Sin { dst, a } => r[dst as usize] = r[a as usize].sin(),
                Op::Cos { dst, a } => r[dst as usize] = r[a as usize].cos(),
                Op::Tanh { dst, a } => r[dst as usize] = r[a as usize].tanh(),
                Op::Select { dst, cond, a, b } => {
                    r[dst as usize] = if r[cond as usize] > 0.0 {
                        r[a as usize]
                    } else {
                        r[b as usize]
                    }
                }
                // A false comparison (NaN included) steps over the next instruction; past the end that is a
                // no-op because the loop condition ends it.
                Op::SkipUnlessGt { a, b } => {
                    let holds = r[a as usize] > r[b as usize];
                    pc += usize::from(!holds);
                }
                Op::SkipUnlessLt { a, b } => {
                    let holds = r[a as usize] < r[b as usize];
                    pc += usize::from(!holds);
                }
            }
        }
        for (out, &reg) in outputs.iter_mut().zip(self.outputs.iter()) {
            *out = r[reg as usize];
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn prog(n_regs: u8, outputs: Vec<u8>, code: Vec<Instr>) -> Program {
        Program {
            n_inputs: 2,
            n_regs,
            action: ActionKind::Continuous,
            outputs,
            code,
        }
    }

    #[test]
    fn registers_are_cleared_between_calls() {
        // r0 += input 0 each call would accumulate if registers kept their values.
        let p = prog(
            2,
            vec![0],
            vec![
                Instr::LoadInput { dst: 1, input: 0 },
                Instr::Binary {
                    op: BinOp::Add,
                    dst: 0,
                    a: 0,
                    b: 1,
                },
            ],
        );
        let mut vm = Vm::new(&p);
        let mut out = [0.0];
        vm.eval(&[3.0, 0.0], &mut out);
        vm.eval(&[3.0, 0.0], &mut out);
        assert_eq!(out, [3.0]);
    }

    #[test]
    fn skip_steps_over_exactly_one_instruction() {
        let p = prog(
            3,
            vec![1, 2],
            vec![
                Instr::LoadInput { dst: 0, input: 0 },
                Instr::SkipUnless {
                    cmp: Cmp::Gt,
                    a: 0,
                    b: 2,
                },
                Instr::LoadConst { dst: 1, value: 5.0 },
                Instr::LoadConst { dst: 2, value: 7.0 },
            ],
        );
        let mut vm = Vm::new(&p);
        let mut out = [0.0; 2];
        vm.eval(&[1.0, 0.0], &mut out);
        assert_eq!(out, [5.0, 7.0]);
        vm.eval(&[-1.0, 0.0], &mut out);
        assert_eq!(out, [0.0, 7.0]);
        vm.eval(&[f64::NAN, 0.0], &mut out);
        assert_eq!(out, [0.0, 7.0]);
    }

    #[test]
    fn only_registers_read_before_an_unconditional_write_are_cleared() {
        let p = prog(
            6,
            vec![0, 4, 5],
            vec![
                Instr::LoadInput { dst: 0, input: 0 },
                // r1 read before any write.
                Instr::Binary {
                    op: BinOp::Add,
                    dst: 2,
                    a: 0,
                    b: 1,
                },
                Instr::SkipUnless {
                    cmp: Cmp::Gt,
                    a: 0,
                    b: 1,
                },
                // A guarded write does not count: r3 is read next, and may still be unwritten.
                Instr::LoadConst { dst: 3, value: 1.0 },
                Instr::Mov { dst: 4, a: 3 },
            ],
        );
        // r1 and r5 (an output) are read early too, but nothing writes them: they stay 0.0 without clearing.
        assert_eq!(&*registers_read_before_written(&p), &[3]);
        // And the VM behaves as if everything started at zero, call after call.
        let mut vm = Vm::new(&p);
        let mut out = [0.0; 3];
        vm.eval(&[2.0, 0.0], &mut out);
        assert_eq!(out, [2.0, 1.0, 0.0]);
        // The guarded write is skipped now: r3 must read 0.0 again, not the last call's 1.0.
        vm.eval(&[-2.0, 0.0], &mut out);
        assert_eq!(out, [-2.0, 0.0, 0.0]);
        vm.eval(&[5.0, 0.0], &mut out);
        assert_eq!(out, [5.0, 1.0, 0.0]);
    }

    #[test]
    fn protected_operators_hit_their_fallbacks() {
        assert_eq!(protected_div(1.0, 1e-4), DIV_FALLBACK);
        assert_eq!(protected_div(1.0, -0.0), DIV_FALLBACK);
        assert_eq!(protected_div(1.0, f64::NAN), DIV_FALLBACK);
        assert_eq!(protected_div(1.0, 2.0), 0.5);
        assert_eq!(protected_exp(32.0), EXP_FALLBACK);
        assert_eq!(protected_exp(-32.0), EXP_FALLBACK);
        assert_eq!(protected_exp(f64::NAN), EXP_FALLBACK);
        assert_eq!(protected_exp(0.0), 1.0);
        assert_eq!(protected_log(1e-5), LOG_FALLBACK);
        assert_eq!(protected_log(0.0), LOG_FALLBACK);
        assert_eq!(protected_log(f64::NAN), LOG_FALLBACK);
        assert_eq!(protected_log(-1.0), 0.0);
        assert_eq!(min_op(-0.0, 0.0).to_bits(), 0.0f64.to_bits());
        assert_eq!(max_op(f64::NAN, 1.0), 1.0);
        assert!(max_op(1.0, f64::NAN).is_nan());
    }

    #[test]
    #[should_panic(expected = "VM given 1 inputs, program reads 2")]
    fn wrong_input_count_panics_with_a_message() {
        let p = prog(1, vec![0], vec![]);
        Vm::new(&p).eval(&[1.0], &mut [0.0]);
    }
}
