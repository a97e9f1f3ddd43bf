//! The engine's integration tests: one binary (one link on CI), each file a module.

mod config;
mod nsga2;
mod pick;
mod schedule;
mod tree;
mod ucb;
