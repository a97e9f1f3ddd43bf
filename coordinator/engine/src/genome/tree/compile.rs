//! Compilation of a team of trees to policy bytecode (`worker/src/bytecode`): tree `k` leaves its value in
//! register `k`, the program's output `k`. Each tree is first simplified (exact rewrites only, constant
//! subtrees folded with the protected semantics, see [`super::simplify`]), so the compiled value equals the
//! tree's [`Tree::eval`] bit for bit. Registers follow Sethi–Ullman ordering: the child needing the most
//! registers is evaluated first, so a tree of height `h` needs at most `h + 1` registers (`2h + 1` with
//! `if` nodes) above its output register.

use gprl_core::bytecode::{ActionKind, BinOp, Instr, Program, UnOp};

use super::expr::Expr;
use super::node::{Node, Tree};
use super::simplify::simplify_tree;

/// Registers a program may use (`n_regs` is a byte).
const MAX_REGS: usize = 255;

/// Why a team cannot be compiled.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum CompileError {
    /// A team needs at least one tree.
    #[error("the team has no trees")]
    NoTrees,
    /// Discrete-2 policies have exactly one output.
    #[error("a discrete-2 policy needs exactly 1 tree, the team has {trees}")]
    Discrete2NeedsOneTree {
        /// Trees in the team.
        trees: usize,
    },
    /// More outputs than the format's output count byte holds.
    #[error("{trees} trees exceed the {MAX_REGS} outputs a program can have")]
    TooManyTrees {
        /// Trees in the team.
        trees: usize,
    },
    /// More observation dimensions than the format's u16 input count.
    #[error("{n_inputs} inputs exceed the bytecode's limit of 65535")]
    TooManyInputs {
        /// The requested input count.
        n_inputs: usize,
    },
    /// A variable reads past the observation.
    #[error("tree {tree} reads input {input}, but the policy has only {n_inputs} inputs")]
    InputOutOfRange {
        /// Index of the tree in the team.
        tree: usize,
        /// The variable's index.
        input: u16,
        /// The policy's input count.
        n_inputs: usize,
    },
    /// The team needs more registers than a program has.
    #[error("the team needs {needed} registers, more than the {MAX_REGS} a program can have")]
    TooManyRegisters {
        /// Registers the team would need.
        needed: usize,
    },
}

/// Compiles one tree per output into a program reading `n_inputs` observations.
pub fn compile_team(trees: &[Tree], n_inputs: usize, action: ActionKind) -> Result<Program, CompileError> {
    if trees.is_empty() {
        return Err(CompileError::NoTrees);
    }
    if action == ActionKind::Discrete2 && trees.len() != 1 {
        return Err(CompileError::Discrete2NeedsOneTree { trees: trees.len() });
    }
    if trees.len() > MAX_REGS {
        return Err(CompileError::TooManyTrees { trees: trees.len() });
    }
    let n_inputs16 = u16::try_from(n_inputs).map_err(|_| CompileError::TooManyInputs { n_inputs })?;
    let mut code = Vec::new();
    let mut n_regs = trees.len();
    for (k, tree) in trees.iter().enumerate() {
        if let Some(input) = tree.max_input()
            && usize::from(input) >= n_inputs
        {
            return Err(CompileError::InputOutOfRange {
                tree: k,
                input,
                n_inputs,
            });
        }
        let e = Expr::from_tree(&simplify_tree(tree));
        let needed = k + need(&e);
        if needed > MAX_REGS {
            return Err(CompileError::TooManyRegisters { needed });
        }
        n_regs = n_regs.max(needed);
        emit(&e, k as u8, &mut code);
    }
    Ok(Program {
        n_inputs: n_inputs16,
        n_regs: n_regs as u8,
        action,
        outputs: (0..trees.len() as u8).collect(),
        code,
    })
}

/// Registers needed to evaluate `e` (Sethi–Ullman number generalised to any arity: children sorted by
/// decreasing need, the `j`-th of them evaluated with `j` earlier results held).
fn need(e: &Expr) -> usize {
    match e {
        Expr::Var(_) | Expr::Const(_) => 1,
        Expr::Op(_, args) => {
            let mut needs: Vec<usize> = args.iter().map(need).collect();
            needs.sort_unstable_by(|a, b| b.cmp(a));
            needs.iter().enumerate().map(|(j, n)| n + j).max().unwrap_or(1)
        }
    }
}

/// Emits code leaving `e`'s value in register `base`, using only registers `base..base + need(e)`.
fn emit(e: &Expr, base: u8, code: &mut Vec<Instr>) {
    match e {
        Expr::Var(input) => code.push(Instr::LoadInput {
            dst: base,
            input: *input,
        }),
        Expr::Const(value) => code.push(Instr::LoadConst {
            dst: base,
            value: *value,
        }),
        Expr::Op(op, args) => {
            // Evaluation order: biggest need first (stable, so ties keep argument order).
            let mut order: Vec<usize> = (0..args.len()).collect();
            order.sort_by_key(|&i| std::cmp::Reverse(need(&args[i])));
            let mut reg = [0u8; 3];
            for (j, &i) in order.iter().enumerate() {
                let r = base + j as u8;
                emit(&args[i], r, code);
                reg[i] = r;
            }
            let dst = base;
            code.push(match op {
                Node::Add => Instr::Binary {
                    op: BinOp::Add,
                    dst,
                    a: reg[0],
                    b: reg[1],
                },
                Node::Sub => Instr::Binary {
                    op: BinOp::Sub,
                    dst,
                    a: reg[0],
                    b: reg[1],
                },
                Node::Mul => Instr::Binary {
                    op: BinOp::Mul,
                    dst,
                    a: reg[0],
                    b: reg[1],
                },
                Node::Div => Instr::Binary {
                    op: BinOp::Div,
                    dst,
                    a: reg[0],
                    b: reg[1],
                },
                Node::If => Instr::Select {
                    dst,
                    cond: reg[0],
                    a: reg[1],
                    b: reg[2],
                },
                Node::Exp => Instr::Unary {
                    op: UnOp::Exp,
                    dst,
                    a: reg[0],
                },
                Node::Log => Instr::Unary {
                    op: UnOp::Log,
                    dst,
                    a: reg[0],
                },
                Node::Sin => Instr::Unary {
                    op: UnOp::Sin,
                    dst,
                    a: reg[0],
                },
                Node::Var(_) | Node::Const(_) => unreachable!("terminals are not Expr::Op"),
            });
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tree(text: &str) -> Tree {
        text.parse().unwrap()
    }

    #[test]
    fn registers_follow_sethi_ullman() {
        // A full binary tree of height h needs h + 1 registers; a left-deep chain needs 2. (Products: the
        // simplifier keeps `x·x` but turns `x + x` into `2·x`.)
        let mut full = "x0".to_string();
        for _ in 0..17 {
            full = format!("mul({full}, {full})");
        }
        let check = |t: &Tree, regs: u8| {
            let p = compile_team(std::slice::from_ref(t), 5, ActionKind::Continuous).unwrap();
            assert_eq!(p.n_regs, regs, "{t}");
        };
        check(&tree(&full), 18);
        check(&tree("add(add(add(add(x0, x0), x0), x0), x0)"), 2);
        // The right-deep chain is evaluated right child first, so it needs 2 as well.
        check(&tree("add(x0, add(x0, add(x0, add(x0, x0))))"), 2);
        check(&tree("if(x0, x1, if(x2, x3, x4))"), 3);
        check(&tree("x0"), 1);
    }

    #[test]
    fn code_shape_and_folding() {
        let p = compile_team(
            &[tree("mul(x1, 2)"), tree("if(1, x0, div(x0, x1))")],
            2,
            ActionKind::DiscreteN,
        )
        .unwrap();
        assert_eq!(p.outputs, vec![0, 1]);
        assert_eq!(p.n_inputs, 2);
        assert_eq!(p.n_regs, 2); // Tree 0 uses registers 0 and 1; tree 1, folded to one load, register 1.
        assert_eq!(
            p.code,
            vec![
                Instr::LoadInput { dst: 0, input: 1 },
                Instr::LoadConst { dst: 1, value: 2.0 },
                Instr::Binary {
                    op: BinOp::Mul,
                    dst: 0,
                    a: 0,
                    b: 1
                },
                Instr::LoadInput { dst: 1, input: 0 },
            ]
        );
        let folded = compile_team(&[tree("add(exp(2), 1)")], 0, ActionKind::Discrete2).unwrap();
        assert_eq!(
            folded.code,
            vec![Instr::LoadConst {
                dst: 0,
                value: 2f64.exp() + 1.0
            }]
        );
    }

    #[test]
    fn uncompilable_teams_are_errors() {
        let check = |trees: &[Tree], n_inputs: usize, kind: ActionKind, expect: CompileError| {
            assert_eq!(compile_team(trees, n_inputs, kind), Err(expect));
        };
        check(&[], 1, ActionKind::Continuous, CompileError::NoTrees);
        check(
            &[tree("x0"), tree("x0")],
            1,
            ActionKind::Discrete2,
            CompileError::Discrete2NeedsOneTree { trees: 2 },
        );
        check(
            &[tree("x0"), tree("x3")],
            3,
            ActionKind::DiscreteN,
            CompileError::InputOutOfRange {
                tree: 1,
                input: 3,
                n_inputs: 3,
            },
        );
        check(
            &[tree("x0")],
            70_000,
            ActionKind::Continuous,
            CompileError::TooManyInputs { n_inputs: 70_000 },
        );
        let many = vec![tree("x0"); 256];
        check(
            &many,
            1,
            ActionKind::Continuous,
            CompileError::TooManyTrees { trees: 256 },
        );
        // 243 single-load outputs, then one full binary tree of height 12 needing 13 registers of its own.
        let mut full = "x0".to_string();
        for _ in 0..12 {
            full = format!("mul({full}, {full})");
        }
        let mut trees = vec![tree("x0"); 243];
        trees.push(tree(&full));
        let needed = 243 + 13;
        check(
            &trees,
            1,
            ActionKind::Continuous,
            CompileError::TooManyRegisters { needed },
        );
    }
}
