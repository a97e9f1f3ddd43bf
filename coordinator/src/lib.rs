//! gprl's coordinator: evolution of symbolic policies (tree GP, NSGA-II, UCB bandit evaluation) and the
//! evaluators that simulate their episodes.

pub mod evaluator;
