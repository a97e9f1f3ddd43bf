//! The policy as a Rust function (`std` only): `pub fn policy(obs: &[f64; N]) -> usize` for discrete spaces,
//! `-> [f32; M]` for box spaces.
//!
//! Rust never contracts `a * b + c` into a fused multiply-add and its `f64` methods are the ones the VM calls,
//! so the statements are the VM's operations as written. Every assignment is a `let` (shadowing keeps the
//! code free of `mut` except where a guarded assignment needs one); `as f32` is the round-to-nearest cast
//! that saturates to infinities.

use gprl_core::bytecode::{ActionKind, BinOp, Cmp, UnOp};
use gprl_core::envs::ActionSpace;

use super::straight::{Cond, Expr, Stmt, Value};
use super::{Exportable, finite_literal, input_names};

/// A double as a Rust expression.
fn lit(x: f64) -> String {
    match finite_literal(x) {
        Some(s) if s.starts_with('-') => format!("({s}_f64)"),
        Some(s) => format!("{s}_f64"),
        None if x.is_nan() => "f64::NAN".to_string(),
        None if x > 0.0 => "f64::INFINITY".to_string(),
        None => "f64::NEG_INFINITY".to_string(),
    }
}

/// A float32 bound as a Rust expression.
fn lit_f32(x: f32) -> String {
    if x.is_finite() {
        let s = format!("{x:?}_f32");
        if s.starts_with('-') { format!("({s})") } else { s }
    } else if x > 0.0 {
        "f32::INFINITY".to_string()
    } else {
        "f32::NEG_INFINITY".to_string()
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
            UnOp::Abs => format!("{}.abs()", v(a)),
            UnOp::Exp => format!("pexp({})", v(a)),
            UnOp::Log => format!("plog({})", v(a)),
            UnOp::Sin => format!("{}.sin()", v(a)),
            UnOp::Cos => format!("{}.cos()", v(a)),
            UnOp::Tanh => format!("{}.tanh()", v(a)),
        },
        Expr::Binary(op, a, b) => {
            let (a, b) = (v(a), v(b));
            match op {
                BinOp::Add => format!("{a} + {b}"),
                BinOp::Sub => format!("{a} - {b}"),
                BinOp::Mul => format!("{a} * {b}"),
                BinOp::Div => format!("pdiv({a}, {b})"),
                BinOp::Min => format!("if {a} < {b} {{ {a} }} else {{ {b} }}"),
                BinOp::Max => format!("if {a} > {b} {{ {a} }} else {{ {b} }}"),
                BinOp::Gt => format!("if {a} > {b} {{ 1.0 }} else {{ 0.0 }}"),
                BinOp::Lt => format!("if {a} < {b} {{ 1.0 }} else {{ 0.0 }}"),
            }
        }
        Expr::Select(c, a, b) => format!("if {} > 0.0 {{ {} }} else {{ {} }}", v(c), v(a), v(b)),
    }
}

/// Condition text.
fn cond(c: &Cond, names: &[String]) -> String {
    match c {
        Cond::Cmp(cmp, a, b) => {
            let op = if *cmp == Cmp::Gt { ">" } else { "<" };
            format!("{} {op} {}", value(*a, names), value(*b, names))
        }
        Cond::Not(c) => format!("!({})", cond(c, names)),
        Cond::Or(a, b) => format!("({}) || ({})", cond(a, names), cond(b, names)),
    }
}

/// The whole file.
pub fn render(x: &Exportable) -> String {
    let s = x.straight();
    let names = input_names(&x.env.obs_names);
    let mut out = String::new();
    for l in x.header() {
        out.push_str(format!("// {l}").trim_end());
        out.push('\n');
    }
    out.push('\n');
    let n = s.n_inputs;
    let ret = match s.action {
        ActionKind::Continuous => format!("[f32; {}]", s.outputs.len()),
        _ => "usize".to_string(),
    };
    out.push_str(&format!(
        "/// The action for one observation of {n} values.\n#[allow(unused_variables, unused_assignments, unused_mut, unused_parens, clippy::all)]\npub fn policy(obs: &[f64; {n}]) -> {ret} {{\n"
    ));
    for i in s.inputs_read() {
        let i = usize::from(i);
        out.push_str(&format!("    let {} = obs[{i}];\n", names[i]));
    }
    for st in &s.stmts {
        match st {
            Stmt::Set { dst, expr: e } => out.push_str(&format!("    let r{dst} = {};\n", expr(*e, &names))),
            Stmt::SetIf {
                cond: c,
                dst,
                before,
                expr: e,
            } => {
                out.push_str(&format!("    let mut r{dst} = {};\n", value(*before, &names)));
                out.push_str(&format!(
                    "    if {} {{\n        r{dst} = {};\n    }}\n",
                    cond(c, &names),
                    expr(*e, &names)
                ));
            }
        }
    }
    let outs: Vec<String> = s.outputs.iter().map(|&v| value(v, &names)).collect();
    match s.action {
        ActionKind::Discrete2 => out.push_str(&format!("    if {} > 0.0 {{ 1 }} else {{ 0 }}\n", outs[0])),
        ActionKind::DiscreteN => {
            out.push_str(&format!("    let outputs = [{}];\n", outs.join(", ")));
            out.push_str(
                "    let (mut best, mut best_value) = (0, f64::NEG_INFINITY);\n    for (i, &v) in outputs.iter().enumerate() {\n        if v > best_value {\n            best = i;\n            best_value = v;\n        }\n    }\n    best\n",
            );
        }
        ActionKind::Continuous => {
            let ActionSpace::Box { low, high, .. } = &x.env.action else {
                unreachable!("a continuous program fits box spaces only")
            };
            let dims: Vec<String> = outs
                .iter()
                .enumerate()
                .map(|(i, o)| format!("clip(to_f32({o}), {}, {})", lit_f32(low[i]), lit_f32(high[i])))
                .collect();
            out.push_str(&format!("    [{}]\n", dims.join(", ")));
        }
    }
    out.push_str("}\n\n");
    out.push_str(HELPERS);
    out
}

/// The protected operators and the float32 action mapping.
const HELPERS: &str = r#"/// Protected division: a / b unless |b| <= 1e-4 or b is NaN (then 10000).
#[allow(dead_code)]
fn pdiv(a: f64, b: f64) -> f64 {
    if b.abs() > 1e-4 { a / b } else { 10000.0 }
}

/// Protected exp: e^x unless |x| >= 32 or x is NaN (then 100000).
#[allow(dead_code)]
fn pexp(x: f64) -> f64 {
    if x.abs() < 32.0 { x.exp() } else { 100000.0 }
}

/// Protected log: ln|x| unless |x| <= 1e-5 or x is NaN (then 10000).
#[allow(dead_code)]
fn plog(x: f64) -> f64 {
    if x.abs() > 1e-5 { x.abs().ln() } else { 10000.0 }
}

/// The nearest float32 (ties to even, overflow to an infinity), NaN becomes 0.
#[allow(dead_code)]
fn to_f32(x: f64) -> f32 {
    if x.is_nan() { 0.0 } else { x as f32 }
}

/// low if v < low, else high if v > high, else v (so -0.0 stays -0.0 against a bound of 0.0).
#[allow(dead_code)]
fn clip(v: f32, low: f32, high: f32) -> f32 {
    if v < low { low } else if v > high { high } else { v }
}
"#;
