//! Tree GP genomes (paper §4.1): parse trees over {+, −, ×, ÷, if} (and exp, log, sin for the extended
//! set), one tree per policy output, grouped in a [`Team`]. This module holds the configuration and the
//! team-level API; the parts live in submodules: nodes and protected operators ([`node`]), random trees
//! ([`init`]), variation ([`variation`]), the constants the tuning sets ([`constants`]), compilation to bytecode ([`compile`]), exact simplification
//! ([`simplify`]), readable formulas ([`formula`]) and the lossless prefix text form ([`parse`]).

pub mod compile;
pub(crate) mod constants;
mod expr;
pub mod formula;
pub mod init;
pub mod node;
pub(crate) mod parse;
pub(crate) mod simplify;
pub mod variation;

use std::collections::BTreeSet;

use gprl_core::bytecode::{ActionKind, Program};
use gprl_core::envs::ActionSpace;
use gprl_core::rng::{PortableRng, below};
use serde::{Deserialize, Serialize};

pub(crate) use compile::CompileError;
pub(crate) use formula::FORMULA_NOTE;
pub use node::{Node, Tree, TreeError};

/// The functions trees may use.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FunctionSet {
    /// {+, −, ×, ÷, if}: the paper's set for classic control.
    #[default]
    Classic,
    /// {+, −, ×, ÷, if, exp, log, sin}: the paper's set for MuJoCo and Box2D.
    Extended,
}

impl FunctionSet {
    /// The function nodes of the set, in a fixed order (random choice indexes into it).
    pub fn functions(self) -> &'static [Node] {
        match self {
            FunctionSet::Classic => &[Node::Add, Node::Sub, Node::Mul, Node::Div, Node::If],
            FunctionSet::Extended => &[
                Node::Add,
                Node::Sub,
                Node::Mul,
                Node::Div,
                Node::If,
                Node::Exp,
                Node::Log,
                Node::Sin,
            ],
        }
    }
}

/// Largest target depth accepted for random trees (initial and mutation): a full ternary tree of depth 10
/// already has ~88 000 nodes, and the paper uses 4 and 2.
pub(crate) const MAX_GENERATED_DEPTH: u32 = 10;

/// Tree GP settings; the defaults are the settings of the authors' published code.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TreeConfig {
    /// Functions available to trees.
    pub function_set: FunctionSet,
    /// Smallest height of initial trees (1).
    pub init_depth_min: u32,
    /// Largest height of initial trees (4).
    pub init_depth_max: u32,
    /// Smallest height of the subtrees grown by subtree mutation (0: a terminal).
    pub mutation_depth_min: u32,
    /// Largest height of the subtrees grown by subtree mutation (2).
    pub mutation_depth_max: u32,
    /// Offspring higher than this are replaced by their parent (17, as DEAP's `staticLimit`).
    pub max_height: u32,
    /// Lower bound of ephemeral constants (−20).
    pub const_min: f64,
    /// Upper bound of ephemeral constants (20).
    pub const_max: f64,
    /// Standard deviation of the Gaussian noise constant mutation adds (1.0; see [`DEFAULT_CONST_SIGMA`]).
    pub const_sigma: f64,
    /// Probability that a mutation perturbs a constant rather than replacing a subtree (0.3).
    pub p_const_mutation: f64,
    /// Probability that a mutation replaces one node by another of the same arity (DEAP's
    /// `mutNodeReplacement`) rather than replacing a subtree (0: the paper's text; the authors' code: 0.32).
    /// Left out of a written configuration when 0.
    #[serde(skip_serializing_if = "is_zero")]
    pub p_point_mutation: f64,
    /// How constant mutation draws its noise ([`ConstNoise`]; absolute when left out, and then not written).
    #[serde(skip_serializing_if = "ConstNoise::is_paper")]
    pub const_noise: ConstNoise,
}

/// The noise constant mutation adds, and to how many constants.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ConstNoise {
    /// `N(0, const_sigma)` added to one uniformly chosen constant (the paper's text: "Gaussian noise to one
    /// ephemeral constant").
    #[default]
    Absolute,
    /// The authors' code (`ephemeral_mut` with `mode = "all"`): every constant `v` of the tree moves by
    /// `N(0, const_sigma·|v|)`, a step relative to its own size (their `const_sigma` is 0.1), so small gains
    /// move by small steps and a constant of 0 stays.
    RelativeAll,
}

impl ConstNoise {
    /// Whether this is the paper's (left out of a written configuration).
    pub fn is_paper(&self) -> bool {
        *self == ConstNoise::Absolute
    }

    /// The standard deviation of the noise added to the constant `c`, for the configured `const_sigma`.
    pub fn sigma(self, const_sigma: f64, c: f64) -> f64 {
        match self {
            ConstNoise::Absolute => const_sigma,
            ConstNoise::RelativeAll => const_sigma * c.abs(),
        }
    }
}

/// Serde's skip test for probabilities that are off.
fn is_zero(p: &f64) -> bool {
    *p == 0.0
}

/// Default `const_sigma`. The paper does not give it; DEAP's peer setup used 0.1 for constants in [−1, 1]
/// (5 % of the range). With constants in [−20, 20] we take 1.0 (2.5 % of the range, ~10 % of a typical
/// constant's magnitude): small enough that constant mutation fine-tunes a good policy's thresholds and
/// gains, which is its job; large jumps already come from subtree mutation, which draws fresh constants
/// uniformly from the whole range.
pub(crate) const DEFAULT_CONST_SIGMA: f64 = 1.0;

impl Default for TreeConfig {
    fn default() -> TreeConfig {
        TreeConfig {
            function_set: FunctionSet::Classic,
            init_depth_min: 1,
            init_depth_max: 4,
            mutation_depth_min: 0,
            mutation_depth_max: 2,
            max_height: 17,
            const_min: -20.0,
            const_max: 20.0,
            const_sigma: DEFAULT_CONST_SIGMA,
            p_const_mutation: 0.3,
            p_point_mutation: 0.0,
            const_noise: ConstNoise::Absolute,
        }
    }
}

/// A tree configuration that cannot work.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum TreeConfigError {
    /// A `[min, max]` range is reversed.
    #[error("{field}: min {min} is above max {max}")]
    ReversedRange {
        /// Which range (`init_depth`, `mutation_depth`, `const`).
        field: &'static str,
        /// Its minimum.
        min: f64,
        /// Its maximum.
        max: f64,
    },
    /// A generated-tree depth above [`MAX_GENERATED_DEPTH`].
    #[error("{field} = {value} is above the supported {MAX_GENERATED_DEPTH}")]
    DepthTooLarge {
        /// The field.
        field: &'static str,
        /// Its value.
        value: u32,
    },
    /// `max_height` below the depth of generated trees, or above the hard limit.
    #[error("max_height = {value} must be at least init_depth_max and mutation_depth_max ({min}) and at most {max}")]
    MaxHeight {
        /// The configured value.
        value: u32,
        /// The smallest workable value.
        min: u32,
        /// The hard limit ([`node::HARD_MAX_HEIGHT`]).
        max: u32,
    },
    /// A number that must be finite (and for sigma, non-negative) is not.
    #[error("{field} = {value} must be finite{extra}")]
    BadNumber {
        /// The field.
        field: &'static str,
        /// Its value.
        value: f64,
        /// Further requirement, if any.
        extra: &'static str,
    },
    /// Constant and point mutation together above 1.
    #[error(
        "p_const_mutation + p_point_mutation must be at most 1 (the rest is subtree mutation): {p_const} + {p_point}"
    )]
    MutationMix {
        /// `p_const_mutation`.
        p_const: f64,
        /// `p_point_mutation`.
        p_point: f64,
    },
    /// A probability outside [0, 1].
    #[error("{field} = {value} is not a probability in [0, 1]")]
    NotProbability {
        /// The field.
        field: &'static str,
        /// Its value.
        value: f64,
    },
}

impl TreeConfig {
    /// Checks that the settings are usable (ranges ordered, depths supported, numbers finite).
    pub fn validate(&self) -> Result<(), TreeConfigError> {
        let depth_ranges = [
            ("init_depth", self.init_depth_min, self.init_depth_max),
            ("mutation_depth", self.mutation_depth_min, self.mutation_depth_max),
        ];
        for (field, min, max) in depth_ranges {
            if min > max {
                return Err(TreeConfigError::ReversedRange {
                    field,
                    min: min.into(),
                    max: max.into(),
                });
            }
        }
        for (field, value) in [
            ("init_depth_max", self.init_depth_max),
            ("mutation_depth_max", self.mutation_depth_max),
        ] {
            if value > MAX_GENERATED_DEPTH {
                return Err(TreeConfigError::DepthTooLarge { field, value });
            }
        }
        let min = self.init_depth_max.max(self.mutation_depth_max);
        if self.max_height < min || self.max_height > node::HARD_MAX_HEIGHT {
            return Err(TreeConfigError::MaxHeight {
                value: self.max_height,
                min,
                max: node::HARD_MAX_HEIGHT,
            });
        }
        for (field, value) in [("const_min", self.const_min), ("const_max", self.const_max)] {
            if !value.is_finite() {
                return Err(TreeConfigError::BadNumber {
                    field,
                    value,
                    extra: "",
                });
            }
        }
        if self.const_min > self.const_max {
            return Err(TreeConfigError::ReversedRange {
                field: "const",
                min: self.const_min,
                max: self.const_max,
            });
        }
        if !self.const_sigma.is_finite() || self.const_sigma < 0.0 {
            return Err(TreeConfigError::BadNumber {
                field: "const_sigma",
                value: self.const_sigma,
                extra: " and non-negative",
            });
        }
        for (field, value) in [
            ("p_const_mutation", self.p_const_mutation),
            ("p_point_mutation", self.p_point_mutation),
        ] {
            if !(0.0..=1.0).contains(&value) {
                return Err(TreeConfigError::NotProbability { field, value });
            }
        }
        if self.p_const_mutation + self.p_point_mutation > 1.0 + 1e-12 {
            return Err(TreeConfigError::MutationMix {
                p_const: self.p_const_mutation,
                p_point: self.p_point_mutation,
            });
        }
        Ok(())
    }
}

/// A tree GP policy: one tree per output (1 for discrete-2, n for discrete-n, one per action dimension
/// for continuous actions).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Team {
    /// The trees, output `k` computed by `trees[k]`.
    pub trees: Vec<Tree>,
}

impl Team {
    /// `n_trees` random trees by half-and-half (DEAP's `genHalfAndHalf`: full or grow with probability ½
    /// each, height uniform in `[init_depth_min, init_depth_max]`), over `n_inputs` observations.
    pub fn random(n_trees: usize, n_inputs: usize, cfg: &TreeConfig, rng: &mut PortableRng) -> Team {
        let trees = (0..n_trees)
            .map(|_| init::half_and_half(cfg.init_depth_min, cfg.init_depth_max, n_inputs, cfg, rng))
            .collect();
        Team { trees }
    }

    /// A mutant: one uniformly chosen tree mutated (see [`variation::mutate_tree`]), the others copied.
    pub fn mutate(&self, n_inputs: usize, cfg: &TreeConfig, rng: &mut PortableRng) -> Team {
        let mut child = self.clone();
        if !child.trees.is_empty() {
            let k = below(rng, child.trees.len() as u64) as usize;
            child.trees[k] = variation::mutate_tree(&self.trees[k], n_inputs, cfg, rng);
        }
        child
    }

    /// Two children by one-point crossover of the trees at one uniformly chosen index (among the indices
    /// both teams have); the other trees are copied from each child's own parent.
    pub fn crossover(&self, other: &Team, cfg: &TreeConfig, rng: &mut PortableRng) -> (Team, Team) {
        let (mut a, mut b) = (self.clone(), other.clone());
        let shared = self.trees.len().min(other.trees.len());
        if shared > 0 {
            let k = below(rng, shared as u64) as usize;
            let (ta, tb) = variation::one_point_crossover(&self.trees[k], &other.trees[k], cfg, rng);
            a.trees[k] = ta;
            b.trees[k] = tb;
        }
        (a, b)
    }

    /// The complexity objective: the sum over trees of their nodes' elementary costs ([`Node::cost`]).
    pub fn complexity(&self) -> u32 {
        self.trees.iter().map(Tree::complexity).sum()
    }

    /// The observation indices the trees read.
    pub fn features(&self) -> BTreeSet<u16> {
        self.trees
            .iter()
            .flat_map(|t| t.nodes().iter())
            .filter_map(|n| match n {
                Node::Var(i) => Some(*i),
                _ => None,
            })
            .collect()
    }

    /// The policy's bytecode, or why it cannot be compiled (see [`compile::compile_team`]).
    pub(crate) fn try_compile(&self, n_inputs: usize, action: ActionKind) -> Result<Program, CompileError> {
        compile::compile_team(&self.trees, n_inputs, action)
    }

    /// The policy's bytecode: output `k` is tree `k`'s value, equal bit for bit to [`Team::eval`].
    ///
    /// # Panics
    /// When [`Team::try_compile`] fails: no trees, not exactly one tree for discrete-2, a variable at or past
    /// `n_inputs`, or more than 255 registers. Teams built by this module's operators for an environment's
    /// input and output counts never do.
    pub fn compile(&self, n_inputs: usize, action: ActionKind) -> Program {
        match self.try_compile(n_inputs, action) {
            Ok(p) => p,
            Err(e) => panic!("cannot compile tree team: {e}"),
        }
    }

    /// The outputs, one per tree, by the reference interpreter (the protected semantics).
    ///
    /// # Panics
    /// If a variable indexes past `inputs`.
    pub fn eval(&self, inputs: &[f64]) -> Vec<f64> {
        self.trees.iter().map(|t| t.eval(inputs)).collect()
    }

    /// The readable formula (see [`formula::team_formula`] and [`FORMULA_NOTE`]); call it on
    /// [`Team::simplified`] for the shortest text.
    pub fn formula(&self, obs_names: &[String], action: &ActionSpace, kind: ActionKind) -> String {
        formula::team_formula(&self.trees, obs_names, action, kind)
    }

    /// The team with every tree simplified; outputs are unchanged bit for bit for every input
    /// ([`simplify`] lists the rewrites).
    pub fn simplified(&self) -> Team {
        Team {
            trees: self.trees.iter().map(simplify::simplify_tree).collect(),
        }
    }

    /// The team with the operands of every `+` and `×` in canonical order ([`simplify::canonical_tree`]):
    /// two teams that differ only by commuting them become equal (and compile to equal bytecode).
    pub fn canonical(&self) -> Team {
        Team {
            trees: self.trees.iter().map(simplify::canonical_tree).collect(),
        }
    }
}
