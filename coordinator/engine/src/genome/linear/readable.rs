//! The readable form of a linear program: its effective code as straight-line assignments over the
//! observation names, comparisons shown as `if`, then the line that turns the output registers into the
//! action; and, when the effective code has no comparison and is small, the same policy as one expression per
//! output (printed by tree GP's formula printer after its exact simplification), on lines starting with `≡`.
//!
//! ```text
//! r0 = theta_dot · 3.1
//! if theta > 0.5:
//!   r0 = r0 + x
//! action = r0 > 0
//! ```

use gprl_core::envs::EnvSpec;

use super::{Instruction, LinearProgram, Op, Register};
use crate::genome::shape::Shape;
use crate::genome::tree::formula::{action_formula, format_constant};
use crate::genome::tree::{Node, Team, Tree};

/// A footnote for printed programs: how to read them.
pub(crate) const FORMULA_NOTE: &str = "r0, r1, ... are registers, 0 at the start of every step; lines run in order; \
                                `if a > b:` runs the indented line only when a > b (a chain of conditions is \
                                spelled out as one); a / b is a/b unless |b| <= 1e-4 (then 10000); exp(x) is e^x \
                                unless |x| >= 32 (then 100000); log(x) is ln|x| unless |x| <= 1e-5 (then 10000); \
                                lines starting with ≡ give the same policy as one expression";

/// Most nodes the one-expression form may have: beyond it the expression (whose shared subexpressions are
/// written out every time they are used) would be harder to read than the code.
pub(crate) const EXPRESSION_MAX_NODES: usize = 40;

/// The readable text of `p` in `env` (see the module doc).
pub(crate) fn formula(p: &LinearProgram, env: &EnvSpec, shape: &Shape) -> String {
    let names = &env.obs_names;
    let eff = p.effective();
    let kept: Vec<&Instruction> = p.code.iter().zip(&eff).filter(|(_, e)| **e).map(|(i, _)| i).collect();
    let mut lines = Vec::new();
    let mut written = vec![false; usize::from(p.calc)];
    // The condition under which the next instruction runs, for a chain of comparisons (`None`: it always runs).
    // Instruction k+1 after comparison k runs when comparison k was skipped or holds; comparison k is skipped
    // when the one before it ran and failed.
    let mut runs: Option<String> = None;
    for ins in kept {
        if ins.op.is_branch() {
            let cond = condition(p, ins, names);
            runs = Some(match runs {
                None => cond,
                Some(prev) => format!("not ({prev}) or {cond}"),
            });
            continue;
        }
        let text = format!("r{} = {}", ins.dst, assignment(p, ins, names));
        match runs.take() {
            None => lines.push(text),
            Some(cond) => {
                lines.push(format!("if {cond}:"));
                lines.push(format!("  {text}"));
            }
        }
        written[usize::from(ins.dst)] = true;
    }
    // An output register never written holds 0; a register's name needs no parentheses.
    let outputs: Vec<(String, bool)> = (0..usize::from(p.outputs))
        .map(|k| (if written[k] { format!("r{k}") } else { "0".to_string() }, false))
        .collect();
    lines.push(action_formula(&outputs, &env.action, shape.kind));
    if let Some(team) = one_expression(p) {
        for line in team.simplified().formula(names, &env.action, shape.kind).lines() {
            lines.push(format!("≡ {line}"));
        }
    }
    lines.join("\n")
}

/// The name of register `r`: `r<k>` for a calculation register, the observation's name, or the constant.
fn operand(p: &LinearProgram, r: u16, names: &[String]) -> String {
    match p.register(r) {
        Register::Calc(c) => format!("r{c}"),
        Register::Input(i) => names.get(usize::from(i)).cloned().unwrap_or_else(|| format!("x{i}")),
        Register::Const(k) => {
            let text = format_constant(p.constants[k]);
            if text.starts_with('-') {
                format!("({text})")
            } else {
                text
            }
        }
    }
}

/// The right-hand side of an assignment.
fn assignment(p: &LinearProgram, ins: &Instruction, names: &[String]) -> String {
    let a = operand(p, ins.a, names);
    let b = || operand(p, ins.b, names);
    match ins.op {
        Op::Add => format!("{a} + {}", b()),
        Op::Sub => format!("{a} - {}", b()),
        Op::Mul => format!("{a} · {}", b()),
        Op::Div => format!("{a} / {}", b()),
        Op::Exp => format!("exp({a})"),
        Op::Log => format!("log({a})"),
        Op::Sin => format!("sin({a})"),
        Op::IfGt | Op::IfLt => unreachable!("comparisons are conditions, not assignments"),
    }
}

/// A comparison's condition.
fn condition(p: &LinearProgram, ins: &Instruction, names: &[String]) -> String {
    let (a, b) = (operand(p, ins.a, names), operand(p, ins.b, names));
    match ins.op {
        Op::IfGt => format!("{a} > {b}"),
        Op::IfLt => format!("{a} < {b}"),
        _ => unreachable!("only comparisons are conditions"),
    }
}

/// The effective code as one tree per output, when it has no comparison and the trees have at most
/// [`EXPRESSION_MAX_NODES`] nodes in all: each calculation register holds the expression of its value
/// (0 before it is written), an instruction substitutes its operands' expressions. The operations have the
/// same protected semantics in both representations, so the trees compute the outputs exactly.
pub fn one_expression(p: &LinearProgram) -> Option<Team> {
    let eff = p.effective();
    let mut regs: Vec<Vec<Node>> = vec![vec![Node::Const(0.0)]; usize::from(p.calc)];
    for (ins, _) in p.code.iter().zip(&eff).filter(|(_, e)| **e) {
        let value = |r: u16| match p.register(r) {
            Register::Calc(c) => regs[usize::from(c)].clone(),
            Register::Input(i) => vec![Node::Var(i)],
            Register::Const(k) => vec![Node::Const(p.constants[k])],
        };
        let node = match ins.op {
            Op::Add => Node::Add,
            Op::Sub => Node::Sub,
            Op::Mul => Node::Mul,
            Op::Div => Node::Div,
            Op::Exp => Node::Exp,
            Op::Log => Node::Log,
            Op::Sin => Node::Sin,
            Op::IfGt | Op::IfLt => return None,
        };
        let mut nodes = vec![node];
        nodes.extend(value(ins.a));
        if ins.op.reads_b() {
            nodes.extend(value(ins.b));
        }
        if nodes.len() > EXPRESSION_MAX_NODES {
            return None;
        }
        regs[usize::from(ins.dst)] = nodes;
    }
    let trees: Vec<Tree> = regs
        .into_iter()
        .take(usize::from(p.outputs))
        .map(Tree::new)
        .collect::<Result<_, _>>()
        .ok()?;
    let total: usize = trees.iter().map(Tree::len).sum();
    (total <= EXPRESSION_MAX_NODES).then_some(Team { trees })
}
