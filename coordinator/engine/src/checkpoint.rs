//! The checkpoint written (atomically) after every generation: everything the engine needs to continue
//! exactly where it stopped — configuration, environment, the survivors with their returns, the evolution
//! RNG's state, the id and episode counters and the history so far. Resuming from it gives the same
//! final result, byte for byte, as a run that never stopped (f64 values round-trip exactly through JSON).
//!
//! Every number it holds is finite by construction (non-finite returns never enter the statistics, see
//! [`crate::eval::ucb`]; the configuration's numbers are validated finite), so JSON, which has no NaN and writes one as
//! `null`, holds every value faithfully. [`Checkpoint::check`] says so before each write and after each read, and
//! also checks what the engine relies on (a non-empty population by increasing id below the next id, a history
//! row per generation, the environment the configuration names): a damaged or edited checkpoint is a clear
//! error naming what is wrong, never a panic in the middle of a resumed run.

use gprl_core::envs::EnvSpec;
use gprl_core::rng::PortableRng;
use serde::{Deserialize, Serialize};

use crate::config::RunConfig;
use crate::genome::GenomeKind;
use crate::history::HistoryRow;
use crate::population::SavedIndividual;

/// File name of the checkpoint inside the run directory.
pub const CHECKPOINT_FILE: &str = "checkpoint.json";
/// Format version of the checkpoint file. 2: the genome is named (`genome`, and each member's genome under
/// its representation's field) and members may carry a mean behaviour descriptor; a MAP-Elites run in its
/// NSGA-II pass also holds `archive` (a gprl that does not know MAP-Elites refuses its configuration's
/// `selection = "map_elites"` before it reads any further).
pub(crate) const CHECKPOINT_FORMAT: u32 = 2;

/// The engine's state after a completed generation.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Checkpoint {
    /// [`CHECKPOINT_FORMAT`].
    pub format: u32,
    /// Which representation the members' genomes are.
    pub genome: GenomeKind,
    /// The effective configuration.
    pub config: RunConfig,
    /// The environment the run evolves in.
    pub env: EnvSpec,
    /// The last completed generation (0 = the initial population).
    pub generation: u32,
    /// The id the next new policy gets.
    pub next_id: u64,
    /// The evolution RNG, as it was after that generation.
    pub rng: PortableRng,
    /// The survivors of that generation, by increasing id.
    pub population: Vec<SavedIndividual>,
    /// What the search keeps besides them ([`crate::search::Search::archive`]: MAP-Elites' archive during its
    /// NSGA-II pass), by increasing id; absent for every other search.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub archive: Option<Vec<SavedIndividual>>,
    /// Training episodes so far.
    pub episodes: u64,
    /// Training steps so far.
    pub steps: u64,
    /// Evaluator batches so far.
    pub batches: u64,
    /// Training wall-clock seconds so far (all sessions).
    pub wall_seconds: f64,
    /// Sessions so far (1 + resumes).
    pub sessions: u32,
    /// Policies dropped so far because a training return was not admissible (see [`crate::eval::ucb`]); 0 in
    /// checkpoints written before the count existed.
    #[serde(default)]
    pub invalid_policies: u64,
    /// Training episodes whose return was rejected so far (all of them episodes of those policies).
    #[serde(default)]
    pub invalid_episodes: u64,
    /// Offspring culled as duplicates so far (`[evaluation] cull_duplicates`); 0, and left out, otherwise.
    #[serde(default, skip_serializing_if = "crate::eval::ucb::is_zero")]
    pub culled: u64,
    /// One row per completed generation.
    pub history: Vec<HistoryRow>,
}

/// Why a checkpoint cannot be used. The messages name no file: the caller that read or writes the bytes puts
/// the path in front.
#[derive(Debug, thiserror::Error)]
pub enum CheckpointError {
    /// The bytes are not a checkpoint (JSON syntax, a missing field, a wrong type).
    #[error("{0}")]
    Decode(serde_json::Error),
    /// It decodes, but holds something the engine cannot continue from (see [`Checkpoint::check`]).
    #[error(
        "the checkpoint is inconsistent: {problem}; it was damaged or edited since gprl wrote it: restore a copy, or \
         start the run again"
    )]
    Inconsistent {
        /// What is wrong.
        problem: String,
    },
    /// It was written by another format version.
    #[error(
        "checkpoint format {found}, but this gprl reads format {CHECKPOINT_FORMAT} only; finish the run with the gprl \
         that started it, or start it again"
    )]
    Format {
        /// The version found.
        found: u32,
    },
}

impl Checkpoint {
    /// The file's bytes: compact JSON (it is written every generation and read only by gprl). A checkpoint that
    /// fails [`Checkpoint::check`] is refused rather than written: it could not be resumed.
    pub fn encode(&self) -> Result<Vec<u8>, CheckpointError> {
        self.check()
            .map_err(|problem| CheckpointError::Inconsistent { problem })?;
        serde_json::to_vec(self).map_err(CheckpointError::Decode)
    }

    /// The checkpoint of a file's bytes, checked ([`Checkpoint::check`]).
    pub fn decode(bytes: &[u8]) -> Result<Checkpoint, CheckpointError> {
        // The format first: a checkpoint of another format need not parse as this one.
        let header: Header = serde_json::from_slice(bytes).map_err(CheckpointError::Decode)?;
        if header.format != CHECKPOINT_FORMAT {
            return Err(CheckpointError::Format { found: header.format });
        }
        let ck: Checkpoint = serde_json::from_slice(bytes).map_err(|error| {
            // An older gprl wrote a NaN mean as null: say what it is, not only where.
            if error.to_string().contains("invalid type: null, expected f64") {
                CheckpointError::Inconsistent {
                    problem: format!(
                        "it holds null where a number belongs ({error}): a NaN or infinite value, which an older \
                         gprl wrote as null"
                    ),
                }
            } else {
                CheckpointError::Decode(error)
            }
        })?;
        ck.check()
            .map_err(|problem| CheckpointError::Inconsistent { problem })?;
        Ok(ck)
    }

    /// The training's spend so far (the file keeps its three counts as fields of their own).
    pub(crate) fn spend(&self) -> crate::eval::Spend {
        crate::eval::Spend {
            episodes: self.episodes,
            steps: self.steps,
            batches: self.batches,
        }
    }

    /// What the engine needs of a checkpoint beyond its decoding, or what is wrong (see the module doc). The
    /// configuration's own ranges are [`RunConfig::validate`]'s.
    pub fn check(&self) -> Result<(), String> {
        if self.env.id != self.config.env.id {
            return Err(format!(
                "its environment is {} but its configuration is for {}",
                self.env.id, self.config.env.id
            ));
        }
        check_env(&self.env)?;
        if self.population.is_empty() {
            return Err("the population is empty".to_string());
        }
        self.check_members("policy", &self.population)?;
        if let Some(archive) = &self.archive {
            if archive.is_empty() {
                return Err("its archive is empty".to_string());
            }
            self.check_members("archive policy", archive)?;
        }
        if self.generation > self.config.evolution.generations {
            return Err(format!(
                "generation {} is past the configured {}",
                self.generation, self.config.evolution.generations
            ));
        }
        if self.history.len() != self.generation as usize + 1
            || self.history.iter().enumerate().any(|(i, r)| r.generation as usize != i)
        {
            return Err(format!(
                "its history has {} rows, not one for each of generations 0..={}",
                self.history.len(),
                self.generation
            ));
        }
        for r in &self.history {
            let g = r.generation;
            finite(&format!("generation {g}'s best mean"), r.best_mean)?;
            finite(&format!("generation {g}'s population mean"), r.population_mean)?;
            finite(&format!("generation {g}'s wall seconds"), r.wall_seconds)?;
        }
        finite("wall_seconds", self.wall_seconds)?;
        if self.sessions == 0 {
            return Err("it counts 0 sessions".to_string());
        }
        Ok(())
    }

    /// Checks one list of members (`what` names one of them in messages): by increasing id below the next id,
    /// each with at least one return and none rejected, every number finite.
    fn check_members(&self, what: &str, list: &[SavedIndividual]) -> Result<(), String> {
        let mut previous: Option<u64> = None;
        for m in list {
            let who = format!("{what} {}", m.id);
            if previous.is_some_and(|p| p >= m.id) {
                return Err(format!(
                    "{who} is out of order (members are listed by increasing id, once each)"
                ));
            }
            previous = Some(m.id);
            if m.id >= self.next_id {
                return Err(format!("{who} is not below the next id {}", self.next_id));
            }
            if m.stats.n == 0 || !m.stats.is_valid() {
                return Err(format!(
                    "{who} has {} admissible and {} rejected returns (a member has at least one and none rejected)",
                    m.stats.n, m.stats.rejected
                ));
            }
            finite(&format!("{who}'s mean return"), m.stats.mean)?;
            finite(&format!("{who}'s squared deviations"), m.stats.m2)?;
            for &d in &m.descriptor.mean {
                finite(&format!("{who}'s mean descriptor"), d)?;
            }
        }
        Ok(())
    }

    /// Sets the run's total generations to `generations` (what `gprl train --resume DIR --generations N` does):
    /// a stopped or finished run goes on to `generations`, or a stopped one ends at a generation it has already
    /// reached. Nothing in generation `g` depends on the total beyond whether `g` is the last (the budget
    /// schedule counts from generation 0; the final phases draw their own seed streams), so the result is the
    /// run started with this total, byte for byte. A MAP-Elites run keeps where its grid phase ends once the
    /// NSGA-II pass has begun (the pass gets longer or shorter); before that, the pass still needs its
    /// `nsga2_generations` after this generation. Returns the previous total; an error says what total is
    /// possible.
    pub fn set_generations(&mut self, generations: u32) -> Result<u32, String> {
        // On a copy: a total that is refused leaves the checkpoint as it was.
        let mut config = self.config.clone();
        let previous = config.evolution.generations;
        let g = self.generation;
        if generations < g {
            return Err(format!(
                "the run has completed generation {g}; its total cannot be less ({generations} asked)"
            ));
        }
        if let Some(m) = &mut config.map_elites {
            let grid_end = m.grid_end(&config.evolution);
            if g > grid_end {
                // In the pass: the grid's end is history, the pass's length follows the new total.
                if generations <= grid_end {
                    return Err(format!(
                        "generation {g} is in the NSGA-II pass after MAP-Elites' grid phase (which ended at                          generation {grid_end}): the total must be at least {g}"
                    ));
                }
                m.nsga2_generations = generations - grid_end;
            } else if generations < g + m.nsga2_generations {
                return Err(format!(
                    "generation {g} is in MAP-Elites' grid phase and the NSGA-II pass after it takes \
                     map_elites.nsga2_generations = {} generations: the total must be at least {}",
                    m.nsga2_generations,
                    g + m.nsga2_generations
                ));
            }
        }
        config.evolution.generations = generations;
        config.validate().map_err(|e| e.to_string())?;
        self.config = config;
        Ok(previous)
    }
}

/// `Ok` when `x` is finite, else the error naming `what`.
fn finite(what: &str, x: f64) -> Result<(), String> {
    if x.is_finite() {
        Ok(())
    } else {
        Err(format!("{what} is {x}, not a finite number"))
    }
}

/// Checks that an environment's spec holds only what its files can: JSON has no infinity, so a box with an
/// infinite bound would be written as `null` and could not be read back.
pub(crate) fn check_env(env: &EnvSpec) -> Result<(), String> {
    if let gprl_core::envs::ActionSpace::Box { low, high, .. } = &env.action
        && let Some((i, (l, h))) = low
            .iter()
            .zip(high)
            .enumerate()
            .find(|(_, (l, h))| !(l.is_finite() && h.is_finite()))
    {
        return Err(format!(
            "{}'s action bounds must be finite, but dimension {i} is [{l}, {h}]",
            env.id
        ));
    }
    Ok(())
}

/// The one field every checkpoint format has.
#[derive(Deserialize)]
struct Header {
    /// The format version.
    format: u32,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_checkpoint_of_another_format_is_refused_with_what_to_do() {
        // The start of a format-1 checkpoint (before the genome was named): it must not even need to parse.
        let err = Checkpoint::decode(br#"{"format":1,"config":{},"population":[{"id":0,"team":{}}]}"#)
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("checkpoint format 1, but this gprl reads format 2 only") && err.contains("start it again"),
            "{err}"
        );
    }
}
