//! The policy as a C99 function (`<math.h>` only): `int policy(const double obs[N])` for discrete spaces,
//! `void policy(const double obs[N], float action[M])` for box spaces.
//!
//! Every operation is its own statement on `double`s, in the VM's order. The two things a C compiler may
//! otherwise change are ruled out in the file and its build line: contraction of `a * b + c` into a fused
//! multiply-add (`#pragma STDC FP_CONTRACT OFF` for Clang, `-ffp-contract=off` for GCC, which ignores the pragma;
//! `-std=c99` alone also turns it off in GCC) and `-ffast-math` (never). The float32 rounding saturates by an
//! explicit test before the cast, since C leaves the cast of an out-of-range double undefined.

use gprl_core::bytecode::{ActionKind, BinOp, Cmp, UnOp};
use gprl_core::envs::ActionSpace;

use super::straight::{Cond, Expr, Stmt, Value};
use super::{Exportable, finite_literal, input_names};

/// The compiler flags the header recommends and `--check` uses.
pub const CFLAGS: &[&str] = &["-std=c99", "-O2", "-ffp-contract=off"];

/// A double as a C expression.
fn lit(x: f64) -> String {
    match finite_literal(x) {
        Some(s) if s.starts_with('-') => format!("({s})"),
        Some(s) => s,
        None if x.is_nan() => "NAN".to_string(),
        None if x > 0.0 => "INFINITY".to_string(),
        None => "(-INFINITY)".to_string(),
    }
}

/// A float32 bound as a C expression.
fn lit_f32(x: f32) -> String {
    if x.is_finite() {
        let s = format!("{x:?}f");
        if s.starts_with('-') { format!("({s})") } else { s }
    } else if x > 0.0 {
        "INFINITY".to_string()
    } else {
        "(-INFINITY)".to_string()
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
            UnOp::Abs => format!("fabs({})", v(a)),
            UnOp::Exp => format!("pexp({})", v(a)),
            UnOp::Log => format!("plog({})", v(a)),
            UnOp::Sin => format!("sin({})", v(a)),
            UnOp::Cos => format!("cos({})", v(a)),
            UnOp::Tanh => format!("tanh({})", v(a)),
        },
        Expr::Binary(op, a, b) => {
            let (a, b) = (v(a), v(b));
            match op {
                BinOp::Add => format!("{a} + {b}"),
                BinOp::Sub => format!("{a} - {b}"),
                BinOp::Mul => format!("{a} * {b}"),
                BinOp::Div => format!("pdiv({a}, {b})"),
                BinOp::Min => format!("{a} < {b} ? {a} : {b}"),
                BinOp::Max => format!("{a} > {b} ? {a} : {b}"),
                BinOp::Gt => format!("{a} > {b} ? 1.0 : 0.0"),
                BinOp::Lt => format!("{a} < {b} ? 1.0 : 0.0"),
            }
        }
        Expr::Select(c, a, b) => format!("{} > 0.0 ? {} : {}", v(c), v(a), v(b)),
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
    let mut out = String::from("/*\n");
    for l in x.header() {
        // `*/` cannot end the comment early.
        out.push_str(format!(" * {}", l.replace("*/", "* /")).trim_end());
        out.push('\n');
    }
    out.push_str(&format!(
        " *\n * Build: cc {} -c policy.c (link with -lm); never with -ffast-math.\n */\n",
        CFLAGS.join(" ")
    ));
    // Clang honours the standard pragma; GCC ignores it (and warns), so it gets -ffp-contract=off instead.
    out.push_str("#include <math.h>\n\n#ifdef __clang__\n#pragma STDC FP_CONTRACT OFF\n#endif\n\n");
    out.push_str(HELPERS);
    let n = s.n_inputs;
    let signature = match s.action {
        ActionKind::Continuous => {
            format!("void policy(const double obs[{n}], float action[{}])", s.outputs.len())
        }
        _ => format!("int policy(const double obs[{n}])"),
    };
    out.push_str(&format!(
        "\n/* The action for one observation of {n} doubles. */\n{signature}\n{{\n"
    ));
    for i in s.inputs_read() {
        let i = usize::from(i);
        out.push_str(&format!("    const double {} = obs[{i}];\n", names[i]));
    }
    let regs = s.assigned();
    if !regs.is_empty() {
        let list: Vec<String> = regs.iter().map(|r| format!("r{r}")).collect();
        out.push_str(&format!("    double {};\n", list.join(", ")));
    }
    for st in &s.stmts {
        match st {
            Stmt::Set { dst, expr: e } => out.push_str(&format!("    r{dst} = {};\n", expr(*e, &names))),
            Stmt::SetIf {
                cond: c,
                dst,
                before,
                expr: e,
            } => {
                if *before != Value::Reg(*dst) {
                    out.push_str(&format!("    r{dst} = {};\n", value(*before, &names)));
                }
                out.push_str(&format!(
                    "    if ({}) {{\n        r{dst} = {};\n    }}\n",
                    cond(c, &names),
                    expr(*e, &names)
                ));
            }
        }
    }
    let outs: Vec<String> = s.outputs.iter().map(|&v| value(v, &names)).collect();
    match s.action {
        ActionKind::Discrete2 => out.push_str(&format!("    return {} > 0.0 ? 1 : 0;\n", outs[0])),
        ActionKind::DiscreteN => {
            out.push_str(&format!(
                "    const double outputs[{}] = {{{}}};\n",
                outs.len(),
                outs.join(", ")
            ));
            out.push_str(&format!(
                "    int best = 0;\n    double best_value = -INFINITY;\n    for (int i = 0; i < {}; i++) {{\n        if (outputs[i] > best_value) {{\n            best = i;\n            best_value = outputs[i];\n        }}\n    }}\n    return best;\n",
                outs.len()
            ));
        }
        ActionKind::Continuous => {
            let ActionSpace::Box { low, high, .. } = &x.env.action else {
                unreachable!("a continuous program fits box spaces only")
            };
            for (i, o) in outs.iter().enumerate() {
                out.push_str(&format!(
                    "    action[{i}] = clip(to_f32({o}), {}, {});\n",
                    lit_f32(low[i]),
                    lit_f32(high[i])
                ));
            }
        }
    }
    out.push_str("}\n");
    out
}

/// The protected operators and the float32 action mapping.
const HELPERS: &str = r#"/* Protected division: a / b unless |b| <= 1e-4 or b is NaN (then 10000). */
static inline double pdiv(double a, double b) { return fabs(b) > 1e-4 ? a / b : 10000.0; }

/* Protected exp: e^x unless |x| >= 32 or x is NaN (then 100000). */
static inline double pexp(double x) { return fabs(x) < 32.0 ? exp(x) : 100000.0; }

/* Protected log: ln|x| unless |x| <= 1e-5 or x is NaN (then 10000). */
static inline double plog(double x) { return fabs(x) > 1e-5 ? log(fabs(x)) : 10000.0; }

/* The nearest float32 (ties to even; doubles from 2^128 - 2^103 up round to an infinity), NaN becomes 0. */
static inline float to_f32(double x)
{
    if (x != x) return 0.0f;
    if (fabs(x) >= 0x1.ffffffp127) return x > 0.0 ? INFINITY : -INFINITY;
    return (float)x;
}

/* low if v < low, else high if v > high, else v (so -0.0 stays -0.0 against a bound of 0.0). */
static inline float clip(float v, float low, float high) { return v < low ? low : (v > high ? high : v); }
"#;
