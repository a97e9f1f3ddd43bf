//! Variation of trees (paper §4.1, DEAP's operators): one-point subtree crossover, subtree mutation by a new
//! `full` tree, and Gaussian mutation of one ephemeral constant. Offspring higher than the configured limit
//! are replaced by their parent (DEAP's `staticLimit`).

use gprl_core::rng::{PortableRng, below, normal, unit_f64};

use super::TreeConfig;
use super::init::{Method, generate};
use super::node::{Node, Tree, height_of, subtree_end};

/// Replaces a uniformly chosen subtree (the root included, as DEAP's `mutUniform`) by a new `full` tree of
/// height in `[mutation_depth_min, mutation_depth_max]`; a result over `max_height` gives the parent back.
pub fn subtree_mutation(tree: &Tree, n_inputs: usize, cfg: &TreeConfig, rng: &mut PortableRng) -> Tree {
    let start = below(rng, tree.len() as u64) as usize;
    let end = tree.subtree_end(start);
    let new = generate(
        Method::Full,
        cfg.mutation_depth_min,
        cfg.mutation_depth_max,
        n_inputs,
        cfg,
        rng,
    );
    let nodes = tree.splice(start, end, new.nodes());
    within_limit(nodes, cfg).unwrap_or_else(|| tree.clone())
}

/// Adds `N(0, const_sigma)` to one uniformly chosen ephemeral constant; `None` when the tree has none.
/// A non-finite result (only possible with absurd sigmas) keeps the old value, so constants stay finite.
pub(crate) fn constant_mutation(tree: &Tree, cfg: &TreeConfig, rng: &mut PortableRng) -> Option<Tree> {
    let positions: Vec<usize> = tree
        .nodes()
        .iter()
        .enumerate()
        .filter(|(_, n)| matches!(n, Node::Const(_)))
        .map(|(i, _)| i)
        .collect();
    if positions.is_empty() {
        return None;
    }
    let at = positions[below(rng, positions.len() as u64) as usize];
    let mut nodes = tree.nodes().to_vec();
    if let Node::Const(c) = nodes[at] {
        let moved = c + cfg.const_sigma * normal(rng);
        if moved.is_finite() {
            nodes[at] = Node::Const(moved);
        }
    }
    Some(Tree::from_valid(nodes))
}

/// The paper's mutation of one tree: with probability `p_const_mutation` a constant mutation (subtree
/// mutation when the tree has no constant), else a subtree mutation.
pub fn mutate_tree(tree: &Tree, n_inputs: usize, cfg: &TreeConfig, rng: &mut PortableRng) -> Tree {
    if unit_f64(rng) < cfg.p_const_mutation
        && let Some(t) = constant_mutation(tree, cfg, rng)
    {
        return t;
    }
    subtree_mutation(tree, n_inputs, cfg, rng)
}

/// DEAP's `cxOnePoint`: swaps a uniformly chosen non-root subtree of `a` with one of `b`. Trees of a single
/// node are returned unchanged (there is no non-root point), and a child over `max_height` is replaced by
/// its own parent (`a` for the first child, `b` for the second).
pub fn one_point_crossover(a: &Tree, b: &Tree, cfg: &TreeConfig, rng: &mut PortableRng) -> (Tree, Tree) {
    if a.len() < 2 || b.len() < 2 {
        return (a.clone(), b.clone());
    }
    let sa = 1 + below(rng, (a.len() - 1) as u64) as usize;
    let sb = 1 + below(rng, (b.len() - 1) as u64) as usize;
    let (ea, eb) = (a.subtree_end(sa), b.subtree_end(sb));
    let child_a = a.splice(sa, ea, &b.nodes()[sb..eb]);
    let child_b = b.splice(sb, eb, &a.nodes()[sa..ea]);
    (
        within_limit(child_a, cfg).unwrap_or_else(|| a.clone()),
        within_limit(child_b, cfg).unwrap_or_else(|| b.clone()),
    )
}

/// The node vector as a tree if its height is within the configured limit.
fn within_limit(nodes: Vec<Node>, cfg: &TreeConfig) -> Option<Tree> {
    debug_assert_eq!(subtree_end(&nodes, 0), nodes.len());
    if height_of(&nodes) > cfg.max_height.min(super::node::HARD_MAX_HEIGHT) {
        return None;
    }
    Some(Tree::from_valid(nodes))
}
