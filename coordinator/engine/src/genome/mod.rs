//! The genome seam: what the engine needs of a policy representation, and nothing about how it is built.
//!
//! A genome is made at random, varied (mutation, crossover), scored for complexity (the second NSGA-II
//! objective), compiled to the validated bytecode every worker runs, and made readable (a formula over the
//! observation names, the features it reads, and a key under which two genomes that compute the same policy
//! are one front entry). Tree teams ([`crate::genome::tree::Team`]) are the first genome and linear programs
//! ([`crate::genome::linear::LinearProgram`]) the second; another one is a module of its own that implements [`Genome`]
//! and adds a variant to [`GenomeKind`] and [`SavedGenome`].
//!
//! A genome's settings are its own section of the configuration, its [`Genome::Config`] (`[tree]`:
//! [`tree::TreeConfig`], `[linear]`: [`linear::LinearConfig`]), handed to its operations by whoever built the
//! search; a genome never sees the rest of the run's configuration.
//!
//! The folders hold the representations (`tree/`, `linear/`, which know nothing of the seam; both build on
//! [`shape`]), `tree_genome.rs` and `linear_genome.rs` implement the seam over them, and this module is the one
//! place that turns a [`GenomeKind`] into a type ([`GenomeKind::visit`], [`GenomeVisitor`]).

pub mod linear;
mod linear_genome;
pub(crate) mod shape;
pub mod tree;
mod tree_genome;

use gprl_core::bytecode::Program;
use gprl_core::envs::EnvSpec;
use gprl_core::rng::PortableRng;
use serde::{Deserialize, Serialize};

use linear::LinearProgram;
pub use shape::{Readable, Shape};
use tree::Team;

/// Which representation a policy is: named in `policy.json` and in the checkpoint.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum GenomeKind {
    /// Tree GP: one expression tree per output ([`crate::genome::tree::Team`]); the genome of every preset unless
    /// `[genome] kind` or `--genome` says otherwise.
    #[default]
    Tree,
    /// Linear GP: a register program ([`crate::genome::linear::LinearProgram`]).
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

/// A policy representation the engine can evolve. Every operation draws its randomness only from the `rng`
/// it is given, so a run stays a pure function of its configuration and seed.
pub trait Genome: Clone + std::fmt::Debug + Send + Sync + 'static {
    /// Its settings: its own section of the run's configuration.
    type Config: Clone + std::fmt::Debug + Send + Sync + 'static;
    /// Its name in files.
    const KIND: GenomeKind;
    /// What the formulas' operators mean (written into `policy.json`).
    const FORMULA_NOTE: &'static str;

    /// A random genome for policies of `shape` (the initial population).
    fn random(shape: &Shape, cfg: &Self::Config, rng: &mut PortableRng) -> Self;
    /// A mutant of `self`.
    fn mutate(&self, shape: &Shape, cfg: &Self::Config, rng: &mut PortableRng) -> Self;
    /// A child of `self` and `other` by crossover.
    fn crossover(&self, other: &Self, cfg: &Self::Config, rng: &mut PortableRng) -> Self;
    /// The complexity objective (minimised).
    fn complexity(&self) -> u32;
    /// An upper bound, in bytes, on what one genome of [`Genome::random`] for `shape` under `cfg` takes with its
    /// compiled bytecode: the engine checks the initial population's total against a limit before a run
    /// writes anything, so a configuration too large for memory is an error naming its keys, not an abort.
    fn random_size_bound(shape: &Shape, cfg: &Self::Config) -> u64;
    /// The bytecode every worker runs, or why this genome cannot be compiled for `shape`.
    fn compile(&self, shape: &Shape) -> Result<Program, String>;
    /// The readable form of the policy in `env`.
    fn readable(&self, env: &EnvSpec, shape: &Shape) -> Result<Readable, String>;
    /// The file form of the genome.
    fn save(&self) -> SavedGenome;
    /// The genome of a file form, or `None` when it holds another representation.
    fn restore(saved: SavedGenome) -> Option<Self>;
    /// The numeric constants the constant tuning (`crate::tune`) may change, in a fixed order; changing them
    /// never changes [`Genome::complexity`].
    fn constants(&self) -> Vec<f64>;
    /// The genome with [`Genome::constants`] set to `values`, or `None` when the length differs or a value is
    /// not finite.
    fn with_constants(&self, values: &[f64]) -> Option<Self>;
    /// The linear policy for `shape`, every output a weighted sum of every input, all weights 0, its
    /// [`Genome::constants`] the weights output by output and in input order within one (the linear teacher,
    /// [`crate::teacher`]); or why the representation has no such form within `cfg`'s limits.
    fn linear(shape: &Shape, cfg: &Self::Config) -> Result<Self, String>;
}

/// An operation over whichever genome a run, a file or a page holds: [`GenomeKind::visit`] calls
/// [`GenomeVisitor::visit`] with the kind's type. Train, resume, the live page, policy files and export all
/// dispatch through it, so another genome is one more arm there.
pub trait GenomeVisitor {
    /// What the operation returns.
    type Output;
    /// The operation for genome type `G`.
    fn visit<G: Genome>(self) -> Self::Output;
}

impl GenomeKind {
    /// Runs `visitor` with this kind's genome type.
    pub fn visit<V: GenomeVisitor>(self, visitor: V) -> V::Output {
        match self {
            GenomeKind::Tree => visitor.visit::<Team>(),
            GenomeKind::Linear => visitor.visit::<LinearProgram>(),
        }
    }
}
