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
//! The modules, by layer (each uses only its own layer and the ones below it; the workspace's
//! `tests/tests/it/layers.rs` checks it):
//!
//! | layer | modules |
//! |---|---|
//! | dispatch | [`dispatch`]: a configuration or checkpoint turned into the engine of its genome and search |
//! | the run | [`run`]: the generation loop, the final phase's driver, the test |
//! | run state | [`checkpoint`], [`progress`] |
//! | the final phase | [`finish`] (its driver; [`finish::pick`] and [`finish::validate`] sit with [`tune`] below) |
//! | the configuration | [`config`] (the aggregate of the sections below, its presets and layering) |
//! | tuning, teacher, pick, validation | [`tune`], [`teacher`], [`finish::pick`], [`finish::validate`] |
//! | searches | [`search`] |
//! | individuals | [`population`] |
//! | genomes | [`genome`] |
//! | evaluation | [`eval`] (the evaluator contract, bandit, schedule, spend, gauges), [`seeds`], [`history`], [`invalid`] |

pub mod checkpoint;
pub mod cmaes;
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
pub mod teacher;
pub mod tune;

// The façade: what a driver of the engine needs, named once. The modules stay public for the representations'
// and searches' own operators, which the tests and the coordinator's report and export read.
pub use checkpoint::{Checkpoint, CheckpointError};
pub use config::{ConfigError, RunConfig};
pub use dispatch::{RunVisitor, fresh, restored};
pub use eval::{EpisodeJob, EpisodeResult, EvalError, Evaluator, Spend};
pub use genome::{Genome, GenomeKind, GenomeVisitor};
pub use progress::Progress;
pub use run::{Context, Engine, Finished, Halt, RunError, Step, StopFlag};
pub use search::Search;
