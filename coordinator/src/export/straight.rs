//! A validated bytecode program as straight-line code: the one lowering every exported language renders.
//!
//! The lowering walks the instructions once, knowing for each register what it holds: a constant (every
//! register starts at `0.0`, and `LOAD_CONST` and operations on constants give constants, folded here with the
//! VM's own operators), an observation (`LOAD_INPUT`: no variable, the reader sees the observation's name), or
//! its own variable (anything computed from an observation). Only what depends on the observation becomes a
//! statement, so the code is short, and no compiler folds a libm call on a constant its own way (GCC folds
//! `exp(2.0)` with a correctly rounded library, glibc need not give the same bits).
//!
//! Skips become conditions. Instruction `k + 1` after a skip `k` runs when `k` itself did not run or its
//! comparison holds (`docs/bytecode.md`, execution rule 2), so for a chain of skips the condition of the
//! instruction after it is `not (condition of k) or comparison k`; skips write nothing, so every comparison
//! of a chain still reads what it read when the guarded instruction runs. A comparison of two constants is
//! decided here. A guarded write keeps the register's old value when its condition fails, so a register
//! that held a constant or an observation is first given that value as a variable.
//!
//! [`Straight::eval`] runs the lowered code directly; the tests check it against the VM on random programs,
//! so the lowering itself is checked apart from any language.

use gprl_core::bytecode::vm::{protected_div, protected_exp, protected_log};
use gprl_core::bytecode::{ActionKind, BinOp, Cmp, Instr, Program, UnOp};

/// What a register holds at one point of the program, as an operand of the code.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Value {
    /// A constant (finite or not: folding may give ±inf or NaN).
    Const(f64),
    /// Observation `i`, unchanged.
    Input(u16),
    /// The variable of register `r`.
    Reg(u8),
}

impl Value {
    /// True for the same operand (constants compared by their bits, so `-0.0` is not `0.0`).
    fn same(self, other: Value) -> bool {
        match (self, other) {
            (Value::Const(a), Value::Const(b)) => a.to_bits() == b.to_bits(),
            (a, b) => a == b,
        }
    }
}

/// The right-hand side of an assignment.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Expr {
    /// A copy of a value.
    Value(Value),
    /// `op(a)`.
    Unary(UnOp, Value),
    /// `op(a, b)`.
    Binary(BinOp, Value, Value),
    /// `a` if `cond > 0`, else `b`.
    Select(Value, Value, Value),
}

/// A condition under which a guarded assignment runs.
#[derive(Clone, Debug, PartialEq)]
pub enum Cond {
    /// `a > b` or `a < b` (false with NaN).
    Cmp(Cmp, Value, Value),
    /// `not c`.
    Not(Box<Cond>),
    /// `a or b`.
    Or(Box<Cond>, Box<Cond>),
}

/// One statement.
#[derive(Clone, Debug, PartialEq)]
pub enum Stmt {
    /// `r<dst> = expr`.
    Set {
        /// The register written.
        dst: u8,
        /// Its new value.
        expr: Expr,
    },
    /// `r<dst> = before; if cond { r<dst> = expr }`: `before` is what the register held (its own variable
    /// when it already had one, which then needs no assignment).
    SetIf {
        /// When the assignment runs.
        cond: Cond,
        /// The register written.
        dst: u8,
        /// Its value before the statement.
        before: Value,
        /// Its value when the condition holds.
        expr: Expr,
    },
}

/// A program as straight-line code.
#[derive(Clone, Debug, PartialEq)]
pub struct Straight {
    /// Observation dimensions.
    pub n_inputs: usize,
    /// How the outputs become an action.
    pub action: ActionKind,
    /// The statements, in order.
    pub stmts: Vec<Stmt>,
    /// The outputs, in order.
    pub outputs: Vec<Value>,
}

/// The execution state of the next instruction.
#[derive(Clone, Debug)]
enum Runs {
    /// It runs.
    Always,
    /// It never runs (a skip of constants that fails).
    Never,
    /// It runs when the condition holds.
    When(Cond),
}

/// The VM's `MIN`: `a` if `a < b`, else `b`.
pub fn vm_min(a: f64, b: f64) -> f64 {
    if a < b { a } else { b }
}

/// The VM's `MAX`: `a` if `a > b`, else `b`.
pub fn vm_max(a: f64, b: f64) -> f64 {
    if a > b { a } else { b }
}

/// A unary operation as the VM computes it.
pub fn unary(op: UnOp, a: f64) -> f64 {
    match op {
        UnOp::Neg => -a,
        UnOp::Abs => a.abs(),
        UnOp::Exp => protected_exp(a),
        UnOp::Log => protected_log(a),
        UnOp::Sin => a.sin(),
        UnOp::Cos => a.cos(),
        UnOp::Tanh => a.tanh(),
    }
}

/// A binary operation as the VM computes it.
pub fn binary(op: BinOp, a: f64, b: f64) -> f64 {
    let truth = |holds: bool| if holds { 1.0 } else { 0.0 };
    match op {
        BinOp::Add => a + b,
        BinOp::Sub => a - b,
        BinOp::Mul => a * b,
        BinOp::Div => protected_div(a, b),
        BinOp::Min => vm_min(a, b),
        BinOp::Max => vm_max(a, b),
        BinOp::Gt => truth(a > b),
        BinOp::Lt => truth(a < b),
    }
}

/// A comparison as the VM computes it.
pub fn compare(cmp: Cmp, a: f64, b: f64) -> bool {
    match cmp {
        Cmp::Gt => a > b,
        Cmp::Lt => a < b,
    }
}

impl Straight {
    /// Lowers a validated program (see the module doc).
    pub fn lower(program: &Program) -> Straight {
        let mut held = [Value::Const(0.0); 256];
        let mut stmts = Vec::new();
        let mut runs = Runs::Always;
        for ins in &program.code {
            let this = std::mem::replace(&mut runs, Runs::Always);
            let cond = match this {
                // Not executed: a skipped skip has no effect, a skipped write writes nothing.
                Runs::Never => continue,
                Runs::Always => None,
                Runs::When(c) => Some(c),
            };
            if let Instr::SkipUnless { cmp, a, b } = *ins {
                let (a, b) = (held[a as usize], held[b as usize]);
                let holds = match (a, b) {
                    (Value::Const(x), Value::Const(y)) => Runs::from_bool(compare(cmp, x, y)),
                    _ => Runs::When(Cond::Cmp(cmp, a, b)),
                };
                runs = match cond {
                    None => holds,
                    // Runs when this skip did not run, or it ran and its comparison holds.
                    Some(prev) => match holds {
                        Runs::Always => Runs::Always,
                        Runs::Never => Runs::When(Cond::Not(Box::new(prev))),
                        Runs::When(c) => Runs::When(Cond::Or(Box::new(Cond::Not(Box::new(prev))), Box::new(c))),
                    },
                };
                continue;
            }
            let (dst, expr) = Self::expr(ins, &held);
            let expr = Self::decide(expr);
            let folded = Self::fold(expr);
            let before = held[dst as usize];
            match cond {
                None => match folded {
                    // A constant or an observation needs no variable.
                    Some(v) => held[dst as usize] = v,
                    None => {
                        stmts.push(Stmt::Set { dst, expr });
                        held[dst as usize] = Value::Reg(dst);
                    }
                },
                Some(cond) => {
                    // Writing what the register already holds changes nothing.
                    let copies_itself = matches!(expr, Expr::Value(v) if v.same(before));
                    if copies_itself || folded.is_some_and(|v| v.same(before)) {
                        continue;
                    }
                    let expr = folded.map_or(expr, Expr::Value);
                    stmts.push(Stmt::SetIf {
                        cond,
                        dst,
                        before,
                        expr,
                    });
                    held[dst as usize] = Value::Reg(dst);
                }
            }
        }
        Straight {
            n_inputs: usize::from(program.n_inputs),
            action: program.action,
            stmts,
            outputs: program.outputs.iter().map(|&r| held[r as usize]).collect(),
        }
    }

    /// The register an assignment writes and its right-hand side over what the registers hold.
    fn expr(ins: &Instr, held: &[Value; 256]) -> (u8, Expr) {
        let v = |r: u8| held[r as usize];
        match *ins {
            Instr::LoadInput { dst, input } => (dst, Expr::Value(Value::Input(input))),
            Instr::LoadConst { dst, value } => (dst, Expr::Value(Value::Const(value))),
            Instr::Mov { dst, a } => (dst, Expr::Value(v(a))),
            Instr::Unary { op, dst, a } => (dst, Expr::Unary(op, v(a))),
            Instr::Binary { op, dst, a, b } => (dst, Expr::Binary(op, v(a), v(b))),
            Instr::Select { dst, cond, a, b } => (dst, Expr::Select(v(cond), v(a), v(b))),
            Instr::SkipUnless { .. } => unreachable!("skips are conditions"),
        }
    }

    /// A select whose condition is a constant is a copy of the side it picks.
    fn decide(expr: Expr) -> Expr {
        match expr {
            Expr::Select(Value::Const(c), a, b) => Expr::Value(if c > 0.0 { a } else { b }),
            e => e,
        }
    }

    /// The expression as a value that needs no statement: a constant or observation copied, or an operation
    /// on constants computed as the VM computes it. A copy of a variable is a statement (the variable may be
    /// assigned again later).
    fn fold(expr: Expr) -> Option<Value> {
        let c = |v: Value| match v {
            Value::Const(x) => Some(x),
            _ => None,
        };
        match expr {
            Expr::Value(v @ (Value::Const(_) | Value::Input(_))) => Some(v),
            Expr::Value(Value::Reg(_)) => None,
            Expr::Unary(op, a) => Some(Value::Const(unary(op, c(a)?))),
            Expr::Binary(op, a, b) => Some(Value::Const(binary(op, c(a)?, c(b)?))),
            Expr::Select(..) => None,
        }
    }

    /// Runs the code on one observation (registers the code never assigned are never read).
    pub fn eval(&self, obs: &[f64]) -> Vec<f64> {
        let mut regs = [0.0f64; 256];
        let value = |regs: &[f64; 256], v: Value| match v {
            Value::Const(x) => x,
            Value::Input(i) => obs[usize::from(i)],
            Value::Reg(r) => regs[r as usize],
        };
        let expr = |regs: &[f64; 256], e: Expr| match e {
            Expr::Value(a) => value(regs, a),
            Expr::Unary(op, a) => unary(op, value(regs, a)),
            Expr::Binary(op, a, b) => binary(op, value(regs, a), value(regs, b)),
            Expr::Select(c, a, b) => {
                if value(regs, c) > 0.0 {
                    value(regs, a)
                } else {
                    value(regs, b)
                }
            }
        };
        fn holds(regs: &[f64; 256], c: &Cond, value: &dyn Fn(&[f64; 256], Value) -> f64) -> bool {
            match c {
                Cond::Cmp(cmp, a, b) => compare(*cmp, value(regs, *a), value(regs, *b)),
                Cond::Not(c) => !holds(regs, c, value),
                Cond::Or(a, b) => holds(regs, a, value) || holds(regs, b, value),
            }
        }
        for s in &self.stmts {
            match s {
                Stmt::Set { dst, expr: e } => regs[*dst as usize] = expr(&regs, *e),
                Stmt::SetIf {
                    cond,
                    dst,
                    before,
                    expr: e,
                } => {
                    regs[*dst as usize] = value(&regs, *before);
                    if holds(&regs, cond, &value) {
                        regs[*dst as usize] = expr(&regs, *e);
                    }
                }
            }
        }
        self.outputs.iter().map(|&v| value(&regs, v)).collect()
    }

    /// The observation indices the code reads, ascending.
    pub fn inputs_read(&self) -> Vec<u16> {
        let mut seen = std::collections::BTreeSet::new();
        let mut see = |v: Value| {
            if let Value::Input(i) = v {
                seen.insert(i);
            }
        };
        fn cond_values(c: &Cond, see: &mut dyn FnMut(Value)) {
            match c {
                Cond::Cmp(_, a, b) => {
                    see(*a);
                    see(*b);
                }
                Cond::Not(c) => cond_values(c, see),
                Cond::Or(a, b) => {
                    cond_values(a, see);
                    cond_values(b, see);
                }
            }
        }
        let expr_values = |e: &Expr, see: &mut dyn FnMut(Value)| match *e {
            Expr::Value(a) | Expr::Unary(_, a) => see(a),
            Expr::Binary(_, a, b) => {
                see(a);
                see(b);
            }
            Expr::Select(c, a, b) => {
                see(c);
                see(a);
                see(b);
            }
        };
        for s in &self.stmts {
            match s {
                Stmt::Set { expr, .. } => expr_values(expr, &mut see),
                Stmt::SetIf { cond, before, expr, .. } => {
                    see(*before);
                    cond_values(cond, &mut see);
                    expr_values(expr, &mut see);
                }
            }
        }
        for &o in &self.outputs {
            see(o);
        }
        seen.into_iter().collect()
    }

    /// The registers the code assigns, ascending (the variables a language must declare).
    pub fn assigned(&self) -> Vec<u8> {
        let mut regs: Vec<u8> = self
            .stmts
            .iter()
            .map(|s| match s {
                Stmt::Set { dst, .. } | Stmt::SetIf { dst, .. } => *dst,
            })
            .collect();
        regs.sort_unstable();
        regs.dedup();
        regs
    }
}

impl Runs {
    /// A decided comparison.
    fn from_bool(holds: bool) -> Runs {
        if holds { Runs::Always } else { Runs::Never }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use gprl_core::bytecode::Vm;
    use proptest::prelude::*;

    fn bits(v: &[f64]) -> Vec<u64> {
        // Every NaN is "NaN" (docs/bytecode.md): compare them as one.
        v.iter()
            .map(|x| if x.is_nan() { u64::MAX } else { x.to_bits() })
            .collect()
    }

    fn instr(n_regs: u8, n_inputs: u16) -> impl Strategy<Value = Instr> {
        let r = 0..n_regs;
        let consts = prop_oneof![
            Just(0.0),
            Just(-0.0),
            Just(1e-4),
            Just(-1e-5),
            Just(32.0),
            Just(1e300),
            -3.0f64..3.0,
        ];
        prop_oneof![
            (r.clone(), 0..n_inputs).prop_map(|(dst, input)| Instr::LoadInput { dst, input }),
            (r.clone(), consts).prop_map(|(dst, value)| Instr::LoadConst { dst, value }),
            (r.clone(), r.clone()).prop_map(|(dst, a)| Instr::Mov { dst, a }),
            (0..UnOp::ALL.len(), r.clone(), r.clone()).prop_map(|(k, dst, a)| Instr::Unary {
                op: UnOp::ALL[k],
                dst,
                a
            }),
            (0..BinOp::ALL.len(), r.clone(), r.clone(), r.clone()).prop_map(|(k, dst, a, b)| Instr::Binary {
                op: BinOp::ALL[k],
                dst,
                a,
                b
            }),
            (r.clone(), r.clone(), r.clone(), r.clone()).prop_map(|(dst, cond, a, b)| Instr::Select {
                dst,
                cond,
                a,
                b
            }),
            (any::<bool>(), r.clone(), r.clone()).prop_map(|(gt, a, b)| Instr::SkipUnless {
                cmp: if gt { Cmp::Gt } else { Cmp::Lt },
                a,
                b
            }),
        ]
    }

    fn program() -> impl Strategy<Value = Program> {
        (
            prop::collection::vec(instr(5, 3), 0..24),
            prop::collection::vec(0u8..5, 1..4),
        )
            .prop_map(|(code, outputs)| Program {
                n_inputs: 3,
                n_regs: 5,
                action: ActionKind::Continuous,
                outputs,
                code,
            })
    }

    fn obs() -> impl Strategy<Value = Vec<f64>> {
        let x = prop_oneof![
            Just(0.0),
            Just(-0.0),
            Just(f64::NAN),
            Just(f64::INFINITY),
            Just(-f64::INFINITY),
            Just(1e-4),
            Just(-32.0),
            -5.0f64..5.0,
        ];
        prop::collection::vec(x, 3)
    }

    proptest! {
        #![proptest_config(ProptestConfig { cases: 3000, ..ProptestConfig::default() })]
        #[test]
        fn lowered_code_computes_what_the_vm_computes(p in program(), inputs in prop::collection::vec(obs(), 4)) {
            let straight = Straight::lower(&p);
            let mut vm = Vm::new(&p);
            for x in &inputs {
                let mut out = vec![0.0; p.outputs.len()];
                vm.eval(x, &mut out);
                prop_assert_eq!(bits(&straight.eval(x)), bits(&out), "{:?} on {:?}: {:?}", p, x, straight);
            }
        }
    }

    #[test]
    fn constants_fold_and_a_decided_skip_drops_its_instruction() {
        let p = Program {
            n_inputs: 1,
            n_regs: 3,
            action: ActionKind::Continuous,
            outputs: vec![0, 1, 2],
            code: vec![
                Instr::LoadConst { dst: 0, value: 2.0 },
                Instr::Unary {
                    op: UnOp::Exp,
                    dst: 0,
                    a: 0,
                },
                // 0 < e^2: holds, so the next one runs.
                Instr::SkipUnless {
                    cmp: Cmp::Lt,
                    a: 1,
                    b: 0,
                },
                Instr::LoadInput { dst: 1, input: 0 },
                // r1 (the observation) > 0 is unknown: guarded.
                Instr::SkipUnless {
                    cmp: Cmp::Gt,
                    a: 1,
                    b: 2,
                },
                Instr::Binary {
                    op: BinOp::Add,
                    dst: 2,
                    a: 1,
                    b: 0,
                },
            ],
        };
        let s = Straight::lower(&p);
        let e2 = 2.0f64.exp();
        assert_eq!(
            s.stmts,
            vec![Stmt::SetIf {
                cond: Cond::Cmp(Cmp::Gt, Value::Input(0), Value::Const(0.0)),
                dst: 2,
                before: Value::Const(0.0),
                expr: Expr::Binary(BinOp::Add, Value::Input(0), Value::Const(e2)),
            }]
        );
        assert_eq!(s.outputs, vec![Value::Const(e2), Value::Input(0), Value::Reg(2)]);
        assert_eq!(s.inputs_read(), vec![0]);
        assert_eq!(s.assigned(), vec![2]);
    }
}
