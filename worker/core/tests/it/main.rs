//! The core's integration tests: one binary (one link on CI), each file a module.

mod action_vectors;
mod bytecode;
mod common;
mod conformance;
mod envs;
mod vectors;
