//! gprl's coordinator: evolution of symbolic policies and the evaluators that simulate their episodes.
//!
//! The engine ([`evolve`]) drives a search ([`search`], (μ+λ) NSGA-II first) over a genome ([`genome`], tree
//! teams first) and spends each generation's episodes with the UCB bandit ([`ucb`]) through an
//! [`evaluator::Evaluator`]: threads in this process ([`embedded`]) or remote workers ([`distributed`] and
//! [`service`]). It depends on the simulation core (`gprl-core`) and the wire (`gprl-proto`), never on the
//! remote worker's client.

pub mod checkpoint;
pub mod cli;
pub mod config;
pub mod console;
pub mod distributed;
pub mod embedded;
pub mod evaluator;
pub mod evolve;
pub mod export;
pub mod final_pick;
pub mod genome;
pub mod layers;
pub mod linear;
pub mod nsga2;
pub mod output;
pub mod pick;
pub mod placement;
pub mod population;
pub mod presets;
pub mod progress;
pub mod schedule;
pub mod search;
pub mod seeds;
pub mod service;
pub mod tree;
pub mod tune;
pub mod ucb;
pub mod validate;
pub mod web;
