//! gprl's coordinator: evolution of symbolic policies (tree GP, NSGA-II, UCB bandit evaluation) and the
//! evaluators that simulate their episodes.

pub mod evaluator;
pub mod nsga2;
pub mod pick;
pub mod schedule;
pub mod seeds;
pub mod tree;
pub mod ucb;
