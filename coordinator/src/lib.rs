//! gprl's coordinator: the `gprl` command and everything around the engine that touches the outside world.
//!
//! The engine (`gprl-engine`: genomes, searches, the bandit, the pick, the configuration) computes a run and does
//! no I/O. This crate gives it a place to run and a place to write: the run directory and its files
//! ([`session`], [`output`]), evaluators that simulate episodes in threads of this process ([`embedded`]) or on
//! remote workers over gRPC ([`distributed`], [`service`]) and the choice between them ([`placement`]), the
//! terminal's progress ([`progress`]), the live page and `events.jsonl` ([`web`]), exported code ([`export`])
//! and the command line ([`cli`]). It depends on the engine, the simulation core (`gprl-core`) and the wire
//! (`gprl-proto`), never on the remote worker's client.

pub mod cli;
pub mod console;
pub mod distributed;
pub mod embedded;
pub mod export;
pub mod output;
pub mod placement;
pub mod progress;
pub mod service;
pub mod session;
pub mod web;
