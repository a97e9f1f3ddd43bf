//! The genome seam: what the engine needs of a policy representation, and nothing about how it is built.
//!
//! A genome is made at random, varied (mutation, crossover), scored for complexity (the second NSGA-II
//! objective), compiled to the validated bytecode every worker runs, and made readable (a formula over the
//! observation names, the features it reads, and a key under which two genomes that compute the same policy
//! are one front entry). Tree teams ([`crate::tree::Team`]) are the first genome and linear programs
//! ([`crate::linear::LinearProgram`]) the second; another one is a module of its own that implements [`Genome`]
//! and adds a variant to [`GenomeKind`] and [`SavedGenome`].
//!
//! Everything a genome needs from the run's configuration it reads from [`RunConfig`] (its own section, such
//! as `[tree]`), so the engine passes the configuration through without knowing what is in it.

use std::collections::BTreeSet;

use gprl_core::bytecode::{ActionKind, Program};
use gprl_core::envs::{ActionSpace, EnvSpec};
use gprl_core::rng::PortableRng;
use serde::{Deserialize, Serialize};

use crate::config::RunConfig;
use crate::linear::LinearProgram;
use crate::tree::Team;

/// Which representation a policy is: named in `policy.json` and in the checkpoint.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum GenomeKind {
    /// Tree GP: one expression tree per output ([`crate::tree::Team`]); the genome of every preset unless
    /// `[genome] kind` or `--genome` says otherwise.
    #[default]
    Tree,
    /// Linear GP: a register program ([`crate::linear::LinearProgram`]).
    Linear,
}

impl GenomeKind {
    /// What a file without a genome name holds: every file written before the genome seam is tree GP.
    pub fn legacy() -> GenomeKind {
        GenomeKind::Tree
    }

    /// The name used in files and messages.
    pub fn as_str(self) -> &'static str {
        match self {
            GenomeKind::Tree => "tree",
            GenomeKind::Linear => "linear",
        }
    }

    /// The kind named `name` in files and on the command line, if any.
    pub fn from_name(name: &str) -> Option<GenomeKind> {
        match name {
            "tree" => Some(GenomeKind::Tree),
            "linear" => Some(GenomeKind::Linear),
            _ => None,
        }
    }
}

/// The `[genome]` section: which representation a run evolves.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct GenomeConfig {
    /// `tree` (the default; settings in `[tree]`) or `linear` (settings in `[linear]`).
    pub kind: GenomeKind,
}

/// A genome as files hold it, whichever representation it is: the field names tell them apart (`team` for
/// tree GP, `linear` for linear GP), so the files of older versions, which have only `team`, read unchanged.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum SavedGenome {
    /// A tree team.
    Tree {
        /// The evolved trees (lossless).
        team: Team,
    },
    /// A linear program.
    Linear {
        /// The program, all of it (effective or not: the non-effective code is where variation explores).
        linear: LinearProgram,
    },
}

impl SavedGenome {
    /// Which representation this is.
    pub fn kind(&self) -> GenomeKind {
        match self {
            SavedGenome::Tree { .. } => GenomeKind::Tree,
            SavedGenome::Linear { .. } => GenomeKind::Linear,
        }
    }
}

/// The shape every policy of a run has, from its environment: the observation count, how outputs become an
/// action, and how many outputs that takes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Shape {
    /// Observation dimensions (program inputs).
    pub n_inputs: usize,
    /// How the outputs become an action.
    pub kind: ActionKind,
    /// Program outputs: 1 for two discrete actions (a threshold), n for n > 2 (argmax), one per dimension of
    /// a box.
    pub n_outputs: usize,
}

impl Shape {
    /// The shape of policies for `env`.
    pub fn of(env: &EnvSpec) -> Shape {
        let (kind, n_outputs) = match &env.action {
            ActionSpace::Discrete { n, .. } if *n == 2 => (ActionKind::Discrete2, 1),
            ActionSpace::Discrete { n, .. } => (ActionKind::DiscreteN, *n as usize),
            ActionSpace::Box { low, .. } => (ActionKind::Continuous, low.len()),
        };
        Shape {
            n_inputs: env.obs_dim(),
            kind,
            n_outputs,
        }
    }
}

/// What a report shows of a genome.
#[derive(Clone, Debug, PartialEq)]
pub struct Readable {
    /// The simplified policy as a formula over observation names.
    pub formula: String,
    /// The complexity of the simplified policy.
    pub simplified_complexity: u32,
    /// The observation indices the simplified policy reads.
    pub features: BTreeSet<u16>,
    /// Equal for two genomes that compute the same policy (e.g. the bytecode of a canonical simplified form):
    /// the front lists each distinct policy once.
    pub dedup_key: Vec<u8>,
}

/// A policy representation the engine can evolve. Every operation draws its randomness only from the `rng`
/// it is given, so a run stays a pure function of its configuration and seed.
pub trait Genome: Clone + std::fmt::Debug + Send + Sync + 'static {
    /// Its name in files.
    const KIND: GenomeKind;
    /// What the formulas' operators mean (written into `policy.json`).
    const FORMULA_NOTE: &'static str;

    /// A random genome for policies of `shape` (the initial population).
    fn random(shape: &Shape, cfg: &RunConfig, rng: &mut PortableRng) -> Self;
    /// A mutant of `self`.
    fn mutate(&self, shape: &Shape, cfg: &RunConfig, rng: &mut PortableRng) -> Self;
    /// A child of `self` and `other` by crossover.
    fn crossover(&self, other: &Self, cfg: &RunConfig, rng: &mut PortableRng) -> Self;
    /// The complexity objective (minimised).
    fn complexity(&self) -> u32;
    /// An upper bound, in bytes, on what one genome of [`Genome::random`] for `shape` under `cfg` takes with its
    /// compiled bytecode: the engine checks the initial population's total against a limit before a run
    /// writes anything, so a configuration too large for memory is an error naming its keys, not an abort.
    fn random_size_bound(shape: &Shape, cfg: &RunConfig) -> u64;
    /// The bytecode every worker runs, or why this genome cannot be compiled for `shape`.
    fn compile(&self, shape: &Shape) -> Result<Program, String>;
    /// The readable form of the policy in `env`.
    fn readable(&self, env: &EnvSpec, shape: &Shape) -> Result<Readable, String>;
    /// The file form of the genome.
    fn save(&self) -> SavedGenome;
    /// The genome of a file form, or `None` when it holds another representation.
    fn restore(saved: SavedGenome) -> Option<Self>;
    /// The numeric constants the constant tuning ([`crate::tune`]) may change, in a fixed order; changing them
    /// never changes [`Genome::complexity`].
    fn constants(&self) -> Vec<f64>;
    /// The genome with [`Genome::constants`] set to `values`, or `None` when the length differs or a value is
    /// not finite.
    fn with_constants(&self, values: &[f64]) -> Option<Self>;
}

/// What one tree node costs at most, counted generously: the 16-byte node, its encoded instruction and its share
/// of the decoded program a job runner caches, and of the vectors that hold them.
const TREE_BYTES_PER_NODE: u64 = 64;

impl Genome for Team {
    const KIND: GenomeKind = GenomeKind::Tree;
    const FORMULA_NOTE: &'static str = crate::tree::FORMULA_NOTE;

    fn random(shape: &Shape, cfg: &RunConfig, rng: &mut PortableRng) -> Team {
        Team::random(shape.n_outputs, shape.n_inputs, &cfg.tree, rng)
    }

    fn mutate(&self, shape: &Shape, cfg: &RunConfig, rng: &mut PortableRng) -> Team {
        Team::mutate(self, shape.n_inputs, &cfg.tree, rng)
    }

    fn crossover(&self, other: &Team, cfg: &RunConfig, rng: &mut PortableRng) -> Team {
        // DEAP's varOr keeps the first child of a crossover.
        Team::crossover(self, other, &cfg.tree, rng).0
    }

    fn complexity(&self) -> u32 {
        Team::complexity(self)
    }

    fn random_size_bound(shape: &Shape, cfg: &RunConfig) -> u64 {
        // A random tree is at most the full tree of height init_depth_max over the widest function.
        let arity = cfg
            .tree
            .function_set
            .functions()
            .iter()
            .map(|f| f.arity())
            .max()
            .unwrap_or(0) as u64;
        let mut nodes: u64 = 0;
        let mut level: u64 = 1;
        for _ in 0..=cfg.tree.init_depth_max {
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
}
