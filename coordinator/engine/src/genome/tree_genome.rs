//! Tree teams ([`Team`]) as a [`Genome`]: the seam's operations over `tree/`, with `[tree]` ([`TreeConfig`]) as
//! their settings.

use gprl_core::bytecode::Program;
use gprl_core::envs::EnvSpec;
use gprl_core::rng::PortableRng;

use super::tree::{Node, Team, Tree, TreeConfig};
use super::{Genome, GenomeKind, Readable, SavedGenome, Shape};

/// What one tree node costs at most, counted generously: the 16-byte node, its encoded instruction and its share
/// of the decoded program a job runner caches, and of the vectors that hold them.
const TREE_BYTES_PER_NODE: u64 = 64;

impl Genome for Team {
    type Config = TreeConfig;
    const KIND: GenomeKind = GenomeKind::Tree;
    const FORMULA_NOTE: &'static str = super::tree::FORMULA_NOTE;

    fn random(shape: &Shape, cfg: &TreeConfig, rng: &mut PortableRng) -> Team {
        Team::random(shape.n_outputs, shape.n_inputs, cfg, rng)
    }

    fn mutate(&self, shape: &Shape, cfg: &TreeConfig, rng: &mut PortableRng) -> Team {
        Team::mutate(self, shape.n_inputs, cfg, rng)
    }

    fn crossover(&self, other: &Team, cfg: &TreeConfig, rng: &mut PortableRng) -> Team {
        // DEAP's varOr keeps the first child of a crossover.
        Team::crossover(self, other, cfg, rng).0
    }

    fn complexity(&self) -> u32 {
        Team::complexity(self)
    }

    fn random_size_bound(shape: &Shape, cfg: &TreeConfig) -> u64 {
        // A random tree is at most the full tree of height init_depth_max over the widest function.
        let arity = cfg
            .function_set
            .functions()
            .iter()
            .map(|f| f.arity())
            .max()
            .unwrap_or(0) as u64;
        let mut nodes: u64 = 0;
        let mut level: u64 = 1;
        for _ in 0..=cfg.init_depth_max {
            nodes = nodes.saturating_add(level);
            level = level.saturating_mul(arity);
        }
        (shape.n_outputs as u64)
            .saturating_mul(nodes)
            .saturating_mul(TREE_BYTES_PER_NODE)
    }

    fn compile(&self, shape: &Shape) -> Result<Program, String> {
        self.try_compile(shape.n_inputs, shape.kind).map_err(|e| e.to_string())
    }

    fn readable(&self, env: &EnvSpec, shape: &Shape) -> Result<Readable, String> {
        let simple = self.simplified();
        // The simplified team computes what the team computes, and so does its canonical operand order:
        // equal bytecode, the same policy.
        let key = simple
            .canonical()
            .try_compile(shape.n_inputs, shape.kind)
            .map_err(|e| e.to_string())?;
        Ok(Readable {
            formula: simple.formula(&env.obs_names, &env.action, shape.kind),
            simplified_complexity: simple.complexity(),
            features: simple.features(),
            dedup_key: key.encode(),
        })
    }

    fn save(&self) -> SavedGenome {
        SavedGenome::Tree { team: self.clone() }
    }

    fn restore(saved: SavedGenome) -> Option<Team> {
        match saved {
            SavedGenome::Tree { team } => Some(team),
            SavedGenome::Linear { .. } => None,
        }
    }

    fn constants(&self) -> Vec<f64> {
        Team::constants(self)
    }

    fn with_constants(&self, values: &[f64]) -> Option<Team> {
        Team::with_constants(self, values)
    }

    fn linear(shape: &Shape, cfg: &TreeConfig) -> Result<Team, String> {
        if shape.n_inputs == 0 {
            return Err("a policy of no observation has no weighted sum".to_string());
        }
        let mut nodes = Vec::with_capacity(3 * shape.n_inputs);
        weighted_sum(0, shape.n_inputs, &mut nodes);
        let tree = Tree::new(nodes).map_err(|e| e.to_string())?;
        if tree.height() > cfg.max_height {
            return Err(format!(
                "a weighted sum of {} observations is a tree of height {}, above tree.max_height = {}",
                shape.n_inputs,
                tree.height(),
                cfg.max_height
            ));
        }
        Ok(Team {
            trees: vec![tree; shape.n_outputs],
        })
    }
}

/// Appends to `nodes`, in prefix order, the balanced sum of the terms `0·x_i` for `i` in `lo..hi` (at least one):
/// a height of about log₂ of the terms, so a linear policy of many observations stays under `tree.max_height`;
/// its constants come in input order.
fn weighted_sum(lo: usize, hi: usize, nodes: &mut Vec<Node>) {
    if hi - lo <= 1 {
        nodes.extend([Node::Mul, Node::Const(0.0), Node::Var(lo as u16)]);
        return;
    }
    let mid = lo + (hi - lo) / 2;
    nodes.push(Node::Add);
    weighted_sum(lo, mid, nodes);
    weighted_sum(mid, hi, nodes);
}
