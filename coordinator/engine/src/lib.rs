//! gprl's evolution engine: what a run computes, with no file, network or terminal I/O.
//!
//! A run ([`run::Engine`]) drives a search ([`search`]: (μ+λ) NSGA-II, tournaments, MAP-Elites) over a genome
//! ([`genome`]: tree teams, linear programs) and spends each generation's episodes with the UCB bandit
//! ([`eval::ucb`]) through an [`eval::Evaluator`], which the caller supplies (threads, remote workers, a Python
//! process). After the last generation [`finish`] validates, tunes and picks the returned policy. The run's state
//! after each generation is a [`checkpoint::Checkpoint`] value the caller stores; what the run says goes through
//! [`progress::Progress`]. Everything is a pure function of the configuration ([`config::RunConfig`]) and its
//! seed.
//!
//! The modules, by layer (each uses only the ones below it; `tests/it/layers.rs` checks it):
//!
//! | layer | modules |
//! |---|---|
//! | the run | [`run`], [`checkpoint`], [`dispatch`] |
//! | the configuration | [`config`] (the aggregate, its presets and layering) |
//! | the final phase | [`finish`] (validation, pick), [`tune`] |
//! | searches | [`search`] |
//! | individuals | [`population`] |
//! | genomes | [`genome`] |
//! | evaluation | [`eval`] (the evaluator contract, bandit, schedule, spend), [`seeds`], [`history`], [`invalid`] |

pub mod checkpoint;
pub mod config;
pub mod dispatch;
pub mod eval;
pub mod finish;
pub mod genome;
pub mod history;
pub mod invalid;
pub mod population;
pub mod progress;
pub mod run;
pub mod search;
pub mod seeds;
pub mod tune;
