//! gprl's coordinator: evolution of symbolic policies (tree GP, NSGA-II, UCB bandit evaluation) and the
//! evaluators that simulate their episodes.

pub mod checkpoint;
pub mod cli;
pub mod config;
pub mod distributed;
pub mod embedded;
pub mod evaluator;
pub mod evolve;
pub mod nsga2;
pub mod output;
pub mod pick;
pub mod population;
pub mod presets;
pub mod progress;
pub mod schedule;
pub mod seeds;
pub mod service;
pub mod tree;
pub mod ucb;
