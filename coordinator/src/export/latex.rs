//! The formula as LaTeX (math mode, no `$`), from the genome: the notation of `gprl show`'s formula set as
//! mathematics.
//!
//! Observations are `\mathit{name}`, `·` is `\cdot`, `a / b` is `\frac{a}{b}`, `log(x)` (which is `ln|x|`)
//! is `\ln\left|x\right|`, `if(c > 0, a, b)` is a `cases` block; constants have the formula's 4 significant
//! digits, in exponent form as `m \cdot 10^{e}`. Parentheses follow the formula's rules (`+` and `·`
//! associative, the right operand of `-` and of `·` bracketed when it is a sum or starts with a minus). The
//! protected operators keep their meaning (the file's comment says so): this is for reading; the exported
//! code is what computes.

use gprl_core::bytecode::ActionKind;
use gprl_core::envs::{ActionSpace, EnvSpec};

use gprl_engine::genome::linear::{Instruction, LinearProgram, Op, Register};
use gprl_engine::genome::tree::formula::format_constant;
use gprl_engine::genome::tree::{Node, Tree};

/// Binding strength: atoms bind tightest.
#[derive(Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Debug)]
enum Prec {
    /// A `cases` block: bracketed wherever it is an operand.
    Cases,
    /// Sums and differences.
    Sum,
    /// `a \cdot b`.
    Product,
    /// Names, constants, fractions, function applications.
    Atom,
}

/// Escapes text for `\mathit{}` and `\text{}`.
fn escape(s: &str) -> String {
    let mut out = String::new();
    for c in s.chars() {
        match c {
            '_' | '#' | '$' | '%' | '&' | '{' | '}' => {
                out.push('\\');
                out.push(c);
            }
            '\\' => out.push_str("\\textbackslash{}"),
            '^' => out.push_str("\\textasciicircum{}"),
            '~' => out.push_str("\\textasciitilde{}"),
            c => out.push(c),
        }
    }
    out
}

/// Observation `i`: its name, or `x_{i}` when it has none.
fn var(i: u16, names: &[String]) -> String {
    match names.get(usize::from(i)) {
        Some(n) if !n.is_empty() => format!("\\mathit{{{}}}", escape(n)),
        _ => format!("x_{{{i}}}"),
    }
}

/// A constant with the formula's 4 significant digits; `1.5e-5` becomes `1.5 \cdot 10^{-5}`.
pub fn constant(c: f64) -> String {
    let text = format_constant(c);
    match text.split_once('e') {
        Some((m, e)) => format!("{m} \\cdot 10^{{{}}}", e.trim_start_matches('+')),
        None => text,
    }
}

/// `\left(text\right)` when `parens`.
fn wrap(text: String, parens: bool) -> String {
    if parens { format!("\\left({text}\\right)") } else { text }
}

/// The subtree of `nodes` starting at `*at` (advanced past it), with its binding strength.
fn tree_at(nodes: &[Node], at: &mut usize, names: &[String]) -> (String, Prec) {
    let node = nodes[*at];
    *at += 1;
    let arg = |at: &mut usize| tree_at(nodes, at, names);
    match node {
        Node::Var(i) => (var(i, names), Prec::Atom),
        Node::Const(c) => (constant(c), Prec::Atom),
        Node::Add | Node::Sub => {
            let (left, lp) = arg(at);
            let left = wrap(left, lp < Prec::Sum);
            let right_start = *at;
            let (right, rp) = arg(at);
            // `a + (-c)` is exactly `a - c` (and `a - (-c)` is `a + c`), as the formula prints it.
            if let Node::Const(c) = nodes[right_start]
                && c.is_sign_negative()
            {
                let sign = if node == Node::Add { "-" } else { "+" };
                return (format!("{left} {sign} {}", constant(-c)), Prec::Sum);
            }
            let needs = rp < Prec::Sum || (node == Node::Sub && rp == Prec::Sum) || right.starts_with('-');
            let sign = if node == Node::Add { "+" } else { "-" };
            (format!("{left} {sign} {}", wrap(right, needs)), Prec::Sum)
        }
        Node::Mul => {
            let (left, lp) = arg(at);
            let (right, rp) = arg(at);
            let left = wrap(left, lp < Prec::Product);
            let right = wrap(right.clone(), rp < Prec::Product || right.starts_with('-'));
            (format!("{left} \\cdot {right}"), Prec::Product)
        }
        Node::Div => {
            let (num, _) = arg(at);
            let (den, _) = arg(at);
            (format!("\\frac{{{num}}}{{{den}}}"), Prec::Atom)
        }
        Node::If => {
            let (c, _) = arg(at);
            let (a, _) = arg(at);
            let (b, _) = arg(at);
            (cases(&a, &format!("{c} > 0"), &b), Prec::Cases)
        }
        Node::Exp => (format!("\\exp\\left({}\\right)", arg(at).0), Prec::Atom),
        Node::Log => (format!("\\ln\\left|{}\\right|", arg(at).0), Prec::Atom),
        Node::Sin => (format!("\\sin\\left({}\\right)", arg(at).0), Prec::Atom),
    }
}

/// `a` if `cond`, else `b`, as a `cases` block.
fn cases(a: &str, cond: &str, b: &str) -> String {
    format!("\\begin{{cases}} {a} & \\text{{if }} {cond} \\\\ {b} & \\text{{otherwise}} \\end{{cases}}")
}

/// One tree as LaTeX.
pub fn tree(t: &Tree, obs_names: &[String]) -> String {
    tree_at(t.nodes(), &mut 0, obs_names).0
}

/// The names of the actions (discrete) or dimensions (box), `a_{i}` where missing.
fn action_names(space: &ActionSpace) -> Vec<String> {
    let (names, n) = match space {
        ActionSpace::Discrete { names, n } => (names, *n as usize),
        ActionSpace::Box { names, low, .. } => (names, low.len()),
    };
    (0..n)
        .map(|i| match names.get(i) {
            Some(s) if !s.is_empty() => format!("\\text{{{}}}", escape(s)),
            _ => format!("a_{{{i}}}"),
        })
        .collect()
}

/// How the outputs become the action, given each output's LaTeX.
fn action(outputs: &[String], space: &ActionSpace, kind: ActionKind) -> String {
    let names = action_names(space);
    match kind {
        ActionKind::Discrete2 => format!("\\text{{action}} = {}", cases("1", &format!("{} > 0", outputs[0]), "0")),
        ActionKind::DiscreteN => {
            let parts: Vec<String> = outputs
                .iter()
                .enumerate()
                .map(|(i, o)| format!("{}: {o}", names.get(i).cloned().unwrap_or_else(|| format!("a_{{{i}}}"))))
                .collect();
            format!(
                "\\text{{action}} = \\operatorname{{argmax}}\\left({}\\right)",
                parts.join(",\\; ")
            )
        }
        ActionKind::Continuous => {
            let name = |i: usize| names.get(i).cloned().unwrap_or_else(|| format!("a_{{{i}}}"));
            if outputs.len() == 1 {
                format!("{} = {}", name(0), outputs[0])
            } else {
                let lines: Vec<String> = outputs
                    .iter()
                    .enumerate()
                    .map(|(i, o)| format!("{} &= {o}", name(i)))
                    .collect();
                format!("\\begin{{aligned}}\n{}\n\\end{{aligned}}", lines.join(" \\\\\n"))
            }
        }
    }
}

/// A tree team (one tree per output) as LaTeX.
pub fn team(trees: &[Tree], env: &EnvSpec, kind: ActionKind) -> String {
    let outs: Vec<String> = trees.iter().map(|t| tree(t, &env.obs_names)).collect();
    action(&outs, &env.action, kind)
}

/// A linear program as LaTeX: its one-expression form when it has one (as `gprl show` prints it after `≡`),
/// else its effective code as assignments `r_{k} \leftarrow …` in an `aligned` block.
pub fn linear(p: &LinearProgram, env: &EnvSpec, kind: ActionKind) -> String {
    if let Some(t) = gprl_engine::genome::linear::readable::one_expression(p) {
        return team(&t.simplified().trees, env, kind);
    }
    let names = &env.obs_names;
    let eff = p.effective();
    let mut lines = Vec::new();
    let mut written = vec![false; usize::from(p.calc)];
    // The condition of the next instruction, for chains of comparisons (as in `linear::readable`).
    let mut runs: Option<String> = None;
    for (ins, _) in p.code.iter().zip(&eff).filter(|(_, e)| **e) {
        if ins.op.is_branch() {
            let cond = condition(p, ins, names);
            runs = Some(match runs {
                None => cond,
                Some(prev) => format!("\\lnot\\left({prev}\\right) \\lor {cond}"),
            });
            continue;
        }
        let text = format!("r_{{{}}} &\\leftarrow {}", ins.dst, assignment(p, ins, names));
        lines.push(match runs.take() {
            None => text,
            Some(cond) => format!("\\text{{if }} {cond}:\\quad {text}"),
        });
        written[usize::from(ins.dst)] = true;
    }
    let outs: Vec<String> = (0..usize::from(p.outputs))
        .map(|k| {
            if written[k] {
                format!("r_{{{k}}}")
            } else {
                "0".to_string()
            }
        })
        .collect();
    let last = action(&outs, &env.action, kind);
    // The action line joins the alignment at its `=`.
    let last = if last.contains("&=") {
        last
    } else {
        last.replacen(" = ", " &= ", 1)
    };
    lines.push(last);
    format!("\\begin{{aligned}}\n{}\n\\end{{aligned}}", lines.join(" \\\\\n"))
}

/// A register operand.
fn operand(p: &LinearProgram, r: u16, names: &[String]) -> (String, Prec) {
    match p.register(r) {
        Register::Calc(c) => (format!("r_{{{c}}}"), Prec::Atom),
        Register::Input(i) => (var(i, names), Prec::Atom),
        Register::Const(k) => {
            let text = constant(p.constants[k]);
            let neg = text.starts_with('-');
            (wrap(text, neg), Prec::Atom)
        }
    }
}

/// The right-hand side of an assignment.
fn assignment(p: &LinearProgram, ins: &Instruction, names: &[String]) -> String {
    let a = operand(p, ins.a, names).0;
    let b = || operand(p, ins.b, names).0;
    match ins.op {
        Op::Add => format!("{a} + {}", b()),
        Op::Sub => format!("{a} - {}", b()),
        Op::Mul => format!("{a} \\cdot {}", b()),
        Op::Div => format!("\\frac{{{a}}}{{{}}}", b()),
        Op::Exp => format!("\\exp\\left({a}\\right)"),
        Op::Log => format!("\\ln\\left|{a}\\right|"),
        Op::Sin => format!("\\sin\\left({a}\\right)"),
        Op::IfGt | Op::IfLt => unreachable!("comparisons are conditions"),
    }
}

/// A comparison's condition.
fn condition(p: &LinearProgram, ins: &Instruction, names: &[String]) -> String {
    let (a, b) = (operand(p, ins.a, names).0, operand(p, ins.b, names).0);
    match ins.op {
        Op::IfGt => format!("{a} > {b}"),
        Op::IfLt => format!("{a} < {b}"),
        _ => unreachable!("only comparisons are conditions"),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn names() -> Vec<String> {
        ["x", "x_dot", "theta", "theta_dot"].map(String::from).to_vec()
    }

    fn check(prefix: &str, expect: &str) {
        let t: Tree = prefix.parse().unwrap();
        assert_eq!(tree(&t, &names()), expect, "{prefix}");
    }

    #[test]
    fn trees_as_latex_worked_by_hand() {
        check(
            "add(x3, mul(0.5, x2))",
            "\\mathit{theta\\_dot} + 0.5 \\cdot \\mathit{theta}",
        );
        check(
            "sub(x0, add(x1, x2))",
            "\\mathit{x} - \\left(\\mathit{x\\_dot} + \\mathit{theta}\\right)",
        );
        check(
            "add(sub(x0, x1), x2)",
            "\\mathit{x} - \\mathit{x\\_dot} + \\mathit{theta}",
        );
        check("add(x0, -3.25)", "\\mathit{x} - 3.25");
        check("sub(x0, -3.25)", "\\mathit{x} + 3.25");
        check("mul(x0, -2)", "\\mathit{x} \\cdot \\left(-2\\right)");
        check(
            "mul(add(x0, x1), x2)",
            "\\left(\\mathit{x} + \\mathit{x\\_dot}\\right) \\cdot \\mathit{theta}",
        );
        // A fraction needs no parentheses, inside or out.
        check(
            "mul(div(add(x0, x1), x2), x3)",
            "\\frac{\\mathit{x} + \\mathit{x\\_dot}}{\\mathit{theta}} \\cdot \\mathit{theta\\_dot}",
        );
        check(
            "if(sub(x0, 1), exp(x1), log(x2))",
            "\\begin{cases} \\exp\\left(\\mathit{x\\_dot}\\right) & \\text{if } \\mathit{x} - 1 > 0 \\\\ \
             \\ln\\left|\\mathit{theta}\\right| & \\text{otherwise} \\end{cases}",
        );
        // A cases block inside a product is bracketed.
        check(
            "mul(x0, if(x1, 1, 2))",
            "\\mathit{x} \\cdot \\left(\\begin{cases} 1 & \\text{if } \\mathit{x\\_dot} > 0 \\\\ 2 & \
             \\text{otherwise} \\end{cases}\\right)",
        );
        // ... and so is one on either side of a sum.
        check(
            "sub(if(x0, 1, 2), x1)",
            "\\left(\\begin{cases} 1 & \\text{if } \\mathit{x} > 0 \\\\ 2 & \\text{otherwise} \\end{cases}\\right) \
             - \\mathit{x\\_dot}",
        );
        check(
            "sin(add(x7, 0.000015))",
            "\\sin\\left(x_{7} + 1.5 \\cdot 10^{-5}\\right)",
        );
    }

    #[test]
    fn constants_in_exponent_form_become_powers_of_ten() {
        assert_eq!(constant(0.5), "0.5");
        assert_eq!(constant(-2.0), "-2");
        assert_eq!(constant(1.5e-5), "1.5 \\cdot 10^{-5}");
        assert_eq!(constant(2.5e7), "2.5 \\cdot 10^{7}");
    }

    fn spec(action: ActionSpace) -> EnvSpec {
        EnvSpec {
            id: "T".into(),
            implementation: "t".into(),
            version: "1".into(),
            obs_names: names(),
            action,
            max_episode_steps: 1,
        }
    }

    #[test]
    fn the_action_line_of_each_kind() {
        let t = |s: &str| s.parse::<Tree>().unwrap();
        let two = spec(ActionSpace::Discrete {
            n: 2,
            names: vec!["left".into(), "right".into()],
        });
        assert_eq!(
            team(&[t("x2")], &two, ActionKind::Discrete2),
            "\\text{action} = \\begin{cases} 1 & \\text{if } \\mathit{theta} > 0 \\\\ 0 & \\text{otherwise} \\end{cases}"
        );
        assert_eq!(
            team(&[t("x2"), t("1.5")], &two, ActionKind::DiscreteN),
            "\\text{action} = \\operatorname{argmax}\\left(\\text{left}: \\mathit{theta},\\; \\text{right}: 1.5\\right)"
        );
        let boxed = spec(ActionSpace::Box {
            low: vec![-1.0, -1.0],
            high: vec![1.0, 1.0],
            names: vec!["main_engine".into(), String::new()],
        });
        assert_eq!(
            team(&[t("x0"), t("x1")], &boxed, ActionKind::Continuous),
            "\\begin{aligned}\n\\text{main\\_engine} &= \\mathit{x} \\\\\na_{1} &= \\mathit{x\\_dot}\n\\end{aligned}"
        );
    }

    #[test]
    fn a_linear_program_with_a_comparison_is_its_code() {
        use gprl_engine::genome::linear::{Instruction, LinearProgram, Op};
        // calc registers r0, r1; inputs at 2..6 (x, x_dot, theta, theta_dot); constant 0.5 at 6.
        let p = LinearProgram {
            calc: 2,
            outputs: 1,
            inputs: 4,
            constants: vec![0.5],
            code: vec![
                Instruction {
                    op: Op::Mul,
                    dst: 0,
                    a: 5,
                    b: 6,
                },
                Instruction {
                    op: Op::IfGt,
                    dst: 0,
                    a: 4,
                    b: 6,
                },
                Instruction {
                    op: Op::Add,
                    dst: 0,
                    a: 0,
                    b: 2,
                },
            ],
        };
        let env = spec(ActionSpace::Discrete {
            n: 2,
            names: vec!["left".into(), "right".into()],
        });
        assert_eq!(
            linear(&p, &env, ActionKind::Discrete2),
            "\\begin{aligned}\n\
             r_{0} &\\leftarrow \\mathit{theta\\_dot} \\cdot 0.5 \\\\\n\
             \\text{if } \\mathit{theta} > 0.5:\\quad r_{0} &\\leftarrow r_{0} + \\mathit{x} \\\\\n\
             \\text{action} &= \\begin{cases} 1 & \\text{if } r_{0} > 0 \\\\ 0 & \\text{otherwise} \\end{cases}\n\
             \\end{aligned}"
        );
    }
}
