//! The policy as a Python 3 function (standard library only): `policy(obs)` takes the observation (a sequence
//! of floats) and returns the action: an `int` for discrete spaces, a list of floats (each a float32 value)
//! for box spaces.
//!
//! Python floats are binary64 and CPython's `+ - * /` are the IEEE operations, evaluated one operation per
//! statement in the VM's order. `math.sin`/`math.cos` raise on an infinity where C gives NaN, so they are
//! wrapped (`x - x` is `0.0` exactly for finite `x`, NaN otherwise); the float32 rounding is `array("f")`,
//! the C cast, after an explicit overflow test (a double at least `2^128 - 2^103` in magnitude rounds to an
//! infinity).

use gprl_core::bytecode::{ActionKind, BinOp, Cmp, UnOp};
use gprl_core::envs::ActionSpace;

use super::straight::{Cond, Expr, Stmt, Value};
use super::{Exportable, finite_literal, input_names};

/// A double as a Python expression.
fn lit(x: f64) -> String {
    match finite_literal(x) {
        Some(s) if s.starts_with('-') => format!("({s})"),
        Some(s) => s,
        None if x.is_nan() => "math.nan".to_string(),
        None if x > 0.0 => "math.inf".to_string(),
        None => "(-math.inf)".to_string(),
    }
}

/// Operand text.
fn value(v: Value, names: &[String]) -> String {
    match v {
        Value::Const(x) => lit(x),
        Value::Input(i) => names[usize::from(i)].clone(),
        Value::Reg(r) => format!("r{r}"),
    }
}

/// Right-hand side text.
fn expr(e: Expr, names: &[String]) -> String {
    let v = |x| value(x, names);
    match e {
        Expr::Value(a) => v(a),
        Expr::Unary(op, a) => match op {
            UnOp::Neg => format!("-{}", v(a)),
            UnOp::Abs => format!("abs({})", v(a)),
            UnOp::Exp => format!("pexp({})", v(a)),
            UnOp::Log => format!("plog({})", v(a)),
            UnOp::Sin => format!("psin({})", v(a)),
            UnOp::Cos => format!("pcos({})", v(a)),
            UnOp::Tanh => format!("math.tanh({})", v(a)),
        },
        Expr::Binary(op, a, b) => {
            let (a, b) = (v(a), v(b));
            match op {
                BinOp::Add => format!("{a} + {b}"),
                BinOp::Sub => format!("{a} - {b}"),
                BinOp::Mul => format!("{a} * {b}"),
                BinOp::Div => format!("pdiv({a}, {b})"),
                BinOp::Min => format!("{a} if {a} < {b} else {b}"),
                BinOp::Max => format!("{a} if {a} > {b} else {b}"),
                BinOp::Gt => format!("1.0 if {a} > {b} else 0.0"),
                BinOp::Lt => format!("1.0 if {a} < {b} else 0.0"),
            }
        }
        Expr::Select(c, a, b) => format!("{} if {} > 0.0 else {}", v(a), v(c), v(b)),
    }
}

/// Condition text.
fn cond(c: &Cond, names: &[String]) -> String {
    match c {
        Cond::Cmp(cmp, a, b) => {
            let op = if *cmp == Cmp::Gt { ">" } else { "<" };
            format!("{} {op} {}", value(*a, names), value(*b, names))
        }
        Cond::Not(c) => format!("not ({})", cond(c, names)),
        Cond::Or(a, b) => format!("({}) or ({})", cond(a, names), cond(b, names)),
    }
}

/// The whole file.
pub fn render(x: &Exportable) -> String {
    let s = x.straight();
    let names = input_names(&x.env.obs_names);
    let mut out = String::new();
    out.push_str("# -*- coding: utf-8 -*-\n");
    for l in x.header() {
        out.push_str(format!("# {l}").trim_end());
        out.push('\n');
    }
    out.push_str(
        "\"\"\"Usage: `from policy import policy; action = policy(observation)`.\"\"\"\n\nimport math\nfrom array import array\n\n\n",
    );
    out.push_str(HELPERS);
    out.push_str("\n\ndef policy(obs):\n");
    out.push_str(&format!(
        "    \"\"\"The action for one observation of {} floats.\"\"\"\n",
        s.n_inputs
    ));
    out.push_str(&format!(
        "    if len(obs) != {}:\n        raise ValueError(\"expected {} observation values, got %d\" % len(obs))\n",
        s.n_inputs, s.n_inputs
    ));
    for i in s.inputs_read() {
        let i = usize::from(i);
        out.push_str(&format!("    {} = float(obs[{i}])\n", names[i]));
    }
    for st in &s.stmts {
        match st {
            Stmt::Set { dst, expr: e } => out.push_str(&format!("    r{dst} = {}\n", expr(*e, &names))),
            Stmt::SetIf {
                cond: c,
                dst,
                before,
                expr: e,
            } => {
                if *before != Value::Reg(*dst) {
                    out.push_str(&format!("    r{dst} = {}\n", value(*before, &names)));
                }
                out.push_str(&format!(
                    "    if {}:\n        r{dst} = {}\n",
                    cond(c, &names),
                    expr(*e, &names)
                ));
            }
        }
    }
    let outs: Vec<String> = s.outputs.iter().map(|&v| value(v, &names)).collect();
    match s.action {
        ActionKind::Discrete2 => out.push_str(&format!("    return 1 if {} > 0.0 else 0\n", outs[0])),
        ActionKind::DiscreteN => {
            out.push_str(&format!("    outputs = [{}]\n", outs.join(", ")));
            out.push_str(
                "    best, best_value = 0, -math.inf\n    for i, v in enumerate(outputs):\n        if v > best_value:\n            best, best_value = i, v\n    return best\n",
            );
        }
        ActionKind::Continuous => {
            let ActionSpace::Box { low, high, .. } = &x.env.action else {
                unreachable!("a continuous program fits box spaces only")
            };
            let dims: Vec<String> = outs
                .iter()
                .enumerate()
                .map(|(i, o)| {
                    format!(
                        "clip(to_f32({o}), {}, {})",
                        lit(f64::from(low[i])),
                        lit(f64::from(high[i]))
                    )
                })
                .collect();
            out.push_str(&format!("    return [{}]\n", dims.join(", ")));
        }
    }
    out
}

/// The protected operators, the NaN-giving `sin`/`cos`, and the float32 action mapping.
const HELPERS: &str = r#"def pdiv(a, b):
    """Protected division: a / b unless |b| <= 1e-4 or b is NaN (then 10000)."""
    return a / b if abs(b) > 1e-4 else 10000.0


def pexp(x):
    """Protected exp: e^x unless |x| >= 32 or x is NaN (then 100000)."""
    return math.exp(x) if abs(x) < 32.0 else 100000.0


def plog(x):
    """Protected log: ln|x| unless |x| <= 1e-5 or x is NaN (then 10000)."""
    return math.log(abs(x)) if abs(x) > 1e-5 else 10000.0


def psin(x):
    """sin, NaN for an infinity as in C (math.sin raises there)."""
    return math.sin(x) if x - x == 0.0 else x - x


def pcos(x):
    """cos, NaN for an infinity as in C (math.cos raises there)."""
    return math.cos(x) if x - x == 0.0 else x - x


# Doubles at least this large in magnitude round to a float32 infinity (2^128 - 2^103).
F32_OVERFLOW = 3.4028235677973366e38


def to_f32(x):
    """The nearest float32 (ties to even; overflow to an infinity), NaN becomes 0.0."""
    if x != x:
        return 0.0
    if abs(x) >= F32_OVERFLOW:
        return math.copysign(math.inf, x)
    return array("f", [x])[0]


def clip(v, low, high):
    """low if v < low, else high if v > high, else v (so -0.0 stays -0.0 against a bound of 0.0)."""
    return low if v < low else (high if v > high else v)
"#;
