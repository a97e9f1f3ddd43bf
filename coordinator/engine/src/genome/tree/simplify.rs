//! Semantics-preserving simplification: the simplified tree gives the same f64, bit for bit, as the original
//! for every input (NaN and ±inf included; only NaN payloads are not promised). Rewrites used, all exact:
//!
//! - constant subtrees fold to their value, computed with the protected semantics (kept unfolded when the
//!   value is not finite, since trees hold finite constants only);
//! - `if(c, a, b)` with a constant `c` becomes `a` or `b`; `if(c, a, a)` becomes `a`; an `if` nested in a
//!   branch of an `if` with the same condition takes that branch (`if(c, if(c, p, q), r)` → `if(c, p, r)`);
//! - `x·1`, `1·x`, `x / 1`, `x + (−0)`, `(−0) + x`, `x − 0` become `x`;
//! - `x / c` with a constant `|c| ≤ 1e-4` becomes `10000` (the protected result, whatever `x` is);
//! - `x + x` (the same subtree twice) becomes `2·x`: doubling is exact, so both give the same value for
//!   every finite `x`, the same ±inf on overflow and for `x = ±inf`, the sign of ±0, and NaN for NaN. The
//!   product costs 2 + c(x) against 1 + 2·c(x), so it is never more complex.
//!
//! Deliberately not done because they are not exact in floating point: `x + 0` (wrong for `x = −0`),
//! `x − x` or `x·0` (NaN/inf), `x / x`, and reassociation such as `(x + 2) + 3 → x + 5` (rounding).

use super::expr::Expr;
use super::node::{DIV_EPSILON, DIV_FALLBACK, Node, Tree};

/// The simplified form of a tree (never larger, never more complex).
pub(crate) fn simplify_tree(tree: &Tree) -> Tree {
    let mut e = Expr::from_tree(tree);
    // One bottom-up pass almost always reaches the fixed point; loop in case a rewrite exposed another.
    loop {
        let (next, changed) = simplify(e);
        e = next;
        if !changed {
            break;
        }
    }
    e.to_tree()
}

/// The tree with the two operands of every `+` and `×` in a canonical order (by their prefix text), so that
/// trees equal up to commuting those operands become identical. Exact: IEEE addition and multiplication are
/// commutative (NaN payloads aside). Used to recognise copies of one policy, not to print formulas.
pub(crate) fn canonical_tree(tree: &Tree) -> Tree {
    canonical(Expr::from_tree(tree)).to_tree()
}

/// [`canonical_tree`] on the nested form, bottom-up.
fn canonical(e: Expr) -> Expr {
    match e {
        Expr::Op(op, args) => {
            let mut args: Vec<Expr> = args.into_iter().map(canonical).collect();
            if matches!(op, Node::Add | Node::Mul) {
                // The prefix text is injective (constants print in their shortest round-trip form).
                args.sort_by_cached_key(|a| a.to_tree().to_string());
            }
            Expr::Op(op, args)
        }
        leaf => leaf,
    }
}

/// One bottom-up pass; also says whether anything changed.
pub(crate) fn simplify(e: Expr) -> (Expr, bool) {
    match e {
        Expr::Op(op, args) => {
            let mut changed = false;
            let args: Vec<Expr> = args
                .into_iter()
                .map(|a| {
                    let (s, c) = simplify(a);
                    changed |= c;
                    s
                })
                .collect();
            match rewrite(op, args) {
                Ok(out) => (out, true),
                Err(args) => (Expr::Op(op, args), changed),
            }
        }
        leaf => (leaf, false),
    }
}

/// Applies the first matching rule to `op(args)` (whose arguments are already simplified), or gives the
/// arguments back when none applies.
fn rewrite(op: Node, mut args: Vec<Expr>) -> Result<Expr, Vec<Expr>> {
    if op == Node::If {
        // A malformed `if` (not three arguments) is given back unchanged by `?`.
        let [c, a, b]: [Expr; 3] = args.try_into()?;
        if let Some(v) = c.as_const() {
            return Ok(if v > 0.0 { a } else { b });
        }
        // A branch that is an `if` on the same condition always takes that same side.
        let mut nested = false;
        let mut take = |branch: Expr, side: usize| match branch {
            Expr::Op(Node::If, inner) if inner[0].same(&c) => {
                nested = true;
                inner.into_iter().nth(side).expect("if has three arguments")
            }
            other => other,
        };
        let a = take(a, 1);
        let b = take(b, 2);
        if a.same(&b) {
            return Ok(a);
        }
        return if nested {
            Ok(Expr::Op(Node::If, vec![c, a, b]))
        } else {
            Err(vec![c, a, b])
        };
    }
    if let Some(consts) = args.iter().map(Expr::as_const).collect::<Option<Vec<f64>>>() {
        let v = op.apply(&consts);
        if v.is_finite() {
            return Ok(Expr::Const(v));
        }
        return Err(args);
    }
    let is = |e: &Expr, bits: u64| e.as_const().is_some_and(|c| c.to_bits() == bits);
    let one = 1.0f64.to_bits();
    let pos_zero = 0.0f64.to_bits();
    let neg_zero = (-0.0f64).to_bits();
    let keep = match op {
        Node::Mul if is(&args[1], one) => Some(0),
        Node::Mul if is(&args[0], one) => Some(1),
        Node::Div if is(&args[1], one) => Some(0),
        Node::Add if is(&args[1], neg_zero) => Some(0),
        Node::Add if is(&args[0], neg_zero) => Some(1),
        Node::Sub if is(&args[1], pos_zero) => Some(0),
        _ => None,
    };
    if let Some(k) = keep {
        return Ok(args.swap_remove(k));
    }
    if op == Node::Add && args[0].same(&args[1]) {
        let x = args.swap_remove(0);
        return Ok(Expr::Op(Node::Mul, vec![Expr::Const(2.0), x]));
    }
    if op == Node::Div
        && let Some(c) = args[1].as_const()
        && c.abs() <= DIV_EPSILON
    {
        return Ok(Expr::Const(DIV_FALLBACK));
    }
    Err(args)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn canonical_order_identifies_commuted_sums_and_products_only() {
        let canon = |input: &str| canonical_tree(&input.parse::<Tree>().unwrap()).to_string();
        assert_eq!(canon("add(x3, x2)"), canon("add(x2, x3)"));
        assert_eq!(canon("mul(x1, 2.0)"), canon("mul(2.0, x1)"));
        assert_eq!(
            canon("if(add(x0, mul(x1, x2)), x0, x1)"),
            canon("if(add(mul(x2, x1), x0), x0, x1)")
        );
        assert_ne!(canon("sub(x0, x1)"), canon("sub(x1, x0)"));
        assert_ne!(canon("div(x0, x1)"), canon("div(x1, x0)"));
        assert_ne!(canon("if(x0, x1, x2)"), canon("if(x0, x2, x1)"));
        assert_ne!(canon("add(x0, 0.0)"), canon("add(x0, -0.0)"));
        // Same values for every input (the reordered form computes what the original computes).
        let t: Tree = "add(mul(x1, sub(x0, 3.5)), div(x2, x0))".parse().unwrap();
        let c = canonical_tree(&t);
        for i in 0..1000u64 {
            let x: Vec<f64> = (0..3)
                .map(|k| f64::from_bits(gprl_core::rng::mix64(3 * i + k)))
                .collect();
            let (a, b) = (t.eval(&x), c.eval(&x));
            assert!(a.to_bits() == b.to_bits() || (a.is_nan() && b.is_nan()), "{x:?}");
        }
    }

    #[test]
    fn doubling_equals_adding_a_value_to_itself_bit_for_bit() {
        let t: Tree = "add(x0, x0)".parse().unwrap();
        let s = simplify_tree(&t);
        assert_eq!(s.to_string(), "mul(2.0, x0)");
        assert!(s.complexity() <= t.complexity());
        let specials = [
            0.0,
            -0.0,
            1.0,
            -3.5,
            f64::MIN_POSITIVE,
            f64::MIN_POSITIVE / 3.0, // subnormal
            -f64::from_bits(1),      // the smallest negative subnormal
            f64::MAX,                // overflows to inf
            f64::MIN,
            f64::MAX / 2.0 + 1e292,
            f64::INFINITY,
            f64::NEG_INFINITY,
            0.1 + 0.2,
            1e-300,
        ];
        // Arbitrary bit patterns: every exponent, subnormals, NaNs.
        let random = (0..10_000u64).map(|i| f64::from_bits(gprl_core::rng::mix64(i)));
        for x in specials.into_iter().chain(random) {
            let (a, b) = (t.eval(&[x]), s.eval(&[x]));
            if x.is_nan() {
                assert!(a.is_nan() && b.is_nan(), "{x:e}");
            } else {
                assert_eq!(a.to_bits(), b.to_bits(), "x = {x:e}: {a:e} vs {b:e}");
            }
        }
        assert!(s.eval(&[f64::NAN]).is_nan());
    }

    #[test]
    fn rewrites_are_the_exact_ones() {
        let check = |input: &str, expect: &str| {
            let t: Tree = input.parse().unwrap();
            assert_eq!(simplify_tree(&t).to_string(), expect, "{input}");
        };
        check("add(2, 3)", "5.0");
        check("add(x0, mul(2, 3))", "add(x0, 6.0)");
        check("sin(div(exp(1), log(2)))", &(1f64.exp() / 2f64.ln()).sin().to_string());
        check("if(1, x0, x1)", "x0");
        check("if(-1, x0, x1)", "x1");
        check("if(0, x0, x1)", "x1");
        check("if(sub(2, 2), x0, x1)", "x1");
        check("if(x0, x1, x1)", "x1");
        check("if(x0, -0.0, 0.0)", "if(x0, -0.0, 0.0)");
        check("if(x0, if(x0, x1, x2), x3)", "if(x0, x1, x3)");
        check("if(x0, x3, if(x0, x1, x2))", "if(x0, x3, x2)");
        check("if(x0, if(x0, x1, x2), if(x0, x3, x1))", "x1");
        check("if(x0, if(x1, x1, x2), x3)", "if(x0, if(x1, x1, x2), x3)");
        check("mul(x0, 1)", "x0");
        check("mul(1, x0)", "x0");
        check("div(x0, 1)", "x0");
        check("div(1, x0)", "div(1.0, x0)");
        check("add(x0, -0.0)", "x0");
        check("add(-0.0, x0)", "x0");
        check("sub(x0, 0)", "x0");
        check("div(x0, 0.00001)", "10000.0");
        check("div(x0, sub(3, 3))", "10000.0");
        check("exp(40)", "100000.0");
        check("log(0)", "10000.0");
        // Not exact, so kept: x + 0 (x = -0), x - x and x·0 (inf, NaN), reassociation (rounding), overflow.
        check("add(x0, 0)", "add(x0, 0.0)");
        check("sub(x0, -0.0)", "sub(x0, -0.0)");
        check("sub(x0, x0)", "sub(x0, x0)");
        check("mul(x0, 0)", "mul(x0, 0.0)");
        check("div(x0, x0)", "div(x0, x0)");
        check("add(x0, x0)", "mul(2.0, x0)");
        check("add(mul(x0, x1), mul(x0, x1))", "mul(2.0, mul(x0, x1))");
        check("add(add(x0, x0), add(x0, x0))", "mul(2.0, mul(2.0, x0))");
        check("add(x0, x1)", "add(x0, x1)");
        check("add(mul(x0, x1), mul(x1, x0))", "add(mul(x0, x1), mul(x1, x0))");
        check("add(add(x0, 2), 3)", "add(add(x0, 2.0), 3.0)");
        check("mul(1e200, 1e200)", "mul(1e200, 1e200)");
        check("add(x0, mul(1e200, 1e200))", "add(x0, mul(1e200, 1e200))");
    }
}
