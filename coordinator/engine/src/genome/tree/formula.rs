//! Readable infix formulas for policies: `action = (theta_dot + 0.5·theta) > 0`.
//!
//! Conventions (see [`FORMULA_NOTE`]): `·` is multiplication; `/`, `exp` and `log` are the *protected*
//! operators ([`super::node::pdiv`], [`super::node::pexp`], [`super::node::plog`]: `log` is `ln|x|`);
//! `if(c > 0, a, b)` is the conditional. Parentheses are the minimal ones for the usual mathematical
//! reading (`+`/`·` treated as associative), so the text is for people: the exact evaluation order lives
//! in the tree and its bytecode. Constants print with 4 significant digits; the stored tree and bytecode
//! keep full precision (the prefix form, `Tree`'s `Display`, is the lossless text).

use gprl_core::bytecode::ActionKind;
use gprl_core::envs::ActionSpace;

use super::expr::Expr;
use super::node::{Node, Tree};

/// A footnote for printed formulas: what the protected operators do.
pub(crate) const FORMULA_NOTE: &str = "a / b is a/b unless |b| <= 1e-4 (then 10000); exp(x) is e^x unless |x| >= 32 \
                                (then 100000); log(x) is ln|x| unless |x| <= 1e-5 (then 10000); \
                                if(c > 0, a, b) is a when c > 0, else b";

/// Binding strength of a printed expression: atoms bind tightest.
#[derive(Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
enum Prec {
    /// `a + b`, `a - b`.
    Sum,
    /// `a·b`, `a / b`.
    Product,
    /// Names, non-negative constants, function calls; also negative constants, whose leading `-` is
    /// handled by the operand rules below.
    Atom,
}

/// The policy formula, one line per output (see the module doc for notation).
///
/// Discrete-2: `action = <tree 0> > 0`. Discrete-n: `action = argmax(<name>: <tree>, …)`. Continuous:
/// `<dimension name> = <tree>` per dimension. Missing observation names print as `x<i>`, missing action
/// names as `a<i>`.
pub(crate) fn team_formula(trees: &[Tree], obs_names: &[String], action: &ActionSpace, kind: ActionKind) -> String {
    let outputs: Vec<(String, bool)> = trees
        .iter()
        .map(|t| {
            let (text, prec) = fmt_expr(&Expr::from_tree(t), obs_names);
            (text, prec != Prec::Atom)
        })
        .collect();
    action_formula(&outputs, action, kind)
}

/// The lines that turn a policy's outputs into its action, shared by every printed form (tree formulas, linear
/// programs, the readable form of any bytecode) so they all read alike. `outputs` holds each output's text and
/// whether it needs parentheses before ` > 0` (a sum or difference does; `·` and `/` bind tighter than `>`).
///
/// Discrete-2: `action = <output 0> > 0` (`action = 0` without outputs). Discrete-n:
/// `action = argmax(<name>: <output>, …)`. Continuous: `<dimension name> = <output>` per dimension. Missing
/// action names print as `a<i>`.
pub fn action_formula(outputs: &[(String, bool)], action: &ActionSpace, kind: ActionKind) -> String {
    let names: &[String] = match action {
        ActionSpace::Discrete { names, .. } | ActionSpace::Box { names, .. } => names,
    };
    // Each output after its action's name and `sep`.
    let labelled = |sep: &str| -> Vec<String> {
        outputs
            .iter()
            .enumerate()
            .map(|(i, (text, _))| {
                let name = names.get(i).cloned().unwrap_or_else(|| format!("a{i}"));
                format!("{name}{sep}{text}")
            })
            .collect()
    };
    match kind {
        ActionKind::Discrete2 => match outputs.first() {
            Some((text, true)) => format!("action = ({text}) > 0"),
            Some((text, false)) => format!("action = {text} > 0"),
            None => "action = 0".to_string(),
        },
        ActionKind::DiscreteN => format!("action = argmax({})", labelled(": ").join(", ")),
        ActionKind::Continuous => labelled(" = ").join("\n"),
    }
}

/// One tree as an infix expression over the observation names.
pub fn tree_formula(tree: &Tree, obs_names: &[String]) -> String {
    fmt_expr(&Expr::from_tree(tree), obs_names).0
}

/// A constant with 4 significant digits (exponent form outside [1e-3, 1e6)), trailing zeros trimmed.
pub fn format_constant(c: f64) -> String {
    let a = c.abs();
    if a == 0.0 {
        return "0".to_string();
    }
    if !(1e-3..1e6).contains(&a) {
        let s = format!("{c:.3e}");
        let (mantissa, exponent) = s.split_once('e').unwrap_or((&s, "0"));
        return format!("{}e{exponent}", trim_zeros(mantissa));
    }
    let decimals = (3 - a.log10().floor() as i32).max(0) as usize;
    trim_zeros(&format!("{c:.decimals$}")).to_string()
}

fn trim_zeros(s: &str) -> &str {
    if s.contains('.') {
        s.trim_end_matches('0').trim_end_matches('.')
    } else {
        s
    }
}

/// Text and binding strength of `e`.
fn fmt_expr(e: &Expr, names: &[String]) -> (String, Prec) {
    match e {
        Expr::Var(i) => (
            names.get(usize::from(*i)).cloned().unwrap_or_else(|| format!("x{i}")),
            Prec::Atom,
        ),
        Expr::Const(c) => (format_constant(*c), Prec::Atom),
        Expr::Op(op, args) => {
            let arg = |k: usize| fmt_expr(&args[k], names);
            match op {
                Node::Add | Node::Sub => {
                    let (left, lp) = arg(0);
                    let left = wrap(left, lp < Prec::Sum);
                    // `a + (-c)` is exactly `a - c` in IEEE arithmetic (and `a - (-c)` is `a + c`).
                    if let Some(c) = args[1].as_const()
                        && c.is_sign_negative()
                    {
                        let sign = if *op == Node::Add { "-" } else { "+" };
                        return (format!("{left} {sign} {}", format_constant(-c)), Prec::Sum);
                    }
                    let (right, rp) = arg(1);
                    let strict = *op == Node::Sub; // `a - (b + c)` needs its parentheses.
                    let needs = rp < Prec::Sum || (strict && rp == Prec::Sum) || right.starts_with('-');
                    let sign = if *op == Node::Add { "+" } else { "-" };
                    (format!("{left} {sign} {}", wrap(right, needs)), Prec::Sum)
                }
                Node::Mul | Node::Div => {
                    let (left, lp) = arg(0);
                    let (right, rp) = arg(1);
                    let left = wrap(left, lp < Prec::Product);
                    let strict = *op == Node::Div;
                    let needs = rp < Prec::Product || (strict && rp == Prec::Product) || right.starts_with('-');
                    let right = wrap(right, needs);
                    let text = if *op == Node::Mul {
                        format!("{left}·{right}")
                    } else {
                        format!("{left} / {right}")
                    };
                    (text, Prec::Product)
                }
                Node::If => {
                    let (c, a, b) = (arg(0).0, arg(1).0, arg(2).0);
                    (format!("if({c} > 0, {a}, {b})"), Prec::Atom)
                }
                Node::Exp | Node::Log | Node::Sin => {
                    (format!("{}({})", op.name().unwrap_or("?"), arg(0).0), Prec::Atom)
                }
                Node::Var(_) | Node::Const(_) => unreachable!("terminals are not Expr::Op"),
            }
        }
    }
}

fn wrap(text: String, parens: bool) -> String {
    if parens { format!("({text})") } else { text }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn names() -> Vec<String> {
        ["x", "x_dot", "theta", "theta_dot"].map(String::from).to_vec()
    }

    #[test]
    fn infix_text_of_hand_built_trees() {
        let check = |prefix: &str, expect: &str| {
            let t: Tree = prefix.parse().unwrap();
            assert_eq!(tree_formula(&t, &names()), expect, "{prefix}");
        };
        check("add(x3, mul(0.5, x2))", "theta_dot + 0.5·theta");
        check("sub(x0, add(x1, x2))", "x - (x_dot + theta)");
        check("add(sub(x0, x1), x2)", "x - x_dot + theta");
        check("add(x0, sub(x1, x2))", "x + x_dot - theta");
        check("add(x0, -3.25)", "x - 3.25");
        check("sub(x0, -3.25)", "x + 3.25");
        check("add(-3.25, x0)", "-3.25 + x");
        check("mul(x0, -2)", "x·(-2)");
        check("add(x0, mul(-2, x1))", "x + (-2·x_dot)");
        check("mul(add(x0, x1), x2)", "(x + x_dot)·theta");
        check("div(x0, mul(x1, x2))", "x / (x_dot·theta)");
        check("mul(div(x0, x1), x2)", "x / x_dot·theta");
        check(
            "if(sub(x0, 1), exp(x1), log(x2))",
            "if(x - 1 > 0, exp(x_dot), log(theta))",
        );
        check("sin(add(x7, 12.3456))", "sin(x7 + 12.35)");
    }

    #[test]
    fn constants_print_with_four_significant_digits() {
        let check = |c: f64, expect: &str| assert_eq!(format_constant(c), expect, "{c:e}");
        check(0.0, "0");
        check(-0.0, "0");
        check(0.5, "0.5");
        check(-0.5, "-0.5");
        check(12.3456, "12.35");
        check(19.99999, "20");
        check(10_000.0, "10000");
        check(100_000.0, "100000");
        check(123_456.7, "123457");
        check(1_234_567.0, "1.235e6");
        check(0.001_234_56, "0.001235");
        check(0.000_123_456, "1.235e-4");
        check(1e-7, "1e-7");
    }

    #[test]
    fn policy_formulas_by_action_kind() {
        let team = |texts: &[&str]| texts.iter().map(|t| t.parse::<Tree>().unwrap()).collect::<Vec<_>>();
        let two = ActionSpace::Discrete {
            n: 2,
            names: vec!["left".into(), "right".into()],
        };
        let check = |trees: &[Tree], space: &ActionSpace, kind: ActionKind, expect: &str| {
            assert_eq!(team_formula(trees, &names(), space, kind), expect);
        };
        check(
            &team(&["add(x3, mul(0.5, x2))"]),
            &two,
            ActionKind::Discrete2,
            "action = (theta_dot + 0.5·theta) > 0",
        );
        check(&team(&["x2"]), &two, ActionKind::Discrete2, "action = theta > 0");
        check(
            &team(&["exp(x2)"]),
            &two,
            ActionKind::Discrete2,
            "action = exp(theta) > 0",
        );
        let three = ActionSpace::Discrete {
            n: 3,
            names: vec!["left".into(), "none".into(), "right".into()],
        };
        check(
            &team(&["x0", "1", "sub(x2, x1)"]),
            &three,
            ActionKind::DiscreteN,
            "action = argmax(left: x, none: 1, right: theta - x_dot)",
        );
        let boxed = ActionSpace::Box {
            low: vec![-1.0; 2],
            high: vec![1.0; 2],
            names: vec!["force".into()],
        };
        check(
            &team(&["mul(x0, 2)", "x1"]),
            &boxed,
            ActionKind::Continuous,
            "force = x·2\na1 = x_dot",
        );
    }
}
