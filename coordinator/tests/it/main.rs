//! The coordinator's integration tests: one binary (one link on CI), each file a module.

mod budget;
mod common;
mod common_seeds;
mod cull;
mod embedded;
mod evolve;
mod export;
mod front;
mod generations;
mod hardening;
mod linear;
mod map_elites;
mod teacher;
mod tune;
