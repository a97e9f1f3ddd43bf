//! Random trees, with DEAP's `genFull` / `genGrow` / `genHalfAndHalf` semantics: a target height drawn
//! uniformly in `[min, max]`; `full` puts terminals only at that depth, `grow` may stop any branch once it is
//! at least `min` deep, with probability terminals / (terminals + functions).

use gprl_core::rng::{PortableRng, below, uniform, unit_f64};

use super::node::{Node, Tree};
use super::{FunctionSet, TreeConfig};

/// How a random tree is shaped.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Method {
    /// Every leaf at the target depth.
    Full,
    /// Branches may end early (after the minimum depth).
    Grow,
}

/// The terminal count DEAP's terminal ratio uses: one entry per variable plus one for the ephemeral
/// constant generator.
fn n_terminals(n_inputs: usize) -> usize {
    n_inputs + 1
}

/// A random terminal: each variable and "a fresh ephemeral constant" are equally likely (DEAP's
/// `random.choice(pset.terminals)`); with no inputs, always a constant.
pub(crate) fn random_terminal(n_inputs: usize, cfg: &TreeConfig, rng: &mut PortableRng) -> Node {
    let pick = below(rng, n_terminals(n_inputs) as u64) as usize;
    if pick < n_inputs {
        // Observation spaces have far fewer than 65536 dimensions; saturate rather than wrap if not.
        Node::Var(u16::try_from(pick).unwrap_or(u16::MAX))
    } else {
        Node::Const(random_constant(cfg, rng))
    }
}

/// An ephemeral constant, uniform in `[const_min, const_max)` (a degenerate or reversed range gives
/// `const_min`, so the value is always finite for finite bounds).
pub(crate) fn random_constant(cfg: &TreeConfig, rng: &mut PortableRng) -> f64 {
    if cfg.const_max > cfg.const_min {
        uniform(rng, cfg.const_min, cfg.const_max)
    } else {
        cfg.const_min
    }
}

/// A random function of the set, uniformly.
fn random_function(set: FunctionSet, rng: &mut PortableRng) -> Node {
    let funcs = set.functions();
    funcs[below(rng, funcs.len() as u64) as usize]
}

/// A uniform integer in `[lo, hi]`; `hi < lo` gives `lo`.
pub(crate) fn depth_in(lo: u32, hi: u32, rng: &mut PortableRng) -> u32 {
    if hi <= lo {
        lo
    } else {
        lo + below(rng, u64::from(hi - lo) + 1) as u32
    }
}

/// A random tree by `method`, its target height uniform in `[min_depth, max_depth]` (DEAP's `generate`).
pub fn generate(
    method: Method,
    min_depth: u32,
    max_depth: u32,
    n_inputs: usize,
    cfg: &TreeConfig,
    rng: &mut PortableRng,
) -> Tree {
    let height = depth_in(min_depth, max_depth, rng);
    let funcs = cfg.function_set.functions().len();
    let terminal_ratio = n_terminals(n_inputs) as f64 / (n_terminals(n_inputs) + funcs) as f64;
    let mut nodes = Vec::new();
    // Depths of the subtrees still to generate, the next one on top (prefix order).
    let mut stack: Vec<u32> = vec![0];
    while let Some(depth) = stack.pop() {
        let stop = match method {
            Method::Full => depth >= height,
            Method::Grow => depth >= height || (depth >= min_depth && unit_f64(rng) < terminal_ratio),
        };
        if stop {
            nodes.push(random_terminal(n_inputs, cfg, rng));
        } else {
            let f = random_function(cfg.function_set, rng);
            nodes.push(f);
            stack.extend(std::iter::repeat_n(depth + 1, f.arity()));
        }
    }
    Tree::from_valid(nodes)
}

/// DEAP's `genHalfAndHalf`: `full` or `grow` with probability ½ each, height in `[min_depth, max_depth]`.
pub(crate) fn half_and_half(
    min_depth: u32,
    max_depth: u32,
    n_inputs: usize,
    cfg: &TreeConfig,
    rng: &mut PortableRng,
) -> Tree {
    let method = if unit_f64(rng) < 0.5 {
        Method::Grow
    } else {
        Method::Full
    };
    generate(method, min_depth, max_depth, n_inputs, cfg, rng)
}
