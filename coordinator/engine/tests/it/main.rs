//! The engine's integration tests: one binary, each file a module.

mod layers;
