//! A recursive (boxed) view of a tree, for the algorithms that work bottom-up on whole subtrees:
//! simplification, formula printing and compilation. Trees are stored flat ([`super::node::Tree`]); this
//! form exists only while one of those algorithms runs.

use super::node::{Node, Tree};

/// A tree as nested values.
#[derive(Clone, Debug)]
pub(crate) enum Expr {
    /// An observation.
    Var(u16),
    /// A finite constant.
    Const(f64),
    /// A function node and its arguments (as many as its arity).
    Op(Node, Vec<Expr>),
}

impl Expr {
    /// The nested form of a tree.
    pub(crate) fn from_tree(tree: &Tree) -> Expr {
        let mut pos = 0;
        build(tree.nodes(), &mut pos)
    }

    /// The flat prefix form (a valid tree: every `Op` carries its arity's arguments, constants are finite).
    pub(crate) fn to_tree(&self) -> Tree {
        let mut nodes = Vec::new();
        self.push_prefix(&mut nodes);
        Tree::from_valid(nodes)
    }

    fn push_prefix(&self, out: &mut Vec<Node>) {
        match self {
            Expr::Var(i) => out.push(Node::Var(*i)),
            Expr::Const(c) => out.push(Node::Const(*c)),
            Expr::Op(op, args) => {
                out.push(*op);
                for a in args {
                    a.push_prefix(out);
                }
            }
        }
    }

    /// Structural equality with constants compared bit for bit (so `0.0` and `-0.0` differ, as they may in
    /// results).
    pub(crate) fn same(&self, other: &Expr) -> bool {
        match (self, other) {
            (Expr::Var(a), Expr::Var(b)) => a == b,
            (Expr::Const(a), Expr::Const(b)) => a.to_bits() == b.to_bits(),
            (Expr::Op(p, xs), Expr::Op(q, ys)) => {
                p == q && xs.len() == ys.len() && xs.iter().zip(ys).all(|(x, y)| x.same(y))
            }
            _ => false,
        }
    }

    /// The constant's value if this is a constant.
    pub(crate) fn as_const(&self) -> Option<f64> {
        match self {
            Expr::Const(c) => Some(*c),
            _ => None,
        }
    }
}

fn build(nodes: &[Node], pos: &mut usize) -> Expr {
    let node = nodes[*pos];
    *pos += 1;
    match node {
        Node::Var(i) => Expr::Var(i),
        Node::Const(c) => Expr::Const(c),
        op => {
            let args = (0..op.arity()).map(|_| build(nodes, pos)).collect();
            Expr::Op(op, args)
        }
    }
}
