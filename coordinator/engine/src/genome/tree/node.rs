//! Tree nodes, the protected operators they compute, and [`Tree`]: a validated parse tree stored as a
//! prefix (DEAP-like) node vector, so that every subtree is a contiguous slice.

use serde::{Deserialize, Serialize};

// The protected operators are the VM's own functions, so the tree interpreter, compile-time folding and
// the bytecode share one definition of the semantics.
pub(crate) use gprl_core::bytecode::vm::{
    DIV_EPSILON, DIV_FALLBACK, protected_div as pdiv, protected_exp as pexp, protected_log as plog,
};

/// Trees higher than this are refused outright, whatever the configuration (whose default limit is 17): it
/// bounds the recursion of every tree algorithm. Compiled programs need at most `height + 1` registers for
/// unary/binary trees and `2·height + 1` with `if` nodes (Sethi–Ullman ordering), so a tree this high still
/// fits the VM's 255 registers.
pub(crate) const HARD_MAX_HEIGHT: u32 = 100;

/// `if(c, a, b)`: `a` if `c > 0`, else `b` (NaN picks `b`).
#[inline]
pub(crate) fn select(c: f64, a: f64, b: f64) -> f64 {
    if c > 0.0 { a } else { b }
}

/// One node of a parse tree: a function (its arguments follow it in prefix order) or a terminal.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Node {
    /// `a + b`.
    Add,
    /// `a - b`.
    Sub,
    /// `a * b`.
    Mul,
    /// Protected division, see [`pdiv`].
    Div,
    /// `if(c, a, b)`, see [`select`].
    If,
    /// Protected exponential, see [`pexp`].
    Exp,
    /// Protected logarithm, see [`plog`].
    Log,
    /// `sin x`.
    Sin,
    /// A state variable: the observation at this index.
    Var(u16),
    /// An ephemeral constant (always finite).
    Const(f64),
}

impl Node {
    /// Number of arguments (0 for terminals).
    pub fn arity(self) -> usize {
        match self {
            Node::Add | Node::Sub | Node::Mul | Node::Div => 2,
            Node::If => 3,
            Node::Exp | Node::Log | Node::Sin => 1,
            Node::Var(_) | Node::Const(_) => 0,
        }
    }

    /// The node's elementary cost in the complexity objective (the authors' table: add, sub, mul,
    /// constants and variables 1; div 2; log and exp 3; sin 4; if-then-else 5).
    pub(crate) fn cost(self) -> u32 {
        match self {
            Node::Add | Node::Sub | Node::Mul | Node::Var(_) | Node::Const(_) => 1,
            Node::Div => 2,
            Node::Log | Node::Exp => 3,
            Node::Sin => 4,
            Node::If => 5,
        }
    }

    /// The function's name in the prefix text form (`add`, `if`, …); `None` for terminals.
    pub(crate) fn name(self) -> Option<&'static str> {
        Some(match self {
            Node::Add => "add",
            Node::Sub => "sub",
            Node::Mul => "mul",
            Node::Div => "div",
            Node::If => "if",
            Node::Exp => "exp",
            Node::Log => "log",
            Node::Sin => "sin",
            Node::Var(_) | Node::Const(_) => return None,
        })
    }

    /// The function called `name` in the prefix text form, if any.
    pub(crate) fn from_name(name: &str) -> Option<Node> {
        Some(match name {
            "add" => Node::Add,
            "sub" => Node::Sub,
            "mul" => Node::Mul,
            "div" => Node::Div,
            "if" => Node::If,
            "exp" => Node::Exp,
            "log" => Node::Log,
            "sin" => Node::Sin,
            _ => return None,
        })
    }

    /// Applies a function node to its evaluated arguments (`args.len() == arity`), with the protected
    /// semantics. Terminals are not functions: a `Var` or `Const` here is a caller bug and yields NaN.
    #[inline]
    pub(crate) fn apply(self, args: &[f64]) -> f64 {
        match self {
            Node::Add => args[0] + args[1],
            Node::Sub => args[0] - args[1],
            Node::Mul => args[0] * args[1],
            Node::Div => pdiv(args[0], args[1]),
            Node::If => select(args[0], args[1], args[2]),
            Node::Exp => pexp(args[0]),
            Node::Log => plog(args[0]),
            Node::Sin => args[0].sin(),
            Node::Var(_) | Node::Const(_) => f64::NAN,
        }
    }
}

/// Why a node vector is not a valid tree.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum TreeError {
    /// The node vector is empty.
    #[error("a tree needs at least one node")]
    Empty,
    /// The prefix vector ends before every function got its arguments.
    #[error("the prefix node vector ends early: {missing} argument(s) missing")]
    MissingArguments {
        /// How many arguments were still expected when the vector ended.
        missing: usize,
    },
    /// Nodes remain after the root's subtree is complete.
    #[error("{extra} node(s) after the end of the tree (at index {at})")]
    TrailingNodes {
        /// Index of the first node past the tree.
        at: usize,
        /// How many nodes follow the complete tree.
        extra: usize,
    },
    /// A constant is NaN or infinite (trees hold finite constants only).
    #[error("constant at node {at} is not finite: {value}")]
    NonFiniteConstant {
        /// Index of the offending node.
        at: usize,
        /// Its value.
        value: f64,
    },
    /// The tree is higher than [`HARD_MAX_HEIGHT`].
    #[error("tree height {height} exceeds the hard limit {HARD_MAX_HEIGHT}")]
    TooHigh {
        /// The tree's height.
        height: u32,
    },
}

/// A parse tree in prefix order: each function node is followed by its arguments' subtrees. Always valid
/// (complete, finite constants, height at most [`HARD_MAX_HEIGHT`]): build one with [`Tree::new`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "Vec<Node>", into = "Vec<Node>")]
pub struct Tree {
    nodes: Vec<Node>,
}

impl TryFrom<Vec<Node>> for Tree {
    type Error = TreeError;

    fn try_from(nodes: Vec<Node>) -> Result<Tree, TreeError> {
        Tree::new(nodes)
    }
}

impl From<Tree> for Vec<Node> {
    fn from(tree: Tree) -> Vec<Node> {
        tree.nodes
    }
}

impl Tree {
    /// Validates a prefix node vector as a tree.
    pub fn new(nodes: Vec<Node>) -> Result<Tree, TreeError> {
        if nodes.is_empty() {
            return Err(TreeError::Empty);
        }
        for (at, node) in nodes.iter().enumerate() {
            if let Node::Const(value) = *node
                && !value.is_finite()
            {
                return Err(TreeError::NonFiniteConstant { at, value });
            }
        }
        let end = subtree_end_checked(&nodes, 0)?;
        if end != nodes.len() {
            return Err(TreeError::TrailingNodes {
                at: end,
                extra: nodes.len() - end,
            });
        }
        let height = height_of(&nodes);
        if height > HARD_MAX_HEIGHT {
            return Err(TreeError::TooHigh { height });
        }
        Ok(Tree { nodes })
    }

    /// The nodes in prefix order.
    pub fn nodes(&self) -> &[Node] {
        &self.nodes
    }

    /// Number of nodes.
    pub fn len(&self) -> usize {
        self.nodes.len()
    }

    /// Always false: a tree has at least one node (provided for API symmetry with `len`).
    pub fn is_empty(&self) -> bool {
        self.nodes.is_empty()
    }

    /// Height: the number of edges on the longest root-to-leaf path (a lone terminal has height 0, as in
    /// DEAP).
    pub fn height(&self) -> u32 {
        height_of(&self.nodes)
    }

    /// One past the last node of the subtree rooted at `start`.
    pub(crate) fn subtree_end(&self, start: usize) -> usize {
        subtree_end(&self.nodes, start)
    }

    /// Sum of the nodes' elementary costs (see [`Node::cost`]).
    pub fn complexity(&self) -> u32 {
        self.nodes.iter().map(|n| n.cost()).sum()
    }

    /// The largest observation index read, if any variable occurs.
    pub fn max_input(&self) -> Option<u16> {
        self.nodes
            .iter()
            .filter_map(|n| match n {
                Node::Var(i) => Some(*i),
                _ => None,
            })
            .max()
    }

    /// Evaluates the tree on `inputs` with the protected semantics.
    ///
    /// # Panics
    /// If a variable indexes past `inputs` (check with [`Tree::max_input`] first).
    pub(crate) fn eval(&self, inputs: &[f64]) -> f64 {
        // Reverse prefix order is postfix order of the mirrored tree: the stack top is the first argument.
        let mut stack: Vec<f64> = Vec::with_capacity(self.nodes.len());
        let mut args = [0.0f64; 3];
        for node in self.nodes.iter().rev() {
            let value = match *node {
                Node::Var(i) => inputs[usize::from(i)],
                Node::Const(c) => c,
                op => {
                    let k = op.arity();
                    for slot in args.iter_mut().take(k) {
                        *slot = stack.pop().expect("a validated tree never underflows");
                    }
                    op.apply(&args[..k])
                }
            };
            stack.push(value);
        }
        stack.pop().expect("a validated tree leaves one value")
    }

    /// This tree with the subtree `start..end` replaced by `replacement` (a complete prefix subtree), unchecked
    /// for height; the result is a valid tree structure because whole subtrees are swapped.
    pub(crate) fn splice(&self, start: usize, end: usize, replacement: &[Node]) -> Vec<Node> {
        let mut nodes = Vec::with_capacity(self.nodes.len() - (end - start) + replacement.len());
        nodes.extend_from_slice(&self.nodes[..start]);
        nodes.extend_from_slice(replacement);
        nodes.extend_from_slice(&self.nodes[end..]);
        nodes
    }

    /// Wraps a node vector known to be valid (built from valid parts by the crate's own algorithms).
    pub(crate) fn from_valid(nodes: Vec<Node>) -> Tree {
        debug_assert!(
            Tree::new(nodes.clone()).is_ok(),
            "internal tree construction broke an invariant"
        );
        Tree { nodes }
    }
}

/// One past the subtree starting at `start` of a valid prefix vector.
pub(crate) fn subtree_end(nodes: &[Node], start: usize) -> usize {
    let mut need = 1usize;
    let mut i = start;
    while need > 0 {
        need = need - 1 + nodes[i].arity();
        i += 1;
    }
    i
}

/// Like [`subtree_end`], but reports a vector that ends early.
fn subtree_end_checked(nodes: &[Node], start: usize) -> Result<usize, TreeError> {
    let mut need = 1usize;
    let mut i = start;
    while need > 0 {
        let Some(node) = nodes.get(i) else {
            return Err(TreeError::MissingArguments { missing: need });
        };
        need = need - 1 + node.arity();
        i += 1;
    }
    Ok(i)
}

/// Height of a complete prefix vector, without recursion (depths tracked on an explicit stack).
pub(crate) fn height_of(nodes: &[Node]) -> u32 {
    let mut pending: Vec<u32> = vec![0]; // Depths of the subtrees still to be read, next on top.
    let mut height = 0u32;
    for node in nodes {
        let Some(depth) = pending.pop() else { break };
        height = height.max(depth);
        for _ in 0..node.arity() {
            pending.push(depth + 1);
        }
    }
    height
}

#[cfg(test)]
mod tests {
    use super::*;

    fn same(a: f64, b: f64) -> bool {
        a.to_bits() == b.to_bits() || (a.is_nan() && b.is_nan())
    }

    #[test]
    fn protected_operators_match_the_paper_at_their_boundaries() {
        let nan = f64::NAN;
        let check =
            |what: &str, got: f64, expect: f64| assert!(same(got, expect), "{what}: got {got}, expected {expect}");
        check("div by 1e-4", pdiv(1.0, 1e-4), 10_000.0);
        check("div by -1e-4", pdiv(1.0, -1e-4), 10_000.0);
        check("div by 2e-4", pdiv(1.0, 2e-4), 5_000.0);
        check("div by -0", pdiv(1.0, -0.0), 10_000.0);
        check("div by NaN", pdiv(1.0, nan), 10_000.0);
        check("div by inf", pdiv(1.0, f64::INFINITY), 0.0);
        check("div NaN by 2", pdiv(nan, 2.0), nan);
        check("exp 31.5", pexp(31.5), 31.5f64.exp());
        check("exp 32", pexp(32.0), 100_000.0);
        check("exp -32", pexp(-32.0), 100_000.0);
        check("exp NaN", pexp(nan), 100_000.0);
        check("log -e", plog(-std::f64::consts::E), 1.0);
        check("log 1e-5", plog(1e-5), 10_000.0);
        check("log 2e-5", plog(2e-5), 2e-5f64.ln());
        check("log NaN", plog(nan), 10_000.0);
        check("log -inf", plog(f64::NEG_INFINITY), f64::INFINITY);
        check("if 0", select(0.0, 1.0, 2.0), 2.0);
        check("if NaN", select(nan, 1.0, 2.0), 2.0);
        check("if tiny", select(5e-324, 1.0, 2.0), 1.0);
    }

    #[test]
    fn invalid_node_vectors_are_refused_with_the_reason() {
        use Node::*;
        let check = |nodes: Vec<Node>, expect: TreeError| assert_eq!(Tree::new(nodes), Err(expect));
        check(vec![], TreeError::Empty);
        check(vec![Add, Var(0)], TreeError::MissingArguments { missing: 1 });
        check(vec![If], TreeError::MissingArguments { missing: 3 });
        check(
            vec![Var(0), Var(1), Const(2.0)],
            TreeError::TrailingNodes { at: 1, extra: 2 },
        );
        let bad = Tree::new(vec![Sin, Const(f64::INFINITY)]);
        assert!(
            matches!(bad, Err(TreeError::NonFiniteConstant { at: 1, .. })),
            "{bad:?}"
        );
        let mut deep = vec![Sin; HARD_MAX_HEIGHT as usize + 1];
        deep.push(Var(0));
        check(
            deep,
            TreeError::TooHigh {
                height: HARD_MAX_HEIGHT + 1,
            },
        );
    }

    #[test]
    fn height_complexity_and_value_of_hand_built_trees() {
        // (prefix text, height, complexity, value at inputs [2, -3, 0.5])
        let cases: &[(&str, u32, u32, f64)] = &[
            ("x0", 0, 1, 2.0),
            ("1.5", 0, 1, 1.5),
            ("add(x0, 1.5)", 1, 3, 3.5),
            ("sub(x0, x1)", 1, 3, 5.0),
            ("mul(x0, x1)", 1, 3, -6.0),
            ("div(x0, x2)", 1, 4, 4.0),
            ("div(x0, sub(x0, x0))", 2, 6, 10_000.0),
            ("if(x1, x0, x2)", 1, 8, 0.5),
            ("if(x0, x0, x2)", 1, 8, 2.0),
            ("exp(x2)", 1, 4, 0.5f64.exp()),
            ("log(x1)", 1, 4, 3.0f64.ln()),
            ("sin(mul(x0, x0))", 2, 7, 4.0f64.sin()),
            ("if(sub(x0, 2), exp(x1), log(add(x2, x2)))", 3, 5 + 3 + 3 + 3 + 4, 0.0),
        ];
        for &(text, height, complexity, value) in cases {
            let t: Tree = text.parse().unwrap();
            assert_eq!(t.height(), height, "height of {text}");
            assert_eq!(t.complexity(), complexity, "complexity of {text}");
            assert!(
                same(t.eval(&[2.0, -3.0, 0.5]), value),
                "value of {text}: {}",
                t.eval(&[2.0, -3.0, 0.5])
            );
        }
    }

    #[test]
    fn serde_refuses_invalid_trees() {
        let t: Tree = "add(x0, -2.5)".parse().unwrap();
        let json = serde_json::to_string(&t).unwrap();
        assert_eq!(serde_json::from_str::<Tree>(&json).unwrap(), t);
        let err = serde_json::from_str::<Tree>(r#"["add", {"var": 0}]"#).unwrap_err();
        assert!(err.to_string().contains("argument(s) missing"), "{err}");
    }
}
