//! gprl's simulation core: everything that turns (bytecode, environment, seed) into an episode's result, and
//! nothing that talks to a network.
//!
//! - [`bytecode`]: the policy format, its decoder and validator, the VM and the disassembler;
//! - [`action`]: how a program's outputs become an environment's action;
//! - [`envs`]: the gymnasium-exact native environments and their registry (a table of id, version and
//!   constructor), with [`key::EnvKey`], the identity jobs are routed by;
//! - [`episode`]: one episode, a pure function of (program, environment, seed);
//! - [`rng`]: the portable random streams;
//! - [`runner`]: the one job runner (program store, environment cache, panic policy, failure kinds) used by
//!   the coordinator's embedded threads, its local slots and remote worker slots alike;
//! - [`test_envs`]: environments and fault injection for tests and benchmarks, which enter a
//!   [`runner::Catalog`] only as extra rows, never on the production job path;
//! - [`conformance`]: the replay of gymnasium traces against the native environments.
//!
//! The remote client (`gprl-worker`) and the coordinator both depend on this crate; it depends on neither, nor
//! on the wire (`gprl-proto`).

pub mod action;
pub mod bytecode;
pub mod conformance;
pub mod envs;
pub mod episode;
pub mod key;
pub mod rng;
pub mod runner;
pub mod test_envs;

pub use key::EnvKey;
pub use runner::{Catalog, FailureKind, JobFailure, JobRunner, PolicyCode, ProgramStore};
