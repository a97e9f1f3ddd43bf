//! A shorter form of any policy for people, from its bytecode (so tree and linear genomes alike): like terms
//! combined (`theta + theta + theta + theta_dot` is `3·theta + theta_dot`), constant factors and divisors folded
//! into the coefficients, products of the same factor written as powers.
//!
//! It is a reading aid next to the exact formula, never a replacement: combining terms and folding constants
//! reorders floating-point operations, so where any such step was taken the form is marked approximate
//! ([`Readable::exact`] false, printed with `≈`), and the exact formula, the bytecode and `gprl export` stay
//! what the policy computes. Protected operators stay as they are unless both operands are constants (then the
//! VM's own operator folds them), and a division is folded into a coefficient only by a constant outside the
//! protected band (`|b| > 1e-4`), where `a / b` is the ordinary quotient.

use std::collections::BTreeMap;

use gprl_core::bytecode::{BinOp, Cmp, Limits, Program, UnOp};
use gprl_core::envs::{ActionSpace, EnvSpec};

use super::straight::{self, Cond, Expr, Stmt, Straight, Value};
use gprl_engine::genome::tree::formula::{action_formula, format_constant};

/// Inlined expressions larger than this are not rewritten (a linear program that reuses registers can
/// inline to an expression exponentially larger than itself; its readable form would not be).
const MAX_NODES: usize = 2_000;

/// The readable form of a policy.
#[derive(Clone, Debug, PartialEq)]
pub struct Readable {
    /// One line per output, in the exact formula's layout (`action = … > 0`, `action = argmax(…)`, or one line per
    /// action dimension).
    pub text: String,
    /// Whether no step changed the arithmetic (beyond the reassociation the exact formula also prints).
    pub exact: bool,
}

/// An inlined expression of the observations.
#[derive(Clone, Debug)]
enum E {
    /// A constant.
    C(f64),
    /// An observation.
    X(u16),
    /// A unary operation.
    Un(UnOp, Box<E>),
    /// A binary operation.
    Bin(BinOp, Box<E>, Box<E>),
    /// `a` if `c > 0`, else `b`.
    Sel(Box<E>, Box<E>, Box<E>),
    /// `a` if the condition holds, else `b` (a guarded write of linear GP).
    If(Box<C>, Box<E>, Box<E>),
}

/// An inlined condition.
#[derive(Clone, Debug)]
enum C {
    /// `a > b` or `a < b`.
    Cmp(Cmp, E, E),
    /// `not c`.
    Not(Box<C>),
    /// `a or b`.
    Or(Box<C>, Box<C>),
}

/// A factor of a product: its text, and whether it reads as one symbol group (a name, a call) or needs
/// parentheses next to `·`.
#[derive(Clone, Debug, PartialEq, Eq, PartialOrd, Ord)]
struct Factor {
    text: String,
    bare: bool,
    /// A (protected) quotient `a / b`: it may lead a product without parentheses, as `a / b·c` reads `(a / b)·c`.
    quotient: bool,
}

/// A product of factors with their powers (ordered, so like terms compare equal).
type Mono = BTreeMap<Factor, u32>;

/// A sum of coefficient·product terms (in first-appearance order) and a constant.
#[derive(Clone, Debug, Default)]
struct Sum {
    terms: Vec<(Mono, f64)>,
    konst: f64,
}

/// The rewriting of one policy: observation names, and whether a step changed the arithmetic.
struct Rewriter<'a> {
    names: &'a [String],
    approximate: bool,
}

/// The readable form of `program`, its inputs named `obs_names` and its outputs as `action` names them; `None`
/// for a program whose inlined form is too large to be worth it.
pub fn readable(program: &Program, obs_names: &[String], action: &ActionSpace) -> Option<Readable> {
    let code = Straight::lower(program);
    let outputs = inline(&code)?;
    let mut rw = Rewriter {
        names: obs_names,
        approximate: false,
    };
    let sums: Vec<Sum> = outputs.iter().map(|e| rw.sum(e)).collect();
    // `·` and `/` bind tighter than `>`: only a sum of several terms needs parentheses.
    let outputs: Vec<(String, bool)> = sums
        .iter()
        .map(|sum| (sum.text(), sum.terms.len() + usize::from(sum.konst != 0.0) > 1))
        .collect();
    let text = action_formula(&outputs, action, code.action);
    Some(Readable {
        text,
        exact: !rw.approximate,
    })
}

/// The readable form of a policy saved as its bytecode in hex (`policy.json`'s and `front.json`'s `bytecode`)
/// for the environment `env`; `None` when the bytecode does not decode or the form is too large.
pub fn of_bytecode(bytecode_hex: &str, env: &EnvSpec) -> Option<Readable> {
    let bytes = hex::decode(bytecode_hex).ok()?;
    let program = Program::decode(&bytes, &Limits::default()).ok()?;
    readable(&program, &env.obs_names, &env.action)
}

/// The lines that show `readable` under the exact `formula`, each `≈ line` (or `= line` when no step changed
/// the arithmetic); none unless it is shorter ([`symbols`]): a form that reads no better is not shown.
pub fn lines_under(formula: &str, readable: &Readable) -> Vec<String> {
    // Linear GP's formula already ends with its one-expression form (`≡ action = …`) when it has one.
    let said = formula
        .lines()
        .any(|l| l.trim_start_matches('≡').trim() == readable.text);
    if said || symbols(&readable.text) >= symbols(formula) {
        return Vec::new();
    }
    let mark = if readable.exact { "=" } else { "≈" };
    readable.text.lines().map(|l| format!("{mark} {l}")).collect()
}

/// The symbols of a formula: each name or number counts one, each operator, parenthesis or comma one.
pub fn symbols(text: &str) -> usize {
    let mut count = 0;
    let mut in_word = false;
    for ch in text.chars() {
        let word = ch.is_alphanumeric() || ch == '_' || ch == '.';
        if word {
            if !in_word {
                count += 1;
            }
        } else if !ch.is_whitespace() {
            count += 1;
        }
        in_word = word;
    }
    count
}

/// The outputs of `code` as expressions of the observations.
fn inline(code: &Straight) -> Option<Vec<E>> {
    let mut regs: BTreeMap<u8, E> = BTreeMap::new();
    let value = |regs: &BTreeMap<u8, E>, v: Value| -> E {
        match v {
            Value::Const(c) => E::C(c),
            Value::Input(i) => E::X(i),
            // Every register starts at 0.0.
            Value::Reg(r) => regs.get(&r).cloned().unwrap_or(E::C(0.0)),
        }
    };
    let expr = |regs: &BTreeMap<u8, E>, e: &Expr| -> E {
        match *e {
            Expr::Value(v) => value(regs, v),
            Expr::Unary(op, a) => E::Un(op, Box::new(value(regs, a))),
            Expr::Binary(op, a, b) => E::Bin(op, Box::new(value(regs, a)), Box::new(value(regs, b))),
            Expr::Select(c, a, b) => E::Sel(
                Box::new(value(regs, c)),
                Box::new(value(regs, a)),
                Box::new(value(regs, b)),
            ),
        }
    };
    fn cond(regs: &BTreeMap<u8, E>, c: &Cond, value: &dyn Fn(&BTreeMap<u8, E>, Value) -> E) -> C {
        match c {
            Cond::Cmp(op, a, b) => C::Cmp(*op, value(regs, *a), value(regs, *b)),
            Cond::Not(c) => C::Not(Box::new(cond(regs, c, value))),
            Cond::Or(a, b) => C::Or(Box::new(cond(regs, a, value)), Box::new(cond(regs, b, value))),
        }
    }
    for stmt in &code.stmts {
        let (dst, new) = match stmt {
            Stmt::Set { dst, expr: e } => (*dst, expr(&regs, e)),
            Stmt::SetIf {
                cond: c,
                dst,
                before,
                expr: e,
            } => (
                *dst,
                E::If(
                    Box::new(cond(&regs, c, &value)),
                    Box::new(expr(&regs, e)),
                    Box::new(value(&regs, *before)),
                ),
            ),
        };
        if size(&new) > MAX_NODES {
            return None;
        }
        regs.insert(dst, new);
    }
    Some(code.outputs.iter().map(|&v| value(&regs, v)).collect())
}

/// Nodes of an expression.
fn size(e: &E) -> usize {
    match e {
        E::C(_) | E::X(_) => 1,
        E::Un(_, a) => 1 + size(a),
        E::Bin(_, a, b) => 1 + size(a) + size(b),
        E::Sel(c, a, b) => 1 + size(c) + size(a) + size(b),
        E::If(c, a, b) => 1 + cond_size(c) + size(a) + size(b),
    }
}

fn cond_size(c: &C) -> usize {
    match c {
        C::Cmp(_, a, b) => 1 + size(a) + size(b),
        C::Not(c) => 1 + cond_size(c),
        C::Or(a, b) => 1 + cond_size(a) + cond_size(b),
    }
}

impl Sum {
    fn constant(c: f64) -> Sum {
        Sum {
            terms: Vec::new(),
            konst: c,
        }
    }

    fn factor(f: Factor) -> Sum {
        Sum {
            terms: vec![(Mono::from([(f, 1)]), 1.0)],
            konst: 0.0,
        }
    }

    /// The constant, when the sum is one.
    fn as_const(&self) -> Option<f64> {
        self.terms.is_empty().then_some(self.konst)
    }

    /// The sum as one coefficient and one product: a single term is itself, anything else one factor.
    fn as_product(&self) -> (f64, Mono) {
        match (self.terms.as_slice(), self.konst == 0.0) {
            ([(m, c)], true) => (*c, m.clone()),
            ([], _) => (self.konst, Mono::new()),
            _ => (
                1.0,
                Mono::from([(
                    Factor {
                        text: self.text(),
                        bare: false,
                        quotient: false,
                    },
                    1,
                )]),
            ),
        }
    }

    /// The sum as one factor of a larger expression.
    fn as_factor(&self) -> Factor {
        let text = self.text();
        let bare = self.konst == 0.0
            && matches!(self.terms.as_slice(), [(m, c)] if *c == 1.0 && m.len() == 1 && m.values().all(|&p| p == 1) && m.keys().all(|f| f.bare));
        // One quotient alone stays one: `(a / b)·c` may then be written `a / b·c`.
        let quotient = self.konst == 0.0
            && matches!(self.terms.as_slice(), [(m, c)] if *c == 1.0 && m.len() == 1 && m.iter().all(|(f, &p)| p == 1 && f.quotient));
        Factor { text, bare, quotient }
    }

    /// `Σ terms + constant`, coefficients with 4 significant digits; a positive term leads when there is one
    /// (`0.129 - x` rather than `-x + 0.129`).
    fn text(&self) -> String {
        let mut items: Vec<(bool, String)> = self
            .terms
            .iter()
            .map(|(mono, c)| (c.is_sign_negative(), mono_text(mono, c.abs())))
            .collect();
        if self.konst != 0.0 || items.is_empty() {
            items.push((self.konst < 0.0, format_constant(self.konst.abs())));
        }
        if items[0].0
            && let Some(k) = items.iter().position(|(negative, _)| !negative)
        {
            let first = items.remove(k);
            items.insert(0, first);
        }
        let mut out = String::new();
        for (k, (negative, body)) in items.into_iter().enumerate() {
            match (k, negative) {
                (0, true) => out = format!("-{body}"),
                (0, false) => out = body,
                (_, true) => out.push_str(&format!(" - {body}")),
                (_, false) => out.push_str(&format!(" + {body}")),
            }
        }
        out
    }
}

/// `c·f1·f2²` (the coefficient left out when it is 1). Without a coefficient, a quotient leads the product
/// unparenthesised (`a / b·c`, read from the left as `(a / b)·c`).
fn mono_text(mono: &Mono, c: f64) -> String {
    let alone = mono.len() == 1 && mono.values().all(|&p| p == 1);
    let lead = (c == 1.0 && !alone)
        .then(|| {
            mono.iter()
                .find(|(f, p)| f.quotient && **p == 1)
                .map(|(f, _)| f.clone())
        })
        .flatten();
    let mut factors: Vec<String> = lead.iter().map(|f| f.text.clone()).collect();
    factors.extend(mono.iter().filter(|(f, _)| Some(*f) != lead.as_ref()).map(|(f, &p)| {
        let base = if f.bare || (alone && c == 1.0) {
            f.text.clone()
        } else {
            format!("({})", f.text)
        };
        match p {
            1 => base,
            2 => format!("{base}²"),
            3 => format!("{base}³"),
            p => format!("{base}^{p}"),
        }
    }));
    match (c == 1.0, factors.is_empty()) {
        (_, true) => format_constant(c),
        (true, false) => factors.join("·"),
        (false, false) => format!("{}·{}", format_constant(c), factors.join("·")),
    }
}

impl Rewriter<'_> {
    /// The sum-of-terms form of `e`.
    fn sum(&mut self, e: &E) -> Sum {
        match e {
            E::C(c) => Sum::constant(*c),
            E::X(i) => Sum::factor(Factor {
                text: self
                    .names
                    .get(usize::from(*i))
                    .cloned()
                    .unwrap_or_else(|| format!("x{i}")),
                bare: true,
                quotient: false,
            }),
            E::Un(op, a) => {
                let a = self.sum(a);
                if let Some(k) = a.as_const() {
                    return Sum::constant(straight::unary(*op, k));
                }
                if *op == UnOp::Neg {
                    return self.scale(a, -1.0);
                }
                // A call named as the disassembler names the operation (`abs`, `exp`, `log`, …).
                Sum::factor(Factor {
                    text: format!("{}({})", op.mnemonic(), a.text()),
                    bare: true,
                    quotient: false,
                })
            }
            E::Bin(op, a, b) => {
                let (a, b) = (self.sum(a), self.sum(b));
                if let (Some(x), Some(y)) = (a.as_const(), b.as_const()) {
                    return Sum::constant(straight::binary(*op, x, y));
                }
                match op {
                    BinOp::Add => self.add(a, b, 1.0),
                    BinOp::Sub => self.add(a, b, -1.0),
                    BinOp::Mul => self.mul(&a, &b),
                    BinOp::Div => match b.as_const() {
                        // Outside the protected band `a / k` is the quotient: a coefficient 1/k.
                        Some(k) if k.is_finite() && k.abs() > 1e-4 => {
                            // `a / k` and `a·(1/k)` differ in the last bits.
                            self.approximate = true;
                            self.scale(a, 1.0 / k)
                        }
                        _ => Sum::factor(Factor {
                            text: format!("{} / {}", numerator(&a), denominator(&b)),
                            bare: false,
                            quotient: true,
                        }),
                    },
                    BinOp::Min | BinOp::Max => Sum::factor(Factor {
                        text: format!(
                            "{}({}, {})",
                            if *op == BinOp::Min { "min" } else { "max" },
                            a.text(),
                            b.text()
                        ),
                        bare: true,
                        quotient: false,
                    }),
                    BinOp::Gt | BinOp::Lt => Sum::factor(Factor {
                        text: format!(
                            "[{} {} {}]",
                            a.text(),
                            if *op == BinOp::Gt { ">" } else { "<" },
                            b.text()
                        ),
                        bare: true,
                        quotient: false,
                    }),
                }
            }
            E::Sel(c, a, b) => {
                let c = self.sum(c);
                if let Some(k) = c.as_const() {
                    return self.sum(if k > 0.0 { a } else { b });
                }
                let (a, b) = (self.sum(a), self.sum(b));
                Sum::factor(Factor {
                    text: format!("if({} > 0, {}, {})", c.text(), a.text(), b.text()),
                    bare: true,
                    quotient: false,
                })
            }
            E::If(c, a, b) => {
                let c = self.cond(c);
                let (a, b) = (self.sum(a), self.sum(b));
                Sum::factor(Factor {
                    text: format!("if({c}, {}, {})", a.text(), b.text()),
                    bare: true,
                    quotient: false,
                })
            }
        }
    }

    fn cond(&mut self, c: &C) -> String {
        match c {
            C::Cmp(op, a, b) => {
                let (a, b) = (self.sum(a), self.sum(b));
                format!("{} {} {}", a.text(), if *op == Cmp::Gt { ">" } else { "<" }, b.text())
            }
            C::Not(c) => format!("not ({})", self.cond(c)),
            C::Or(a, b) => format!("({}) or ({})", self.cond(a), self.cond(b)),
        }
    }

    /// `a + sign·b`, like terms combined.
    fn add(&mut self, mut a: Sum, b: Sum, sign: f64) -> Sum {
        if a.konst != 0.0 && b.konst != 0.0 {
            self.approximate = true;
        }
        a.konst += sign * b.konst;
        for (mono, c) in b.terms {
            match a.terms.iter_mut().find(|(m, _)| *m == mono) {
                Some((_, existing)) => {
                    self.approximate = true;
                    *existing += sign * c;
                }
                None => a.terms.push((mono, sign * c)),
            }
        }
        // x - x: the term is gone (for finite x, which is what observations are).
        a.terms.retain(|(_, c)| *c != 0.0);
        a
    }

    /// `k·a`: a sum of several terms stays one factor (`-15.71·(5·x + y)` reads better than its expansion,
    /// and rounds as the bytecode does); negation and one term take the constant into their coefficients.
    fn scale(&mut self, mut a: Sum, k: f64) -> Sum {
        if k != -1.0 && a.terms.len() + usize::from(a.konst != 0.0) > 1 {
            return Sum {
                terms: vec![(Mono::from([(a.as_factor(), 1)]), k)],
                konst: 0.0,
            };
        }
        // Negation is exact, and so is `k·x` for one term of coefficient ±1 (the bytecode's own product);
        // distributing over several terms or multiplying coefficients rounds differently.
        let one_plain_term = a.konst == 0.0 && a.terms.len() <= 1 && a.terms.iter().all(|(_, c)| c.abs() == 1.0);
        if k != -1.0 && !one_plain_term {
            self.approximate = true;
        }
        a.konst *= k;
        for (_, c) in &mut a.terms {
            *c *= k;
        }
        a.terms.retain(|(_, c)| *c != 0.0);
        a
    }

    /// `a·b`: a constant side scales the other; otherwise one product, equal factors as powers.
    fn mul(&mut self, a: &Sum, b: &Sum) -> Sum {
        if let Some(k) = a.as_const() {
            return self.scale(b.clone(), k);
        }
        if let Some(k) = b.as_const() {
            return self.scale(a.clone(), k);
        }
        let ((ca, mut ma), (cb, mb)) = (a.as_product(), b.as_product());
        if ca != 1.0 && cb != 1.0 {
            self.approximate = true;
        }
        for (f, p) in mb {
            *ma.entry(f).or_insert(0) += p;
        }
        Sum {
            terms: vec![(ma, ca * cb)],
            konst: 0.0,
        }
    }
}

/// The dividend of `a / b` as text: a constant or one product reads without parentheses (`-19.29 / v`,
/// `2·x / y`: `·` and `/` group from the left), a sum of several terms with them.
fn numerator(a: &Sum) -> String {
    if a.terms.len() + usize::from(a.konst != 0.0) > 1 {
        format!("({})", a.text())
    } else {
        a.text()
    }
}

/// The divisor of `a / b` as text: parenthesised unless it is a name, a call or a non-negative constant.
fn denominator(b: &Sum) -> String {
    let f = b.as_factor();
    let plain_constant = b.as_const().is_some_and(|k| !k.is_sign_negative());
    if f.bare || plain_constant {
        f.text
    } else {
        format!("({})", f.text)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use gprl_core::bytecode::ActionKind;
    use gprl_engine::genome::tree::compile::compile_team;
    use gprl_engine::genome::tree::node::Tree;

    fn names() -> Vec<String> {
        ["x", "x_dot", "theta", "theta_dot"].map(String::from).to_vec()
    }

    fn two() -> ActionSpace {
        ActionSpace::Discrete {
            n: 2,
            names: vec!["left".into(), "right".into()],
        }
    }

    /// The readable form of the team `prefix` trees, compiled as gprl compiles them.
    fn of(prefix: &[&str], kind: ActionKind, action: &ActionSpace) -> Readable {
        let trees: Vec<Tree> = prefix.iter().map(|t| t.parse().unwrap()).collect();
        let program = compile_team(&trees, 4, kind).unwrap();
        readable(&program, &names(), action).unwrap()
    }

    #[test]
    fn like_terms_are_combined_and_constants_folded_into_coefficients() {
        // The two formulas: `(theta + theta + theta + theta_dot) > 0` and
        // `-15.71·(sin_theta + sin_theta + theta_dot + sin_theta + sin_theta + sin_theta)·cos_theta`.
        let r = of(&["add(add(add(x2, x2), x2), x3)"], ActionKind::Discrete2, &two());
        assert_eq!(r.text, "action = (3·theta + theta_dot) > 0");
        assert!(!r.exact);
        let r = of(
            &["mul(mul(-15.71, add(add(add(add(add(x0, x0), x3), x0), x0), x0)), x1)"],
            ActionKind::Discrete2,
            &two(),
        );
        assert_eq!(r.text, "action = -15.71·(5·x + theta_dot)·x_dot > 0");
        // Division by a constant outside the protected band is a coefficient; inside it, it stays.
        let r = of(&["div(add(x2, x2), 4)"], ActionKind::Discrete2, &two());
        assert_eq!(r.text, "action = 0.5·theta > 0");
        let r = of(&["div(x2, x3)"], ActionKind::Discrete2, &two());
        assert_eq!(r.text, "action = theta / theta_dot > 0");
        assert!(r.exact, "{r:?}");
        // Equal factors are powers; opposite terms cancel.
        let r = of(&["sub(mul(x2, x2), sub(x3, x3))"], ActionKind::Discrete2, &two());
        assert_eq!(r.text, "action = theta² > 0");
    }

    #[test]
    fn a_form_that_changes_no_arithmetic_is_exact() {
        let r = of(&["add(x3, mul(0.5, x2))"], ActionKind::Discrete2, &two());
        assert_eq!(r.text, "action = (theta_dot + 0.5·theta) > 0");
        assert!(r.exact, "{r:?}");
        let r = of(&["if(sub(x0, 1), exp(x1), log(x2))"], ActionKind::Discrete2, &two());
        assert_eq!(r.text, "action = if(x - 1 > 0, exp(x_dot), log(theta)) > 0");
        let boxed = ActionSpace::Box {
            low: vec![-1.0; 2],
            high: vec![1.0; 2],
            names: vec!["force".into()],
        };
        let r = of(&["mul(x0, 2)", "x1"], ActionKind::Continuous, &boxed);
        assert_eq!(r.text, "force = 2·x\na1 = x_dot");
    }

    #[test]
    fn only_a_shorter_form_that_the_formula_does_not_already_say_is_shown() {
        let r = Readable {
            text: "action = (3·theta + theta_dot) > 0".into(),
            exact: false,
        };
        assert_eq!(
            lines_under("action = (theta + theta + theta + theta_dot) > 0", &r),
            ["≈ action = (3·theta + theta_dot) > 0"]
        );
        assert!(lines_under("action = (3·theta + theta_dot) > 0", &r).is_empty());
        assert!(lines_under("r0 = theta\n≡ action = (3·theta + theta_dot) > 0", &r).is_empty());
        let longer = Readable {
            text: "action = (theta / theta_dot)·x > 0".into(),
            exact: true,
        };
        assert!(lines_under("action = theta / theta_dot·x > 0", &longer).is_empty());
    }

    #[test]
    fn symbols_count_names_numbers_and_operators() {
        assert_eq!(symbols("action = (3·theta + theta_dot) > 0"), 11);
        assert_eq!(symbols("-15.71·x"), 4);
    }
}
