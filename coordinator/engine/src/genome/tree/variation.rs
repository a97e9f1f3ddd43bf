//! Variation of trees (paper §4.1, DEAP's operators): one-point subtree crossover, subtree mutation by a new
//! `full` tree, and Gaussian mutation of one ephemeral constant. Offspring higher than the configured limit
//! are replaced by their parent (DEAP's `staticLimit`). As options, the authors' code's mix: point mutation
//! (DEAP's `mutNodeReplacement`) and a relative noise on every constant ([`ConstNoise::RelativeAll`]).

use gprl_core::rng::{PortableRng, below, normal, unit_f64};

use super::init::{Method, generate, random_terminal};
use super::node::{Node, Tree, height_of, subtree_end};
use super::{ConstNoise, TreeConfig};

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

/// Constant mutation by `cfg.const_noise`: `N(0, const_sigma)` added to one uniformly chosen ephemeral
/// constant, or `N(0, const_sigma·|v|)` to every constant `v`; `None` when the tree has none. A non-finite
/// result (only possible with absurd sigmas) keeps the old value, so constants stay finite.
pub fn constant_mutation(tree: &Tree, cfg: &TreeConfig, rng: &mut PortableRng) -> Option<Tree> {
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
    let mut nodes = tree.nodes().to_vec();
    let chosen = match cfg.const_noise {
        ConstNoise::Absolute => vec![positions[below(rng, positions.len() as u64) as usize]],
        ConstNoise::RelativeAll => positions,
    };
    for at in chosen {
        if let Node::Const(c) = nodes[at] {
            let moved = c + cfg.const_noise.sigma(cfg.const_sigma, c) * normal(rng);
            if moved.is_finite() {
                nodes[at] = Node::Const(moved);
            }
        }
    }
    Some(Tree::from_valid(nodes))
}

/// DEAP's `mutNodeReplacement`: a uniformly chosen node other than the root is replaced by a random terminal
/// (a variable or a fresh constant, as [`random_terminal`]) if it is one, else by a function of the set with
/// the same arity; `None` for a tree of one node.
pub fn point_mutation(tree: &Tree, n_inputs: usize, cfg: &TreeConfig, rng: &mut PortableRng) -> Option<Tree> {
    if tree.len() < 2 {
        return None;
    }
    let at = 1 + below(rng, (tree.len() - 1) as u64) as usize;
    let mut nodes = tree.nodes().to_vec();
    let arity = nodes[at].arity();
    nodes[at] = if arity == 0 {
        random_terminal(n_inputs, cfg, rng)
    } else {
        let same: Vec<Node> = cfg
            .function_set
            .functions()
            .iter()
            .copied()
            .filter(|f| f.arity() == arity)
            .collect();
        // The node came from this set, so `same` holds at least the node itself.
        same[below(rng, same.len() as u64) as usize]
    };
    Some(Tree::from_valid(nodes))
}

/// The mutation of one tree, by one draw: below `p_const_mutation` a constant mutation, then below
/// `p_const_mutation + p_point_mutation` a point mutation, else a subtree mutation (the paper's text has no
/// point mutation; the authors' code 0.2 / 0.32 / 0.48). A constant or point mutation that cannot apply (no
/// constant; a tree of one node) gives a subtree mutation instead, so no offspring is a plain copy.
pub fn mutate_tree(tree: &Tree, n_inputs: usize, cfg: &TreeConfig, rng: &mut PortableRng) -> Tree {
    let r = unit_f64(rng);
    if r < cfg.p_const_mutation
        && let Some(t) = constant_mutation(tree, cfg, rng)
    {
        return t;
    }
    if cfg.p_const_mutation <= r
        && r < cfg.p_const_mutation + cfg.p_point_mutation
        && let Some(t) = point_mutation(tree, n_inputs, cfg, rng)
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
